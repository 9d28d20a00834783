"""Vectorised decoding of the cell's fixed-layout CDR messages with numpy.

A CDR (XCDR1, little endian) message is a 4-byte encapsulation header then the payload; every
primitive is aligned to its size *relative to the payload start* (byte 4), strings are a uint32 length
(including the NUL) and the bytes, sequences a uint32 count then the elements (an empty sequence adds
no alignment). Padding and trailing bytes are not byte-stable between encoders (rclpy's serializer
leaves garbage in them), so they are never compared.

For a batch of messages of one type, the layout of the first message is walked once (a
:class:`Template`: offsets of the numeric fields and a mask of the "structural" bytes - lengths,
counts, string contents - that fix those offsets). Every message of the same length whose structural
bytes equal the template's shares its offsets and is decoded in one numpy gather; the others get their
own template. So joint names, frame ids and array labels are checked, not assumed.
"""
from __future__ import annotations

import dataclasses
import struct

import numpy as np
from fivebar_msgs_py import wire
from fivebar_msgs_py.convert import MessageError

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")

JOINT_STATE = "sensor_msgs/msg/JointState"
IMU = "sensor_msgs/msg/Imu"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
CLOCK = "rosgraph_msgs/msg/Clock"
#: Types whose payload starts with a std_msgs/Header (stamp at bytes 4..12).
HEADER_FIRST = {JOINT_STATE, IMU, "geometry_msgs/msg/PoseArray", "geometry_msgs/msg/PointStamped",
                "diagnostic_msgs/msg/DiagnosticArray", "geometry_msgs/msg/PoseStamped",
                "sensor_msgs/msg/Image", "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/WrenchStamped"}
FIXED_TYPES = (JOINT_STATE, IMU, FLOAT64_MULTI_ARRAY, CLOCK)


class CdrError(ValueError):
    """A message whose bytes do not follow the expected layout."""


class _Walker:
    __slots__ = ("b", "p", "mask", "n")

    def __init__(self, b: bytes):
        if len(b) < 4:
            raise CdrError("shorter than the CDR encapsulation header")
        if b[1] != 1:
            raise CdrError(f"encapsulation {b[0]:02x}{b[1]:02x} is not little-endian CDR")
        self.b, self.p, self.n = b, 4, len(b)
        self.mask = np.zeros(len(b), dtype=bool)
        self.mask[0:2] = True

    def align(self, k: int) -> None:
        r = (self.p - 4) % k
        if r:
            self.p += k - r

    def need(self, k: int) -> None:
        if self.p + k > self.n:
            raise CdrError(f"message ends at byte {self.n}, layout needs {self.p + k}")

    def u32(self) -> int:
        self.align(4)
        self.need(4)
        v = _U32.unpack_from(self.b, self.p)[0]
        self.mask[self.p:self.p + 4] = True
        self.p += 4
        return v

    def time(self) -> int:
        self.align(4)
        self.need(8)
        o = self.p
        self.p += 8
        return o

    def string(self) -> str:
        n = self.u32()
        self.need(n)
        s = bytes(self.b[self.p:self.p + n])
        self.mask[self.p:self.p + n] = True
        self.p += n
        return s[:-1].decode("utf-8", "replace") if n else ""

    def f64(self, k: int) -> int:
        if k:
            self.align(8)
        self.need(8 * k)
        o = self.p
        self.p += 8 * k
        return o


@dataclasses.dataclass
class Template:
    """Offsets (from the message start) of one layout, and its structural bytes."""

    length: int
    cols: np.ndarray       # structural byte positions
    values: np.ndarray     # their expected values
    fields: dict           # name -> (kind 'time'|'f64', offset, count)
    info: dict             # names / labels / frame_id

    def matches(self, buf: np.ndarray, offs: np.ndarray) -> np.ndarray:
        return np.all(buf[offs[:, None] + self.cols] == self.values, axis=1)


def _template(w: _Walker, fields: dict, info: dict) -> Template:
    cols = np.flatnonzero(w.mask[:w.p])
    return Template(w.n, cols, np.frombuffer(w.b, dtype=np.uint8)[cols].copy(), fields, info)


def joint_state_template(b: bytes) -> Template:
    w = _Walker(b)
    stamp = w.time()
    frame = w.string()
    names = [w.string() for _ in range(w.u32())]
    fields = {"stamp": ("time", stamp, 1)}
    for name in ("position", "velocity", "effort"):
        k = w.u32()
        fields[name] = ("f64", w.f64(k), k)
    return _template(w, fields, {"names": tuple(names), "frame_id": frame})


def imu_template(b: bytes) -> Template:
    w = _Walker(b)
    stamp = w.time()
    frame = w.string()
    o = w.f64(37)
    fields = {"stamp": ("time", stamp, 1), "orientation": ("f64", o, 4),
              "orientation_covariance": ("f64", o + 32, 9), "angular_velocity": ("f64", o + 104, 3),
              "angular_velocity_covariance": ("f64", o + 128, 9), "linear_acceleration": ("f64", o + 200, 3),
              "linear_acceleration_covariance": ("f64", o + 224, 9)}
    return _template(w, fields, {"frame_id": frame})


