"""The whole cell on a real ROS 2 graph: lock-step equals headless, multi-process, real time, the bag."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader

from fivebar_control.cell import run_cell
from fivebar_control.nodes.trajectory_generator import MAX_RUN_EXTENSION
from fivebar_control.headless import run_scenario, simulate
from fivebar_control.metrics import FINAL_ERROR_LIMIT_M
from fivebar_control.scenario import load_scenario
from fivebar_msgs_py import layout

PER_PERIOD = (layout.JOINT_STATES, layout.IMU, layout.CLOCK, layout.COMMAND, layout.CTC_COMMAND,
              layout.VC_COMMAND, layout.DESIRED_MOTION, layout.SUPERVISOR_STATUS)


def bag_messages(path):
    """topic -> list of (log_time_ns, decoded message) with mcap_ros2 (an independent decoder)."""
    out: dict[str, list] = {}
    for m in read_ros2_messages(str(path)):
        out.setdefault(m.channel.topic.lstrip("/"), []).append((m.log_time_ns, m.ros_msg))
    return out


def short_scenario(tmp_path, name="shuttle"):
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"name": name, "waypoints": [[0.0, 0.15], [0.0, 0.035]],
                                    "segment_duration_s": 0.4, "controller": "multi", "hold_s": 0.1}))
    return path


@pytest.fixture(scope="module")
def paper_lockstep(tmp_path_factory):
    bag = tmp_path_factory.mktemp("cell") / "paper.mcap"
    return run_cell("paper", "lockstep", bag=bag)


def test_lockstep_cell_equals_the_headless_run(paper_lockstep):
    run = paper_lockstep
    _, headless = simulate(load_scenario("paper"))
    assert run.summary["crossings_planned"] == headless["crossings_planned"] == 8
    assert run.summary["crossings_done"] == headless["crossings_done"] == 8
    assert run.summary["success"] and run.summary["periods"] == headless["periods"]
    for key, value in headless.items():
        if isinstance(value, float):
            assert run.summary[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    # torque by torque, from the bag with an independent decoder
    record = run_scenario(load_scenario("paper"))
    msgs = bag_messages(run.bag_path)
    commands = np.array([list(m.data) for _, m in msgs[layout.COMMAND]])
    assert commands.shape == (len(record), 3)
    assert np.max(np.abs(commands[:, :2] - record.command)) < 1e-9
    assert np.array_equal(commands[:, 2], np.arange(len(record)) * 1e6)   # one answer per sample, in order


def test_lockstep_bag_has_every_message_once(paper_lockstep):
    run = paper_lockstep
    periods = run.summary["periods"]
    with AnyReader([run.bag_path]) as reader:
        types = {c.topic.lstrip("/"): c.msgtype for c in reader.connections}
        counts = {}
        last = {}
        for conn, t, raw in reader.messages():
            topic = conn.topic.lstrip("/")
            counts[topic] = counts.get(topic, 0) + 1
            assert t >= last.get(topic, 0)
            last[topic] = t
            if topic == layout.JOINT_STATES:
                js = reader.deserialize(raw, conn.msgtype)
                assert list(js.name) == list(layout.JOINT_NAMES)
    for topic in PER_PERIOD:
        assert types[topic.lstrip("/")] == layout.MESSAGE_TYPES[topic]
        assert counts[topic.lstrip("/")] == periods, topic               # nothing lost, nothing doubled
    assert counts[layout.PLANNED_PATH] == 1
    assert types[layout.DIAGNOSTICS] == layout.MESSAGE_TYPES[layout.DIAGNOSTICS]


def test_lockstep_cell_one_process_per_node(tmp_path):
    spec = short_scenario(tmp_path)
    run = run_cell(str(spec), "lockstep", processes=True, bag=tmp_path / "multi.mcap")
    record = run_scenario(load_scenario(str(spec)))
    assert run.summary["crossings_planned"] == 1 and run.summary["crossings_done"] == 1
    msgs = bag_messages(run.bag_path)
    for topic in (layout.JOINT_STATES, layout.IMU, layout.COMMAND):
        assert len(msgs[topic]) == len(record), topic
    commands = np.array([list(m.data)[:2] for _, m in msgs[layout.COMMAND]])
    assert np.max(np.abs(commands - record.command)) < 1e-9


def test_realtime_cell_runs_on_the_wall_clock(tmp_path):
    spec = short_scenario(tmp_path)
    run = run_cell(str(spec), "realtime", bag=tmp_path / "rt.mcap")
    stats = run.plant_statistics
    context = f"plant statistics {stats}, summary {run.summary}"
    assert stats["finished"] and stats["mode"] == "realtime", context
    # every period of the scenario was integrated, one per control period of wall time
    assert stats["deadlines"] >= load_scenario(str(spec)).periods - 1, context
    assert math.isfinite(stats["latency_p50_s"]) and stats["latency_p50_s"] > 0.0, context
    msgs = bag_messages(run.bag_path)
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in msgs[layout.JOINT_STATES]])
    assert np.all(np.diff(stamps) > 0) and np.all(np.diff(stamps) % 1_000_000 == 0), np.diff(stamps)  # periods
    assert layout.CLOCK.lstrip("/") not in msgs                                        # wall time: no /clock
    assert run.summary["all_finite"] and run.summary["crossings_planned"] == 1, context
    # whatever the machine's load, no applied torque beyond the actuators' limit and nothing non-finite
    limit = max(load_scenario(str(spec)).plant_params.torque_limit_Nm)
    assert run.summary["max_abs_applied_torque_Nm"] <= limit, context
    # and on the wall clock the cell does the job (crosses the locus, ends on the goal, no saturation);
    # only missed deadlines (a shared, loaded machine) may spoil it
    if stats["missed_deadlines"] == 0:
        assert run.summary["crossings_done"] == 1 and run.summary["success"], context
        assert run.summary["final_tracking_error_m"] < FINAL_ERROR_LIMIT_M, context
    # the last sample is at the scenario's end, or later by what re-plans after watchdog faults added
    # (the trajectory generator extends the run by the time lost, to at most MAX_RUN_EXTENSION x)
    planned_ns = round(load_scenario(str(spec)).duration_s * 1e3) * 1_000_000
    if stats["watchdog_recoveries"] == 0:
        assert stamps[-1] - stamps[0] == planned_ns, context
    else:
        assert planned_ns <= stamps[-1] - stamps[0] <= MAX_RUN_EXTENSION * planned_ns, context
    assert run.summary["periods"] == len(stamps), context
    assert run.summary["max_abs_torque_Nm"] > 0.0, context


def test_cell_controller_override_keeps_the_scenario(tmp_path, monkeypatch, capfd):
    """`fivebar cell --controller ctc` used to re-dump the scenario to a temporary file: its relative
    `parameters:` path broke and its name became tmpXXXX. Now the loaded scenario itself is run."""
    from fivebar_control import cli
    from fivebar_sim.parameters import nominal_parameter_path
    (tmp_path / "robot.yaml").write_text(nominal_parameter_path().read_text())
    spec = tmp_path / "relative.yaml"
    spec.write_text(yaml.safe_dump({"waypoints": [[0.0, 0.15], [0.0, 0.12]], "segment_duration_s": 0.2,
                                    "controller": "multi", "hold_s": 0.05, "parameters": "robot.yaml"}))
    monkeypatch.chdir(tmp_path.parent)              # not the scenario's folder: the path is relative to the file
    bag = tmp_path / "ctc.mcap"
    assert cli.main(["cell", "--scenario", str(spec.relative_to(tmp_path.parent)), "--controller", "ctc",
                     "--bag", str(bag), "--json"]) == 0
    summary = json.loads(capfd.readouterr().out)
    assert summary["scenario"] == "relative" and summary["controller"] == "ctc"
    assert summary["vc_active_fraction"] == 0.0 and summary["success"] is True
    assert bag.exists()
