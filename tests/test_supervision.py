"""ProcessSupervisor (fivebar_control.supervision, ROS-free): restarts of a dead restartable node wait
the back-off and never less than the minimum delay (the cell's DDS lease); a node that may not be
restarted ends the run."""
from __future__ import annotations

import sys
import time

import pytest

from fivebar_control.supervision import NodeFailure, ProcessSupervisor

DIES = [sys.executable, "-c", "import sys; sys.exit(1)"]
LIVES = [sys.executable, "-c", "import time; time.sleep(30)"]


def poll_until(procs: ProcessSupervisor, done, timeout_s: float = 20.0) -> None:
    t_end = time.monotonic() + timeout_s
    while not done() and time.monotonic() < t_end:
        procs.poll()
        time.sleep(0.01)


@pytest.mark.parametrize("backoff_s, min_restart_delay_s", [(0.01, 0.6), (0.8, 0.1)],
                         ids=["minimum-delay-longer", "backoff-longer"])
def test_supervision_restart_waits_for_the_backoff_and_the_minimum_delay(backoff_s, min_restart_delay_s):
    procs = ProcessSupervisor({"dies": DIES}, env={}, restartable=("dies",), max_restarts=1, backoff_s=backoff_s,
                              min_restart_delay_s=min_restart_delay_s, log=lambda text: None)
    procs.start()
    try:
        poll_until(procs, lambda: procs.restarts["dies"] == 1)
        first = procs.exits[0]
        assert first.restarted_after_s is not None and first.restarted_after_s >= max(backoff_s, min_restart_delay_s)
        with pytest.raises(NodeFailure, match="restarted 1 times already"):
            poll_until(procs, lambda: False, timeout_s=5.0)
    finally:
        procs.stop()


def test_supervision_a_node_that_may_not_be_restarted_ends_the_run():
    procs = ProcessSupervisor({"plant": DIES, "other": LIVES}, env={}, restartable=("other",), log=lambda text: None)
    procs.start()
    try:
        with pytest.raises(NodeFailure, match="node plant exited .* may not be restarted"):
            poll_until(procs, lambda: False, timeout_s=10.0)
    finally:
        procs.stop(grace_s=1.0)
    assert procs.procs["other"].poll() is not None


def test_supervision_removes_the_shared_memory_files_a_killed_node_leaves(tmp_path):
    """A node process with a Fast DDS participant, SIGKILLed: its segment stays in /dev/shm until the
    supervisor sees the death and removes it (counted in the report); the restarted node's stays."""
    import os
    import signal
    from fivebar_msgs_py.dds import shm
    ready = tmp_path / "ready"
    node = [sys.executable, "-c", "import pathlib, sys, time, rclpy; rclpy.init(); n = rclpy.create_node('shm_node');"
            f"pathlib.Path({str(ready)!r}).write_text(str(time.time())); time.sleep(60)"]
    procs = ProcessSupervisor({"node": node}, env=dict(os.environ), restartable=("node",), backoff_s=0.01,
                              log=lambda text: None)
    procs.start()
    try:
        t_end = time.monotonic() + 30.0
        while not ready.exists() and time.monotonic() < t_end:
            time.sleep(0.05)
        assert ready.exists(), "the node never came up"
        time.sleep(shm.MIN_AGE_S + 0.5)             # its files are older than the cleanup's minimum age
        locked = {n for n in os.listdir(shm.SHM_DIR) if shm._SEGMENT_LOCK.match(n) and shm.lock_held(shm.SHM_DIR / n)}
        pid = procs.pids()["node"]
        os.kill(pid, signal.SIGKILL)
        poll_until(procs, lambda: procs.exits)
        left = set(os.listdir(shm.SHM_DIR))
        unlocked_now = {n for n in locked & left if not shm.lock_held(shm.SHM_DIR / n)}
        assert not unlocked_now, f"the killed node's lock files are still there: {unlocked_now}"
        assert procs.report()["dds_shm_zombie_segments_removed"] >= 1
        poll_until(procs, lambda: procs.restarts["node"] == 1)
    finally:
        procs.stop()
