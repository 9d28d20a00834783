"""The recorder node in-process (private rclpy context): what it writes, its parameters."""
import time

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter

from fivebar_control.bag.definitions import message_definition, type_hash
from fivebar_control.bag.reader import read_bag, read_run
from fivebar_control.headless import run_scenario
from fivebar_control.nodes.recorder import Recorder
from fivebar_control.scenario import scenario_from_mapping
from fivebar_msgs_py import convert, layout, qos
from fivebar_msgs_py.node_tools import ParameterRefused, make_executor, spin_until

SHORT = {"name": "short", "waypoints": [[0.0, 0.15], [0.0, 0.035], [0.0, 0.15]], "segment_duration_s": 0.4,
         "controller": "multi", "hold_s": 0.05}


def _spin(ex, c, done, timeout):
    end = time.monotonic() + timeout
    spin_until(ex, c, lambda: done() or time.monotonic() > end, 0.01)
    return done()


@pytest.mark.parametrize("writer", ["thread", "process"])
def test_recorder_writes_what_the_cell_publishes(ctx, tmp_path, writer):
    from geometry_msgs.msg import PoseArray
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Float64MultiArray
    sc = scenario_from_mapping(SHORT)
    rec = run_scenario(sc)
    n = 150
    path = tmp_path / "rec.mcap"
    meta = {"scenario": yaml.safe_dump(SHORT), "controller": "multi", "mode": "lockstep", "scenario_name": "short"}
    recorder = Recorder(context=ctx, parameter_overrides=[
        Parameter("path", value=str(path)), Parameter("flush_period_s", value=0.2),
        Parameter("metadata_yaml", value=yaml.safe_dump(meta)), Parameter("writer", value=writer)])
    pub = rclpy.create_node("cell", context=ctx)
    pubs = {layout.JOINT_STATES: pub.create_publisher(JointState, layout.JOINT_STATES, qos.STREAM),
            layout.IMU: pub.create_publisher(Imu, layout.IMU, qos.STREAM),
            layout.COMMAND: pub.create_publisher(Float64MultiArray, layout.COMMAND, qos.STREAM),
            layout.DESIRED_MOTION: pub.create_publisher(Float64MultiArray, layout.DESIRED_MOTION, qos.STREAM),
            layout.SUPERVISOR_STATUS: pub.create_publisher(Float64MultiArray, layout.SUPERVISOR_STATUS, qos.STREAM)}
    plan = pub.create_publisher(PoseArray, layout.PLANNED_PATH, qos.LATCHED)
    plan.publish(convert.planned_path_msg(sc.waypoints, 0))   # latched: published before the recorder matched
    ex = make_executor("events", ctx)
    ex.add_node(recorder)
    ex.add_node(pub)
    assert _spin(ex, ctx, lambda: all(p.get_subscription_count() for p in pubs.values()), 5.0)
    _spin(ex, ctx, lambda: False, 0.2)
    traj = sc.trajectory()
    stamps = np.round(rec.time_s * 1e9).astype(np.int64)
    for k in range(n):
        s = int(stamps[k])
        pubs[layout.JOINT_STATES].publish(convert.joint_state_msg(s, rec.joint_position[k], rec.joint_velocity[k],
                                                                 rec.applied_torque[k]))
        pubs[layout.IMU].publish(convert.imu_msg(s, rec.imu_acceleration[k], (0, 0, 0), 0.02, 0.001))
        d = traj.sample(rec.time_s[k])
        pubs[layout.DESIRED_MOTION].publish(convert.desired_msg(d, s))
        pubs[layout.SUPERVISOR_STATUS].publish(convert.supervisor_msg(0.5, float(rec.sigma[k]), s))
        pubs[layout.COMMAND].publish(convert.command_msg(rec.command[k], s))
        ex.spin_once(timeout_sec=0)
    total = 5 * n + 1
    assert _spin(ex, ctx, lambda: sum(recorder.message_counts.values()) >= total, 10.0), recorder.message_counts
    assert recorder.message_counts[layout.JOINT_STATES] == n and recorder.message_counts[layout.PLANNED_PATH] == 1
    # the file is readable (flushed) before close, then closed with a summary
    assert _spin(ex, ctx, lambda: read_bag(path).topics.get("/command") is not None
                 and read_bag(path).topics["/command"].count == n, 3.0)
    recorder.close()
    ex.remove_node(recorder)
    recorder.destroy_node()
    pub.destroy_node()

    got, info = read_run(path)
    assert info.complete and len(got) == n and all(v == 0 for v in info.missing.values())
    np.testing.assert_array_equal(got.joint_position, rec.joint_position[:n])
    np.testing.assert_array_equal(got.command, rec.command[:n])
    np.testing.assert_array_equal(got.sigma, rec.sigma[:n])
    np.testing.assert_array_equal(got.desired_position, rec.desired_position[:n])
    assert info.scenario_name == "short" and info.scenario["segment_duration_s"] == 0.4
    assert info.planned_waypoints == [tuple(map(float, p)) for p in sc.waypoints]
    bag = read_bag(path)
    js, cmd = bag.topics["/joint_states"], bag.topics["/command"]
    np.testing.assert_array_equal(js.publish_time, stamps[:n])     # publish time = source stamp
    np.testing.assert_array_equal(cmd.publish_time, stamps[:n])    # = state_stamp_ns of the array
    # a lock-step run (metadata mode: lockstep): the log times are the sim stamps, and the bag says so
    np.testing.assert_array_equal(js.log_time, stamps[:n])
    assert bag.metadata["fivebar_writer"]["log_time"] == "sim"
    rosbag2 = yaml.safe_load(bag.metadata["rosbag2"]["serialized_metadata"])
    # the recorder's own reports of its matched publishers (diagnostics, 10 Hz) are recorded too
    own_reports = bag.topics["/diagnostics"].count if "/diagnostics" in bag.topics else 0
    assert rosbag2["custom_data"] == {"fivebar_log_time": "sim"} and rosbag2["ros_distro"]
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in rosbag2["topics_with_message_count"]} == \
        {t: d.count for t, d in bag.topics.items()}
    assert rosbag2["starting_time"]["nanoseconds_since_epoch"] == 0 and rosbag2["message_count"] == 5 * n + 1 + own_reports
    assert js.type_hash == type_hash("sensor_msgs/msg/JointState")          # from the graph
    offered = yaml.safe_load(bag.topics["/planned_path"].qos)
    assert offered[0]["durability"] == "transient_local" and offered[0]["reliability"] == "reliable"
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    schema = next(x for x in s.schemas.values() if x.name == "sensor_msgs/msg/JointState")
    assert schema.data.decode() == message_definition("sensor_msgs/msg/JointState")


