"""What a reader killed with SIGKILL costs the writers it was matched with: Fast DDS alone, no cell (issue 9).

    .venv/bin/python bench/dds_dead_reader.py [--dispose] [--length 30] [--rt-priority 40]

A publisher process writes a reliable 1 kHz stream (the cell's per-period QoS, synchronous publication,
SCHED_FIFO unless ``--rt-priority 0``); two subscriber processes read it; one is killed with SIGKILL
at the start of second ``--kill-at`` of the stream. Printed per second of the stream: the subscriptions the publisher is
matched with, its ticks more than a period late, and the duration of one ``publish()`` (median, max).
``--dispose``: right after the kill, the victim's participant is announced gone to its peers
(fivebar_msgs_py.dds.dispose, what the cell's supervisor does), from the record it made at its start.

Measured here (2026-12-24, Fast DDS 2.14.5): without ``--dispose`` the publisher stays matched with the
dead subscriber until the 20 s participant lease has run out, and each publish takes 520-590 µs at the
median instead of 70-90 µs from the kill to then (perf: ``SharedMemTransport::find_port`` →
``SharedMemGlobal::open_port_internal`` creating, zero-filling and removing the dead reader's port on
every send). With ``--dispose`` the match count drops the same second and the publish stays at 70-100 µs.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fivebar_msgs_py.dds import PROFILE, PROFILE_VARIABLES
from fivebar_msgs_py.dds.dispose import RECORDS_VARIABLE, announce_gone

PUBLISHER = """
import json, os, sys, time, rclpy
from std_msgs.msg import Float64MultiArray
from fivebar_msgs_py import qos
length_s, priority = float(sys.argv[1]), int(sys.argv[2])
if priority:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
rclpy.init(); node = rclpy.create_node('dead_reader_publisher')
pub = node.create_publisher(Float64MultiArray, 'dead_reader_stream', qos.STREAM_PUBLISHER)
msg = Float64MultiArray(data=[0.0] * 16)
t0 = t = time.monotonic(); second, durations, late = 0, [], 0
while t < t0 + length_s:
    t += 1e-3
    now = time.monotonic()
    if now < t:
        time.sleep(t - now)
    elif now > t + 1e-3:
        late += 1
    a = time.perf_counter(); pub.publish(msg); durations.append(time.perf_counter() - a)
    if t - t0 >= second + 1:
        durations.sort()
        print(json.dumps([second, pub.get_subscription_count(), late, durations[len(durations) // 2] * 1e6,
                          durations[-1] * 1e6]), flush=True)
        second, durations, late = second + 1, [], 0
"""
SUBSCRIBER = """
import sys, time, rclpy
from std_msgs.msg import Float64MultiArray
from fivebar_msgs_py import qos
from fivebar_msgs_py.node_tools import record_participant
rclpy.init(); node = rclpy.create_node(sys.argv[2])
node.create_subscription(Float64MultiArray, 'dead_reader_stream', lambda m: None, qos.STREAM)
record_participant(node)
t_end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < t_end:
    rclpy.spin_once(node, timeout_sec=0.05)
"""


def kill(victim: subprocess.Popen, records: Path, dispose: bool, domain_id: int) -> None:
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    if dispose and announce_gone(records, victim.pid, domain_id) is None:
        print("the victim recorded no participant: nothing to dispose", file=sys.stderr)
    print(f"-- victim killed{'; its participant announced gone' if dispose else ''}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--length", type=float, default=30.0, help="length of the stream [s]")
    ap.add_argument("--kill-at", type=int, default=4, help="the second of the stream at which the victim is killed")
    ap.add_argument("--rt-priority", type=int, default=40, help="the publisher's SCHED_FIFO priority (0: normal)")
    ap.add_argument("--dispose", action="store_true", help="announce the killed participant gone at once")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as records:
        env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", "68"),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", RMW_FASTRTPS_PUBLICATION_MODE="SYNCHRONOUS",
                   **{RECORDS_VARIABLE: records}, **{v: os.environ.get(v) or str(PROFILE) for v in PROFILE_VARIABLES})
        life_s = str(args.length + 20.0)      # the publisher's start-up and then some
        readers = [subprocess.Popen([sys.executable, "-c", SUBSCRIBER, life_s, name], env=env)
                   for name in ("dead_reader_live", "dead_reader_victim")]
        publisher = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(args.length), str(args.rt_priority)],
                                     env=env, stdout=subprocess.PIPE, text=True)
        try:
            print(f"{'second':>6} {'matched':>7} {'late':>5} {'publish p50 [µs]':>17} {'max [µs]':>9}")
            for line in publisher.stdout:
                second, matched, late, p50, peak = json.loads(line)
                print(f"{second:6d} {matched:7d} {late:5d} {p50:17.0f} {peak:9.0f}", flush=True)
                if second + 1 == args.kill_at:
                    kill(readers[1], Path(records), args.dispose, int(env["ROS_DOMAIN_ID"]))
            publisher.wait()
        finally:
            for p in (publisher, *readers):
                if p.poll() is None:
                    p.kill()
                    p.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
