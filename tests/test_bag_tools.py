"""analyze, compare, the CLI's errors, replay (in-process, private context)."""
import dataclasses
import json
import time

import numpy as np
import pytest
import rclpy

from fivebar_control.bag import cli
from fivebar_control.bag.reader import BagError
from fivebar_control.bag.replay import replay
from bag_synthetic import LOG_DELAYS_NS, write_answered_bag, write_record_bag
from fivebar_control.headless import simulate
from fivebar_control.metrics import RunRecord
from fivebar_control.scenario import scenario_from_mapping
from fivebar_msgs_py import layout, qos

SHORT = {"name": "short", "waypoints": [[0.0, 0.15], [0.0, 0.035], [0.0, 0.15]], "segment_duration_s": 0.4,
         "controller": "multi", "hold_s": 0.05}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("tools")
    sc = scenario_from_mapping(SHORT)
    rec, live = simulate(sc)
    live = {"scenario": live.pop("scenario"), "mode": "lockstep", **live}
    write_record_bag(d / "multi.mcap", rec, sc)
    sc_ctc = sc.with_controller("ctc")
    rec_ctc, live_ctc = simulate(sc_ctc)
    live_ctc = {"scenario": live_ctc.pop("scenario"), "mode": "realtime", **live_ctc}
    write_record_bag(d / "ctc.mcap", rec_ctc, sc_ctc, mode="realtime")
    return d, sc, rec, live, live_ctc


