"""Bags of actuated-only runs without a graph: the headless run (plant, estimator, controllers) written as
the cell's nodes publish it - joint_states with q11, q21 only, the estimator's topics, plant/truth - and
read back: the robot's joints from the truth, the estimation record, and `fivebar sim`'s summary."""
from __future__ import annotations

import json

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import serialize_message

from bag_synthetic import write_record_bag
from fivebar_control.bag import cli
from fivebar_control.bag.reader import find_namespace, read_run
from fivebar_control.bag.replay import plan_topics
from fivebar_control.bag.summary import run_summary
from fivebar_control.estimator import estimation_summary
from fivebar_control.headless import run_loop, simulate
from fivebar_control.scenario import scenario_from_mapping
from fivebar_msgs_py import convert, layout, wire
from fivebar_sim.dynamics import RedundantKKTFiveBar

SHORT = {"name": "short_actuated", "waypoints": [[0.0, 0.15], [0.0, 0.04], [-0.02, 0.13]],
         "segment_duration_s": 0.4, "controller": "multi", "hold_s": 0.1, "sensing": "actuated_only"}
#: the topics write_record_bag writes as the all-joints cell does, but joint_states
PLAIN = [t for t in layout.MESSAGE_TYPES if t != layout.JOINT_STATES]


def write_actuated_bag(path, scenario, record, estimation, *, truth=True, failures=0, ambiguous=None,
                       wall_clock=False, no_estimate=()):
    """The run as an actuated-only cell records it: joint_states (q11, q21 of the truth, effort = applied
    torque), estimator/joint_states and estimator/state from the estimation record, plant/truth, and one
    estimator diagnostics report with ``failures`` check failures; ``ambiguous``: the flag per row;
    ``wall_clock``: stamps from 1.7e18 ns (a real-time bag; the estimator's JointState then carries the
    stamp as the decoders give it, layout.array_stamp); ``no_estimate``: rows without the estimator's topics
    (samples a real-time estimator skipped)."""
    offset = 1_700_000_000_000_000_123 if wall_clock else 0
    w = write_record_bag(path, record, scenario, topics=PLAIN, finish=False, stamp_offset_ns=offset,
                         mode="realtime" if wall_clock else "lockstep")
    topics = [layout.JOINT_STATES, layout.ESTIMATED_JOINT_STATES, layout.ESTIMATOR_STATE, layout.DIAGNOSTICS] \
        + ([layout.PLANT_TRUTH] if truth else [])
    for rel in topics:
        w.add_topic("/" + rel, layout.ALL_MESSAGE_TYPES[rel])
    dyn = RedundantKKTFiveBar(scenario.model_params)
    flags = estimation.ambiguous if ambiguous is None else ambiguous
    stamps = np.round(record.time_s * 1e9).astype(np.int64) + offset
    for k, s in enumerate(stamps.tolist()):
        log = 1_700_000_000_000_000_000 + s
        tq = record.joint_position[k][:2], record.joint_velocity[k][:2]
        w.write("/joint_states", wire.encode_actuated_joint_state(s, *tq, record.applied_torque[k]), log, s)
        if truth:
            w.write("/" + layout.PLANT_TRUTH, wire.encode_array(
                (*estimation.truth_state[k], estimation.truth_assembly_mode[k], s), layout.TRUTH_FIELDS), log, s)
        if k in no_estimate:
            continue
        X = estimation.state[k]
        pos, vel, *_ = dyn.joints(tuple(X.tolist()), (0.0,) * 4)       # as the estimator node publishes them
        w.write("/" + layout.ESTIMATED_JOINT_STATES, wire.encode_joint_state(layout.array_stamp(s), pos, vel,
                                                                             record.applied_torque[k]), log + 1, s)
        w.write("/" + layout.ESTIMATOR_STATE, wire.encode_array(
            (X[2], X[3], X[6], X[7], *estimation.platform_covariance[k].reshape(16), estimation.assembly_mode[k],
             float(flags[k]), 0.0, 0.0, s), layout.ESTIMATOR_FIELDS), log + 2, s)
    report = DiagnosticArray(status=[DiagnosticStatus(name=layout.ESTIMATOR_STATUS, values=[
        KeyValue(key="consistency_failures", value=str(failures))])])
    report.header.stamp = convert.ns_to_time(int(stamps[-1]))
    w.write("/diagnostics", serialize_message(report), 1_700_000_000_000_000_000 + int(stamps[-1]), int(stamps[-1]))
    w.finish()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    scenario = scenario_from_mapping(SHORT)
    record, estimation = run_loop(scenario)
    _, live = simulate(scenario)
    path = tmp_path_factory.mktemp("actuated") / "actuated.mcap"
    write_actuated_bag(path, scenario, record, estimation, failures=estimation.consistency_failures)
    return scenario, record, estimation, {"scenario": live.pop("scenario"), "mode": "lockstep", **live}, path


def test_the_robots_joints_come_from_the_truth_bit_for_bit(run):
    scenario, record, _, _, path = run
    got, info = read_run(path)
    assert info.joint_source == layout.PLANT_TRUTH and info.missing[layout.PLANT_TRUTH] == 0
    # the passive angles and rates rebuilt from (q11, q21, x, y, rates) are the plant's truth()
    assert np.array_equal(got.joint_position, record.joint_position)
    assert np.array_equal(got.joint_velocity, record.joint_velocity)
    assert np.array_equal(got.applied_torque, record.applied_torque) and np.array_equal(got.command, record.command)


def test_the_bag_gives_the_headless_summary_with_its_estimation_keys(run):
    scenario, _, estimation, live, path = run
    got, info = read_run(path)
    assert info.estimation is not None
    # the estimator's crossings, counted from the tracked mode per period, are its tracker's counter
    assert info.estimation.crossings == estimation.crossings == scenario.planned_crossings() > 0
    assert estimation_summary(info.estimation, scenario.model_params) == estimation_summary(estimation,
                                                                                          scenario.model_params)
    assert run_summary(got, info) == live


