"""Fast reader of cell bags: the whole bag into numpy arrays, then into a :class:`RunRecord`.

:func:`read_bag` scans the MCAP file once, front to back (:mod:`.mcapio`: works on truncated files),
and decodes JointState, Imu, Float64MultiArray and Clock messages chunk by chunk with numpy
(:mod:`.cdr`); other types are deserialized with rclpy (the generic fallback: the plan, goals,
diagnostics). Output arrays are preallocated from the summary's message counts when the file has one
and grow geometrically otherwise; nothing else grows with the bag.

:func:`read_run` joins the streams into one row per ``joint_states`` sample (see its docstring) and
returns ``(RunRecord, info)``.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Iterable

import numpy as np
import yaml

from fivebar_msgs_py import layout

from ..metrics import RunRecord
from . import cdr
from .definitions import DefinitionError, message_class
from .mcapio import McapFormatError, McapScanner, ScanReport
from .writer import CELL_METADATA, RECORDING_METADATA, WRITER_METADATA

#: Topics (relative to the cell's namespace) without which no RunRecord can be built.
REQUIRED_TOPICS = (layout.JOINT_STATES, layout.IMU, layout.COMMAND, layout.DESIRED_MOTION)
#: Float64MultiArray width expected per relative topic (narrower rows are padded with NaN).
ARRAY_WIDTHS = {layout.COMMAND: len(layout.COMMAND_FIELDS), layout.CTC_COMMAND: len(layout.COMMAND_FIELDS),
                layout.VC_COMMAND: len(layout.COMMAND_FIELDS), layout.DESIRED_MOTION: len(layout.DESIRED_FIELDS),
                layout.SUPERVISOR_STATUS: len(layout.SUPERVISOR_FIELDS)}


class BagError(ValueError):
    """A bag that cannot be read as a cell run; the message says why (no traceback needed)."""


# ---- growable column store -------------------------------------------------------------------------
class _Columns:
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


@dataclasses.dataclass
class BagContents:
    path: str
    profile: str
    library: str
    topics: dict          # topic -> TopicData
    metadata: dict        # name -> dict (the last record of each name)
    report: ScanReport
    message_encodings: dict  # topic -> encoding


class _TopicDecoder:
    def __init__(self, topic: str, type_name: str, capacity: int, width: int | None, keep_messages: bool):
        self.data = TopicData(topic, type_name)
        self.store = _Columns(capacity)
        self.cache: dict = {}
        self.width = width
        self.fixed = type_name in cdr.TEMPLATES
        self.keep = keep_messages
        self.cls = None
        if not self.fixed and keep_messages:
            try:
                self.cls = message_class(type_name)
            except DefinitionError:
                self.cls = None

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
            if self.keep and self.cls is not None:
                from rclpy.serialization import deserialize_message
                for o, n, lt in zip(offs.tolist(), lens.tolist(), log.tolist()):
                    try:
                        d.messages.append((lt, deserialize_message(raw[o:o + n], self.cls)))
                    except Exception:  # noqa: BLE001 - a broken message is counted, not fatal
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


def _selected(topic: str, wanted: set | None) -> bool:
    """Whether ``topic`` is one of ``wanted`` (full names, or relative names matched as suffixes)."""
    if wanted is None:
        return True
    return any(topic == w or topic == "/" + w.lstrip("/") or topic.endswith("/" + w.lstrip("/")) for w in wanted)


def read_bag(path: str | os.PathLike, topics: Iterable[str] | None = None, *, keep_messages: bool = True,
             array_widths: dict | None = None) -> BagContents:
    """Every (selected) topic of an MCAP bag, decoded. Raises :class:`BagError`."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise BagError(f"{path}: no such file")
    if os.path.isdir(path):
        mcaps = sorted(Path(path).glob("*.mcap"))
        if len(mcaps) != 1:
            raise BagError(f"{path}: a directory with {len(mcaps)} .mcap files (give the file)")
        path = str(mcaps[0])
    try:
        scanner = McapScanner(path)
    except McapFormatError as exc:
        raise BagError(str(exc)) from None
    except OSError as exc:
        raise BagError(f"{path}: cannot read it ({exc.strerror})") from None
    wanted = None if topics is None else set(topics)
    widths = array_widths or {}
    counts = {}
    stats = scanner.report.statistics
    if stats:
        counts = stats["channel_message_counts"]
    decoders: dict[int, _TopicDecoder | None] = {}

    def decoder(cid: int):
        dec = decoders.get(cid, ...)
        if dec is not ...:
            return dec
        ch = scanner.channels.get(cid)
        if ch is None:
            raise BagError(f"{path}: message on unknown channel {cid}")
        sc = scanner.schemas.get(ch.schema_id)
        if not _selected(ch.topic, wanted):
            decoders[cid] = None
            return None
        if ch.message_encoding != "cdr" or sc is None:
            dec = _TopicDecoder(ch.topic, sc.name if sc else "", counts.get(cid, 0), None, False)
            dec.fixed = False
        else:
            width = widths.get(ch.topic, ARRAY_WIDTHS.get(_suffix_match(ch.topic)))
            dec = _TopicDecoder(ch.topic, sc.name, counts.get(cid, 0), width, keep_messages)
        dec.data.qos = ch.metadata.get("offered_qos_profiles", "")
        dec.data.type_hash = ch.metadata.get("topic_type_hash", "")
        decoders[cid] = dec
        return dec

    try:
        with scanner:
            for batch in scanner.batches():
                raw = batch.buffer
                buf = np.frombuffer(raw, dtype=np.uint8)
                order = np.argsort(batch.channel_id, kind="stable")
                cids = batch.channel_id[order]
                cuts = np.flatnonzero(np.diff(cids)) + 1
                for sel in np.split(order, cuts):
                    dec = decoder(int(batch.channel_id[sel[0]]))
                    if dec is not None:
                        dec.add(raw, buf, batch.offset[sel], batch.length[sel], batch.log_time[sel],
                                batch.publish_time[sel])
    except McapFormatError as exc:
        raise BagError(f"{path}: {exc}") from None
    out = {}
    encodings = {}
    for cid, dec in decoders.items():
        if dec is None:
            continue
        out[dec.data.topic] = dec.finish()
        encodings[dec.data.topic] = scanner.channels[cid].message_encoding
    # channels without messages still show up (count 0)
    for cid, ch in scanner.channels.items():
        if ch.topic not in out and _selected(ch.topic, wanted):
            sc = scanner.schemas.get(ch.schema_id)
            out[ch.topic] = TopicData(ch.topic, sc.name if sc else "")
            encodings[ch.topic] = ch.message_encoding
    metadata = {}
    for name, data in scanner.metadata:
        metadata.setdefault(name, {}).update(data)
    return BagContents(path, scanner.profile, scanner.library, out, metadata, scanner.report, encodings)


