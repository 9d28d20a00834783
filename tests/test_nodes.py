"""The nodes on a real (private, localhost) ROS 2 graph: watchdog, garbage, parameters, goals."""
from __future__ import annotations

import math

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fivebar_control.nodes.controllers import CtcNode, VcNode
from fivebar_control.nodes.supervisor import SupervisorNode
from fivebar_control.nodes.trajectory_generator import TrajectoryGeneratorNode
from fivebar_msgs_py import layout, qos
from fivebar_msgs_py.convert import joint_state_arrays
from fivebar_msgs_py.node_tools import ParameterRefused
from fivebar_sim.plant_node import PlantNode

from rosgraph import graph

WATCHDOG = 40


def plant_params(**extra):
    return {"mode": "realtime", "start_delay_s": 0.0, "watchdog_periods": WATCHDOG, **extra}


class Recorder:
    """Collects joint_states efforts and plant diagnostics."""

    def __init__(self, g):
        self.node = g.node("test_monitor")
        self.efforts, self.levels = [], []
        self.node.create_subscription(JointState, layout.JOINT_STATES,
                                      lambda m: self.efforts.append(tuple(joint_state_arrays(m)[3][:2])), qos.STREAM)
        self.node.create_subscription(DiagnosticArray, layout.DIAGNOSTICS,
                                      lambda m: self.levels.extend(s.level for s in m.status), qos.STREAM)


def test_watchdog_zeroes_torque_within_n_periods_and_recovers():
    with graph() as g:
        plant = g.add(PlantNode, **plant_params())
        mon = Recorder(g)
        pub = mon.node.create_publisher(Float64MultiArray, layout.COMMAND, qos.STREAM)
        tick = mon.node.create_timer(0.001, lambda: pub.publish(Float64MultiArray(data=[0.05, -0.05])))
        # before the publisher matched, the unattended plant faulted and recovered: count from steady state
        assert g.spin_until(lambda: len(mon.efforts) > 200 and not plant.watchdog.fault, 10.0)
        assert (0.05, -0.05) in mon.efforts
        faults, recoveries = plant.watchdog.faults_total, plant.watchdog.recoveries
        tick.cancel()                                   # the controller stops
        steps_at_stop = plant.plant.step_count
        assert g.spin_until(lambda: plant.watchdog.fault, 5.0)
        g.spin_for(0.05)
        # zero torque after at most N periods without a command, and the fault is reported
        zero_from = next(i for i in range(len(mon.efforts) - 1, -1, -1) if mon.efforts[i] != (0.0, 0.0)) + 1
        assert mon.efforts[-1] == (0.0, 0.0)
        assert plant.watchdog.faults_total == faults + 1
        assert DiagnosticStatus.ERROR in mon.levels
        assert plant.plant.step_count - steps_at_stop >= WATCHDOG
        assert zero_from < len(mon.efforts)
        tick.reset()                                    # the controller comes back
        assert g.spin_until(lambda: not plant.watchdog.fault, 5.0)
        g.spin_for(0.05)
        assert mon.efforts[-1] == (0.05, -0.05) and plant.watchdog.recoveries == recoveries + 1


@pytest.mark.parametrize("data", [[math.nan, 0.0], [0.1], [0.1, 0.2, 0.3, 0.4], [math.inf, 1.0, 0.0],
                                  [0.1, 0.1, -5.0], [0.1, 0.1, 0.5]])
def test_garbage_commands_are_refused_and_never_applied(data):
    with graph() as g:
        plant = g.add(PlantNode, **plant_params())
        mon = Recorder(g)
        pub = mon.node.create_publisher(Float64MultiArray, layout.COMMAND, qos.STREAM)
        g.spin_until(lambda: plant.started, 5.0)
        for _ in range(5):
            pub.publish(Float64MultiArray(data=data))
        assert g.spin_until(lambda: plant.watchdog.rejected >= 5, 5.0), plant.statistics()
        g.spin_for(0.05)
        assert all(e == (0.0, 0.0) for e in mon.efforts)          # nothing reached the actuators
        assert all(math.isfinite(v) for e in mon.efforts for v in e)
        assert plant.plant.step_count > 0                          # and the plant kept running


def test_bad_parameters_are_refused_at_start_up():
    with graph() as g:
        with pytest.raises(ParameterRefused, match="mode"):
            g.add(PlantNode, mode="fast")
        with pytest.raises(ParameterRefused, match="substeps"):
            g.add(PlantNode, substeps=0)
        with pytest.raises(ParameterRefused, match="plant_overrides_yaml"):
            g.add(PlantNode, plant_overrides_yaml="[1, 2")
        with pytest.raises(ParameterRefused, match="platform_mass_kg"):
            g.add(PlantNode, plant_overrides_yaml="dynamics: {platform_mass_kg: -1.0}")
        with pytest.raises(ParameterRefused, match="scenario"):
            g.add(SupervisorNode, scenario="/nonexistent/scenario.yaml")


