"""`trajectory_generator` node: the desired platform motion for every state sample.

On each joint_states sample (stamp t) it publishes desired_motion for t (layout.DESIRED_FIELDS),
the plan's time origin being the first sample. The waypoints come from the scenario, or from the
`waypoints` parameter ([x0, y0, x1, y1, ...] in metres, the first is the start) with
`segment_duration_s` (0: the scenario's). The plan (waypoints) is latched on planned_path.
A geometry_msgs/PointStamped on `goal` adds a quintic segment (Planner.add_goal); an infeasible
goal is refused with a logged reason and the running motion is not disturbed.
"""
from __future__ import annotations

import math

import numpy as np

from fivebar_msgs_py import layout, qos, wire
from fivebar_msgs_py.convert import planned_path_msg
from fivebar_msgs_py.node_tools import InputGuard, ParameterRefused, ParameterSpec, declare_parameters, run_nodes
from geometry_msgs.msg import PointStamped, PoseArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..metrics import platform_positions
from ..planner import Planner
from ..trajectory import TrajectoryError
from .common import SCENARIO_PARAMETER, node_scenario

PARAMETERS = (
    SCENARIO_PARAMETER,
    ParameterSpec("goal_segment_duration_s", 0.4, "duration of a segment planned to a run-time goal [s]",
                  minimum=0.01, maximum=600.0),
    ParameterSpec("segment_duration_s", 0.0, "duration of each segment of `waypoints` [s] (0: the scenario's)",
                  minimum=0.0, maximum=600.0, read_only=True),
)


def waypoints_parameter(node: Node) -> list[tuple[float, float]] | None:
    """The optional `waypoints` parameter as (x, y) pairs, or None when not given."""
    value = node.declare_parameter(
        "waypoints", Parameter.Type.DOUBLE_ARRAY,
        ParameterDescriptor(description="[x0, y0, x1, y1, ...] in metres, the first is the start; "
                            "empty: the scenario's waypoints", read_only=True)).value
    if value is None or len(value) == 0:
        return None
    if len(value) % 2 or len(value) < 4:
        raise ParameterRefused(f"trajectory_generator: parameter 'waypoints' refused: need x, y pairs for at "
                               f"least two points, got {len(value)} values")
    return [(float(value[i]), float(value[i + 1])) for i in range(0, len(value), 2)]


class TrajectoryGeneratorNode(Node):
    def __init__(self, **kwargs):
        super().__init__("trajectory_generator", **kwargs)
        values = declare_parameters(self, PARAMETERS)
        scenario = node_scenario(values)
        waypoints = waypoints_parameter(self) or scenario.waypoints
        durations = values["segment_duration_s"] or scenario.segment_duration_s
        try:
            self.planner = Planner(scenario.plant_params, waypoints, durations)
        except TrajectoryError as exc:
            raise ParameterRefused(f"trajectory_generator: waypoints refused: {exc}") from None
        self.kin = scenario.trajectory().kin
        self.origin_ns = None
        self.last_stamp_ns = None
        self.last_position = None
        self.refused_goals = 0
        self.pub_desired = self.create_publisher(Float64MultiArray, layout.DESIRED_MOTION, qos.STREAM)
        self.pub_path = self.create_publisher(PoseArray, layout.PLANNED_PATH, qos.LATCHED)
        self.inputs = InputGuard(self)
        self.inputs.subscribe(JointState, layout.JOINT_STATES, self._on_state, qos.STREAM)
        self.inputs.subscribe(PointStamped, layout.GOAL, self._on_goal, qos.STREAM)
        self._publish_plan(0)

    def _publish_plan(self, stamp_ns: int) -> None:
        self.pub_path.publish(planned_path_msg(self.planner.waypoints, stamp_ns))

    def plan_time_s(self, stamp_ns: int) -> float:
        return (stamp_ns - self.origin_ns) * 1e-9

    def _on_state(self, data: bytes) -> None:
        stamp, position, _, _ = wire.decode_joint_state(data)
        if self.origin_ns is None:
            self.origin_ns = stamp
        self.last_stamp_ns = stamp
        self.last_position = position
        self.pub_desired.publish(wire.encode_desired(self.planner.sample(self.plan_time_s(stamp)), stamp))

    def _on_goal(self, data: bytes) -> None:
        msg = deserialize_message(data, PointStamped)
        goal = (msg.point.x, msg.point.y)
        try:
            if not all(math.isfinite(v) for v in goal):
                raise TrajectoryError(f"goal {list(goal)} refused: non-finite coordinate")
            if self.last_position is None:
                raise TrajectoryError(f"goal {list(goal)} refused: no joint_states received yet")
            platform = platform_positions(self.kin, np.array(self.last_position)[None, :])[0]
            piece = self.planner.add_goal(goal, self.get_parameter("goal_segment_duration_s").value,
                                          self.plan_time_s(self.last_stamp_ns), platform)
        except TrajectoryError as exc:
            self.refused_goals += 1
            self.get_logger().error(str(exc))
            return
        self.get_logger().info(f"goal ({goal[0]:.4f}, {goal[1]:.4f}) m planned from "
                               f"t = {piece.segments[0].start_time_s:.3f} s")
        self._publish_plan(self.last_stamp_ns)


def main(args=None) -> int:
    return run_nodes([TrajectoryGeneratorNode], args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
