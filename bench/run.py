"""Run every bench/bench_*.py (``make bench``); handpose's runs in its own environment."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main() -> int:
    only = sys.argv[1:]
    failed = []
    for script in sorted(HERE.glob("bench_*.py")):
        name = script.stem[len("bench_"):]
        if only and name not in only:
            continue
        py = sys.executable
        if name == "handpose":
            hp = ROOT / ".venv-handpose" / "bin" / "python"
            py = str(hp) if hp.exists() else py
        print(f"== {script.name}", flush=True)
        if subprocess.run([py, str(script)], cwd=ROOT).returncode != 0:
            failed.append(script.name)
    if failed:
        print("failed:", ", ".join(failed))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
