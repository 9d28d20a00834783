"""The waypoint check (issue 10): a rest waypoint inside the band where the VC law is active is refused,
named with its 1/cond(A) and the band, unless the scenario allows it on purpose (and then says so)."""
import pytest

from fivebar_control.scenario import ScenarioError, load_scenario, scenario_from_mapping
from fivebar_control.workspace import REST_BAND_MARGIN, point_inverse_condition, rest_limit, vc_band
from fivebar_sim.kinematics import FiveBarKinematics
from fivebar_sim.parameters import load_parameters

KIN = FiveBarKinematics(load_parameters())
ABOVE, BELOW = [0.0, 0.15], [0.0, 0.035]      # A and B of the paper, both far from the locus
NEAR = [0.0, 0.1]                              # above the locus, close to it


def mapping(waypoints, **extra):
    return {"waypoints": waypoints, "segment_duration_s": 0.4, "controller": "multi", **extra}


def test_the_band_is_the_supervisors_vc_band_plus_margin():
    assert vc_band(0.1) == pytest.approx(0.2)
    assert rest_limit(0.1) == pytest.approx(0.2 + REST_BAND_MARGIN)


def test_a_rest_waypoint_in_the_band_is_refused_with_its_numbers():
    r = point_inverse_condition(KIN, NEAR)
    assert r < rest_limit(0.1)
    with pytest.raises(ScenarioError) as err:
        scenario_from_mapping(mapping([ABOVE, BELOW, NEAR, ABOVE], epsilon=0.1))
    msg = str(err.value)
    assert msg.startswith("waypoints") and "waypoint 2 [0, 0.1]" in msg
    assert f"1/cond(A) = {r:.3f}" in msg and "2 eps = 0.200" in msg and "allow_rest_in_vc_band" in msg


def test_the_band_follows_epsilon():
    r = point_inverse_condition(KIN, NEAR)
    small_eps = 0.5 * (r - REST_BAND_MARGIN) * 0.9     # band + margin just below the waypoint's 1/cond(A)
    scenario = scenario_from_mapping(mapping([ABOVE, NEAR], epsilon=small_eps))
    assert scenario.rest_waypoints_in_vc_band == ()


def test_an_expert_may_allow_it_and_the_scenario_reports_it():
    scenario = scenario_from_mapping(mapping([ABOVE, NEAR, ABOVE, NEAR], allow_rest_in_vc_band=True))
    assert [w.index for w in scenario.rest_waypoints_in_vc_band] == [1, 3]
    assert all(w.inverse_condition < rest_limit(scenario.gains.epsilon) for w in scenario.rest_waypoints_in_vc_band)


def test_the_allow_key_must_be_a_boolean():
    with pytest.raises(ScenarioError, match="allow_rest_in_vc_band"):
        scenario_from_mapping(mapping([ABOVE, NEAR], allow_rest_in_vc_band="yes"))


def test_the_papers_waypoints_rest_outside_the_band():
    assert load_scenario("paper").rest_waypoints_in_vc_band == ()


def test_a_run_allowed_to_rest_in_the_band_says_so_in_its_summary():
    """allow_rest_in_vc_band runs the scenario, and the summary names the waypoints at rest in the band
    (the same key for sim, cell and analyze: Scenario.summary_notes); a clean scenario has no such key."""
    from fivebar_control.headless import simulate
    from fivebar_control.scenario import scenario_from_mapping
    data = {"waypoints": [[0.0, 0.15], [0.0, 0.1], [0.0, 0.15]], "segment_duration_s": 0.3, "hold_s": 0.0,
            "controller": "multi", "allow_rest_in_vc_band": True}
    _, summary = simulate(scenario_from_mapping(data))
    assert summary["rest_waypoints_in_vc_band"] == [1]
    _, clean = simulate(scenario_from_mapping({**data, "waypoints": [[0.0, 0.15], [0.0, 0.035]],
                                               "allow_rest_in_vc_band": False}))
    assert "rest_waypoints_in_vc_band" not in clean
