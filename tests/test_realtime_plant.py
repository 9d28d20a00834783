"""The plant node's protocol on a live graph: who may drive it, dead controllers in lock-step, the
recorder handshake, refused settings (issues 8 and 9)."""
from __future__ import annotations

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fivebar_control.nodes.recorder import Recorder
from fivebar_msgs_py import layout, qos
from fivebar_msgs_py.convert import command_msg, joint_state_arrays
from fivebar_msgs_py.node_tools import ParameterRefused
from fivebar_sim.plant_node import PlantNode

from rosgraph import graph


class Answerer:
    """A node that answers every joint_states sample with a stamped command (a stand-in controller)."""

    def __init__(self, g, name: str, torque=(0.05, -0.05), stamped: bool = True):
        self.node = g.node(name)
        self.efforts, self.levels, self.messages = [], [], []
        pub = self.node.create_publisher(Float64MultiArray, layout.COMMAND, qos.STREAM)

        def on_state(msg: JointState) -> None:
            stamp, _, _, effort = joint_state_arrays(msg)
            self.efforts.append(tuple(effort[:2]))
            pub.publish(command_msg(torque, stamp) if stamped else Float64MultiArray(data=list(torque)))
        self.node.create_subscription(JointState, layout.JOINT_STATES, on_state, qos.STREAM)

        def on_diag(msg: DiagnosticArray) -> None:
            for s in msg.status:
                if s.name == "fivebar plant":
                    self.levels.append(s.level)
                    self.messages.append(s.message)
        self.node.create_subscription(DiagnosticArray, layout.DIAGNOSTICS, on_diag, qos.STREAM)


class OtherProcess:
    """Where Answerer makes its node: another context, as if another process (no intra-process bus)."""

    def __init__(self, context):
        self.context = context

    def node(self, name: str):
        import rclpy
        return rclpy.create_node(name, context=self.context)


def realtime_plant(g, **extra):
    return g.add(PlantNode, mode="realtime", start_delay_s=0.0, min_state_subscribers=1, lockstep_wait_s=0.05,
                 **extra)


def test_stamped_answers_of_the_command_source_drive_the_plant():
    with graph() as g:
        plant = realtime_plant(g, command_source="controller")
        ctl = Answerer(g, "controller")
        assert g.spin_until(lambda: plant.scheduler.stats.n_latencies > 100, 10.0), plant.statistics()
        assert (0.05, -0.05) in ctl.efforts
        assert plant.scheduler.refused["foreign_publisher"] == 0


def test_unstamped_commands_are_refused_and_never_applied():
    with graph() as g:
        plant = realtime_plant(g, command_source="controller")
        ctl = Answerer(g, "controller", stamped=False)
        assert g.spin_until(lambda: plant.scheduler.refused["unstamped"] > 20, 10.0), plant.statistics()
        assert all(e == (0.0, 0.0) for e in ctl.efforts)
        assert plant.plant.step_count > 0             # the clock started without an answer and runs on


def test_a_second_publisher_on_command_is_a_fault_and_its_commands_are_not_applied():
    with graph() as g:
        plant = realtime_plant(g, command_source="supervisor")
        intruder = Answerer(g, "intruder", torque=(1.5, 1.5))        # answers every sample, stamped
        assert g.spin_until(lambda: plant.scheduler.refused["foreign_publisher"] > 20, 10.0), plant.statistics()
        assert plant.foreign_publishers == ["intruder"]
        assert all(e == (0.0, 0.0) for e in intruder.efforts)
        assert g.spin_until(lambda: DiagnosticStatus.ERROR in intruder.levels, 3.0)
        assert any("intruder" in m for m in intruder.messages)


def test_an_intruder_that_joins_mid_run_is_a_fault_while_the_graph_is_not_asked_on_every_command():
    """The plant asks the graph who publishes on `command` when DDS's matched count differs from its last
    check, not on every command (21 us each): with one source the graph's count is asked a few times in
    hundreds of commands; a publisher matched mid-run is still found and its commands are not applied."""
    with graph() as g:
        plant = realtime_plant(g, command_source="supervisor")
        asked = []
        count = plant.count_publishers
        plant.count_publishers = lambda topic: asked.append(topic) or count(topic)
        Answerer(g, "supervisor")
        assert g.spin_until(lambda: plant.scheduler.stats.n_latencies > 300, 10.0), plant.statistics()
        commands = plant.scheduler.stats.n_latencies
        on_commands = asked.count(layout.COMMAND)
        assert on_commands < commands / 10, f"the graph was asked {on_commands} times in {commands} commands"
        assert plant.scheduler.refused["foreign_publisher"] == 0
        intruder = Answerer(g, "intruder", torque=(1.5, 1.5))
        assert g.spin_until(lambda: plant.foreign_publishers == ["intruder"], 5.0), plant.statistics()
        assert g.spin_until(lambda: plant.scheduler.refused["foreign_publisher"] > 20, 5.0), plant.statistics()
        assert (1.5, 1.5) not in intruder.efforts


