"""``bikvil import FILE --out BUNDLE.zip``: a camera's recording (Azure Kinect MKV, RealSense .bag, ROS 2 bag
directory or MCAP) → a demo bundle, through :mod:`bikvil_shared.recordings`."""
from __future__ import annotations

from pathlib import Path

import typer


def _fail(message: str) -> None:
    typer.secho(f"error: {message}", fg="red", err=True)
    raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    @app.command("import")
    def import_(file: Path = typer.Argument(..., help="recording: Azure Kinect .mkv, RealSense .bag, ROS 2 bag "
                                                      "directory (sqlite3 or MCAP) or .mcap"),
                out: Path = typer.Option(..., "--out", "-o", help="bundle to write (.zip, else a directory)"),
                task: str = typer.Option("demo", "--task", "-t", help="task name written into meta.json"),
                demo: str = typer.Option("", help="demo name (default: from the file name)"),
                objects: str = typer.Option("", "--objects", help="objects shown, left to right: "
                                            "name[:category],... (e.g. cup:cup,kettle)"),
                hands: str = typer.Option("left_hand,right_hand", help="hands taking part"),
                start: float = typer.Option(None, "--start", help="task segment start (s from the first frame)"),
                end: float = typer.Option(None, "--end", help="task segment end (s); default: found by motion"),
                color_topic: str = typer.Option(None, "--color-topic", help="ROS colour image topic"),
                depth_topic: str = typer.Option(None, "--depth-topic", help="ROS depth image topic"),
                info_topic: str = typer.Option(None, "--info-topic", help="ROS CameraInfo topic"),
                max_width: int = typer.Option(0, "--max-width", help="scale colour down to at most this width "
                                              "(0 = keep its resolution)"),
                tolerance: float = typer.Option(None, "--pair-tolerance", help="colour/depth pairing tolerance (s)"),
                ) -> None:
        """Convert a camera recording into a demo bundle (depth registered to colour, task segment cut)."""
        from bikvil_shared.recordings import ImportOptions, RecordingError, RecordingLimits, import_path, \
            parse_objects

        if not file.exists():
            _fail(f"{file}: no such file or directory")
        try:
            lim = RecordingLimits.from_env(max_width=max_width or None, pair_tolerance_s=tolerance)
            o = ImportOptions(task=task, demo=demo, objects=parse_objects(objects) if objects else [],
                              hands=[h.strip() for h in hands.split(",") if h.strip()], start=start, end=end,
                              color_topic=color_topic, depth_topic=depth_topic, info_topic=info_topic, limits=lim)
            res = import_path(file, out, o, where=str(file))
        except (RecordingError, ValueError) as e:
            _fail(str(e).replace("\n", " "))
        s, e = res.segment
        typer.echo(f"{res.path}: {res.n_frames} frames from {res.kind} at {res.fps:.2f} fps, segment [{s}, {e}), "
                   f"{res.info.get('color_topic') or res.info.get('color_mode', '')}".rstrip(", "))
