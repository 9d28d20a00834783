"""The nodes on a real (private, localhost) ROS 2 graph: watchdog, garbage, parameters, goals."""
from __future__ import annotations

import math
import re

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fivebar_control.nodes.ctc_controller import CtcNode
from fivebar_control.nodes.supervisor import SupervisorNode
from fivebar_control.nodes.trajectory_generator import TrajectoryGeneratorNode
from fivebar_control.nodes.vc_controller import VcNode
from fivebar_msgs_py import layout, qos, rules
from fivebar_msgs_py.convert import command_msg, joint_state_arrays
from fivebar_msgs_py.node_tools import ParameterRefused
from fivebar_sim.plant_node import PlantNode

from rosgraph import graph

WATCHDOG = 40
TORQUE = (0.05, -0.05)


def plant_params(**extra):
    return {"mode": "realtime", "start_delay_s": 0.0, "watchdog_periods": WATCHDOG,
            "command_source": "test_monitor", **extra}


class Recorder:
    """Collects joint_states (stamp, effort) and plant diagnostics; while ``answering``, answers every
    sample with the stamped command TORQUE, as the supervisor would (the plant's command_source)."""

    def __init__(self, g, commands: bool = True):
        self.node = g.node("test_monitor")
        self.samples, self.levels = [], []
        self.answering = False
        self.last_answered = None
        self.pub = self.node.create_publisher(Float64MultiArray, layout.COMMAND, qos.STREAM) if commands else None
        self.node.create_subscription(JointState, layout.JOINT_STATES, self._on_state, qos.STREAM)
        self.node.create_subscription(DiagnosticArray, layout.DIAGNOSTICS,
                                      lambda m: self.levels.extend(s.level for s in m.status), qos.STREAM)

    @property
    def efforts(self):
        return [e for _, e in self.samples]

    def _on_state(self, msg):
        stamp, _, _, effort = joint_state_arrays(msg)
        self.samples.append((stamp, tuple(effort[:2])))
        if self.answering:
            self.pub.publish(command_msg(TORQUE, stamp))
            self.last_answered = stamp


def test_watchdog_zeroes_torque_after_n_periods_and_recovers():
    """Lock-step: each period without an answer is one missed period, so the count is exact."""
    with graph() as g:
        plant = g.add(PlantNode, **plant_params(mode="lockstep", lockstep_wait_s=0.002))
        mon = Recorder(g)
        mon.answering = True
        assert g.spin_until(lambda: len(mon.samples) > 100 and not plant.watchdog.fault, 10.0)
        assert mon.efforts[-1] == TORQUE
        faults, recoveries = plant.watchdog.faults_total, plant.watchdog.recoveries
        mon.answering = False                           # the controller stops
        stopped_at = mon.last_answered
        assert g.spin_until(lambda: plant.watchdog.fault and len(mon.samples) > 0
                            and mon.samples[-1][0] > stopped_at + (WATCHDOG + 5) * 10**6, 10.0)
        g.spin_for(0.05)
        after = [e for stamp, e in mon.samples if stamp > stopped_at]
        held = next(i for i, e in enumerate(after) if e == (0.0, 0.0))
        # the last command is held for the N unanswered periods, then the torque is zero and stays zero
        assert WATCHDOG - 1 <= held <= WATCHDOG + 1, held
        assert all(e == TORQUE for e in after[:held]) and all(e == (0.0, 0.0) for e in after[held:])
        assert plant.watchdog.faults_total == faults + 1
        assert g.spin_until(lambda: DiagnosticStatus.ERROR in mon.levels, 3.0)     # the fault is reported
        mon.answering = True                            # the controller comes back
        assert g.spin_until(lambda: not plant.watchdog.fault and mon.efforts[-1] == TORQUE, 5.0)
        assert plant.watchdog.recoveries == recoveries + 1


@pytest.mark.parametrize("data", [[math.nan, 0.0], [0.1], [0.1, 0.2, 0.3, 0.4], [math.inf, 1.0, 0.0],
                                  [0.1, 0.1, -5.0], [0.1, 0.1, 0.5]])
