"""fivebar_msgs_py.dds.participant: a fresh Fast DDS participant ID for a restarted node (ROS-free), and
that Fast DDS really takes it (a participant's bound discovery port)."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import xml.etree.ElementTree as ET

from fivebar_msgs_py.dds import PROFILE
from fivebar_msgs_py.dds.participant import (NAMESPACE, PROBED_PARTICIPANT_IDS, fresh_participant_id,
                                              metatraffic_unicast_port, profile_with_participant_id)

NS = f"{{{NAMESPACE}}}"


def participant_ids(root) -> list[str]:
    return [e.text for e in root.iter(f"{NS}participantID")]


def test_the_well_known_discovery_port():
    assert metatraffic_unicast_port(0, 0) == 7410 and metatraffic_unicast_port(1, 3) == 7400 + 250 + 10 + 6


def test_a_fresh_id_is_not_taken_and_its_port_is_free():
    domain = 93
    top = PROBED_PARTICIPANT_IDS - 1
    assert fresh_participant_id(domain, set()) == top
    assert fresh_participant_id(domain, {top, top - 1}) == top - 2
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:        # somebody's participant
        held.bind(("127.0.0.1", metatraffic_unicast_port(domain, top)))
        assert fresh_participant_id(domain, set()) == top - 1


def test_the_profile_keeps_everything_and_sets_the_id_once(tmp_path):
    out = profile_with_participant_id(PROFILE, 17, tmp_path / "a.xml")
    root, original = ET.parse(out).getroot(), ET.parse(PROFILE).getroot()
    assert participant_ids(root) == ["17"]
    assert {e.tag for e in original.iter()} <= {e.tag for e in root.iter()}
    assert [e.text for e in root.iter(f"{NS}transport_id")] == [e.text for e in original.iter(f"{NS}transport_id")]
    again = profile_with_participant_id(out, 23, tmp_path / "b.xml")          # replaced, not added
    assert participant_ids(ET.parse(again).getroot()) == ["23"]
    bare = profile_with_participant_id(None, 5, tmp_path / "c.xml")          # no profile: only the ID
    participant = ET.parse(bare).getroot().find(f"{NS}profiles/{NS}participant")
    assert participant.get("is_default_profile") == "true" and participant_ids(participant) == ["5"]


def test_fast_dds_takes_the_id_of_the_profile(tmp_path):
    """A participant created with the profile listens on that ID's discovery port (rclpy, Fast DDS)."""
    domain, wanted = 94, 27
    profile = profile_with_participant_id(PROFILE, wanted, tmp_path / "p.xml")
    code = ("import json, socket, rclpy; rclpy.init(); n = rclpy.create_node('participant_probe'); "
            "import psutil, os; print(json.dumps(sorted(c.laddr.port for c in psutil.Process().net_connections('udp'))))")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTRTPS_DEFAULT_PROFILES_FILE=str(profile), FASTDDS_DEFAULT_PROFILES_FILE=str(profile))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60, check=True)
    assert metatraffic_unicast_port(domain, wanted) in json.loads(out.stdout.strip().splitlines()[-1])


def test_a_participant_killed_with_sigkill_is_dropped_within_the_profiles_lease(ctx):
    """A node killed with SIGKILL never says goodbye: its readers stay matched to every writer until its
    participant's lease runs out, and while they do a per-period writer keeps serving them (the per-node
    cell's plant lagged for those seconds after a killed controller: docs/realtime.md). The cell's profile
    sets a 2 s lease (Fast DDS's default: 20 s); the writer here sees the killed reader go within it."""
    import signal
    import time

    import rclpy
    from std_msgs.msg import Float64MultiArray

    from fivebar_msgs_py import qos

    lease_s = float(ET.parse(PROFILE).getroot().find(f".//{NS}leaseDuration/{NS}sec").text)
    assert lease_s <= 3.0
    node = rclpy.create_node("lease_probe_writer", context=ctx)
    pub = node.create_publisher(Float64MultiArray, "lease_probe", qos.STREAM_PUBLISHER)
    code = ("import rclpy, time; from std_msgs.msg import Float64MultiArray; from fivebar_msgs_py import qos; "
            "rclpy.init(); n = rclpy.create_node('lease_probe_reader'); "
            "n.create_subscription(Float64MultiArray, 'lease_probe', lambda m: None, qos.STREAM); "
            "print('ready', flush=True); time.sleep(60)")
    reader = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert reader.stdout.readline().strip() == "ready"
        t_end = time.monotonic() + 20.0
        while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
            pub.publish(Float64MultiArray(data=[0.0]))
            time.sleep(0.01)
        assert pub.get_subscription_count() == 1, "the reader was never matched"
        reader.send_signal(signal.SIGKILL)
        reader.wait(10)
        killed = time.monotonic()
        while pub.get_subscription_count() > 0 and time.monotonic() < killed + 20.0:
            pub.publish(Float64MultiArray(data=[0.0]))     # the writer goes on, as the plant does
            time.sleep(0.001)
        dropped_after_s = time.monotonic() - killed
        print(f"killed reader unmatched after {dropped_after_s:.2f} s (lease {lease_s:g} s)")
        assert dropped_after_s < 2.0 * lease_s + 1.0
    finally:
        reader.kill()
        node.destroy_node()
