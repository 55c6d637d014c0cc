"""Truncation of the rough HMSR graph (paper §IV-B.4) and levels of the compact graph.

A master-slave pair survives only when K-VIL found at least one constraint on it. A moving object left
without any master afterwards moves freely: it gets a *pose constraint* to its own virtual object (its
initial state), see :mod:`bikvil_learner.learn`. Virtual and static objects no pair uses vanish from the graph.
"""
from __future__ import annotations

from typing import Mapping, Sequence


def truncate(pairs: Mapping[tuple[str, str], Sequence], moving: Sequence[str]
             ) -> tuple[dict[tuple[str, str], list], list[str]]:
    """Keep the (master, slave) pairs with constraints; return them and the moving objects left without master.

    Builds a new mapping instead of deleting while iterating (the reference's bug left empty pairs behind).
    """
    kept = {pair: list(found) for pair, found in pairs.items() if len(found) > 0}
    slaves = {slave for (_, slave) in kept}
    free = [m for m in moving if m not in slaves]
    return kept, free


def prune_redundant(kept: Mapping[tuple[str, str], Sequence], static_real: set[str], virtual: set[str],
                    priority) -> dict[tuple[str, str], list]:
    """Drop pairs a static real master makes redundant (paper §VI-B: "the virtual object is not required in the
    presence of a static real object from which the spatial invariances of the moving objects are more salient").

    For a slave with constraints to a static real object (best priority P_real over those pairs):
    - a pair with a virtual master whose best priority is not better than P_real is dropped;
    - when P_real is 0 (a p2p: the slave's end position is fixed in the static world), any other pair holding
      only weaker constraints (p2l/p2P/p2c/p2S) is dropped too: it adds nothing to where the slave ends.
    ``priority(found) -> int``. Returns a new mapping.
    """
    best = {pair: min(priority(f) for f in fs) for pair, fs in kept.items()}
    real: dict[str, int] = {}
    for (m, s), p in best.items():
        if m in static_real:
            real[s] = min(real.get(s, p), p)
    out = {}
    for (m, s), fs in kept.items():
        if s in real:
            if m in virtual and best[(m, s)] >= real[s]:
                continue
            if real[s] == 0 and best[(m, s)] > 0:
                continue
        out[(m, s)] = list(fs)
    return out


def levels(edges: Sequence[tuple[str, str]], nodes: Sequence[str]) -> dict[str, int]:
    """Level of each node: 0 for nodes without master, else 1 + the largest level of its masters.

    ``edges`` are (master, slave). Raises ValueError on a cycle (the graph must be a DAG).
    """
    masters: dict[str, list[str]] = {n: [] for n in nodes}
    for m, s in edges:
        masters.setdefault(s, []).append(m)
        masters.setdefault(m, [])
    level: dict[str, int] = {}
    visiting: set[str] = set()

    def visit(n: str) -> int:
        if n in level:
            return level[n]
        if n in visiting:
            raise ValueError(f"the master-slave graph has a cycle through {n!r}")
        visiting.add(n)
        level[n] = 0 if not masters[n] else 1 + max(visit(m) for m in masters[n])
        visiting.discard(n)
        return level[n]

    for n in masters:
        visit(n)
    return level
