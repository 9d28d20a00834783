"""The closed loop without ROS: plant, trajectory, supervisor and controllers in one process."""
from __future__ import annotations

import collections

import numpy as np

from fivebar_sim.plant import FiveBarPlant

from .metrics import RunRecord, summarize
from .multi import MultiController
from .scenario import Scenario


def make_plant(scenario: Scenario) -> FiveBarPlant:
    return FiveBarPlant(scenario.plant_params, scenario.waypoints[0], control_period_s=scenario.control_period_s,
                        substeps=scenario.substeps, backend=scenario.backend)


def make_controller(scenario: Scenario) -> MultiController:
    return MultiController(scenario.model_params, scenario.gains, scenario.controller)


def run_scenario(scenario: Scenario) -> RunRecord:
    """Sample, control, hold for one period, repeat until the trajectory and the hold are done.
    With ``pipeline_periods`` d the period from sample k holds the command of sample k - d + 1 (zero
    torque before the first), as in the cell (fivebar_sim.loop.StepScheduler)."""
    plant, controller, trajectory = make_plant(scenario), make_controller(scenario), scenario.trajectory()
    pipeline = collections.deque([(0.0, 0.0)] * (scenario.pipeline_periods - 1))
    n = int(round((trajectory.end_time_s + scenario.hold_s) / scenario.control_period_s)) + 1
    rec = RunRecord(np.empty(n), np.empty((n, 5)), np.empty((n, 5)), np.empty((n, 2)), np.empty((n, 2)),
                    np.empty((n, 3)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2)), np.empty(n))
    for k in range(n):
        joints, imu = plant.measure()
        desired = trajectory.sample(joints.stamp_s)
        out = controller.compute(joints.position, joints.velocity, desired)
        rec.time_s[k] = joints.stamp_s
        rec.joint_position[k], rec.joint_velocity[k] = joints.position, joints.velocity
        rec.applied_torque[k], rec.command[k] = joints.effort, out.torque
        rec.imu_acceleration[k] = imu.linear_acceleration
        rec.desired_position[k], rec.desired_velocity[k] = desired.position, desired.velocity
        rec.desired_acceleration[k], rec.sigma[k] = desired.acceleration, out.sigma
        pipeline.append(out.torque)
        plant.step(pipeline.popleft())
    return rec


def simulate(scenario: Scenario) -> tuple[RunRecord, dict]:
    record = run_scenario(scenario)
    summary = summarize(record, scenario.plant_params, scenario.planned_crossings(),
                        scenario.controller)
    return record, {"scenario": scenario.name, **summary}
