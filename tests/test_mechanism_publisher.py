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
        """One sample as the cell sends it: joint_states, then the supervisor's status for it."""
        seen = self.node.samples
        self.js.publish(convert.joint_state_msg(stamp_ns, position, [0.0] * 5, [0.0] * 5))
        assert self.spin(lambda: self.node.samples > seen, 2.0)
        self.status.publish(convert.supervisor_msg(0.05, sigma, stamp_ns))
        assert self.spin(lambda: self.node._sigma == sigma and self.node._pending is None, 2.0)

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
    assert rig.spin(lambda: rig.node._path.action == Marker.ADD)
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


def test_one_frame_per_period_of_the_samples_stamps_with_their_own_sigma(rig):
    rig.wait_for_peers()                                  # rate_hz 200: one frame per 5 ms of stamps
    for k in range(23):                                   # samples every 1 ms, sigma = k / 100
        rig.send(k * 1_000_000, joints(0.0, 0.15 - 0.001 * k), k / 100.0)
    rig.spin(lambda: len(rig.got) >= 5, 2.0)
    stamps = [convert.time_to_ns(m.markers[0].header.stamp) for m in rig.got]
    assert stamps == [0, 5_000_000, 10_000_000, 15_000_000, 20_000_000] and rig.node.published == 5
    for m, stamp in zip(rig.got, stamps):
        k = stamp // 1_000_000
        assert by_ns(m)["platform"].pose.position.y == pytest.approx(0.15 - 0.001 * k, abs=1e-12)
        arrow = by_ns(m)["free_direction"]
        if k == 0:
            assert arrow.action == Marker.DELETE         # sigma = 0: no arrow
        else:
            a, b = arrow.points
            assert math.hypot(b.x - a.x, b.y - a.y) == pytest.approx(
                k / 100.0 * mech.FREE_DIRECTION_ARROW_LINKS * PARAMS.link_length_m)   # that sample's sigma
    assert by_ns(rig.got[0])["planned_path"].action == Marker.DELETE     # no plan yet


def test_a_sample_without_status_is_drawn_with_the_latest_sigma(rig):
    rig.wait_for_peers()
    rig.send(0, joints(0.0, 0.1), 0.3)
    rig.js.publish(convert.joint_state_msg(10_000_000, joints(0.0, 0.12), [0.0] * 5, [0.0] * 5))
    assert rig.spin(lambda: rig.node.samples == 2)
    rig.js.publish(convert.joint_state_msg(20_000_000, joints(0.0, 0.13), [0.0] * 5, [0.0] * 5))
    assert rig.spin(lambda: len(rig.got) == 2)
    a, b = by_ns(rig.got[1])["free_direction"].points
    assert by_ns(rig.got[1])["platform"].pose.position.y == pytest.approx(0.12)
    assert math.hypot(b.x - a.x, b.y - a.y) == pytest.approx(0.3 * mech.FREE_DIRECTION_ARROW_LINKS * PARAMS.link_length_m)


def test_bad_samples_are_refused_and_the_node_goes_on(rig):
    rig.wait_for_peers()
    bad = convert.joint_state_msg(1_000_000, joints(0.0, 0.1), [0.0] * 5, [0.0] * 5)
    bad.name = ["a", "b", "c", "d", "e"]
    rig.js.publish(bad)
    assert rig.spin(lambda: rig.node.inputs.refused == 1)
    rig.status.publish(convert.supervisor_msg(0.05, math.nan, 1_000_000))
    assert rig.spin(lambda: rig.node.inputs.refused == 2)
    rig.spin(lambda: False, 0.05)
    assert not rig.got
    rig.send(2_000_000, joints(0.0, 0.1), 0.2)
    assert rig.spin(lambda: rig.got) and convert.time_to_ns(rig.got[0].markers[0].header.stamp) == 2_000_000


def test_rate_parameter_is_checked(ctx):
    with pytest.raises(ParameterRefused, match="rate_hz"):
        MechanismPublisher(context=ctx, parameter_overrides=[Parameter("rate_hz", value=0.0)])


def test_lockstep_cell_records_one_frame_per_period_of_sim_time(tmp_path):
    """In the cell (lock-step, sim time): `mechanism` is recorded, rate_hz frames per simulated second,
    each drawing the joint_states sample of its stamp with that sample's sigma."""
    import yaml
    from mcap_ros2.reader import read_ros2_messages
    from fivebar_control.cell import run_cell
    spec = tmp_path / "shuttle.yaml"
    spec.write_text(yaml.safe_dump({"name": "shuttle", "waypoints": [[0.0, 0.15], [0.0, 0.035]],
                                    "segment_duration_s": 0.4, "controller": "multi", "hold_s": 0.05}))
    run = run_cell(str(spec), "lockstep", bag=tmp_path / "cell.mcap")
    msgs: dict[str, dict] = {}
    for m in read_ros2_messages(str(run.bag_path)):
        topic = m.channel.topic.lstrip("/")
        if topic == layout.MECHANISM:
            msgs.setdefault(topic, {})[convert.time_to_ns(m.ros_msg.markers[0].header.stamp)] = m.ros_msg
        elif topic == layout.JOINT_STATES:
            msgs.setdefault(topic, {})[convert.time_to_ns(m.ros_msg.header.stamp)] = m.ros_msg
        elif topic == layout.SUPERVISOR_STATUS:
            msgs.setdefault(topic, {})[int(m.ros_msg.data[2])] = m.ros_msg
    period_ns = round(1e9 / 50.0)                          # the default rate_hz
    stamps = sorted(msgs[layout.JOINT_STATES])
    assert sorted(msgs[layout.MECHANISM]) == [s for s in stamps if (s - stamps[0]) % period_ns == 0]
    assert len(msgs[layout.MECHANISM]) == 1 + (stamps[-1] - stamps[0]) // period_ns
    drew_arrow = 0
    for stamp, frame in msgs[layout.MECHANISM].items():
        q = msgs[layout.JOINT_STATES][stamp].position
        x1, y1, x2, y2 = KIN.chain_tips(q[0], q[2], q[1], q[3])
        p = by_ns(frame)["platform"].pose.position
        assert (p.x, p.y) == pytest.approx((0.5 * (x1 + x2), 0.5 * (y1 + y2)), abs=1e-12)
        sigma = msgs[layout.SUPERVISOR_STATUS][stamp].data[1]
        arrow = by_ns(frame)["free_direction"]
        if sigma > 0:
            drew_arrow += 1
            a, b = arrow.points
            assert math.hypot(b.x - a.x, b.y - a.y) == pytest.approx(
                sigma * mech.FREE_DIRECTION_ARROW_LINKS * PARAMS.link_length_m)
        else:
            assert arrow.action == Marker.DELETE
    assert drew_arrow > 0                                  # the shuttle crosses the locus: sigma > 0 there
