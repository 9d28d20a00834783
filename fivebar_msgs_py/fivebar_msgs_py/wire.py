"""Serialized (CDR) form of the cell's hot messages: the per-period JointState and Float64MultiArray.

The nodes subscribe to these topics with ``raw=True`` and publish bytes: decoding the few fixed
fields directly is several times cheaper than rclpy's deserialization into Python message objects,
and it is most of the per-period cost of the cell. Format: XCDR1 little-endian (the encapsulation
rmw_fastrtps uses), alignment relative to the payload after the 4-byte encapsulation header. Anything
else (big-endian, other joint names or order) goes through rclpy's deserializer; the values are
validated exactly as in :mod:`.convert`.
"""
from __future__ import annotations

import struct

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from . import convert
from .convert import MessageError
from .layout import COMMAND_FIELDS, DESIRED_FIELDS, JOINT_NAMES, SUPERVISOR_FIELDS, WORLD_FRAME, array_stamp

_LE = b"\x00\x01\x00\x00"          # CDR_LE encapsulation
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


class _Writer:
    """Builds the constant parts of a CDR payload (alignment relative to the payload start)."""

    def __init__(self):
        self.buf = bytearray()

    def align(self, n: int) -> None:
        self.buf += b"\x00" * (-len(self.buf) % n)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += _U32.pack(v)

    def string(self, s: str) -> None:
        raw = s.encode() + b"\x00"
        self.u32(len(raw))
        self.buf += raw


def _align(offset: int, n: int) -> int:
    """Offset (from the start of the data, header included) aligned within the payload."""
    return offset + (-(offset - 4) % n)


def _doubles(data: bytes, o: int, what: str) -> tuple[tuple[float, ...], int]:
    o = _align(o, 4)
    (count,) = _U32.unpack_from(data, o)
    o = _align(o + 4, 8) if count else o + 4
    if o + 8 * count > len(data):
        raise MessageError(f"{what}: truncated message")
    return struct.unpack_from(f"<{count}d", data, o), o + 8 * count


def _string(data: bytes, o: int) -> tuple[bytes, int]:
    o = _align(o, 4)
    (n,) = _U32.unpack_from(data, o)
    return data[o + 4:o + 3 + n], o + 4 + n


# ---- JointState ---------------------------------------------------------------------------------
def _joint_state_layout():
    """Constant blocks between the variable fields of a cell JointState (5 joints, frame WORLD_FRAME)."""
    w = _Writer()
    w.buf += b"\x00" * 8                      # stamp
    w.string(WORLD_FRAME)
    w.u32(len(JOINT_NAMES))
    for name in JOINT_NAMES:
        w.string(name)
    cuts = [8]
    for _ in range(3):                         # position, velocity, effort
        w.u32(len(JOINT_NAMES))
        w.align(8)
        cuts.append(len(w.buf))
        w.buf += b"\x00" * (8 * len(JOINT_NAMES))
    payload = bytes(w.buf)
    blocks = [payload[cuts[0]:cuts[1]], payload[cuts[1] + 40:cuts[2]], payload[cuts[2] + 40:cuts[3]]]
    fmt = "<iI" + "".join(f"{len(b)}s5d" for b in blocks)
    return struct.Struct(fmt), blocks


_JS_STRUCT, _JS_BLOCKS = _joint_state_layout()
_NAMES = tuple(n.encode() for n in JOINT_NAMES)


def encode_joint_state(stamp_ns: int, position, velocity, effort) -> bytes:
    """Serialized JointState, as :func:`convert.joint_state_msg` (effort: the two applied torques)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    b1, b2, b3 = _JS_BLOCKS
    return _LE + _JS_STRUCT.pack(sec, nsec, b1, *map(float, position), b2, *map(float, velocity), b3,
                                 float(effort[0]), float(effort[1]), 0.0, 0.0, 0.0)


def decode_joint_state(data: bytes):
    """(stamp_ns, position[5], velocity[5], effort[5]) as :func:`convert.joint_state_arrays`."""
    if data[:2] != _LE[:2]:
        return convert.joint_state_arrays(deserialize_message(data, JointState))
    try:
        sec, nsec = _STAMP.unpack_from(data, 4)
        _, o = _string(data, 12)
        o = _align(o, 4)
        (count,) = _U32.unpack_from(data, o)
        o += 4
        names = []
        for _ in range(count):
            name, o = _string(data, o)
            names.append(name)
        if tuple(names) != _NAMES:
            return convert.joint_state_arrays(deserialize_message(data, JointState))
        fields = []
        for field in ("position", "velocity", "effort"):
            values, o = _doubles(data, o, f"joint_states.{field}")
            if len(values) != len(JOINT_NAMES):
                raise MessageError(f"joint_states.{field}: {len(values)} values for {len(JOINT_NAMES)} joints")
            convert.check_finite(values, f"joint_states.{field}")
            fields.append(values)
    except struct.error as exc:
        raise MessageError(f"joint_states: malformed message ({exc})") from None
    return array_stamp(sec * 1_000_000_000 + nsec), fields[0], fields[1], fields[2]


# ---- Float64MultiArray --------------------------------------------------------------------------
_ARRAY_LAYOUTS: dict[tuple[str, ...], tuple[struct.Struct, bytes]] = {}


def _array_layout(fields: tuple[str, ...]) -> tuple[struct.Struct, bytes]:
    """(struct of the whole message, its constant layout block) for arrays labelled with ``fields``."""
    cached = _ARRAY_LAYOUTS.get(fields)
    if cached is None:
        w = _Writer()
        w.u32(1)                                  # one dimension, labelled with the field names
        w.string(",".join(fields))
        w.u32(len(fields))
        w.u32(len(fields))
        w.u32(0)                                  # data_offset
        w.u32(len(fields))
        w.align(8)
        cached = _ARRAY_LAYOUTS[fields] = (struct.Struct(f"<4s{len(w.buf)}s{len(fields)}d"), bytes(w.buf))
    return cached


def encode_array(values, fields: tuple[str, ...]) -> bytes:
    """Serialized Float64MultiArray with the layout of :func:`convert._array_msg`."""
    st, block = _array_layout(fields)
    return st.pack(_LE, block, *map(float, values))


def decode_array(data: bytes) -> tuple[float, ...]:
    """The ``data`` of a serialized Float64MultiArray (any layout labels)."""
    if data[:2] != _LE[:2]:
        from std_msgs.msg import Float64MultiArray
        return tuple(deserialize_message(data, Float64MultiArray).data)
    try:
        (ndims,) = _U32.unpack_from(data, 4)
        o = 8
        for _ in range(ndims):
            _, o = _string(data, o)
            o = _align(o, 4) + 8                  # size, stride
        o = _align(o, 4) + 4                      # data_offset
        values, _ = _doubles(data, o, "Float64MultiArray")
    except struct.error as exc:
        raise MessageError(f"Float64MultiArray: malformed message ({exc})") from None
    return values


def encode_command(torque, state_stamp_ns: int) -> bytes:
    """Serialized :func:`convert.command_msg`."""
    return encode_array(convert.command_row(torque, state_stamp_ns), COMMAND_FIELDS)


def encode_desired(desired, stamp_ns: int) -> bytes:
    """Serialized :func:`convert.desired_msg`."""
    return encode_array(convert.desired_row(desired, stamp_ns), DESIRED_FIELDS)


def encode_supervisor(inverse_condition: float, sigma: float, state_stamp_ns: int) -> bytes:
    """Serialized :func:`convert.supervisor_msg`."""
    return encode_array(convert.supervisor_row(inverse_condition, sigma, state_stamp_ns), SUPERVISOR_FIELDS)
