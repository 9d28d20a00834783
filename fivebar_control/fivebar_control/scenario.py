"""Scenario files: what the cell does in one run. Every error names the offending key.

Keys (SI units): waypoints (list of [x, y], the first is the start), segment_duration_s (number or
list), controller (multi | ctc); optional: name, epsilon, gains {ctc_kp, ctc_kd, vc_kp, vc_kd},
hold_s (rest at the last waypoint), control_period_s, substeps, backend (pinocchio | kkt),
parameters (path of a parameter YAML, default the nominal file), plant (nested parameter overrides of
the plant truth, e.g. {sensors: {joint_position_noise_std_rad: 1e-5}}), model_error {mass_scale,
inertia_scale, friction_scale} (the controller's model vs. the plant), seed (sensor noise),
allow_rest_in_vc_band (rest waypoints with 1/cond(A) < 2 eps + margin are refused unless this is true;
fivebar_control.workspace).
"""
from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import yaml

from fivebar_sim.dynamics import BACKENDS
from fivebar_sim.parameters import FiveBarParameters, ParameterError, load_parameters

from .multi import CONTROLLERS, ControlGains
from .trajectory import QuinticTrajectory, TrajectoryError
from .workspace import WaypointBandError, check_rest_waypoints

KNOWN_KEYS = {"name", "waypoints", "segment_duration_s", "controller", "epsilon", "gains", "hold_s",
              "control_period_s", "substeps", "backend", "parameters", "plant", "model_error", "seed",
              "allow_rest_in_vc_band"}
BUILTIN = {"paper": "paper.yaml"}


class ScenarioError(ValueError):
    """A scenario file or value that cannot be run; the message names the key."""


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    waypoints: tuple
    segment_duration_s: Any
    controller: str
    gains: ControlGains
    hold_s: float
    control_period_s: float
    substeps: int
    backend: str
    plant_params: FiveBarParameters
    model_params: FiveBarParameters
    source: Mapping[str, Any]
    #: Rest waypoints inside the VC band, run on purpose (allow_rest_in_vc_band; fivebar_control.workspace).
    rest_waypoints_in_vc_band: tuple = ()

    def trajectory(self) -> QuinticTrajectory:
        """The planned motion (built and validated once per scenario)."""
        cached = self.__dict__.get("_trajectory")
        if cached is None:
            cached = QuinticTrajectory(self.plant_params, self.waypoints, self.segment_duration_s)
            object.__setattr__(self, "_trajectory", cached)
        return cached

    def planned_crossings(self) -> int:
        cached = self.__dict__.get("_planned_crossings")
        if cached is None:
            cached = self.trajectory().planned_crossings()
            object.__setattr__(self, "_planned_crossings", cached)
        return cached

    @property
    def duration_s(self) -> float:
        return self.trajectory().end_time_s + self.hold_s

    def with_controller(self, controller: str) -> "Scenario":
        if controller not in CONTROLLERS:
            raise ScenarioError(f"controller: {controller!r} is not one of {list(CONTROLLERS)}")
        return dataclasses.replace(self, controller=controller,
                                   source={**self.source, "controller": controller})


def _positive(data, key, default, kind=float):
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ScenarioError(f"{key}: must be a positive number, got {value!r}")
    if kind is int:
        if int(value) != value:
            raise ScenarioError(f"{key}: must be an integer, got {value!r}")
        return int(value)
    return float(value)


