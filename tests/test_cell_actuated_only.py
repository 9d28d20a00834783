"""`fivebar cell` with actuated-only sensing: the plant publishes q11, q21, the state estimator feeds the
controllers, the recorder records the estimate and the plant's truth; the run is summarised from its
bag with the keys of the headless `fivebar sim` (its estimation summary included), in lock-step in one
process and one process per node, and the analysis tools open the bag."""
from __future__ import annotations

import json

import numpy as np
import pytest

from fivebar_control.bag import cli
from fivebar_control.bag.reader import read_run
from fivebar_control.cell import run_cell
from fivebar_control.headless import run_loop, simulate
from fivebar_control.metrics import summarize
from fivebar_control.scenario import load_scenario, scenario_from_mapping
from fivebar_msgs_py import layout

PAPER = {**dict(load_scenario("paper").source), "sensing": "actuated_only"}
SHORT = {"name": "short_actuated", "waypoints": [[0.0, 0.15], [0.0, 0.04], [-0.02, 0.13]],
         "segment_duration_s": 0.4, "controller": "multi", "hold_s": 0.1, "sensing": "actuated_only"}
#: The summary's estimation keys that are errors of the estimate against the truth [m, m/s].
ESTIMATION_ERRORS = ("estimation_rms_pose_error_m", "estimation_max_pose_error_m", "estimation_rms_velocity_error_mps")


def assert_summary_is_the_headless_one(summary: dict, headless: dict) -> None:
    """Every key of the headless summary, to the rounding by which a lock-step cell differs from it (as in
    tests/test_cell.py the graph samples the plan at k * period_ns * 1e-9 and the estimator its time at
    (stamp - origin) * 1e-9, the headless loop both at k * dt; the plant's states then differ by ~1e-13 m).
    The estimation errors are differences of such states (~0.2 um), so they agree to that absolute figure,
    not to a relative 1e-9; the pose NEES is their square over a covariance of the same size, so it
    carries twice their relative difference (1e-13 / 2e-7): 1e-5 relative."""
    assert set(headless) <= set(summary), set(headless) - set(summary)
    loop = summary.get("loop")
    for key, value in headless.items():
        if key in ESTIMATION_ERRORS:
            assert summary[key] == pytest.approx(value, rel=0.0, abs=1e-12), (key, loop)
        elif key == "nees_pose_mean":
            assert summary[key] == pytest.approx(value, rel=1e-5), (key, loop)
        elif isinstance(value, float):
            assert summary[key] == pytest.approx(value, rel=1e-9, abs=1e-12), (key, loop)
        else:
            assert summary[key] == value, (key, loop)


def skip_unless_every_period_was_answered(summary: dict) -> None:
    """A lock-step period the plant waited out (lockstep_wait_s, 0.5 s: a node starved on a loaded
    machine; seen in one process too) is integrated under the held torque: from there on the run is not
    the headless one, and the comparison is skipped, saying so."""
    loop = summary["loop"]
    if loop["missed_deadlines"]:
        pytest.skip(f"{loop['missed_deadlines']} lock-step periods waited out (first {loop['first_missed_period']})"
                    " on this loaded machine: not the headless run")


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    scenario = scenario_from_mapping(PAPER, "paper_actuated")
    return scenario, run_cell(scenario, "lockstep", bag=tmp_path_factory.mktemp("cell") / "paper_actuated.mcap")


def test_lockstep_cell_crosses_like_the_headless_run(paper_run):
    scenario, run = paper_run
    _, headless = simulate(scenario)
    s = run.summary
    assert s["success"] and s["crossings_done"] == s["crossings_planned"] == 8
    assert s["estimator_crossings"] == s["plant_crossings"] == 8
    assert s["assembly_mode_mismatches_outside_band"] == 0 and s["ambiguous_stops"] == 0
    skip_unless_every_period_was_answered(s)
    assert_summary_is_the_headless_one(s, headless)


def test_the_bag_holds_the_estimate_and_the_truth_once_per_period(paper_run):
    scenario, run = paper_run
    record, info = read_run(run.bag_path)
    periods = run.summary["periods"]
    for rel in (layout.JOINT_STATES, *layout.ESTIMATION_MESSAGE_TYPES):
        assert info.counts[rel] == periods, rel
    assert info.joint_source == layout.PLANT_TRUTH
    assert not any(info.missing[rel] for rel in layout.ESTIMATION_MESSAGE_TYPES)
    # the summary's joints are the robot's: the headless run's truth, to the cell's rounding
    skip_unless_every_period_was_answered(run.summary)
    headless, _ = run_loop(scenario)
    assert np.max(np.abs(record.joint_position - headless.joint_position)) < 1e-9
    assert summarize(record, scenario.plant_params, 8, scenario.controller)["crossings_done"] == 8


def test_analyze_and_bag_info_open_the_cells_bag(paper_run, tmp_path, capsys):
    _, run = paper_run
    out = tmp_path / "analysis"
    assert cli.main(["analyze", str(run.bag_path), "--out", str(out), "--json"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    summary.pop("loop")
    assert summary == {k: v for k, v in run.summary.items() if k != "loop"}     # the estimation keys too
    assert (out / "estimation.png").stat().st_size > 5000
    capsys.readouterr()
    assert cli.main(["bag", "info", str(run.bag_path)]) == 0
    assert f"/{layout.PLANT_TRUTH}" in capsys.readouterr().out


def test_lockstep_cell_one_process_per_node(tmp_path):
    scenario = scenario_from_mapping(SHORT)
    run = run_cell(scenario, "lockstep", processes=True, bag=tmp_path / "processes.mcap")
    _, headless = simulate(scenario)
    assert run.summary["success"] and run.summary["crossings_done"] == scenario.planned_crossings() > 0
    skip_unless_every_period_was_answered(run.summary)
    assert_summary_is_the_headless_one(run.summary, headless)
