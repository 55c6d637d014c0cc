"""The scripted data carries the paper's constraints: an idealised K-VIL check on exact object frames.

For every (slave, master) pair, the slave's candidate points at the last frame are expressed in the master's
exact frame (the virtual object's: its first-frame pose) over 6 demos, and each point is classified by the
PCA rule of docs/learner.md (PCE) (σ_i = √λ_i / s, s = slave size): p2p ‖σ‖ < 0.1; p2l σ1 > 0.2, σ2 < 0.02;
p2P σ1, σ2 > 0.2, σ3 < 0.02, σ2/σ1 > 0.3. Every p2p/p2P the paper states for a required edge must hold for
some point, and pairs in ``not_edges`` (where one exists) must show none at all.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from bikvil_synth import world
from bikvil_synth.expectations import expected
from bikvil_synth.truth import world_points


def classify(X: np.ndarray, s: float) -> str:
    lam = np.sort(np.linalg.eigvalsh(np.cov((X - X.mean(0)).T)))[::-1].clip(0)
    sg = np.sqrt(lam) / s
    if np.linalg.norm(sg) < 0.1:
        return "p2p"
    if sg[0] > 0.2 and sg[1] < 0.02:
        return "p2l"
    if sg[0] > 0.2 and sg[1] > 0.2 and sg[2] < 0.02 and sg[1] / sg[0] > 0.3:
        return "p2P"
    return "-"


@lru_cache(maxsize=None)
def types_of(task: str, slave: str, master: str, n: int = 6) -> set[str]:
    ds = world.generate(task, n, 0)
    base = master.removeprefix("virtual_")
    finals = []
    for sd in ds:
        P = sd.poses[base][0 if master.startswith("virtual_") else -1]
        finals.append((world_points(sd, slave)[-1] - P[:3, 3]) @ P[:3, :3])
    F = np.stack(finals)
    inst = next(o for o in ds[0].objects if o.name == slave)
    s = float(np.linalg.norm(inst.extent))
    return {classify(F[:, i], s) for i in range(F.shape[1])}


CASES = [(t, pair, ty) for t in world.TASKS for pair, types in expected(t)["constraints"].items()
         for ty in sorted(types & {"p2p", "p2P"})]


@pytest.mark.parametrize("task, pair, ctype", CASES, ids=[f"{t}:{p[0]}->{p[1]}:{c}" for t, p, c in CASES])
def test_stated_constraint_is_salient_in_the_data(task, pair, ctype):
    assert ctype in types_of(task, *pair), f"{task}: no slave point shows {ctype} for {pair}"


# truncated pairs to virtual objects of moving objects (static objects have no virtual object)
NOT = [(t, p) for t in world.TASKS for p in sorted(expected(t)["not_edges"])
       if p[1].startswith("virtual_") and p[1].removeprefix("virtual_") not in expected(t)["static"]]


@pytest.mark.parametrize("task, pair", NOT, ids=[f"{t}:{p[0]}->{p[1]}" for t, p in NOT])
def test_truncated_virtual_pairs_show_no_constraint(task, pair):
    assert types_of(task, *pair) == {"-"}, f"{task}: {pair} should carry no constraint in our data"
