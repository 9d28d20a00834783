"""Study files (fivebar_control.study.spec): distributions, grids, key paths, per-run inputs."""
import json
import math
from importlib import resources

import numpy as np
import pytest

from fivebar_control.study.spec import Distribution, StudyError, load_study, set_key, study_from_mapping

BASE = {"waypoints": [[0.0, 0.15], [0.0, 0.035]], "segment_duration_s": 0.3, "controller": "multi"}


def study(**extra):
    return study_from_mapping({"base": BASE, "runs": 12, **extra})


def draws(spec, n=4000, seed=3):
    d = Distribution.from_mapping("k", spec)
    rng = np.random.default_rng(seed)
    return np.array([d.sample(rng) for _ in range(n)], dtype=object)


def test_uniform_stays_in_its_bounds_and_fills_them():
    x = draws({"dist": "uniform", "low": 0.05, "high": 0.2}).astype(float)
    assert x.min() >= 0.05 and x.max() < 0.2
    assert x.mean() == pytest.approx(0.125, abs=0.005)
    assert np.histogram(x, bins=5, range=(0.05, 0.2))[0].min() > 600     # every fifth is visited


def test_truncated_normal_respects_the_truncation():
    x = draws({"dist": "normal", "mean": 1.0, "std": 0.1, "low": 0.9, "high": 1.3}).astype(float)
    assert x.min() >= 0.9 and x.max() <= 1.3
    assert 1.0 < x.mean() < 1.1               # cut below only at -1 sigma: the mean moves up
    y = draws({"dist": "normal", "mean": 0.0, "std": 2.0}).astype(float)
    assert y.std() == pytest.approx(2.0, rel=0.05)


def test_choice_follows_its_weights_and_keeps_the_value_types():
    x = draws({"dist": "choice", "values": [1, 2, 3], "weights": [1, 0, 3]})
    assert set(x) == {1, 3} and all(type(v) is int for v in x)
    assert np.mean(x == 3) == pytest.approx(0.75, abs=0.03)
    assert set(draws({"dist": "choice", "values": ["multi", "ctc"]}, n=50)) == {"multi", "ctc"}


def test_a_grid_is_enumerated_in_turn():
    s = study(runs=12, sample={"epsilon": {"dist": "grid", "values": [0.05, 0.1, 0.2]},
                               "pipeline_periods": {"dist": "grid", "values": [1, 2]}})
    points = [(s.inputs(r)["epsilon"], s.inputs(r)["pipeline_periods"]) for r in range(12)]
    assert sorted(set(points)) == sorted((e, d) for e in (0.05, 0.1, 0.2) for d in (1, 2))
    assert points[:6] == points[6:]          # each point twice, in the same order
    with pytest.raises(StudyError, match="runs: 10 is not a multiple of the grid size 6"):
        study(runs=10, sample={"epsilon": {"dist": "grid", "values": [0.05, 0.1, 0.2]},
                               "pipeline_periods": {"dist": "grid", "values": [1, 2]}})


def test_inputs_are_a_function_of_the_study_seed_and_the_run():
    spec = {"sample": {"epsilon": {"dist": "uniform", "low": 0.05, "high": 0.2}}}
    a, b, c = study(seed=7, **spec), study(seed=7, **spec), study(seed=8, **spec)
    assert [a.inputs(r) for r in range(5)] == [b.inputs(r) for r in range(5)]
    assert a.inputs(3) != c.inputs(3) and a.inputs(3) != a.inputs(4)
    # each run has its own sensor-noise seed unless the seed is sampled
    assert len({a.inputs(r)["seed"] for r in range(12)}) == 12


