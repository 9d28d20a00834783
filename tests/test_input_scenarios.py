"""Bad scenario files and command-line input: each class gets an error naming the key and its rule, never
a traceback, a hang or an exhausted memory (docs/bad-input.md lists them with the answer they get)."""
from __future__ import annotations

import math
import re
import os
import threading

import pytest
import yaml

from fivebar_control import cli
from fivebar_control import scenario as scenario_module
from fivebar_control.cell import BagPathError, default_bag_path, prepare_bag_path
from fivebar_control.node_parameters import scenario_parameters
from fivebar_control.scenario import ScenarioError, load_scenario, scenario_from_mapping
from fivebar_msgs_py import rules
from fivebar_msgs_py.yamlfile import MAX_YAML_BYTES, YamlInputError, parse_yaml, read_yaml_file

SHUTTLE = [[0.0, 0.15], [0.0, 0.035]]


def base(**extra):
    return {"waypoints": SHUTTLE, "segment_duration_s": 0.4, "controller": "multi", **extra}


# ---- values: the key and the rule are named --------------------------------------------------------
@pytest.mark.parametrize("data,message", [
    (base(waypoints=5), "waypoints: expected a list of at least two"),
    (base(waypoints=[[0, 0.15], 5]), r"waypoints\[1\]: expected \[x, y\]"),
    (base(waypoints=[[0, None], [0, 0.035]]), r"waypoints\[0\]\[1\]: must be a number in \[-1, 1\], got None"),
    (base(waypoints=[[0, True], [0, 0.035]]), r"waypoints\[0\]\[1\]: must be a number"),
    (base(waypoints=[[0, "0.15"], [0, 0.035]]), r"waypoints\[0\]\[1\]: must be a number"),
    (base(waypoints=[[0, 0.15, 0], [0, 0.035]]), r"waypoints\[0\]: expected \[x, y\]"),
    (base(waypoints=[[0, 0.15]]), "waypoints: expected a list of at least two"),
    (base(segment_duration_s=None), r"segment_duration_s: must be a number in \[0.001, 3600\], got None"),
    (base(segment_duration_s=True), "segment_duration_s: must be a number"),
    (base(waypoints=SHUTTLE + [[0, 0.15]], segment_duration_s=[0.4, 1.0e308]), r"segment_duration_s\[1\]: must be"),
    (base(segment_duration_s=[[0.4]]), r"segment_duration_s\[0\]: must be a number"),
    (base(hold_s=[1]), r"hold_s: must be a number in \[0, 3600\]"),
    (base(hold_s=math.nan), "hold_s: must be a number"),
    (base(control_period_s=None), r"control_period_s: must be a number in \[1e-05, 0.1\]"),
    (base(control_period_s=0.2), r"control_period_s: must be a number in \[1e-05, 0.1\], got 0.2"),
    (base(substeps=True), r"substeps: must be an integer in \[1, 1000\]"),
    (base(epsilon="0.1"), r"epsilon: must be a number in \(0, 0.5\)"),
    (base(epsilon=0.0), r"epsilon: must be a number in \(0, 0.5\)"),
    (base(backend=["kkt"]), r"backend: \['kkt'\] is not one of"),
    (base(controller=["multi"]), r"controller: \['multi'\] is not one of"),
    (base(controller=None), "controller: None is not one of"),
    (base(plant={"sensors": 5}), "plant.sensors: a section: expected a mapping of overrides, got 5"),
    (base(plant=5), "plant: expected a mapping"),
    (base(plant={"dynamics": {"platform_mass_kg": None}}), "plant.dynamics.platform_mass_kg: expected a number"),
    (base(gains=[1]), "gains: expected a mapping"),
    (base(gains={"ctc_kp": None}), r"gains.ctc_kp: must be a number in \(0, 1e\+08\]"),
    (base(gains={"vc_kd": math.inf}), "gains.vc_kd: must be a number"),
    (base(model_error=[1.1]), "model_error: expected a mapping"),
    (base(model_error={"mass_scale": None}), r"model_error.mass_scale: must be a number in \(0, 100\]"),
    (base(seed=1.5), r"seed: must be an integer in \[0, 2\*\*32\)"),
    (base(seed=True), "seed: must be an integer"),
    (base(seed=2 ** 40), "seed: must be an integer"),
    (base(name=5), "name: expected a string of 1 to 100 characters"),
    (base(name="x" * 101), "name: expected a string"),
    (base(name=""), "name: expected a string"),
    (base(parameters=5), "parameters: expected the path of a parameter YAML"),
    (base(parameters="/dev/zero"), "parameters: .*not a regular file"),
    (base(limits=5), "limits: expected a mapping"),
    (base(limits={"periods": "x"}), r"limits.periods: must be an integer in \[1, 1e\+09\]"),
    (base(limits={"wall_s": 1}), "limits.wall_s: unknown limit"),
    ({"waypoints": SHUTTLE, "segment_duration_s": 0.4, "controller": "multi", 3: 4}, "3: unknown scenario key"),
])
def test_bad_values_name_the_key_and_the_rule(data, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_mapping(data)


# ---- the size of a run is bounded before anything is allocated ---------------------------------------
@pytest.mark.parametrize("data,message", [
    (base(segment_duration_s=1e5), r"segment_duration_s: must be a number in \[0.001, 3600\]"),
    (base(segment_duration_s=3000.0), "limits.sim_time_s: this run needs 3000.3 .*raise limits.sim_time_s"),
    (base(hold_s=1e6), "hold_s: must be a number"),
    (base(hold_s=3000.0), "limits.sim_time_s"),
    (base(substeps=10 ** 6), r"substeps: must be an integer in \[1, 1000\]"),
    (base(substeps=1000, segment_duration_s=60.0), "limits.integrator_steps: this run needs 6.0301e\\+07"),
    (base(control_period_s=1e-9), r"control_period_s: must be a number in \[1e-05, 0.1\]"),
    (base(control_period_s=1e-5, segment_duration_s=30.0), "limits.periods: this run needs 3.03e\\+06"),
])
def test_runs_beyond_the_limits_are_refused_at_once(data, message, monkeypatch):
    def no_plan(*args, **kwargs):
        raise AssertionError("a run beyond the limits must be refused from its numbers, before any planning")
    monkeypatch.setattr(scenario_module, "QuinticTrajectory", no_plan)
    with pytest.raises(ScenarioError, match=message):
        scenario_from_mapping(data)


def test_limits_can_be_raised_explicitly():
    long = base(segment_duration_s=1000.0, limits={"sim_time_s": 2000, "periods": 2_000_000,
                                                    "integrator_steps": 4_000_000})
    scenario = scenario_from_mapping(long)
    assert scenario.duration_s == pytest.approx(1000.3) and scenario.periods == 1_000_301
    assert scenario.periods * scenario.substeps <= scenario.limits["integrator_steps"]
    assert scenario_from_mapping(base()).limits == {k: rules.DEFAULT_LIMITS[k] for k in rules.DEFAULT_LIMITS}


def test_one_rule_for_the_control_period_in_the_loader_the_nodes_and_the_plant():
    """`fivebar sim` used to accept 0.2 s that the cell refused: now both use rules.CONTROL_PERIOD_S."""
    from fivebar_sim.plant_node import PARAMETERS as PLANT
    from fivebar_control.nodes.trajectory_generator import PARAMETERS as GENERATOR
    for specs in (PLANT, GENERATOR):
        spec = next(s for s in specs if s.name == "control_period_s")
        assert spec.rule is rules.CONTROL_PERIOD_S
        assert spec.problem(0.2) == rules.CONTROL_PERIOD_S.problem(0.2) is not None
    with pytest.raises(ScenarioError, match="control_period_s"):
        scenario_from_mapping(base(control_period_s=0.2))
    assert scenario_from_mapping(base(control_period_s=0.1)).control_period_s == 0.1


# ---- files ------------------------------------------------------------------------------------------
def test_yaml_numbers_duplicates_and_aliases():
    assert parse_yaml("a: 1.0e9\nb: 1e-3\nc: 5\nd: .5", "x") == {"a": 1e9, "b": 1e-3, "c": 5, "d": 0.5}
    with pytest.raises(YamlInputError, match="duplicate key 'hold_s'"):
        parse_yaml("hold_s: 1\nhold_s: 2\n", "scenario")
    with pytest.raises(YamlInputError, match="aliases"):
        parse_yaml("a: &x [1]\nb: *x\n", "scenario")
    laughs = 'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n' + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]\n" for i in range(8))
    with pytest.raises(YamlInputError, match="aliases"):           # refused before anything expands
        parse_yaml(laughs + "name: *i\n", "scenario")
    with pytest.raises(YamlInputError, match="nested too deeply|not valid YAML"):
        parse_yaml("[" * 100_000, "scenario")


