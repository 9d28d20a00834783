"""The fixed-layout CDR codec of the hot messages agrees with rclpy's serializer, and refuses garbage."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fivebar_msgs_py import convert, layout, wire
from fivebar_msgs_py.convert import MessageError

rng = np.random.default_rng(3)


@pytest.mark.parametrize("stamp", [0, 1_000_000, 4_300_000_000, 1_797_112_262_645_673_216])
def test_joint_state_round_trips_with_rclpy(stamp):
    pos, vel, eff = rng.normal(size=5), rng.normal(size=5), rng.normal(size=2)
    data = wire.encode_joint_state(stamp, pos, vel, eff)
    msg = deserialize_message(data, JointState)                     # rclpy reads our bytes
    assert list(msg.name) == list(layout.JOINT_NAMES) and msg.header.frame_id == layout.WORLD_FRAME
    assert convert.time_to_ns(msg.header.stamp) == stamp
    assert np.array_equal(msg.position, pos) and np.array_equal(msg.velocity, vel)
    assert list(msg.effort) == [eff[0], eff[1], 0.0, 0.0, 0.0]
    typed = serialize_message(convert.joint_state_msg(stamp, pos, vel, eff))
    for raw in (data, typed):                                        # we read rclpy's bytes and ours
        s, p, v, e = wire.decode_joint_state(raw)
        ref = convert.joint_state_arrays(deserialize_message(raw, JointState))
        assert s == ref[0] == layout.array_stamp(stamp)
        assert np.array_equal(p, ref[1]) and np.array_equal(v, ref[2]) and np.array_equal(e, ref[3])


def test_joint_state_in_another_order_is_reordered():
    msg = convert.joint_state_msg(5, range(5), range(5), (1.0, 2.0))
    order = [4, 2, 0, 3, 1]
    msg.name = [msg.name[i] for i in order]
    msg.position, msg.velocity, msg.effort = ([list(f)[i] for i in order] for f in (msg.position, msg.velocity,
                                                                                     msg.effort))
    _, p, v, e = wire.decode_joint_state(serialize_message(msg))
    assert list(p) == [0, 1, 2, 3, 4] and list(e) == [1.0, 2.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("field,values", [("position", [0.0, math.nan, 0, 0, 0]), ("velocity", [0.0] * 4),
                                          ("effort", [math.inf] * 5)])
def test_bad_joint_states_are_refused(field, values):
    msg = convert.joint_state_msg(5, [0.0] * 5, [0.0] * 5, (0.0, 0.0))
    setattr(msg, field, values)
    with pytest.raises(MessageError, match=field):
        wire.decode_joint_state(serialize_message(msg))


def test_truncated_or_foreign_joint_states_are_refused():
    data = wire.encode_joint_state(5, [0.0] * 5, [0.0] * 5, (0.0, 0.0))
    with pytest.raises(MessageError):
        wire.decode_joint_state(data[:-30])
    msg = convert.joint_state_msg(5, [0.0] * 5, [0.0] * 5, (0.0, 0.0))
    msg.name = ["a", "b", "c", "d", "e"]
    with pytest.raises(MessageError, match="joints"):
        wire.decode_joint_state(serialize_message(msg))


@pytest.mark.parametrize("fields", [layout.COMMAND_FIELDS, layout.DESIRED_FIELDS, layout.SUPERVISOR_FIELDS])
def test_arrays_round_trip_with_rclpy(fields):
    values = rng.normal(size=len(fields)).tolist()
    data = wire.encode_array(values, fields)
    msg = deserialize_message(data, Float64MultiArray)
    assert list(msg.data) == values
    assert msg.layout.dim[0].label == ",".join(fields) and msg.layout.dim[0].size == len(fields)
    assert wire.decode_array(data) == tuple(values)
    assert wire.decode_array(serialize_message(convert._array_msg(values, fields))) == tuple(values)


@pytest.mark.parametrize("dims", [0, 1, 3])
def test_arrays_with_any_layout_decode(dims):
    msg = Float64MultiArray(data=[1.5, -2.0, 3.25])
    msg.layout.dim = [MultiArrayDimension(label="x" * (i + 1), size=3, stride=3) for i in range(dims)]
    msg.layout.data_offset = 7
    assert wire.decode_array(serialize_message(msg)) == (1.5, -2.0, 3.25)
    assert wire.decode_array(serialize_message(Float64MultiArray())) == ()


def test_command_bytes_validate_like_typed_commands():
    assert convert.command_fields(wire.decode_array(wire.encode_command((0.1, -0.2), 7_000_000))) == \
        ((0.1, -0.2), 7_000_000)
    for bad in ([0.1], [math.nan, 0.0], [0.1, 0.2, 0.5]):
        with pytest.raises(MessageError):
            convert.command_fields(wire.decode_array(serialize_message(Float64MultiArray(data=bad))))
    with pytest.raises(MessageError):
        wire.decode_array(wire.encode_command((0.1, 0.2), 5)[:-5])


def _definition(type_name):
    from fivebar_control.bag.definitions import message_definition
    return message_definition(type_name)


def test_any_type_decodes_from_its_definition_as_rclpy_does():
    """wire.decode_message (the bag tools' decoder: no rclpy) against rclpy's deserializer."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PointStamped
    plan = convert.planned_path_msg([(0.0, 0.15), (-0.01, 0.035), (0.02, 0.1)], 123_456_789_000)
    got = wire.decode_message("geometry_msgs/msg/PoseArray", _definition("geometry_msgs/msg/PoseArray"),
                              serialize_message(plan))
    assert got["header"] == {"stamp": {"sec": 123, "nanosec": 456_789_000}, "frame_id": layout.WORLD_FRAME}
    assert [(p["position"]["x"], p["position"]["y"], p["orientation"]["w"]) for p in got["poses"]] == \
        [(p.position.x, p.position.y, p.orientation.w) for p in plan.poses]
    diag = DiagnosticArray(status=[DiagnosticStatus(level=DiagnosticStatus.WARN, name="fivebar plant", message="m",
                                                    hardware_id="hw", values=[KeyValue(key="k", value="1.5")]),
                                   DiagnosticStatus(level=DiagnosticStatus.ERROR, name="b")])
    got = wire.decode_message("diagnostic_msgs/msg/DiagnosticArray",
                              _definition("diagnostic_msgs/msg/DiagnosticArray"), serialize_message(diag))
    assert [(s["level"], s["name"], s["message"], s["hardware_id"], s["values"]) for s in got["status"]] == \
        [(1, "fivebar plant", "m", "hw", [{"key": "k", "value": "1.5"}]), (2, "b", "", "", [])]
    goal = PointStamped()
    goal.point.x, goal.point.y = 0.01, -0.2
    got = wire.decode_message("geometry_msgs/msg/PointStamped", _definition("geometry_msgs/msg/PointStamped"),
                              serialize_message(goal))
    assert got["point"] == {"x": 0.01, "y": -0.2, "z": 0.0}
    imu = convert.imu_msg(5, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3), 0.01, 0.02)
    got = wire.decode_message("sensor_msgs/msg/Imu", _definition("sensor_msgs/msg/Imu"), serialize_message(imu))
    assert got["linear_acceleration_covariance"] == list(imu.linear_acceleration_covariance)
    assert got["angular_velocity"] == {"x": 0.1, "y": 0.2, "z": 0.3}


