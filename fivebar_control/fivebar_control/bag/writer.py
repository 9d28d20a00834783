"""MCAP writer in the rosbag2 profile (what ``ros2 bag record -s mcap`` writes, readable by rosbag2,
rosbags, mcap_ros2 and Foxglove).

* header profile ``ros2``; one schema per type, encoding ``ros2msg``, data = the full concatenated
  definition (:func:`definitions.message_definition`); channels with message encoding ``cdr`` and the
  metadata ``offered_qos_profiles`` (rosbag2 YAML list of QoS) and ``topic_type_hash`` (RIHS01);
* messages carry ``log_time`` = receive time (wall clock), or sim time in lock-step bags
  (``log_time="sim"``: then ``ros2 bag play`` replays at the recording's sim pace, not its wall pace),
  and ``publish_time`` = the source stamp [ns]; which clock the log times are is said in the
  ``fivebar_writer`` metadata (``log_time``) and in the rosbag2 record's ``custom_data``;
* the chunk in progress is written out at least every ``flush_period_s`` (checked on every write and
  by :meth:`BagWriter.maybe_flush`, which a recorder calls from a timer when the topics go quiet), so a
  SIGKILLed recorder loses at most about ``flush_period_s`` of messages; a file cut that way has no
  summary, and :mod:`.reader` / :mod:`.recover` still read every complete message;
* metadata records (``add_metadata``) are flushed at once, so they survive a kill;
* :meth:`BagWriter.finish` writes the ``rosbag2`` metadata record (``serialized_metadata``: the YAML
  of rosbag2's BagMetadata, as rosbag2_storage_mcap's ``update_metadata`` writes it, so that
  ``ros2 bag info`` shows the distro, the topics and their counts), then the summary section and index.
"""
from __future__ import annotations

import json
import os
import time
from typing import IO, Iterable, Mapping

from mcap.writer import CompressionType, Writer

from .definitions import message_definition, type_hash

PROFILE = "ros2"
LIBRARY = "fivebar_control.bag (mcap-python 1.6)"
#: Name of the metadata record holding the run description (scenario YAML, parameters, controller, mode).
CELL_METADATA = "fivebar_cell"
#: Name of the metadata record written by :meth:`BagWriter.finish` (message counts, end reason).
RECORDING_METADATA = "fivebar_recording"
#: Name of the metadata record the writer itself writes at open (flush period, compression, start time).
WRITER_METADATA = "fivebar_writer"
#: Name of rosbag2's own metadata record (key ``serialized_metadata``).
ROSBAG2_METADATA = "rosbag2"
#: rosbag2 BagMetadata version of Jazzy.
ROSBAG2_VERSION = 9
LOG_TIMES = ("wall", "sim")
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}

# rmw "infinite" duration as rosbag2 (Jazzy) writes it for unset deadline/lifespan/lease
_INFINITE_NS = 0x7FFFFFFFFFFFFFFF


