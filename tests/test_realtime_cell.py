"""The real-time cell: honest loop figures in each layout, and the pipeline depth d (issue 8).

Figures are checked for presence and consistency only (never a speed): the machine is shared."""
from __future__ import annotations

import os
import re

import numpy as np
import pytest
import yaml
from mcap_ros2.reader import read_ros2_messages

from fivebar_control.cell import run_cell
from fivebar_control.nodes.trajectory_generator import MAX_RUN_EXTENSION
from fivebar_control.headless import run_scenario
from fivebar_control.scenario import load_scenario, scenario_from_mapping
from fivebar_msgs_py import layout

SHUTTLE = {"name": "shuttle", "waypoints": [[0.0, 0.15], [0.0, 0.035]], "segment_duration_s": 0.4,
           "controller": "multi", "hold_s": 0.1}


def commands_by_period(bag) -> dict[int, tuple[float, float]]:
    """Sample index k -> the command that answered it (from the bag, an independent decoder)."""
    stamps, values = [], []
    for m in read_ros2_messages(str(bag)):
        if m.channel.topic.lstrip("/") == layout.COMMAND:
            stamps.append(int(m.ros_msg.data[2]))
            values.append(tuple(m.ros_msg.data[:2]))
    origin = min(stamps)
    period = np.diff(sorted(stamps)).min()
    return {round((s - origin) / period): v for s, v in zip(stamps, values)}


def assert_loop_figures_sane(loop: dict, steps_expected: int, d: int) -> None:
    context = str(loop)
    assert loop["pipeline_periods"] == d
    if loop["watchdog_recoveries"] == 0:
        assert abs(loop["steps"] - steps_expected) <= 1, context
    else:   # each re-plan extends the run by the time it lost, to at most twice the plan
        assert steps_expected - 1 <= loop["steps"] <= MAX_RUN_EXTENSION * steps_expected + 1, context
    # one deadline per integrated period once a command can exist (the first d - 1 periods have none)
    assert loop["deadlines"] == loop["steps"] - (d - 1), context
    assert 0 <= loop["missed_deadlines"] <= loop["deadlines"], context
    assert loop["deadline_met_fraction"] == pytest.approx(1 - loop["missed_deadlines"] / loop["deadlines"])
    assert loop["longest_miss_run"] <= loop["missed_deadlines"], context
    assert (loop["longest_miss_run"] == 0) == (loop["missed_deadlines"] == 0), context
    # every answer counts in the latency, the late ones too: the late ones are misses
    assert loop["late_answers"] <= loop["missed_deadlines"] and loop["answers"] <= loop["steps"] + 1, context
    assert 0 < loop["latency_p50_s"] <= loop["latency_p99_s"] <= loop["latency_max_s"] < 10.0, context
    # the tick period is the control period on average (stalls stretch single ticks only)
    assert 0.5e-3 < loop["period_p50_s"] < 2e-3, context
    assert 0 <= loop["jitter_p50_s"] <= loop["jitter_p99_s"] <= loop["jitter_max_s"], context
    assert loop["watchdog_recoveries"] <= loop["watchdog_faults"], context
    assert loop["scheduling"], context


