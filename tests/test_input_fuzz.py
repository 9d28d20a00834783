"""Property-based fuzz of the scenario input: any YAML-like value under any key, any text as a file, gives a
Scenario or a ScenarioError naming a key, never another exception (the 16 tracebacks of issue 9)."""
from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fivebar_control.scenario import KNOWN_KEYS, ScenarioError, scenario_from_mapping
from fivebar_msgs_py.yamlfile import YamlInputError, parse_yaml

SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=12)
VALID = {"waypoints": [[0.0, 0.15], [0.0, 0.035]], "segment_duration_s": 0.4, "controller": "multi"}
# plausible values per key, so the fuzz also reaches the checks behind the type checks
NEAR = {
    "waypoints": st.lists(st.lists(st.floats(-0.2, 0.2), min_size=2, max_size=2), min_size=0, max_size=5),
    "segment_duration_s": st.one_of(st.floats(-1.0, 1e6), st.lists(st.floats(0.0, 10.0), max_size=3)),
    "hold_s": st.floats(-1.0, 1e7), "control_period_s": st.floats(0.0, 1.0), "substeps": st.integers(-5, 10**7),
    "epsilon": st.floats(-1.0, 1.0), "controller": st.sampled_from(["multi", "ctc", "pid", ""]),
    "backend": st.sampled_from(["kkt", "pinocchio", "mujoco"]),
    "gains": st.dictionaries(st.sampled_from(["ctc_kp", "ctc_kd", "vc_kp", "vc_kd", "x"]), st.floats(-10.0, 1e9)),
    "model_error": st.dictionaries(st.sampled_from(["mass_scale", "inertia_scale", "friction_scale"]),
                                   st.floats(-1.0, 200.0)),
    "limits": st.dictionaries(st.sampled_from(["sim_time_s", "periods", "integrator_steps"]),
                              st.floats(0.0, 1e7)),
    "seed": st.integers(-2, 2**33),
}


def _named(exc: ScenarioError) -> bool:
    head = str(exc).split(":", 1)[0]
    return head.split(".")[0].split("[")[0] in KNOWN_KEYS | {"scenario", "waypoint"} or "unknown scenario key" in str(exc)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(sorted(KNOWN_KEYS)), value=VALUES)
def test_any_value_under_any_key_is_a_scenario_or_a_named_error(key, value):
    try:
        scenario_from_mapping({**VALID, key: value})
    except ScenarioError as exc:
        assert _named(exc), exc


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.fixed_dictionaries({}, optional=NEAR))
def test_plausible_scenarios_build_or_are_refused_by_name(data):
    try:
        scenario = scenario_from_mapping({**VALID, **data})
    except ScenarioError as exc:
        assert _named(exc), exc
        return
    # what is accepted can be run: finite, bounded, within its limits
    assert math.isfinite(scenario.duration_s) and scenario.duration_s <= scenario.limits["sim_time_s"]
    assert scenario.periods <= scenario.limits["periods"]


@settings(max_examples=300, deadline=None)
@given(text=st.text(max_size=200))
def test_any_text_is_a_document_or_a_yaml_error(text):
    try:
        parse_yaml(text, "scenario")
    except YamlInputError as exc:
        assert str(exc).startswith("scenario: not valid YAML")
