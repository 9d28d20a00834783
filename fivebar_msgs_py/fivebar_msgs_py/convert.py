"""numpy <-> message conversions with validation. Bad messages raise :class:`MessageError`."""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .layout import COMMAND_FIELDS, array_stamp, DESIRED_FIELDS, IMU_FRAME, JOINT_NAMES, SUPERVISOR_FIELDS, WORLD_FRAME


class MessageError(ValueError):
    """A message that breaks the cell's contract. ``reason`` classes it for the refusal counters of
    :class:`.node_tools.InputGuard`: 'undecodable' (bytes that are not the type's CDR), 'size',
    'names', 'non_finite', 'stamp', 'stale' (real time: too old to answer in time)."""

    def __init__(self, text: str, reason: str = "undecodable"):
        super().__init__(text)
        self.reason = reason


def time_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    ns = int(ns)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def check_finite(values, what: str):
    """``values`` unchanged, or MessageError naming ``what`` if one is not finite."""
    if not all(map(math.isfinite, values)):
        raise MessageError(f"{what}: non-finite value in {list(values)}", "non_finite")
    return values


# ---- joint states -------------------------------------------------------------------------------
def joint_state_msg(stamp_ns: int, position, velocity, effort) -> JointState:
    """JointState in JOINT_NAMES order; ``effort`` holds the two applied actuator torques."""
    msg = JointState()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.name = list(JOINT_NAMES)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(effort[0]), float(effort[1]), 0.0, 0.0, 0.0]
    return msg


def joint_state_arrays(msg: JointState) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(stamp_ns, position[5], velocity[5], effort[5]) in JOINT_NAMES order, validated.

    stamp_ns is :func:`layout.array_stamp` of the header stamp, so it matches the stamps of the
    array messages (commands, desired motion) computed from this sample."""
    names = list(msg.name)
    if names != list(JOINT_NAMES):
        if sorted(names) != sorted(JOINT_NAMES):
            raise MessageError(f"joint_states: joints {names} are not the cell's {list(JOINT_NAMES)}", "names")
        order = [names.index(n) for n in JOINT_NAMES]
    else:
        order = None
    out = []
    for field in ("position", "velocity", "effort"):
        values = getattr(msg, field)
        if len(values) != len(JOINT_NAMES):
            raise MessageError(f"joint_states.{field}: {len(values)} values for {len(JOINT_NAMES)} joints", "size")
        check_finite(values, f"joint_states.{field}")
        values = np.array(values, dtype=float)
        out.append(values if order is None else values[order])
    return array_stamp(time_to_ns(msg.header.stamp)), out[0], out[1], out[2]


# ---- IMU --------------------------------------------------------------------------------------
_COVARIANCES: dict[float, np.ndarray] = {}


def _diagonal_covariance(std: float) -> np.ndarray:
    cov = _COVARIANCES.get(std)
    if cov is None:
        cov = _COVARIANCES[std] = np.diag([std * std] * 3).reshape(9)
    return cov


def imu_msg(stamp_ns: int, linear_acceleration, angular_velocity, accel_std: float, gyro_std: float) -> Imu:
    msg = Imu()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = IMU_FRAME
    msg.orientation_covariance[0] = -1.0   # no orientation estimate
    a, w = linear_acceleration, angular_velocity
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = float(a[0]), float(a[1]), float(a[2])
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = float(w[0]), float(w[1]), float(w[2])
    msg.linear_acceleration_covariance = _diagonal_covariance(accel_std)
    msg.angular_velocity_covariance = _diagonal_covariance(gyro_std)
    return msg


# ---- Float64MultiArray payloads ------------------------------------------------------------------
_LAYOUTS: dict[tuple[str, ...], list] = {}


def _array_msg(values, fields: tuple[str, ...]) -> Float64MultiArray:
    dims = _LAYOUTS.get(fields)
    if dims is None:
        dims = _LAYOUTS[fields] = [MultiArrayDimension(label=",".join(fields), size=len(fields), stride=len(fields))]
    msg = Float64MultiArray()
    msg.layout.dim = dims
    msg.data = [float(v) for v in values]
    return msg


def command_row(torque, state_stamp_ns: int) -> tuple:
    """The values of a command array (layout.COMMAND_FIELDS)."""
    return (torque[0], torque[1], state_stamp_ns)


def command_msg(torque, state_stamp_ns: int) -> Float64MultiArray:
    """A torque command (or candidate) answering the joint_states sample stamped state_stamp_ns.

    Candidates may be non-finite (the CTC exactly on the Type 2 locus); the supervisor decides."""
    return _array_msg(command_row(torque, state_stamp_ns), COMMAND_FIELDS)


def command_fields(data, *, allow_non_finite: bool = False) -> tuple[tuple[float, float], int | None]:
    """((tau_q11, tau_q21) [N m], state_stamp_ns or None for a bare 2-value command) from the array's values."""
    if len(data) not in (2, len(COMMAND_FIELDS)):
        raise MessageError(f"command: expected 2 torques (+ state stamp), got {len(data)} values", "size")
    tau = (float(data[0]), float(data[1]))
    if not allow_non_finite and not (math.isfinite(tau[0]) and math.isfinite(tau[1])):
        raise MessageError(f"command: non-finite torque {list(tau)}", "non_finite")
    if len(data) == 2:
        return tau, None
    stamp = data[2]
    if not math.isfinite(stamp) or stamp < 0 or stamp != int(stamp):
        raise MessageError(f"command: state_stamp_ns must be a non-negative integer, got {stamp!r}", "stamp")
    return tau, int(stamp)


def desired_row(desired, stamp_ns: int) -> tuple:
    """The values of a desired_motion array (layout.DESIRED_FIELDS); ``desired`` has position, velocity,
    acceleration, path_point, path_tangent, segment_index."""
    d = desired
    return (*d.position, *d.velocity, *d.acceleration, *d.path_point, *d.path_tangent, d.segment_index, stamp_ns)


def desired_msg(desired, stamp_ns: int) -> Float64MultiArray:
    return _array_msg(desired_row(desired, stamp_ns), DESIRED_FIELDS)


def desired_values(v) -> tuple[tuple, tuple, tuple, tuple, tuple, int, int]:
    """(position, velocity, acceleration, path_point, path_tangent, segment_index, stamp_ns) from the values."""
    if len(v) != len(DESIRED_FIELDS):
        raise MessageError(f"desired_motion: expected {len(DESIRED_FIELDS)} values, got {len(v)}", "size")
    check_finite(v, "desired_motion")
    return ((v[0], v[1]), (v[2], v[3]), (v[4], v[5]), (v[6], v[7]), (v[8], v[9]), int(v[10]), int(v[11]))


def supervisor_row(inverse_condition: float, sigma: float, state_stamp_ns: int) -> tuple:
    """The values of a supervisor/status array (layout.SUPERVISOR_FIELDS)."""
    return (inverse_condition, sigma, state_stamp_ns)


def supervisor_msg(inverse_condition: float, sigma: float, state_stamp_ns: int) -> Float64MultiArray:
    return _array_msg(supervisor_row(inverse_condition, sigma, state_stamp_ns), SUPERVISOR_FIELDS)


# ---- plan ---------------------------------------------------------------------------------------
def planned_path_msg(waypoints, stamp_ns: int) -> PoseArray:
    msg = PoseArray()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = WORLD_FRAME
    for x, y in waypoints:
        pose = Pose()
        pose.position.x, pose.position.y = float(x), float(y)
        pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def planned_path_waypoints(msg: PoseArray) -> list[tuple[float, float]]:
    return [(p.position.x, p.position.y) for p in msg.poses]
