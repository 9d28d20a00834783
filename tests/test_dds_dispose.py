"""fivebar_msgs_py.dds.dispose: the SPDP dispose of a dead participant, sent on its behalf. The message is
read back field by field as RTPS 2.3 lays it out (an independent parser), the records round-trip, and
Fast DDS really drops a SIGKILLed participant on it, where without it the peer stays matched (lease)."""
from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import time

import pytest

from fivebar_msgs_py.dds.dispose import (RECORDS_PREFIX, RECORDS_VARIABLE, guid_prefix_of, records_directory,
                                         send_spdp_dispose, spdp_dispose, take_participant_record,
                                         write_participant_record)

PREFIX = bytes(range(1, 13))


def parameters(data: bytes) -> tuple[dict[int, bytes], int]:
    """An RTPS parameter list (little endian) up to its sentinel: {pid: value}, bytes read."""
    out, pos = {}, 0
    while True:
        pid, length = struct.unpack_from("<HH", data, pos)
        pos += 4
        if pid == 0x0001:
            return out, pos
        out[pid] = data[pos:pos + length]
        pos += length


def test_the_dispose_is_a_data_of_the_participants_spdp_writer_keyed_by_its_guid():
    message = spdp_dispose(PREFIX)
    assert message[:4] == b"RTPS" and message[8:20] == PREFIX          # header: the dead participant sends it
    submessage_id, flags, length = struct.unpack_from("<BBH", message, 20)
    assert submessage_id == 0x15 and flags & 0x01                      # DATA, little endian
    assert flags & 0x02 and flags & 0x04 and not flags & 0x08          # inline QoS and data, no key-only
    body = message[24:]
    assert len(body) == length                                         # the only submessage, whole
    _, to_inline_qos = struct.unpack_from("<HH", body, 0)
    reader, writer = body[4:8], body[8:12]
    assert reader == bytes([0, 1, 0, 0xC7]) and writer == bytes([0, 1, 0, 0xC2])   # SPDP reader / writer
    high, low = struct.unpack_from("<iI", body, 12)
    assert (high << 32) + low > 0
    inline, used = parameters(body[4 + to_inline_qos:])
    guid = PREFIX + bytes([0, 0, 1, 0xC1])                             # the participant entity
    assert inline[0x0070] == guid                                      # PID_KEY_HASH
    status = inline[0x0071][3]                                         # PID_STATUS_INFO: disposed|unregistered
    assert status & 0x01 and status & 0x02
    payload = body[4 + to_inline_qos + used:]
    assert payload[:2] == b"\x00\x03"                                  # PL_CDR_LE
    assert parameters(payload[4:])[0][0x0050] == guid                 # PID_PARTICIPANT_GUID


def test_a_prefix_of_the_wrong_length_is_refused():
    with pytest.raises(ValueError, match="12 bytes"):
        spdp_dispose(b"\x01" * 16)


def test_the_prefix_is_the_head_of_an_endpoint_gid():
    assert guid_prefix_of([PREFIX + b"\x00\x00\x03\x03"]) == PREFIX
    assert guid_prefix_of([]) is None and guid_prefix_of([b"\x01\x02"]) is None


def test_a_record_is_taken_once_and_a_bad_one_is_none(tmp_path):
    assert write_participant_record(PREFIX, env={}) is None             # no supervisor asked
    path = write_participant_record(PREFIX, env={RECORDS_VARIABLE: str(tmp_path)})
    assert path.name == str(os.getpid())
    assert take_participant_record(tmp_path, os.getpid()) == PREFIX
    assert take_participant_record(tmp_path, os.getpid()) is None       # removed
    (tmp_path / "123").write_text("not hex")
    (tmp_path / "124").write_text("0102")
    assert take_participant_record(tmp_path, 123) is None and take_participant_record(tmp_path, 124) is None


def test_a_new_records_directory_removes_those_of_supervisors_that_are_gone(tmp_path):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()                                                     # a PID that no longer runs
    stale = tmp_path / f"{RECORDS_PREFIX}{gone.pid}-abc"
    alive = tmp_path / f"{RECORDS_PREFIX}{os.getpid()}-def"
    for d in (stale, alive):
        d.mkdir()
        (d / "123").write_text(PREFIX.hex())
    new = records_directory(tmp_path)
    assert not stale.exists() and alive.exists()
    assert new.parent == tmp_path and new.name.startswith(f"{RECORDS_PREFIX}{os.getpid()}-") and new != alive


SUBSCRIBER = """
import time, rclpy
from std_msgs.msg import Float64MultiArray
from fivebar_msgs_py import qos
from fivebar_msgs_py.node_tools import record_participant
rclpy.init(); node = rclpy.create_node('dispose_victim')
node.create_subscription(Float64MultiArray, 'dispose_stream', lambda m: None, qos.STREAM)
record_participant(node)
time.sleep(120)
"""


def test_fast_dds_drops_a_killed_participant_on_its_dispose_and_not_before(tmp_path, monkeypatch):
    """A subscriber process records its participant and is SIGKILLed: the publisher here stays matched
    with it (the 20 s lease), and is unmatched within 2 s of the dispose sent for it."""
    import rclpy
    from std_msgs.msg import Float64MultiArray
    from fivebar_msgs_py import qos
    monkeypatch.setenv(RECORDS_VARIABLE, str(tmp_path))
    domain = int(os.environ.get("ROS_DOMAIN_ID") or 0)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("dispose_publisher", context=context)
    victim = None
    try:
        pub = node.create_publisher(Float64MultiArray, "dispose_stream", qos.STREAM_PUBLISHER)
        victim = subprocess.Popen([sys.executable, "-c", SUBSCRIBER], env=dict(os.environ))

        def matched_within(timeout_s: float, count: int) -> bool:
            t_end = time.monotonic() + timeout_s
            while time.monotonic() < t_end:
                if pub.get_subscription_count() == count:
                    return True
                time.sleep(0.05)
            return False

        assert matched_within(60.0, 1), "the subscriber never matched"
        t_end = time.monotonic() + 10.0
        while not (tmp_path / str(victim.pid)).exists() and time.monotonic() < t_end:
            time.sleep(0.05)
        victim.send_signal(signal.SIGKILL)
        victim.wait()
        assert not matched_within(1.5, 0), "unmatched without the dispose: the control shows nothing"
        prefix = take_participant_record(tmp_path, victim.pid)
        assert prefix is not None, "the subscriber recorded no participant"
        assert send_spdp_dispose(prefix, domain) > 0
        assert matched_within(2.0, 0), "the publisher is still matched with the dead subscriber"
    finally:
        if victim is not None and victim.poll() is None:
            victim.kill()
            victim.wait()
        node.destroy_node()
        rclpy.shutdown(context=context)