def test_scenario_file_1e9_is_a_number(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("waypoints: [[0.0, 0.15], [0.0, 0.035]]\nsegment_duration_s: 1.0e9\ncontroller: multi\n")
    with pytest.raises(ScenarioError, match=r"segment_duration_s: must be a number in \[0.001, 3600\], got 1000000000.0"):
        load_scenario(path)


def test_special_files_are_refused_without_reading(tmp_path):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    for path, reason in ((fifo, "not a regular file"), ("/dev/zero", "not a regular file"),
                         (tmp_path, "not a regular file"), (tmp_path / "missing.yaml", "cannot read")):
        done = []
        worker = threading.Thread(target=lambda: done.append(_refusal(path)), daemon=True)
        worker.start()
        worker.join(5.0)                                   # a FIFO with no writer must not block
        assert done and reason in done[0], (path, done)
    big = tmp_path / "big.yaml"
    big.write_text("name: big\n" + "#" * MAX_YAML_BYTES)
    with pytest.raises(ScenarioError, match=f"larger than {MAX_YAML_BYTES} bytes"):
        load_scenario(big)
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"name: \xff\xfe\n")
    with pytest.raises(ScenarioError, match="not UTF-8"):
        load_scenario(binary)


def _refusal(path) -> str:
    try:
        load_scenario(path)
    except ScenarioError as exc:
        return str(exc)
    return "accepted"


