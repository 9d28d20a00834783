"""Faults while the per-node cell runs: a controller killed or stalled mid-run. The plant goes on, its
watchdog brings the torque to zero within its bound, the dead node is restarted, the trajectory generator
re-plans from the measured pose, the run completes and the catch-up does not saturate."""
from __future__ import annotations

import signal
import threading
import time

import numpy as np
import psutil
import pytest
import yaml
from mcap_ros2.reader import read_ros2_messages

from fivebar_control.bag.reader import read_run
from fivebar_control.cell import run_cell
from fivebar_control.scenario import load_scenario
from fivebar_msgs_py import layout

WATCHDOG_PERIODS = 20     # the plant's default


def scenario(tmp_path, segment_s):
    path = tmp_path / "faults.yaml"
    path.write_text(yaml.safe_dump({"name": "faults", "waypoints": [[0.0, 0.15], [0.0, 0.035], [0.0, 0.15]],
                                    "segment_duration_s": segment_s, "controller": "multi", "hold_s": 0.3}))
    return path


def node_process(name: str, timeout_s: float = 60.0) -> psutil.Process:
    """The child process of this test that runs node ``name`` (started by the cell), or with ``name``
    'recorder writer' the recorder's writer process (fivebar_control.bag.sink)."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        for p in psutil.Process().children(recursive=True):
            try:
                cmdline = p.cmdline()
                if f"__node:={name}" in cmdline or name == "recorder writer" and "fivebar_control.bag.sink" in cmdline:
                    return p
            except psutil.NoSuchProcess:
                pass
        time.sleep(0.1)
    raise AssertionError(f"no process of node {name}")


def wait_for_first_chunk(bag, timeout_s: float = 60.0) -> None:
    """Until the recorder has written its first chunk to ``bag``: the plant is stepping."""
    t_end = time.monotonic() + timeout_s
    while not (bag.exists() and bag.stat().st_size > 20_000) and time.monotonic() < t_end:
        time.sleep(0.05)


def run_with_fault(tmp_path, mode, segment_s, fault):
    """run_cell --processes in a thread; ``fault()`` acts on the node processes once the plant steps."""
    out = {}
    bag = tmp_path / "faults.mcap"

    def target():
        try:
            # one process per node in real time runs at d = 2: four hops across processes already take
            # about one period here (README, real time), and the watchdog clears on on-time answers only
            out["run"] = run_cell(str(scenario(tmp_path, segment_s)), mode, processes=True, bag=bag,
                                  timeout_s=120.0, pipeline_periods=2 if mode == "realtime" else None)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the test thread
            out["error"] = exc
    thread = threading.Thread(target=target)
    thread.start()
    node_process("plant")
    wait_for_first_chunk(bag)
    fault_ns = time.time_ns()           # real time: the plant's stamps are this clock
    fault()
    thread.join(timeout=180.0)
    if "error" in out:
        raise out["error"]
    return out["run"], fault_ns


def stamps(bag, topic) -> np.ndarray:
    """Sorted header stamps [ns] of a topic's messages."""
    out = []
    for m in read_ros2_messages(str(bag), topics=["/" + topic]):
        stamp = m.ros_msg.header.stamp
        out.append(layout.array_stamp(stamp.sec * 1_000_000_000 + stamp.nanosec))
    return np.array(sorted(out))


def sample_index(samples: np.ndarray) -> np.ndarray:
    """The plant's sample index of each stamp: periods on the 1 ms grid from the first sample. Rounded, not
    floored: a wall-clock stamp (~1.8e18 ns) keeps 256 ns through a float64 field (layout.array_stamp), so
    a quarter of the samples sat just below their grid point and floored to the index before (the first
    zero-torque sample then read one period before the fault log's, a failed run of 2026-12-23)."""
    return np.round((samples - samples[0]) / 1_000_000).astype(np.int64)


def fault_log(text: str) -> list[tuple[int, int]]:
    """The plant's ``watchdog_fault_log`` ("zero:answered" sample indices per fault) as pairs."""
    return [tuple(int(v) for v in entry.split(":")) for entry in str(text).split()]


