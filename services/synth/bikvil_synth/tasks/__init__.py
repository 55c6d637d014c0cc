"""Scripted task styles of the paper's evaluation (§VI, Tables I and II, Fig. 1), one module per family.

``SCRIPTS`` maps a task name to a function filling a :class:`~.base.Script`.
"""
from __future__ import annotations

from functools import partial
from typing import Callable

from . import place_spoon, pour, serving_tray
from .base import Script

SCRIPTS: dict[str, Callable[[Script], Script]] = {
    "pour_water": partial(pour.script, liquid="water"),
    "pour_beer": partial(pour.script, liquid="beer"),
    **{f"place_spoon_{k}": partial(place_spoon.script, style=k) for k in range(1, 6)},
    "place_serving_tray": serving_tray.script,
}

try:  # families added later register themselves here
    from . import clean_table, multi

    SCRIPTS.update(multi.SCRIPTS)
    SCRIPTS["clean_table"] = clean_table.script
except ImportError:  # pragma: no cover
    pass

__all__ = ["SCRIPTS", "Script"]
