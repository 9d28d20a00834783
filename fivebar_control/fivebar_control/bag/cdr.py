"""Vectorised decoding of the cell's fixed-layout CDR messages with numpy (the walk: :mod:`fivebar_msgs_py.wire`).

For a batch of messages of one type, the layout of the first message is walked once with
:class:`fivebar_msgs_py.wire.CdrReader` (a :class:`Template`: offsets of the numeric fields and the
"structural" bytes - lengths, counts, string contents - that fix those offsets). Every message of the
same length whose structural bytes equal the template's shares its offsets and is decoded in one numpy
gather; the others get their own template. So joint names, frame ids and array labels are checked, not
assumed. Padding and trailing bytes are not byte-stable between encoders (rclpy's serializer leaves
garbage in them), so they are never compared. Only little-endian messages are gathered (the others
are rows that do not parse).
"""
from __future__ import annotations

import dataclasses
import struct

import numpy as np
from fivebar_msgs_py import wire
from fivebar_msgs_py.convert import MessageError

JOINT_STATE = "sensor_msgs/msg/JointState"
IMU = "sensor_msgs/msg/Imu"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
CLOCK = "rosgraph_msgs/msg/Clock"
#: Types whose payload starts with a std_msgs/Header (stamp at bytes 4..12).
HEADER_FIRST = {JOINT_STATE, IMU, "geometry_msgs/msg/PoseArray", "geometry_msgs/msg/PointStamped",
                "diagnostic_msgs/msg/DiagnosticArray", "geometry_msgs/msg/PoseStamped",
                "sensor_msgs/msg/Image", "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/WrenchStamped"}

#: Types that are a sequence of header-first messages, stamped by their first element.
SEQUENCE_OF_HEADER_FIRST = {"visualization_msgs/msg/MarkerArray"}


def _reader(b: bytes) -> wire.CdrReader:
    r = wire.CdrReader(b, record_structure=True)
    if not r.little_endian:
        raise MessageError("big-endian CDR is walked, not gathered")
    return r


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


def _template(r: wire.CdrReader, fields: dict, info: dict) -> Template:
    cols = np.concatenate([np.arange(a, b) for a, b in r.spans]) if r.spans else np.empty(0, np.int64)
    return Template(r.end, cols, np.frombuffer(r.data, dtype=np.uint8)[cols].copy(), fields, info)


def joint_state_template(b: bytes) -> Template:
    r = _reader(b)
    stamp = r.time()
    frame = r.string()
    names = [r.string() for _ in range(r.u32())]
    fields = {"stamp": ("time", stamp, 1)}
    for name in ("position", "velocity", "effort"):
        k = r.u32()
        fields[name] = ("f64", r.block(8, k), k)
    return _template(r, fields, {"names": tuple(names), "frame_id": frame})


def imu_template(b: bytes) -> Template:
    r = _reader(b)
    stamp = r.time()
    frame = r.string()
    o = r.block(8, 37)
    fields = {"stamp": ("time", stamp, 1), "orientation": ("f64", o, 4),
              "orientation_covariance": ("f64", o + 32, 9), "angular_velocity": ("f64", o + 104, 3),
              "angular_velocity_covariance": ("f64", o + 128, 9), "linear_acceleration": ("f64", o + 200, 3),
              "linear_acceleration_covariance": ("f64", o + 224, 9)}
    return _template(r, fields, {"frame_id": frame})


def multi_array_template(b: bytes) -> Template:
    r = _reader(b)
    dims, data_offset = wire.read_array_layout(r)
    k = r.u32()
    fields = {"data": ("f64", r.block(8, k), k)}
    return _template(r, fields, {"dims": dims, "data_offset": data_offset,
                                 "labels": tuple(dims[0][0].split(",")) if dims else ()})


def clock_template(b: bytes) -> Template:
    r = _reader(b)
    return _template(r, {"clock": ("time", r.time(), 1)}, {})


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
            except (MessageError, struct.error, IndexError):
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
    try:
        return wire.CdrReader(b).stamp_ns()
    except MessageError:
        return None


def first_element_stamp_ns(b: bytes) -> int | None:
    """Stamp of the first element of a message that is one sequence of header-first messages (a
    MarkerArray: every marker of a frame carries the frame's stamp), or None when it is empty."""
    try:
        r = wire.CdrReader(b)
        return r.stamp_ns() if r.u32() else None
    except MessageError:
        return None


def multi_array_values(b: bytes) -> tuple[tuple[str, ...], tuple[float, ...]] | None:
    """(labels of dim 0, data) of a Float64MultiArray, or None."""
    try:
        r = wire.CdrReader(b)
        dims, _ = wire.read_array_layout(r)
        return (tuple(dims[0][0].split(",")) if dims else ()), r.doubles("Float64MultiArray")
    except MessageError:
        return None


def stamp_field_index(labels: tuple[str, ...]) -> int | None:
    for name in ("stamp_ns", "state_stamp_ns"):
        if name in labels:
            return labels.index(name)
    return None


def _stamp_value(v: float) -> int | None:
    """An array's stamp field as ns, or None unless it is a non-negative integer below 2**63."""
    return int(v) if v == v and 0 <= v < 2 ** 63 and v == int(v) else None


def source_stamp_ns(type_name: str, b: bytes, field_index: int | None = None) -> int | None:
    """The message's own stamp [ns] (header, Clock value, or the array's stamp field), or None.

    ``field_index``: position of the stamp in an array's data (the recorder's hot path: one decode);
    without it, the array's labels name the field (stamp_ns or state_stamp_ns)."""
    if type_name in HEADER_FIRST or type_name == CLOCK:
        return header_stamp_ns(b)
    if type_name in SEQUENCE_OF_HEADER_FIRST:
        return first_element_stamp_ns(b)
    if type_name != FLOAT64_MULTI_ARRAY:
        return None
    if field_index is not None:
        try:
            values = wire.decode_array(b)
        except MessageError:
            return None
    else:
        got = multi_array_values(b)
        if got is None:
            return None
        labels, values = got
        field_index = stamp_field_index(labels)
    if field_index is None or field_index >= len(values):
        return None
    return _stamp_value(values[field_index])
