"""The goodbye of a participant that died, sent on its behalf: RTPS's SPDP dispose (issue 9). Pure Python.

A DDS participant that ends sends its peers a dispose of its SPDP announcement (DATA(p[UD])) and they
drop it with every endpoint; one killed (SIGKILL, a crash) sends nothing, and its peers keep its readers
matched until its participant lease runs out (Fast DDS's default: 20 s). On the shared-memory transport
that costs every writer matched with a dead reader on each write: Fast DDS 2.14 drops a port without
listeners before each send (``SharedMemTransport::send`` → ``cleanup_output_ports``), opens it again
(``find_port``), finds it a zombie (its listener's lock file is not held), removes the segment and creates
and zero-fills a new one (``SharedMemGlobal::open_port_internal``). Measured (``bench/dds_dead_reader.py``:
a 1 kHz publisher at SCHED_FIFO, one live and one SIGKILLed subscriber in other processes): a publish took
530-580 µs at the median from the kill to the lease's end instead of 70-90 µs, which is how the per-node
plant lagged for ~20 s after a killed controller (docs/realtime.md). A shorter lease ends that too, but
makes Fast DDS 2.14 deadlock (eProsima/Fast-DDS#6502).

So the cell's supervisor, when a node process has died, sends the dispose the dead participant would have
sent (:func:`send_spdp_dispose`) to the discovery port of every participant ID on this machine's domain:
its peers drop it at once, as when a node ends normally (measured: the publisher's match count down the
same second, the publish back at 70-100 µs). What it needs is the dead participant's GUID prefix, which
every node process records at its start (:func:`write_participant_record`, called by
``node_tools.run_nodes``) in the directory the supervisor names in :data:`RECORDS_VARIABLE`. Without DDS
security a participant's messages are not authenticated, which is what makes this possible; under DDS
security (SROS2) the forged dispose is refused and the lease stays the only way out.

RTPS 2.3 (OMG formal/2019-04-03): message header 8.3.3, DATA 8.3.7.2, SPDP built-in endpoints and the
participant's GUID as key 8.5.3 and 9.6.2.1, PID_KEY_HASH / PID_STATUS_INFO 9.6.3.3 and 9.6.3.9.
"""
from __future__ import annotations

import os
import shutil
import socket
import struct
import tempfile
from pathlib import Path
from typing import Iterable

from fivebar_msgs_py.dds.participant import PROBED_PARTICIPANT_IDS, metatraffic_unicast_port

#: Environment variable: the directory in which each node process records its participant (one file
#: named by the process's PID, holding the 12-byte GUID prefix as hex).
RECORDS_VARIABLE = "FIVEBAR_DDS_PARTICIPANT_RECORDS"
GUID_PREFIX_BYTES = 12
#: Name prefix of a directory of records (then the supervising process's PID and a unique part).
RECORDS_PREFIX = "fivebar-participants-"

_PROTOCOL_VERSION = bytes([2, 3])
_VENDOR_EPROSIMA = bytes([0x01, 0x0F])
_ENTITY_PARTICIPANT = bytes([0x00, 0x00, 0x01, 0xC1])
_ENTITY_SPDP_WRITER = bytes([0x00, 0x01, 0x00, 0xC2])
_ENTITY_SPDP_READER = bytes([0x00, 0x01, 0x00, 0xC7])
_SUBMESSAGE_DATA = 0x15
_FLAG_LITTLE_ENDIAN, _FLAG_INLINE_QOS, _FLAG_DATA = 0x01, 0x02, 0x04
_PID_SENTINEL, _PID_PARTICIPANT_GUID, _PID_KEY_HASH, _PID_STATUS_INFO = 0x0001, 0x0050, 0x0070, 0x0071
_STATUS_DISPOSED_UNREGISTERED = bytes([0, 0, 0, 0x03])
_PL_CDR_LE = bytes([0x00, 0x03, 0x00, 0x00])
#: The sequence number of the forged sample: above any a participant reaches, so no reader takes it for
#: an old sample of that writer (a dead participant sends no later one).
_SEQUENCE_HIGH = 1 << 30


def _parameter(pid: int, value: bytes) -> bytes:
    return struct.pack("<HH", pid, len(value)) + value


