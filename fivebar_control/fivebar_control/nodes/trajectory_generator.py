"""`trajectory_generator` node: the desired platform motion for every state sample.

The desired motion is a function of time only, so it is published one period ahead: on each
joint_states sample (stamp t) it publishes desired_motion (layout.DESIRED_FIELDS) for the next sample,
t + `control_period_s` (and for t itself first when t was not announced: the first sample, or one after
the plant skipped periods), none beyond `stop_time_s`. The controllers then find it waiting and the
chain of each period is plant -> controllers -> supervisor -> plant. The plan's time origin is the
first sample. The plan is planned with the controller's model
(model.*, model_error.*) through the `waypoints` parameter ([x0, y0, x1, y1, ...] in metres, the first
is the start) with `segment_duration_s` (one value for every segment, or one per segment); it is
latched on planned_path. A geometry_msgs/PointStamped on `goal` adds a quintic segment
(Planner.add_goal); a goal that is infeasible or that goals.goal_problem refuses (outside the
working mode's workspace, on the Type 2 locus or in the VC band of the supervisor's `epsilon`) is
refused with a logged reason and the running motion is not disturbed. While the plant's `diagnostics`
report a watchdog fault the desired motion holds the measured pose; when it clears, the rest of the plan
is re-planned from the measured pose (fivebar_control.replan.Recovery), and a finite run is extended by
the time lost: the plant `plant_node` gets `stop_time_s` + the re-plan's delay (a parameter call; at most
twice the planned stop time), so the run still ends at the plan's end, every planned crossing done.
"""
from __future__ import annotations

from fivebar_msgs_py import layout, qos, rules, wire
from fivebar_msgs_py.convert import planned_path_msg
from fivebar_msgs_py.layout import array_stamp
from fivebar_msgs_py.node_tools import (InputGuard, Output, ParameterRefused, ParameterSpec, PathLogger, declare_parameters,
                                        run_nodes)
from fivebar_sim.kinematics import FiveBarKinematics
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..goals import goal_problem
from ..planner import Planner
from ..replan import Recovery
from ..scenario import ScenarioError, check_segment_durations, check_waypoints
from ..trajectory import TrajectoryError
from .common import MODEL_PARAMETERS, PAPER_DEFAULTS, STATE_TOPIC, node_model

_DEFAULTS = PAPER_DEFAULTS["trajectory_generator"]
#: Re-plans extend a finite run to at most this multiple of its planned stop time.
MAX_RUN_EXTENSION = 2.0
PARAMETERS = (
    ParameterSpec("waypoints", _DEFAULTS["waypoints"], "[x0, y0, x1, y1, ...] in metres, the first is the start",
                  read_only=True),
    ParameterSpec("segment_duration_s", _DEFAULTS["segment_duration_s"],
                  "duration of each segment of `waypoints` [s]: one value for all, or one per segment",
                  read_only=True),
    ParameterSpec.from_rule(rules.SEGMENT_DURATION_S, 0.4, "goal_segment_duration_s",
                            "duration of a segment planned to a run-time goal [s]"),
    ParameterSpec.from_rule(rules.EPSILON, _DEFAULTS["epsilon"], description="the supervisor's eps (eq. 47): "
                            "goals at rest in its VC band, 1/cond(A) < 2 eps + margin, are refused"),
    ParameterSpec.from_rule(rules.CONTROL_PERIOD_S, 1e-3, read_only=True),
    ParameterSpec.from_rule(rules.STOP_TIME_S, rules.NO_STOP_TIME_S, read_only=True),
    ParameterSpec("plant_node", "plant", "the plant whose stop_time_s a re-plan extends by the time lost "
                  "('' = none)", read_only=True),
    STATE_TOPIC,
) + MODEL_PARAMETERS


def plan_parameters(values: dict) -> tuple[tuple, tuple]:
    """(waypoints as (x, y) pairs, one duration per segment) from the parameter values; ScenarioError
    (the scenario's own rules for both keys) when refused."""
    flat = list(values["waypoints"])
    if len(flat) % 2:
        raise ScenarioError(f"waypoints: need x, y pairs, got {len(flat)} values")
    waypoints = check_waypoints([flat[i:i + 2] for i in range(0, len(flat), 2)])
    durations = list(values["segment_duration_s"])
    return waypoints, check_segment_durations(durations[0] if len(durations) == 1 else durations,
                                              len(waypoints) - 1)


