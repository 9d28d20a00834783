"""The intra-process bus of a one-process cell (fivebar_msgs_py.intra_process), without a graph, and wired
into real nodes on a private context: what the in-process subscribers get, what DDS still carries."""
from __future__ import annotations

import time

import pytest
from fivebar_msgs_py import intra_process, layout, qos, wire
from fivebar_msgs_py.intra_process import IntraProcessBus


class FakePublisher:
    def __init__(self, log, name, subscribers=1):
        self.log, self.name, self.subscribers, self.counted = log, name, subscribers, 0

    def publish(self, data):
        self.log.append(("dds", self.name, data))

    def get_subscription_count(self):
        self.counted += 1
        return self.subscribers


def test_samples_reach_every_subscriber_in_publish_order_and_never_inside_publish():
    bus, log = IntraProcessBus(), []
    depth = {"in_callback": False}

    def subscriber(name):
        def callback(data):
            assert not depth["in_callback"]     # no delivery re-enters a running callback
            depth["in_callback"] = True
            log.append((name, data))
            if name == "a" and data == b"1":
                bus.publish("/t2", b"reply")     # queued, delivered after this callback returns
                assert log[-1] == ("a", b"1")
            depth["in_callback"] = False
        return callback
    bus.subscribe("/t", "a", subscriber("a"))
    bus.subscribe("/t", "b", subscriber("b"))
    bus.subscribe("/t2", "c", subscriber("c"))
    bus.publish("/t", b"1")
    bus.publish("/t", b"2")
    assert log == [] and bus.pending == 4       # nothing runs inside publish
    assert bus.deliver() == 5
    assert log == [("a", b"1"), ("b", b"1"), ("a", b"2"), ("b", b"2"), ("c", b"reply")]
    assert bus.pending == 0


def test_dds_copies_leave_after_the_in_process_chain_in_publish_order():
    bus, log = IntraProcessBus(), []
    dds = {name: FakePublisher(log, name) for name in ("state", "command")}
    bus.subscribe("/state", "controller", lambda d: bus.publish("/command", b"u" + d, dds["command"]))
    bus.subscribe("/command", "plant", lambda d: log.append(("plant", d)))
    bus.publish("/state", b"0", dds["state"])
    bus.deliver()
    assert log == [("plant", b"u0"), ("dds", "state", b"0"), ("dds", "command", b"u0")]


def test_dds_copies_go_only_to_topics_with_dds_subscribers_as_last_counted():
    """No DDS subscriber: no DDS write (the count read at most every dds_match_check_period_ns); a
    subscriber that comes gets the samples from the next read on, one that leaves none after it."""
    bus, log = IntraProcessBus(dds_match_check_period_ns=50_000_000), []
    pub = FakePublisher(log, "state", subscribers=0)
    for k in range(3):
        bus.publish("/state", b"%d" % k, pub)
        bus.deliver()
    assert log == [] and pub.counted == 1                 # read once, not per sample
    pub.subscribers = 1
    bus.publish("/state", b"3", pub)
    bus.deliver()
    assert log == []                                      # the last read said none
    time.sleep(0.06)
    for k in (4, 5):
        bus.publish("/state", b"%d" % k, pub)
        bus.deliver()
    assert log == [("dds", "state", b"4"), ("dds", "state", b"5")] and pub.counted == 2
    pub.subscribers = 0
    time.sleep(0.06)
    bus.publish("/state", b"6", pub)
    bus.deliver()
    assert log[-1] == ("dds", "state", b"5")


def test_a_chain_that_never_ends_gives_the_executor_a_turn():
    bus = IntraProcessBus(deliveries_per_turn=10)
    count = [0]

    def echo(data):
        count[0] += 1
        bus.publish("/loop", data)
    bus.subscribe("/loop", "echo", echo)
    bus.publish("/loop", b"x")
    assert bus.deliver() == 10 and count[0] == 10 and bus.pending == 1


