"""Actuated-only sensing headless: the controllers run on the state estimator and still cross every
planned Type 2 singularity; all_joints runs are the loop they were before the estimator existed."""
import collections

import numpy as np
import pytest

from fivebar_control.headless import make_controller, make_plant, run_scenario, simulate
from fivebar_control.scenario import load_scenario, scenario_from_mapping
from fivebar_sim.parameters import load_parameters
from fivebar_sim.plant import FiveBarPlant

PAPER = dict(load_scenario("paper").source)
#: a second path, oblique to the free direction t_s, crossing the locus four times
OBLIQUE = {"name": "oblique", "waypoints": [[-0.03, 0.15], [0.03, 0.04], [-0.03, 0.15], [0.035, 0.05], [0.0, 0.15]],
           "segment_duration_s": 0.4, "controller": "multi"}
VARIANTS = {
    "default": {},
    "encoder_difference": {"plant": {"sensors": {"velocity_measurement": "encoder_difference"}}},
    "model_error_10pct": {"model_error": {"mass_scale": 1.1, "inertia_scale": 0.9, "friction_scale": 1.1}},
    "one_period_delay": {"pipeline_periods": 2},
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("path", [PAPER, OBLIQUE], ids=["paper", "oblique"])
def test_actuated_only_crosses_every_planned_singularity(path, variant):
    scenario = scenario_from_mapping({**path, **VARIANTS[variant], "sensing": "actuated_only"})
    _, s = simulate(scenario)
    assert s["success"], s
    assert s["crossings_done"] == s["crossings_planned"] == s["plant_crossings"] == s["estimator_crossings"] > 0
    # the tracked assembly mode is the plant's at every period outside +-1 mm of the locus
    assert s["assembly_mode_mismatches_outside_band"] == 0
    assert s["ambiguous_stops"] == 0 and s["estimation_consistency_failures"] == 0
    assert s["estimation_max_pose_error_m"] < 1e-4


def reference_loop(scenario):
    """The headless loop as it was before sensing modes: the controller on the plant's measurement."""
    plant, controller, trajectory = make_plant(scenario), make_controller(scenario), scenario.trajectory()
    pipeline = collections.deque([(0.0, 0.0)] * (scenario.pipeline_periods - 1))
    n = int(round((trajectory.end_time_s + scenario.hold_s) / scenario.control_period_s)) + 1
    position, command = np.empty((n, 5)), np.empty((n, 2))
    for k in range(n):
        joints, _ = plant.measure()
        out = controller.compute(joints.position, joints.velocity, trajectory.sample(joints.stamp_s))
        position[k], command[k] = joints.position, out.torque
        pipeline.append(out.torque)
        plant.step(pipeline.popleft())
    return position, command


def test_all_joints_runs_are_bit_for_bit_the_loop_without_estimator():
    data = {**PAPER, "waypoints": PAPER["waypoints"][:3], "pipeline_periods": 2}
    for scenario in (scenario_from_mapping(data), scenario_from_mapping({**data, "sensing": "all_joints"})):
        record = run_scenario(scenario)
        position, command = reference_loop(scenario)
        assert np.array_equal(record.joint_position, position) and np.array_equal(record.command, command)
    _, summary = simulate(scenario)
    assert not any(key.startswith("estimat") for key in summary)


def test_actuated_only_plant_reports_the_actuated_encoders_and_the_same_imu():
    full = FiveBarPlant(load_parameters(), (0.01, 0.12))
    actuated = FiveBarPlant(load_parameters(overrides={"sensors": {"sensing": "actuated_only"}}), (0.01, 0.12))
    for _ in range(5):
        (jf, imf), (ja, ima) = full.measure(), actuated.measure()
        assert ja.position.shape == ja.velocity.shape == (2,)
        assert np.array_equal(ja.position, jf.position[:2]) and np.array_equal(ja.velocity, jf.velocity[:2])
        assert np.array_equal(ima.angular_velocity, imf.angular_velocity)
        assert np.array_equal(ima.linear_acceleration, imf.linear_acceleration)
        full.step((0.05, -0.02))
        actuated.step((0.05, -0.02))
    assert actuated.truth() == full.truth()


def test_imu_bias_and_bandwidth():
    sensors = {"imu_accel_noise_std_mps2": 0.0, "imu_gyro_noise_std_rad_s": 0.0}
    plain = FiveBarPlant(load_parameters(overrides={"sensors": sensors}), (0.01, 0.12))
    biased = FiveBarPlant(load_parameters(overrides={"sensors": {**sensors, "imu_gyro_bias_rad_s": 0.01,
                                                                 "imu_accel_bias_mps2": -0.2}}), (0.01, 0.12))
    slow = FiveBarPlant(load_parameters(overrides={"sensors": {**sensors, "imu_bandwidth_hz": 20.0}}), (0.01, 0.12))
    rates = []
    for _ in range(10):
        (_, a), (_, b), (_, c) = plain.measure(), biased.measure(), slow.measure()
        assert b.angular_velocity[2] - a.angular_velocity[2] == pytest.approx(0.01, abs=1e-12)
        assert b.linear_acceleration[:2] - a.linear_acceleration[:2] == pytest.approx([-0.2, -0.2], abs=1e-12)
        rates.append((a.angular_velocity[2], c.angular_velocity[2]))
        for plant in (plain, biased, slow):
            plant.step((0.2, 0.2))
    # spun up from rest: a 20 Hz sensor lags the true rate (first-order, gain 1 - exp(-2 pi f dt) per period)
    true, filtered = np.array(rates).T
    assert np.all(np.abs(filtered[1:]) < np.abs(true[1:])) and np.all(np.sign(filtered[2:]) == np.sign(true[2:]))
