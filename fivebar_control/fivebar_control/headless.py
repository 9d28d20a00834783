"""The closed loop without ROS: plant, trajectory, supervisor and controllers in one process.

With ``sensing: actuated_only`` the plant reports q11, q21 only and the controllers take their state from
the estimator (fivebar_control.estimator); the run record's joint arrays then hold the plant's truth (for
the summary: the crossings and the tracking error are the robot's), and the estimation record the
estimate beside it.
"""
from __future__ import annotations

import collections

import numpy as np

from fivebar_sim.plant import FiveBarPlant

from .estimator import EstimationRecord, StateEstimator, estimation_summary
from .metrics import RunRecord, summarize
from .multi import MultiController
from .scenario import Scenario


def make_plant(scenario: Scenario) -> FiveBarPlant:
    return FiveBarPlant(scenario.plant_params, scenario.waypoints[0], control_period_s=scenario.control_period_s,
                        substeps=scenario.substeps, backend=scenario.backend)


def make_controller(scenario: Scenario) -> MultiController:
    return MultiController(scenario.model_params, scenario.gains, scenario.controller)


def make_estimator(scenario: Scenario) -> StateEstimator | None:
    """The state estimator of an ``actuated_only`` run (the controller's model, the known start pose), else None."""
    if scenario.plant_params.sensing != "actuated_only":
        return None
    return StateEstimator(scenario.model_params, scenario.waypoints[0], control_period_s=scenario.control_period_s)


def run_loop(scenario: Scenario) -> tuple[RunRecord, EstimationRecord | None]:
    """Sample, (estimate,) control, hold for one period, repeat until the trajectory and the hold are done.
    With ``pipeline_periods`` d the period from sample k holds the command of sample k - d + 1 (zero
    torque before the first), as in the cell (fivebar_sim.loop.StepScheduler)."""
    plant, controller, trajectory = make_plant(scenario), make_controller(scenario), scenario.trajectory()
    estimator = make_estimator(scenario)
    pipeline = collections.deque([(0.0, 0.0)] * (scenario.pipeline_periods - 1))
    n = int(round((trajectory.end_time_s + scenario.hold_s) / scenario.control_period_s)) + 1
    rec = RunRecord(np.empty(n), np.empty((n, 5)), np.empty((n, 5)), np.empty((n, 2)), np.empty((n, 2)),
                    np.empty((n, 3)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2)), np.empty(n))
    est_rec = EstimationRecord.empty(n) if estimator is not None else None
    for k in range(n):
        joints, imu = plant.measure()
        desired = trajectory.sample(joints.stamp_s)
        if estimator is None:
            position, velocity = joints.position, joints.velocity
            rec.joint_position[k], rec.joint_velocity[k] = position, velocity
        else:
            e = estimator.step(joints.stamp_s, joints.position, joints.velocity, imu.angular_velocity[2],
                               joints.effort)
            position, velocity = np.array(e.joint_position), np.array(e.joint_velocity)
            truth = plant.truth()
            est_rec.add(k, e, truth)
            rec.joint_position[k], rec.joint_velocity[k] = truth.joint_position, truth.joint_velocity
        out = controller.compute(position, velocity, desired)
        rec.time_s[k] = joints.stamp_s
        rec.applied_torque[k], rec.command[k] = joints.effort, out.torque
        rec.imu_acceleration[k] = imu.linear_acceleration
        rec.desired_position[k], rec.desired_velocity[k] = desired.position, desired.velocity
        rec.desired_acceleration[k], rec.sigma[k] = desired.acceleration, out.sigma
        pipeline.append(out.torque)
        plant.step(pipeline.popleft())
    if estimator is not None:
        est_rec.finish(estimator)
    return rec, est_rec


def run_scenario(scenario: Scenario) -> RunRecord:
    return run_loop(scenario)[0]


def simulate(scenario: Scenario) -> tuple[RunRecord, dict]:
    record, estimation = run_loop(scenario)
    summary = summarize(record, scenario.plant_params, scenario.planned_crossings(),
                        scenario.controller)
    if estimation is not None:
        summary.update(estimation_summary(estimation, scenario.model_params))
    return record, {"scenario": scenario.name, **summary, **scenario.summary_notes()}
