"""The control loop's fixed-rate sleep (service.sleep_until)."""
import time

from bikvil_controller.service import ServiceSettings, sleep_until


def test_sleep_until_keeps_the_deadline_and_restarts_when_behind():
    t0 = time.perf_counter()
    d = t0 + 0.005
    assert sleep_until(d, spin=0.002) == d
    assert time.perf_counter() >= d                       # never wakes before the deadline
    late = time.perf_counter() - 0.010                    # a deadline already 10 ms past
    got = sleep_until(late, spin=0.002)
    assert got > late + 0.009                             # the schedule restarts from now: no burst of late cycles
    assert sleep_until(time.perf_counter() + 0.002, spin=0.0) > 0   # plain sleep


def test_spin_setting_is_within_a_period():
    s = ServiceSettings()
    assert 0.0 <= s.spin_before_deadline < 1e-3
