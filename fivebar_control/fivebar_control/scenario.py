"""Scenario files: what the cell does in one run. Every error names the offending key and its rule.

Keys (SI units): waypoints (list of [x, y], the first is the start), segment_duration_s (number or
list), controller (multi | ctc); optional: name, epsilon, gains {ctc_kp, ctc_kd, vc_kp, vc_kd},
hold_s (rest at the last waypoint), control_period_s, substeps, backend (pinocchio | kkt, default
fivebar_sim.backends.DEFAULT_BACKEND),
parameters (path of a parameter YAML, default the nominal file), plant (nested parameter overrides of
the plant truth, e.g. {sensors: {joint_position_noise_std_rad: 1e-5}}), model_error {mass_scale,
inertia_scale, friction_scale} (the controller's model vs. the plant), seed (sensor noise),
limits {sim_time_s, periods, integrator_steps} (bounds of one run, rules.DEFAULT_LIMITS unless raised
here explicitly), allow_rest_in_vc_band (rest waypoints with 1/cond(A) < 2 eps + margin are refused
unless this is true; fivebar_control.workspace), pipeline_periods d (the command answering sample k
is applied from tick k + d: a command delay of d - 1 periods; default 1), sensing (all_joints |
actuated_only: the plant's sensors.sensing; with actuated_only the controllers take their state from
the state estimator, fivebar_control.estimator).

Each number is checked by its quantity's one rule (fivebar_msgs_py.rules), the same rule the nodes'
parameters and the command line use. Files are read with fivebar_msgs_py.yamlfile (regular files
only, size-capped, duplicate keys and aliases refused, YAML 1.2 numbers). A scenario is mapped to the
nodes' own parameters by fivebar_control.node_parameters; the nodes never read scenario files.
"""
from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from fivebar_msgs_py import rules
from fivebar_msgs_py.rules import RuleError
from fivebar_msgs_py.yamlfile import YamlInputError, parse_yaml, read_yaml_file
from fivebar_sim.backends import BACKEND_NAMES, DEFAULT_BACKEND
from fivebar_sim.loop import PIPELINE_PERIODS
from fivebar_sim.parameters import SENSING_MODES, FiveBarParameters, ParameterError, load_parameters

from .multi import CONTROLLERS, ControlGains
from .trajectory import QuinticTrajectory, TrajectoryError
from .workspace import WaypointBandError, check_rest_waypoints

KNOWN_KEYS = {"name", "waypoints", "segment_duration_s", "controller", "epsilon", "gains", "hold_s",
              "control_period_s", "substeps", "backend", "parameters", "plant", "model_error", "seed", "limits",
              "allow_rest_in_vc_band", "pipeline_periods", "sensing"}
BUILTIN = {"paper": "paper.yaml"}
GAIN_RULES = {"ctc_kp": rules.KP, "ctc_kd": rules.KD, "vc_kp": rules.KP, "vc_kd": rules.KD}
MODEL_ERROR_KEYS = ("mass_scale", "inertia_scale", "friction_scale")
LIMIT_RULES = {"sim_time_s": rules.MAX_SIM_TIME_S, "periods": rules.MAX_PERIODS,
               "integrator_steps": rules.MAX_INTEGRATOR_STEPS}
#: Longest scenario name (it becomes part of the default bag file name).
MAX_NAME_LENGTH = 100


