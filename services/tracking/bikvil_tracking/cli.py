"""CLI: ``bikvil don train|eval`` (descriptor models), ``bikvil tracking bundle`` (track a bundle offline)."""
from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    trk = typer.Typer(no_args_is_help=True, help="Tracking: candidate points of a demo bundle in 3-D, without the bus.")
    app.add_typer(trk, name="tracking")

    @trk.command("bundle")
    def bundle_cmd(bundle: Path = typer.Argument(..., help="demo bundle (zip or directory)"),
                   out: Path = typer.Option(..., "--out",
                                             help="output .npz: points/<obj>, valid/<obj>, canonical/<obj>, time"),
                   step: int = typer.Option(1, help="use every step-th frame of the task segment")):
        """Track a demo bundle's objects and write their 3-D candidate point trajectories to an .npz."""
        import numpy as np
        from rich.progress import Progress

        from bikvil_shared.bundle import BundleError

        from .bundle_input import frames_from_bundle
        from .don.model import DonModelError, ModelCache
        from .frames import FrameError
        from .masks import MaskError
        from .pipeline import TrackingError, track_demo
        from .settings import TrackingSettings

        try:
            s = TrackingSettings.from_env()
            f = frames_from_bundle(bundle, step=step)
            cache = ModelCache(s.don.checkpoint_dir or None)
            models = {c: m for c in set(f.categories.values()) if (m := cache.get(c)) is not None}
            with Progress() as bar:
                job = bar.add_task(f"track {f.task}/{f.demo}", total=f.T)
                res = track_demo(f, s, models, progress=lambda st, d, n: bar.update(job, completed=d * f.T / max(n, 1))
                                 if st == "flow" else None)
        except (BundleError, FrameError, MaskError, TrackingError, DonModelError, ValueError) as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2)
        t = res.tracks
        arrays = {"time": t.time.to_numpy()}
        for o in t.points:
            arrays[f"points/{o}"] = t.points[o].to_numpy()
            arrays[f"valid/{o}"] = t.valid[o].to_numpy()
            arrays[f"canonical/{o}"] = t.canonical[o].to_numpy()
        np.savez_compressed(out, **arrays)
        typer.echo(f"wrote {out}: {len(t.points)} objects, {f.T} frames, valid "
                   + ", ".join(f"{o} {t.valid[o].to_numpy().mean():.2f}" for o in t.points))

    don = typer.Typer(no_args_is_help=True, help="Dense Object Nets: per-category descriptor models for tracking.")
    app.add_typer(don, name="don")

    @don.command("train")
    def train_cmd(category: str = typer.Argument(..., help="object category, e.g. cup"),
                  data: Path = typer.Option(..., "--data",
                                            help="multi-view renders: DIR/<category>/<instance>/<view>.npz"),
                  epochs: int = typer.Option(60, help="passes over the training views"),
                  dim: int = typer.Option(8, help="descriptor dimension (3-16)"),
                  width: int = typer.Option(16, help="network width (channels of the first stage)"),
                  seed: int = typer.Option(0, help="random seed"),
                  threads: int = typer.Option(0, help="CPU threads for torch (0 = default)"),
                  out: Path = typer.Option(None, help="checkpoint path (default BIKVIL_DATA_DIR/don/<category>.pt)")):
        """Train the descriptor network of CATEGORY on its multi-view renders and cache the weights."""
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        from .don.model import model_path
        from .don.train import TrainSettings, train
        from .don.views import ViewError, load_category

        try:
            views = load_category(data, category)
        except ViewError as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2)
        s = TrainSettings(dim=dim, width=width, epochs=epochs, seed=seed, threads=threads)
        typer.echo(f"{len(views)} views of {category} ({len({v.instance for v in views})} instances)")
        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TextColumn("loss {task.fields[loss]:.4f}"), TimeElapsedColumn()) as bar:
            job = bar.add_task(f"train {category}", total=epochs, loss=float("nan"))
            try:
                model = train(views, category, s, lambda ep, n, loss: bar.update(job, completed=ep, loss=loss))
            except ValueError as e:
                typer.echo(f"error: {e}", err=True)
                raise typer.Exit(2)
        path = model.save(out or model_path(category))
        m = model.metrics
        typer.echo(f"saved {path}")
        typer.echo(f"train_seconds: {m['train_seconds']:.1f} s")
        if "test_match_accuracy" in m:
            typer.echo(f"held-out match accuracy: {m['test_match_accuracy']:.3f} "
                       f"(median error {1000 * m['test_median_error_m']:.1f} mm over {m['test_n']} matches)")

    @don.command("eval")
    def eval_cmd(category: str = typer.Argument(...),
                 data: Path = typer.Option(..., "--data", help="views to evaluate on"),
                 model: Path = typer.Option(None, help="checkpoint (default BIKVIL_DATA_DIR/don/<category>.pt)")):
        """Match accuracy of a descriptor model (yours or a trained one) on multi-view renders."""
        from .don.model import DonModelError, load_model, model_path
        from .don.train import TrainSettings, evaluate
        from .don.views import ViewError, load_category

        try:
            m = load_model(model or model_path(category), category)
            r = evaluate(m, load_category(data, category), TrainSettings())
        except (DonModelError, ViewError) as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2)
        typer.echo(f"match accuracy: {r['match_accuracy']:.3f} (median error {1000 * r['median_error_m']:.1f} mm, "
                   f"{r['n']} matches)")