def scenario_from_mapping(data: Mapping[str, Any], name: str = "scenario", base_dir: Path | None = None) -> Scenario:
    if not isinstance(data, Mapping):
        raise ScenarioError("scenario: expected a mapping of keys at the top level")
    unknown = set(data) - KNOWN_KEYS
    if unknown:
        raise ScenarioError(f"{sorted(unknown)[0]}: unknown scenario key (known: {sorted(KNOWN_KEYS)})")
    for key in ("waypoints", "segment_duration_s", "controller"):
        if key not in data:
            raise ScenarioError(f"{key}: missing (required keys: waypoints, segment_duration_s, controller)")
    controller = data["controller"]
    if controller not in CONTROLLERS:
        raise ScenarioError(f"controller: {controller!r} is not one of {list(CONTROLLERS)}")
    backend = data.get("backend", "pinocchio")
    if backend not in BACKENDS:
        raise ScenarioError(f"backend: {backend!r} is not one of {sorted(BACKENDS)}")
    gains_in = data.get("gains", {}) or {}
    if not isinstance(gains_in, Mapping):
        raise ScenarioError("gains: expected a mapping {ctc_kp, ctc_kd, vc_kp, vc_kd}")
    gain_fields = {f.name for f in dataclasses.fields(ControlGains)} - {"epsilon"}
    for key in gains_in:
        if key not in gain_fields:
            raise ScenarioError(f"gains.{key}: unknown gain (known: {sorted(gain_fields)})")
    defaults = ControlGains()
    gains = {k: _positive({k: gains_in.get(k, getattr(defaults, k))}, k, None) for k in gain_fields}
    epsilon = _positive(data, "epsilon", defaults.epsilon)
    if epsilon >= 0.5:
        raise ScenarioError(f"epsilon: must be < 0.5 (1/cond(A) <= 1), got {epsilon}")
    try:
        param_path = data.get("parameters")
        if param_path is not None:
            param_path = Path(param_path)
            if not param_path.is_absolute() and base_dir is not None:
                param_path = base_dir / param_path
        plant_over = data.get("plant") or {}
        if not isinstance(plant_over, Mapping):
            raise ScenarioError("plant: expected nested parameter overrides")
        seed = data.get("seed")
        if seed is not None:
            plant_over = {**plant_over, "sensors": {**plant_over.get("sensors", {}), "seed": seed}}
        plant = load_parameters(param_path, plant_over)
        err = data.get("model_error") or {}
        if not isinstance(err, Mapping):
            raise ScenarioError("model_error: expected {mass_scale, inertia_scale, friction_scale}")
        for key in err:
            if key not in ("mass_scale", "inertia_scale", "friction_scale"):
                raise ScenarioError(f"model_error.{key}: unknown (mass_scale, inertia_scale, friction_scale)")
        model = plant.with_model_error(**err) if err else plant
    except ParameterError as exc:
        raise ScenarioError(f"parameters: {exc}") from None
    scenario = Scenario(
        name=str(data.get("name", name)), waypoints=tuple(tuple(p) if isinstance(p, (list, tuple)) else p
                                                          for p in data["waypoints"]),
        segment_duration_s=data["segment_duration_s"], controller=controller,
        gains=ControlGains(epsilon=epsilon, **gains), hold_s=float(_positive(data, "hold_s", 0.3)),
        control_period_s=_positive(data, "control_period_s", 1e-3),
        substeps=_positive(data, "substeps", 2, int), backend=backend, plant_params=plant,
        model_params=model, source=dict(data))
    try:
        scenario.trajectory()
    except TrajectoryError as exc:
        raise ScenarioError(f"waypoints: {exc}") from None
    allow = data.get("allow_rest_in_vc_band", False)
    if not isinstance(allow, bool):
        raise ScenarioError(f"allow_rest_in_vc_band: expected true or false, got {allow!r:.80}")
    try:
        in_band = check_rest_waypoints(scenario.plant_params, scenario.waypoints, epsilon, allow)
    except WaypointBandError as exc:
        raise ScenarioError(f"waypoints: {exc}") from None
    object.__setattr__(scenario, "rest_waypoints_in_vc_band", in_band)
    return scenario


def load_scenario(spec: str | Path) -> Scenario:
    """``paper`` (built in) or the path of a scenario YAML."""
    spec = str(spec)
    if spec in BUILTIN:
        text = (resources.files("fivebar_control") / "scenarios" / BUILTIN[spec]).read_text()
        return scenario_from_mapping(yaml.safe_load(text), name=spec)
    path = Path(spec)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ScenarioError(f"scenario {spec!r}: cannot read it ({exc.strerror}); "
                            f"give a YAML path or one of {sorted(BUILTIN)}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"scenario {spec}: not valid YAML: {exc}") from None
    return scenario_from_mapping(data, name=path.stem, base_dir=path.parent)
