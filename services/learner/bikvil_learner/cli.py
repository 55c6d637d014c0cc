"""``bikvil learn DIR --out model.json`` and ``bikvil show model.json --out graph.svg [--constraints MASTER]``.

Bad input (a missing folder, no ``.npz``, an invalid trajectory, a model file that is not a task model, an unknown
master) ends with one ``error: ...`` line naming the file and the problem, and exit code 2 — never a traceback.
"""
from __future__ import annotations

import json
from pathlib import Path

import typer

BAD_INPUT = 2


def _fail(msg: str, code: int = BAD_INPUT):
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def load_demos(directory: Path) -> list:
    """Every ``*.npz`` in ``directory`` (sorted), loaded and validated; exits with a clear error otherwise."""
    from bikvil_shared import trajectory

    if not directory.exists():
        _fail(f"{directory}: no such directory")
    if not directory.is_dir():
        _fail(f"{directory}: not a directory (give the folder holding the trajectory .npz files)")
    files = sorted(directory.glob("*.npz"))
    if not files:
        _fail(f"{directory}: no *.npz trajectory files in it")
    demos = []
    for f in files:
        try:
            demos.append(trajectory.load(f))
        except trajectory.TrajectoryError as e:
            _fail(str(e))
    tasks = sorted({d.task for d in demos})
    if len(tasks) > 1:
        _fail(f"{directory}: demos of several tasks ({', '.join(tasks)}); put each task's demos in its own folder")
    return demos


def read_model(path: Path):
    """A TaskModel from a model JSON file (as written by ``bikvil learn``); exits with a clear error otherwise."""
    from . import model_from_json

    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        _fail(f"{path}: no such file")
    except (OSError, UnicodeDecodeError) as e:
        _fail(f"{path}: unreadable ({e})")
    except json.JSONDecodeError as e:
        _fail(f"{path}: not JSON ({e})")
    try:
        return model_from_json(data)
    except Exception as e:  # noqa: BLE001 - any shape problem is the file's fault
        _fail(f"{path}: not a bikvil task model ({type(e).__name__}: {e})")


def register(app: typer.Typer) -> None:
    @app.command("learn")
    def learn_cmd(directory: Path = typer.Argument(..., help="folder of trajectory .npz files, one per demo"),
                  out: Path = typer.Option(Path("model.json"), "--out", "-o", help="task model JSON to write"),
                  graph: Path = typer.Option(None, "--graph", help="also draw the HMSR graph here (.svg/.png)"),
                  quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
                  settings_file: Path = typer.Option(None, "--settings", help="learner settings (TOML/JSON, e.g. "
                                                     "'[pce]\np2p_spread = 0.12'); BIKVIL_LEARNER_* variables win")):
        """Learn a task model (HMSR graph, constraints, coordination, VMPs) from demo trajectories."""
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        from . import LearnerError, Settings, learn, model_to_json

        try:
            st = Settings.load(file=settings_file)
        except ValueError as e:
            _fail(str(e))
        demos = load_demos(directory)
        with Progress(TextColumn("{task.description:<24}"), BarColumn(), TimeElapsedColumn(),
                      disable=quiet, transient=True) as bar:
            job = bar.add_task(f"learning from {len(demos)} demos", total=1.0)

            def report(stage: str, done: float, total: float) -> None:
                bar.update(job, description=stage, completed=(done / total) if total else 1.0)

            try:
                model = learn(demos, st, progress=report)
            except LearnerError as e:
                _fail(f"{directory}: {e}")
            except Exception as e:  # noqa: BLE001 - a learner bug: say so in one line, exit 1
                _fail(f"{directory}: the learner failed ({type(e).__name__}: {e})", code=1)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(model_to_json(model), indent=1))
        except OSError as e:
            _fail(f"{out}: cannot write ({e})", code=1)
        n_c = sum(len(e.constraints) for e in model.edges)
        typer.echo(f"learned {model.task} from {model.n_demos} demos: {len(model.edges)} edges, {n_c} constraints, "
                   f"{model.coordination.strategy} -> {out}")
        if graph is not None:
            from .render import draw_graph
            draw_graph(model, graph)
            typer.echo(f"graph -> {graph}")

    @app.command("show")
    def show_cmd(model_file: Path = typer.Argument(..., metavar="MODEL", help="task model JSON"),
                 out: Path = typer.Option(Path("graph.svg"), "--out", "-o",
                                          help="picture to write (.svg, .png, .pdf)"),
                 constraints: str = typer.Option(None, "--constraints", metavar="MASTER",
                                                 help="draw MASTER's constraints in 3-D instead of the graph "
                                                      "('all': one picture per master, OUT_<master>.png)")):
        """Draw the HMSR graph of a task model, or a master's constraints in 3-D."""
        from .render import draw_graph
        from .render_constraints import draw_constraints, masters

        model = read_model(model_file)
        if out.suffix.lower() not in (".svg", ".png", ".pdf"):
            _fail(f"{out}: the picture must end in .svg, .png or .pdf")
        if constraints is None:
            typer.echo(f"graph -> {draw_graph(model, out)}")
            return
        names = masters(model) if constraints == "all" else [constraints]
        for m in names:
            target = out if constraints != "all" else out.with_name(f"{out.stem}_{m}{out.suffix}")
            try:
                typer.echo(f"constraints of {m} -> {draw_constraints(model, m, target)}")
            except ValueError as e:
                _fail(f"{model_file}: {e}")
