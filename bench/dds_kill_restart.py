"""Does a subscriber restarted after SIGKILL receive again? Fast DDS alone, no cell (issue 9).

    .venv/bin/python bench/dds_kill_restart.py [--trials 10] [--udp-only] [--no-kill] [--clean-shm] [--fresh-id]
        [--dispose]

A publisher process sends a reliable 1 kHz stream (the cell's per-period QoS: reliable, keep last
2000); a subscriber process receives it for 2 s and is killed with SIGKILL; a new subscriber process
starts and counts what it receives in 3 s; the publisher's main thread CPU time over those 3 s tells
whether the publisher itself stalled. Printed per trial and in all: restarts that received, publisher
stalls. With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (the cell's setting) rmw_fastrtps always adds a
shared-memory transport (rmw_fastrtps_shared_cpp/src/participant.cpp, jazzy); ``--udp-only`` runs the
same trials with discovery SYSTEM_DEFAULT and a profile of UDPv4 on 127.0.0.1 alone, for comparison.

Measured here (2026-12-13, Fast DDS 2.14, --trials 12 unless said): LOCALHOST, previous subscriber
killed: 6 of 12 restarted subscribers received (other runs: 4 of 6, 8 of 8, 5 of 8), the others got
nothing in 3 s; the control ``--no-kill`` (the previous subscriber ends on SIGTERM and closes its
shared-memory port): 12 of 12; ``--udp-only`` with SIGKILL: 8 of 8 and 5 of 6; ``--restart-delay 3.5``
with SIGKILL: 8 of 8, with Fast DDS's 20 s participant lease as with a 3 s one (so the restart need not
wait for the dead participant to be dropped, only a few seconds: the cell waited 3.5 s, until the
fresh participant ID below).
``--clean-shm`` (the killed subscriber's segment and port files removed before the restart): 4 of 8, no
better: the files left behind are not what loses the restarted reader (the cell removes the segments,
they hold tmpfs memory: fivebar_msgs_py.dds.shm). So the shared-memory transport right after a SIGKILLed participant is what loses the restarted reader: the killed-CTC recovery
of the per-node cell (tests/test_faults_cell.py, then an expected failure), where the restarted controller is matched but
gets no samples, and where once a surviving writer (the plant) blocked for good inside Fast DDS
(DataWriterHistory::remove_min_change waiting on the flow controller's mutex). Upstream:
eProsima/Fast-DDS issues 5053 and 5469, PR 4728 (zombie shared-memory ports).

Why (2026-12-14): Fast DDS gives the restarted subscriber the lowest free participant ID, the killed
one's (read from the UDP ports each bound: ID 1 both, 8 of 8 trials), and with it the same
shared-memory port number, into which the publisher keeps writing through the port it opened for the
dead subscriber. ``--fresh-id`` restarts the subscriber with a profile that fixes an ID nobody had
(fivebar_msgs_py.dds.participant, what the cell's supervisor does): 8 of 8 received at once, each the
whole 3 s of the stream (5 of 8 in the same minute with the ID reused, and those received ~1 s of it).

The mechanism (2026-12-24, bench/dds_dead_reader.py): until the dead participant's lease runs out, every
write re-creates its shared-memory port (Fast DDS drops a port without listeners before each send and
resets a zombie one when it opens it again), racing the restarted reader that opens the same port.
``--dispose`` announces the killed subscriber's participant gone before the restart (its SPDP dispose,
sent for it: fivebar_msgs_py.dds.dispose, what the cell's supervisor does): with the ID reused 8 of 8
and 8 of 8 restarted subscribers received, against 4 of 8 without it in the same minute (whose publisher's
main thread also used 520-850 ms of CPU in each 3 s window, against 250-470 ms with the dispose).
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fivebar_msgs_py.dds import PROFILE, PROFILE_VARIABLES
from fivebar_msgs_py.dds.dispose import RECORDS_VARIABLE, announce_gone
from fivebar_msgs_py.dds.participant import fresh_participant_id, profile_with_participant_id
from fivebar_msgs_py.dds.shm import lock_held, remove_zombie_segments

PUBLISHER = """
import time, rclpy
from std_msgs.msg import Float64MultiArray
from fivebar_msgs_py import qos
rclpy.init(); node = rclpy.create_node('kill_restart_publisher')
pub = node.create_publisher(Float64MultiArray, 'kill_restart_stream', qos.STREAM_PUBLISHER)
msg, t = Float64MultiArray(data=[0.0] * 8), time.monotonic()
t_end = t + float(__import__('sys').argv[1])
while t < t_end:
    t += 1e-3
    time.sleep(max(0.0, t - time.monotonic()))
    pub.publish(msg)
"""
SUBSCRIBER = """
import sys, time, rclpy
from std_msgs.msg import Float64MultiArray
from fivebar_msgs_py import qos
from fivebar_msgs_py.node_tools import record_participant
rclpy.init(); node = rclpy.create_node('kill_restart_subscriber')
count = [0]
node.create_subscription(Float64MultiArray, 'kill_restart_stream', lambda m: count.__setitem__(0, count[0] + 1), qos.STREAM)
record_participant(node)
t_end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < t_end:
    rclpy.spin_once(node, timeout_sec=0.05)
