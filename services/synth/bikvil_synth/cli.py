"""``bikvil synth TASK --demos N --out DIR [--seed S] [--trajectories-only]`` and ``bikvil synth --list``.

Writes ``DIR/<demo>.npz`` (ground-truth trajectories in the trajectory format, what ``bikvil learn DIR``
reads), ``DIR/<demo>.truth.json`` (the style's geometry facts) and, unless ``--trajectories-only``, the
rendered demo bundles under ``DIR/bundles/`` (by :func:`bikvil_synth.bundle_writer.write_bundle`). Bad input ends
with one ``error: ...`` line and exit code 2.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import numpy as np
import typer

BAD_INPUT = 2


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(BAD_INPUT)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def write_demos(task: str, n_demos: int, out: Path, seed: int = 0, render: bool = True, progress=None) -> list[Path]:
    """Generate and write the demos; ``progress(kind, done, total)`` is called as work proceeds."""
    from bikvil_shared import trajectory

    from . import truth, world

    render_fn = None
    if render:
        try:
            from .bundle_writer import write_bundle as render_fn
        except ImportError as e:
            raise RuntimeError(f"cannot render bundles: bikvil_synth.render is not available ({e}); "
                               "use --trajectories-only to write trajectories alone") from None
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n_demos):
        sd = world.generate_one(task, i, seed)
        p = trajectory.save(truth.to_demo(sd), out / f"{sd.demo}.npz")
        (out / f"{sd.demo}.truth.json").write_text(json.dumps(_jsonable(
            {"task": sd.task, "style": sd.style, "demo": sd.demo, "seed": seed, "fps": sd.fps, "T": sd.T,
             "grasps": sd.grasps, "truth": sd.truth}), indent=1))
        paths.append(p)
        if render_fn is not None:
            cb = (lambda done, total, i=i: progress("frames", i * 1000 + done, total)) if progress else None
            render_fn(sd, out / "bundles", progress=cb)
        if progress:
            progress("demos", i + 1, n_demos)
    return paths


def synth(task: Optional[str] = typer.Argument(None, help="task style, e.g. place_spoon_1 (see --list)"),
          demos: int = typer.Option(6, "--demos", "-n", help="number of demos"),
          out: Optional[Path] = typer.Option(None, "--out", "-o", help="output folder"),
          seed: int = typer.Option(0, "--seed", help="random seed (same seed, same demos)"),
          trajectories_only: bool = typer.Option(False, "--trajectories-only",
                                                 help="write ground-truth trajectories only, no rendering"),
          list_tasks: bool = typer.Option(False, "--list", help="list the task styles and exit")) -> None:
    """Script synthetic demos of a task style with ground truth (and render them into demo bundles)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from . import world

    if list_tasks:
        from .expectations import expected
        for t in world.TASKS:
            typer.echo(f"{t:22s} {expected(t)['strategy']}")
        return
    if task is None:
        _fail("give a TASK (one of: " + ", ".join(world.TASKS) + ") or --list")
    if task not in world.TASKS:
        _fail(f"unknown task {task!r}; known tasks: {', '.join(world.TASKS)}")
    if demos < 1:
        _fail(f"--demos must be at least 1, got {demos}")
    if out is None:
        _fail("--out DIR is required")
    if out.exists() and not out.is_dir():
        _fail(f"{out}: exists and is not a folder")
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()) as bar:
        job = bar.add_task(f"synth {task}", total=demos)
        frames = bar.add_task("  rendering frames", total=None, visible=not trajectories_only)

        def progress(kind, done, total):
            if kind == "demos":
                bar.update(job, completed=done)
            else:
                bar.update(frames, completed=done % 1000, total=total)
        try:
            paths = write_demos(task, demos, out, seed, render=not trajectories_only, progress=progress)
        except RuntimeError as e:
            _fail(str(e))
        except OSError as e:
            _fail(f"{out}: cannot write ({e})")
    typer.echo(f"wrote {len(paths)} trajectories of {task} to {out}"
               + ("" if trajectories_only else f" and bundles to {out / 'bundles'}"))


def register(app: typer.Typer) -> None:
    app.command("synth")(synth)
    register_views(app)


def synth_views(category: str = typer.Argument(..., help="object category, e.g. cup"),
                out: Path = typer.Option(..., "--out", help="directory for <category>/<instance>/<view>.npz"),
                instances: int = typer.Option(3, help="random instances of the category"),
                views: int = typer.Option(10, help="views per instance"),
                seed: int = typer.Option(0, help="seed")):
    """Render multi-view images of object instances (training data for `bikvil don train`)."""
    from bikvil_shared.objects import CATEGORIES
    from .multiview import render_views

    if category not in CATEGORIES:
        typer.echo(f"error: unknown category {category!r}; choose from {', '.join(sorted(CATEGORIES))}", err=True)
        raise typer.Exit(2)
    if instances < 1 or views < 1:
        typer.echo("error: --instances and --views must be at least 1", err=True)
        raise typer.Exit(2)
    with typer.progressbar(length=instances * views, label=f"rendering {category} views") as bar:
        paths = render_views(category, instances, views, out, seed, progress=lambda *a: bar.update(1))
    typer.echo(f"wrote {len(paths)} views to {out / category}")


def register_views(app: typer.Typer) -> None:
    app.command("synth-views")(synth_views)
