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
