"""End to end without ROS (fivebar_control.headless / scenario / cli): the paper's multiple-crossing run,
robustness to model error and sensor noise, CTC alone, and input validation."""
import json
import math
from importlib import resources

import numpy as np
import pytest
import yaml

from fivebar_control import cli
from fivebar_control.headless import simulate
from fivebar_control.metrics import FINAL_ERROR_LIMIT_M
from fivebar_control.scenario import ScenarioError, load_scenario, scenario_from_mapping
from fivebar_control.trajectory import PAPER_SEQUENCE, PAPER_WAYPOINTS, TrajectoryError, QuinticTrajectory
from fivebar_sim.dynamics import DEFAULT_BACKEND
from fivebar_sim.parameters import FiveBarParameters, ParameterError, load_parameters, nominal_parameter_path

SUMMARY_KEYS = {"scenario", "controller", "duration_s", "periods", "crossings_planned", "crossings_done",
                "max_abs_torque_Nm", "max_abs_applied_torque_Nm", "max_torque_step_Nm", "saturated_periods",
                "rms_tracking_error_m", "max_tracking_error_m", "final_tracking_error_m",
                "rms_accel_magnitude_error_mps2", "min_inverse_condition", "vc_active_fraction", "all_finite",
                "success"}


def paper_mapping():
    return yaml.safe_load((resources.files("fivebar_control") / "scenarios" / "paper.yaml").read_text())


@pytest.fixture(scope="module")
def paper_multi():
    return simulate(load_scenario("paper"))


@pytest.fixture(scope="module")
def paper_ctc():
    return simulate(load_scenario("paper").with_controller("ctc"))


# ---- the paper's scenario ----------------------------------------------------------------------
def test_paper_scenario_is_the_papers_trajectory():
    scenario = load_scenario("paper")
    assert [tuple(p) for p in scenario.waypoints] == [PAPER_WAYPOINTS[c] for c in PAPER_SEQUENCE]
    # A-B twice, C-D, F-E: every vertical leg crosses the locus once per direction
    assert scenario.planned_crossings() == 8
    assert scenario.controller == "multi"


def test_paper_scenario_crosses_eight_times_smoothly(paper_multi):
    record, s = paper_multi
    assert s["crossings_planned"] == 8
    assert s["crossings_done"] == 8
    assert s["success"] is True and s["all_finite"] is True
    assert s["saturated_periods"] == 0
    assert s["max_abs_torque_Nm"] <= min(load_parameters().torque_limit_Nm)
    # no torque discontinuity at the crossings (paper §VI-E, Fig. 6)
    assert s["max_torque_step_Nm"] <= 0.15 * s["max_abs_torque_Nm"]
    assert s["final_tracking_error_m"] < 1e-3
    assert FINAL_ERROR_LIMIT_M == 1e-3   # success means the same 1 mm
    # the VC law was in charge near the locus, and the run passed close to it
    assert 0.0 < s["vc_active_fraction"] < 0.5
    assert s["min_inverse_condition"] < 0.01
    assert s["periods"] == len(record)
    # independent count: sign changes of sin q13 = sin(q21 + q22 - q11 - q12), ignoring |sin q13| < 0.05
    q = record.joint_position
    s13 = np.sin(q[:, 1] + q[:, 3] - q[:, 0] - q[:, 2])
    signs = np.sign(s13[np.abs(s13) > 0.05])
    assert int(np.count_nonzero(np.diff(signs))) == 8
    # and the platform ended where the trajectory ends, at rest
    assert np.hypot(*(record.desired_position[-1] - np.array(PAPER_WAYPOINTS["A"]))) < 1e-15
    assert s["duration_s"] == pytest.approx(load_scenario("paper").duration_s, abs=1e-9)


def test_paper_scenario_survives_model_error_and_joint_noise():
    data = paper_mapping()
    data["model_error"] = {"mass_scale": 1.1, "inertia_scale": 0.9}
    data["plant"] = {"sensors": {"joint_position_noise_std_rad": 2e-5, "joint_velocity_noise_std_rad_s": 2e-3}}
    scenario = scenario_from_mapping(data)
    assert scenario.model_params.platform_mass_kg == pytest.approx(1.1 * scenario.plant_params.platform_mass_kg)
    assert scenario.model_params.actuated_link_inertia_kgm2[0] == pytest.approx(
        0.9 * scenario.plant_params.actuated_link_inertia_kgm2[0])
    assert scenario.plant_params.joint_position_noise_std_rad == 2e-5
    _, s = simulate(scenario)
    assert s["crossings_done"] == 8 == s["crossings_planned"]
    assert s["success"] is True
    assert s["saturated_periods"] == 0
    assert s["max_torque_step_Nm"] <= 0.15 * s["max_abs_torque_Nm"]
    assert s["final_tracking_error_m"] < 1e-3


