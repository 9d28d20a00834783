"""DDS stays on this machine: with the cell's Fast DDS profile every receive socket of a running cell is
bound to the loopback interface (psutil on the cell's process).

Receive sockets are the bound, non-ephemeral ports (the RTPS well-known ports and Fast DDS' fixed ones).
Sockets on ephemeral ports are send sockets (bound to port 0): with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
rmw_fastrtps (Jazzy) appends its own UDPv4 transport without an interface list to the profile's, whose
send sockets sit on every interface; Fast DDS never reads them (docs/security.md)."""
from __future__ import annotations

import ipaddress
import os
import signal
import subprocess
import sys
import time

import psutil
import yaml

from fivebar_msgs_py.dds import PROFILE, PROFILE_VARIABLES


def rtps_ports(domain: int) -> range:
    """The well-known RTPS ports of a domain (spec 9.6.1.1: PB 7400, DG 250): the multicast and unicast
    receive ports of every participant of the domain."""
    base = 7400 + 250 * domain
    return range(base, base + 250)


def ephemeral_ports() -> range:
    low, high = map(int, open("/proc/sys/net/ipv4/ip_local_port_range").read().split())
    return range(low, high + 1)


def test_reliability_the_cell_receives_on_loopback_only(tmp_path):
    scenario = tmp_path / "hold.yaml"
    scenario.write_text(yaml.safe_dump({"name": "hold", "waypoints": [[0.0, 0.15], [0.0, 0.14]],
                                        "segment_duration_s": 20.0, "controller": "multi", "hold_s": 0.1}))
    assert all(os.environ[v] == str(PROFILE) for v in PROFILE_VARIABLES)      # set by conftest for every test
    proc = subprocess.Popen([sys.executable, "-m", "fivebar_control.cli", "cell", "--scenario", str(scenario),
                             "--bag", str(tmp_path / "hold.mcap")], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        sockets = []
        t_end = time.monotonic() + 60.0
        while time.monotonic() < t_end and not [s for s in sockets if s.laddr.port in rtps_ports(
                int(os.environ["ROS_DOMAIN_ID"]))]:
            time.sleep(0.5)
            assert proc.poll() is None, proc.stderr.read()
            sockets = psutil.Process(proc.pid).net_connections(kind="inet")
        time.sleep(1.0)                       # every node's participant is up
        sockets = psutil.Process(proc.pid).net_connections(kind="inet")
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    ports = rtps_ports(int(os.environ["ROS_DOMAIN_ID"]))
    assert [s for s in sockets if s.laddr.port in ports], f"no RTPS receive socket found among {sockets}"
    receive = [s for s in sockets if s.laddr.port not in ephemeral_ports() or s.laddr.port in ports]
    for s in receive:
        address = ipaddress.ip_address(s.laddr.ip)
        assert address.is_loopback or address.is_multicast, f"receive socket bound to {s.laddr}"
    print(sorted((s.laddr.ip, s.laddr.port) for s in sockets))
