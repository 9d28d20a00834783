"""The cell's recorder: raw (CDR) subscriptions to the cell's topics, written to an MCAP bag in the
rosbag2 profile (see :mod:`fivebar_control.bag.writer`).

Parameters (read-only unless said otherwise):
  path            output .mcap file ('' = fivebar_<UTC date>_<time>.mcap in the working directory;
                  an existing directory gets that name inside it; an existing file is refused)
  topics          topics to record, names of fivebar_msgs_py.layout.ALL_MESSAGE_TYPES (default: those of
                  MESSAGE_TYPES; `fivebar cell` adds ESTIMATION_MESSAGE_TYPES - estimator/joint_states,
                  estimator/state, plant/truth - for actuated-only sensing); relative names resolve in
                  the node's namespace
  flush_period_s  the chunk in progress is written at least this often [s] (changeable at run time):
                  a SIGKILLed recorder loses at most about this much
  compression     zstd | lz4 | none
  metadata_yaml   a YAML mapping written as the bag's 'fivebar_cell' metadata (scenario, parameters,
                  controller, mode, ...; non-string values are stored as YAML text)
  log_time        auto | wall | sim: the clock of the messages' log times; auto = sim when the metadata
                  says mode: lockstep (then `ros2 bag play` replays at the sim pace), else wall
  writer          thread | process: where the bag is written (fivebar_control.bag.sink); process when
                  the control path shares the recorder's process (a one-process cell)
  realtime_priority, realtime_lock_memory, realtime_cpus
                  the node's scheduling (fivebar_msgs_py.realtime); the priority is also the writer
                  process's (0: normal scheduling, also when the recorder's process runs SCHED_FIFO)

``message_counts`` counts the messages written per topic, keyed by the names of the ``topics``
parameter (fivebar_msgs_py.layout names: 'joint_states', '/clock', ...); the bag holds the resolved
names ('/joint_states', '/cell1/joint_states', '/clock').

Log time = receive time (time.time_ns()), or in sim mode the message's own stamp (else the latest
stamp seen); publish time = the message's own stamp (header stamp, the Clock value, the array's
stamp_ns / state_stamp_ns field), else the log time. A topic's channel is created at its first
message, with the publishers' offered QoS and type hash from the graph (read with the match reports
before the plant's start, so that no graph query lands on the first periods; else at that message).

In a one-process cell the topics of the intra-process bus (fivebar_msgs_py.intra_process) come
from the bus, every sample in publish order; the rest, and everything across processes, over DDS.
The subscription callbacks only take the receive time and queue the bytes: a writer thread encodes
stamps, writes, compresses and flushes (zstd releases the GIL), or with ``writer: process`` hands the
queue in batches to a writer process that does it (~1 us a message here instead of ~8 us under the
process's GIL), so recording never delays a control callback of the same process. The queue is handed
on every DRAIN_PERIOD_S in batches of at most DRAIN_BATCH messages: pickling a batch holds the GIL
(~0.2 us a message), 2,500 messages at once ~0.9 ms, a missed deadline of a real-time cell.
:meth:`Recorder.close` (on destruction, after SIGINT/SIGTERM through ``run_nodes``) drains the queue -
every message received so far - and finishes the bag.
"""
from __future__ import annotations

import collections
import datetime as _dt
import os
import sys
import threading
import time

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from fivebar_msgs_py import layout, qos, wire
from fivebar_msgs_py.intra_process import BusSubscription
from fivebar_msgs_py.node_tools import (REALTIME_PARAMETERS, ParameterRefused, ParameterSpec, declare_parameters,
                                        run_nodes, subscribe_serialized, yaml_mapping_problem)

from ..bag.definitions import message_class, type_hash, type_hash_from_endpoint
from ..bag.sink import LocalSink, ProcessSink
from ..bag.writer import CELL_METADATA, COMPRESSIONS, LOG_TIMES, BagWriter, qos_to_dict

