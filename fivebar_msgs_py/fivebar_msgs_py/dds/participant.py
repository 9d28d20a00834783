"""A fresh Fast DDS participant ID for a node process restarted after a crash (issue 9). Pure Python.

Fast DDS gives a new participant the lowest free participant ID, and the ID fixes the participant's
ports, its shared-memory port included. A node restarted after a SIGKILL therefore took the dead
node's ID and port number; the surviving writers still held the dead port open and wrote into it, so
the restarted reader was matched and received nothing. Measured here (``bench/dds_kill_restart.py``,
restart at once after SIGKILL, the restarted subscriber's ID read from its bound UDP ports): with the
dead ID reused 5 of 8 restarted subscribers received, with a fresh ID (:func:`profile_with_participant_id`)
8 of 8, and each the whole 3 s of the stream. The cell's supervisor restarts a node with a profile that
fixes a fresh ID (fivebar_control.supervision).

Ports follow the RTPS well-known formula: PB + DG * domain + d1 + PG * participant ID for the
metatraffic unicast port (PB 7400, DG 250, PG 2, d1 10).
"""
from __future__ import annotations

import socket
import xml.etree.ElementTree as ET
from pathlib import Path

PORT_BASE, DOMAIN_GAIN, PARTICIPANT_GAIN, METATRAFFIC_UNICAST_OFFSET = 7400, 250, 2, 10
#: Participant IDs that LOCALHOST discovery probes on 127.0.0.1 (``maxInitialPeersRange`` of
#: loopback.xml; rmw_fastrtps uses 32 too): a fresh ID is taken from the top of that range, the nodes
#: of a cell start from its bottom.
PROBED_PARTICIPANT_IDS = 32
NAMESPACE = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"


def metatraffic_unicast_port(domain_id: int, participant_id: int) -> int:
    """The UDP port on which participant ``participant_id`` of ``domain_id`` receives discovery."""
    return PORT_BASE + DOMAIN_GAIN * domain_id + METATRAFFIC_UNICAST_OFFSET + PARTICIPANT_GAIN * participant_id


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def fresh_participant_id(domain_id: int, taken: set[int]) -> int:
    """The highest participant ID below PROBED_PARTICIPANT_IDS that is not in ``taken`` (IDs handed out
    before, alive or dead) and whose discovery port nobody holds now. RuntimeError when none is left."""
    for participant_id in range(PROBED_PARTICIPANT_IDS - 1, -1, -1):
        if participant_id not in taken and _port_free(metatraffic_unicast_port(domain_id, participant_id)):
            return participant_id
    raise RuntimeError(f"no free Fast DDS participant ID below {PROBED_PARTICIPANT_IDS} in domain {domain_id}")


def profile_with_participant_id(profile: str | Path | None, participant_id: int, out: Path) -> Path:
    """Write to ``out`` a copy of the Fast DDS XML ``profile`` whose default participant profile has
    ``participantID`` ``participant_id`` (added, or replaced); without a profile, or without a default
    participant profile in it, one is added that sets only that. Returns ``out``."""
    ET.register_namespace("", NAMESPACE)
    ns = f"{{{NAMESPACE}}}"
    if profile:
        root = ET.parse(profile).getroot()
    else:
        root = ET.Element(f"{ns}dds")
    profiles = root.find(f"{ns}profiles")
    if profiles is None:
        profiles = ET.SubElement(root, f"{ns}profiles")
    participant = next((p for p in profiles.findall(f"{ns}participant")
                        if p.get("is_default_profile") == "true"), None)
    if participant is None:
        participant = ET.SubElement(profiles, f"{ns}participant",
                                    {"profile_name": "fivebar_restarted_node", "is_default_profile": "true"})
    rtps = participant.find(f"{ns}rtps")
    if rtps is None:
        rtps = ET.SubElement(participant, f"{ns}rtps")
    element = rtps.find(f"{ns}participantID")
    if element is None:
        element = ET.Element(f"{ns}participantID")
        rtps.insert(0, element)
    element.text = str(int(participant_id))
    ET.ElementTree(root).write(out, encoding="UTF-8", xml_declaration=True)
    return out
