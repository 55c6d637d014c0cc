"""The ``bikvil`` command line.

Commands come from the packages that are installed: each ``bikvil_<pkg>.cli`` module that exists
exposes ``register(app)`` and adds its commands (so an image carries only its own commands).
"""
from __future__ import annotations

import importlib
import sys

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="bikvil: learn bimanual skills from human demonstration videos and reproduce them on ARMAR-6.")

#: packages whose ``cli.register(app)`` adds commands, in help order
PLUGINS = ["bikvil_cli.certs", "bikvil_cli.local", "bikvil_recorder.cli", "bikvil_synth.cli", "bikvil_cli.recordings",
           "bikvil_ingest.cli", "bikvil_tracking.cli", "bikvil_handpose.cli", "bikvil_learner.cli",
           "bikvil_controller.cli", "bikvil_cli.mainjob"]


def _register() -> None:
    for name in PLUGINS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name and (name.startswith(e.name) or e.name == name):
                continue  # that package is not installed here
            print(f"bikvil: commands of {name} unavailable: {e}", file=sys.stderr)
            continue
        except Exception as e:  # a broken plugin must not take the other commands down
            print(f"bikvil: commands of {name} unavailable: {type(e).__name__}: {e}", file=sys.stderr)
            continue
        mod.register(app)


def main(argv: list[str] | None = None) -> None:
    _register()
    app(args=argv if argv is not None else sys.argv[1:], prog_name="bikvil")


if __name__ == "__main__":
    main()