def _suffix_match(topic: str) -> str | None:
    for rel in ARRAY_WIDTHS:
        if topic == rel or topic.endswith("/" + rel):
            return rel
    return None


# ---- the run --------------------------------------------------------------------------------------
def _check_ros(bag: BagContents) -> None:
    if not bag.topics:
        raise BagError(f"{bag.path}: empty bag (no channels, no messages)")
    encodings = set(bag.message_encodings.values())
    if bag.profile != "ros2" and "cdr" not in encodings:
        raise BagError(f"{bag.path}: not a ROS 2 bag (MCAP profile {bag.profile!r}, message encodings "
                       f"{sorted(encodings)}; expected profile 'ros2' with 'cdr' messages)")
    if sum(t.count for t in bag.topics.values()) == 0:
        raise BagError(f"{bag.path}: empty bag (no messages"
                       + (", and the file is truncated)" if bag.report.truncated else ")"))


def find_namespace(topics: Iterable[str]) -> str:
    """The cell namespace ('' for '/joint_states', '/cell1' for '/cell1/joint_states')."""
    found = sorted(t[:-len(layout.JOINT_STATES) - 1] for t in topics
                   if t == "/" + layout.JOINT_STATES or t.endswith("/" + layout.JOINT_STATES))
    if not found:
        return ""
    if len(found) > 1:
        raise BagError(f"several cells in the bag (namespaces {found}): choose one with namespace=...")
    return found[0]


def _relative_name(topic: str, ns: str) -> str:
    """'/ns/joint_states' -> 'joint_states' (the layout name); '/clock' and foreign topics stay."""
    if topic == layout.CLOCK:
        return topic
    prefix = ns + "/"
    return topic[len(prefix):] if topic.startswith(prefix) else topic