def test_a_real_time_bag_matches_the_estimate_by_its_rounded_stamp(run, tmp_path):
    scenario, record, estimation, _, _ = run
    path = tmp_path / "wall.mcap"
    write_actuated_bag(path, scenario, record, estimation, wall_clock=True)
    got, info = read_run(path)
    assert info.mode == "realtime" and not any(info.missing.values()), info.missing
    assert estimation_summary(info.estimation, scenario.model_params) == estimation_summary(estimation,
                                                                                          scenario.model_params)


def test_rows_the_estimator_skipped_are_counted_not_compared_with_a_later_truth(run, tmp_path):
    """A real-time estimator that skipped samples across a crossing: the bag's rows without its estimate
    hold the previous one, on the other side of the locus from the truth; they are no error of the
    estimator, so the summary counts them apart and compares only the estimated rows."""
    scenario, record, estimation, _, _ = run
    crossing = int(np.flatnonzero(np.diff(estimation.truth_assembly_mode))[0]) + 1
    skipped = set(range(crossing - 15, crossing + 25))
    path = tmp_path / "skipped.mcap"
    write_actuated_bag(path, scenario, record, estimation, no_estimate=skipped)
    _, info = read_run(path)
    held = info.estimation.assembly_mode[sorted(skipped)] != info.estimation.truth_assembly_mode[sorted(skipped)]
    assert np.count_nonzero(held) > 0          # held across the crossing: what a naive count calls wrong
    s = estimation_summary(info.estimation, scenario.model_params)
    assert s["estimation_unmatched_periods"] == len(skipped)
    full = estimation_summary(estimation, scenario.model_params)
    assert full["estimation_unmatched_periods"] == 0
    assert s["assembly_mode_mismatches_outside_band"] == full["assembly_mode_mismatches_outside_band"] == 0
    # the mismatches left are the estimator's own, on the rows it estimated (a flip a period after the truth's)
    kept = np.ones(len(record), dtype=bool)
    kept[sorted(skipped)] = False
    own = estimation.assembly_mode[kept] != estimation.truth_assembly_mode[kept]
    assert s["assembly_mode_mismatch_periods"] == np.count_nonzero(own)


def test_ambiguous_stops_are_counted_once_each_and_failures_come_from_the_report(run, tmp_path):
    scenario, record, estimation, _, _ = run
    flags = np.zeros(len(record), dtype=bool)
    flags[100:140] = flags[141:142] = flags[600:] = True           # three stops inside the band
    path = tmp_path / "ambiguous.mcap"
    write_actuated_bag(path, scenario, record, estimation, failures=4, ambiguous=flags)
    _, info = read_run(path)
    s = estimation_summary(info.estimation, scenario.model_params)
    assert s["ambiguous_stops"] == 3 and s["ambiguous_periods"] == np.count_nonzero(flags)
    assert s["estimation_consistency_failures"] == 4


def test_without_the_truth_the_joints_are_the_estimate_and_no_estimation_keys(run, tmp_path):
    scenario, record, estimation, live, _ = run
    path = tmp_path / "no_truth.mcap"
    write_actuated_bag(path, scenario, record, estimation, truth=False)
    got, info = read_run(path)
    assert info.joint_source == layout.ESTIMATED_JOINT_STATES and info.estimation is None
    assert np.max(np.abs(got.joint_position - record.joint_position)) < 1e-4   # the estimate, not the truth
    summary = run_summary(got, info)
    assert not any(k.startswith(("estimat", "nees", "ambiguous")) for k in summary)
    assert summary["crossings_done"] == live["crossings_done"]
    assert cli.main(["analyze", str(path), "--out", str(tmp_path / "analysis")]) == 0
    assert "from `estimator/joint_states` (the estimate" in (tmp_path / "analysis" / "report.md").read_text()


def test_analyze_info_and_replay_open_an_actuated_only_bag(run, tmp_path, capsys):
    *_, live, path = run
    out = tmp_path / "analysis"
    assert cli.main(["analyze", str(path), "--out", str(out), "--json"]) == 0
    assert json.loads((out / "summary.json").read_text()) == live
    assert (out / "estimation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "from `plant/truth` (the robot's" in (out / "report.md").read_text()
    capsys.readouterr()
    assert cli.main(["bag", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "/plant/truth" in text and "/estimator/state" in text
    chosen, ns = plan_topics(str(path))
    assert ns == "" and {"/joint_states", "/estimator/joint_states", "/plant/truth"} <= set(chosen)


def test_the_estimators_joint_states_are_not_a_second_cell():
    assert find_namespace(["/joint_states", "/estimator/joint_states"]) == ""
    assert find_namespace(["/cell1/joint_states", "/cell1/estimator/joint_states", "/cell1/imu"]) == "/cell1"


def test_analyze_of_an_actuated_only_bag_never_imports_rclpy(run, tmp_path):
    """The estimation code the reader loads for such bags (the estimator, the dynamics) is ROS-free too."""
    import subprocess
    import sys
    *_, path = run
    code = ("import json, sys; from fivebar_control.bag import cli; code = cli.main(['analyze', sys.argv[1], '--out', "
            "sys.argv[2]]); print(json.dumps([code, sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy')]))")
    got = subprocess.run([sys.executable, "-c", code, str(path), str(tmp_path / "a")], capture_output=True, text=True,
                         timeout=240)
    assert got.returncode == 0, got.stderr
    assert json.loads(got.stdout.strip().splitlines()[-1]) == [0, []], got.stderr