def spdp_dispose(guid_prefix: bytes) -> bytes:
    """The RTPS message with which the participant of ``guid_prefix`` disposes and unregisters its SPDP
    announcement: header from that participant, one DATA from its SPDP writer to every SPDP reader, with
    the participant's GUID as key hash and status disposed|unregistered in the inline QoS, and the GUID
    as payload (little endian)."""
    if len(guid_prefix) != GUID_PREFIX_BYTES:
        raise ValueError(f"a GUID prefix has {GUID_PREFIX_BYTES} bytes, not {len(guid_prefix)}")
    guid = bytes(guid_prefix) + _ENTITY_PARTICIPANT
    header = b"RTPS" + _PROTOCOL_VERSION + _VENDOR_EPROSIMA + bytes(guid_prefix)
    inline_qos = _parameter(_PID_KEY_HASH, guid) + _parameter(_PID_STATUS_INFO, _STATUS_DISPOSED_UNREGISTERED) + \
        _parameter(_PID_SENTINEL, b"")
    payload = _PL_CDR_LE + _parameter(_PID_PARTICIPANT_GUID, guid) + _parameter(_PID_SENTINEL, b"")
    # extra flags, octetsToInlineQos (16: the entity IDs and the sequence number follow), reader, writer, SN
    body = struct.pack("<HH", 0, 16) + _ENTITY_SPDP_READER + _ENTITY_SPDP_WRITER + \
        struct.pack("<iI", _SEQUENCE_HIGH, 0) + inline_qos + payload
    flags = _FLAG_LITTLE_ENDIAN | _FLAG_INLINE_QOS | _FLAG_DATA
    return header + struct.pack("<BBH", _SUBMESSAGE_DATA, flags, len(body)) + body


def send_spdp_dispose(guid_prefix: bytes, domain_id: int,
                      participant_ids: Iterable[int] = range(PROBED_PARTICIPANT_IDS)) -> int:
    """Send :func:`spdp_dispose` of ``guid_prefix`` over UDP to the discovery port on 127.0.0.1 of each of
    ``participant_ids`` in ``domain_id`` (the range LOCALHOST discovery probes). Returns the datagrams sent."""
    message = spdp_dispose(guid_prefix)
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for participant_id in participant_ids:
            try:
                s.sendto(message, ("127.0.0.1", metatraffic_unicast_port(domain_id, participant_id)))
                sent += 1
            except OSError:          # nothing listens there (ICMP from an earlier datagram) or no buffer
                pass
    return sent


def guid_prefix_of(endpoint_gids: Iterable[bytes]) -> bytes | None:
    """The participant's GUID prefix from the GIDs of its own endpoints (rmw_fastrtps: a GID is the
    endpoint's 16-byte GUID, prefix first); None without one."""
    for gid in endpoint_gids:
        gid = bytes(gid)
        if len(gid) >= GUID_PREFIX_BYTES:
            return gid[:GUID_PREFIX_BYTES]
    return None


def write_participant_record(guid_prefix: bytes, env: dict[str, str] | None = None) -> Path | None:
    """Record this process's participant (``guid_prefix``) in the directory of :data:`RECORDS_VARIABLE`
    (a file named by the PID, written whole or not at all); nothing when the variable is not set."""
    directory = (os.environ if env is None else env).get(RECORDS_VARIABLE)
    if not directory:
        return None
    path = Path(directory) / str(os.getpid())
    tmp = path.with_suffix(".tmp")
    tmp.write_text(bytes(guid_prefix).hex())
    os.replace(tmp, path)
    return path


def records_directory(parent: Path | None = None) -> Path:
    """A new directory of records for this (supervising) process, in ``parent`` (default: the temporary
    directory), after removing those of supervising processes that are gone (killed before they could
    remove theirs)."""
    parent = Path(parent or tempfile.gettempdir())
    for path in parent.glob(f"{RECORDS_PREFIX}*-*"):
        pid = path.name[len(RECORDS_PREFIX):].split("-", 1)[0]
        if pid.isdigit() and not Path(f"/proc/{pid}").exists():
            shutil.rmtree(path, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"{RECORDS_PREFIX}{os.getpid()}-", dir=parent))


def take_participant_record(directory: Path, pid: int) -> bytes | None:
    """The GUID prefix that process ``pid`` recorded in ``directory``, the record removed; None when it
    recorded none (it died before its participant existed) or the record is not a prefix."""
    path = Path(directory) / str(pid)
    try:
        text = path.read_text().strip()
        path.unlink()
        prefix = bytes.fromhex(text)
    except (OSError, ValueError):
        return None
    return prefix if len(prefix) == GUID_PREFIX_BYTES else None


def announce_gone(directory: Path, pid: int, domain_id: int) -> bytes | None:
    """After process ``pid`` has died: send the dispose of the participant it recorded in ``directory``
    to every participant of ``domain_id`` on this machine (the record removed). Returns its GUID prefix,
    or None when it recorded none. What a supervisor of node processes calls (fivebar_control.supervision,
    the launch file)."""
    prefix = take_participant_record(directory, pid)
    if prefix is not None:
        send_spdp_dispose(prefix, domain_id)
    return prefix
