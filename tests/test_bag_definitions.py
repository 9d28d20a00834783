"""Message definitions (rosbag2 ros2msg text), type hashes and the QoS metadata format."""
import rclpy
import pytest
import yaml
from rclpy.context import Context

from fivebar_control.bag import definitions
from fivebar_control.bag.definitions import DefinitionError, SEPARATOR, message_definition, type_hash
from fivebar_control.bag.writer import qos_profiles_yaml
from fivebar_msgs_py import layout, qos


def test_definition_is_the_msg_text_then_each_dependency_once():
    text = message_definition("geometry_msgs/msg/PoseArray")
    blocks = text.split(SEPARATOR + "\n")
    assert blocks[0].startswith("# An array of poses") and "Pose[] poses" in blocks[0]
    names = [b.splitlines()[0] for b in blocks[1:]]
    assert sorted(names) == sorted(["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time", "MSG: geometry_msgs/Pose",
                                    "MSG: geometry_msgs/Point", "MSG: geometry_msgs/Quaternion"])
    assert text.count("MSG: geometry_msgs/Point\n") == 1
    # parsable by both independent readers' message parsers
    from rosbags.typesys import get_types_from_msg
    types = get_types_from_msg(text, "geometry_msgs/msg/PoseArray")
    assert "geometry_msgs/msg/PoseArray" in types
    from mcap_ros2._dynamic import generate_dynamic
    decoders = generate_dynamic("geometry_msgs/msg/PoseArray", text)
    assert "geometry_msgs/msg/PoseArray" in decoders or "geometry_msgs/PoseArray" in decoders


def test_every_cell_type_has_a_definition_and_hash():
    for type_name in set(layout.MESSAGE_TYPES.values()):
        assert message_definition(type_name)
        assert type_hash(type_name).startswith("RIHS01_") and len(type_hash(type_name)) == 7 + 64


def test_found_without_ament_prefix_path(monkeypatch):
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    definitions.find_interface_file.cache_clear()
    try:
        assert definitions.find_interface_file("sensor_msgs", "Imu").name == "Imu.msg"
        with pytest.raises(DefinitionError, match="no definition of nosuch_msgs/msg/Thing"):
            definitions.find_interface_file("nosuch_msgs", "Thing")
    finally:
        definitions.find_interface_file.cache_clear()
    with pytest.raises(DefinitionError):
        message_definition("not a type")


def test_type_hash_equals_the_graphs():
    from sensor_msgs.msg import JointState
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("hash_probe", context=ctx)
        node.create_publisher(JointState, "hash_probe_js", qos.STREAM)
        infos = node.get_publishers_info_by_topic("/hash_probe_js")
        assert definitions.type_hash_from_endpoint(infos[0]) == type_hash("sensor_msgs/msg/JointState")
        text = qos_profiles_yaml([infos[0].qos_profile])
        item = yaml.safe_load(text)[0]
        assert item["reliability"] == "reliable" and item["durability"] == "volatile"
        from rosbags.rosbag2.metadata import parse_qos
        assert parse_qos(text)[0].reliability.name == "RELIABLE"
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
