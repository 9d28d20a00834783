"""Where a recorder's queued messages are written: here (:class:`LocalSink` on a :class:`.BagWriter`), or
in a writer process (:class:`ProcessSink`, ``python -m fivebar_control.bag.sink``, a LocalSink there).
Both take batches (:meth:`send`), a new flush period and :meth:`finish` (the messages written), and say
why they can no longer write (:meth:`failure`). ROS-free.

Queue entries, as the recorder's callbacks make them: a registration ``(topic, type, qos mappings,
type hash, None)`` or a message ``(topic, type, stamp field index or None, CDR bytes, receive time [ns])``.

Why a process: writing costs ~8 us of Python a message (the stamp, mcap's records, compression), about
a hundred microseconds of every period of a lock-step cell that records in its own process; under
that process's GIL it lands between the control path's callbacks. The writer process does it on the other
core; the recorder's writer thread only pickles batches into a pipe (~1 us a message, the write itself
without the GIL). A full pipe blocks that thread, never a control callback, and nothing is dropped. The
process finishes the bag when its input ends, also when the recorder's process died (the pipe closes),
and ignores SIGINT/SIGTERM (a terminal's Ctrl-C reaches the whole group: the recorder decides). It runs
at the recorder's ``realtime_priority`` (0: normal scheduling, not the SCHED_FIFO of a real-time cell it
would otherwise inherit).
"""
from __future__ import annotations

import json
import os
import pickle
import signal
import struct
import subprocess
import sys
import time

from fivebar_msgs_py.realtime import SchedulingRequest, apply_scheduling

from . import cdr
from .writer import BagWriter

#: MCAP times are uint64 ns; a message stamp outside [0, 2**63) (negative sec, garbage) is not used as one.
MCAP_TIME_LIMIT_NS = 1 << 63
_FRAME = struct.Struct("<I")


class LocalSink:
    """Queue entries into a BagWriter, here: log time = receive time, or in sim mode the message's stamp
    (else the latest stamp seen); publish time = the stamp, else the log time. ``yield_gil``: let other
    threads run after each message (a thread holding the GIL keeps it up to the switch interval, 5 ms,
    otherwise: the recorder's writer thread beside the executor's)."""

    def __init__(self, writer: BagWriter, yield_gil: bool = False):
        self.writer = writer
        self.yield_gil = yield_gil
        self.sim = writer.log_time == "sim"
        self.sim_now = 0

    def put(self, entry: tuple) -> None:
        topic, type_name, extra, data, now = entry
        if now is None:                        # a registration: (topic, type, profiles, hash, None)
            self.writer.add_topic(topic, type_name, qos_profiles=extra, topic_type_hash=data)
            return
        stamp = cdr.source_stamp_ns(type_name, data, extra)
        if stamp is not None and not 0 <= stamp < MCAP_TIME_LIMIT_NS:
            stamp = None                       # a hostile or broken stamp is no time: the receive clock
        if self.sim:
            if stamp is not None and stamp > self.sim_now:
                self.sim_now = stamp
            log = self.sim_now if stamp is None else stamp
        else:
            log = now
        self.writer.write(topic, data, log, log if stamp is None else stamp)

    def send(self, entries: list) -> None:
        """Write the entries, then flush a chunk if one is due (an empty batch: only that)."""
        for entry in entries:
            if self.yield_gil:
                time.sleep(0)
            self.put(entry)
        self.writer.maybe_flush()

    def set_flush_period(self, seconds: float) -> None:
        self.writer.flush_period_s = float(seconds)

    def failure(self) -> str | None:
        """Always None: a failed write raises OSError in :meth:`send` itself."""
        return None

    def finish(self) -> int:
        """Finish the bag; returns the messages written."""
        self.writer.finish()
        return sum(self.writer.message_counts.values())


class ProcessSink:
    """A writer process for one bag (BagWriter's arguments; ``priority``: its SCHED_FIFO priority, 0 for
    normal scheduling); :meth:`send` batches of entries, then :meth:`finish`. A dead writer process makes
    :meth:`send` raise OSError, and :meth:`failure` say so at once."""

    def __init__(self, path: str, *, flush_period_s: float, compression: str, metadata: dict, log_time: str,
                 priority: int = 0):
        options = {"path": path, "flush_period_s": flush_period_s, "compression": compression,
                   "metadata": metadata, "log_time": log_time, "priority": SchedulingRequest(priority).priority}
        self._finishing = False
        self._proc = subprocess.Popen([sys.executable, "-m", __name__, json.dumps(options)],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        # the bag exists (its header and metadata written) before the recorder subscribes: start-up
        # imports take ~1 s without cached bytecode, and an unwritable path fails here, not later
        if self._proc.stdout.readline().strip() != b'{"ready": true}':
            self._proc.wait(timeout=10.0)
            raise OSError(f"the bag's writer process did not open {path} (exit code {self._proc.returncode})")

    def _frame(self, obj) -> None:
        blob = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        self._proc.stdin.write(_FRAME.pack(len(blob)) + blob)
        self._proc.stdin.flush()

    def send(self, entries: list) -> None:
        """Entries to write (an empty batch lets the process flush a quiet chunk on time)."""
        self._frame(entries)

    def set_flush_period(self, seconds: float) -> None:
        self._frame(("flush_period_s", float(seconds)))

    @property
    def pid(self) -> int:
        return self._proc.pid

    def failure(self) -> str | None:
        """Why the writer process can no longer write (it exited before :meth:`finish`), or None."""
        code = None if self._finishing else self._proc.poll()
        return None if code is None else f"the bag's writer process exited with code {code}"

    def finish(self, timeout_s: float = 120.0) -> int:
        """End the input; the process finishes the bag. Returns the messages written; OSError when the
        process failed (its error is on stderr)."""
        self._finishing = True
        out, _ = self._proc.communicate(timeout=timeout_s)
        if self._proc.returncode != 0:
            raise OSError(f"the bag's writer process exited with code {self._proc.returncode}")
        return int(json.loads(out)["messages"])


def _read_exact(stream, n: int) -> bytes | None:
    data = stream.read(n)
    return data if len(data) == n else None


def main(argv: list[str]) -> int:
    """The writer process: frames (uint32 length + pickle) on stdin until it ends, then finish; prints
    {"messages": N} on stdout."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    options = json.loads(argv[1])
    apply_scheduling(SchedulingRequest(options["priority"]), "the recorder's writer process")
    sink = LocalSink(BagWriter(options["path"], flush_period_s=options["flush_period_s"],
                               compression=options["compression"], metadata=options["metadata"],
                               log_time=options["log_time"]))
    print(json.dumps({"ready": True}), flush=True)
    stdin = sys.stdin.buffer
    try:
        while True:
            head = _read_exact(stdin, _FRAME.size)
            blob = _read_exact(stdin, _FRAME.unpack(head)[0]) if head is not None else None
            if blob is None:                   # the input ended (or the recorder's process is gone)
                break
            obj = pickle.loads(blob)
            if isinstance(obj, tuple) and obj[0] == "flush_period_s":
                sink.set_flush_period(obj[1])
            else:
                sink.send(obj)
        total = sink.finish()
    except OSError as exc:                     # a full or vanished disk
        print(f"[recorder writer] writing {options['path']} failed ({exc})", file=sys.stderr)
        return 1
    try:
        print(json.dumps({"messages": total}), flush=True)
    except BrokenPipeError:                    # the recorder's process is gone: nobody asks any more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # (else again at exit: Python's docs)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
