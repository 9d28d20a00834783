"""State estimator core (fivebar_control.estimator): the EKF in (q11, q21, x, y) and the assembly mode
tracked through Type 2 crossings, against the plant's truth."""
import math

import numpy as np
import pytest

from fivebar_control.estimator import (AssemblyModeTracker, EstimatorError, EstimatorSettings, StateEstimator,
                                       locus_distances)
from fivebar_sim.parameters import load_parameters
from fivebar_sim.plant import FiveBarPlant

ACTUATED = load_parameters(overrides={"sensors": {"sensing": "actuated_only"}})
A_DIST, L = ACTUATED.actuated_joint_distance_m, ACTUATED.link_length_m
Y_LOCUS = math.sqrt(A_DIST * L - A_DIST ** 2 / 4)   # Type 2 locus at x = 0


def feed(plant: FiveBarPlant, estimator: StateEstimator, periods: int, torque=(0.0, 0.0)):
    """Run the plant under ``torque`` and the estimator on its samples; (estimates, truths) per period."""
    estimates, truths = [], []
    for _ in range(periods):
        joints, imu = plant.measure()
        estimates.append(estimator.step(joints.stamp_s, joints.position, joints.velocity, imu.angular_velocity[2],
                                        joints.effort))
        truths.append(plant.truth())
        plant.step(torque)
    return estimates, truths


def truth_state(t):
    return (t.joint_position[0], t.joint_position[1], *t.platform_position, t.joint_velocity[0],
            t.joint_velocity[1], *t.platform_velocity)


def pose_variance(estimator: StateEstimator) -> float:
    """Trace of the covariance of the platform position (x, y) [m^2]."""
    return float(estimator.P[2, 2] + estimator.P[3, 3])


@pytest.mark.parametrize("start", [(0.0, 0.12), (0.02, 0.06), (0.0, Y_LOCUS)])
def test_covariance_grows_in_prediction_and_shrinks_under_measurements(start):
    estimator = StateEstimator(ACTUATED, start, initial_mode=1 if start[1] == Y_LOCUS else None)
    q = estimator.X[:2]
    estimator.step(0.0, q, (0.0, 0.0), 0.0, (0.0, 0.0))
    before = pose_variance(estimator)
    trace = [before]
    for _ in range(5):
        estimator.predict((0.0, 0.0), estimator.dt)
        trace.append(pose_variance(estimator))
    assert all(b > a for a, b in zip(trace, trace[1:]))             # every prediction adds uncertainty
    predicted = estimator.P.copy()
    estimator.update(q, (0.0, 0.0), 0.0)
    assert pose_variance(estimator) < trace[-1]
    # and in every direction: P_predicted - P_updated is positive semi-definite
    assert np.min(np.linalg.eigvalsh(predicted - estimator.P)) > -1e-12 * np.max(np.abs(predicted))
    # the covariance stays on the tangent space of the loop constraints (eq. 1: B dq + A dx = 0)
    G = np.array(estimator.dyn.constraint_jacobian(estimator.X[:4]))
    assert np.max(np.abs(G @ estimator.P[:4, :4])) < 1e-9 * np.max(np.abs(estimator.P[:4, :4])) * np.max(np.abs(G))


@pytest.mark.parametrize("speed, offset", [(0.3, 0.004), (2.0, 0.00475)])
def test_a_free_crossing_at_known_velocity_is_tracked(speed, offset):
    """The platform coasts through the locus along t_s = (0, 1) (zero torque): the encoders cannot see the
    crossing, the gyro and the dynamics do; the mode flips once, when the truth has -- also at 2 m/s,
    where the first sample past the locus is already outside the +-1 mm band (the direct-kinematics
    check must run on the new branch)."""
    start_y = Y_LOCUS + offset
    plant = FiveBarPlant(ACTUATED, (0.0, start_y), start_velocity_mps=(0.0, -speed))
    estimator = StateEstimator(ACTUATED, (0.0, start_y))
    estimator.X = plant.dyn.state_from_platform(0.0, start_y, 0.0, -speed)   # a known velocity at the start
    estimates, truths = feed(plant, estimator, 30)
    true_modes = np.array([t.assembly_mode for t in truths])
    assert np.count_nonzero(np.diff(true_modes)) == 1                      # the truth crosses once
    d_true = locus_distances(ACTUATED, np.array([truth_state(t) for t in truths]))
    modes = np.array([e.assembly_mode for e in estimates])
    outside = np.abs(d_true) > 1e-3
    assert np.array_equal(modes[outside], true_modes[outside])
    assert estimator.tracker.crossings == 1 and not any(e.ambiguous for e in estimates)
    assert estimator.consistency_failures == 0
    # the crossing speed along t_s is seen (not from qd: A t_s = 0 there)
    at_locus = int(np.argmin(np.abs(d_true)))
    assert estimates[at_locus].state[7] == pytest.approx(truths[at_locus].platform_velocity[1], abs=3e-3)
    errors = [math.hypot(e.state[2] - t.platform_position[0], e.state[3] - t.platform_position[1])
              for e, t in zip(estimates, truths)]
    assert max(errors) < 2e-5


