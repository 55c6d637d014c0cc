"""Bimanual coordination strategy from grasps and the compact HMSR graph (paper §IV-C).

- no or one grasping hand: ``uncoordinated_unimanual`` (K-VIL's single MSR);
- both hands on the same object and their distance changes by less than ``symmetric_change_rate`` per step
  during at least ``symmetric_window`` of the object's travel (median over demos): ``tightly_coupled_symmetric``;
- the two grasped objects are constrained to each other, or share a master: ``loosely_coupled``;
  the hand holding the master object is non-dominant (it prepares the place where the other acts);
- otherwise ``uncoordinated_bimanual``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .settings import CoordinationSettings


@dataclass
class Strategy:
    strategy: str
    dominant: str | None = None
    non_dominant: str | None = None
    symmetric_pairs: list[list[str]] = field(default_factory=list)


def symmetric_fraction(left: np.ndarray, right: np.ndarray, travel: np.ndarray, joint: int,
                       st: CoordinationSettings) -> float:
    """Median over demos of the fraction of travel steps with hand-distance change below the threshold.

    ``left``/``right`` (N, T, 21, 3) hands; ``travel`` (N, T) steps where the held object moves.
    """
    d = np.linalg.norm(left[:, :, joint] - right[:, :, joint], axis=-1)      # (N, T)
    change = np.abs(np.diff(d, axis=1))
    steady = np.concatenate([change, change[:, -1:]], axis=1) < st.symmetric_change_rate
    fr = [steady[n, travel[n]].mean() if travel[n].any() else steady[n].mean() for n in range(d.shape[0])]
    return float(np.median(fr))


def coordinate(grasped: Mapping[str, str], edges: Sequence[tuple[str, str]], levels: Mapping[str, int],
               symmetric: float | None = None, st: CoordinationSettings | None = None) -> Strategy:
    """Strategy from ``grasped`` (hand -> object), constraint ``edges`` (master, slave) and object ``levels``.

    ``symmetric``: the :func:`symmetric_fraction` when both hands hold the same object, else None.
    """
    st = st or CoordinationSettings()
    hands = sorted(grasped)
    if len(hands) < 2:
        return Strategy("uncoordinated_unimanual", dominant=hands[0] if hands else None)
    lh, rh = hands[0], hands[1]
    a, b = grasped[lh], grasped[rh]
    if a == b:
        if symmetric is not None and symmetric >= st.symmetric_window:
            return Strategy("tightly_coupled_symmetric", symmetric_pairs=[[lh, rh]])
        return Strategy("loosely_coupled")
    pairs = set(edges)
    if (b, a) in pairs:            # a is a slave of b: b's hand holds the master
        return Strategy("loosely_coupled", dominant=lh, non_dominant=rh)
    if (a, b) in pairs:
        return Strategy("loosely_coupled", dominant=rh, non_dominant=lh)
    masters_a = {m for m, s in pairs if s == a}
    masters_b = {m for m, s in pairs if s == b}
    if masters_a & masters_b:
        # both move towards a common master: the deeper object's hand leads
        la, lb = levels.get(a, 0), levels.get(b, 0)
        if la == lb:
            return Strategy("loosely_coupled")
        dom, non = (lh, rh) if la > lb else (rh, lh)
        return Strategy("loosely_coupled", dominant=dom, non_dominant=non)
    return Strategy("uncoordinated_bimanual")