def test_lockstep_dead_controller_is_reported_at_once_and_counted_by_the_watchdog():
    with graph() as g:
        plant = g.add(PlantNode, mode="lockstep", start_delay_s=0.0, min_state_subscribers=1,
                      lockstep_wait_s=0.02, watchdog_periods=1000)
        listener = g.node("listener")                  # it listens, but nobody answers: a dead controller
        levels = []
        listener.create_subscription(JointState, layout.JOINT_STATES, lambda m: None, qos.STREAM)
        listener.create_subscription(DiagnosticArray, layout.DIAGNOSTICS,
                                     lambda m: levels.extend(s.level for s in m.status if s.name == "fivebar plant"),
                                     qos.STREAM)
        assert g.spin_until(lambda: plant.plant.step_count >= 5, 10.0)
        s = plant.statistics()
        assert s["missed_deadlines"] == s["watchdog_missed_periods"] >= 5
        assert not s["watchdog_fault"]                 # far from its 1000 periods, and yet:
        assert g.spin_until(lambda: DiagnosticStatus.WARN in levels, 2.0)   # reported now, not after 1000 waits


def test_the_first_sample_waits_for_the_recorder(tmp_path):
    with graph() as g:
        plant = g.add(PlantNode, mode="lockstep", start_delay_s=0.0, recorder_node="recorder",
                      recorded_topics=[layout.JOINT_STATES, layout.IMU, layout.CLOCK, layout.DIAGNOSTICS])
        g.spin_for(0.5)
        assert not plant.started
        g.add(Recorder, path=str(tmp_path / "r.mcap"))
        assert g.spin_until(lambda: plant.started, 10.0)


def test_use_sim_time_on_the_plant_is_refused():
    with graph() as g:
        with pytest.raises(ParameterRefused, match="use_sim_time"):
            g.add(PlantNode, use_sim_time=True)


def test_the_first_sample_waits_until_the_recorder_has_matched_the_other_nodes_topics(tmp_path):
    """The graph lists an endpoint before DDS has matched it: the plant starts only once the recorder
    reports (on diagnostics) a matched publisher on every recorded topic that another node publishes."""
    with graph() as g:
        plant = g.add(PlantNode, mode="lockstep", start_delay_s=0.0, recorder_node="recorder",
                      recorded_topics=[layout.JOINT_STATES, layout.IMU, layout.CLOCK, layout.DIAGNOSTICS,
                                       layout.COMMAND])
        g.add(Recorder, path=str(tmp_path / "r.mcap"))
        g.spin_for(0.5)
        assert not plant.started                     # nobody publishes on command: nothing to match
        g.node("commander").create_publisher(Float64MultiArray, layout.COMMAND, qos.STREAM)
        assert g.spin_until(lambda: plant.started, 10.0)
        assert plant._recorder_matched[layout.COMMAND] >= 1


def test_a_recorder_on_sim_time_still_reports_its_matches_before_the_first_step(tmp_path):
    """A launched lock-step cell puts every node but the plant on /clock (use_sim_time), and /clock starts
    with the plant's first step, which waits for the recorder's report of its matches: that report runs
    on the steady clock (on ROS time the launched cell never started)."""
    with graph() as g:
        plant = g.add(PlantNode, mode="lockstep", start_delay_s=0.0, recorder_node="recorder",
                      recorded_topics=[layout.JOINT_STATES, layout.IMU, layout.CLOCK, layout.DIAGNOSTICS,
                                       layout.COMMAND])
        g.node("commander").create_publisher(Float64MultiArray, layout.COMMAND, qos.STREAM)
        g.add(Recorder, path=str(tmp_path / "r.mcap"), use_sim_time=True)
        assert g.spin_until(lambda: plant.started, 10.0), "the plant never started: no report of its matches"
        assert plant._recorder_matched[layout.COMMAND] >= 1


def test_with_the_intra_process_bus_a_foreign_publisher_on_command_is_still_a_fault():
    """One-process cell (intra-process bus): the plant takes `command` from the bus only, so an outside
    publisher's commands never arrive, and the graph check still finds it and refuses every command."""
    import rclpy
    from rclpy.context import Context
    from fivebar_msgs_py import intra_process, wire
    from fivebar_msgs_py.node_tools import InputGuard, Output, make_executor
    from rosgraph import Graph

    g = Graph()
    intra_process.attach(g.context)
    outside = Context()
    rclpy.init(context=outside, args=[])
    try:
        plant = realtime_plant(g, command_source="supervisor")
        supervisor = g.node("supervisor")
        pub = Output(supervisor, Float64MultiArray, layout.COMMAND, qos.STREAM)
        InputGuard(supervisor).subscribe(JointState, layout.JOINT_STATES, lambda d: pub.publish(
            wire.encode_command((0.05, -0.05), layout.array_stamp(wire.decode_joint_state(d)[0]))), qos.STREAM)
        assert g.spin_until(lambda: plant.scheduler.stats.n_latencies > 50, 10.0), plant.statistics()
        assert plant.foreign_publishers == []
        intruder = Answerer(OtherProcess(outside), "intruder", torque=(1.5, 1.5))     # DDS only
        ex = make_executor("events", outside)
        ex.add_node(intruder.node)
        refused_before = plant.scheduler.refused["foreign_publisher"]

        def both_spun():
            ex.spin_once(timeout_sec=0.0)
            return plant.scheduler.refused["foreign_publisher"] > refused_before + 20 and \
                plant.foreign_publishers == ["intruder"]        # its node's name may resolve a little later
        assert g.spin_until(both_spun, 10.0), (plant.foreign_publishers, plant.statistics())
        assert (1.5, 1.5) not in intruder.efforts and all(e[0] != 1.5 for e in intruder.efforts)
        intruder.node.destroy_node()
    finally:
        rclpy.try_shutdown(context=outside)
        intra_process.detach(g.context)
        g.close()