def test_garbage_commands_are_refused_and_never_applied(data):
    with graph() as g:
        plant = g.add(PlantNode, **plant_params())
        mon = Recorder(g)
        g.spin_until(lambda: plant.started, 5.0)
        for _ in range(5):
            mon.pub.publish(Float64MultiArray(data=data))
        assert g.spin_until(lambda: plant.watchdog.rejected >= 5, 5.0), plant.statistics()
        g.spin_for(0.05)
        assert all(e == (0.0, 0.0) for e in mon.efforts)          # nothing reached the actuators
        assert all(math.isfinite(v) for e in mon.efforts for v in e)
        assert g.spin_until(lambda: plant.plant.step_count > 10, 5.0)   # and the plant kept running
        assert all(e == (0.0, 0.0) for e in mon.efforts)          # on zero torque


def test_bad_parameters_are_refused_at_start_up():
    with graph() as g:
        with pytest.raises(ParameterRefused, match="mode"):
            g.add(PlantNode, mode="fast")
        with pytest.raises(ParameterRefused, match="substeps"):
            g.add(PlantNode, substeps=0)
        with pytest.raises(ParameterRefused, match="stop_time_s"):      # a run that would never step
            g.add(PlantNode, stop_time_s=0.0)
        with pytest.raises(ParameterRefused, match="stop_time_s"):
            g.add(TrajectoryGeneratorNode, stop_time_s=0.0)
        with pytest.raises(ParameterRefused, match="plant_overrides_yaml"):
            g.add(PlantNode, plant_overrides_yaml="[1, 2")
        with pytest.raises(ParameterRefused, match="platform_mass_kg"):
            g.add(PlantNode, plant_overrides_yaml="dynamics: {platform_mass_kg: -1.0}")
        with pytest.raises(ParameterRefused, match="epsilon"):
            g.add(SupervisorNode, epsilon=0.7)
        with pytest.raises(ParameterRefused, match="kd"):
            g.add(CtcNode, kd=-1.0)
        with pytest.raises(ParameterRefused, match=r"model\.dynamics\.platform_mass_kg"):
            g.add(VcNode, **{"model.dynamics.platform_mass_kg": -0.1})
        with pytest.raises(ParameterRefused, match=r"model_error\.mass_scale"):
            g.add(SupervisorNode, **{"model_error.mass_scale": 0.0})


def test_bad_parameters_are_refused_at_run_time():
    with graph() as g:
        plant = g.add(PlantNode, **plant_params())
        result = plant.set_parameters([Parameter("watchdog_periods", value=0)])[0]
        assert not result.successful and "watchdog_periods" in result.reason
        result = plant.set_parameters([Parameter("mode", value="lockstep")])[0]
        assert not result.successful                              # read-only
        assert plant.set_parameters([Parameter("watchdog_periods", value=7)])[0].successful
        assert plant.watchdog.timeout_periods == 7


BAD_GOALS = [
    ((0.5, 0.5), "unreachable|out of reach"),
    ((0.0, 0.0845), "Type 2 locus"),                       # 1/cond(A) ~ 1e-4: the locus itself
    ((0.0, 0.1), "VC band"),                               # 1/cond(A) = 0.17 < 2 eps + margin
    ((0.0, -0.1), "outside the working mode's workspace"),  # behind the base line
    ((math.nan, 0.1), "must be a number"),
]


def test_goals_refused_with_the_reason_reachable_planned():
    with graph() as g:
        plant = g.add(PlantNode, mode="lockstep", start_delay_s=0.0, min_state_subscribers=4)
        traj = g.add(TrajectoryGeneratorNode)              # the defaults: the paper's plan
        for cls in (CtcNode, VcNode, SupervisorNode):
            g.add(cls)
        pub = g.node("goal_sender").create_publisher(PointStamped, layout.GOAL, qos.STREAM)
        assert g.spin_until(lambda: plant.plant.step_count > 50, 20.0)
        end_before = traj.planner.end_time_s
        for i, (goal, reason) in enumerate(BAD_GOALS):
            bad = PointStamped()
            bad.point.x, bad.point.y = goal
            pub.publish(bad)
            assert g.spin_until(lambda: traj.refused_goals == i + 1, 5.0), goal
            assert re.search(reason, traj.last_refusal), traj.last_refusal
            assert traj.planner.end_time_s == end_before          # the running motion is not disturbed
        good = PointStamped()
        good.point.x, good.point.y = 0.02, 0.14
        pub.publish(good)
        assert g.spin_until(lambda: traj.planner.end_time_s > end_before, 5.0)
        assert traj.planner.waypoints[-1] == (0.02, 0.14)
        assert traj.planner.end_time_s == pytest.approx(end_before + 0.4)