print(count[0], flush=True)
"""
UDP_ONLY = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
  <transport_descriptors><transport_descriptor><transport_id>udp_lo</transport_id><type>UDPv4</type>
    <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList></transport_descriptor></transport_descriptors>
  <participant profile_name="udp_lo" is_default_profile="true"><rtps>
    <userTransports><transport_id>udp_lo</transport_id></userTransports>
    <useBuiltinTransports>false</useBuiltinTransports>
    <builtin><initialPeersList><locator><udpv4><address>127.0.0.1</address></udpv4></locator></initialPeersList>
      <metatrafficUnicastLocatorList><locator><udpv4><address>127.0.0.1</address></udpv4></locator></metatrafficUnicastLocatorList></builtin>
  </rtps></participant></profiles></dds>
"""
RECEIVE_S = 3.0
RECEIVED_S = 0.1          # a restarted subscriber "received" when it got this much of the stream
PERIOD_S = 1e-3


def main_thread_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def remove_zombie_ports(directory: Path = Path("/dev/shm")) -> int:
    """The ports whose listener lock nobody holds, with their mutex (the rule of ``fastdds shm clean``);
    the cell does not do this (a port number comes back with the next participant)."""
    import re
    removed = 0
    for name in os.listdir(directory):
        if not re.match(r"^fastrtps_port\d{1,5}(_el|_sl)$", name) or lock_held(directory / name):
            continue
        for p in (directory / name[:-3], directory / name, directory / f"sem.{name[:-3]}_mutex"):
            p.unlink(missing_ok=True)
        removed += 1
    return removed


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--udp-only", action="store_true", help="discovery SYSTEM_DEFAULT, UDPv4 on 127.0.0.1 only")
    ap.add_argument("--no-kill", action="store_true",
                    help="control: the first subscriber ends by itself (SIGTERM) instead of SIGKILL")
    ap.add_argument("--restart-delay", type=float, default=0.0, help="seconds between the end and the restart")
    ap.add_argument("--profile", default=None, help="Fast DDS profile (default: the cell's)")
    ap.add_argument("--clean-shm", action="store_true",
                    help="remove the killed subscriber's shared-memory segment and ports before the restart "
                         "(segments: fivebar_msgs_py.dds.shm; ports as Fast DDS's `fastdds shm clean`)")
    ap.add_argument("--fresh-id", action="store_true",
                    help="restart the subscriber with a participant ID nobody had (the cell's supervisor does)")
    ap.add_argument("--dispose", action="store_true",
                    help="announce the killed subscriber's participant gone before the restart (the supervisor "
                         "does: fivebar_msgs_py.dds.dispose)")
    args = ap.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", "69"))
    with tempfile.TemporaryDirectory() as tmp:
        env[RECORDS_VARIABLE] = tmp
        if args.udp_only:
            profile = Path(tmp) / "udp_only.xml"
            profile.write_text(UDP_ONLY)
            env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="SYSTEM_DEFAULT", FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
                       FASTDDS_DEFAULT_PROFILES_FILE=str(profile))
        else:
            profile = args.profile or str(PROFILE)
            env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", FASTRTPS_DEFAULT_PROFILES_FILE=profile,
                       FASTDDS_DEFAULT_PROFILES_FILE=profile)
        length_s = args.trials * (RECEIVE_S + 5.0 + args.restart_delay) + 10.0
        publisher = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(length_s)], env=env)
        received = stalls = 0
        try:
            for trial in range(args.trials):
                victim = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, "60"], env=env, stdout=subprocess.DEVNULL)
                time.sleep(2.0)
                victim.send_signal(signal.SIGTERM if args.no_kill else signal.SIGKILL)
                victim.wait()
                if args.dispose:
                    announce_gone(Path(tmp), victim.pid, int(env["ROS_DOMAIN_ID"]))
                time.sleep(args.restart_delay)
                if args.clean_shm:
                    print(f"  {remove_zombie_segments(min_age_s=0.0)}; {remove_zombie_ports()} zombie ports removed",
                          flush=True)
                restart_env = env
                if args.fresh_id:
                    fresh = profile_with_participant_id(env[PROFILE_VARIABLES[0]],
                                                        fresh_participant_id(int(env["ROS_DOMAIN_ID"]), set()),
                                                        Path(tmp) / "fresh.xml")
                    restart_env = dict(env, **{v: str(fresh) for v in PROFILE_VARIABLES})
                cpu0 = main_thread_cpu_s(publisher.pid)
                restarted = subprocess.run([sys.executable, "-c", SUBSCRIBER, str(RECEIVE_S)], env=restart_env,
                                           capture_output=True, text=True, timeout=60)
                cpu = main_thread_cpu_s(publisher.pid) - cpu0
                got = int(restarted.stdout.strip() or 0)
                # the restart's own start-up (imports, discovery) takes part of the window: 0.1 s of samples counts
                ok = got >= RECEIVED_S / PERIOD_S
                stalled = cpu < 0.01
                received += ok
                stalls += stalled
                print(f"trial {trial}: restarted subscriber received {got} samples in {RECEIVE_S:g} s; "
                      f"publisher main thread {cpu * 1e3:.0f} ms CPU{' (stalled)' if stalled else ''}", flush=True)
        finally:
            publisher.kill()
            publisher.wait()
    mode = ("UDPv4 on 127.0.0.1 only" if args.udp_only else "LOCALHOST: shared memory + UDP") + \
        (", previous subscriber interrupted (control)" if args.no_kill else ", previous subscriber killed") + \
        (", its shared-memory files removed" if args.clean_shm else "") + \
        (", restarted with a fresh participant ID" if args.fresh_id else "") + \
        (", its participant announced gone first" if args.dispose else "")
    print(f"{mode}: {received} of {args.trials} restarted subscribers received; publisher stalled in {stalls}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
