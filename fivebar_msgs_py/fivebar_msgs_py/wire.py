"""The cell's one CDR codec (no rclpy): the nodes' hot messages, the bag tools' decoding.

Format: plain CDR (XCDR1, the encapsulation rmw_fastrtps uses): a 4-byte encapsulation header
(``00 01`` little endian, ``00 00`` big endian) then the payload; every primitive is aligned to its size
relative to the payload start (byte 4); a string is a uint32 length (including the NUL) and the bytes;
a sequence a uint32 count then the elements; a fixed array only the elements.

* :class:`CdrReader` walks a message field by field (either byte order) and can record the
  "structural" byte spans (lengths, counts, string contents) that fix the offsets of the numeric
  fields: the bag reader (``fivebar_control.bag.cdr``) builds its vectorised templates from them.
* The per-period JointState, Float64MultiArray and Clock of the cell: fixed-layout encoders and decoders,
  several times cheaper than rclpy's (de)serialization into Python message objects; the values are
  validated exactly as in :mod:`.convert`.
* :func:`decode_message` decodes any type from its ``ros2msg`` definition text (what an MCAP schema
  record holds) into nested dicts: the bag tools read plans, goals and diagnostics with it.

Malformed bytes raise :class:`.convert.MessageError`.
"""
from __future__ import annotations

import dataclasses
import functools
import re
import struct

from . import convert
from .convert import MessageError
from .layout import (ACTUATED_JOINT_NAMES, COMMAND_FIELDS, DESIRED_FIELDS, JOINT_NAMES, SUPERVISOR_FIELDS,
                     IMU_FRAME, WORLD_FRAME, array_stamp)

_LE = b"\x00\x01\x00\x00"          # CDR_LE encapsulation
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")      # builtin_interfaces/Time, Duration


# ---- reading ------------------------------------------------------------------------------------
class CdrReader:
    """A cursor over one serialized message; every read checks the bounds (MessageError)."""

    __slots__ = ("data", "pos", "end", "order", "spans")

    def __init__(self, data, *, record_structure: bool = False):
        if len(data) < 4:
            raise MessageError(f"{len(data)} bytes: shorter than the 4-byte CDR encapsulation header")
        if data[0] != 0 or data[1] not in (0, 1):
            raise MessageError(f"encapsulation {bytes(data[:2]).hex()} is not plain CDR (0000 or 0001)")
        self.data, self.pos, self.end = data, 4, len(data)
        self.order = "<" if data[1] == 1 else ">"
        self.spans: list[tuple[int, int]] | None = [(0, 2)] if record_structure else None

    @property
    def little_endian(self) -> bool:
        return self.order == "<"

    def align(self, k: int) -> None:
        r = (self.pos - 4) % k
        if r:
            self.pos += k - r

    def take(self, k: int) -> int:
        """Offset of the next ``k`` bytes (consumed)."""
        if k < 0 or self.pos + k > self.end:
            raise MessageError(f"message ends at byte {self.end}, its layout needs {self.pos + k}")
        o = self.pos
        self.pos += k
        return o

    def _structural(self, o: int, k: int) -> None:
        if self.spans is not None and k:
            self.spans.append((o, o + k))

    def u32(self) -> int:
        """A length or count (structural)."""
        self.align(4)
        o = self.take(4)
        self._structural(o, 4)
        return struct.unpack_from(self.order + "I", self.data, o)[0]

    def raw_string(self) -> bytes:
        """A string's bytes without the NUL (structural)."""
        n = self.u32()
        o = self.take(n)
        self._structural(o, n)
        return bytes(self.data[o:o + n - 1]) if n else b""

    def string(self) -> str:
        return self.raw_string().decode("utf-8", "replace")

    def block(self, size: int, count: int) -> int:
        """Offset of ``count`` primitives of ``size`` bytes (aligned unless empty)."""
        if count:
            self.align(size)
        return self.take(size * count)

    def time(self) -> int:
        """Offset of a builtin_interfaces/Time (int32 sec, uint32 nanosec)."""
        self.align(4)
        return self.take(8)

    def unpack(self, code: str, size: int, count: int = 1) -> tuple:
        o = self.block(size, count)
        return struct.unpack_from(f"{self.order}{count}{code}", self.data, o)

    def doubles(self, what: str) -> tuple[float, ...]:
        """A float64 sequence (count then values)."""
        count = self.u32()
        if 8 * count > self.end - self.pos:
            raise MessageError(f"{what}: truncated message ({count} values announced)")
        return self.unpack("d", 8, count)

    def stamp_ns(self) -> int:
        sec, nsec = struct.unpack_from(self.order + "iI", self.data, self.time())
        return sec * 1_000_000_000 + nsec