def test_ctc_alone_needs_far_more_torque_than_the_multicontroller(paper_multi, paper_ctc):
    _, multi = paper_multi
    _, ctc = paper_ctc
    assert ctc["controller"] == "ctc" and ctc["vc_active_fraction"] == 0.0
    ratio = ctc["max_abs_torque_Nm"] / multi["max_abs_torque_Nm"]
    print(f"CTC / multi peak commanded torque: {ratio:.1f}")
    assert ratio >= 20.0
    # CTC alone asks for more than the actuators can give near the locus; the multi-controller never does
    assert ctc["saturated_periods"] > 0 and ctc["success"] is False


# ---- scenario validation ---------------------------------------------------------------------
def base_mapping(**extra):
    data = {"waypoints": [[0.0, 0.15], [0.0, 0.035]], "segment_duration_s": 0.4, "controller": "multi"}
    data.update(extra)
    return data


def test_a_valid_minimal_scenario_builds_and_runs():
    s = scenario_from_mapping(base_mapping())
    assert s.planned_crossings() == 1 and s.backend == DEFAULT_BACKEND
    _, down = simulate(s)
    assert down["crossings_planned"] == down["crossings_done"] == 1 and down["success"] is True
    # the same segment without a crossing: stop above the locus
    _, above = simulate(scenario_from_mapping(base_mapping(waypoints=[[0.0, 0.15], [0.0, 0.12]], backend="kkt")))
    assert above["crossings_planned"] == above["crossings_done"] == 0 and above["success"] is True


@pytest.mark.parametrize("data,key", [
    (base_mapping(speed=3), "speed"),
    ({"segment_duration_s": 0.4, "controller": "multi"}, "waypoints"),
    ({"waypoints": [[0, 0.15], [0, 0.035]], "controller": "multi"}, "segment_duration_s"),
    ({"waypoints": [[0, 0.15], [0, 0.035]], "segment_duration_s": 0.4}, "controller"),
    (base_mapping(controller="pid"), "controller"),
    (base_mapping(backend="mujoco"), "backend"),
    (base_mapping(segment_duration_s=0.0), "segment_duration_s"),
    (base_mapping(segment_duration_s=-1.0), "segment_duration_s"),
    (base_mapping(segment_duration_s=[0.4, 0.4]), "segment_duration_s"),
    (base_mapping(hold_s=-0.1), "hold_s"),
    (base_mapping(control_period_s=0), "control_period_s"),
    (base_mapping(substeps=1.5), "substeps"),
    (base_mapping(epsilon=0.7), "epsilon"),
    (base_mapping(gains={"ctc_kq": 3}), "gains.ctc_kq"),
    (base_mapping(gains={"vc_kp": -1}), "vc_kp"),
    (base_mapping(model_error={"mass": 1.1}), "model_error.mass"),
    (base_mapping(model_error={"mass_scale": 0}), "mass_scale"),
    (base_mapping(plant={"sensors": {"no_such_sensor": 1}}), "sensors.no_such_sensor"),
    (base_mapping(plant={"dynamics": {"platform_mass_kg": -0.1}}), "dynamics.platform_mass_kg"),
    ([1, 2], "scenario"),
])
def test_bad_scenarios_name_the_key(data, key):
    with pytest.raises(ScenarioError) as err:
        scenario_from_mapping(data)
    assert key in str(err.value)


def test_unreachable_waypoint_is_named():
    with pytest.raises(ScenarioError) as err:
        scenario_from_mapping(base_mapping(waypoints=[[0.0, 0.15], [0.0, 0.035], [0.3, 0.1]]))
    msg = str(err.value)
    assert msg.startswith("waypoints") and "waypoint 2" in msg and "[0.3, 0.1]" in msg and "unreachable" in msg


