"""``bikvil record``, ``bikvil replay``, ``bikvil export-foxglove``."""
from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import typer


def _bus(connect: str):
    from bikvil_shared.bus import Bus
    from bikvil_shared.config import BusConfig

    try:
        return Bus("cli", BusConfig(mode="client", connect=[connect]), announce=False)
    except Exception as e:
        typer.echo(f"error: cannot reach a router at {connect}: {e}", err=True)
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    from bikvil_shared import topics

    @app.command()
    def record(out: Path = typer.Option(Path("recordings"), help="directory for MCAP files"),
               key: str = typer.Option(topics.EVERYTHING, help="key expression to record"),
               duration: float = typer.Option(0.0, help="seconds to record (0 = until Ctrl-C)"),
               connect: str = typer.Option("tcp/127.0.0.1:7447", help="router endpoint")):
        """Record the bus to MCAP (LZ4 chunks; files appear complete, never torn)."""
        from .recorder import Recorder

        bus = _bus(connect)
        rec = Recorder(bus, out, key)
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *a: stop.set())
        t0 = time.time()
        try:
            while not stop.wait(0.2):
                if duration and time.time() - t0 >= duration:
                    break
        except KeyboardInterrupt:
            pass
        path = rec.close()
        bus.close()
        typer.echo(f"recorded {rec.count} messages into {path}")

    @app.command()
    def replay(file: Path = typer.Argument(..., help="an MCAP file or a directory of them"),
               speed: float = typer.Option(1.0, help="rate factor: 1 = as recorded, 2 = twice as fast, 0 = no waits"),
               connect: str = typer.Option("tcp/127.0.0.1:7447", help="router endpoint")):
        """Publish a recording back onto the bus."""
        from .mcapio import read, recordings
        from .replay import replay as run_replay

        try:
            files = recordings(file)
            total = sum(1 for f in files for _ in read(f))
        except Exception as e:
            typer.echo(f"error: cannot read {file}: {e}", err=True)
            raise typer.Exit(2)
        bus = _bus(connect)
        time.sleep(0.5)  # let subscribers' interests propagate
        with typer.progressbar(length=total, label="replaying") as bar:
            n = run_replay(file, lambda k, d: bus.put(k, d, block=True), speed, lambda i: bar.update(1))
        time.sleep(0.3)
        bus.close()
        typer.echo(f"replayed {n} messages")

    @app.command("export-foxglove")
    def export_foxglove(src: Path = typer.Argument(..., help="msgpack MCAP recording"),
                        dst: Path = typer.Argument(..., help="output MCAP with JSON channels")):
        """Convert a recording's msgpack channels to JSON with JSON Schema (images as CompressedImage)."""
        from .foxglove import export

        try:
            n = export(src, dst)
        except Exception as e:
            typer.echo(f"error: cannot export {src}: {e}", err=True)
            raise typer.Exit(2)
        typer.echo(f"wrote {n} messages to {dst}")