#: Index of the stamp inside the Float64MultiArray payload of each array topic.
ARRAY_STAMP_INDEX = {layout.COMMAND: layout.COMMAND_FIELDS.index("state_stamp_ns"),
                     layout.CTC_COMMAND: layout.COMMAND_FIELDS.index("state_stamp_ns"),
                     layout.VC_COMMAND: layout.COMMAND_FIELDS.index("state_stamp_ns"),
                     layout.DESIRED_MOTION: layout.DESIRED_FIELDS.index("stamp_ns"),
                     layout.SUPERVISOR_STATUS: layout.SUPERVISOR_FIELDS.index("state_stamp_ns"),
                     layout.ESTIMATOR_STATE: layout.ESTIMATOR_FIELDS.index("state_stamp_ns"),
                     layout.PLANT_TRUTH: layout.TRUTH_FIELDS.index("stamp_ns")}


#: The recorder's report of its matched publishers (DiagnosticStatus name, and how often) [s] ...
MATCH_STATUS = layout.RECORDER_MATCH_STATUS
MATCH_REPORT_PERIOD_S = 0.1
#: ... and how often once it has recorded a joint_states sample (the plant's start, which waits for the
#: report, is behind it) [s]: a report costs ~0.6 ms of the executor's thread (graph queries), in a
#: one-process real-time cell the control path's thread.
MATCH_REPORT_RUNNING_PERIOD_S = 1.0

#: Where the bag is written (parameter ``writer``): a thread, or a writer process (fivebar_control.bag.sink).
WRITERS = ("thread", "process")
#: The writer thread hands the queue to the sink at least this often [s] (also every flush_period_s / 4) ...
DRAIN_PERIOD_S = 0.01
#: ... in batches of at most this many messages (the GIL is held while a batch is pickled or written).
DRAIN_BATCH = 256


def _check_topics(value) -> str | None:
    unknown = [t for t in value if t not in layout.ALL_MESSAGE_TYPES]
    if unknown:
        return f"unknown topic(s) {unknown}; the cell's are {list(layout.ALL_MESSAGE_TYPES)}"
    if len(set(value)) != len(value):
        return "a topic is listed twice"
    return None


SPECS = (
    ParameterSpec("path", "", "output .mcap file ('' = fivebar_<UTC time>.mcap in the working directory)",
                  read_only=True),
    ParameterSpec("topics", list(layout.MESSAGE_TYPES), "topics to record (names of the cell's interface)",
                  read_only=True, check=_check_topics),
    ParameterSpec("flush_period_s", 1.0, "write the chunk in progress at least this often [s]",
                  minimum=0.01, maximum=60.0),
    ParameterSpec("compression", "zstd", "chunk compression", choices=tuple(COMPRESSIONS), read_only=True),
    ParameterSpec("metadata_yaml", "", "YAML mapping stored as the bag's 'fivebar_cell' metadata",
                  read_only=True, check=yaml_mapping_problem),
    ParameterSpec("log_time", "auto", "clock of the log times (auto: sim for lock-step metadata)",
                  choices=("auto",) + LOG_TIMES, read_only=True),
    ParameterSpec("writer", "thread", "where the bag is written: a thread of this process, or a writer "
                  "process (when the control path shares this process)", choices=WRITERS, read_only=True),
    *REALTIME_PARAMETERS,
)


def metadata_from_yaml(text: str) -> dict[str, str]:
    """'fivebar_cell' metadata (str -> str) from a YAML mapping; non-strings become YAML text."""
    if not text:
        return {}
    data = yaml.safe_load(text) or {}
    return {str(k): v if isinstance(v, str) else yaml.safe_dump(v, sort_keys=False) for k, v in data.items()}


def default_path(directory: str = ".") -> str:
    return os.path.join(directory, f"fivebar_{_dt.datetime.now(_dt.timezone.utc):%Y%m%d_%H%M%S}.mcap")


def log_clock(choice: str, metadata: dict) -> str:
    """'sim' or 'wall' for the ``log_time`` parameter (auto: sim when the run is lock-step)."""
    if choice != "auto":
        return choice
    return "sim" if str(metadata.get("mode", "")).strip() == "lockstep" else "wall"