def test_damaged_bytes_of_any_type_raise_message_error_only():
    data = serialize_message(convert.planned_path_msg([(0.0, 0.15)] * 4, 7))
    definition = _definition("geometry_msgs/msg/PoseArray")
    for cut in range(0, len(data), 7):
        with pytest.raises(MessageError):
            wire.decode_message("geometry_msgs/msg/PoseArray", definition, data[:cut])
    huge = bytearray(data)
    huge[24:28] = b"\xff\xff\xff\x7f"                     # the poses count
    with pytest.raises(MessageError, match="announced"):
        wire.decode_message("geometry_msgs/msg/PoseArray", definition, bytes(huge))


def test_big_endian_cdr_is_read():
    import struct
    body = struct.pack(">I", 1) + struct.pack(">I", 2) + b"x\x00" + b"\x00\x00" + struct.pack(">III", 3, 3, 0)
    body += struct.pack(">I", 3) + b"\x00" * 4 + struct.pack(">3d", 1.5, -2.0, 3.25)   # pad to 8 (payload offset 24)
    assert wire.decode_array(b"\x00\x00\x00\x00" + body) == (1.5, -2.0, 3.25)
    assert wire.decode_array(wire.encode_array((1.5, -2.0, 3.25), ("a", "b", "c"))) == (1.5, -2.0, 3.25)


