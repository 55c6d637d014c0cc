"""Randomised safety: seeded runs of random scenes, absurd targets, random commands and heartbeat losses on the
kinematic plant never send a non-finite command nor break a joint position, velocity or acceleration limit.

The fast tier runs 100 seeds (≈ 10–20 s); the full 1,000 are marked ``slow`` (make test-slow; ≈ 100 s on this
machine under load), and ``bench/bench_controller.py`` prints the counts of all 1,000."""
import pytest

import safety
from bikvil_controller.robot import Robot


@pytest.fixture(scope="module")
def robot():
    return Robot()


def _check(c, n):
    assert c["runs"] == n
    for v in safety.VIOLATIONS:
        assert c[v] == 0, (v, dict(c))
    # the runs exercised what they should: motion, refusals of absurd input, latches, heartbeat losses
    assert c["moving"] > 0 and c["cycles_running"] > 0
    assert c["refused_bad_model"] > 0 and c["refused_bad_scene"] > 0 and c["refused_estopped"] > 0
    assert c["heartbeat_losses"] > 0


def test_randomised_safety_fast(robot):
    _check(safety.fuzz(100, robot), 100)


@pytest.mark.slow
def test_randomised_safety_1000_runs(robot):
    _check(safety.fuzz(1000, robot), 1000)
