"""Generate and check the committed JSON Schema files (``proto/bikvil_proto/schemas/``).

``python -m bikvil_proto.schemas`` rewrites them; ``--check`` exits 1 when they drift.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import msgspec

from .codec import all_messages

SCHEMA_DIR = Path(__file__).with_name("schemas")


def generate() -> dict[str, str]:
    """File name → JSON text, one schema per message tag."""
    out = {}
    for cls in all_messages():
        tag = cls.__struct_config__.tag
        schema = msgspec.json.schema(cls)
        out[f"{tag}.json"] = json.dumps(schema, indent=2, sort_keys=True) + "\n"
    return out


def drift() -> list[str]:
    """Names of schema files that are missing, stale or no longer defined."""
    want = generate()
    have = {p.name: p.read_text() for p in SCHEMA_DIR.glob("*.json")} if SCHEMA_DIR.exists() else {}
    return sorted(n for n in set(want) | set(have) if want.get(n) != have.get(n))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--check" in argv:
        bad = drift()
        if bad:
            print("schema files drifted from proto/ definitions (run `make schemas`):", ", ".join(bad))
            return 1
        print("schemas up to date")
        return 0
    SCHEMA_DIR.mkdir(exist_ok=True)
    want = generate()
    for p in SCHEMA_DIR.glob("*.json"):
        if p.name not in want:
            p.unlink()
    for name, text in want.items():
        (SCHEMA_DIR / name).write_text(text)
    print(f"wrote {len(want)} schemas to {SCHEMA_DIR}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
