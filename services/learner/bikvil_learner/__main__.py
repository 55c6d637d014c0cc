"""``python -m bikvil_learner``: the learner service on the bus (see :mod:`bikvil_learner.service`)."""
import sys

from bikvil_shared.service import run

from .service import start
from .settings import Settings


def main() -> int:
    try:
        Settings.load()
    except ValueError as e:
        print(f"bikvil learner: {e}", file=sys.stderr)
        return 2
    return run("learner", start)


if __name__ == "__main__":
    sys.exit(main())
