"""The `mechanism_publisher` node: MarkerArray on `mechanism` from joint_states, supervisor/status and the plan."""
import math
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from fivebar_control import mechanism as mech
from fivebar_control.nodes.mechanism_publisher import MechanismPublisher
from fivebar_msgs_py import convert, layout, qos
from fivebar_msgs_py.node_tools import ParameterRefused, make_executor
from fivebar_sim.kinematics import FiveBarKinematics
from fivebar_sim.parameters import load_parameters

PARAMS = load_parameters()
KIN = FiveBarKinematics(PARAMS)
WAYPOINTS = [(0.0, 0.15), (0.0, 0.035), (-0.025, 0.025)]


def joints(x, y):
    q11, q21 = KIN.inverse_kinematics(x, y)
    return [q11, q21, *KIN.passive_angles(q11, q21, x, y)]


class Rig:
    """The node under test, and a peer that feeds it and collects what it publishes."""

    def __init__(self, ctx, **params):
        overrides = [Parameter(k, value=v) for k, v in {"rate_hz": 200.0, **params}.items()]
        self.node = MechanismPublisher(context=ctx, parameter_overrides=overrides)
        self.peer = rclpy.create_node("mechanism_peer", context=ctx)
        self.got: list[MarkerArray] = []
        self.peer.create_subscription(MarkerArray, layout.MECHANISM, self.got.append, qos.STREAM)
        self.js = self.peer.create_publisher(JointState, layout.JOINT_STATES, qos.STREAM)
        self.status = self.peer.create_publisher(Float64MultiArray, layout.SUPERVISOR_STATUS, qos.STREAM)
        self.plan = self.peer.create_publisher(PoseArray, layout.PLANNED_PATH, qos.LATCHED)
        self.ex = make_executor("single", ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(self.peer)
        self.ctx = ctx

    def spin(self, until, timeout_s=5.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not until():
            self.ex.spin_once(timeout_sec=0.01)
        return until()

    def wait_for_peers(self):
        assert self.spin(lambda: self.js.get_subscription_count() and self.status.get_subscription_count()
                         and self.node.count_publishers(layout.PLANNED_PATH)
                         and self.peer.count_subscribers(layout.MECHANISM))

    def send(self, stamp_ns, position, sigma):
        self.status.publish(convert.supervisor_msg(0.05, sigma, stamp_ns))
        self.spin(lambda: self.node._status is not None, 1.0)
        self.js.publish(convert.joint_state_msg(stamp_ns, position, [0.0] * 5, [0.0] * 5))

    def close(self):
        self.node.destroy_node()
        self.peer.destroy_node()


@pytest.fixture
def rig(ctx):
    r = Rig(ctx)
    yield r
    r.close()


def by_ns(msg: MarkerArray) -> dict[str, Marker]:
    return {m.ns: m for m in msg.markers}


def test_markers_draw_the_sample_in_the_base_frame(rig):
    rig.plan.publish(convert.planned_path_msg(WAYPOINTS, 0))
    rig.wait_for_peers()
    assert rig.spin(lambda: rig.node._waypoints is not None)
    q, stamp, sigma = joints(0.0, 0.09), 1_234_000_000, 0.6
    rig.send(stamp, q, sigma)
    assert rig.spin(lambda: rig.got), "no MarkerArray on mechanism"
    m = by_ns(rig.got[-1])
    assert set(m) == {"links", "joints", "platform", "planned_path", "type2_locus", "free_direction"}
    for marker in m.values():
        assert marker.header.frame_id == layout.WORLD_FRAME == "base"
        assert convert.time_to_ns(marker.header.stamp) == stamp          # the sample's own stamp
    p = m["platform"].pose.position
    x1, y1, x2, y2 = KIN.chain_tips(q[0], q[2], q[1], q[3])
    assert (p.x, p.y) == pytest.approx((0.5 * (x1 + x2), 0.5 * (y1 + y2)), abs=1e-12)
    # five links, four of length l and the base a; coloured by the assembly mode (sin q13 > 0 here: +1)
    pts = [(pt.x, pt.y) for pt in m["links"].points]
    lengths = [math.dist(pts[i], pts[i + 1]) for i in range(0, len(pts), 2)]
    assert lengths == pytest.approx([PARAMS.link_length_m] * 4 + [PARAMS.actuated_joint_distance_m], abs=1e-12)
    assert math.sin(q[4]) > 0
    r, g, b = mech.colour_rgb(mech.MODE_COLOURS[1])
    assert (m["links"].colors[0].r, m["links"].colors[0].g, m["links"].colors[0].b) == pytest.approx((r, g, b))
    # t_s arrow: sigma * l / 2 long, along the smallest right singular vector of A
    start, end = [np.array([pt.x, pt.y]) for pt in m["free_direction"].points]
    e1x, e1y, e2x, e2y = KIN.elbows(q[0], q[1])
    A = np.array([[p.x - e1x, p.y - e1y], [p.x - e2x, p.y - e2y]])
    v = np.linalg.svd(A)[2][-1]
    assert np.linalg.norm(end - start) == pytest.approx(sigma * mech.FREE_DIRECTION_ARROW_LINKS * PARAMS.link_length_m)
    assert abs(np.dot(v, (end - start) / np.linalg.norm(end - start))) == pytest.approx(1.0, abs=1e-9)
    assert [(pt.x, pt.y) for pt in m["planned_path"].points] == WAYPOINTS
    # the locus is the Type 2 locus of the working mode: distal links aligned there (sin q13 ~ 0)
    locus = np.array([(pt.x, pt.y) for pt in m["type2_locus"].points])
    far = locus[np.min([np.hypot(locus[:, 0] - bx, locus[:, 1]) for bx, _ in KIN.base], axis=0) > 0.01]
    assert len(far) > 50
    assert np.median([abs(math.sin(joints(x, y)[4])) for x, y in far[::5]]) < 0.01


def test_publishes_only_new_samples_and_hides_the_arrow_without_sigma(rig):
    rig.wait_for_peers()
    rig.send(1_000_000, joints(0.0, 0.15), 0.0)
    assert rig.spin(lambda: rig.got)
    rig.spin(lambda: False, 0.2)                         # 40 timer periods, no new sample
    assert len(rig.got) == 1 == rig.node.published
    assert by_ns(rig.got[0])["free_direction"].action == Marker.DELETE
    assert by_ns(rig.got[0])["planned_path"].action == Marker.DELETE     # no plan yet


def test_bad_samples_are_refused_and_the_node_goes_on(rig):
    rig.wait_for_peers()
    bad = convert.joint_state_msg(1_000_000, joints(0.0, 0.1), [0.0] * 5, [0.0] * 5)
    bad.name = ["a", "b", "c", "d", "e"]
    rig.js.publish(bad)
    assert rig.spin(lambda: rig.node.inputs.refused == 1)
    rig.spin(lambda: False, 0.05)
    assert not rig.got
    rig.send(2_000_000, joints(0.0, 0.1), 0.2)
    assert rig.spin(lambda: rig.got) and convert.time_to_ns(rig.got[0].markers[0].header.stamp) == 2_000_000


def test_rate_parameter_is_checked(ctx):
    with pytest.raises(ParameterRefused, match="rate_hz"):
        MechanismPublisher(context=ctx, parameter_overrides=[Parameter("rate_hz", value=0.0)])