def test_recorder_parameters(ctx, tmp_path):
    path = tmp_path / "a.mcap"
    r = Recorder(context=ctx, parameter_overrides=[Parameter("path", value=str(path)),
                                                   Parameter("topics", value=["joint_states", "command"])])
    try:
        assert set(r.message_counts) == {layout.JOINT_STATES, layout.COMMAND}
        assert not r.set_parameters([Parameter("path", value=str(tmp_path / "b.mcap"))])[0].successful
        assert not r.set_parameters([Parameter("flush_period_s", value=0.0)])[0].successful
        assert r.set_parameters([Parameter("flush_period_s", value=0.5)])[0].successful
        assert r._sink.writer.flush_period_s == 0.5
    finally:
        r.destroy_node()
    assert read_bag(path).report.complete
    with pytest.raises(ParameterRefused, match="exists"):
        Recorder(context=ctx, parameter_overrides=[Parameter("path", value=str(path))])
    # out of the descriptor's range: rclpy refuses it at declaration
    with pytest.raises((ParameterRefused, InvalidParameterValueException), match="flush_period_s"):
        Recorder(context=ctx, parameter_overrides=[Parameter("path", value=str(tmp_path / "c.mcap")),
                                                   Parameter("flush_period_s", value=100.0)])
    with pytest.raises(ParameterRefused, match="unknown topic"):
        Recorder(context=ctx, parameter_overrides=[Parameter("path", value=str(tmp_path / "d.mcap")),
                                                   Parameter("topics", value=["joint_states", "rosout"])])
    with pytest.raises(ParameterRefused, match="mapping"):
        Recorder(context=ctx, parameter_overrides=[Parameter("path", value=str(tmp_path / "e.mcap")),
                                                   Parameter("metadata_yaml", value="- a list")])