@pytest.mark.parametrize("stamp", [0, 1_500_000_001, 1_797_112_262_645_673_216])
def test_clock_encodes_as_rclpy(stamp):
    from rosgraph_msgs.msg import Clock
    assert wire.encode_clock(stamp) == serialize_message(Clock(clock=convert.ns_to_time(stamp)))


_FUZZ_TYPES = ("geometry_msgs/msg/PoseArray", "diagnostic_msgs/msg/DiagnosticArray", "sensor_msgs/msg/JointState")


def _valid(type_name):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    if type_name == "geometry_msgs/msg/PoseArray":
        return serialize_message(convert.planned_path_msg([(0.0, 0.15), (0.01, 0.05)], 9))
    if type_name == "diagnostic_msgs/msg/DiagnosticArray":
        return serialize_message(DiagnosticArray(status=[DiagnosticStatus(name="p", values=[KeyValue(key="k", value="v")])]))
    return wire.encode_joint_state(3, [0.1] * 5, [0.2] * 5, (0.3, 0.4))


@pytest.mark.parametrize("type_name", _FUZZ_TYPES)
def test_any_bytes_decode_or_raise_message_error(type_name):
    """Mutated and random bytes: a value or MessageError, never another exception (hypothesis)."""
    from hypothesis import given, settings, strategies as st
    definition, valid = _definition(type_name), _valid(type_name)

    @settings(max_examples=300, deadline=None)
    @given(st.one_of(st.binary(max_size=200),
                     st.tuples(st.integers(0, len(valid) - 1), st.integers(0, 255)).map(
                         lambda m: valid[:m[0]] + bytes([m[1]]) + valid[m[0] + 1:]),
                     st.integers(0, len(valid)).map(lambda n: valid[:n])))
    def check(data):
        for decode in (lambda: wire.decode_message(type_name, definition, data),
                       lambda: wire.decode_array(data), lambda: wire.decode_joint_state(data)):
            try:
                decode()
            except MessageError:
                pass

    check()


def test_diagnostic_levels_read_as_rclpy_serializes_them():
    """The watchers' cheap read of a DiagnosticArray gives every status's (name, level) as rclpy wrote
    them, whatever its values; every cut of the bytes is refused with MessageError."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    statuses = [DiagnosticStatus(name=f"node {i}", level=bytes([i % 4]), message="m" * i, hardware_id="h",
                                 values=[KeyValue(key=f"k{j}", value="v" * j) for j in range(3 * i)])
                for i in range(4)]
    msg = DiagnosticArray(status=statuses)
    msg.header.frame_id = "frame"
    data = serialize_message(msg)
    assert wire.decode_diagnostic_levels(data) == tuple((s.name, s.level[0]) for s in statuses)
    for cut in range(4, len(data) - 1, 7):
        with pytest.raises(MessageError):
            wire.decode_diagnostic_levels(data[:cut])


def test_a_marker_array_is_stamped_by_its_first_marker():
    """The recorder stamps a mechanism frame (MarkerArray) by its markers' header, an empty one not at all."""
    from fivebar_control.bag import cdr
    from visualization_msgs.msg import Marker, MarkerArray
    first, second = Marker(), Marker()
    first.header.stamp.sec, first.header.stamp.nanosec = 3, 5
    second.header.stamp.sec = 9
    kind = "visualization_msgs/msg/MarkerArray"
    assert cdr.source_stamp_ns(kind, serialize_message(MarkerArray(markers=[first, second]))) == 3_000_000_005
    assert cdr.source_stamp_ns(kind, serialize_message(MarkerArray())) is None
    assert cdr.source_stamp_ns(kind, b"\x00\x01\x00\x00\x05") is None


@pytest.mark.parametrize("stamp", [0, 1_500_000_001, 1_797_176_412_878_181_120])
def test_imu_encodes_as_rclpy_serializes_the_typed_message(stamp):
    """The plant's serialized IMU decodes as rclpy's serialization of convert.imu_msg, field for field."""
    from sensor_msgs.msg import Imu
    accel, rate = (0.25, -9.5, 9.81), (0.0, 0.0, -3.5)
    data = wire.encode_imu(stamp, accel, rate, 0.02, 0.001)
    typed = serialize_message(convert.imu_msg(stamp, accel, rate, 0.02, 0.001))
    assert len(data) == len(typed)                      # the same layout (padding bytes may differ)
    back, want = deserialize_message(data, Imu), deserialize_message(typed, Imu)
    for field in ("header", "orientation", "angular_velocity", "linear_acceleration"):
        assert getattr(back, field) == getattr(want, field), field
    for field in ("orientation_covariance", "angular_velocity_covariance", "linear_acceleration_covariance"):
        assert list(getattr(back, field)) == list(getattr(want, field)), field
    assert back.header.frame_id == layout.IMU_FRAME and back.orientation_covariance[0] == -1.0
    assert wire.decode_imu(data) == (layout.array_stamp(stamp), rate, accel)