class TrajectoryGeneratorNode(Node):
    node_name = "trajectory_generator"

    def __init__(self, **kwargs):
        super().__init__(self.node_name, **kwargs)
        values = declare_parameters(self, PARAMETERS)
        model = node_model(self, values)
        try:
            self.planner = Planner(model, *plan_parameters(values))
        except (ScenarioError, TrajectoryError) as exc:
            raise ParameterRefused(f"trajectory_generator: waypoints refused: {exc}") from None
        self.kin = FiveBarKinematics(model)
        self.recovery = Recovery(self.planner)
        self.period_ns = int(round(values["control_period_s"] * 1e9))
        self.stop_time_s = self.planned_stop_time_s = values["stop_time_s"]
        self._plant_parameters = AsyncParameterClient(self, values["plant_node"]) if values["plant_node"] else None
        self.next_stamp_ns = None       # the stamp announced ahead
        self.origin_ns = None
        self.last_stamp_ns = None
        self.last_position = None
        self.refused_goals = 0
        self.last_refusal = ""
        self.pub_desired = Output(self, Float64MultiArray, layout.DESIRED_MOTION, qos.STREAM_PUBLISHER)
        self.pub_path = self.create_publisher(PoseArray, layout.PLANNED_PATH, qos.LATCHED)
        self.log = PathLogger(self)
        self.inputs = InputGuard(self)
        self.inputs.subscribe(JointState, values[STATE_TOPIC.name], self._on_state, qos.STREAM)
        self.inputs.subscribe(PointStamped, layout.GOAL, self._on_goal, qos.STREAM)
        self.inputs.subscribe(DiagnosticArray, layout.DIAGNOSTICS, self._on_diagnostics, qos.STREAM)
        self._publish_plan(0)

    def _publish_plan(self, stamp_ns: int) -> None:
        self.pub_path.publish(planned_path_msg(self.planner.waypoints, stamp_ns))

    def period_index(self, stamp_ns: int) -> int:
        """k of the plant's sample stamp origin + k period (exact although an array stamp is rounded)."""
        return round((stamp_ns - self.origin_ns) / self.period_ns)

    def plan_time_s(self, stamp_ns: int) -> float:
        return self.period_index(stamp_ns) * self.period_ns * 1e-9

    def _on_state(self, data: bytes) -> None:
        stamp, position, _, _ = wire.decode_joint_state(data)
        if self.origin_ns is None:
            self.origin_ns = stamp
        self.last_stamp_ns = stamp
        self.last_position = position
        if self.recovery.holding:
            self.recovery.observe(self.platform_position())
        if stamp != self.next_stamp_ns:
            self.pub_desired.publish(wire.encode_desired(self.recovery.sample(self.plan_time_s(stamp)), stamp))
        # the plant's stamps are origin + k period, the origin exact in a float64 (array_stamp): the next
        # one as the controllers will decode it
        k = self.period_index(stamp)
        self.next_stamp_ns = array_stamp(self.origin_ns + (k + 1) * self.period_ns)
        t_next = (k + 1) * self.period_ns * 1e-9
        if t_next < self.stop_time_s + 0.5 * self.period_ns * 1e-9:
            self.pub_desired.publish(wire.encode_desired(self.recovery.sample(t_next), self.next_stamp_ns))

    def platform_position(self) -> tuple[float, float]:
        """The platform (x, y) [m] of the last joint_states sample (both chains, as metrics.platform_positions;
        on floats: it runs on every sample of a watchdog fault's hold, ~45 us cheaper than one numpy row)."""
        q11, q21, q12, q22 = (float(v) for v in self.last_position[:4])
        x, y, _, _, _ = self.kin.platform_from_chains(q11, q12, q21, q22)
        return x, y

    def _on_diagnostics(self, data: bytes) -> None:
        """The plant's watchdog state ('fivebar plant' ERROR: torque zeroed): hold, then re-plan."""
        for name, level in wire.decode_diagnostic_levels(data):
            if name != layout.PLANT_STATUS or self.last_position is None:
                continue
            t_s = self.plan_time_s(self.last_stamp_ns)
            if level == DiagnosticStatus.ERROR[0]:
                if not self.recovery.holding:
                    self.log("warning", "fault", lambda: f"watchdog fault at t = {t_s:.3f} s: holding the measured pose")
                self.recovery.fault(t_s, self.platform_position())
            elif self.recovery.holding:
                join = self.recovery.clear(t_s, self.platform_position())
                self.log("info", "clear", lambda: f"watchdog fault cleared at t = {t_s:.3f} s: re-planned"
                         + (f" ({join.duration_s:.3f} s to {join.end})" if join else ""))
                self._extend_run()

    def _extend_run(self) -> None:
        """A finite run ends at the re-planned plan's end: stop_time_s + the delay, here and at the plant;
        at most twice the planned stop time (a storm of faults ends the run rather than keep it going)."""
        end = min(self.planned_stop_time_s + self.recovery.delay_s, MAX_RUN_EXTENSION * self.planned_stop_time_s)
        if self.planned_stop_time_s >= rules.NO_STOP_TIME_S or end <= self.stop_time_s:
            return
        self.stop_time_s = end
        if self._plant_parameters is not None:
            self._plant_parameters.set_parameters([Parameter("stop_time_s", Parameter.Type.DOUBLE, self.stop_time_s)])

    def _on_goal(self, data: bytes) -> None:
        msg = deserialize_message(data, PointStamped)
        goal = (msg.point.x, msg.point.y)
        try:
            reason = goal_problem(self.kin, goal, self.get_parameter("epsilon").value)
            if reason:
                raise TrajectoryError(f"goal {list(goal)} refused: {reason}")
            if self.last_position is None:
                raise TrajectoryError(f"goal {list(goal)} refused: no joint_states received yet")
            platform = self.platform_position()
            piece = self.planner.add_goal(goal, self.get_parameter("goal_segment_duration_s").value,
                                          self.plan_time_s(self.last_stamp_ns), platform)
        except TrajectoryError as exc:
            self.refused_goals += 1
            self.last_refusal = str(exc)
            self.get_logger().error(self.last_refusal)
            return
        self.get_logger().info(f"goal ({goal[0]:.4f}, {goal[1]:.4f}) m planned from "
                               f"t = {piece.segments[0].start_time_s:.3f} s")
        self._publish_plan(self.last_stamp_ns)


def main(args=None) -> int:
    return run_nodes([TrajectoryGeneratorNode], args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
