"""Decoding of one bag's messages, topic by topic, into column arrays (:class:`TopicData`).

Fixed-layout types (JointState, Imu, Float64MultiArray, Clock) are gathered with numpy per chunk
(:mod:`.cdr`); other types are decoded from the definition in the bag's schema record into dicts
(:func:`fivebar_msgs_py.wire.decode_message`: no ROS needed). Output arrays are preallocated from the
summary's message counts when the file has one and grow geometrically otherwise.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from fivebar_msgs_py import layout, wire
from fivebar_msgs_py.convert import MessageError

from . import cdr


# ---- growable column store -------------------------------------------------------------------------
class Columns:
    """Column arrays that grow geometrically from a preallocated capacity."""

    def __init__(self, capacity: int = 0):
        self.n = 0
        self.capacity = max(int(capacity), 0)
        self.cols: dict[str, np.ndarray] = {}

    def append(self, values: dict[str, np.ndarray]) -> None:
        m = next(iter(values.values())).shape[0]
        if m == 0:
            return
        need = self.n + m
        if not self.cols:
            cap = max(self.capacity, need, 64)
            for k, v in values.items():
                self.cols[k] = np.empty((cap,) + v.shape[1:], dtype=v.dtype)
            self.capacity = cap
        elif need > self.capacity:
            cap = max(need, int(self.capacity * 1.5) + 64)
            for k, arr in self.cols.items():
                try:
                    arr.resize((cap,) + arr.shape[1:], refcheck=False)
                except ValueError:
                    new = np.empty((cap,) + arr.shape[1:], dtype=arr.dtype)
                    new[:self.n] = arr[:self.n]
                    self.cols[k] = arr = new
            self.capacity = cap
        for k, v in values.items():
            self.cols[k][self.n:need] = v
        self.n = need

    def finish(self) -> dict[str, np.ndarray]:
        out = {}
        for k, arr in self.cols.items():
            if arr.shape[0] != self.n:
                try:
                    arr.resize((self.n,) + arr.shape[1:], refcheck=False)
                except ValueError:
                    arr = arr[:self.n].copy()
            out[k] = arr
        return out


@dataclasses.dataclass
class TopicData:
    """One topic of a bag: times, decoded fields (fixed-layout types) or messages (other types)."""

    topic: str
    type: str
    count: int = 0
    log_time: np.ndarray = dataclasses.field(default_factory=lambda: np.empty(0, np.int64))
    publish_time: np.ndarray = dataclasses.field(default_factory=lambda: np.empty(0, np.int64))
    fields: dict = dataclasses.field(default_factory=dict)
    info: dict = dataclasses.field(default_factory=dict)      # names, labels, frame_id
    messages: list = dataclasses.field(default_factory=list)  # generic types: deserialized messages
    rejected: int = 0                                         # messages that broke the layout
    qos: str = ""
    type_hash: str = ""


class TopicDecoder:
    """Decodes the batches of one topic: fixed-layout types into columns, others (with their schema's
    definition, ``keep_messages``) into dicts (:func:`fivebar_msgs_py.wire.decode_message`)."""

    def __init__(self, topic: str, type_name: str, capacity: int, width: int | None, keep_messages: bool,
                 definition: str | None, fixed: bool = True):
        self.data = TopicData(topic, type_name)
        self.store = Columns(capacity)
        self.cache: dict = {}
        self.width = width
        self.fixed = fixed and type_name in cdr.TEMPLATES
        self.definition = definition if keep_messages else None

    # -- fixed layouts --
    def _jointstate(self, t, buf, offs, out, rows):
        d = self.data
        names = t.info["names"]
        if "names" not in d.info:   # the cell's joint order when these are the cell's joints
            same = len(names) == len(layout.JOINT_NAMES) and set(names) == set(layout.JOINT_NAMES)
            d.info["names"] = layout.JOINT_NAMES if same else names
        ref = d.info["names"]
        if len(names) != len(ref) or set(names) != set(ref):
            return False
        perm = None if names == ref else [names.index(n) for n in ref]
        for f in ("position", "velocity", "effort"):
            _, o, k = t.fields[f]
            if k == len(ref):
                v = cdr.gather_f64(buf, offs, o, k)
                out[f][rows] = v if perm is None else v[:, perm]
            elif k != 0:
                return False
        out["stamp_ns"][rows] = cdr.gather_time(buf, offs, t.fields["stamp"][1])
        d.info.setdefault("frame_id", t.info["frame_id"])
        return True

    def _imu(self, t, buf, offs, out, rows):
        for f, (kind, o, k) in t.fields.items():
            if kind == "time":
                out["stamp_ns"][rows] = cdr.gather_time(buf, offs, o)
            else:
                out[f][rows] = cdr.gather_f64(buf, offs, o, k)
        self.data.info.setdefault("frame_id", t.info["frame_id"])
        return True

    def _array(self, t, buf, offs, out, rows):
        _, o, k = t.fields["data"]
        w = out["data"].shape[1]
        if k > w:
            return False
        out["data"][rows, :k] = cdr.gather_f64(buf, offs, o, k)
        self.data.info.setdefault("labels", t.info["labels"])
        return True

    def _clock(self, t, buf, offs, out, rows):
        out["clock_ns"][rows] = cdr.gather_time(buf, offs, t.fields["clock"][1])
        return True

    def _empty(self, m: int, first_template) -> dict:
        tn = self.data.type
        if tn == cdr.JOINT_STATE:
            j = len(self.data.info.get("names") or first_template.info["names"])
            return {"stamp_ns": np.zeros(m, np.int64), "position": np.full((m, j), np.nan),
                    "velocity": np.full((m, j), np.nan), "effort": np.full((m, j), np.nan)}
        if tn == cdr.IMU:
            return {"stamp_ns": np.zeros(m, np.int64), "orientation": np.empty((m, 4)),
                    "orientation_covariance": np.empty((m, 9)), "angular_velocity": np.empty((m, 3)),
                    "angular_velocity_covariance": np.empty((m, 9)), "linear_acceleration": np.empty((m, 3)),
                    "linear_acceleration_covariance": np.empty((m, 9))}
        if tn == cdr.FLOAT64_MULTI_ARRAY:
            if self.width is None:
                self.width = first_template.fields["data"][2]
            return {"data": np.full((m, self.width), np.nan)}
        return {"clock_ns": np.zeros(m, np.int64)}

    def add(self, raw: bytes, buf: np.ndarray, offs: np.ndarray, lens: np.ndarray, log: np.ndarray, pub: np.ndarray):
        d = self.data
        m = offs.shape[0]
        d.count += m
        if not self.fixed:
            self.store.append({"log_time": log, "publish_time": pub})
            if self.definition is not None:
                for o, n, lt in zip(offs.tolist(), lens.tolist(), log.tolist()):
                    try:
                        d.messages.append((lt, wire.decode_message(d.type, self.definition, raw[o:o + n])))
                    except MessageError:   # a broken message is counted, not fatal
                        d.rejected += 1
            return
        groups = sorted(cdr.group_by_template(d.type, buf, raw, offs, lens, self.cache), key=lambda g: int(g[1][0]))
        first = next((t for t, _ in groups if t is not None), None)
        if first is None:
            d.rejected += m
            return
        out = self._empty(m, first)
        keep = np.zeros(m, dtype=bool)
        fill = {cdr.JOINT_STATE: self._jointstate, cdr.IMU: self._imu, cdr.FLOAT64_MULTI_ARRAY: self._array,
                cdr.CLOCK: self._clock}[d.type]
        for t, rows in groups:
            if t is not None and fill(t, buf, offs[rows], out, rows):
                keep[rows] = True
        bad = int(m - np.count_nonzero(keep))
        d.rejected += bad
        if bad:
            out = {k: v[keep] for k, v in out.items()}
            log, pub = log[keep], pub[keep]
        self.store.append({"log_time": log, "publish_time": pub, **out})

    def finish(self) -> TopicData:
        cols = self.store.finish()
        d = self.data
        d.log_time = cols.pop("log_time", np.empty(0, np.int64))
        d.publish_time = cols.pop("publish_time", np.empty(0, np.int64))
        d.fields = cols
        return d