def zero_torque_runs(applied: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) sample index of every stretch of exactly zero applied torque: the watchdog's, or the
    controllers' own on a held pose with the robot at rest (the quantised readings give exactly zero error
    and velocity: measured, the hold after a fault until the re-plan)."""
    zero = np.all(applied == 0.0, axis=1)
    edges = np.flatnonzero(np.diff(np.r_[0, zero.astype(int), 0]))
    return list(zip(edges[::2], edges[1::2] - 1))


# The killed CTC across processes in real time, how it went (issue 9). A CTC restarted after a SIGKILL with the
# dead one's Fast DDS participant ID (Fast DDS's choice) was matched but often received nothing, so the
# supervisor gives every restart a fresh ID, and a restart activates a warm spare that has done its
# imports. The recovery still failed in some runs (15 of 17 passed, later 4 of 5: the restarted CTC never
# answered, a graph silent for seconds, 9 saturated periods while the watchdog held the torque at zero),
# and read from the bags the plant lagged for ~20 s after every kill: Fast DDS's shared-memory path to the
# dead CTC's ports, each write re-creating them until the participant lease ran out
# (bench/dds_dead_reader.py). Since the supervisor sends the dead participant's dispose for it
# (fivebar_msgs_py.dds.dispose), 15 of 15 runs passed whole on 2026-12-24 (the recovery's part then an
# expected failure, run with --runxfail in 10 of them), the plant publishing 900-999 samples a second
# from the kill on in good minutes; so the recovery is asserted like the watchdog's part.


@pytest.mark.parametrize("fault_kind", ["kill-ctc", "stall-supervisor-200ms"])
def test_faults_realtime_watchdog_zeroes_the_torque_and_the_cell_recovers(tmp_path, fault_kind):
    def fault():
        if fault_kind == "kill-ctc":
            node_process("ctc_controller").send_signal(signal.SIGKILL)
        else:
            p = node_process("supervisor")
            p.send_signal(signal.SIGSTOP)
            time.sleep(0.2)
            p.send_signal(signal.SIGCONT)
    # room for a restart (a new process: imports, compiled kernels, discovery: seconds on a loaded machine)
    run, fault_ns = run_with_fault(tmp_path, "realtime", 8.0 if fault_kind == "kill-ctc" else 4.0, fault)
    record, _ = read_run(run.bag_path)
    samples = stamps(run.bag_path, layout.JOINT_STATES)
    runs = [(a, b) for a, b in zero_torque_runs(record.applied_torque) if samples[b] >= fault_ns]
    assert runs, "the watchdog never zeroed the torque after the fault"
    last = runs[0][1]
    # zero torque exactly WATCHDOG_PERIODS + d periods after the sample its last on-time command answered
    # (the plant's fault log, in sample indices: the emulated robot's time, stamps on the 1 ms grid from
    # sample 0), and the bag shows that: the held command on every recorded sample from the one it was
    # applied to until then, zero from the first recorded sample at or after it (a real-time catch-up
    # integrates several periods and publishes only the last sample)
    d = 2
    index = sample_index(samples)
    log = fault_log(run.summary["loop"]["watchdog_fault_log"])      # the latest faults of the run
    checked = 0
    for a, _ in runs:
        entry = next(((z, v) for z, v in log if a > 0 and index[a - 1] < z <= index[a]), None)
        if entry is None:               # a fault older than the log's latest
            continue
        zero, answered = entry
        if not checked:
            print(f"torque zero from sample {zero} (first recorded zero: {index[a]}), {zero - answered} periods "
                  f"after the sample of the last on-time answer; {len(runs)} zero-torque runs after the fault")
        assert zero - answered == WATCHDOG_PERIODS + d
        held = (index >= answered + d) & (index < zero)
        assert np.all(record.applied_torque[held] != 0.0), "the last command was not held until the fault"
        checked += 1
    assert checked, f"no zero-torque run after the fault is in the plant's fault log {log}"
    assert run.summary["supervision"]["restarts"] == ({"ctc_controller": 1} if fault_kind == "kill-ctc" else {})
    # the killed CTC's DDS participant announced gone to its peers (its dispose, sent by the supervisor)
    assert run.summary["supervision"]["dds_participants_disposed"] == (1 if fault_kind == "kill-ctc" else 0)
    assert run.summary["loop"]["watchdog_faults"] >= 1
    # the controllers came back and the catch-up stayed inside the torque limit
    assert last < len(record) - 10 and np.any(record.applied_torque[last + 1:] != 0.0), "no torque after the fault"
    limit = np.array(load_scenario(str(tmp_path / "faults.yaml")).plant_params.torque_limit_Nm)
    print(f"largest catch-up command {np.abs(record.command[last + 1:]).max(axis=0)} N m (limit {limit})")
    assert np.all(np.abs(record.command[last + 1:]) < limit), "the catch-up saturated"
    assert run.summary["saturated_periods"] == 0, f"{run.summary['saturated_periods']} saturated periods"
    assert run.summary["loop"]["watchdog_recoveries"] >= 1, "no watchdog recovery"


def test_faults_lockstep_killed_controller_is_restarted_and_the_run_succeeds(tmp_path):
    run, _ = run_with_fault(tmp_path, "lockstep", 0.6, lambda: node_process("vc_controller").send_signal(signal.SIGKILL))
    assert run.summary["supervision"]["restarts"] == {"vc_controller": 1}
    assert run.summary["supervision"]["dds_participants_disposed"] == 1
    assert run.summary["crossings_done"] == run.summary["crossings_planned"] and run.summary["success"]


def test_faults_lockstep_stalled_controller_is_counted_by_the_watchdog_and_the_run_succeeds(tmp_path):
    """Lock-step across processes, the CTC stopped (SIGSTOP) for 1.5 s: the plant integrates a period
    without its answer once per ``lockstep_wait_s`` (0.5 s), holding the last command, and counts each such
    period as missed in the watchdog (as real time counts misses); the CTC comes back and the run ends
    with every crossing, inside the torque limit."""
    def fault():
        p = node_process("ctc_controller")
        p.send_signal(signal.SIGSTOP)
        time.sleep(1.5)
        p.send_signal(signal.SIGCONT)
    run, _ = run_with_fault(tmp_path, "lockstep", 0.6, fault)
    loop = run.summary["loop"]
    print(f"{loop['watchdog_missed_periods']} periods without an answer, {loop['missed_deadlines']} missed deadlines")
    assert loop["watchdog_missed_periods"] >= 2 and loop["missed_deadlines"] >= 2, loop
    assert run.summary["supervision"]["restarts"] == {}             # stopped, not dead
    assert run.summary["saturated_periods"] == 0
    assert run.summary["crossings_done"] == run.summary["crossings_planned"] and run.summary["success"]


def test_faults_realtime_one_process_stalled_whole_cell_zeroes_the_torque_and_recovers(tmp_path):
    """One process (intra-process bus): the whole cell process stops for 200 ms (a host hiccup, a swap
    storm). On SIGCONT the plant finds 200 elapsed periods: the watchdog holds the last command for its
    bound, then zero torque; the chain answers again, the watchdog clears, the trajectory generator
    re-plans from the measured pose, and the run ends without saturating."""
    import os
    import subprocess

    bag = tmp_path / "stall.mcap"

    def stall_when_stepping():
        wait_for_first_chunk(bag)
        out["fault_ns"] = time.time_ns()
        # another process stops and continues this one (the cell's executor, its bus and every node)
        subprocess.run(["sh", "-c", f"kill -STOP {os.getpid()}; sleep 0.2; kill -CONT {os.getpid()}"], check=True)
    out = {}
    stopper = threading.Thread(target=stall_when_stepping, daemon=True)
    stopper.start()
    run = run_cell(str(scenario(tmp_path, 4.0)), "realtime", bag=bag, timeout_s=120.0)
    stopper.join(timeout=10.0)
    assert "fault_ns" in out, "the stall was never sent"
    loop = run.summary["loop"]
    assert loop["watchdog_faults"] >= 1 and loop["watchdog_recoveries"] >= 1, loop
    record, _ = read_run(run.bag_path)
    samples = stamps(run.bag_path, layout.JOINT_STATES)
    index = sample_index(samples)
    # the stall in the record: the plant's catch-up, the largest jump of the sample index (~200 periods;
    # the stamps are on the robot's grid, which starts at the first answer, not on the wall clock)
    jump = int(np.argmax(np.diff(index)))
    assert index[jump + 1] - index[jump] >= 150, f"no catch-up of ~200 periods in the record (largest {np.diff(index).max()})"
    stalled_at = index[jump]
    log = fault_log(loop["watchdog_fault_log"])
    assert any(zero > stalled_at for zero, _ in log), f"no watchdog fault after sample {stalled_at}: {log}"
    runs = [(a, b) for a, b in zero_torque_runs(record.applied_torque) if b > jump]
    assert runs, "the watchdog never zeroed the torque after the stall"
    # the first zero run after the stall is the watchdog's; later ones may be the controllers' own exact
    # zero on a held pose at rest (CI: a later fault after the plan's end, then rest until the run ended)
    last = runs[0][1]
    assert last < len(record) - 10 and np.any(record.applied_torque[last + 1:] != 0.0), "no command after the stall"
    limit = np.array(load_scenario(str(tmp_path / "faults.yaml")).plant_params.torque_limit_Nm)
    print(f"largest command after the stall {np.abs(record.command[last + 1:]).max(axis=0)} N m (limit {limit})")
    assert np.all(np.abs(record.command[last + 1:]) < limit), "the catch-up saturated"
    assert run.summary["saturated_periods"] == 0
    assert run.summary["crossings_done"] == run.summary["crossings_planned"]


def test_faults_realtime_one_process_dead_recorder_writer_ends_the_run_and_leaves_the_bag_so_far(tmp_path):
    """One process, real time: the recorder writes in its own writer process; SIGKILLed mid-run it is not
    restarted (a new recorder would refuse the bag), so the run ends within a second with NodeFailure
    naming the recorder, as across processes (the summary would otherwise be computed from a bag that
    stopped early: measured, "0/8 crossings" from the 38 periods it held); what the bag holds stays
    readable, no node process is left."""
    from fivebar_control.supervision import NodeFailure
    bag = tmp_path / "one.mcap"
    out = {}

    def target():
        try:
            out["run"] = run_cell(str(scenario(tmp_path, 4.0)), "realtime", bag=bag, timeout_s=120.0)
        except BaseException as exc:  # noqa: BLE001 - checked in the test thread
            out["error"], out["at"] = exc, time.monotonic()
    thread = threading.Thread(target=target)
    thread.start()
    writer = node_process("recorder writer")
    wait_for_first_chunk(bag)
    killed_at = time.monotonic()
    writer.send_signal(signal.SIGKILL)
    thread.join(timeout=60.0)
    assert isinstance(out.get("error"), NodeFailure) and "recorder" in str(out["error"]), out
    assert out["at"] - killed_at < 3.0, "the run went on without its recorder"
    record, info = read_run(bag)
    assert len(record) > 0 and not info.complete
    assert not [p for p in psutil.Process().children(recursive=True) if "__node:=" in " ".join(p.cmdline())]
