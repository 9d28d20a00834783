"""fivebar_control on its own (colcon test): package.xml declares what the package imports; the
built-in paper scenario, read from the installed package data, plans rest-to-rest motion through its
waypoints across the Type 2 locus."""
from pathlib import Path

import numpy as np
import pytest

from fivebar_control.scenario import load_scenario
from fivebar_msgs_py.dependencies import dependency_problems

PACKAGE = Path(__file__).resolve().parents[1]


def test_package_xml_declares_every_import():
    problems = dependency_problems(PACKAGE)
    assert not problems, "\n".join(problems)


def test_paper_scenario_plans_rest_to_rest_crossings():
    scenario = load_scenario("paper")
    plan = scenario.trajectory()
    assert scenario.planned_crossings() > 0  # the paper's point: the plan crosses Type 2 singularities
    visited = [segment.start for segment in plan.segments] + [plan.segments[-1].end]
    np.testing.assert_allclose(visited, np.asarray(scenario.waypoints, dtype=float), rtol=0, atol=1e-12)
    for segment in plan.segments:
        for t, point in ((segment.start_time_s, segment.start), (segment.start_time_s + segment.duration_s, segment.end)):
            motion = plan.sample(t)
            assert motion.position == pytest.approx(point, abs=1e-12)
            assert motion.velocity == pytest.approx((0.0, 0.0), abs=1e-12)