# ---- writing (the constant parts of the fixed layouts) -------------------------------------------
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


# ---- JointState ---------------------------------------------------------------------------------
def _joint_state_layout(names: tuple[str, ...] = JOINT_NAMES):
    """Constant blocks between the variable fields of a cell JointState (``names``, frame WORLD_FRAME)."""
    n = len(names)
    w = _Writer()
    w.buf += b"\x00" * 8                      # stamp
    w.string(WORLD_FRAME)
    w.u32(n)
    for name in names:
        w.string(name)
    cuts = [8]
    for _ in range(3):                         # position, velocity, effort
        w.u32(n)
        w.align(8)
        cuts.append(len(w.buf))
        w.buf += b"\x00" * (8 * n)
    payload = bytes(w.buf)
    blocks = [payload[cuts[0]:cuts[1]], payload[cuts[1] + 8 * n:cuts[2]], payload[cuts[2] + 8 * n:cuts[3]]]
    fmt = "<iI" + "".join(f"{len(b)}s{n}d" for b in blocks)
    return struct.Struct(fmt), blocks


_JS_STRUCT, _JS_BLOCKS = _joint_state_layout()
_JS_SIZE, _JS_CONST = 4 + _JS_STRUCT.size, tuple(_JS_BLOCKS)
_NAMES = tuple(n.encode() for n in JOINT_NAMES)
_JOINT_FIELDS = ("position", "velocity", "effort")


def encode_joint_state(stamp_ns: int, position, velocity, effort) -> bytes:
    """Serialized JointState, as :func:`convert.joint_state_msg` (effort: the two applied torques)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    b1, b2, b3 = _JS_BLOCKS
    return _LE + _JS_STRUCT.pack(sec, nsec, b1, *map(float, position), b2, *map(float, velocity), b3,
                                 float(effort[0]), float(effort[1]), 0.0, 0.0, 0.0)


def _fixed_joint_state(data: bytes, size: int, fixed: struct.Struct, constant: tuple, n: int):
    """(stamp_ns, position, velocity, effort) of bytes in the fixed layout of :func:`_joint_state_layout`
    for ``n`` joints (one unpack; values checked finite), or None for bytes in any other layout."""
    if len(data) != size or data[:4] != _LE:
        return None
    v = fixed.unpack_from(data, 4)
    # sec, nsec, block, n positions, block, n velocities, block, n efforts
    if (v[2], v[3 + n], v[4 + 2 * n]) != constant:
        return None
    fields = (v[3:3 + n], v[4 + n:4 + 2 * n], v[5 + 2 * n:5 + 3 * n])
    for field, values in zip(_JOINT_FIELDS, fields):
        convert.check_finite(values, f"joint_states.{field}")
    return (array_stamp(v[0] * 1_000_000_000 + v[1]), *fields)


def _joint_state_head(data: bytes) -> tuple[CdrReader, int, tuple[bytes, ...]]:
    """A JointState in any layout, walked to its values: (cursor, stamp [ns], joint names as bytes)."""
    r = CdrReader(data)
    stamp = r.stamp_ns()
    r.raw_string()                                       # frame_id
    return r, stamp, tuple(r.raw_string() for _ in range(r.u32()))


def decode_joint_state(data: bytes):
    """(stamp_ns, position[5], velocity[5], effort[5]) in JOINT_NAMES order, validated as
    :func:`convert.joint_state_arrays` (joints in another order are reordered).

    The bytes of :func:`encode_joint_state` are read with one struct unpack; anything else is walked."""
    fast = _fixed_joint_state(data, _JS_SIZE, _JS_STRUCT, _JS_CONST, len(JOINT_NAMES))
    if fast is not None:
        return fast
    r, stamp, names = _joint_state_head(data)
    if names == _NAMES:
        order = None
    elif sorted(names) == sorted(_NAMES):
        order = [names.index(n) for n in _NAMES]
    else:
        raise MessageError(f"joint_states: joints {[n.decode('utf-8', 'replace') for n in names]} "
                           f"are not the cell's {list(JOINT_NAMES)}")
    fields = []
    for field in _JOINT_FIELDS:
        values = r.doubles(f"joint_states.{field}")
        if len(values) != len(JOINT_NAMES):
            raise MessageError(f"joint_states.{field}: {len(values)} values for {len(JOINT_NAMES)} joints")
        convert.check_finite(values, f"joint_states.{field}")
        fields.append(values if order is None else tuple(values[i] for i in order))
    return array_stamp(stamp), fields[0], fields[1], fields[2]


_AJS_STRUCT, _AJS_BLOCKS = _joint_state_layout(ACTUATED_JOINT_NAMES)
_AJS_SIZE, _AJS_CONST = 4 + _AJS_STRUCT.size, tuple(_AJS_BLOCKS)


def encode_actuated_joint_state(stamp_ns: int, position, velocity, effort) -> bytes:
    """Serialized JointState of the actuated joints only (ACTUATED_JOINT_NAMES: sensors.sensing actuated_only)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    b1, b2, b3 = _AJS_BLOCKS
    return _LE + _AJS_STRUCT.pack(sec, nsec, b1, float(position[0]), float(position[1]), b2, float(velocity[0]),
                                  float(velocity[1]), b3, float(effort[0]), float(effort[1]))