def _duration(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def qos_to_dict(qos) -> dict:
    """One rclpy QoSProfile as the rosbag2 (metadata v9, Jazzy) mapping."""
    def name(policy) -> str:
        return str(getattr(policy, "name", policy)).lower()

    def dur(d) -> dict:
        ns = int(d.nanoseconds) if d is not None else 0
        return _duration(ns)

    return {
        "history": name(qos.history), "depth": int(qos.depth), "reliability": name(qos.reliability),
        "durability": name(qos.durability), "deadline": dur(qos.deadline), "lifespan": dur(qos.lifespan),
        "liveliness": name(qos.liveliness), "liveliness_lease_duration": dur(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(profiles: Iterable) -> str:
    """The ``offered_qos_profiles`` string: a YAML list of rosbag2 QoS mappings (rclpy profiles or dicts)."""
    import yaml
    items = [p if isinstance(p, Mapping) else qos_to_dict(p) for p in profiles]
    if not items:
        return ""
    return yaml.safe_dump(items, default_flow_style=False, sort_keys=False).strip()


class BagWriter:
    """Write one MCAP bag; ``add_topic`` (or the first ``write`` with ``type_name``) before messages."""

    def __init__(self, path_or_stream: str | IO[bytes], *, flush_period_s: float = 1.0,
                 compression: str = "zstd", chunk_size: int = 1 << 20, library: str = LIBRARY,
                 metadata: Mapping[str, Mapping[str, str]] | None = None, log_time: str = "wall"):
        if log_time not in LOG_TIMES:
            raise ValueError(f"log_time must be one of {LOG_TIMES}, got {log_time!r}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
        if not flush_period_s > 0:
            raise ValueError(f"flush_period_s must be > 0, got {flush_period_s!r}")
        self._own = isinstance(path_or_stream, (str, bytes)) or hasattr(path_or_stream, "__fspath__")
        self._stream = open(path_or_stream, "wb") if self._own else path_or_stream
        self.path = str(path_or_stream) if self._own else getattr(path_or_stream, "name", None)
        self.flush_period_s = float(flush_period_s)
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=COMPRESSIONS[compression])
        self._writer.start(profile=PROFILE, library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._types: dict[str, str] = {}
        self._sequence: dict[str, int] = {}
        self.message_counts: dict[str, int] = {}
        self._last_flush = time.monotonic()
        self._pending = 0
        self.finished = False
        self.log_time = log_time
        self.compression = compression
        self._qos: dict[str, str] = {}
        self._hashes: dict[str, str] = {}
        self._time_range: list[int] = []
        self.add_metadata(WRITER_METADATA, {"flush_period_s": repr(self.flush_period_s), "compression": compression,
                                            "library": library, "opened_wall_time_ns": str(time.time_ns()),
                                            "log_time": log_time})
        for name, data in (metadata or {}).items():
            self.add_metadata(name, data)
        self.flush()

    # ---- registration ----------------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, *, qos_profiles: Iterable = (),
                  topic_type_hash: str | None = None, definition: str | None = None) -> int:
        """Register ``topic`` (idempotent); returns the channel id."""
        if topic in self._channels:
            if self._types[topic] != type_name:
                raise ValueError(f"{topic}: already registered as {self._types[topic]}, not {type_name}")
            return self._channels[topic]
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = definition if definition is not None else message_definition(type_name)
            schema_id = self._writer.register_schema(name=type_name, encoding="ros2msg", data=text.encode())
            self._schemas[type_name] = schema_id
        meta = {"offered_qos_profiles": qos_profiles_yaml(qos_profiles),
                "topic_type_hash": topic_type_hash or type_hash(type_name) or ""}
        cid = self._writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema_id, metadata=meta)
        self._channels[topic], self._types[topic] = cid, type_name
        self._qos[topic], self._hashes[topic] = meta["offered_qos_profiles"], meta["topic_type_hash"]
        self._sequence[topic] = 0
        self.message_counts[topic] = 0
        return cid

    # ---- data ------------------------------------------------------------------------------
    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
              type_name: str | None = None) -> None:
        """One serialized (CDR) message: log time = receive time, publish time = source stamp [ns]."""
        cid = self._channels.get(topic)
        if cid is None:
            if type_name is None:
                raise KeyError(f"{topic}: add_topic() it first (or pass type_name)")
            cid = self.add_topic(topic, type_name)
        seq = self._sequence[topic] = self._sequence[topic] + 1
        self._writer.add_message(channel_id=cid, log_time=int(log_time_ns), data=data,
                                 publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                                 sequence=seq)
        self.message_counts[topic] += 1
        self._pending += 1
        t = int(log_time_ns)
        if self._time_range:
            r = self._time_range
            r[0], r[1] = min(r[0], t), max(r[1], t)
        else:
            self._time_range = [t, t]
        if time.monotonic() - self._last_flush >= self.flush_period_s:
            self.flush()

    def maybe_flush(self, now: float | None = None) -> bool:
        """Flush if the last flush is ``flush_period_s`` old and messages are pending; True if flushed."""
        now = time.monotonic() if now is None else now
        if self._pending and now - self._last_flush >= self.flush_period_s:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Write the chunk in progress and everything buffered to the file (no fsync); nothing while
        no message is pending (an idle recorder writes no chunks)."""
        if self.finished or not self._pending:
            return
        self._writer.flush()
        self._last_flush = time.monotonic()
        self._pending = 0

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record (string -> string), written to the file at once."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self._writer.flush()

    def finish(self, metadata: Mapping[str, Mapping[str, str]] | None = None) -> None:
        """Final metadata, summary section and footer; closes a file opened by path. Idempotent."""
        if self.finished:
            return
        for name, data in (metadata or {}).items():
            self.add_metadata(name, data)
        self.add_metadata(RECORDING_METADATA, {"message_counts": json.dumps(self.message_counts, sort_keys=True),
                                               "closed_wall_time_ns": str(time.time_ns())})
        self.add_metadata(ROSBAG2_METADATA, {"serialized_metadata": self.rosbag2_metadata()})
        self._writer.finish()
        self.finished = True
        if self._own:
            self._stream.close()
        else:
            self._stream.flush()

    close = finish

    def rosbag2_metadata(self) -> str:
        """rosbag2's BagMetadata (version 9, Jazzy) of what was written, as YAML."""
        import yaml
        start, end = self._time_range or (0, 0)
        count = sum(self.message_counts.values())
        name = os.path.basename(self.path) if self.path else ""
        topics = [{"topic_metadata": {"name": t, "type": self._types[t], "serialization_format": "cdr",
                                      "offered_qos_profiles": self._qos[t], "type_description_hash": self._hashes[t]},
                   "message_count": self.message_counts[t]} for t in self._channels]
        info = {"version": ROSBAG2_VERSION, "storage_identifier": "mcap", "duration": {"nanoseconds": end - start},
                "starting_time": {"nanoseconds_since_epoch": start}, "message_count": count,
                "topics_with_message_count": topics, "compression_format": "", "compression_mode": "",
                "relative_file_paths": [name],
                "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                           "duration": {"nanoseconds": end - start}, "message_count": count}],
                "custom_data": {"fivebar_log_time": self.log_time},
                "ros_distro": os.environ.get("ROS_DISTRO", "jazzy")}
        return yaml.safe_dump(info, default_flow_style=False, sort_keys=False)

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.finish()
