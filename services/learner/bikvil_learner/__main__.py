"""``python -m bikvil_learner``: the learner service on the bus (see :mod:`bikvil_learner.service`)."""
import sys

from bikvil_shared.service import run

from .service import start


def main() -> int:
    return run("learner", start)


if __name__ == "__main__":
    sys.exit(main())