def test_parameter_file_of_a_scenario_is_relative_to_it_and_read_safely(tmp_path):
    from fivebar_sim.parameters import ParameterError, load_parameters, nominal_parameter_path
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "robot.yaml").write_text(nominal_parameter_path().read_text().replace(
        "platform_mass_kg: 0.15", "platform_mass_kg: 0.16"))
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(base(parameters="sub/robot.yaml")))
    assert load_scenario(path).plant_params.platform_mass_kg == 0.16
    with pytest.raises(ParameterError, match="not a regular file"):
        load_parameters("/dev/zero")


def test_ten_thousand_waypoints_validate():
    """Validated with arrays (bench/bench_inputs.py prints the time); a bad one among them is still named."""
    zigzag = [[0.0, 0.15] if k % 2 == 0 else [0.001, 0.149] for k in range(10_000)]
    scenario = scenario_from_mapping(base(waypoints=zigzag, segment_duration_s=0.01))
    assert len(scenario.trajectory().segments) == 9_999 and scenario.planned_crossings() == 0
    with pytest.raises(ScenarioError, match=r"waypoints\[9999\]\[1\]"):
        scenario_from_mapping(base(waypoints=zigzag[:-1] + [[0.0, None]], segment_duration_s=0.01))
    with pytest.raises(ScenarioError, match=r"waypoint 5000 \[0.3, 0.1\] is unreachable"):
        scenario_from_mapping(base(waypoints=zigzag[:5000] + [[0.3, 0.1]] + zigzag[5001:], segment_duration_s=0.01))
    a = scenario.plant_params.actuated_joint_distance_m         # a segment past A11 (Type 1), among many
    legs = zigzag[:6000] + [[-a / 2 - 0.04, 0.002], [-a / 2 + 0.04, 0.002]] + zigzag[6000:]
    with pytest.raises(ScenarioError, match=r"segment 6000 .*Type 1"):
        scenario_from_mapping(base(waypoints=legs, segment_duration_s=0.01))