def test_a_stop_on_the_locus_is_reported_as_ambiguous_and_never_resolved():
    plant = FiveBarPlant(ACTUATED, (0.0, Y_LOCUS))
    estimator = StateEstimator(ACTUATED, (0.0, Y_LOCUS), initial_mode=1)
    estimates, _ = feed(plant, estimator, 50)
    assert all(e.ambiguous for e in estimates[1:])
    assert estimator.tracker.ambiguous_events == 1                  # one stop, reported once
    assert estimator.tracker.crossings == 0 and {e.assembly_mode for e in estimates} == {1}


def test_a_stop_away_from_the_locus_is_not_ambiguous():
    plant = FiveBarPlant(ACTUATED, (0.0, 0.12))
    estimator = StateEstimator(ACTUATED, (0.0, 0.12))
    estimates, truths = feed(plant, estimator, 50)
    assert not any(e.ambiguous for e in estimates)
    assert {e.assembly_mode for e in estimates} == {truths[0].assembly_mode}


def test_the_tracker_flips_only_past_the_hysteresis_moving_across():
    tracker = AssemblyModeTracker(1, hysteresis_m=1e-4, stop_speed_mps=5e-3)
    tracker.update(-5e-5, 1e-6, -0.3)            # across d = 0, inside the hysteresis: no flip yet
    assert tracker.mode == 1
    tracker.update(-2e-4, 1e-6, 0.3)             # beyond it but moving back towards the locus: no flip
    assert tracker.mode == 1
    tracker.update(-2e-4, 1e-6, -0.3)
    assert tracker.mode == -1 and tracker.crossings == 1
    tracker.update(-1e-3, 1e-6, -0.3)
    assert tracker.crossings == 1 and not tracker.ambiguous


def test_the_estimate_is_consistent_with_its_covariance_in_a_controlled_run():
    """NEES of the pose (2 dof) over a run: its mean is near 2 (not overconfident, not useless)."""
    from fivebar_control.headless import simulate
    from fivebar_control.scenario import scenario_from_mapping
    scenario = scenario_from_mapping({"waypoints": [[0.0, 0.15], [0.0, 0.04]], "segment_duration_s": 0.4,
                                      "controller": "multi", "sensing": "actuated_only", "hold_s": 0.1})
    _, summary = simulate(scenario)
    assert summary["success"] and summary["estimator_crossings"] == summary["plant_crossings"] == 1
    assert 0.5 < summary["nees_pose_mean"] < 6.0
    assert summary["assembly_mode_mismatches_outside_band"] == 0


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf)])
def test_a_non_finite_sample_is_refused_with_a_reason(bad):
    estimator = StateEstimator(ACTUATED, (0.0, 0.12))
    q = estimator.X[:2]
    with pytest.raises(EstimatorError, match="non-finite"):
        estimator.step(0.0, (q[0] + bad[0], q[1] + bad[1]), (0.0, 0.0), 0.0, (0.0, 0.0))
    estimator.step(0.0, q, (0.0, 0.0), 0.0, (0.0, 0.0))
    with pytest.raises(EstimatorError, match="not after"):
        estimator.step(0.0, q, (0.0, 0.0), 0.0, (0.0, 0.0))


def test_settings_are_checked():
    with pytest.raises(EstimatorError, match="hysteresis_m"):
        EstimatorSettings(hysteresis_m=-1.0)
    with pytest.raises(EstimatorError, match="start position"):
        StateEstimator(ACTUATED, (0.0, 0.5))


def test_outside_the_band_the_estimate_keeps_to_the_direct_kinematics_of_the_tracked_branch():
    """Started with the wrong assembly mode 20 mm from the locus: the check against the direct kinematics
    of the tracked branch re-anchors the estimate there and counts it, instead of drifting silently."""
    plant = FiveBarPlant(ACTUATED, (0.0, 0.12))
    true_mode = plant.truth().assembly_mode
    estimator = StateEstimator(ACTUATED, (0.0, 0.12), initial_mode=-true_mode)
    estimates, _ = feed(plant, estimator, 5)
    assert estimator.consistency_failures >= 1 and estimator.tracker.crossings == 0
    q11, q21 = estimates[-1].state[:2]
    fx, fy = estimator.kin.forward_kinematics(q11, q21, -true_mode)
    assert math.hypot(fx - estimates[-1].state[2], fy - estimates[-1].state[3]) < 1e-5


def test_a_sample_that_would_break_the_filter_is_refused_and_the_filter_goes_on():
    """A sample whose update leaves no finite state (here a gyro reading of 1e300 rad/s, finite but absurd)
    is refused with a reason; the filter keeps its last state and takes the next sample."""
    plant = FiveBarPlant(ACTUATED, (0.0, 0.12))
    estimator = StateEstimator(ACTUATED, (0.0, 0.12))
    feed(plant, estimator, 3)
    X, periods = estimator.X, estimator.periods
    joints, _ = plant.measure()
    with pytest.raises(EstimatorError, match="not finite"):
        estimator.step(joints.stamp_s, joints.position, joints.velocity, 1e300, joints.effort)
    assert estimator.X == X and estimator.periods == periods
    estimates, truths = feed(plant, estimator, 3)
    assert math.hypot(estimates[-1].state[2] - truths[-1].platform_position[0],
                      estimates[-1].state[3] - truths[-1].platform_position[1]) < 1e-5
