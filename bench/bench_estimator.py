"""Speed of the state estimator (fivebar_control.estimator): one StateEstimator.step (prediction, EKF
update, locus distance, mode tracking, joint arrays for the controllers) on the samples of a paper run
with actuated-only sensing, against the goal of 50 us; the headless paper run with and without it; and
the wall time of one period of the cell's node graph in lock-step (one process, no recorder) with all
joints and with the estimator node on the path.

Run: .venv/bin/python bench/bench_estimator.py   (medians over repeats; nothing is asserted; the machine's
load moves the figures: compare rows of one run)
"""
import os
import pathlib
import statistics
import tempfile
import time

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "63")

import numpy as np

from fivebar_control.estimator import StateEstimator
from fivebar_control.headless import make_controller, make_plant, simulate
from fivebar_control.scenario import load_scenario, scenario_from_mapping

GOAL_US = 50.0
REPEATS = 5


def samples(scenario):
    """(stamp, q, qd, gyro z, applied torque) of every period of a headless actuated-only run."""
    plant, controller, trajectory = make_plant(scenario), make_controller(scenario), scenario.trajectory()
    estimator = StateEstimator(scenario.model_params, scenario.waypoints[0])
    out = []
    for _ in range(scenario.periods):
        joints, imu = plant.measure()
        e = estimator.step(joints.stamp_s, joints.position, joints.velocity, imu.angular_velocity[2], joints.effort)
        out.append((joints.stamp_s, joints.position, joints.velocity, imu.angular_velocity[2], joints.effort))
        plant.step(controller.compute(np.array(e.joint_position), np.array(e.joint_velocity),
                                      trajectory.sample(joints.stamp_s)).torque)
    return out


def bench_step(scenario, data) -> tuple[float, float]:
    """Median over repeats of the mean step time, and the p99 of single steps of the last repeat [us]."""
    means, single = [], []
    for _ in range(REPEATS):
        estimator = StateEstimator(scenario.model_params, scenario.waypoints[0])
        single = []
        t_start = time.perf_counter()
        for stamp, q, qd, gyro, tau in data:
            t0 = time.perf_counter()
            estimator.step(stamp, q, qd, gyro, tau)
            single.append(time.perf_counter() - t0)
        means.append((time.perf_counter() - t_start) / len(data) * 1e6)
    return statistics.median(means), float(np.percentile(single, 99) * 1e6)


def lockstep_period_us(scenario) -> float:
    """Wall time per period [us] of the cell's nodes (fivebar_control.cell.cell_nodes, without the recorder
    and the drawing) stepping the scenario in lock-step in this process."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from fivebar_control.cell import _import, cell_nodes, node_parameters, ros_environment
    from fivebar_msgs_py.node_tools import make_executor, spin_until
    os.environ.update(ros_environment())
    with tempfile.TemporaryDirectory() as tmp:
        params = node_parameters(scenario, "lockstep", pathlib.Path(tmp) / "unused.mcap", processes=False)
    plant_params = params["plant"]
    plant_params.update(recorder_node="", start_delay_s=0.0,
                        min_state_subscribers=plant_params["min_state_subscribers"] - 1)   # no recorder
    context = Context()
    rclpy.init(context=context, args=[])
    ex = make_executor("events", context)
    nodes = {}
    try:
        for name, (module, cls, _) in cell_nodes(scenario).items():
            if name not in ("recorder", "mechanism_publisher"):
                nodes[name] = _import(module, cls)(context=context, parameter_overrides=[
                    Parameter(k, value=v) for k, v in params[name].items()])
                ex.add_node(nodes[name])
        plant = nodes["plant"]
        spin_until(ex, context, lambda: plant.started, timeout_s=0.01)
        t0 = time.perf_counter()
        spin_until(ex, context, lambda: plant.finished, timeout_s=0.01)
        return (time.perf_counter() - t0) / plant.plant.step_count * 1e6
    finally:
        for n in nodes.values():
            n.destroy_node()
        rclpy.try_shutdown(context=context)


def main() -> None:
    paper = dict(load_scenario("paper").source)
    actuated = scenario_from_mapping({**paper, "sensing": "actuated_only"}, "paper")
    data = samples(actuated)                      # also loads the compiled kernels
    mean_us, p99_us = bench_step(actuated, data)
    print(f"estimator step, paper run ({len(data)} samples): mean {mean_us:.1f} us, p99 {p99_us:.1f} us "
          f"(goal <= {GOAL_US:.0f} us: {'met' if mean_us <= GOAL_US else 'NOT met'})")
    for name, scenario in (("all_joints", load_scenario("paper")), ("actuated_only + estimator", actuated)):
        walls = []
        for _ in range(3):
            t0 = time.perf_counter()
            _, summary = simulate(scenario)
            walls.append(time.perf_counter() - t0)
        wall = statistics.median(walls)
        print(f"headless paper, {name}: {wall:.2f} s, {summary['duration_s'] / wall:.1f}x real time, "
              f"crossings {summary['crossings_done']}/{summary['crossings_planned']}, success {summary['success']}")
    for name, scenario in (("all_joints", load_scenario("paper")), ("actuated_only + estimator node", actuated)):
        print(f"lock-step node graph, paper, {name}: {lockstep_period_us(scenario):.0f} us per period")


if __name__ == "__main__":
    main()