RECORDER_MAIN = "import sys; from fivebar_control.nodes.recorder import main; sys.exit(main(sys.argv[1:]))"


def recorder_process(ctx, path, *parameters):
    """The recorder's main() in its own process recording joint_states to ``path`` (flush 0.2 s, extra
    ``name:=value`` parameters), and a joint_states publisher and executor in ``ctx``, spun until the
    recorder has matched it and 0.3 s more: (process, publisher node, publisher, executor)."""
    import subprocess
    import sys
    from sensor_msgs.msg import JointState
    args = ["-p", f"path:={path}", "-p", "flush_period_s:=0.2", "-p", "topics:=[joint_states]"]
    for p in parameters:
        args += ["-p", p]
    proc = subprocess.Popen([sys.executable, "-c", RECORDER_MAIN, "--ros-args", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    node = rclpy.create_node("js_source", context=ctx)
    pub = node.create_publisher(JointState, layout.JOINT_STATES, qos.STREAM)
    ex = make_executor("events", ctx)
    ex.add_node(node)
    if not _spin(ex, ctx, lambda: pub.get_subscription_count() > 0, 15.0):
        proc.kill()
        node.destroy_node()
        raise AssertionError("recorder did not start")
    _spin(ex, ctx, lambda: False, 0.3)
    return proc, node, pub, ex


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGKILL"])
def test_recorder_process_stopped_or_killed(ctx, tmp_path, sig):
    """The recorder's main() in its own process: SIGINT and SIGTERM close the file with every message
    received (exit 0); SIGKILL loses at most ~a flush."""
    import os
    import signal
    path = tmp_path / "proc.mcap"
    proc, node, pub, ex = recorder_process(ctx, path)
    try:
        k, t_end = 0, time.monotonic() + 1.0
        while time.monotonic() < t_end:
            pub.publish(convert.joint_state_msg(k, [0.0] * 5, [0.0] * 5, (0.0, 0.0)))
            k += 1
            ex.spin_once(timeout_sec=0.002)
        _spin(ex, ctx, lambda: False, 0.1)
        stop_ns = time.time_ns()
        proc.send_signal(getattr(signal, sig))
        assert proc.wait(timeout=10) == (-signal.SIGKILL if sig == "SIGKILL" else 0), proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
        node.destroy_node()
    bag = read_bag(path)
    js = bag.topics["/joint_states"]
    np.testing.assert_array_equal(js.fields["stamp_ns"], np.arange(js.count))    # a gap-free prefix
    if sig != "SIGKILL":
        assert bag.report.complete and not bag.report.damaged and js.count == k
    else:
        assert bag.report.truncated and js.count > 0
        assert (stop_ns - js.log_time[-1]) * 1e-9 < 0.2 + 0.5   # flush period + scheduling slack


def test_a_killed_recorder_s_writer_process_finishes_the_bag(ctx, tmp_path):
    """writer: process, the recorder's process SIGKILLed: its writer process sees its input end and
    finishes the bag (summary and index) with every message it was handed: a gap-free prefix."""
    import signal
    path = tmp_path / "killed.mcap"
    proc, node, pub, ex = recorder_process(ctx, path, "writer:=process")
    try:
        for k in range(500):
            pub.publish(convert.joint_state_msg(k, [0.0] * 5, [0.0] * 5, (0.0, 0.0)))
            ex.spin_once(timeout_sec=0.002)
        _spin(ex, ctx, lambda: False, 0.3)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
    t_end = time.monotonic() + 20.0
    while time.monotonic() < t_end and not read_bag(path).report.complete:
        time.sleep(0.1)
    bag = read_bag(path)
    js = bag.topics["/joint_states"]
    assert bag.report.complete and not bag.report.damaged
    assert js.count > 0
    np.testing.assert_array_equal(js.fields["stamp_ns"], np.arange(js.count))


@pytest.mark.parametrize("priority", [0, 3])
def test_the_writer_process_runs_at_the_recorder_s_priority_and_its_death_is_the_recorder_s_failure(
        ctx, tmp_path, priority):
    """writer: process inside a SCHED_FIFO process (a one-process real-time cell): the writer process takes
    the recorder's realtime_priority (0: normal scheduling), not the policy it inherits; SIGKILLed, the
    recorder's failure() says so at once (the cell ends the run on it) and closing does not raise."""
    import os
    import signal
    from fivebar_msgs_py.realtime import SchedulingRequest, scheduled
    with scheduled(SchedulingRequest(5)) as grant:
        if grant.policy != "SCHED_FIFO":
            pytest.skip(f"SCHED_FIFO refused here: {grant.refusals}")
        r = Recorder(context=ctx, parameter_overrides=[
            Parameter("path", value=str(tmp_path / "w.mcap")), Parameter("writer", value="process"),
            Parameter("realtime_priority", value=priority)])
    try:
        pid = r._sink.pid
        assert os.sched_getscheduler(pid) == (os.SCHED_FIFO if priority else os.SCHED_OTHER)
        assert os.sched_getparam(pid).sched_priority == priority
        assert r.failure() is None
        os.kill(pid, signal.SIGKILL)
        t_end = time.monotonic() + 5.0
        while r.failure() is None and time.monotonic() < t_end:
            time.sleep(0.01)
        assert "exited with code -9" in (r.failure() or "")
    finally:
        r.destroy_node()


def test_the_recorder_reports_its_matches_often_until_the_plant_has_started_then_once_a_second(ctx, tmp_path):
    """The plant's start waits for the recorder's match report (10 Hz); once a joint_states sample is
    recorded the report only informs, once a second (each costs the executor's thread graph queries)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from fivebar_control.nodes import recorder as rec
    r = Recorder(context=ctx, parameter_overrides=[Parameter("path", value=str(tmp_path / "m.mcap")),
                                                   Parameter("topics", value=["joint_states"])])
    node = rclpy.create_node("match_watcher", context=ctx)
    reports = []
    node.create_subscription(DiagnosticArray, layout.DIAGNOSTICS, lambda m: reports.extend(
        time.monotonic() for s in m.status if s.name == rec.MATCH_STATUS), qos.STREAM)
    pub = node.create_publisher(JointState, layout.JOINT_STATES, qos.STREAM)
    ex = make_executor("events", ctx)
    ex.add_node(r)
    ex.add_node(node)
    try:
        assert _spin(ex, ctx, lambda: len(reports) >= 4, 10.0), "no match reports before the start"
        t_before = reports[-1] - reports[-4]
        pub.publish(convert.joint_state_msg(0, [0.0] * 5, [0.0] * 5, (0.0, 0.0)))
        assert _spin(ex, ctx, lambda: r.message_counts[layout.JOINT_STATES] == 1, 5.0)
        _spin(ex, ctx, lambda: False, 2 * rec.MATCH_REPORT_PERIOD_S)       # the switch is at the next report
        n0 = len(reports)
        _spin(ex, ctx, lambda: len(reports) >= n0 + 2, 10.0)
        assert len(reports) >= n0 + 2, "the reports stopped"
        t_after = reports[-1] - reports[-2]
    finally:
        r.destroy_node()
        node.destroy_node()
    assert t_before / 3 < 0.5 * rec.MATCH_REPORT_RUNNING_PERIOD_S < t_after, (t_before, t_after)
