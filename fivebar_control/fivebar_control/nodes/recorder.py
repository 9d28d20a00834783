"""The cell's recorder: raw (CDR) subscriptions to the cell's topics, written to an MCAP bag in the
rosbag2 profile (see :mod:`fivebar_control.bag.writer`).

Parameters (read-only unless said otherwise):
  path            output .mcap file ('' = fivebar_<UTC date>_<time>.mcap in the working directory;
                  an existing directory gets that name inside it; an existing file is refused)
  topics          topics to record, names of fivebar_msgs_py.layout.MESSAGE_TYPES (default: all);
                  relative names resolve in the node's namespace
  flush_period_s  the chunk in progress is written at least this often [s] (changeable at run time):
                  a SIGKILLed recorder loses at most about this much
  compression     zstd | lz4 | none
  metadata_yaml   a YAML mapping written as the bag's 'fivebar_cell' metadata (scenario, parameters,
                  controller, mode, ...; non-string values are stored as YAML text)

``message_counts`` counts the messages written per topic, keyed by the names of the ``topics``
parameter (fivebar_msgs_py.layout names: 'joint_states', '/clock', ...); the bag holds the resolved
names ('/joint_states', '/cell1/joint_states', '/clock').

Log time = receive time (time.time_ns()); publish time = the message's own stamp (header stamp, the
Clock value, the array's stamp_ns / state_stamp_ns field), else the receive time. A topic's channel
is created at its first message, with the publishers' offered QoS and type hash from the graph.
"""
from __future__ import annotations

import datetime as _dt
import os
import sys
import time

import yaml
from rclpy.node import Node

from fivebar_msgs_py import layout, qos
from fivebar_msgs_py.node_tools import (ParameterRefused, ParameterSpec, declare_parameters, run_nodes,
                                        yaml_mapping_problem)

from ..bag import cdr
from ..bag.definitions import message_class, type_hash, type_hash_from_endpoint
from ..bag.writer import CELL_METADATA, COMPRESSIONS, BagWriter

#: Index of the stamp inside the Float64MultiArray payload of each array topic.
ARRAY_STAMP_INDEX = {layout.COMMAND: layout.COMMAND_FIELDS.index("state_stamp_ns"),
                     layout.CTC_COMMAND: layout.COMMAND_FIELDS.index("state_stamp_ns"),
                     layout.VC_COMMAND: layout.COMMAND_FIELDS.index("state_stamp_ns"),
                     layout.DESIRED_MOTION: layout.DESIRED_FIELDS.index("stamp_ns"),
                     layout.SUPERVISOR_STATUS: layout.SUPERVISOR_FIELDS.index("state_stamp_ns")}


def _check_topics(value) -> str | None:
    unknown = [t for t in value if t not in layout.MESSAGE_TYPES]
    if unknown:
        return f"unknown topic(s) {unknown}; the cell's are {list(layout.MESSAGE_TYPES)}"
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
)


def metadata_from_yaml(text: str) -> dict[str, str]:
    """'fivebar_cell' metadata (str -> str) from a YAML mapping; non-strings become YAML text."""
    if not text:
        return {}
    data = yaml.safe_load(text) or {}
    return {str(k): v if isinstance(v, str) else yaml.safe_dump(v, sort_keys=False) for k, v in data.items()}


def default_path(directory: str = ".") -> str:
    return os.path.join(directory, f"fivebar_{_dt.datetime.now(_dt.timezone.utc):%Y%m%d_%H%M%S}.mcap")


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
        self._writer = BagWriter(self.path, flush_period_s=values["flush_period_s"],
                                 compression=values["compression"], metadata={CELL_METADATA: meta})
        self.message_counts: dict[str, int] = {}
        self._subs = []
        for rel in values["topics"]:
            type_name = layout.MESSAGE_TYPES[rel]
            profile = qos.RECORDER_LATCHED if rel == layout.PLANNED_PATH else qos.RECORDER
            state: dict = {}
            sub = self.create_subscription(message_class(type_name), rel, self._callback(rel, type_name, state),
                                           profile, raw=True)
            state["resolved"] = sub.topic_name
            self._subs.append(sub)
            self.message_counts[rel] = 0
        self._timer = None
        self._start_timer(values["flush_period_s"])
        self.get_logger().info(f"recording {len(self._subs)} topics to {self.path}")

    # ---- callbacks ---------------------------------------------------------------------------
    def _callback(self, rel: str, type_name: str, state: dict):
        index = ARRAY_STAMP_INDEX.get(rel)
        state["topic"] = None
        writer, counts = self._writer, self.message_counts
        stamp_of = cdr.source_stamp_ns

        def on_message(data: bytes) -> None:
            now = time.time_ns()
            topic = state["topic"]
            if topic is None:
                topic = state["topic"] = self._register(state["resolved"], type_name)
            if writer.finished:
                return
            stamp = stamp_of(type_name, data, index)
            writer.write(topic, data, now, now if stamp is None else stamp)
            counts[rel] += 1

        return on_message

    def _register(self, topic: str, type_name: str) -> str:
        profiles, hashes = [], []
        try:
            for info in self.get_publishers_info_by_topic(topic):
                profiles.append(info.qos_profile)
                h = type_hash_from_endpoint(info)
                if h:
                    hashes.append(h)
        except Exception as exc:  # noqa: BLE001 - the graph query is best effort
            self.get_logger().warning(f"{topic}: no publisher info ({exc})")
        self._writer.add_topic(topic, type_name, qos_profiles=profiles,
                               topic_type_hash=hashes[0] if hashes else type_hash(type_name))
        return topic

    def _on_change(self, name: str, value) -> None:
        if name == "flush_period_s":
            self._writer.flush_period_s = float(value)
            self._start_timer(float(value))

    def _start_timer(self, period: float) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
        self._timer = self.create_timer(max(period / 4.0, 0.005), self._tick)

    def _tick(self) -> None:
        if not self._writer.finished:
            self._writer.maybe_flush()

    # ---- end ---------------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the file (summary and index). Idempotent; later messages are dropped."""
        if not self._writer.finished:
            self._writer.finish()
            total = sum(self.message_counts.values())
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