def test_subscriber_counts_and_unsubscribe():
    bus = IntraProcessBus()
    sub = bus.subscribe("/t", "recorder", lambda d: None)
    bus.subscribe("/t", "plant", lambda d: None)
    assert bus.subscriber_count("/t") == 2 and bus.subscriber_names("/t") == ["recorder", "plant"]
    sub.destroy()
    assert bus.subscriber_names("/t") == ["plant"] and bus.subscriber_count("/other") == 0
    assert bus.carries(layout.JOINT_STATES) and bus.carries(layout.COMMAND)
    assert not bus.carries(layout.GOAL) and not bus.carries(layout.DIAGNOSTICS)   # not per-period


@pytest.fixture
def bus_graph():
    from rosgraph import Graph
    g = Graph()
    bus = intra_process.attach(g.context)
    yield g, bus
    intra_process.detach(g.context)
    g.close()


def test_in_process_nodes_take_the_bus_and_dds_still_carries_every_sample(bus_graph):
    """A controller in the bus's context gets its samples over the bus (no DDS subscription of its own),
    answers them, and an observer in another context still receives every sample and answer on DDS."""
    import rclpy
    from rclpy.context import Context
    from fivebar_msgs_py.node_tools import InputGuard, Output, make_executor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    g, bus = bus_graph
    plant, controller = g.node("plant"), g.node("controller")
    pub_state = Output(plant, JointState, layout.JOINT_STATES, qos.STREAM)
    pub_command = Output(controller, Float64MultiArray, layout.COMMAND, qos.STREAM)
    got = {"controller": [], "plant": []}

    def on_state(data):
        stamp, position, velocity, _ = wire.decode_joint_state(data)
        got["controller"].append(stamp)
        pub_command.publish(wire.encode_command((0.1, -0.1), layout.array_stamp(stamp)))
    InputGuard(controller).subscribe(JointState, layout.JOINT_STATES, on_state, qos.STREAM)
    InputGuard(plant).subscribe(Float64MultiArray, layout.COMMAND,
                                lambda d: got["plant"].append(wire.decode_array(d)[2]), qos.STREAM)
    assert controller.count_subscribers(layout.JOINT_STATES) == 0      # not on DDS: over the bus
    assert pub_state.get_subscription_count() == 1                   # the bus's subscriber counts

    outside = Context()
    rclpy.init(context=outside, args=[])
    try:
        observer = rclpy.create_node("observer", context=outside)
        seen = {layout.JOINT_STATES: 0, layout.COMMAND: 0}
        for topic, cls in ((layout.JOINT_STATES, JointState), (layout.COMMAND, Float64MultiArray)):
            observer.create_subscription(cls, topic, lambda d, t=topic: seen.__setitem__(t, seen[t] + 1),
                                         qos.STREAM, raw=True)
        ex = make_executor("events", outside)
        ex.add_node(observer)
        t_end = time.monotonic() + 10
        while pub_state.publisher.get_subscription_count() < 1 or pub_command.publisher.get_subscription_count() < 1:
            assert time.monotonic() < t_end, "observer never matched"
            g.spin_for(0.01)
        n = 50
        for k in range(n):
            pub_state.publish(wire.encode_joint_state(k * 1_000_000, (0.1,) * 5, (0.0,) * 5, (0.0,) * 5))
            assert got["controller"] == list(range(0, k * 1_000_000, 1_000_000))     # not delivered in publish
            g.spin_until(lambda: len(got["plant"]) == k + 1, 5.0)
        assert got["plant"] == [float(k * 1_000_000) for k in range(n)]
        t_end = time.monotonic() + 10
        while min(seen.values()) < n and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)
        assert seen == {layout.JOINT_STATES: n, layout.COMMAND: n}
        observer.destroy_node()
    finally:
        rclpy.try_shutdown(context=outside)


