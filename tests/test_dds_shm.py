"""Fast DDS shared-memory segments of killed participants are found and removed; those of live ones never,
and ports never."""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time

from fivebar_msgs_py.dds import shm
from fivebar_msgs_py.dds.shm import remove_zombie_segments

OLD = time.time() - 60.0


def _files(directory, *names, age=OLD):
    for name in names:
        p = directory / name
        p.write_bytes(b"x")
        os.utime(p, (age, age))


def test_unlocked_old_segments_go_locked_or_young_ones_and_ports_stay(tmp_path):
    live, shared, dead, young = ("fastrtps_" + c * 16 for c in "abcd")
    ports = ["fastrtps_port7411", "fastrtps_port7411_el", "sem.fastrtps_port7411_mutex"]
    _files(tmp_path, live, live + "_el", shared, shared + "_sl", dead, dead + "_el", *ports, "unrelated_el")
    _files(tmp_path, young, young + "_el", age=time.time())
    with open(tmp_path / (live + "_el"), "rb") as held, open(tmp_path / (shared + "_sl"), "rb") as held_shared:
        fcntl.flock(held, fcntl.LOCK_EX)            # a live participant holds its segment's lock
        fcntl.flock(held_shared, fcntl.LOCK_SH)     # a shared lock counts as held too
        result = remove_zombie_segments(tmp_path, min_age_s=shm.MIN_AGE_S)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted([live, live + "_el", shared, shared + "_sl", young, young + "_el", *ports, "unrelated_el"])
    assert (result.segments_removed, result.in_use) == (1, 3)


def test_a_killed_participant_leaves_files_that_are_removed_and_a_live_one_keeps_its_own(tmp_path):
    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import Empty
    ours = Context()
    rclpy.init(context=ours, args=[])
    try:
        node = rclpy.create_node("shm_witness", context=ours)
        node.create_subscription(Empty, "shm_probe", lambda m: None, 1)
        before = set(os.listdir(shm.SHM_DIR))
        child = subprocess.Popen([sys.executable, "-c", (
            "import rclpy, sys, time; from std_msgs.msg import Empty; rclpy.init(); n = rclpy.create_node('shm_victim');"
            "p = n.create_publisher(Empty, 'shm_probe', 1); print('up', flush=True); time.sleep(120)")],
            stdout=subprocess.PIPE, text=True, env=os.environ)
        try:
            assert child.stdout.readline().strip() == "up"
            t_end = time.monotonic() + 10.0
            while not {n for n in set(os.listdir(shm.SHM_DIR)) - before if n.endswith("_el")} and time.monotonic() < t_end:
                time.sleep(0.05)
            theirs = set(os.listdir(shm.SHM_DIR)) - before
        finally:
            child.send_signal(signal.SIGKILL)
            child.wait(timeout=10.0)
        assert any(n.endswith("_el") for n in theirs), f"the child made no shared-memory files: {theirs}"
        assert theirs <= set(os.listdir(shm.SHM_DIR)), "SIGKILL removed the files: nothing to clean"
        live = {n for n in os.listdir(shm.SHM_DIR) if shm._SEGMENT_LOCK.match(n) and shm.lock_held(shm.SHM_DIR / n)}
        assert live, "this process's participant holds no segment lock"
        result = remove_zombie_segments(min_age_s=0.0)
        left = set(os.listdir(shm.SHM_DIR))
        assert not {n for n in theirs if shm._SEGMENT_LOCK.match(n) or shm._SEGMENT_LOCK.match(n + "_el")} & left
        assert live <= left, "a live participant's segment was removed"
        assert result.segments_removed >= 1 and result.in_use >= len(live)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ours)
