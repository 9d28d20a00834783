"""Re-planning after a watchdog fault (fivebar_control.replan, no ROS): hold, then a quintic from the
measured pose to the interrupted segment's end, then the rest of the plan delayed by the time lost."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fivebar_control.planner import Planner
from fivebar_control.replan import Recovery, peak_acceleration
from fivebar_control.scenario import load_scenario


def same_motion(a, b) -> bool:
    """Equal desired motions up to the rounding of the shifted time."""
    return a.segment_index == b.segment_index and all(
        np.allclose(getattr(a, f), getattr(b, f), rtol=1e-9, atol=1e-12)
        for f in ("position", "velocity", "acceleration", "path_point", "path_tangent"))


@pytest.fixture
def planner():
    s = load_scenario("paper")
    return Planner(s.model_params, s.waypoints, s.segment_duration_s)


def test_faults_replan_without_a_fault_is_the_plan_itself(planner):
    recovery = Recovery(planner)
    for t in np.linspace(0.0, planner.end_time_s + 0.5, 777):
        assert recovery.sample(t) == planner.sample(t)


def test_faults_replan_holds_then_joins_the_rest_of_the_plan(planner):
    recovery = Recovery(planner)
    seg = planner.pieces[0].segments[1]
    t_fault = seg.start_time_s + 0.4 * seg.duration_s
    measured = np.array(planner.sample(t_fault).position) + (0.004, -0.003)   # drifted off the path
    recovery.fault(t_fault, measured)
    drifted = measured + (0.001, 0.0)
    recovery.observe(drifted)
    held = recovery.sample(t_fault + 0.2)
    assert held.position == tuple(drifted) and held.velocity == held.acceleration == (0.0, 0.0)
    t_clear = t_fault + 0.3
    join = recovery.clear(t_clear, drifted)
    assert join.start == tuple(drifted) and join.end == seg.end and join.start_time_s == t_clear
    start = recovery.sample(t_clear)
    assert start.position == pytest.approx(tuple(drifted)) and start.velocity == (0.0, 0.0)
    t_end = t_clear + join.duration_s
    # the plan resumes where the interrupted segment ended, delayed by the time lost, continuously
    target_time = seg.start_time_s + seg.duration_s
    for dt in (0.0, 0.013, 0.2, 0.9):
        assert same_motion(recovery.sample(t_end + dt), planner.sample(target_time + dt))
    before = recovery.sample(t_end - 1e-6)
    assert math.dist(before.position, seg.end) < 1e-9 and math.hypot(*before.velocity) < 1e-4


def test_faults_replan_catch_up_is_no_more_violent_than_the_plan(planner):
    recovery = Recovery(planner)
    seg = planner.pieces[0].segments[3]
    t_fault = seg.start_time_s + 0.5 * seg.duration_s
    far = np.array(seg.start)           # the platform ended up back at the segment's start
    recovery.fault(t_fault, far)
    join = recovery.clear(t_fault + 0.2, far)
    ts = np.linspace(join.start_time_s, join.start_time_s + join.duration_s, 2001)
    accel = max(math.hypot(*recovery.sample(t).acceleration) for t in ts)
    assert accel <= peak_acceleration(planner) * (1 + 1e-9)
    assert accel >= 0.99 * peak_acceleration(planner)      # and no slower than needed


def test_faults_replan_at_the_target_only_shifts_the_plan(planner):
    recovery = Recovery(planner)
    seg = planner.pieces[0].segments[1]
    target_time = seg.start_time_s + seg.duration_s
    recovery.fault(seg.start_time_s + 0.9 * seg.duration_s, seg.end)
    t_clear = target_time + 0.3
    assert recovery.clear(t_clear, seg.end) is None
    for dt in (0.0, 0.1, 0.5):
        assert same_motion(recovery.sample(t_clear + dt), planner.sample(target_time + dt))
