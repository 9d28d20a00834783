"""Bags cut by a kill: every complete message is read, the loss is reported, recover re-indexes."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fivebar_control.bag.mcapio import McapScanner
from fivebar_control.bag.reader import read_bag, read_run
from fivebar_control.bag.recover import recover
from bag_synthetic import write_record_bag
from fivebar_control.headless import run_scenario
from fivebar_control.metrics import summarize
from fivebar_control.scenario import scenario_from_mapping

SHORT = {"name": "short", "waypoints": [[0.0, 0.15], [0.0, 0.035], [0.0, 0.15]], "segment_duration_s": 0.4,
         "controller": "multi", "hold_s": 0.05}


@pytest.fixture(scope="module")
def short():
    sc = scenario_from_mapping(SHORT)
    return sc, run_scenario(sc)


def _all_messages(path):
    with McapScanner(path, read_summary=False) as s:
        return [(ch.topic, lt, pt, bytes(d)) for ch, lt, pt, d in s.messages()]


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_cut_inside_a_chunk(short, tmp_path, compression):
    from mcap.reader import make_reader
    sc, rec = short
    full = tmp_path / "full.mcap"
    # zstd / lz4 decode a cut frame block by block (128 / 64 KiB): chunks of several blocks
    write_record_bag(full, rec, sc, compression=compression, chunk_size=(64 if compression == "none" else 256) * 1024)
    with open(full, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    victim = chunks[len(chunks) // 2]
    cut = victim.chunk_start_offset + victim.chunk_length * 3 // 4
    data = full.read_bytes()
    part = tmp_path / "cut.mcap"
    part.write_bytes(data[:cut])
    ref = _all_messages(full)
    got = _all_messages(part)
    in_whole_chunks = sum(1 for m in ref if m[1] < victim.message_start_time)
    assert got == ref[:len(got)]                       # a prefix, byte for byte
    assert len(got) > in_whole_chunks                  # the complete messages of the cut chunk too
    bag = read_bag(part)
    r = bag.report
    assert r.truncated and r.partial_chunk_end_time == victim.message_end_time
    read_until = max(max(m[1] for m in got), victim.message_start_time)
    assert r.unread_s == pytest.approx((victim.message_end_time - read_until) * 1e-9)
    assert r.unread_s > 0 and r.unread_bytes == len(data[:cut]) - r.end_of_data
    record, info = read_run(part)
    assert info.truncated and info.unread_s == r.unread_s and 0 < len(record) < len(rec)
    np.testing.assert_array_equal(record.joint_position, rec.joint_position[:len(record)])


def test_indexed_readers_fail_on_a_cut_bag_and_recover_fixes_it(short, tmp_path):
    from rosbags.highlevel import AnyReader, AnyReaderError
    sc, rec = short
    full = tmp_path / "full.mcap"
    write_record_bag(full, rec, sc, chunk_size=64 * 1024)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    n_cut = len(_all_messages(cut))
    with pytest.raises(AnyReaderError, match="end magic"):   # an indexed reader needs the summary
        with AnyReader([cut]) as r:
            list(r.messages())
    out = tmp_path / "recovered.mcap"
    rep = recover(cut, out)
    assert rep["messages"] == n_cut and not rep["source_complete"]
    with AnyReader([out]) as r:
        assert sum(c.msgcount for c in r.connections) == n_cut
        assert {c.topic for c in r.connections} >= {"/joint_states", "/command", "/planned_path"}
        for c, t, raw in r.messages():
            r.deserialize(raw, c.msgtype)
    bag = read_bag(out)
    assert bag.report.complete and "fivebar_cell" in bag.metadata and "fivebar_recovered" in bag.metadata
    assert _all_messages(out) == _all_messages(cut)
    # a complete bag recovers to the same messages and summary
    out2 = tmp_path / "same.mcap"
    recover(full, out2)
    a, ia = read_run(full)
    b, ib = read_run(out2)
    assert summarize(a, sc.plant_params, 2, "multi") == summarize(b, sc.plant_params, 2, "multi")


CHILD = r"""
import sys, time
from rclpy.serialization import serialize_message
from fivebar_msgs_py import convert
from fivebar_control.bag.writer import BagWriter
w = BagWriter(sys.argv[1], flush_period_s=0.1)
w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
orig = w.flush
def flush():
    orig()
    print("flushed", w.message_counts["/joint_states"], flush=True)
w.flush = flush
k = 0
while True:
    w.write("/joint_states", serialize_message(convert.joint_state_msg(k, [k] * 5, [0] * 5, (0, 0))), time.time_ns(), k)
    k += 1
    time.sleep(0.0005)
"""


def test_sigkilled_writer_loses_at_most_a_flush_period(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
    flushed = []
    try:
        t0 = time.monotonic()
        while len(flushed) < 6 and time.monotonic() - t0 < 20:
            line = proc.stdout.readline()
            if line.startswith("flushed"):
                flushed.append(int(line.split()[1]))
        time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        killed_ns = time.time_ns()
        proc.wait()
    assert len(flushed) >= 6, "the child writer did not flush"
    bag = read_bag(path)
    js = bag.topics["/joint_states"]
    assert js.count >= flushed[-1] > 0
    np.testing.assert_array_equal(js.fields["stamp_ns"], np.arange(js.count))   # no gap
    assert bag.report.truncated
    lost_s = (killed_ns - js.log_time[-1]) * 1e-9
    assert lost_s < 0.1 + 0.5      # flush period + generous scheduling slack
    assert float(bag.metadata["fivebar_writer"]["flush_period_s"]) == 0.1
    out = tmp_path / "fixed.mcap"
    assert recover(path, out)["messages"] == js.count
    assert read_bag(out).report.complete
