"""What the figures of `fivebar analyze` show (issue 12), read back from the matplotlib figures."""
import dataclasses

import numpy as np
import pytest

from bag_synthetic import write_answered_bag, write_record_bag
from fivebar_control.bag.figures import run_figures
from fivebar_control.bag.reader import read_run
from fivebar_control.bag.summary import run_parameters
from fivebar_control.headless import simulate
from fivebar_control.metrics import RunRecord
from fivebar_control.scenario import scenario_from_mapping

SHORT = {"name": "short", "waypoints": [[0.0, 0.15], [0.0, 0.035]], "segment_duration_s": 0.3,
         "controller": "multi", "hold_s": 0.02, "epsilon": 0.07}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    sc = scenario_from_mapping(SHORT)
    rec, _ = simulate(sc)
    return tmp_path_factory.mktemp("figures"), sc, rec


def _figures(path):
    record, info = read_run(path)
    return run_figures(record, info, run_parameters(info)[0])


def _horizontal(ax) -> dict:
    """y -> label of the horizontal lines of ``ax``."""
    return {float(l.get_ydata()[0]): l.get_label() for l in ax.get_lines()
            if len(set(np.asarray(l.get_ydata(), float))) == 1 and len(l.get_xdata()) == 2}


def test_lockstep_figures_torques_and_conditioning(run):
    d, sc, rec = run
    write_record_bag(d / "lock.mcap", rec, sc)
    figs = _figures(d / "lock.mcap")
    assert set(figs) == {"path.png", "torques.png", "accel_error.png", "conditioning.png", "assembly_mode.png"}
    for i, ax in enumerate(figs["torques.png"].axes):
        lines = {l.get_label(): l for l in ax.get_lines()}
        cmd, app = lines["commanded"], lines["applied"]
        assert (cmd.get_color(), cmd.get_linestyle()) != (app.get_color(), app.get_linestyle())
        np.testing.assert_array_equal(cmd.get_ydata(), rec.command[:, i])
        limit = sc.plant_params.torque_limit_Nm[i]
        assert {limit, -limit} <= set(_horizontal(ax))            # the ±2 N m limit, drawn even when far
    ax = figs["conditioning.png"].axes[0]
    assert ax.get_ylabel() and _horizontal(ax).get(0.07, "").startswith("ε")


def test_timing_figure_latency_deadline_misses_and_counters_on_their_own_axes(run):
    d, sc, rec = run
    n = 80
    part = RunRecord(**{f.name: getattr(rec, f.name)[:n] for f in dataclasses.fields(RunRecord)})
    answers = {k: [250_000] for k in range(n)}
    answers.update({k: [1_700_000] for k in (20, 21, 40)})        # late: 3 misses
    diagnostics = [(k, {"steps": k, "missed_deadlines": int(k > 21) * 2 + int(k > 40), "pipeline_periods": 1})
                   for k in (10, 30, 50, 70)]
    write_answered_bag(d / "rt.mcap", part, sc, answers, diagnostics)
    figs = _figures(d / "rt.mcap")
    latency, period, *counters = figs["timing.png"].axes
    assert _horizontal(latency)[sc.control_period_s * 1e3].startswith("deadline")
    marks = {l.get_label(): l for l in latency.get_lines()}
    assert marks["missed (3)"].get_xdata().size == 3
    points = marks["state → command latency (all answers)"].get_ydata()
    assert points.size == n and np.isclose(points.max(), 1.7)  # late answers are in the latency
    assert sorted(ax.get_ylabel() for ax in counters) == ["missed_deadlines", "steps"]   # constants left out
    assert "timing.png" not in _figures_of_lockstep(d, sc, rec)


def _figures_of_lockstep(d, sc, rec):
    write_record_bag(d / "lock2.mcap", rec, sc, mode="lockstep")
    return _figures(d / "lock2.mcap")