def test_analyze_writes_figures_summary_and_report(runs, capsys):
    d, sc, rec, live, _ = runs
    out = d / "analysis"
    assert cli.main(["analyze", str(d / "multi.mcap"), "--out", str(out), "--json"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary == live                                   # same keys and values as the live summary
    assert json.loads(capsys.readouterr().out) == live
    for name in ("path.png", "torques.png", "accel_error.png", "conditioning.png", "assembly_mode.png"):
        assert (out / name).stat().st_size > 5000, name
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (out / "timing.png").exists()                 # lock-step bag: no timing figure
    report = (out / "report.md").read_text()
    assert "![torques](torques.png)" in report and "| crossings_done | 2 |" in report
    page = (out / "run.html").read_text()                    # the replay page, linked from the report
    assert "[run.html](run.html)" in report and f"{len(rec)} samples" in report
    assert "<script" in page and "http://" not in page and "https://" not in page


def test_analyze_of_a_cell_bag_equals_the_cells_summary(tmp_path):
    """A bag recorded by the real node graph (fivebar_control.cell): analyze gives the cell's summary."""
    import yaml
    from fivebar_control.cell import run_cell
    spec = tmp_path / "shuttle.yaml"
    spec.write_text(yaml.safe_dump({"name": "shuttle", "waypoints": [[0.0, 0.15], [0.0, 0.035]],
                                    "segment_duration_s": 0.3, "controller": "multi", "hold_s": 0.05}))
    run = run_cell(str(spec), "lockstep", bag=tmp_path / "cell.mcap")
    out = tmp_path / "analysis"
    assert cli.main(["analyze", str(run.bag_path), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    loop, live_loop = summary.pop("loop"), dict(run.summary)
    live_loop = live_loop.pop("loop")
    assert summary == {k: v for k, v in run.summary.items() if k != "loop"}
    # every loop figure of the live summary is the plant's last diagnostics report, read from the bag
    shared = sorted(set(loop) & set(live_loop))
    assert len(shared) >= 0.9 * len(live_loop), sorted(set(live_loop) - set(loop))
    assert json.dumps([loop[k] for k in shared]) == json.dumps([live_loop[k] for k in shared])   # NaN == NaN
    assert loop["deadlines"] == live_loop["deadlines"] > 0 and loop["steps"] == live_loop["steps"]
    assert run.summary["crossings_done"] == 1


def test_realtime_bag_gets_timing_figure_and_compare(runs, capsys):
    d, sc, rec, live, live_ctc = runs
    out = d / "ctc_analysis"
    assert cli.main(["analyze", str(d / "ctc.mcap"), "--out", str(out)]) == 0
    assert (out / "timing.png").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary.pop("loop_recorded")["deadlines"] == len(rec) - 1     # real time: the recorded loop
    assert "| loop_recorded.deadline_met_fraction |" in (out / "report.md").read_text()
    assert summary == live_ctc
    cmp_out = d / "cmp"
    capsys.readouterr()
    assert cli.main(["compare", str(d / "multi.mcap"), str(d / "ctc.mcap"), "--out", str(cmp_out)]) == 0
    table = json.loads((cmp_out / "compare.json").read_text())
    assert table["multi"] == live and {k: v for k, v in table["ctc"].items() if k != "loop_recorded"} == live_ctc
    assert (cmp_out / "torques.png").exists() and "| controller | multi | ctc |" in (cmp_out / "compare.md").read_text()
    assert "crossings_done" in capsys.readouterr().out


def test_loop_statistics_count_late_answers_and_runs_of_misses(runs, tmp_path):
    """Latency over every answer (late ones too); a sample without an answer by its deadline is missed."""
    from fivebar_control.bag.reader import read_run
    from fivebar_control.bag.summary import loop_statistics
    _, sc, rec, _, _ = runs
    n = 100
    part = RunRecord(**{f.name: getattr(rec, f.name)[:n] for f in dataclasses.fields(RunRecord)})
    answers = {k: [300_000] for k in range(n)}                       # 0.3 ms: on time
    answers.update({k: [1_500_000] for k in range(10, 15)})          # 1.5 ms: late, 5 in a row
    answers.update({50: [], 51: [], 52: []})                         # never answered
    answers[60] = [200_000, 900_000]                                 # answered twice, both on time
    write_answered_bag(tmp_path / "late.mcap", part, sc, answers)
    _, info = read_run(tmp_path / "late.mcap")
    stats = loop_statistics(info, sc.control_period_s, 1)
    assert stats["deadlines"] == n - 1 and stats["missed_deadlines"] == 5 + 3
    assert stats["deadline_met_fraction"] == pytest.approx(1 - 8 / (n - 1))
    assert stats["longest_miss_run"] == 5 and stats["answers"] == n - 3 + 1
    assert stats["latency_max_s"] == pytest.approx(1.5e-3) and stats["latency_p50_s"] == pytest.approx(0.3e-3)
    assert stats["jitter_max_s"] < 1e-8                               # the stamps tick at exactly 1 ms
    # with a pipeline depth of 2 the late answers are on time
    assert loop_statistics(info, sc.control_period_s, 2)["missed_deadlines"] == 3


def test_cli_errors_are_one_line_exit_2(runs, tmp_path, capsys):
    d, sc, rec, *_ = runs
    (tmp_path / "junk.mcap").write_bytes(b"\0" * 100)
    write_record_bag(tmp_path / "nocmd.mcap", rec, sc, topics=[layout.JOINT_STATES, layout.IMU, layout.DESIRED_MOTION])
    cases = [(["analyze", str(tmp_path / "missing.mcap")], "fivebar analyze: error: .*no such file"),
             (["analyze", str(tmp_path / "junk.mcap")], "fivebar analyze: error: .*not an MCAP file"),
             (["analyze", str(tmp_path / "nocmd.mcap")], "fivebar analyze: error: .*missing required topic.*/command"),
             (["compare", str(d / "multi.mcap")], "fivebar compare: error: compare needs at least two bags"),
             (["bag", "recover", str(tmp_path / "missing.mcap"), str(tmp_path / "o.mcap")],
              "fivebar bag recover: error: .*no such file"),
             (["replay", str(tmp_path / "junk.mcap")], "fivebar replay: error: .*not an MCAP file"),
             (["bag", "info", str(tmp_path / "fifo.mcap")], "fivebar bag info: error: .*not a regular file")]
    import os
    import re
    os.mkfifo(tmp_path / "fifo.mcap")          # opening it would block
    for argv, pattern in cases:
        capsys.readouterr()
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert re.match(pattern, err) and "Traceback" not in err and err.count("\n") == 1, err


def test_bag_info_and_recover_cli(runs, tmp_path, capsys):
    d, *_ = runs
    assert cli.main(["bag", "info", str(d / "multi.mcap")]) == 0
    out = capsys.readouterr().out
    assert "complete" in out and "/joint_states" in out
    assert cli.main(["bag", "recover", str(d / "multi.mcap"), str(tmp_path / "r.mcap")]) == 0
    assert "recovered" in capsys.readouterr().out and (tmp_path / "r.mcap").exists()


# ---- replay -------------------------------------------------------------------------------------
class _Counter:
    def __init__(self, ctx, topics):
        from fivebar_control.bag.definitions import message_class
        self.node = rclpy.create_node("counter", context=ctx)
        self.counts = {t: 0 for t in topics}
        for t, type_name in topics.items():
            self.node.create_subscription(message_class(type_name), t, self._cb(t),
                                          qos.RECORDER_LATCHED if t == "/" + layout.PLANNED_PATH else qos.RECORDER,
                                          raw=True)

    def _cb(self, t):
        def cb(_):
            self.counts[t] += 1
        return cb


@pytest.fixture
def small_bag(runs, tmp_path):
    _, sc, rec, *_ = runs
    n = 120
    sub = RunRecord(**{f.name: getattr(rec, f.name)[:n] for f in dataclasses.fields(RunRecord)})
    path = tmp_path / "small.mcap"
    write_record_bag(path, sub, sc)
    return path, n


def _topics(n_rows):
    types = {"/" + t.lstrip("/"): layout.MESSAGE_TYPES[t] for t in (*LOG_DELAYS_NS, layout.PLANNED_PATH)}
    expected = {t: (1 if t == "/planned_path" else n_rows) for t in types}
    return types, expected


@pytest.mark.parametrize("mode", ["rate", "lockstep"])
def test_replay_republishes_every_message(small_bag, ctx, mode):
    path, n = small_bag
    types, expected = _topics(n)
    counter = _Counter(ctx, types)
    t0 = time.monotonic()
    result = replay(path, rate=4.0, lockstep=(mode == "lockstep"), context=ctx, extra_nodes=[counter.node],
                    until=lambda: counter.counts == expected, linger_s=5.0, wait_subscribers_s=3.0)
    elapsed = time.monotonic() - t0
    assert result["published"] == expected
    assert counter.counts == expected
    if mode == "lockstep":
        assert result["instants"] == n
    else:   # 120 ms of bag at 4x: at least 30 ms of playing
        assert elapsed >= (n - 1) * 1e-3 / 4.0
    counter.node.destroy_node()


def test_replay_gated_lockstep_waits_for_the_answer(small_bag, ctx):
    """A stand-in controller answers each joint_states with a command; replay waits for it."""
    from std_msgs.msg import Float64MultiArray
    from sensor_msgs.msg import JointState
    from fivebar_msgs_py import convert
    path, n = small_bag
    ctrl = rclpy.create_node("controller_under_test", context=ctx)
    pub = ctrl.create_publisher(Float64MultiArray, layout.COMMAND, qos.STREAM)
    seen = []

    def on_state(msg):
        s = convert.time_to_ns(msg.header.stamp)
        seen.append(s)
        pub.publish(convert.command_msg((0.0, 0.0), s))

    ctrl.create_subscription(JointState, layout.JOINT_STATES, on_state, qos.STREAM)
    result = replay(path, lockstep=True, topics=["/clock", "joint_states", "imu", "desired_motion"],
                    gate_topic=layout.COMMAND, gate_timeout_s=2.0, context=ctx, extra_nodes=[ctrl],
                    wait_subscribers_s=0.3)
    assert result["gate_timeouts"] == 0 and result["instants"] == n and len(seen) == n
    assert result["published"]["/joint_states"] == n and "/command" not in result["published"]
    ctrl.destroy_node()


def test_replay_refuses_unknown_topics(tmp_path, runs):
    from fivebar_control.bag.writer import BagWriter
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    path = tmp_path / "odd.mcap"
    w = BagWriter(path)
    w.add_topic("/chatter", "std_msgs/msg/String")
    w.write("/chatter", serialize_message(String(data="hi")), 1, 1)
    w.add_topic("/joint_states", "std_msgs/msg/String")   # a known name with the wrong type
    w.write("/joint_states", serialize_message(String(data="x")), 2, 2)
    w.finish()
    with pytest.raises(BagError, match=r"cannot replay topic\(s\) the cell does not know: /chatter .*/joint_states"):
        replay(path)
    with pytest.raises(BagError, match="not in the bag"):
        replay(runs[0] / "multi.mcap", topics=["goal"])


def test_the_loop_figures_come_from_the_plants_last_status_whoever_reported_last():
    """Every node reports on diagnostics (refused inputs, the recorder's matches): the bag's loop
    figures are the plant's last status, not the last message."""
    from fivebar_control.bag.summary import last_diagnostics
    from fivebar_msgs_py.layout import PLANT_STATUS, RECORDER_MATCH_STATUS

    def status(name, **values):
        return {"name": name, "level": 0, "message": "", "hardware_id": "", "values": values}
    diagnostics = [(1, [status(PLANT_STATUS, deadlines="10")]), (2, [status(PLANT_STATUS, deadlines="20")]),
                   (3, [status(RECORDER_MATCH_STATUS, command="1")]), (4, [status("ctc_controller inputs")])]
    assert last_diagnostics(diagnostics) == {"deadlines": "20"}
    assert last_diagnostics(diagnostics[2:]) == {} and last_diagnostics([]) == {}