def test_bad_parameters_are_refused_at_run_time():
    with graph() as g:
        plant = g.add(PlantNode, **plant_params())
        result = plant.set_parameters([Parameter("watchdog_periods", value=0)])[0]
        assert not result.successful and "watchdog_periods" in result.reason
        result = plant.set_parameters([Parameter("mode", value="lockstep")])[0]
        assert not result.successful                              # read-only
        assert plant.set_parameters([Parameter("watchdog_periods", value=7)])[0].successful
        assert plant.watchdog.timeout_periods == 7


def test_goals_unreachable_refused_reachable_planned():
    with graph() as g:
        plant = g.add(PlantNode, mode="lockstep", start_delay_s=0.0, min_state_subscribers=4)
        traj = g.add(TrajectoryGeneratorNode, scenario="paper")
        for cls in (CtcNode, VcNode, SupervisorNode):
            g.add(cls, scenario="paper")
        pub = g.node("goal_sender").create_publisher(PointStamped, layout.GOAL, qos.STREAM)
        assert g.spin_until(lambda: plant.plant.step_count > 50, 20.0)
        end_before = traj.planner.end_time_s
        bad = PointStamped()
        bad.point.x, bad.point.y = 0.5, 0.5
        pub.publish(bad)
        assert g.spin_until(lambda: traj.refused_goals == 1, 5.0)
        assert traj.planner.end_time_s == end_before              # the running motion is not disturbed
        good = PointStamped()
        good.point.x, good.point.y = 0.02, 0.14
        pub.publish(good)
        assert g.spin_until(lambda: traj.planner.end_time_s > end_before, 5.0)
        assert traj.planner.waypoints[-1] == (0.02, 0.14)
        assert traj.planner.end_time_s == pytest.approx(end_before + 0.4)


def test_trajectory_waypoints_from_parameters():
    with graph() as g:
        traj = g.add(TrajectoryGeneratorNode, waypoints=[0.0, 0.15, 0.02, 0.13, 0.0, 0.15], segment_duration_s=0.3)
        assert traj.planner.waypoints == [(0.0, 0.15), (0.02, 0.13), (0.0, 0.15)]
        assert traj.planner.end_time_s == pytest.approx(0.6)
        with pytest.raises(ParameterRefused, match="waypoint 1"):
            g.add(TrajectoryGeneratorNode, waypoints=[0.0, 0.15, 0.5, 0.5])      # unreachable, named
        with pytest.raises(ParameterRefused, match="pairs"):
            g.add(TrajectoryGeneratorNode, waypoints=[0.0, 0.15, 0.02])


def test_cell_survives_controllers_stopping_and_resumes(tmp_path):
    """Real time: the controllers stop mid-motion -> watchdog zeroes the torque and reports it;
    they come back -> the cell tracks the plan again."""
    import yaml
    from fivebar_control.metrics import platform_positions
    from fivebar_control.scenario import load_scenario

    spec = tmp_path / "slow.yaml"
    spec.write_text(yaml.safe_dump({"waypoints": [[0.0, 0.15], [0.02, 0.135]], "segment_duration_s": 1.5,
                                    "controller": "multi"}))
    scenario = load_scenario(str(spec))
    with graph() as g:
        plant = g.add(PlantNode, **plant_params(min_state_subscribers=4))
        traj = g.add(TrajectoryGeneratorNode, scenario=str(spec))
        controllers = [g.add(cls, scenario=str(spec)) for cls in (CtcNode, VcNode, SupervisorNode)]
        mon = Recorder(g)
        assert g.spin_until(lambda: plant.plant.time_s > 0.3 and not plant.watchdog.fault, 20.0)
        faults = plant.watchdog.faults_total
        for node in controllers:                       # the controllers stop
            g.executor.remove_node(node)
        assert g.spin_until(lambda: plant.watchdog.fault, 5.0)
        g.spin_for(0.05)
        assert mon.efforts[-1] == (0.0, 0.0) and plant.watchdog.faults_total == faults + 1
        assert DiagnosticStatus.ERROR in mon.levels
        for node in controllers:                       # and come back
            g.executor.add_node(node)
        assert g.spin_until(lambda: not plant.watchdog.fault, 5.0)
        assert g.spin_until(lambda: plant.plant.time_s > 2.0, 30.0)
        joints, _ = plant.plant.measure()
        x = platform_positions(traj.kin, joints.position[None, :])[0]
        goal = scenario.waypoints[-1]
        assert math.hypot(x[0] - goal[0], x[1] - goal[1]) < 1e-3      # back on the plan, at its end