def multi_array_template(b: bytes) -> Template:
    w = _Walker(b)
    dims = []
    for _ in range(w.u32()):
        label = w.string()
        size, stride = w.u32(), w.u32()
        dims.append((label, size, stride))
    data_offset = w.u32()
    k = w.u32()
    fields = {"data": ("f64", w.f64(k), k)}
    return _template(w, fields, {"dims": tuple(dims), "data_offset": data_offset,
                                 "labels": tuple(dims[0][0].split(",")) if dims else ()})


def clock_template(b: bytes) -> Template:
    w = _Walker(b)
    return _template(w, {"clock": ("time", w.time(), 1)}, {})


TEMPLATES = {JOINT_STATE: joint_state_template, IMU: imu_template, FLOAT64_MULTI_ARRAY: multi_array_template,
             CLOCK: clock_template}


def gather_f64(buf: np.ndarray, offs: np.ndarray, offset: int, count: int) -> np.ndarray:
    """(n, count) float64 at ``offs + offset`` (little endian)."""
    if count == 0:
        return np.empty((offs.shape[0], 0))
    idx = offs[:, None] + (offset + np.arange(8 * count))
    return np.ascontiguousarray(buf[idx]).view("<f8").reshape(offs.shape[0], count)


def gather_time(buf: np.ndarray, offs: np.ndarray, offset: int) -> np.ndarray:
    """int64 ns of a builtin_interfaces/Time (int32 sec, uint32 nanosec) at ``offs + offset``."""
    raw = np.ascontiguousarray(buf[offs[:, None] + (offset + np.arange(8))])
    sec = raw[:, :4].copy().view("<i4").reshape(-1).astype(np.int64)
    nsec = raw[:, 4:].copy().view("<u4").reshape(-1).astype(np.int64)
    return sec * 1_000_000_000 + nsec


def group_by_template(type_name: str, buf: np.ndarray, raw: bytes, offs: np.ndarray, lens: np.ndarray,
                      cache: dict | None = None):
    """Yield (template, row indices) covering every row once; a row that does not parse: (None, [row]).

    ``cache`` (one per topic) keeps up to 64 templates per message length across batches."""
    make = TEMPLATES[type_name]
    cache = {} if cache is None else cache
    index = np.arange(offs.shape[0])
    for length in np.unique(lens).tolist():
        rows = index[lens == length]
        known = cache.setdefault(length, [])
        for t in known:
            if not rows.size:
                break
            ok = t.matches(buf, offs[rows])
            if ok.any():
                yield t, rows[ok]
                rows = rows[~ok]
        while rows.size:
            first = int(offs[rows[0]])
            try:
                t = make(raw[first:first + length])
            except (CdrError, struct.error, IndexError, ValueError):
                yield None, rows[:1]
                rows = rows[1:]
                continue
            if len(known) < 64:
                known.append(t)
            ok = t.matches(buf, offs[rows])
            ok[0] = True
            yield t, rows[ok]
            rows = rows[~ok]


# ---- cheap single-message stamps (the recorder's publish time) -----------------------------------
def header_stamp_ns(b: bytes) -> int | None:
    """Stamp of a message whose first field is a std_msgs/Header (or a Clock's time)."""
    if len(b) < 12 or b[1] != 1:
        return None
    sec, nsec = _TIME.unpack_from(b, 4)
    return sec * 1_000_000_000 + nsec


def multi_array_values(b: bytes) -> tuple[tuple[str, ...], memoryview] | None:
    """(labels of dim 0, data as float64 memoryview) of a Float64MultiArray, or None."""
    try:
        t = multi_array_template(b)
    except (CdrError, struct.error):
        return None
    _, o, k = t.fields["data"]
    return t.info["labels"], memoryview(b)[o:o + 8 * k].cast("d")


def multi_array_field(b: bytes, index: int) -> float | None:
    """Element ``index`` of a little-endian Float64MultiArray's data, or None (recorder hot path)."""
    if len(b) < 2 or b[1] != 1:
        return None
    try:
        values = wire.decode_array(b)
    except MessageError:
        return None
    return values[index] if index < len(values) else None


def stamp_field_index(labels: tuple[str, ...]) -> int | None:
    for name in ("stamp_ns", "state_stamp_ns"):
        if name in labels:
            return labels.index(name)
    return None


def source_stamp_ns(type_name: str, b: bytes, field_index: int | None = None) -> int | None:
    """The message's own stamp [ns] (header, Clock value, or the array's stamp field), or None."""
    if type_name in HEADER_FIRST or type_name == CLOCK:
        return header_stamp_ns(b)
    if type_name == FLOAT64_MULTI_ARRAY and field_index is not None:
        v = multi_array_field(b, field_index)
        if v is None or not (v == v) or v < 0 or v >= 2 ** 63 or v != int(v):
            return None
        return int(v)
    if type_name == FLOAT64_MULTI_ARRAY:
        got = multi_array_values(b)
        if got is None:
            return None
        labels, data = got
        i = stamp_field_index(labels) if field_index is None else field_index
        if i is None or i >= len(data):
            return None
        v = data[i]
        if not (v == v) or v < 0 or v > 2 ** 63:
            return None
        return int(v)
    return None