def decode_actuated_joint_state(data: bytes):
    """(stamp_ns, position[2], velocity[2], effort[2]) of q11, q21 from any JointState that has them (the
    bytes of :func:`encode_actuated_joint_state` with one unpack, others walked), validated."""
    fast = _fixed_joint_state(data, _AJS_SIZE, _AJS_STRUCT, _AJS_CONST, len(ACTUATED_JOINT_NAMES))
    if fast is not None:
        return fast
    r, stamp, names = _joint_state_head(data)
    try:
        order = [names.index(n.encode()) for n in ACTUATED_JOINT_NAMES]
    except ValueError:
        raise MessageError(f"joint_states: joints {[n.decode('utf-8', 'replace') for n in names]} lack the "
                           f"actuated {list(ACTUATED_JOINT_NAMES)}") from None
    fields = []
    for field in _JOINT_FIELDS:
        values = r.doubles(f"joint_states.{field}")
        if len(values) != len(names):
            raise MessageError(f"joint_states.{field}: {len(values)} values for {len(names)} joints")
        picked = tuple(values[i] for i in order)
        convert.check_finite(picked, f"joint_states.{field}")
        fields.append(picked)
    return array_stamp(stamp), fields[0], fields[1], fields[2]


def decode_diagnostic_levels(data: bytes) -> tuple[tuple[str, int], ...]:
    """(name, level) of each status of a diagnostic_msgs/DiagnosticArray, its messages and values skipped
    (a listener that only watches a level need not build ~50 key-value objects)."""
    r = CdrReader(data)
    r.time()
    r.raw_string()                                  # header.frame_id
    out = []
    for _ in range(r.u32()):
        level = r.data[r.take(1)]
        name = r.string()
        r.raw_string()                              # message
        r.raw_string()                              # hardware_id
        r.pos = _skip_strings(r, 2 * r.u32())       # values: key, value
        out.append((name, level))
    return tuple(out)