def test_trajectory_waypoints_from_parameters():
    with graph() as g:
        traj = g.add(TrajectoryGeneratorNode, waypoints=[0.0, 0.15, 0.02, 0.13, 0.0, 0.15],
                     segment_duration_s=[0.3])
        assert traj.planner.waypoints == [(0.0, 0.15), (0.02, 0.13), (0.0, 0.15)]
        assert traj.planner.end_time_s == pytest.approx(0.6)
        traj = g.add(TrajectoryGeneratorNode, waypoints=[0.0, 0.15, 0.02, 0.13, 0.0, 0.15],
                     segment_duration_s=[0.3, 0.5])                      # one per segment
        assert traj.planner.end_time_s == pytest.approx(0.8)
        with pytest.raises(ParameterRefused, match=r"segment_duration_s: 3 durations given for 2 segments"):
            g.add(TrajectoryGeneratorNode, waypoints=[0.0, 0.15, 0.02, 0.13, 0.0, 0.15],
                  segment_duration_s=[0.3, 0.3, 0.3])
        with pytest.raises(ParameterRefused, match=r"segment_duration_s\[1\]: must be a number in"):
            g.add(TrajectoryGeneratorNode, waypoints=[0.0, 0.15, 0.02, 0.13, 0.0, 0.15],
                  segment_duration_s=[0.3, 0.0])
        with pytest.raises(ParameterRefused, match="waypoint 1"):
            g.add(TrajectoryGeneratorNode, waypoints=[0.0, 0.15, 0.5, 0.5])      # unreachable, named
        with pytest.raises(ParameterRefused, match="pairs"):
            g.add(TrajectoryGeneratorNode, waypoints=[0.0, 0.15, 0.02])


def test_cell_survives_controllers_stopping_and_resumes():
    """Real time: the controllers die mid-motion -> the watchdog zeroes the torque and reports it; they
    are started again (as the cell's supervision respawns them) -> the cell tracks the plan again."""
    from fivebar_control.metrics import platform_positions
    from fivebar_control.node_parameters import scenario_parameters
    from fivebar_control.scenario import scenario_from_mapping

    # a 5 ms period: the in-process chain answers on time even on a loaded machine (the watchdog clears
    # on answers that arrive in time only)
    scenario = scenario_from_mapping({"waypoints": [[0.0, 0.15], [0.02, 0.135]], "segment_duration_s": 1.5,
                                      "controller": "multi", "control_period_s": 0.005, "substeps": 10})
    params = scenario_parameters(scenario)
    kinds = (CtcNode, VcNode, SupervisorNode)
    with graph() as g:
        plant = g.add(PlantNode, **plant_params(min_state_subscribers=4, command_source="supervisor",
                                                control_period_s=scenario.control_period_s, substeps=10))
        # the plant here has no stop time: the desired motion is published for as long as it runs
        traj = g.add(TrajectoryGeneratorNode, **{**params["trajectory_generator"], "stop_time_s": rules.NO_STOP_TIME_S})
        # as in a real-time cell (cell.realtime_parameters): samples too old to answer in time are skipped
        controllers = [g.add(cls, **params[cls.node_name], answer_deadline_s=scenario.control_period_s)
                       for cls in kinds]
        mon = Recorder(g, commands=False)
        assert g.spin_until(lambda: plant.plant.time_s > 0.3 and not plant.watchdog.fault, 20.0)
        faults = plant.watchdog.faults_total
        for node in controllers:                       # the controllers die
            g.executor.remove_node(node)
            node.destroy_node()
        assert g.spin_until(lambda: plant.watchdog.fault, 5.0)
        g.spin_for(0.05)
        assert mon.efforts[-1] == (0.0, 0.0) and plant.watchdog.faults_total == faults + 1
        assert g.spin_until(lambda: DiagnosticStatus.ERROR in mon.levels, 3.0)     # the fault is reported
        for cls in kinds:                              # and are started again
            g.add(cls, **params[cls.node_name], answer_deadline_s=scenario.control_period_s)
        assert g.spin_until(lambda: not plant.watchdog.fault, 5.0)
        assert plant.watchdog.recoveries >= 1
        assert g.spin_until(lambda: plant.plant.time_s > 2.0, 30.0)
        joints, _ = plant.plant.measure()
        x = platform_positions(traj.kin, joints.position[None, :])[0]
        goal = scenario.waypoints[-1]
        assert math.hypot(x[0] - goal[0], x[1] - goal[1]) < 1e-3      # back on the plan, at its end