def test_any_key_path_reaches_the_scenario():
    s = study(set={"gains.vc_kp": 900.0}, sample={
        "model_error.mass_scale": {"dist": "uniform", "low": 0.85, "high": 1.15},
        "plant.sensors.joint_position_noise_std_rad": {"dist": "uniform", "low": 0.0, "high": 1e-5}})
    inputs = s.inputs(0)
    scenario = s.build(inputs)
    assert scenario.gains.vc_kp == 900.0
    assert scenario.model_params.platform_mass_kg == pytest.approx(
        scenario.plant_params.platform_mass_kg * inputs["model_error.mass_scale"])
    assert scenario.plant_params.joint_position_noise_std_rad == inputs["plant.sensors.joint_position_noise_std_rad"]
    assert scenario.plant_params.seed == inputs["seed"]


def test_set_key_builds_nested_mappings_and_refuses_a_scalar_parent():
    data = {"epsilon": 0.1}
    set_key(data, "plant.sensors.seed", 4)
    assert data == {"epsilon": 0.1, "plant": {"sensors": {"seed": 4}}}
    with pytest.raises(StudyError, match="epsilon"):
        set_key(data, "epsilon.low", 1)


@pytest.mark.parametrize("extra,key", [
    ({"speed": 1}, "speed"),
    ({"runs": 0}, "runs"),
    ({"sample": {"epsilon": {"dist": "beta"}}}, "sample.epsilon"),
    ({"sample": {"epsilon": {"dist": "uniform", "low": 0.2, "high": 0.1}}}, "sample.epsilon"),
    ({"sample": {"epsilon": {"dist": "uniform", "low": 0.1}}}, "sample.epsilon.high"),
    ({"sample": {"epsilon": {"dist": "normal", "mean": 0.1, "std": -1}}}, "sample.epsilon.std"),
    ({"sample": {"epsilon": {"dist": "choice", "values": []}}}, "sample.epsilon.values"),
    ({"set": {"epsilon": 0.1}, "sample": {"epsilon": {"dist": "grid", "values": [0.1]}}}, "set.epsilon"),
    ({"report": {"maps": [["epsilon", "nothing"]]}}, "report.maps"),
])
def test_study_errors_name_the_key(extra, key):
    with pytest.raises(StudyError) as err:
        study(**extra)
    assert str(err.value).startswith(key)


def test_the_shipped_robustness_study_loads():
    path = resources.files("fivebar_control") / "studies" / "robustness.yaml"
    s = load_study(path)
    assert s.runs == 1000 and s.random_path is not None
    keys = {d.key for d in s.sampled}
    assert {"epsilon", "model_error.mass_scale", "pipeline_periods"} <= keys
    assert all(math.isfinite(v) for k, v in s.inputs(0).items() if k not in ("waypoints",))
    s.build(s.inputs(0))    # every sampled key exists in the scenario


def test_a_refused_run_is_a_row_with_its_cause_and_the_table_keeps_every_column():
    from fivebar_control.study.runner import rerun, rows_table, run_one
    s = study(runs=2, sample={"epsilon": {"dist": "grid", "values": [0.1, 0.6]}})   # 0.6: not < 0.5
    ok, bad = run_one(s, 0), run_one(s, 1)
    assert bad["failure"] == "refused" and "epsilon" in bad["error"] and not bad["success"]
    assert ok["failure"] == "" and "max_abs_torque_Nm" in ok
    table = rows_table([bad, ok], s)                 # the refused row first: no summary keys in it
    assert set(ok) <= set(table.column_names)
    assert table.column("max_abs_torque_Nm").to_pylist() == [None, ok["max_abs_torque_Nm"]]
    assert rerun(s, bad)["error"] == bad["error"]


def test_inputs_that_cannot_all_be_drawn_are_kept_and_redrawn_on_rerun():
    from fivebar_control.study.runner import rerun, run_one
    s = study(sample={"epsilon": {"dist": "uniform", "low": 0.05, "high": 0.1}},
              random_path={"waypoints": 2, "region": {"x": [0.5, 0.6], "y": [0.5, 0.6]}})   # out of reach
    row = run_one(s, 3)
    assert row["failure"] == "refused" and "random_path.region" in row["error"]
    inputs = json.loads(row["inputs"])
    assert "epsilon" in inputs and "waypoints" not in inputs and not s.complete(inputs)
    assert rerun(s, row)["error"] == row["error"]