def encode_diagnostic_array(stamp_ns: int, statuses) -> bytes:
    """Serialized diagnostic_msgs/DiagnosticArray (header frame_id ''), as rclpy serializes it:
    ``statuses`` of (level, name, message, hardware_id, values), ``level`` an int or a DiagnosticStatus
    constant (bytes), ``values`` (key, value) string pairs. Measured for the plant's report (one status, 45
    values): ~0.1 ms, against ~0.8 ms to build the rclpy message objects and serialize them."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    w = _Writer()
    w.buf += _STAMP.pack(sec, nsec)
    w.string("")
    w.u32(len(statuses))
    for level, name, message, hardware_id, values in statuses:
        w.buf.append(level if isinstance(level, int) else level[0])
        w.string(name)
        w.string(message)
        w.string(hardware_id)
        w.u32(len(values))
        for key, value in values:
            w.string(key)
            w.string(value)
    return _LE + bytes(w.buf)


def _skip_strings(r: CdrReader, count: int) -> int:
    """Offset after ``count`` consecutive CDR strings from the cursor (bounds checked)."""
    data, pos, end, unpack = r.data, r.pos, r.end, struct.Struct(r.order + "I").unpack_from
    for _ in range(count):
        pos += -(pos - 4) % 4
        if pos + 4 > end:
            raise MessageError(f"message ends at byte {end}, its layout needs {pos + 4}")
        pos += 4 + unpack(data, pos)[0]
    if pos > end:
        raise MessageError(f"message ends at byte {end}, its layout needs {pos}")
    return pos


@functools.lru_cache(maxsize=16)
def _imu_layout(accel_std: float, gyro_std: float) -> tuple[bytes, struct.Struct, tuple, tuple]:
    """(frame_id bytes, the 37 float64 block's Struct, its constant head and covariance parts)."""
    w = _Writer()
    w.buf += b"\x00" * 8                                  # stamp
    w.string(IMU_FRAME)
    w.align(8)                                           # then float64s only
    def cov(std):
        return (std * std, 0.0, 0.0, 0.0, std * std, 0.0, 0.0, 0.0, std * std)
    head = (0.0, 0.0, 0.0, 1.0, -1.0) + (0.0,) * 8         # orientation (identity, unused), covariance[0] = -1
    return bytes(w.buf[8:]), struct.Struct("<37d"), head, (cov(gyro_std), cov(accel_std))


def encode_imu(stamp_ns: int, linear_acceleration, angular_velocity, accel_std: float, gyro_std: float) -> bytes:
    """sensor_msgs/Imu as CDR: the IMU at A13 (frame layout.IMU_FRAME), no orientation (covariance[0] = -1),
    diagonal covariances of the given noise std; decodes as rclpy's serialization of convert.imu_msg."""
    frame, block, head, (gyro_cov, accel_cov) = _imu_layout(float(accel_std), float(gyro_std))
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    w, a = angular_velocity, linear_acceleration
    return (_LE + struct.pack("<iI", sec, nsec) + frame +
            block.pack(*head, float(w[0]), float(w[1]), float(w[2]), *gyro_cov, float(a[0]), float(a[1]), float(a[2]),
                       *accel_cov))


def decode_imu(data: bytes):
    """(stamp_ns, angular_velocity[3] [rad/s], linear_acceleration[3] [m/s^2]) of a sensor_msgs/Imu, validated."""
    r = CdrReader(data)
    stamp = r.stamp_ns()
    r.raw_string()                                       # frame_id
    values = r.unpack("d", 8, 4 + 9 + 3 + 9 + 3)       # orientation, its covariance, rate, its covariance, accel
    rate, accel = values[13:16], values[25:28]
    convert.check_finite(rate, "imu.angular_velocity")
    convert.check_finite(accel, "imu.linear_acceleration")
    return array_stamp(stamp), rate, accel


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


def read_array_layout(r: CdrReader) -> tuple[tuple[tuple[str, int, int], ...], int]:
    """(dims (label, size, stride), data_offset) of a Float64MultiArray at the reader's position."""
    dims = tuple((r.string(), r.u32(), r.u32()) for _ in range(r.u32()))
    return dims, r.u32()


#: The cell's own array layouts by message size: [(struct, constant block)], read with one unpack.
_KNOWN_ARRAYS: dict[int, list[tuple[struct.Struct, bytes]]] = {}
for _fields_of_array in (COMMAND_FIELDS, DESIRED_FIELDS, SUPERVISOR_FIELDS):
    _st, _block = _array_layout(_fields_of_array)
    _KNOWN_ARRAYS.setdefault(_st.size, []).append((_st, _block))


def decode_array(data: bytes) -> tuple[float, ...]:
    """The ``data`` of a serialized Float64MultiArray (any layout labels, either byte order)."""
    for st, block in _KNOWN_ARRAYS.get(len(data), ()):
        v = st.unpack_from(data)
        if v[0] == _LE and v[1] == block:
            return v[2:]
    r = CdrReader(data)
    read_array_layout(r)
    return r.doubles("Float64MultiArray")


def encode_command(torque, state_stamp_ns: int) -> bytes:
    """Serialized :func:`convert.command_msg`."""
    return encode_array(convert.command_row(torque, state_stamp_ns), COMMAND_FIELDS)


def encode_desired(desired, stamp_ns: int) -> bytes:
    """Serialized :func:`convert.desired_msg`."""
    return encode_array(convert.desired_row(desired, stamp_ns), DESIRED_FIELDS)


def encode_supervisor(inverse_condition: float, sigma: float, state_stamp_ns: int) -> bytes:
    """Serialized :func:`convert.supervisor_msg`."""
    return encode_array(convert.supervisor_row(inverse_condition, sigma, state_stamp_ns), SUPERVISOR_FIELDS)


# ---- Clock --------------------------------------------------------------------------------------
_CLOCK = struct.Struct("<4siI")


def encode_clock(stamp_ns: int) -> bytes:
    """Serialized rosgraph_msgs/Clock holding ``stamp_ns`` [ns]."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return _CLOCK.pack(_LE, sec, nsec)


# ---- visualization_msgs/MarkerArray (the drawing) -------------------------------------------------
@dataclasses.dataclass(frozen=True)
class MarkerData:
    """One visualization_msgs/Marker as the cell draws it (plane z = 0, identity orientation):
    ``points`` and ``colours`` packed by :func:`pack_points` and :func:`pack_colours`; every field not
    named here keeps its message default (lifetime 0, not frame-locked, no texture, uv, text or mesh)."""

    ns: str
    type: int
    action: int
    scale: tuple[float, float, float]
    colour: tuple[float, float, float, float]
    position: tuple[float, float] = (0.0, 0.0)
    points: bytes = b""
    colours: bytes = b""
    id: int = 0


def pack_points(xys) -> bytes:
    """geometry_msgs/Point elements (x, y, 0) of the (x, y) pairs [m], as a Marker's ``points`` holds them."""
    flat = [c for x, y in xys for c in (float(x), float(y), 0.0)]
    return struct.pack(f"<{len(flat)}d", *flat)


def pack_colours(rgbas) -> bytes:
    """std_msgs/ColorRGBA elements of the (r, g, b, a) tuples, as a Marker's ``colors`` holds them."""
    flat = [float(c) for rgba in rgbas for c in rgba]
    return struct.pack(f"<{len(flat)}f", *flat)


_MARKER_HEAD = struct.Struct("<iii")                 # id, type, action
_MARKER_POSE = struct.Struct("<10d4fiI?")            # position, orientation, scale, color, lifetime, frame_locked
#: texture_resource '', texture (stamp 0, frame_id '', format '', no data), no uv_coordinates, text '',
#: mesh_resource '', mesh_file ('', no data), mesh_use_embedded_materials false (from a 4-aligned offset).
_MARKER_TAIL = (_U32.pack(1) + b"\x00\x00\x00\x00" + b"\x00" * 8 + (_U32.pack(1) + b"\x00\x00\x00\x00") * 2
                + _U32.pack(0) * 2 + (_U32.pack(1) + b"\x00\x00\x00\x00") * 3 + _U32.pack(0) + b"\x00")


def encode_marker_array(stamp_ns: int, frame_id: str, markers) -> bytes:
    """Serialized visualization_msgs/MarkerArray of :class:`MarkerData`, every header stamped ``stamp_ns``
    [ns] in ``frame_id``: the bytes rclpy's serialize_message gives for the same message, at a fraction
    of its cost (a frame of the drawing: ~0.5 ms through message objects)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    w = _Writer()
    w.u32(len(markers))
    for m in markers:
        w.align(4)
        w.buf += _STAMP.pack(sec, nsec)
        w.string(frame_id)
        w.string(m.ns)
        w.align(4)
        w.buf += _MARKER_HEAD.pack(m.id, m.type, m.action)
        w.align(8)
        w.buf += _MARKER_POSE.pack(m.position[0], m.position[1], 0.0, 0.0, 0.0, 0.0, 1.0, *m.scale, *m.colour,
                                   0, 0, False)
        w.u32(len(m.points) // 24)
        if m.points:
            w.align(8)
            w.buf += m.points
        w.u32(len(m.colours) // 16)
        w.buf += m.colours
        w.align(4)
        w.buf += _MARKER_TAIL
    return _LE + bytes(w.buf)


# ---- any type, from its ros2msg definition -------------------------------------------------------
#: struct code and size of each primitive (bool/byte/char as uint8, as CDR stores them).
PRIMITIVES = {"bool": ("?", 1), "byte": ("B", 1), "char": ("B", 1), "octet": ("B", 1), "uint8": ("B", 1),
              "int8": ("b", 1), "int16": ("h", 2), "uint16": ("H", 2), "int32": ("i", 4), "uint32": ("I", 4),
              "float32": ("f", 4), "int64": ("q", 8), "uint64": ("Q", 8), "float64": ("d", 8)}
_SEPARATOR = re.compile(r"^={10,}\s*$", re.M)
_FIELD = re.compile(r"^([A-Za-z_][\w/]*)(?:<=\d+)?(?:\[(<=)?(\d*)\])?\s+([A-Za-z_]\w*)(\s*=)?")


@dataclasses.dataclass(frozen=True)
class Field:
    name: str
    type: str                 # a PRIMITIVES key, 'string', or 'pkg/Type'
    length: int | None        # fixed array length, or None
    sequence: bool            # a (bounded or unbounded) sequence


def _full_type(base: str, pkg: str) -> str:
    if base in PRIMITIVES or base in ("string", "wstring"):
        return base
    if base == "Header":
        return "std_msgs/Header"
    parts = base.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    return base if len(parts) == 2 else f"{pkg}/{base}"


def _fields(text: str, pkg: str) -> tuple[Field, ...]:
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        m = _FIELD.match(line)
        if not m or m.group(5):          # not a field, or a constant
            continue
        base, bounded, length, name = m.group(1), m.group(2), m.group(3), m.group(4)
        array = "[" in line.split()[0]
        out.append(Field(name, _full_type(base, pkg), int(length) if array and length and not bounded else None,
                         array and (bounded is not None or not length)))
    return tuple(out)


_BUILTIN = {"builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
            "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec\n"}


@functools.lru_cache(maxsize=256)
def parse_definition(type_name: str, text: str) -> dict[str, tuple[Field, ...]]:
    """{'pkg/Type': fields} of a ``ros2msg`` definition (the type, then ``MSG: pkg/Type`` blocks)."""
    root = _full_type(type_name, "")
    types = {}
    for i, block in enumerate(_SEPARATOR.split(text)):
        name = root
        if i:
            head, _, block = block.lstrip("\n").partition("\n")
            if not head.startswith("MSG: "):
                raise MessageError(f"{type_name}: definition block {i} does not start with 'MSG: pkg/Type'")
            name = _full_type(head[5:].strip(), "")
        types[name] = _fields(block, name.split("/")[0])
    for name, builtin in _BUILTIN.items():
        types.setdefault(name, _fields(builtin, "builtin_interfaces"))
    return types


def _value(r: CdrReader, f: Field, types: dict, count: int | None = None):
    if f.type in PRIMITIVES:
        code, size = PRIMITIVES[f.type]
        return r.unpack(code, size)[0] if count is None else list(r.unpack(code, size, count))
    if count is not None:
        one = dataclasses.replace(f, length=None, sequence=False)
        return [_value(r, one, types) for _ in range(count)]
    if f.type == "string":
        return r.string()
    if f.type == "wstring":
        raise MessageError(f"{f.name}: wstring fields are not supported")
    fields = types.get(f.type)
    if fields is None:
        raise MessageError(f"{f.name}: no definition of {f.type} in the schema")
    return _struct(r, fields, types)


def _struct(r: CdrReader, fields: tuple[Field, ...], types: dict) -> dict:
    out = {}
    for f in fields:
        if f.sequence:
            n = r.u32()
            if n > r.end - r.pos:
                raise MessageError(f"{f.name}: {n} elements announced, {r.end - r.pos} bytes left")
            out[f.name] = _value(r, f, types, n)
        else:
            out[f.name] = _value(r, f, types, f.length)
    return out


def decode_message(type_name: str, definition: str, data: bytes) -> dict:
    """Nested dicts of one serialized message of ``type_name`` ('pkg/msg/Type') from its definition."""
    types = parse_definition(type_name, definition)
    fields = types.get(_full_type(type_name, ""))
    if fields is None:
        raise MessageError(f"{type_name}: not in its definition text")
    try:
        return _struct(CdrReader(data), fields, types)
    except (struct.error, RecursionError) as exc:
        raise MessageError(f"{type_name}: malformed message ({exc})") from None
