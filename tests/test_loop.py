"""The plant loop's ROS-free pieces: the command watchdog and loop statistics."""
import math

import numpy as np
import pytest

from fivebar_sim.loop import CommandWatchdog, LoopStatistics


@pytest.mark.parametrize("n", [1, 3, 20])
def test_watchdog_holds_then_zeroes_after_exactly_n_silent_periods(n):
    w = CommandWatchdog(n)
    assert w.offer((0.2, -0.1))
    assert w.torque_for_period() == (0.2, -0.1)
    applied = [w.torque_for_period() for _ in range(n + 3)]
    assert applied[:n - 1] == [(0.2, -0.1)] * (n - 1)         # held while fewer than n periods missed
    assert applied[n - 1:] == [(0.0, 0.0)] * 4                 # zero from the n-th silent period on
    assert w.fault and w.faults_total == 1
    assert w.offer((0.3, 0.3)) and w.torque_for_period() == (0.3, 0.3)
    assert not w.fault and w.recoveries == 1


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.1,), (0.1, 0.2, 0.3), ("a", 1.0), (math.inf, 1.0)])
def test_watchdog_refuses_invalid_commands_and_keeps_the_valid_one(bad):
    w = CommandWatchdog(5)
    w.offer((0.1, 0.1))
    assert not w.offer(bad)
    assert w.rejected == 1 and w.last_rejection
    assert w.torque_for_period() == (0.1, 0.1)


def test_loop_statistics_percentiles_and_deadlines():
    s = LoopStatistics(capacity=1000)
    for p in np.linspace(0.0009, 0.0011, 101):
        s.add_period(float(p))
    for met in [True] * 9 + [False]:
        s.deadline(met)
    out = s.summary()
    assert out["period_s"]["p50"] == pytest.approx(0.001)
    assert out["period_s"]["max"] == pytest.approx(0.0011)
    assert out["deadline_met_fraction"] == pytest.approx(0.9) and out["missed_deadlines"] == 1
    assert math.isnan(out["latency_s"]["p50"])