@pytest.mark.parametrize("processes", [False, True], ids=["one-process", "processes"])
def test_realtime_paper_run_reports_its_timing_and_crosses_8_of_8_when_on_time(tmp_path, processes):
    # across processes with the CPU split (cell.cpu_split; the per-node fault tests run unpinned)
    run = run_cell("paper", "realtime", processes=processes, bag=tmp_path / "rt.mcap", split_cpus=processes)
    s = run.summary
    scenario = load_scenario("paper")
    # safe whatever the machine's load: finite, within the actuator limit
    assert s["all_finite"] and s["max_abs_applied_torque_Nm"] <= max(scenario.plant_params.torque_limit_Nm), s
    assert s["crossings_planned"] == 8, s
    if s["loop"]["deadline_met_fraction"] >= 0.95:      # the loop kept time: the paper's result must hold
        assert s["crossings_done"] == 8 and s["success"], s
    steps = round(scenario.duration_s / 1e-3)
    assert_loop_figures_sane(s["loop"], steps, 1)
    # what each node really got, read from the OS
    if processes:
        scheduling = s["loop"]["scheduling"]
        assert set(scheduling) >= {"plant", "supervisor", "recorder", "mechanism_publisher"}
        # the control path at one priority, the recorder below it, the drawing at normal priority
        if scheduling["plant"].startswith("SCHED_FIFO"):       # granted (root, or CAP_SYS_NICE and rtprio)
            priority = {n: int(re.match(r"SCHED_FIFO (\d+)", scheduling[n]).group(1))
                        for n in ("plant", "supervisor", "recorder")}
            assert priority["supervisor"] == priority["plant"] > priority["recorder"] > 0, scheduling
            # pinned as cell.cpu_split: the plant, the CTC and the supervisor on one CPU set, the VC on the other
            cpus = {n: re.search(r"CPUs ([\d,]+)", scheduling[n]) for n in
                    ("plant", "ctc_controller", "supervisor", "vc_controller")}
            if len(os.sched_getaffinity(0)) >= 2:
                assert all(cpus.values()), scheduling
                cpus = {n: m.group(1) for n, m in cpus.items()}
                assert cpus["plant"] == cpus["ctc_controller"] == cpus["supervisor"] != cpus["vc_controller"]
        assert scheduling["mechanism_publisher"].startswith("SCHED_OTHER"), scheduling


def test_lockstep_with_a_pipeline_equals_the_headless_run_with_the_same_delay(tmp_path):
    spec = tmp_path / "d3.yaml"
    spec.write_text(yaml.safe_dump({**SHUTTLE, "pipeline_periods": 3}))
    run = run_cell(str(spec), "lockstep", bag=tmp_path / "lock.mcap")
    record = run_scenario(load_scenario(str(spec)))
    commands = commands_by_period(run.bag_path)
    assert len(commands) == len(record)
    # the node graph's arithmetic equals the headless loop's to rounding (as in test_cell.py)
    assert np.max(np.abs(np.array([commands[k] for k in range(len(record))]) - record.command)) < 1e-9
    assert commands[1] != commands[0] and np.max(np.abs(record.applied_torque[1:3])) == 0.0   # d - 1 = 2 held
    assert run.summary["loop"]["missed_deadlines"] == 0


@pytest.mark.parametrize("d", [1, 2])
def test_realtime_and_lockstep_with_the_same_d_give_identical_commands_until_the_first_miss(tmp_path, d):
    """A 10 ms period leaves the shared machine room for a long prefix without a miss."""
    spec = tmp_path / "slow.yaml"
    spec.write_text(yaml.safe_dump({**SHUTTLE, "control_period_s": 0.01, "substeps": 20}))
    lock = run_cell(str(spec), "lockstep", bag=tmp_path / "lock.mcap", pipeline_periods=d)
    rt = run_cell(str(spec), "realtime", bag=tmp_path / "rt.mcap", pipeline_periods=d)
    first_miss = rt.summary["loop"]["first_missed_period"]
    lock_cmd, rt_cmd = commands_by_period(lock.bag_path), commands_by_period(rt.bag_path)
    # the command answering sample k is applied in period k + d - 1: up to the first missed one, the
    # samples (and so the commands) of both runs are the same
    prefix = len(lock_cmd) if first_miss < 0 else first_miss - d + 1
    if prefix < 5:          # the machine missed one of the first periods: nothing to compare (timing only)
        pytest.skip(f"first missed deadline at period {first_miss}: too loaded to compare")
    assert all(rt_cmd[k] == lock_cmd[k] for k in range(prefix)), \
        [(k, rt_cmd[k], lock_cmd[k]) for k in range(prefix) if rt_cmd[k] != lock_cmd[k]][:3]


@pytest.mark.parametrize("d", [1, 2, 4])
def test_headless_delay_shifts_the_applied_command_by_exactly_d_minus_1_periods(d):
    scenario = scenario_from_mapping({**SHUTTLE, "pipeline_periods": d})
    record = run_scenario(scenario)
    # effort at sample j is the torque applied in the period before it; that period (j - 1) holds the
    # command of sample j - d (eq. of the pipeline), unsaturated here (|u| < the actuator limit)
    assert np.max(np.abs(record.command)) < min(scenario.plant_params.torque_limit_Nm)
    n = len(record)
    assert np.array_equal(record.applied_torque[d:], record.command[:n - d])
    assert np.all(record.applied_torque[1:d] == 0.0)