class Recorder(Node):
    """Record the cell's topics to one MCAP file until :meth:`close` (or node destruction)."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        values = declare_parameters(self, SPECS, on_change=self._on_change)
        path = values["path"] or default_path()
        if os.path.isdir(path):
            path = default_path(path)
        if os.path.exists(path):
            raise ParameterRefused(f"{self.get_name()}: parameter 'path' refused: {path} exists "
                                   f"(the recorder never overwrites a bag)")
        meta = metadata_from_yaml(values["metadata_yaml"])
        meta.setdefault("recorder_node", self.get_fully_qualified_name())
        self.path = os.path.abspath(path)
        self.log_time = log_clock(values["log_time"], meta)
        options = dict(flush_period_s=values["flush_period_s"], compression=values["compression"],
                       metadata={CELL_METADATA: meta}, log_time=self.log_time)
        self._sink = ProcessSink(self.path, priority=values["realtime_priority"], **options) \
            if values["writer"] == "process" else LocalSink(BagWriter(self.path, **options), yield_gil=True)
        self.flush_period_s = values["flush_period_s"]
        self._finished = False
        self._failure: str | None = None
        self.message_counts: dict[str, int] = {}
        self._queue: collections.deque = collections.deque()
        self._wake = threading.Event()
        self._closing = False
        self._subs = []
        self._publisher_info: dict[str, tuple[list, str]] = {}    # resolved topic -> (QoS profiles, type hash)
        for rel in values["topics"]:
            type_name = layout.ALL_MESSAGE_TYPES[rel]
            profile = qos.RECORDER_LATCHED if rel == layout.PLANNED_PATH else qos.RECORDER
            state: dict = {}
            # over the bus: the samples of this process's nodes, in publish order, none dropped
            sub = subscribe_serialized(self, message_class(type_name), rel, self._callback(rel, type_name, state),
                                       profile)
            state["resolved"] = sub.topic_name
            self._subs.append(sub)
            self.message_counts[rel] = 0
        self._pub_matches = self.create_publisher(DiagnosticArray, layout.DIAGNOSTICS, qos.STREAM)
        # on the steady clock: with use_sim_time (a lock-step launch) ROS time stands still until the plant's
        # first step, and the plant waits for this report (measured: a launched lock-step cell never started)
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._match_timer = self.create_timer(MATCH_REPORT_PERIOD_S, self._report_matches, clock=self._steady_clock)
        self._thread = threading.Thread(target=self._write_loop, name="recorder-writer", daemon=True)
        self._thread.start()
        self.get_logger().info(f"recording {len(self._subs)} topics to {self.path} (log time: {self.log_time})")

    # ---- callbacks (the executor's thread: receive time and a queue append, nothing else) -----------
    def _report_matches(self) -> None:
        """Publishers matched per recorded topic (the DDS match, not the graph's list), on `diagnostics`:
        the plant starts once the recorder has matched every topic it must record; less often once the
        plant has started."""
        started = bool(self.message_counts.get(layout.JOINT_STATES))
        if started and self._match_timer.timer_period_ns < MATCH_REPORT_RUNNING_PERIOD_S * 1e9:
            self.destroy_timer(self._match_timer)   # (a cancelled timer of the EventsExecutor kept firing)
            self._match_timer = self.create_timer(MATCH_REPORT_RUNNING_PERIOD_S, self._report_matches,
                                                  clock=self._steady_clock)
        matched = self.matched_publishers()
        if not started:
            # the graph's view of each matched topic's publishers now, for its channel at its first message:
            # those queries (1-2 ms a topic) at the first sample held the first periods of a one-process cell
            for (rel, n), sub in zip(matched.items(), self._subs):
                if n and sub.topic_name not in self._publisher_info:
                    self._publisher_info[sub.topic_name] = self._graph_info(sub.topic_name,
                                                                            layout.ALL_MESSAGE_TYPES[rel])
        self._pub_matches.publish(wire.encode_diagnostic_array(0, [
            (DiagnosticStatus.OK, MATCH_STATUS, "matched publishers per topic", "fivebar",
             [(rel, str(n)) for rel, n in matched.items()])]))

    def matched_publishers(self) -> dict[str, int]:
        """Publishers matched per recorded topic: DDS's match, or the bus's publishers for a topic taken
        from the intra-process bus."""
        return {rel: sub.bus.publisher_count(sub.topic_name) if isinstance(sub, BusSubscription)
                else sub.get_publisher_count() for rel, sub in zip(self.message_counts, self._subs)}

    def _callback(self, rel: str, type_name: str, state: dict):
        index = ARRAY_STAMP_INDEX.get(rel)
        state["topic"] = None
        queue, counts, wake = self._queue, self.message_counts, self._wake

        def on_message(data: bytes) -> None:
            now = time.time_ns()
            if self._closing:
                return
            topic = state["topic"]
            if topic is None:
                topic = state["topic"] = self._register(state["resolved"], type_name)
                wake.set()
            queue.append((topic, type_name, index, data, now))
            counts[rel] += 1

        return on_message

    def _graph_info(self, topic: str, type_name: str) -> tuple[list, str]:
        """The QoS profiles and the type hash that ``topic``'s publishers offer, from the graph."""
        profiles, hashes = [], []
        try:
            for info in self.get_publishers_info_by_topic(topic):
                profiles.append(qos_to_dict(info.qos_profile))
                h = type_hash_from_endpoint(info)
                if h:
                    hashes.append(h)
        except Exception as exc:  # noqa: BLE001 - the graph query is best effort
            self.get_logger().warning(f"{topic}: no publisher info ({exc})")
        return profiles, hashes[0] if hashes else type_hash(type_name)

    def _register(self, topic: str, type_name: str) -> str:
        """The channel of ``topic`` (at its first message), with its publishers' QoS and type hash: as the
        match reports before the start saw them, else from the graph now."""
        profiles, hash_ = self._publisher_info.pop(topic, None) or self._graph_info(topic, type_name)
        self._queue.append((topic, type_name, profiles, hash_, None))
        return topic

    # ---- the writer thread -------------------------------------------------------------------------
    def _drain(self) -> None:
        """Hand the queued messages to the sink in batches of at most DRAIN_BATCH (written here, letting
        the executor's thread run after each one, or by the writer process); an empty batch when the
        queue is empty (a quiet chunk is still flushed on time)."""
        queue = self._queue
        while True:
            self._sink.send([queue.popleft() for _ in range(min(len(queue), DRAIN_BATCH))])
            if not queue:
                return

    def _write_loop(self) -> None:
        try:
            while not self._closing:
                self._wake.wait(min(self.flush_period_s / 4.0, DRAIN_PERIOD_S))
                self._wake.clear()
                self._drain()
        except OSError as exc:   # a full or vanished disk, a dead writer process: say so once, stop receiving
            self._closing = True
            self._failure = f"writing {self.path} failed ({exc})"
            self.get_logger().error(f"{self.failure()}; recording stopped")

    def failure(self) -> str | None:
        """Why the recorder can no longer write its bag (its writer process dead, a full disk), or None."""
        sink = self._sink.failure()
        return f"writing {self.path} failed ({sink})" if sink else self._failure

    def _on_change(self, name: str, value) -> None:
        if name == "flush_period_s":
            self.flush_period_s = float(value)
            self._sink.set_flush_period(self.flush_period_s)
            self._wake.set()

    # ---- end ---------------------------------------------------------------------------------
    def close(self) -> None:
        """Write every message received so far and finish the file (summary and index). Idempotent;
        later messages are dropped."""
        if self._finished:
            return
        self._finished = self._closing = True
        self._wake.set()
        self._thread.join()
        try:
            self._drain()
            total = self._sink.finish()
        except OSError as exc:
            print(f"[recorder] finishing {self.path} failed ({exc})", file=sys.stderr)
            return
        text = f"wrote {total} messages to {self.path}"
        if self.context.ok():
            self.get_logger().info(text)
        else:  # after SIGINT the context is down and /rosout can no longer be published
            print(f"[recorder] {text}", file=sys.stderr)

    def destroy_node(self):
        self.close()
        return super().destroy_node()


def main(args=None):
    return run_nodes([Recorder], args)