class ScenarioError(ValueError):
    """A scenario file or value that cannot be run; the message names the key."""


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    waypoints: tuple[tuple[float, float], ...]
    segment_duration_s: tuple[float, ...]      # one per segment
    controller: str
    gains: ControlGains
    hold_s: float
    control_period_s: float
    substeps: int
    backend: str
    plant_params: FiveBarParameters
    model_params: FiveBarParameters            # the controller's model: model_with_error(plant, model_error)
    model_error: Mapping[str, float]           # MODEL_ERROR_KEYS -> factor (1: exact model)
    limits: Mapping[str, float]
    source: Mapping[str, Any]
    #: Rest waypoints inside the VC band, run on purpose (allow_rest_in_vc_band; fivebar_control.workspace).
    rest_waypoints_in_vc_band: tuple = ()
    #: Pipeline depth d (fivebar_sim.loop): the command answering sample k is applied from tick k + d.
    pipeline_periods: int = 1

    def trajectory(self) -> QuinticTrajectory:
        """The planned motion, planned with the controller's model (built and validated once)."""
        cached = self.__dict__.get("_trajectory")
        if cached is None:
            cached = QuinticTrajectory(self.model_params, self.waypoints, self.segment_duration_s)
            object.__setattr__(self, "_trajectory", cached)
        return cached

    def summary_notes(self) -> dict:
        """What a run's summary says about the scenario itself: the rest waypoints run inside the VC band
        on purpose (``allow_rest_in_vc_band``), as their indices; nothing otherwise."""
        if not self.rest_waypoints_in_vc_band:
            return {}
        return {"rest_waypoints_in_vc_band": [w.index for w in self.rest_waypoints_in_vc_band]}

    def planned_crossings(self) -> int:
        cached = self.__dict__.get("_planned_crossings")
        if cached is None:
            cached = self.trajectory().planned_crossings()
            object.__setattr__(self, "_planned_crossings", cached)
        return cached

    @property
    def duration_s(self) -> float:
        return self.trajectory().end_time_s + self.hold_s

    @property
    def periods(self) -> int:
        """Control periods of one run (the samples of the motion and the hold, both ends included)."""
        return int(round(self.duration_s / self.control_period_s)) + 1

    def with_controller(self, controller: str) -> "Scenario":
        if not isinstance(controller, str) or controller not in CONTROLLERS:
            raise ScenarioError(f"controller: {controller!r} is not one of {list(CONTROLLERS)}")
        return dataclasses.replace(self, controller=controller,
                                   source={**self.source, "controller": controller})


def model_with_error(params: FiveBarParameters, model_error: Mapping[str, float]) -> FiveBarParameters:
    """``params`` as the controller models them (FiveBarParameters.with_model_error; none: unchanged)."""
    if all(model_error.get(k, 1.0) == 1.0 for k in MODEL_ERROR_KEYS):
        return params
    return params.with_model_error(**{k: model_error.get(k, 1.0) for k in MODEL_ERROR_KEYS})


