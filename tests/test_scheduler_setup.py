"""Real-time scheduling set-up (fivebar_msgs_py.realtime): request from the command line, what is
granted, the fallback with one warning when the OS refuses. Each case runs in a child process so that
this test process never leaves the normal scheduler."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from fivebar_msgs_py.realtime import (MAX_PRIORITY, SchedulingError, SchedulingRequest, parse_cpus,
                                      request_from_ros_args)


def in_child(code: str) -> dict:
    """Run ``code`` (which prints one JSON line last) in a fresh interpreter; return that JSON."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return {**json.loads(out.stdout.strip().splitlines()[-1]), "stderr": out.stderr}


def can_use_fifo() -> bool:
    try:
        return in_child("""
            import json, os
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            print(json.dumps({"ok": True}))""")["ok"]
    except AssertionError:
        return False


def test_request_is_read_from_params_file_and_inline_arguments(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text("/**:\n  ros__parameters:\n    realtime_cpus: '0-1'\n"
                      "plant:\n  ros__parameters:\n    realtime_priority: 30\n    realtime_lock_memory: true\n"
                      "supervisor:\n  ros__parameters:\n    realtime_priority: 20\n")
    base = ["prog", "--ros-args", "--params-file", str(params)]
    assert request_from_ros_args(base, "plant") == SchedulingRequest(30, True, (0, 1))
    assert request_from_ros_args(base + ["-r", "__node:=supervisor"], "plant") == SchedulingRequest(20, False, (0, 1))
    assert request_from_ros_args(base + ["-p", "realtime_priority:=5"], "plant").priority == 5
    assert request_from_ros_args(["prog"], "plant") == SchedulingRequest()          # nothing asked: normal


@pytest.mark.parametrize("bad", [-1, MAX_PRIORITY + 1, 2.5, True, "10"])
def test_bad_priorities_are_refused_naming_the_parameter(bad):
    with pytest.raises(SchedulingError, match="realtime_priority"):
        SchedulingRequest(bad)


def test_cpu_sets():
    assert parse_cpus("") == () and parse_cpus("1") == (1,) and parse_cpus("0-2,1") == (0, 1, 2)
    with pytest.raises(SchedulingError, match="realtime_cpus"):
        parse_cpus("one")


def test_refused_fifo_falls_back_with_one_warning_and_reports_what_was_granted():
    """The OS refusing SCHED_FIFO (simulated: sched_setscheduler raises EPERM) -> the node runs on
    under SCHED_OTHER, one warning, the grant says so."""
    out = in_child("""
        import errno, json, os
        from fivebar_msgs_py import realtime
        def refuse(*a):
            raise PermissionError(errno.EPERM, "Operation not permitted")
        os.sched_setscheduler = refuse
        warnings = []
        g = realtime.apply_scheduling(realtime.SchedulingRequest(30), "plant", warn=warnings.append)
        print(json.dumps({"policy": g.policy, "priority": g.priority, "requested": g.requested.priority,
                          "refusals": list(g.refusals), "warnings": warnings}))""")
    assert out["policy"] == "SCHED_OTHER" and out["priority"] == 0 and out["requested"] == 30
    assert len(out["warnings"]) == 1 and "SCHED_FIFO" in out["warnings"][0] and "plant" in out["warnings"][0]
    assert len(out["refusals"]) == 1


def test_refused_by_rlimit_without_privilege():
    """A real refusal: a child that drops to an unprivileged user with RLIMIT_RTPRIO 0."""
    if os.geteuid() != 0:
        pytest.skip("needs root to drop privileges in the child")
    out = in_child("""
        import json, os, resource
        from fivebar_msgs_py import realtime
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        os.setgid(65534); os.setuid(65534)
        warnings = []
        g = realtime.apply_scheduling(realtime.SchedulingRequest(10, lock_memory=False), "ctc", warn=warnings.append)
        print(json.dumps({"policy": g.policy, "warnings": warnings}))""")
    assert out["policy"] == "SCHED_OTHER" and len(out["warnings"]) == 1


def test_granted_fifo_is_inherited_by_threads_started_afterwards():
    if not can_use_fifo():
        pytest.skip("SCHED_FIFO not permitted here")
    out = in_child("""
        import json, os, threading
        from fivebar_msgs_py import realtime
        with realtime.scheduled(realtime.SchedulingRequest(5), "test") as g:
            seen = {}
            t = threading.Thread(target=lambda: seen.update(policy=os.sched_getscheduler(0),
                                                            priority=os.sched_getparam(0).sched_priority))
            t.start(); t.join()
        after = os.sched_getscheduler(0)
        print(json.dumps({"granted": [g.policy, g.priority], "thread": [seen["policy"], seen["priority"]],
                          "after": after, "fifo": os.SCHED_FIFO, "other": os.SCHED_OTHER}))""")
    assert out["granted"] == ["SCHED_FIFO", 5]
    assert out["thread"] == [out["fifo"], 5]                     # DDS threads would inherit it the same way
    assert out["after"] == out["other"]                          # restored after the block


def test_cell_gone_only_when_the_cell_that_started_the_node_is_no_longer_its_parent(monkeypatch):
    from fivebar_msgs_py.realtime import CELL_PID_VARIABLE, cell_gone
    monkeypatch.delenv(CELL_PID_VARIABLE, raising=False)
    assert not cell_gone()                          # not started by a cell (ros2 run, launch, compose)
    monkeypatch.setenv(CELL_PID_VARIABLE, str(os.getppid()))
    assert not cell_gone()                          # its cell is its parent
    monkeypatch.setenv(CELL_PID_VARIABLE, str(os.getppid() + 1))
    assert cell_gone()                              # re-parented: the cell died


def test_dds_threads_inherit_fifo_except_the_busy_waiting_flow_controller_sender():
    """The cell's profile (fivebar_msgs_py/dds/loopback.xml, set for every test) leaves Fast DDS's receive
    and event threads at the node's SCHED_FIFO priority and runs the flow controllers' sender thread
    (dds.asyn.*, which busy-waits) at SCHED_OTHER."""
    if not can_use_fifo():
        pytest.skip("SCHED_FIFO not permitted here")
    out = in_child("""
        import json, os
        from fivebar_msgs_py import realtime
        realtime.apply_scheduling(realtime.SchedulingRequest(5), "test")
        import rclpy
        from std_msgs.msg import Float64MultiArray
        from fivebar_msgs_py import qos
        rclpy.init()
        node = rclpy.create_node("scheduling_probe")
        node.create_publisher(Float64MultiArray, "scheduling_probe", qos.STREAM_PUBLISHER)
        threads = {}
        for tid in os.listdir("/proc/self/task"):
            name = open(f"/proc/self/task/{tid}/comm").read().strip()
            if name.startswith("dds."):
                threads[name] = [os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)).sched_priority]
        node.destroy_node(); rclpy.shutdown()
        print(json.dumps({"threads": threads, "fifo": os.SCHED_FIFO, "other": os.SCHED_OTHER}))""")
    sender = {n: p for n, p in out["threads"].items() if n.startswith("dds.asyn")}
    others = {n: p for n, p in out["threads"].items() if not n.startswith("dds.asyn")}
    assert sender and all(p == [out["other"], 0] for p in sender.values()), out["threads"]
    assert others and all(p == [out["fifo"], 5] for p in others.values()), out["threads"]
    assert "Problem to set" not in out["stderr"]


def test_cpu_split_keeps_the_chain_plant_ctc_supervisor_on_one_half_and_the_vc_beside_it():
    from fivebar_control.cell import RT_CPU_GROUPS, cpu_split
    assert cpu_split([3]) == {}                         # one CPU: nothing to split
    for cpus in ([1, 0], range(3), range(4), [2, 5, 7, 9, 11]):
        split = {name: parse_cpus(text) for name, text in cpu_split(cpus).items()}
        assert set(split) == set(RT_CPU_GROUPS)
        first, second = split["plant"], split["vc_controller"]
        assert split["ctc_controller"] == split["supervisor"] == first          # the chain's serial part
        assert all(split[n] == second for n in ("trajectory_generator", "recorder", "state_estimator"))
        # two disjoint halves of exactly the CPUs given, each as large as the other within one CPU
        assert not set(first) & set(second) and set(first) | set(second) == set(cpus)
        assert abs(len(first) - len(second)) <= 1 and max(first) < min(second)


@pytest.mark.parametrize("mode, processes, priority, split, pinned", [
    ("realtime", True, 40, True, True), ("realtime", True, 40, None, False), ("realtime", True, 0, True, False),
    ("realtime", False, 40, True, False), ("lockstep", True, 40, True, False)])
def test_only_a_realtime_cell_across_processes_pins_its_nodes_when_asked(tmp_path, mode, processes, priority, split,
                                                                          pinned):
    from fivebar_control.cell import cpu_split, node_parameters
    from fivebar_control.scenario import load_scenario
    asked = {} if split is None else {"split_cpus": split}          # None: the default, unpinned
    params = node_parameters(load_scenario("paper"), mode, tmp_path / "b.mcap", processes, priority, None, **asked)
    expected = {n: cpus for n, cpus in cpu_split(os.sched_getaffinity(0)).items() if n in params} if pinned else {}
    assert not pinned or len(os.sched_getaffinity(0)) < 2 or {"plant", "vc_controller", "recorder"} <= set(expected)
    assert {n: p["realtime_cpus"] for n, p in params.items() if "realtime_cpus" in p} == expected
    assert "realtime_cpus" not in params["mechanism_publisher"]         # the drawing stays where the OS puts it
