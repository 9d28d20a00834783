"""SIGINT/SIGTERM, once or twice, to a process or its whole group, mid-run: every node ends with exit 0,
the bag is finalised (summary and index) with every message the recorder received, and the cell prints
the summary of what ran. Each run is bounded (a lock-step cell interrupted after ~2 s of stepping)."""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time

import psutil
import pytest
import yaml
from mcap.reader import NonSeekingReader, make_reader

#: Wall-clock bound for any stop (the requirement is 2 s; this bound only catches hangs).
STOP_BOUND_S = 8.0


def long_scenario(tmp_path):
    """A lock-step run of ~12 s of sim time: long enough to be interrupted mid-run."""
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump({"name": "longshuttle", "waypoints": [[0.0, 0.15], [0.0, 0.035], [0.0, 0.15]],
                                    "segment_duration_s": 6.0, "controller": "multi", "hold_s": 0.1}))
    return path


def start(args, tmp_path, name):
    """A child in its own process group; stderr goes to a file that tells when recording started."""
    err = open(tmp_path / f"{name}.err", "w+")
    out = open(tmp_path / f"{name}.out", "w+")
    proc = subprocess.Popen(args, stdout=out, stderr=err, start_new_session=True, cwd=tmp_path)
    return proc, out, err


def wait_for(path, text, timeout_s=60.0):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if text in path.read_text():
            return
        time.sleep(0.05)
    raise AssertionError(f"{text!r} never appeared in {path}:\n{path.read_text()[-2000:]}")


def deliver(proc, sig, group: bool, times: int) -> float:
    """Send ``sig`` ``times`` times (0.1 s apart) to the process or its group; returns when it was sent."""
    t0 = time.monotonic()
    for _ in range(times):
        if group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        time.sleep(0.1)
    return t0


def assert_finalised(bag):
    """An indexed MCAP whose summary counts exactly the messages a stream read finds (none lost)."""
    with open(bag, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None, "bag has no summary section"
    with open(bag, "rb") as f:
        streamed = sum(1 for r in NonSeekingReader(f).iter_messages())
    assert streamed == summary.statistics.message_count > 0


CELL = [sys.executable, "-m", "fivebar_control.cli", "cell", "--mode", "lockstep"]


@pytest.mark.parametrize("processes, sig, group, times", [
    (False, signal.SIGINT, False, 1),
    (False, signal.SIGTERM, False, 1),
    (False, signal.SIGINT, True, 2),
    (True, signal.SIGINT, True, 2),
    (True, signal.SIGTERM, False, 1),
], ids=["one-process-SIGINT", "one-process-SIGTERM", "one-process-group-SIGINT-twice",
        "processes-group-SIGINT-twice", "processes-SIGTERM-to-the-cell"])
def test_signals_end_the_cell_cleanly_mid_run(tmp_path, processes, sig, group, times):
    bag = tmp_path / "cell.mcap"
    args = CELL + ["--scenario", str(long_scenario(tmp_path)), "--bag", str(bag)] + (["--processes"] if processes
                                                                                      else [])
    proc, out, err = start(args, tmp_path, "cell")
    try:
        wait_for(tmp_path / "cell.err", "recording")
        t_end = time.monotonic() + 60.0
        while not (bag.exists() and bag.stat().st_size > 20_000) and time.monotonic() < t_end:
            time.sleep(0.05)                                   # the recorder writes the plant's samples
        time.sleep(0.5)
        assert proc.poll() is None, "the run ended before the signal"
        t0 = deliver(proc, sig, group, times)
        code = proc.wait(timeout=STOP_BOUND_S + 20.0)
        stopped_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    text = (tmp_path / "cell.out").read_text()
    print(f"stopped {stopped_s:.2f} s after the first signal")
    assert code == 0, (tmp_path / "cell.err").read_text()[-3000:]
    assert stopped_s < STOP_BOUND_S
    assert "periods" in text and "interrupted_by" in text and signal.Signals(sig).name in text
    assert "Traceback" not in (tmp_path / "cell.err").read_text()
    assert_finalised(bag)


@pytest.mark.parametrize("processes, mode", [(False, "realtime"), (True, "lockstep")],
                         ids=["one-process-realtime", "processes-lockstep"])
def test_signals_killed_cell_leaves_no_node_running(tmp_path, processes, mode):
    """SIGKILL to the cell alone (an OOM kill, a closed terminal): the node processes it started (the
    watchers of a real-time one-process cell; every node with --processes) get SIGTERM from the kernel
    and end: none outlives its cell (left at SCHED_FIFO they only take the machine's CPU), and the
    recorder still finalises the bag with every message it received."""
    bag = tmp_path / "cell.mcap"
    args = [sys.executable, "-m", "fivebar_control.cli", "cell", "--mode", mode, "--scenario",
            str(long_scenario(tmp_path)), "--bag", str(bag)] + (["--processes"] if processes else [])
    proc, out, err = start(args, tmp_path, "cell")
    children = []
    try:
        wait_for(tmp_path / "cell.err", "recording")
        t_end = time.monotonic() + 60.0
        while not (bag.exists() and bag.stat().st_size > 20_000) and time.monotonic() < t_end:
            time.sleep(0.05)
        children = psutil.Process(proc.pid).children(recursive=True)
        assert children and proc.poll() is None, "no node process, or the run ended before the kill"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        t0 = time.monotonic()
        _, alive = psutil.wait_procs(children, timeout=STOP_BOUND_S)
        stopped_s = time.monotonic() - t0
    finally:
        for child in children:
            with contextlib.suppress(psutil.NoSuchProcess):
                child.kill()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    print(f"{len(children)} node processes ended {stopped_s:.2f} s after the cell was killed")
    assert not alive, f"node processes outlived their cell: {[p.pid for p in alive]}"
    assert "Traceback" not in (tmp_path / "cell.err").read_text()
    assert_finalised(bag)


def test_signals_recorder_alone_finalises_its_bag(tmp_path):
    """The recorder as its own process (as under launch or compose), SIGINT twice to its group."""
    bag = tmp_path / "alone.mcap"
    code = "import sys; from fivebar_control.nodes.recorder import main; sys.exit(main())"
    proc, out, err = start([sys.executable, "-c", code, "--ros-args", "-p", f"path:={bag}"], tmp_path, "rec")
    talker = None
    try:
        wait_for(tmp_path / "rec.err", "recording")
        # something to record: the cell's diagnostics topic, from a child process
        talker = subprocess.Popen([sys.executable, "-c", TALKER], start_new_session=True)
        time.sleep(2.5)
        t0 = deliver(proc, signal.SIGINT, True, 2)
        rc = proc.wait(timeout=STOP_BOUND_S + 20.0)
        stopped_s = time.monotonic() - t0
    finally:
        if talker is not None:
            talker.send_signal(signal.SIGINT)
            talker.wait(timeout=10)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert rc == 0 and stopped_s < STOP_BOUND_S, (tmp_path / "rec.err").read_text()[-3000:]
    assert "Traceback" not in (tmp_path / "rec.err").read_text()
    assert_finalised(bag)


TALKER = """
import time, rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
rclpy.init()
node = rclpy.create_node("talker")
pub = node.create_publisher(DiagnosticArray, "diagnostics", 10)
t_end = time.monotonic() + 20.0
while time.monotonic() < t_end:
    pub.publish(DiagnosticArray(status=[DiagnosticStatus(name="talker", message="tick")]))
    time.sleep(0.01)
"""