def _typed_marker(d: "wire.MarkerData", stamp_ns: int, frame_id: str):
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker
    m = Marker(ns=d.ns, id=d.id, type=d.type, action=d.action)
    m.header.stamp = convert.ns_to_time(stamp_ns)
    m.header.frame_id = frame_id
    m.pose.position.x, m.pose.position.y = d.position
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = d.scale
    m.color = ColorRGBA(r=d.colour[0], g=d.colour[1], b=d.colour[2], a=d.colour[3])
    pts = np.frombuffer(d.points, "<f8").reshape(-1, 3)
    m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in pts]
    m.colors = [ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))
                for r, g, b, a in np.frombuffer(d.colours, "<f4").reshape(-1, 4)]
    return m


_floats = st.floats(-1e3, 1e3, allow_nan=False)
_names = st.text(st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=12)
_unit = st.floats(0.0, 1.0)
_markers = st.builds(
    wire.MarkerData, ns=_names, type=st.integers(0, 12), action=st.sampled_from([0, 2, 3]),
    scale=st.tuples(_floats, _floats, _floats), colour=st.tuples(_unit, _unit, _unit, _unit),
    position=st.tuples(_floats, _floats),
    points=st.lists(st.tuples(_floats, _floats), max_size=9).map(wire.pack_points),
    colours=st.lists(st.tuples(_unit, _unit, _unit, _unit), max_size=5).map(wire.pack_colours),
    id=st.integers(-2**31, 2**31 - 1))


@settings(max_examples=200, deadline=None)
@given(markers=st.lists(_markers, max_size=6), stamp=st.integers(0, (2**31 - 1) * 10**9), frame_id=_names)
def test_marker_arrays_encode_as_rclpy_serializes_the_typed_message(markers, stamp, frame_id):
    """Any sequence of markers (every alignment of the points after strings of any length): rclpy reads
    our bytes as the typed message it would serialize itself, to the same length (padding bytes aside:
    rclpy leaves them unset)."""
    from visualization_msgs.msg import MarkerArray
    data = wire.encode_marker_array(stamp, frame_id, markers)
    typed = serialize_message(MarkerArray(markers=[_typed_marker(m, stamp, frame_id) for m in markers]))
    assert len(data) == len(typed)
    assert deserialize_message(data, MarkerArray) == deserialize_message(typed, MarkerArray)


_TEXT = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12)


@settings(max_examples=60, deadline=None)
@given(stamp=st.integers(0, (1 << 31) * 1_000_000_000 - 1),     # Time.sec is an int32
       statuses=st.lists(st.tuples(st.integers(0, 3), _TEXT, _TEXT, _TEXT, st.lists(st.tuples(_TEXT, _TEXT), max_size=6)),
                         max_size=3))
def test_diagnostic_array_is_serialized_as_rclpy_serializes_it(stamp, statuses):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    msg = DiagnosticArray(status=[DiagnosticStatus(level=bytes((lv,)), name=n, message=m, hardware_id=h,
                                                   values=[KeyValue(key=k, value=v) for k, v in values])
                                  for lv, n, m, h, values in statuses])
    msg.header.stamp = convert.ns_to_time(stamp)
    data, typed = wire.encode_diagnostic_array(stamp, statuses), serialize_message(msg)
    # rclpy's bytes equal ours except in the alignment padding, which Fast CDR leaves unwritten
    assert len(data) == len(typed) and deserialize_message(data, DiagnosticArray) == msg


def test_diagnostic_array_takes_the_message_level_constants():
    from diagnostic_msgs.msg import DiagnosticStatus
    data = wire.encode_diagnostic_array(0, [(DiagnosticStatus.ERROR, "plant", "m", "fivebar", [("k", "v")])])
    assert wire.decode_diagnostic_levels(data) == (("plant", DiagnosticStatus.ERROR[0]),)
