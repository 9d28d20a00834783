"""The project's bag reader against mcap_ros2 / rosbags, and read_run -> summarize round trips."""
from pathlib import Path

import numpy as np
import pytest

from fivebar_control.bag.reader import BagError, read_bag, read_run
from bag_synthetic import write_record_bag
from fivebar_control.bag.writer import BagWriter
from fivebar_control.headless import run_scenario
from fivebar_control.metrics import summarize
from fivebar_control.scenario import load_scenario, scenario_from_mapping
from fivebar_msgs_py import layout

SHORT = {"name": "short", "waypoints": [[0.0, 0.15], [0.0, 0.035], [0.0, 0.15]], "segment_duration_s": 0.4,
         "controller": "multi", "hold_s": 0.05}


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario("paper")
    return sc, run_scenario(sc)


@pytest.fixture(scope="module")
def short():
    sc = scenario_from_mapping(SHORT)
    return sc, run_scenario(sc)


@pytest.fixture(scope="module")
def paper_bag(paper, tmp_path_factory):
    sc, rec = paper
    path = tmp_path_factory.mktemp("paper") / "paper.mcap"
    write_record_bag(path, rec, sc)
    return path


def test_read_run_summary_equals_the_live_summary(paper, paper_bag):
    sc, rec = paper
    got, info = read_run(paper_bag)
    live = summarize(rec, sc.plant_params, sc.planned_crossings(), sc.controller)
    assert summarize(got, sc.plant_params, sc.planned_crossings(), sc.controller) == live
    assert live["crossings_done"] == 8 and live["success"]
    for name in ("joint_position", "joint_velocity", "applied_torque", "command", "imu_acceleration",
                 "desired_position", "desired_velocity", "desired_acceleration", "sigma"):
        np.testing.assert_array_equal(getattr(got, name), getattr(rec, name), err_msg=name)
    assert info.complete and not info.truncated and info.unread_s == 0.0
    assert info.missing == {layout.IMU: 0, layout.COMMAND: 0, layout.DESIRED_MOTION: 0,
                               layout.SUPERVISOR_STATUS: 0}
    assert info.topics["/joint_states"]["count"] == len(rec)
    assert info.controller == "multi" and info.mode == "lockstep" and info.scenario_name == "paper"
    assert info.planned_waypoints == [tuple(map(float, p)) for p in sc.waypoints]
    assert info.scenario["segment_duration_s"] == 0.4
    assert info.parameters["geometry"]["link_length_m"] == sc.plant_params.link_length_m


def _mcap_ros2_messages(path):
    from mcap_ros2.reader import read_ros2_messages
    out = {}
    for m in read_ros2_messages(str(path)):
        out.setdefault(m.channel.topic, []).append(m)
    return out


def test_arrays_equal_mcap_ros2_decoding(paper_bag):
    bag = read_bag(paper_bag)
    ref = _mcap_ros2_messages(paper_bag)
    assert set(ref) == {t for t, d in bag.topics.items() if d.count}
    for topic, msgs in ref.items():
        d = bag.topics[topic]
        assert d.count == len(msgs) and d.rejected == 0, topic
        np.testing.assert_array_equal(d.log_time, [m.log_time_ns for m in msgs])
        np.testing.assert_array_equal(d.publish_time, [m.publish_time_ns for m in msgs])
        r = [m.ros_msg for m in msgs]
        f = d.fields
        if d.type == "sensor_msgs/msg/JointState":
            assert d.info["names"] == layout.JOINT_NAMES
            np.testing.assert_array_equal(f["stamp_ns"], [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in r])
            for key in ("position", "velocity", "effort"):
                np.testing.assert_array_equal(f[key], [getattr(m, key) for m in r])
        elif d.type == "sensor_msgs/msg/Imu":
            np.testing.assert_array_equal(f["stamp_ns"], [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in r])
            for key in ("linear_acceleration", "angular_velocity"):
                np.testing.assert_array_equal(f[key], [[getattr(m, key).x, getattr(m, key).y, getattr(m, key).z] for m in r])
            np.testing.assert_array_equal(f["orientation"], [[m.orientation.x, m.orientation.y, m.orientation.z,
                                                              m.orientation.w] for m in r])
            np.testing.assert_array_equal(f["linear_acceleration_covariance"], [m.linear_acceleration_covariance for m in r])
            np.testing.assert_array_equal(f["orientation_covariance"], [m.orientation_covariance for m in r])
        elif d.type == "std_msgs/msg/Float64MultiArray":
            np.testing.assert_array_equal(f["data"], [m.data for m in r])
            assert ",".join(d.info["labels"]) == r[0].layout.dim[0].label
        elif d.type == "rosgraph_msgs/msg/Clock":
            np.testing.assert_array_equal(f["clock_ns"], [m.clock.sec * 10**9 + m.clock.nanosec for m in r])
        else:
            assert len(d.messages) == len(msgs)
    # and against rclpy's own deserializer, straight from the bytes
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu, JointState
    from fivebar_control.bag.mcapio import McapScanner
    js, imu = bag.topics["/joint_states"].fields, bag.topics["/imu"].fields
    k = {"/joint_states": 0, "/imu": 0}
    with McapScanner(paper_bag) as s:
        for ch, _, _, data in s.messages():
            if ch.topic == "/joint_states" and k[ch.topic] < 300:
                m = deserialize_message(data, JointState)
                assert list(m.effort) == js["effort"][k[ch.topic]].tolist()
                assert list(m.position) == js["position"][k[ch.topic]].tolist()
            elif ch.topic == "/imu" and k[ch.topic] < 300:
                m = deserialize_message(data, Imu)
                a = m.linear_acceleration
                assert [a.x, a.y, a.z] == imu["linear_acceleration"][k[ch.topic]].tolist()
            if ch.topic in k:
                k[ch.topic] += 1


