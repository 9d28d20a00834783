"""The machine-floor measure of bench/machine_floor.py (the harness's upper bound for every chain): a
period is met when the loop woke between its tick and its deadline, so a gap in the wake-ups loses the
periods it covers, fewer with a deeper pipeline, and none when it is shorter than a period."""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import machine_floor  # noqa: E402

POLL_S = machine_floor.PERIOD_S / 4


def wakes(seconds: float, gap: tuple[float, float] | None = None) -> list[float]:
    """Wake-up times every quarter period, none strictly inside ``gap`` (start, end) [s]."""
    out = [i * POLL_S for i in range(1, int(seconds / POLL_S))]
    return [w for w in out if gap is None or not gap[0] < w < gap[1]]


def lost(w: list[float], seconds: float, d: int) -> int:
    fraction, _ = machine_floor.met_fraction(w, seconds, d)
    counted = int(seconds / machine_floor.PERIOD_S) - 1 - d
    return round((1.0 - fraction) * counted)


def test_machine_floor_an_unbroken_loop_meets_every_period():
    for d in (1, 2, 3):
        fraction, longest_gap = machine_floor.met_fraction(wakes(1.0), 1.0, d)
        assert fraction == 1.0 and longest_gap == pytest.approx(POLL_S)


def test_machine_floor_a_gap_loses_the_periods_it_covers_fewer_with_a_deeper_pipeline():
    gap_s = 5e-3
    w = wakes(1.0, (0.5, 0.5 + gap_s))
    by_depth = [lost(w, 1.0, d) for d in (1, 2, 3)]
    periods = gap_s / machine_floor.PERIOD_S
    assert periods - 1 <= by_depth[0] <= periods
    assert by_depth[0] > by_depth[1] > by_depth[2] > 0
    assert machine_floor.met_fraction(w, 1.0, 1)[1] == pytest.approx(gap_s)


def test_machine_floor_a_gap_shorter_than_a_period_loses_nothing():
    assert lost(wakes(1.0, (0.5, 0.5 + 0.6 * machine_floor.PERIOD_S)), 1.0, 1) == 0


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")
def test_machine_floor_the_c_loop_reports_its_wake_ups(tmp_path):
    result = machine_floor.c_loop(0.3, 0, tmp_path)
    assert 0.5 < result["deadline_met_fraction"] <= 1.0 and result["max_gap_s"] > 0.0
