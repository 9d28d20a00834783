"""The state_estimator node on a private graph with an actuated-only plant, and who may read the truth."""
from __future__ import annotations

import math
import pathlib
import re

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fivebar_control.nodes.state_estimator import StateEstimatorNode
from fivebar_msgs_py import layout, qos, wire
from fivebar_msgs_py.convert import command_msg, joint_state_arrays
from fivebar_sim.plant_node import PlantNode

from rosgraph import graph

START = (0.01, 0.12)
TORQUE = (0.02, -0.01)
SENSORS = "sensors: {sensing: actuated_only}"


class Monitor:
    """Answers every estimate with TORQUE (as the supervisor would), keeps estimates, joint_states and truth."""

    def __init__(self, g):
        self.node = g.node("test_monitor")
        self.estimates, self.states, self.truth, self.raw_joints = {}, {}, {}, []
        self.pub = self.node.create_publisher(Float64MultiArray, layout.COMMAND, qos.STREAM)
        self.node.create_subscription(JointState, layout.ESTIMATED_JOINT_STATES, self._on_estimate, qos.STREAM)
        self.node.create_subscription(Float64MultiArray, layout.ESTIMATOR_STATE,
                                      lambda m: self.states.setdefault(int(m.data[-1]), tuple(m.data)), qos.STREAM)
        self.node.create_subscription(Float64MultiArray, layout.PLANT_TRUTH,
                                      lambda m: self.truth.setdefault(int(m.data[-1]), tuple(m.data)), qos.STREAM)
        self.node.create_subscription(JointState, layout.JOINT_STATES, self.raw_joints.append, qos.STREAM, raw=True)

    def _on_estimate(self, msg):
        stamp, position, velocity, _ = joint_state_arrays(msg)
        self.estimates[stamp] = (position, velocity)
        self.pub.publish(command_msg(TORQUE, stamp))


def test_estimator_node_follows_an_actuated_only_plant():
    with graph() as g:
        plant = g.add(PlantNode, mode="lockstep", start_delay_s=0.0, command_source="test_monitor",
                      plant_overrides_yaml=SENSORS, start_x_m=START[0], start_y_m=START[1], min_state_subscribers=2)
        estimator = g.add(StateEstimatorNode, start_x_m=START[0], start_y_m=START[1])
        mon = Monitor(g)
        assert g.spin_until(lambda: plant.plant.step_count >= 150, 30.0), plant.statistics()
        # the plant reports the actuated encoders only
        msg = deserialize_message(mon.raw_joints[0], JointState)
        assert list(msg.name) == list(layout.ACTUATED_JOINT_NAMES) and len(msg.position) == 2
        # the controllers' view: every joint, close to the truth, on the truth's assembly mode
        common = sorted(set(mon.estimates) & set(mon.truth) & set(mon.states))
        assert len(common) > 100
        kin = plant.plant.dyn.kin
        for stamp in common:
            position, _ = mon.estimates[stamp]
            t = mon.truth[stamp]
            x, y, *_ = kin.platform_from_chains(position[0], position[2], position[1], position[3])
            assert math.hypot(x - t[2], y - t[3]) < 2e-5
            state = dict(zip(layout.ESTIMATOR_FIELDS, mon.states[stamp]))
            assert state["assembly_mode"] == t[8] and state["ambiguous"] == 0.0
            cov = np.array(mon.states[stamp][4:20]).reshape(4, 4)
            assert np.all(np.linalg.eigvalsh(0.5 * (cov + cov.T)) > 0.0)      # a covariance of (x, y, xd, yd)
        assert estimator.estimator.tracker.crossings == 0 and estimator.inputs.refused == 0
        # nothing but the test's own monitor reads the truth
        readers = {i.node_name for i in mon.node.get_subscriptions_info_by_topic(layout.PLANT_TRUTH)}
        assert readers == {"test_monitor"}


def test_no_control_node_can_take_the_plant_truth():
    """plant/truth is for analysis only: no module of the control side names it, and the one state-topic
    parameter of the control nodes cannot be set to it."""
    from fivebar_control.nodes.common import STATE_TOPIC
    root = pathlib.Path(__file__).resolve().parents[1] / "fivebar_control" / "fivebar_control"
    watchers = {"recorder.py", "mechanism_publisher.py"}       # they only listen, off the control path
    control = [root / "estimator.py", root / "multi.py", root / "headless.py",
               *(p for p in sorted((root / "nodes").glob("*.py")) if p.name not in watchers)]
    assert len(control) > 6
    pattern = re.compile(r"PLANT_TRUTH|plant/truth")
    assert [p.name for p in control if pattern.search(p.read_text())] == []
    assert STATE_TOPIC.problem(layout.PLANT_TRUTH) is not None


def test_actuated_joint_state_codec_is_plain_cdr():
    data = wire.encode_actuated_joint_state(1_234_000_000, (0.5, 1.5), (0.1, -0.2), (0.01, 0.02))
    msg = deserialize_message(data, JointState)
    assert list(msg.name) == list(layout.ACTUATED_JOINT_NAMES) and msg.header.frame_id == layout.WORLD_FRAME
    assert tuple(msg.position) == (0.5, 1.5) and tuple(msg.effort) == (0.01, 0.02)
    assert wire.decode_actuated_joint_state(data) == (1_234_000_000, (0.5, 1.5), (0.1, -0.2), (0.01, 0.02))
    full = wire.encode_joint_state(5_000_000, (1, 2, 3, 4, 5), (6, 7, 8, 9, 10), (0.1, 0.2))
    assert wire.decode_actuated_joint_state(full) == (5_000_000, (1.0, 2.0), (6.0, 7.0), (0.1, 0.2))