# ---- checks shared with the node parameters --------------------------------------------------------
def _mapping(value: Any, key: str, what: str) -> Mapping[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{key}: expected a mapping {what}, got {value!r}")
    return value


def _choice(value: Any, key: str, choices) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ScenarioError(f"{key}: {value!r} is not one of {sorted(choices)}")
    return value


def _rule(rule: rules.Rule, value: Any, key: str | None = None):
    try:
        return rule.check(value, key)
    except RuleError as exc:
        raise ScenarioError(str(exc)) from None


def check_waypoints(value: Any, key: str = "waypoints") -> tuple[tuple[float, float], ...]:
    """At least two [x, y] points [m], each coordinate by rules.COORDINATE_M."""
    if not isinstance(value, (list, tuple)) or len(value) < 2:
        raise ScenarioError(f"{key}: expected a list of at least two [x, y] points in metres, got {value!r:.80}")
    points = []
    for i, p in enumerate(value):
        if not isinstance(p, (list, tuple)) or len(p) != 2:
            raise ScenarioError(f"{key}[{i}]: expected [x, y] in metres, got {p!r:.80}")
        points.append((_rule(rules.COORDINATE_M, p[0], f"{key}[{i}][0]"),
                       _rule(rules.COORDINATE_M, p[1], f"{key}[{i}][1]")))
    return tuple(points)


def check_segment_durations(value: Any, segments: int, key: str = "segment_duration_s") -> tuple[float, ...]:
    """One duration for every segment, or one per segment, each by rules.SEGMENT_DURATION_S."""
    if isinstance(value, (list, tuple)):
        if len(value) != segments:
            raise ScenarioError(f"{key}: {len(value)} durations given for {segments} segments "
                                f"(give one number, or one per segment)")
        return tuple(_rule(rules.SEGMENT_DURATION_S, d, f"{key}[{i}]") for i, d in enumerate(value))
    return (_rule(rules.SEGMENT_DURATION_S, value, key),) * segments


def check_limits(duration_s: float, control_period_s: float, substeps: int, limits: Mapping[str, float]) -> None:
    """Refuse a run longer than ``limits`` (sim time, periods, RK4 steps) before anything is allocated."""
    periods = int(round(duration_s / control_period_s)) + 1
    for name, value in (("sim_time_s", duration_s), ("periods", periods), ("integrator_steps", periods * substeps)):
        if value > limits[name]:
            raise ScenarioError(f"limits.{name}: this run needs {value:g} (motion + hold_s = {duration_s:g} s at "
                                f"control_period_s = {control_period_s:g} s, substeps = {substeps}), more than "
                                f"the limit {limits[name]:g}; raise limits.{name} explicitly to run it")


# ---- building a scenario -----------------------------------------------------------------------------
def _plant_parameters(data: Mapping[str, Any], base_dir: Path | None) -> FiveBarParameters:
    param_path = data.get("parameters")
    if param_path is not None:
        if not isinstance(param_path, str) or not param_path:
            raise ScenarioError(f"parameters: expected the path of a parameter YAML, got {param_path!r:.80}")
        param_path = Path(param_path)
        if not param_path.is_absolute() and base_dir is not None:
            param_path = base_dir / param_path
    overrides = dict(_mapping(data.get("plant"), "plant", "of nested parameter overrides"))
    seed = data.get("seed")
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 32:
            raise ScenarioError(f"seed: must be an integer in [0, 2**32), got {seed!r}")
        sensors = _mapping(overrides.get("sensors"), "plant.sensors", "of sensor overrides")
        overrides["sensors"] = {**sensors, "seed": seed}
    sensing = data.get("sensing")
    if sensing is not None:
        _choice(sensing, "sensing", SENSING_MODES)
        sensors = _mapping(overrides.get("sensors"), "plant.sensors", "of sensor overrides")
        overrides["sensors"] = {**sensors, "sensing": sensing}
    try:
        base = load_parameters(param_path)
    except ParameterError as exc:
        raise ScenarioError(f"parameters: {exc}") from None
    if not overrides:
        return base
    try:
        return load_parameters(param_path, overrides)
    except ParameterError as exc:            # the file is fine: the overrides are wrong
        raise ScenarioError(f"plant.{exc}") from None


def scenario_from_mapping(data: Mapping[str, Any], name: str = "scenario", base_dir: Path | None = None) -> Scenario:
    if not isinstance(data, Mapping):
        raise ScenarioError("scenario: expected a mapping of keys at the top level")
    unknown = sorted(str(k) for k in set(data) - KNOWN_KEYS)
    if unknown:
        raise ScenarioError(f"{unknown[0]}: unknown scenario key (known: {sorted(KNOWN_KEYS)})")
    for key in ("waypoints", "segment_duration_s", "controller"):
        if key not in data:
            raise ScenarioError(f"{key}: missing (required keys: waypoints, segment_duration_s, controller)")
    name = data.get("name", name)
    if not isinstance(name, str) or not 0 < len(name) <= MAX_NAME_LENGTH:
        raise ScenarioError(f"name: expected a string of 1 to {MAX_NAME_LENGTH} characters, got {name!r:.80}")
    controller = _choice(data["controller"], "controller", CONTROLLERS)
    backend = _choice(data.get("backend", DEFAULT_BACKEND), "backend", BACKEND_NAMES)

    defaults = ControlGains()
    gains_in = _mapping(data.get("gains"), "gains", "{ctc_kp, ctc_kd, vc_kp, vc_kd}")
    for key in gains_in:
        if key not in GAIN_RULES:
            raise ScenarioError(f"gains.{key}: unknown gain (known: {sorted(GAIN_RULES)})")
    gains = ControlGains(epsilon=_rule(rules.EPSILON, data.get("epsilon", defaults.epsilon), "epsilon"),
                         **{k: _rule(r, gains_in.get(k, getattr(defaults, k)), f"gains.{k}")
                            for k, r in GAIN_RULES.items()})
    error_in = _mapping(data.get("model_error"), "model_error", "{mass_scale, inertia_scale, friction_scale}")
    for key in error_in:
        if key not in MODEL_ERROR_KEYS:
            raise ScenarioError(f"model_error.{key}: unknown (known: {list(MODEL_ERROR_KEYS)})")
    model_error = {k: _rule(rules.MODEL_ERROR_SCALE, error_in.get(k, 1.0), f"model_error.{k}")
                   for k in MODEL_ERROR_KEYS}
    limits_in = _mapping(data.get("limits"), "limits", f"{{{', '.join(LIMIT_RULES)}}}")
    for key in limits_in:
        if key not in LIMIT_RULES:
            raise ScenarioError(f"limits.{key}: unknown limit (known: {list(LIMIT_RULES)})")
    limits = {k: _rule(r, limits_in.get(k, rules.DEFAULT_LIMITS[k])) for k, r in LIMIT_RULES.items()}

    waypoints = check_waypoints(data["waypoints"])
    durations = check_segment_durations(data["segment_duration_s"], len(waypoints) - 1)
    hold_s = _rule(rules.HOLD_S, data.get("hold_s", 0.3))
    control_period_s = _rule(rules.CONTROL_PERIOD_S, data.get("control_period_s", 1e-3))
    substeps = _rule(rules.SUBSTEPS, data.get("substeps", 2))
    check_limits(math.fsum(durations) + hold_s, control_period_s, substeps, limits)

    plant = _plant_parameters(data, base_dir)
    scenario = Scenario(
        name=name, waypoints=waypoints, segment_duration_s=durations, controller=controller, gains=gains,
        hold_s=hold_s, control_period_s=control_period_s, substeps=substeps, backend=backend,
        plant_params=plant, model_params=model_with_error(plant, model_error), model_error=model_error,
        limits=limits, source=dict(data), pipeline_periods=_rule(PIPELINE_PERIODS, data.get("pipeline_periods", 1)))
    try:
        scenario.trajectory()
    except TrajectoryError as exc:
        raise ScenarioError(f"waypoints: {exc}") from None
    allow = data.get("allow_rest_in_vc_band", False)
    if not isinstance(allow, bool):
        raise ScenarioError(f"allow_rest_in_vc_band: expected true or false, got {allow!r:.80}")
    try:
        in_band = check_rest_waypoints(scenario.plant_params, waypoints, gains.epsilon, allow)
    except WaypointBandError as exc:
        raise ScenarioError(f"waypoints: {exc}") from None
    object.__setattr__(scenario, "rest_waypoints_in_vc_band", in_band)
    return scenario


def load_scenario(spec: str | Path) -> Scenario:
    """``paper`` (built in) or the path of a scenario YAML (a regular file, yamlfile.MAX_YAML_BYTES at most)."""
    spec = str(spec)
    try:
        if spec in BUILTIN:
            text = (resources.files("fivebar_control") / "scenarios" / BUILTIN[spec]).read_text()
            return scenario_from_mapping(parse_yaml(text, f"scenario {spec}"), name=spec)
        path = Path(spec)
        data = read_yaml_file(path, "scenario")
    except YamlInputError as exc:
        message = str(exc)
        if "cannot read" in message:
            message += f"; give a YAML path or one of {sorted(BUILTIN)}"
        raise ScenarioError(message) from None
    return scenario_from_mapping(data, name=path.stem, base_dir=path.parent)