def test_segment_through_a_type1_singularity_is_named():
    # leg 1 folds (its platform passes 2 mm from A11 = (-a/2, 0)) between two regular waypoints
    a = load_parameters().actuated_joint_distance_m
    p0, p1 = [-a / 2 - 0.04, 0.002], [-a / 2 + 0.04, 0.002]
    with pytest.raises(ScenarioError) as err:
        scenario_from_mapping(base_mapping(waypoints=[[0.0, 0.15], p0, p1]))
    msg = str(err.value)
    assert "segment 1" in msg and "Type 1" in msg
    # the waypoints themselves are regular: segments ending at them are accepted
    QuinticTrajectory(load_parameters(), [[0.0, 0.15], p0], 0.4)
    QuinticTrajectory(load_parameters(), [[0.0, 0.15], p1], 0.4)


def test_trajectory_errors_name_the_segment_durations():
    with pytest.raises(TrajectoryError, match=r"segment_duration_s\[1\]"):
        QuinticTrajectory(load_parameters(), [[0, 0.15], [0, 0.1], [0, 0.035]], [0.4, math.nan])


def test_scenario_files(tmp_path):
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("waypoints: [[0, 0.15]\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad_yaml)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump(base_mapping(name="mine")))
    assert load_scenario(good).name == "mine"


# ---- parameter files -------------------------------------------------------------------------
def nominal_mapping():
    return yaml.safe_load(nominal_parameter_path().read_text())


def test_nominal_parameters_round_trip():
    p = load_parameters()
    assert FiveBarParameters.from_mapping(p.to_mapping()) == p


@pytest.mark.parametrize("section,key,value,named", [
    ("dynamics", "platform_mass_kg", -0.15, "dynamics.platform_mass_kg"),
    ("dynamics", "actuated_link_inertia_kgm2", [6.5e-3, 0.0], "dynamics.actuated_link_inertia_kgm2[1]"),
    ("dynamics", "viscous_friction_Nms_per_rad", [-1.0, 0.0], "dynamics.viscous_friction_Nms_per_rad[0]"),
    ("dynamics", "gravity_mps2", "strong", "dynamics.gravity_mps2"),
    ("geometry", "link_length_m", math.inf, "geometry.link_length_m"),
    ("geometry", "working_mode", "elbows_up", "geometry.working_mode"),
    ("geometry", "actuated_joint_distance_m", 0.5, "geometry.actuated_joint_distance_m"),
    ("actuators", "torque_limit_Nm", [1.0, 2.0, 3.0], "actuators.torque_limit_Nm"),
    ("sensors", "seed", -1, "sensors.seed"),
    ("sensors", "encoder_resolution_rad", True, "sensors.encoder_resolution_rad"),
])
def test_bad_parameter_values_name_the_key(section, key, value, named):
    data = nominal_mapping()
    data[section][key] = value
    with pytest.raises(ParameterError) as err:
        FiveBarParameters.from_mapping(data)
    assert named in str(err.value)


@pytest.mark.parametrize("section", ["geometry", "dynamics", "actuators", "sensors"])
def test_missing_parameter_section_or_key_is_named(section, tmp_path):
    data = nominal_mapping()
    first_key = next(iter(data[section]))
    del data[section][first_key]
    with pytest.raises(ParameterError, match=f"{section}.{first_key}: missing"):
        FiveBarParameters.from_mapping(data)
    data = nominal_mapping()
    del data[section]
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ParameterError, match=f"{section}: missing section"):
        load_parameters(path)
    # through a scenario, the scenario error names the parameter file's key too
    with pytest.raises(ScenarioError, match=f"parameters: {section}: missing section"):
        scenario_from_mapping(base_mapping(parameters=str(path)))


def test_unreadable_parameter_file_is_named(tmp_path):
    with pytest.raises(ParameterError, match="cannot read parameter file"):
        load_parameters(tmp_path / "nope.yaml")


# ---- the command line ------------------------------------------------------------------------
def test_cli_sim_prints_the_json_summary(capsys):
    assert cli.main(["sim", "--scenario", "paper", "--json"]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out)
    assert set(summary) == SUMMARY_KEYS
    assert summary["scenario"] == "paper" and summary["controller"] == "multi"
    assert summary["crossings_done"] == summary["crossings_planned"] == 8 and summary["success"] is True
    for key in SUMMARY_KEYS - {"scenario", "controller", "success", "all_finite"}:
        assert isinstance(summary[key], (int, float)) and math.isfinite(summary[key]), key


def test_cli_bad_file_exits_2_with_a_message(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(base_mapping(controller="pid")))
    assert cli.main(["sim", "--scenario", str(bad), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "fivebar sim: error:" in captured.err and "controller" in captured.err
    assert cli.main(["sim", "--scenario", str(tmp_path / "missing.yaml")]) == 2
    assert "cannot read" in capsys.readouterr().err
