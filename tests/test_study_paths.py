"""The random-path generator (fivebar_control.study.paths): reachable, crossing, VC band respected."""
import numpy as np
import pytest

from fivebar_control.scenario import scenario_from_mapping
from fivebar_control.study.paths import PathError, RandomPathSpec
from fivebar_control.trajectory import QuinticTrajectory
from fivebar_control.workspace import point_measures, rest_limit
from fivebar_sim.kinematics import FiveBarKinematics
from fivebar_sim.parameters import load_parameters

PARAMS = load_parameters()
KIN = FiveBarKinematics(PARAMS)


@pytest.mark.parametrize("epsilon", [0.05, 0.2])
def test_paths_are_reachable_cross_at_every_segment_and_rest_outside_the_band(epsilon):
    spec = RandomPathSpec.from_mapping({"waypoints": 4})
    rng = np.random.default_rng(11)
    for _ in range(8):
        path = spec.generate(rng, PARAMS, epsilon)
        assert len(path) == 4
        measures = [point_measures(KIN, p) for p in path]        # raises if a point is out of reach
        assert all(r >= rest_limit(epsilon) for r, _, _ in measures)
        assert all(a != b for (_, _, a), (_, _, b) in zip(measures, measures[1:]))   # modes alternate
        for p0, p1 in zip(path, path[1:]):
            assert np.hypot(p1[0] - p0[0], p1[1] - p0[1]) >= spec.min_segment_m
            assert QuinticTrajectory(PARAMS, [p0, p1], 0.3).planned_crossings() >= 1
        scenario = scenario_from_mapping({"waypoints": path, "segment_duration_s": 0.3, "controller": "multi",
                                          "epsilon": epsilon})
        assert scenario.planned_crossings() >= 3 and scenario.rest_waypoints_in_vc_band == ()


def test_rest_points_may_enter_the_band_when_told():
    spec = RandomPathSpec.from_mapping({"waypoints": 3, "rest_outside_vc_band": False})
    rng = np.random.default_rng(5)
    inside = [point_measures(KIN, p)[0] < rest_limit(0.2) for _ in range(20) for p in spec.generate(rng, PARAMS, 0.2)]
    assert any(inside)


def test_a_fixed_start_and_a_region_are_kept():
    spec = RandomPathSpec.from_mapping({"waypoints": 3, "start": [0.0, 0.15],
                                        "region": {"x": [-0.05, 0.05], "y": [0.01, 0.16]}})
    path = spec.generate(np.random.default_rng(2), PARAMS, 0.1)
    assert path[0] == [0.0, 0.15]
    assert all(-0.05 <= x <= 0.05 and 0.01 <= y <= 0.16 for x, y in path[1:])


def test_an_impossible_region_is_named():
    spec = RandomPathSpec.from_mapping({"waypoints": 2, "region": {"x": [0.5, 0.6], "y": [0.5, 0.6]}})
    with pytest.raises(PathError, match="random_path.region"):
        spec.generate(np.random.default_rng(0), PARAMS, 0.1)


@pytest.mark.parametrize("data,key", [
    ({"waypoints": 1}, "random_path.waypoints"),
    ({"region": {"x": [0.1, 0.0]}}, "random_path.region.x"),
    ({"min_segment_m": -1}, "random_path.min_segment_m"),
    ({"corners": 3}, "random_path.corners"),
])
def test_path_spec_errors_name_the_key(data, key):
    with pytest.raises(PathError) as err:
        RandomPathSpec.from_mapping(data)
    assert str(err.value).startswith(key)