# ---- the mapping to node parameters carries exactly the scenario ------------------------------------
def test_node_parameters_are_typed_and_complete():
    scenario = scenario_from_mapping(base(epsilon=0.07, gains={"vc_kp": 500.0}, model_error={"inertia_scale": 0.9},
                                          segment_duration_s=0.5))
    params = scenario_parameters(scenario)
    assert params["supervisor"]["epsilon"] == 0.07 and params["trajectory_generator"]["epsilon"] == 0.07
    assert params["vc_controller"]["kp"] == 500.0 and params["ctc_controller"]["kp"] == 900.0
    assert params["trajectory_generator"]["waypoints"] == [0.0, 0.15, 0.0, 0.035]
    assert params["trajectory_generator"]["segment_duration_s"] == [0.5]
    assert params["ctc_controller"]["model_error.inertia_scale"] == 0.9
    assert params["ctc_controller"]["model.dynamics.actuated_link_inertia_kgm2"] == list(
        scenario.plant_params.actuated_link_inertia_kgm2)
    for node, values in params.items():
        for name, value in values.items():      # ROS parameter types only: no tuples, no None, no numpy
            assert isinstance(value, (bool, int, float, str, list)), (node, name, value)
            assert not isinstance(value, list) or all(isinstance(v, float) for v in value), (node, name, value)


# ---- the command line ---------------------------------------------------------------------------------
def test_cli_refuses_a_period_the_cell_would_refuse(tmp_path, capsys):
    path = tmp_path / "slow.yaml"
    path.write_text(yaml.safe_dump(base(control_period_s=0.2)))
    assert cli.main(["sim", "--scenario", str(path)]) == 2
    err = capsys.readouterr().err
    assert "fivebar sim: error: control_period_s: must be a number in [1e-05, 0.1], got 0.2" in err
    assert "Traceback" not in err


def test_bag_paths(tmp_path):
    existing = tmp_path / "run.mcap"
    existing.write_bytes(b"keep me")
    with pytest.raises(BagPathError, match="exists; pass --overwrite"):
        prepare_bag_path(existing)
    assert existing.read_bytes() == b"keep me"
    assert prepare_bag_path(existing, overwrite=True) == existing and not existing.exists()
    with pytest.raises(BagPathError, match="is a directory"):
        prepare_bag_path(tmp_path)
    (tmp_path / "file").write_text("")
    with pytest.raises(BagPathError, match="cannot create its folder|not a directory"):
        prepare_bag_path(tmp_path / "file" / "run.mcap")
    if os.geteuid() != 0:                                # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        with pytest.raises(BagPathError, match="not writable"):
            prepare_bag_path(locked / "run.mcap")
    assert prepare_bag_path(tmp_path / "new" / "run.mcap").parent.is_dir()


def test_scenario_name_cannot_move_the_default_bag():
    for name in ("../../etc/evil", "/abs/path", "..", ".hidden", "a/b\\c:d"):
        scenario = scenario_from_mapping(base(name=name))
        path = default_bag_path(scenario, "lockstep")
        assert path.parent.name == "bags" and len(path.parts) == 2, path
        assert not path.name.startswith("."), path


def test_cli_cell_bag_errors_are_messages(tmp_path, capsys):
    existing = tmp_path / "run.mcap"
    existing.write_bytes(b"keep me")
    assert cli.main(["cell", "--bag", str(existing), "--json"]) == 2
    err = capsys.readouterr().err
    assert "exists; pass --overwrite" in err and "Traceback" not in err
    assert cli.main(["cell", "--bag", str(tmp_path), "--json"]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert existing.read_bytes() == b"keep me"


@pytest.mark.parametrize("argv,message", [
    (["replay", "x.mcap", "--rate", "0"], r"rate: must be a number in \(0, 1e\+06\], got 0.0"),
    (["replay", "x.mcap", "--rate", "-2"], "rate: must be a number"),
    (["replay", "x.mcap", "--lockstep", "--gate-timeout-s", "-1"], r"gate_timeout_s: must be a number in \(0, 3600\]"),
    (["cell", "--pipeline-periods", "0"], "pipeline_periods: must be an integer"),
    (["cell", "--pipeline-periods", "two"], "pipeline_periods: must be an integer"),
])
def test_cli_numbers_follow_their_rules(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 2
    assert re.search(message, capsys.readouterr().err)

