"""Fast reader of cell bags: the whole bag into numpy arrays (:func:`read_bag`), then into a
:class:`RunRecord` and a typed :class:`RunInfo` (:func:`read_run`).

:func:`read_bag` scans the MCAP file once, front to back (:mod:`.mcapio`: works on truncated and
damaged files, excluding what cannot be trusted) and decodes it topic by topic (:mod:`.decode`).
:func:`read_run` joins the streams into one row per ``joint_states`` sample (:mod:`.join`); in the bag
of an actuated-only run (joint_states with q11, q21 only) the robot's five joints come from
``plant/truth`` and the estimator's topics give :attr:`RunInfo.estimation` (:mod:`.estimation`).
Nothing here imports rclpy.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np
import yaml

from fivebar_msgs_py import layout
from fivebar_sim.parameters import FiveBarParameters, ParameterError, load_parameters

from ..metrics import RunRecord
from .decode import TopicData, TopicDecoder
from .join import Matched, hold, index_by_stamp, stamp_column
from .mcapio import McapFormatError, McapScanner, ScanReport
from .writer import CELL_METADATA, WRITER_METADATA

if TYPE_CHECKING:      # the estimator (and the dynamics it imports) only for actuated-only bags
    from ..estimator import EstimationRecord

#: Topics (relative to the cell's namespace) without which no RunRecord can be built.
REQUIRED_TOPICS = (layout.JOINT_STATES, layout.IMU, layout.COMMAND, layout.DESIRED_MOTION)
#: Field layout of each Float64MultiArray topic (relative names).
ARRAY_FIELDS = {layout.COMMAND: layout.COMMAND_FIELDS, layout.CTC_COMMAND: layout.COMMAND_FIELDS,
                layout.VC_COMMAND: layout.COMMAND_FIELDS, layout.DESIRED_MOTION: layout.DESIRED_FIELDS,
                layout.SUPERVISOR_STATUS: layout.SUPERVISOR_FIELDS}
TORQUE = layout.COMMAND_FIELDS[:2]
DESIRED = ("x_m", "y_m", "vx_mps", "vy_mps", "ax_mps2", "ay_mps2")


class BagError(ValueError):
    """A bag that cannot be read as a cell run; the message says why (no traceback needed)."""


@dataclasses.dataclass
class BagContents:
    path: str
    profile: str
    library: str
    topics: dict             # topic -> TopicData
    metadata: dict           # name -> dict (the last record of each name)
    report: ScanReport
    message_encodings: dict  # topic -> encoding


def _selected(topic: str, wanted: set | None) -> bool:
    """Whether ``topic`` is one of ``wanted`` (full names, or relative names matched as suffixes)."""
    if wanted is None:
        return True
    return any(topic == w or topic == "/" + w.lstrip("/") or topic.endswith("/" + w.lstrip("/")) for w in wanted)


def _resolve(path: str) -> str:
    if not os.path.exists(path):
        raise BagError(f"{path}: no such file")
    if os.path.isdir(path):
        mcaps = sorted(Path(path).glob("*.mcap"))
        if len(mcaps) != 1:
            raise BagError(f"{path}: a directory with {len(mcaps)} .mcap files (give the file)")
        path = str(mcaps[0])
    return path


def _open(path: str) -> McapScanner:
    try:
        return McapScanner(path)
    except McapFormatError as exc:
        raise BagError(str(exc)) from None
    except OSError as exc:
        raise BagError(f"{path}: cannot read it ({exc.strerror})") from None


def _make_decoder(scanner: McapScanner, cid: int, keep_messages: bool) -> TopicDecoder:
    ch = scanner.channels[cid]
    sc = scanner.schemas.get(ch.schema_id)
    stats = scanner.report.statistics
    # a capacity from the summary, never more messages than the file could hold (a damaged count)
    capacity = min(stats["channel_message_counts"].get(cid, 0) if stats else 0, scanner.report.file_size // 40)
    cdr_ok = ch.message_encoding == "cdr" and sc is not None
    width = len(ARRAY_FIELDS.get(_suffix_match(ch.topic), ())) or None
    definition = sc.data.decode("utf-8", "replace") if cdr_ok and sc.encoding == "ros2msg" else None
    dec = TopicDecoder(ch.topic, sc.name if sc else "", capacity, width, keep_messages and cdr_ok, definition,
                       fixed=cdr_ok)
    dec.data.qos = ch.metadata.get("offered_qos_profiles", "")
    dec.data.type_hash = ch.metadata.get("topic_type_hash", "")
    return dec


def read_bag(path: str | os.PathLike, topics: Iterable[str] | None = None, *,
             keep_messages: bool = True, count_only: Iterable[str] = ()) -> BagContents:
    """Every (selected) topic of an MCAP bag, decoded; the messages of ``count_only`` topics (names as
    ``topics``) only counted and timed, not decoded (a real-time paper bag: 0.25 s with its 123 MarkerArray
    frames decoded, 0.06 s without). Raises :class:`BagError`."""
    path = _resolve(os.fspath(path))
    scanner = _open(path)
    wanted = None if topics is None else set(topics)
    counted = set(count_only)
    decoders: dict[int, TopicDecoder | None] = {}
    with scanner:
        for batch in scanner.batches():
            raw = batch.buffer
            buf = np.frombuffer(raw, dtype=np.uint8)
            order = np.argsort(batch.channel_id, kind="stable")
            cuts = np.flatnonzero(np.diff(batch.channel_id[order])) + 1
            for sel in np.split(order, cuts):
                cid = int(batch.channel_id[sel[0]])
                if cid not in decoders:
                    topic = scanner.channels[cid].topic
                    keep = keep_messages and not (counted and _selected(topic, counted))
                    decoders[cid] = _make_decoder(scanner, cid, keep) if _selected(topic, wanted) else None
                dec = decoders[cid]
                if dec is not None:
                    dec.add(raw, buf, batch.offset[sel], batch.length[sel], batch.log_time[sel],
                            batch.publish_time[sel])
    out, encodings = {}, {}
    for cid, dec in decoders.items():
        if dec is not None:
            out[dec.data.topic] = dec.finish()
            encodings[dec.data.topic] = scanner.channels[cid].message_encoding
    for ch in scanner.channels.values():   # channels without messages still show up (count 0)
        if ch.topic not in out and _selected(ch.topic, wanted):
            sc = scanner.schemas.get(ch.schema_id)
            out[ch.topic] = TopicData(ch.topic, sc.name if sc else "")
            encodings[ch.topic] = ch.message_encoding
    metadata: dict = {}
    for name, data in scanner.metadata:
        metadata.setdefault(name, {}).update(data)
    return BagContents(path, scanner.profile, scanner.library, out, metadata, scanner.report, encodings)


def _suffix_match(topic: str) -> str | None:
    for rel in ARRAY_FIELDS:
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
    """The cell namespace ('' for '/joint_states', '/cell1' for '/cell1/joint_states'; the estimator's
    '/cell1/estimator/joint_states' is the same cell's)."""
    found = {t[:-len(layout.JOINT_STATES) - 1] for t in topics
             if t == "/" + layout.JOINT_STATES or t.endswith("/" + layout.JOINT_STATES)}
    estimator = layout.ESTIMATED_JOINT_STATES[:-len(layout.JOINT_STATES) - 1]
    found = sorted(ns for ns in found if not (ns.endswith("/" + estimator) and ns[:-len(estimator) - 1] in found))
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


@dataclasses.dataclass
class RunArrays:
    """Per-sample series beside the RunRecord (one row per joint_states sample unless said)."""

    stamp_ns: np.ndarray               # joint_states stamps
    joint_log_time_ns: np.ndarray      # their log times
    command_log_time_ns: np.ndarray    # log time of the command answering each sample (-1: none)
    inverse_condition: np.ndarray      # supervisor's 1/cond(A) (NaN: no status)
    imu_angular_velocity: np.ndarray   # (n, 3)
    ctc_command: np.ndarray            # (n, 2) CTC candidate (NaN: none)
    vc_command: np.ndarray             # (n, 2) VC candidate (NaN: none)
    clock_ns: np.ndarray               # every /clock value
    answers_log_time_ns: np.ndarray    # every command message (late ones too): its log time
    answers_state_stamp_ns: np.ndarray # ... and the stamp of the sample it answers (-1: none)


@dataclasses.dataclass
class RunInfo:
    """What a bag says about its run besides the RunRecord."""

    path: str
    namespace: str
    profile: str
    library: str
    report: ScanReport
    possible_loss_s: float               # seconds buffered at the end of a truncated bag, maybe lost
    topics: dict                         # topic -> {type, count, rejected}
    counts: dict                         # layout name ('joint_states', '/clock') -> count
    metadata: dict                       # record name -> {key: str}
    scenario: dict | None
    parameters: dict | None
    controller: str | None
    mode: str | None
    scenario_name: str | None
    planned_waypoints: list | None       # [(x, y)]
    goals: list                          # [(t_s, x, y)]
    diagnostics: list                    # [(log_time_ns, [status dicts])]
    missing: dict                        # topic -> rows without a matching message
    duplicates: int                      # repeated joint_states stamps
    unstamped_commands: int
    arrays: RunArrays
    #: where the RunRecord's five joints come from: joint_states (the encoders), or for an actuated-only
    #: run plant/truth (the robot, as headless) or, without it, estimator/joint_states (the estimate)
    joint_source: str = layout.JOINT_STATES
    #: an actuated-only run's estimate beside the truth (None: no estimator/state or no plant/truth)
    estimation: EstimationRecord | None = None

    complete = property(lambda self: self.report.complete)
    truncated = property(lambda self: self.report.truncated)
    unread_s = property(lambda self: self.report.unread_s)
    unread_bytes = property(lambda self: self.report.unread_bytes)
    partial_chunk_messages = property(lambda self: self.report.partial_chunk_messages)
    start_time_ns = property(lambda self: self.report.first_log_time)
    end_time_ns = property(lambda self: self.report.last_log_time)

    @property
    def damage(self) -> list[str]:
        """The bag's damage, one line each (excluded chunks, trailing bytes, ...); [] when intact."""
        return self.report.problems()

    @property
    def duration_s(self) -> float:
        r = self.report
        return (r.last_log_time - r.first_log_time) * 1e-9 if r.first_log_time is not None else 0.0

    @property
    def log_time(self) -> str:
        """'sim' when the bag's log times are sim time (lock-step recordings), else 'wall'."""
        return self.metadata.get(WRITER_METADATA, {}).get("log_time", "wall")


def _yaml_or_none(text):
    if not text:
        return None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    return data if isinstance(data, dict) else None


def run_scenario(info: RunInfo):
    """The bag's scenario (fivebar_control.scenario.Scenario) or None; BagError if it does not load."""
    if not info.scenario:
        return None
    from ..scenario import ScenarioError, scenario_from_mapping
    try:
        return scenario_from_mapping(info.scenario, name=info.scenario_name or "scenario")
    except (ScenarioError, ParameterError) as exc:
        raise BagError(f"{info.path}: the scenario in the bag's metadata does not load: {exc}") from None


def run_parameters(info: RunInfo) -> tuple[FiveBarParameters, str]:
    """Plant parameters from the bag's metadata (parameters, else the scenario), else nominal."""
    if info.parameters:
        try:
            return FiveBarParameters.from_mapping(info.parameters), "bag metadata (parameters)"
        except ParameterError as exc:
            raise BagError(f"{info.path}: the parameters in the bag's metadata do not load: {exc}") from None
    scenario = run_scenario(info)
    if scenario is not None:
        return scenario.plant_params, "bag metadata (scenario)"
    return load_parameters(), "nominal (not in the bag)"


def _run_topics(bag: BagContents, ns: str) -> dict:
    """{layout name: TopicData or None}; BagError if a required topic is missing or mistyped."""
    topic = {rel: bag.topics.get(_full(ns, rel)) for rel in layout.ALL_MESSAGE_TYPES}
    missing = [rel for rel in REQUIRED_TOPICS if topic[rel] is None or topic[rel].count == 0]
    if missing:
        present = ", ".join(f"{t} ({d.count})" for t, d in sorted(bag.topics.items()))
        raise BagError(f"{bag.path}: missing required topic(s) "
                       f"{', '.join(_full(ns, r) for r in missing)} (the bag has: {present or 'nothing'})")
    for rel, d in topic.items():
        if d is not None and d.count and d.type != layout.ALL_MESSAGE_TYPES[rel]:
            raise BagError(f"{bag.path}: {d.topic} has type {d.type}, the cell's is {layout.ALL_MESSAGE_TYPES[rel]}")
    return topic


def _joint_rows(bag: BagContents, js: TopicData) -> tuple[np.ndarray, list[int], int, bool]:
    """(row indices in stamp order, the first of each stamp; joint permutation; duplicates; whether the
    joints are the actuated ones only)."""
    if "stamp_ns" not in js.fields or js.fields["stamp_ns"].size == 0:
        raise BagError(f"{bag.path}: no joint_states message has the cell's layout ({js.rejected} rejected)")
    names = tuple(js.info.get("names", ()))
    actuated = sorted(names) == sorted(layout.ACTUATED_JOINT_NAMES)
    if sorted(names) != sorted(layout.JOINT_NAMES) and not actuated:
        raise BagError(f"{bag.path}: joint_states joints {list(names)} are not the cell's {list(layout.JOINT_NAMES)} "
                       f"(nor the actuated-only {list(layout.ACTUATED_JOINT_NAMES)})")
    reference = layout.ACTUATED_JOINT_NAMES if actuated else layout.JOINT_NAMES
    stamps = js.fields["stamp_ns"]
    order = np.argsort(stamps, kind="stable")
    s = stamps[order]
    first = np.ones(s.shape[0], dtype=bool)
    first[1:] = s[1:] != s[:-1]
    rows = order[first]
    return rows, [names.index(n) for n in reference], int(stamps.shape[0] - rows.shape[0]), actuated


def _answers(command: TopicData | None) -> tuple[np.ndarray, np.ndarray]:
    """(log time, answered state stamp or -1) of every command message."""
    if command is None or "data" not in command.fields:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    stamps, valid = stamp_column(command.fields["data"], layout.COMMAND_FIELDS, "state_stamp_ns")
    return command.log_time, np.where(valid, stamps, -1).astype(np.int64)


def _plan_goals_diagnostics(topic: dict) -> tuple[list | None, list, list]:
    planned = None
    pp = topic[layout.PLANNED_PATH]
    if pp is not None and pp.messages:
        planned = [(p["position"]["x"], p["position"]["y"]) for p in pp.messages[-1][1]["poses"]]
    g = topic[layout.GOAL]
    goals = [(lt * 1e-9, m["point"]["x"], m["point"]["y"]) for lt, m in g.messages] if g is not None else []
    dg = topic[layout.DIAGNOSTICS]
    diagnostics = []
    for lt, msg in (dg.messages if dg is not None else ()):
        diagnostics.append((lt, [{"name": st["name"], "level": int(st["level"]), "message": st["message"],
                                  "hardware_id": st["hardware_id"],
                                  "values": {kv["key"]: kv["value"] for kv in st["values"]}}
                                 for st in msg["status"]]))
    return planned, goals, diagnostics


def read_run(path: str | os.PathLike, namespace: str | None = None) -> tuple[RunRecord, RunInfo]:
    """The bag of a cell run as a RunRecord (one row per ``joint_states`` sample) and its RunInfo.

    Rows are the joint_states messages in stamp order (duplicated stamps: the first is kept).
    Per row: ``imu`` with the same header stamp, ``command`` with ``state_stamp_ns`` == the stamp,
    ``desired_motion`` with ``stamp_ns`` == the stamp (each missing one holds the previous value and is
    counted in ``missing``; before the first: NaN, zero torque for the command), sigma from
    ``supervisor/status`` with ``state_stamp_ns`` == the stamp (0 if absent). ``time_s`` is
    ``stamp_ns / 1e9``; ``applied_torque`` is ``effort[:2]``. Messages of damaged chunks are never used
    (:attr:`RunInfo.damage` lists them). joint_states of the actuated joints only: the five joints from
    ``plant/truth`` and :attr:`RunInfo.estimation` from the estimator's topics (:mod:`.estimation`).
    """
    bag = read_bag(path, count_only=(layout.MECHANISM,))    # the drawing: counted, not needed here
    _check_ros(bag)
    ns = find_namespace(bag.topics) if namespace is None else namespace.rstrip("/")
    topic = _run_topics(bag, ns)
    js = topic[layout.JOINT_STATES]
    rows, perm, duplicates, actuated = _joint_rows(bag, js)
    stamps = js.fields["stamp_ns"][rows]
    n = stamps.shape[0]
    joints = {f: np.ascontiguousarray(js.fields[f][rows][:, perm]) for f in ("position", "velocity", "effort")}

    imu = topic[layout.IMU]
    idx, ok = index_by_stamp(imu.fields.get("stamp_ns", np.empty(0, np.int64)), stamps)
    acc = hold(imu.fields["linear_acceleration"][idx] if imu.fields else np.full((n, 3), np.nan), ok, np.nan)
    gyro = hold(imu.fields["angular_velocity"][idx] if imu.fields else np.full((n, 3), np.nan), ok, np.nan)

    keys = stamps.astype(np.float64)
    command = Matched(topic[layout.COMMAND], layout.COMMAND_FIELDS, "state_stamp_ns", keys)
    desired = Matched(topic[layout.DESIRED_MOTION], layout.DESIRED_FIELDS, "stamp_ns", keys)
    status = Matched(topic[layout.SUPERVISOR_STATUS], layout.SUPERVISOR_FIELDS, "state_stamp_ns", keys)
    des = desired.held(DESIRED, np.nan)

    clock = topic[layout.CLOCK]
    answers_log, answers_stamp = _answers(topic[layout.COMMAND])
    arrays = RunArrays(
        stamp_ns=stamps, joint_log_time_ns=js.log_time[rows], command_log_time_ns=command.log_time,
        inverse_condition=status.values(("inverse_condition",), np.nan)[:, 0], imu_angular_velocity=gyro,
        ctc_command=Matched(topic[layout.CTC_COMMAND], layout.COMMAND_FIELDS, "state_stamp_ns", keys).values(
            TORQUE, np.nan),
        vc_command=Matched(topic[layout.VC_COMMAND], layout.COMMAND_FIELDS, "state_stamp_ns", keys).values(
            TORQUE, np.nan),
        clock_ns=clock.fields.get("clock_ns", np.empty(0, np.int64)) if clock else np.empty(0, np.int64),
        answers_log_time_ns=answers_log, answers_state_stamp_ns=answers_stamp)
    missing = {layout.IMU: int(n - np.count_nonzero(ok)), layout.COMMAND: command.missing,
               layout.DESIRED_MOTION: desired.missing, layout.SUPERVISOR_STATUS: status.missing}
    info = _run_info(bag, ns, topic, arrays, missing, duplicates, command.unstamped)
    if actuated:
        from .estimation import actuated_run     # the estimator's code (and the dynamics) for these bags only
        run = actuated_run(topic, stamps, run_parameters(info)[0], info.diagnostics)
        joints["position"], joints["velocity"] = run.joint_position, run.joint_velocity
        info.joint_source, info.estimation = run.joint_source, run.estimation
        info.missing.update(run.missing)
    record = RunRecord(
        time_s=stamps / 1e9, joint_position=joints["position"], joint_velocity=joints["velocity"],
        applied_torque=np.ascontiguousarray(joints["effort"][:, :len(TORQUE)]),   # the actuated joints come first
        command=np.ascontiguousarray(command.held(TORQUE, 0.0)), imu_acceleration=np.ascontiguousarray(acc),
        desired_position=np.ascontiguousarray(des[:, 0:2]), desired_velocity=np.ascontiguousarray(des[:, 2:4]),
        desired_acceleration=np.ascontiguousarray(des[:, 4:6]),
        sigma=np.ascontiguousarray(status.values(("sigma",), 0.0)[:, 0]))
    return record, info


def _run_info(bag: BagContents, ns: str, topic: dict, arrays: RunArrays, missing: dict, duplicates: int,
              unstamped: int) -> RunInfo:
    meta = bag.metadata.get(CELL_METADATA, {})
    scenario = _yaml_or_none(meta.get("scenario"))
    planned, goals, diagnostics = _plan_goals_diagnostics(topic)
    try:
        possible_loss = float(bag.metadata.get(WRITER_METADATA, {}).get("flush_period_s", "nan")) \
            if bag.report.truncated else 0.0
    except ValueError:
        possible_loss = float("nan")
    return RunInfo(
        path=bag.path, namespace=ns, profile=bag.profile, library=bag.library, report=bag.report,
        possible_loss_s=possible_loss,
        topics={t: {"type": d.type, "count": d.count, "rejected": d.rejected} for t, d in sorted(bag.topics.items())},
        counts={_relative_name(t, ns): d.count for t, d in sorted(bag.topics.items())}, metadata=bag.metadata,
        scenario=scenario, parameters=_yaml_or_none(meta.get("parameters")),
        controller=meta.get("controller") or (scenario or {}).get("controller") or None, mode=meta.get("mode") or None,
        scenario_name=meta.get("scenario_name") or (scenario or {}).get("name"),
        planned_waypoints=planned, goals=goals, diagnostics=diagnostics, missing=missing, duplicates=duplicates,
        unstamped_commands=unstamped, arrays=arrays)
