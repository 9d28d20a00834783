"""BagWriter: the rosbag2 metadata record is rosbag2's BagMetadata; an idle writer writes no chunks."""
import time

import yaml

from fivebar_control.bag.reader import read_bag
from fivebar_control.bag.writer import BagWriter
from fivebar_msgs_py import layout, wire


def test_rosbag2_metadata_record_is_a_bag_metadata_rosbag2_readers_accept(tmp_path):
    """The 'rosbag2' record's serialized_metadata, as a rosbag2 directory's metadata.yaml, opens with
    rosbags' rosbag2 reader: the distro, the topics, their counts and the messages."""
    from rosbags.rosbag2 import Reader
    d = tmp_path / "bag"
    d.mkdir()
    w = BagWriter(d / "bag_0.mcap", log_time="sim")
    w.add_topic("/joint_states", layout.MESSAGE_TYPES[layout.JOINT_STATES])
    w.add_topic("/command", layout.MESSAGE_TYPES[layout.COMMAND])
    for k in range(10):
        w.write("/joint_states", wire.encode_joint_state(k * 1_000_000, [0.0] * 5, [0.0] * 5, (0.0, 0.0)), k * 1_000_000)
    w.write("/command", wire.encode_command((0.1, 0.2), 0), 5)
    w.finish()
    text = read_bag(d / "bag_0.mcap").metadata["rosbag2"]["serialized_metadata"]
    (d / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": yaml.safe_load(text)}))
    with Reader(d) as r:
        assert r.ros_distro and r.message_count == 11 and r.duration == 9_000_000 + 1
        assert {c.topic: c.msgcount for c in r.connections} == {"/joint_states": 10, "/command": 1}
        assert r.storage.metadata.custom == {"fivebar_log_time": "sim"}
        assert sum(1 for _ in r.messages()) == 11


def test_an_idle_writer_writes_no_chunk(tmp_path):
    path = tmp_path / "idle.mcap"
    w = BagWriter(path, flush_period_s=0.01)
    w.add_topic("/joint_states", layout.MESSAGE_TYPES[layout.JOINT_STATES])
    w.write("/joint_states", wire.encode_joint_state(1, [0.0] * 5, [0.0] * 5, (0.0, 0.0)), 1)
    time.sleep(0.02)
    assert w.maybe_flush()
    size = path.stat().st_size
    for _ in range(5):                  # idle: no message, however long
        time.sleep(0.02)
        assert not w.maybe_flush()
        w.flush()
    assert path.stat().st_size == size
    w.finish()
    assert read_bag(path).report.chunks == 1