def test_layout_changes_within_a_topic_are_decoded_not_assumed(tmp_path):
    """Joint order permuted, other frame id, a 2-value command, a JointState with 4 joints."""
    from rclpy.serialization import serialize_message
    from fivebar_msgs_py import convert
    from sensor_msgs.msg import JointState
    path = tmp_path / "mixed.mcap"
    w = BagWriter(path)
    w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    w.add_topic("/command", "std_msgs/msg/Float64MultiArray")
    pos = np.arange(5) * 0.1
    for k in range(10):
        w.write("/joint_states", serialize_message(convert.joint_state_msg(k, pos + k, -pos, (k, -k))), 100 + k, k)
    odd = JointState(name=["q13", "q22", "q12", "q21", "q11"], position=list(pos[::-1]), velocity=list(-pos[::-1]),
                     effort=[0.0, 0.0, 0.0, 5.0, 4.0])
    odd.header.frame_id = "somewhere_else"
    w.write("/joint_states", serialize_message(odd), 200, 0)
    w.write("/joint_states", serialize_message(JointState(name=["a", "b", "c", "d"], position=[1.0] * 4)), 201, 0)
    w.write("/command", serialize_message(convert.command_msg((1.0, 2.0), 7)), 300, 7)
    from std_msgs.msg import Float64MultiArray
    w.write("/command", serialize_message(Float64MultiArray(data=[3.0, 4.0])), 301, 301)
    w.finish()
    bag = read_bag(path)
    js = bag.topics["/joint_states"]
    assert js.count == 12 and js.rejected == 1
    np.testing.assert_array_equal(js.fields["position"][10], pos)
    np.testing.assert_array_equal(js.fields["effort"][10], [4.0, 5.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(js.fields["position"][3], pos + 3)
    cmd = bag.topics["/command"].fields["data"]
    np.testing.assert_array_equal(cmd[0], [1.0, 2.0, 7.0])
    assert cmd[1, :2].tolist() == [3.0, 4.0] and np.isnan(cmd[1, 2])


def test_missing_and_duplicate_samples_are_held_and_counted(short, tmp_path):
    sc, rec = short
    path = tmp_path / "holes.mcap"
    w = write_record_bag(path, rec, sc, finish=False)
    # a duplicated joint_states sample (same stamp) and a stray command for an unknown stamp
    from rclpy.serialization import serialize_message
    from fivebar_msgs_py import convert
    w.write("/joint_states", serialize_message(convert.joint_state_msg(0, [9] * 5, [9] * 5, (9, 9))), 2 * 10**18, 0)
    w.write("/command", serialize_message(convert.command_msg((5.0, 5.0), 123)), 2 * 10**18, 123)
    w.finish()
    got, info = read_run(path)
    assert len(got) == len(rec) and info.duplicates == 1
    np.testing.assert_array_equal(got.joint_position[0], rec.joint_position[0])  # the first one is kept
    # now drop rows from command and imu: write a bag with only part of the commands
    path2 = tmp_path / "nocmd.mcap"
    w = write_record_bag(path2, rec, sc, topics=[t for t in layout.MESSAGE_TYPES if t != layout.COMMAND],
                         finish=False)
    w.add_topic("/command", "std_msgs/msg/Float64MultiArray")
    stamps = np.round(rec.time_s * 1e9).astype(np.int64)
    for k in range(0, len(rec), 2):   # every other command
        w.write("/command", serialize_message(convert.command_msg(rec.command[k], int(stamps[k]))), 10**18 + k, int(stamps[k]))
    w.finish()
    got, info = read_run(path2)
    assert info.missing[layout.COMMAND] == len(rec) // 2
    np.testing.assert_array_equal(got.command[1::2], rec.command[0:len(rec) - 1:2])  # held
    np.testing.assert_array_equal(got.command[0::2], rec.command[0::2])


def test_namespaced_cell(short, tmp_path):
    sc, rec = short
    path = tmp_path / "ns.mcap"
    write_record_bag(path, rec, sc, namespace="/cell2")
    got, info = read_run(path)
    assert info.namespace == "/cell2" and "/cell2/joint_states" in info.topics and "/clock" in info.topics
    assert summarize(got, sc.plant_params, 2, "multi") == summarize(rec, sc.plant_params, 2, "multi")


def test_rosbags_anyreader_and_summary(paper_bag, paper):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    _, rec = paper
    with AnyReader([Path(paper_bag)]) as r:
        conns = {c.topic: c for c in r.connections}
        assert conns["/joint_states"].msgtype == "sensor_msgs/msg/JointState"
        assert conns["/supervisor/status"].msgcount == len(rec)
        assert conns["/planned_path"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
        last, n = -1, 0
        for c, t, raw in r.messages():
            assert t >= last
            last, n = t, n + 1
            if c.topic == "/imu" and n < 50:
                m = r.deserialize(raw, c.msgtype)
                assert m.header.frame_id == layout.IMU_FRAME
        assert n == sum(c.msgcount for c in r.connections)
    with open(paper_bag, "rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        assert s.statistics.message_count == n and s.chunk_indexes
        assert reader.get_header().profile == "ros2"
        ch = next(c for c in s.channels.values() if c.topic == "/joint_states")
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_") and "offered_qos_profiles" in ch.metadata
        assert s.schemas[ch.schema_id].encoding == "ros2msg"


def test_clear_errors(tmp_path, short):
    sc, rec = short
    with pytest.raises(BagError, match="no such file"):
        read_run(tmp_path / "nope.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"hello world, not a bag" * 10)
    with pytest.raises(BagError, match="not an MCAP file"):
        read_run(tmp_path / "junk.mcap")
    BagWriter(tmp_path / "empty.mcap").finish()
    with pytest.raises(BagError, match="empty bag"):
        read_run(tmp_path / "empty.mcap")
    from mcap.writer import Writer
    with open(tmp_path / "json.mcap", "wb") as f:
        w = Writer(f)
        w.start(profile="", library="x")
        sid = w.register_schema("Foo", "jsonschema", b"{}")
        cid = w.register_channel("/foo", "json", sid)
        w.add_message(cid, 1, b'{"a": 1}', 1)
        w.finish()
    with pytest.raises(BagError, match="not a ROS 2 bag"):
        read_run(tmp_path / "json.mcap")
    write_record_bag(tmp_path / "noimu.mcap", rec, sc, topics=[layout.JOINT_STATES, layout.COMMAND])
    with pytest.raises(BagError, match=r"missing required topic\(s\) /imu, /desired_motion"):
        read_run(tmp_path / "noimu.mcap")


def test_wall_clock_stamps_beyond_2_53_still_join(short, tmp_path):
    """Real-time bags carry epoch stamps (~1.8e18 ns): in a Float64MultiArray they are rounded."""
    sc, rec = short
    path = tmp_path / "wall.mcap"
    offset = 1_797_112_979_634_467_165
    write_record_bag(path, rec, sc, mode="realtime", stamp_offset_ns=offset)
    bag = read_bag(path)
    assert not np.array_equal(bag.topics["/command"].fields["data"][:, 2].astype(np.int64),
                              bag.topics["/joint_states"].fields["stamp_ns"])     # really rounded
    got, info = read_run(path)
    assert all(v == 0 for v in info.missing.values()), info.missing
    np.testing.assert_array_equal(got.command, rec.command)
    np.testing.assert_array_equal(got.sigma, rec.sigma)
    a = summarize(got, sc.plant_params, 2, "multi")
    b = summarize(rec, sc.plant_params, 2, "multi")
    assert a.pop("duration_s") == pytest.approx(b.pop("duration_s"), abs=1e-6)
    assert a == b