def test_a_recorder_in_the_bus_context_records_every_bus_sample_and_reports_bus_publishers(bus_graph, tmp_path):
    """A one-process lock-step cell's recorder: bus topics come from the bus (no DDS subscription of
    its own, so nothing twice), every sample in publish order however fast they come; its start-up report
    counts the bus's publishers, and the plant sees it subscribed (node_tools.subscriber_names)."""
    from mcap_ros2.reader import read_ros2_messages
    from sensor_msgs.msg import JointState
    from fivebar_control.nodes.recorder import Recorder
    from fivebar_msgs_py.node_tools import Output, subscriber_names

    g, bus = bus_graph
    path = tmp_path / "bus.mcap"
    recorder = g.add(Recorder, path=str(path), topics=[layout.JOINT_STATES, layout.DIAGNOSTICS])
    plant = g.node("plant")
    assert recorder.matched_publishers()[layout.JOINT_STATES] == 0
    pub = Output(plant, JointState, layout.JOINT_STATES, qos.STREAM)
    assert recorder.matched_publishers()[layout.JOINT_STATES] == 1          # the bus's publisher
    assert "recorder" in subscriber_names(plant, layout.JOINT_STATES)
    assert pub.publisher.get_subscription_count() == 0                    # not over DDS
    n = 3000                                # all at once: more than any DDS history the cell keeps
    for k in range(n):
        pub.publish(wire.encode_joint_state(k * 1_000_000, (0.1,) * 5, (0.0,) * 5, (0.0,) * 5))
    g.spin_until(lambda: recorder.message_counts[layout.JOINT_STATES] == n, 10.0)
    recorder.close()
    got = [m.ros_msg.header.stamp for m in read_ros2_messages(str(path), topics=["/" + layout.JOINT_STATES])]
    assert [s.sec * 1_000_000_000 + s.nanosec for s in got] == [k * 1_000_000 for k in range(n)]


def test_the_spin_loop_wakes_a_clocked_node_at_its_times_and_runs_the_executor_between(bus_graph):
    """spin_until wakes a node with next_wakeup_ns/wake (the real-time plant) never before its time, in
    order, once per due time, delivers what the wake published on the bus before it waits again, and the
    executor's own callbacks (a timer) still run; a node with no next wake-up is not woken."""
    from fivebar_msgs_py.node_tools import clocked_nodes, spin_until

    g, bus = bus_graph
    period_ns = 2_000_000
    woken, delivered = [], []

    class Clocked:
        """A node with a clock of its own: 30 wakes on a 2 ms grid, each publishing on the bus."""
        def __init__(self):
            self.node = g.node("clocked")
            self.origin = time.monotonic_ns()
            self.node.next_wakeup_ns = self.next_wakeup_ns
            self.node.wake = self.wake

        def next_wakeup_ns(self):
            return self.origin + (len(woken) + 1) * period_ns if len(woken) < 30 else None

        def wake(self, now_ns):
            woken.append((self.next_wakeup_ns(), now_ns))
            bus.publish("/tick", str(len(woken)).encode())

    clocked = Clocked()
    bus.subscribe("/tick", "listener", lambda data: delivered.append((int(data), len(woken))))
    idle = g.node("idle")
    idle.next_wakeup_ns = lambda: None
    idle.wake = lambda now_ns: pytest.fail("woken without a wake-up time")
    timer_calls = []
    g.node("timers").create_timer(0.005, lambda: timer_calls.append(1))
    assert {n.get_name() for n in clocked_nodes(g.executor)} == {"clocked", "idle"}
    t_end = time.monotonic() + 10.0
    spin_until(g.executor, g.context, lambda: (len(woken) == 30 and len(timer_calls) >= 3)
               or time.monotonic() > t_end, timeout_s=0.05)
    assert len(woken) == 30
    assert all(now >= due for due, now in woken)                        # never early
    assert [due for due, _ in woken] == [clocked.origin + k * period_ns for k in range(1, 31)]
    assert delivered == [(k, k) for k in range(1, 31)]                 # each before the next wake
    assert len(timer_calls) >= 3