def _full(ns: str, rel: str) -> str:
    return rel if rel.startswith("/") else f"{ns}/{rel}"


def _index_by_stamp(stamps: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each key, the index of the LAST message with that stamp (and a found mask)."""
    if stamps.size == 0:
        return np.zeros(keys.shape[0], dtype=np.int64), np.zeros(keys.shape[0], dtype=bool)
    order = np.argsort(stamps, kind="stable")
    s = stamps[order]
    pos = np.searchsorted(s, keys, side="right") - 1
    ok = pos >= 0
    pos = np.clip(pos, 0, None)
    ok &= s[pos] == keys
    return order[pos], ok


def _hold(values: np.ndarray, found: np.ndarray, initial) -> np.ndarray:
    """Rows not found take the previous found row (``initial`` before the first one)."""
    if found.all():
        return values
    last = np.where(found, np.arange(found.shape[0]), -1)
    last = np.maximum.accumulate(last)
    out = values[np.clip(last, 0, None)].copy()
    out[last < 0] = initial
    return out


def _stamps_of(arr: np.ndarray, col: int) -> tuple[np.ndarray, np.ndarray]:
    """A float64 stamp column as it travels (NaN for invalid entries) and its valid mask.

    Stamps inside Float64MultiArray are float64: exact below 2**53 ns, rounded above (wall-clock
    epoch stamps, ~1.8e18 ns, land on a 256 ns grid). They are matched against float64(stamp_ns)
    of the joint_states, which is the value the publisher put in the array."""
    if arr.shape[1] <= col:
        return np.full(arr.shape[0], np.nan), np.zeros(arr.shape[0], bool)
    v = arr[:, col]
    valid = np.isfinite(v) & (v >= 0)
    return np.where(valid, v, np.nan), valid


def _matched(data: TopicData | None, col: int, keys: np.ndarray):
    """(rows of data['data'] matched by stamp column ``col``, found mask, unstamped count).

    ``keys`` are float64 stamps; the last message with a given stamp wins."""
    if data is None or data.count == 0 or "data" not in data.fields:
        return None, np.zeros(keys.shape[0], bool), 0
    stamps, valid = _stamps_of(data.fields["data"], col)
    idx, ok = _index_by_stamp(np.where(valid, stamps, -1.0), keys)
    return data.fields["data"][idx], ok, int(np.count_nonzero(~valid))


def _yaml_or_none(text):
    if not text:
        return None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return None


def read_run(path: str | os.PathLike, namespace: str | None = None) -> tuple[RunRecord, dict]:
    """The bag of a cell run as a RunRecord (one row per ``joint_states`` sample) and an info dict.

    Rows are the joint_states messages in stamp order (duplicated stamps: the first is kept).
    Per row: ``imu`` with the same header stamp, ``command`` with ``state_stamp_ns`` == the stamp,
    ``desired_motion`` with ``stamp_ns`` == the stamp (each missing one holds the previous value and is
    counted in ``info['missing']``; before the first: NaN, zero torque for the command), sigma from
    ``supervisor/status`` with ``state_stamp_ns`` == the stamp (0 if absent). ``time_s`` is
    ``stamp_ns / 1e9``; ``applied_torque`` is ``effort[:2]``.

    info keys: path, namespace, profile, library, complete, truncated, unread_s, unread_bytes,
    possible_loss_s, topics {topic: {type, count, rejected}}, counts {layout name: count} (the
    recorder's message_counts keys: 'joint_states', '/clock', ...), metadata {name: {key: str}}, scenario
    (mapping or None), parameters (mapping or None), controller, mode, scenario_name,
    planned_waypoints [(x, y)] or None, goals [(t_s, x, y)], diagnostics [(log_time_ns, [status dicts])],
    missing {topic: rows}, duplicates (joint_states), unstamped_commands, start_time_ns, end_time_ns,
    duration_s, arrays {stamp_ns, joint_log_time_ns, command_log_time_ns (-1: none),
    inverse_condition, ctc_command, vc_command, clock_ns, imu_angular_velocity, ...}.
    """
    bag = read_bag(path)
    _check_ros(bag)
    ns = find_namespace(bag.topics) if namespace is None else namespace.rstrip("/")
    topic = {rel: bag.topics.get(_full(ns, rel)) for rel in layout.MESSAGE_TYPES}
    missing_topics = [rel for rel in REQUIRED_TOPICS if topic[rel] is None or topic[rel].count == 0]
    if missing_topics:
        present = ", ".join(f"{t} ({d.count})" for t, d in sorted(bag.topics.items()))
        raise BagError(f"{bag.path}: missing required topic(s) "
                       f"{', '.join(_full(ns, r) for r in missing_topics)} (the bag has: {present or 'nothing'})")
    for rel, d in topic.items():
        if d is not None and d.count and d.type != layout.MESSAGE_TYPES[rel]:
            raise BagError(f"{bag.path}: {d.topic} has type {d.type}, the cell's is {layout.MESSAGE_TYPES[rel]}")

    js = topic[layout.JOINT_STATES]
    if "stamp_ns" not in js.fields or js.fields["stamp_ns"].size == 0:
        raise BagError(f"{bag.path}: no joint_states message has the cell's layout ({js.rejected} rejected)")
    names = tuple(js.info.get("names", ()))
    if set(names) != set(layout.JOINT_NAMES) or len(names) != len(layout.JOINT_NAMES):
        raise BagError(f"{bag.path}: joint_states joints {list(names)} are not the cell's {list(layout.JOINT_NAMES)}")
    perm = [names.index(n) for n in layout.JOINT_NAMES]
    stamps_all = js.fields["stamp_ns"]
    order = np.argsort(stamps_all, kind="stable")
    s_sorted = stamps_all[order]
    first = np.ones(s_sorted.shape[0], dtype=bool)
    first[1:] = s_sorted[1:] != s_sorted[:-1]
    rows = order[first]
    duplicates = int(stamps_all.shape[0] - rows.shape[0])
    stamps = stamps_all[rows]
    n = stamps.shape[0]
    pos = js.fields["position"][rows][:, perm]
    vel = js.fields["velocity"][rows][:, perm]
    eff = js.fields["effort"][rows][:, perm]
    missing = {}

    imu = topic[layout.IMU]
    idx, ok = _index_by_stamp(imu.fields.get("stamp_ns", np.empty(0, np.int64)), stamps)
    missing[layout.IMU] = int(n - np.count_nonzero(ok))
    acc = _hold(imu.fields["linear_acceleration"][idx] if imu.fields else np.full((n, 3), np.nan), ok, np.nan)
    gyro = _hold(imu.fields["angular_velocity"][idx] if imu.fields else np.full((n, 3), np.nan), ok, np.nan)

    keys = stamps.astype(np.float64)
    cmd_rows, ok, unstamped = _matched(topic[layout.COMMAND], 2, keys)
    missing[layout.COMMAND] = int(n - np.count_nonzero(ok))
    command = _hold(cmd_rows[:, :2] if cmd_rows is not None else np.zeros((n, 2)), ok, 0.0)
    cmd_log = np.full(n, -1, np.int64)
    if cmd_rows is not None:
        c = topic[layout.COMMAND]
        stamps_c, valid = _stamps_of(c.fields["data"], 2)
        ci, cok = _index_by_stamp(np.where(valid, stamps_c, -1.0), keys)
        cmd_log = np.where(cok, c.log_time[ci], -1)

    des_rows, ok, _ = _matched(topic[layout.DESIRED_MOTION], 11, keys)
    missing[layout.DESIRED_MOTION] = int(n - np.count_nonzero(ok))
    desired = _hold(des_rows[:, :6] if des_rows is not None else np.full((n, 6), np.nan), ok, np.nan)

    sup_rows, ok, _ = _matched(topic[layout.SUPERVISOR_STATUS], 2, keys)
    missing[layout.SUPERVISOR_STATUS] = int(n - np.count_nonzero(ok))
    sigma = np.where(ok, sup_rows[:, 1], 0.0) if sup_rows is not None else np.zeros(n)
    inv_cond = np.where(ok, sup_rows[:, 0], np.nan) if sup_rows is not None else np.full(n, np.nan)

    candidates = {}
    for rel, key in ((layout.CTC_COMMAND, "ctc_command"), (layout.VC_COMMAND, "vc_command")):
        r, ok, _ = _matched(topic[rel], 2, keys)
        candidates[key] = np.where(ok[:, None], r[:, :2], np.nan) if r is not None else np.full((n, 2), np.nan)

    record = RunRecord(
        time_s=stamps / 1e9, joint_position=np.ascontiguousarray(pos), joint_velocity=np.ascontiguousarray(vel),
        applied_torque=np.ascontiguousarray(eff[:, :2]), command=np.ascontiguousarray(command),
        imu_acceleration=np.ascontiguousarray(acc), desired_position=np.ascontiguousarray(desired[:, 0:2]),
        desired_velocity=np.ascontiguousarray(desired[:, 2:4]),
        desired_acceleration=np.ascontiguousarray(desired[:, 4:6]), sigma=np.ascontiguousarray(sigma))

    meta = bag.metadata.get(CELL_METADATA, {})
    scenario = _yaml_or_none(meta.get("scenario"))
    params = _yaml_or_none(meta.get("parameters"))
    planned = None
    pp = topic[layout.PLANNED_PATH]
    if pp is not None and pp.messages:
        from fivebar_msgs_py.convert import planned_path_waypoints
        planned = [tuple(p) for p in planned_path_waypoints(pp.messages[-1][1])]
    goals = []
    g = topic[layout.GOAL]
    if g is not None:
        for lt, msg in g.messages:
            goals.append((lt * 1e-9, msg.point.x, msg.point.y))
    diagnostics = []
    dg = topic[layout.DIAGNOSTICS]
    if dg is not None:
        for lt, msg in dg.messages:
            diagnostics.append((lt, [{"name": st.name, "level": int.from_bytes(bytes(st.level), "little")
                                      if isinstance(st.level, (bytes, bytearray)) else int(st.level),
                                      "message": st.message, "hardware_id": st.hardware_id,
                                      "values": {kv.key: kv.value for kv in st.values}} for st in msg.status]))
    clock = topic[layout.CLOCK]
    writer_meta = bag.metadata.get(WRITER_METADATA, {})
    try:
        possible_loss = float(writer_meta.get("flush_period_s", "nan")) if bag.report.truncated else 0.0
    except ValueError:
        possible_loss = float("nan")
    rep = bag.report
    mode = meta.get("mode") or None
    controller = meta.get("controller") or (scenario.get("controller") if isinstance(scenario, dict) else None)
    info = {
        "path": bag.path, "namespace": ns, "profile": bag.profile, "library": bag.library,
        "complete": rep.complete, "truncated": rep.truncated, "unread_s": rep.unread_s,
        "unread_bytes": rep.unread_bytes, "possible_loss_s": possible_loss,
        "partial_chunk_messages": rep.partial_chunk_messages, "crc_errors": rep.crc_errors,
        "topics": {t: {"type": d.type, "count": d.count, "rejected": d.rejected} for t, d in sorted(bag.topics.items())},
        "counts": {_relative_name(t, ns): d.count for t, d in sorted(bag.topics.items())},
        "metadata": bag.metadata, "scenario": scenario if isinstance(scenario, dict) else None,
        "parameters": params if isinstance(params, dict) else None,
        "controller": controller or None, "mode": mode,
        "scenario_name": meta.get("scenario_name") or (scenario.get("name") if isinstance(scenario, dict) else None),
        "planned_waypoints": planned, "goals": goals, "diagnostics": diagnostics,
        "missing": missing, "duplicates": duplicates, "unstamped_commands": unstamped,
        "start_time_ns": rep.first_log_time, "end_time_ns": rep.last_log_time,
        "duration_s": ((rep.last_log_time - rep.first_log_time) * 1e-9) if rep.first_log_time is not None else 0.0,
        "recording": bag.metadata.get(RECORDING_METADATA, {}),
        "arrays": {"stamp_ns": stamps, "joint_log_time_ns": js.log_time[rows], "command_log_time_ns": cmd_log,
                   "inverse_condition": inv_cond, "imu_angular_velocity": gyro,
                   "clock_ns": clock.fields.get("clock_ns", np.empty(0, np.int64)) if clock else np.empty(0, np.int64),
                   **candidates},
    }
    return record, info
