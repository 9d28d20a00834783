"""A scenario as each node's own typed ROS parameters: the one place that maps a Scenario to parameters.

    scenario_parameters(scenario) -> {node name: {parameter: value}}

The controllers, the supervisor and the trajectory generator get the controller's model as
``model.<section>.<key>`` (the nested layout of FiveBarParameters.to_mapping, e.g.
``model.dynamics.platform_mass_kg``) plus ``model_error.<mass_scale|inertia_scale|friction_scale>``;
the plant gets its truth. `fivebar cell`, cell.launch.py and docker/cell_params.py add the run's own
parameters (mode, bag) in fivebar_control.cell.node_parameters. ROS-free: nothing here imports rclpy.
"""
from __future__ import annotations

from typing import Any, Mapping

import yaml

from fivebar_sim.parameters import FiveBarParameters

from .scenario import MODEL_ERROR_KEYS, Scenario

MODEL_PREFIX = "model"
MODEL_ERROR_PREFIX = "model_error"


def flatten(mapping: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """Nested mapping -> {"prefix.a.b": value}; sequences become lists (ROS array parameters)."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}.{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name))
        elif isinstance(value, (list, tuple)):
            out[name] = list(value)
        else:
            out[name] = value
    return out


def nest(values: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """Inverse of :func:`flatten` for the names under ``prefix.`` (array values become lists)."""
    out: dict[str, Any] = {}
    for name, value in values.items():
        if not name.startswith(prefix + "."):
            continue
        *path, last = name[len(prefix) + 1:].split(".")
        node = out
        for part in path:
            node = node.setdefault(part, {})
        node[last] = value if isinstance(value, (str, bool, int, float)) else list(value)
    return out


def model_parameters(base: FiveBarParameters, model_error: Mapping[str, float]) -> dict[str, Any]:
    """``model.*`` (the parameters the controller's model starts from) and ``model_error.*``."""
    return {**flatten(base.to_mapping(), MODEL_PREFIX),
            **{f"{MODEL_ERROR_PREFIX}.{k}": float(model_error.get(k, 1.0)) for k in MODEL_ERROR_KEYS}}


def scenario_parameters(scenario: Scenario) -> dict[str, dict[str, Any]]:
    """Every node's parameters that come from the scenario (ROS parameter names and typed values)."""
    model = model_parameters(scenario.plant_params, scenario.model_error)
    g = scenario.gains
    return {
        "plant": {
            "control_period_s": scenario.control_period_s,
            "substeps": scenario.substeps,
            "backend": scenario.backend,
            # the complete plant truth, so the node builds exactly the scenario's parameters
            "plant_overrides_yaml": yaml.safe_dump(scenario.plant_params.to_mapping()),
            "start_x_m": float(scenario.waypoints[0][0]),
            "start_y_m": float(scenario.waypoints[0][1]),
            "stop_time_s": scenario.duration_s,
        },
        "trajectory_generator": {
            "waypoints": [float(c) for p in scenario.waypoints for c in p],
            # one value when every segment lasts the same (the node then takes it for any waypoints)
            "segment_duration_s": (list(scenario.segment_duration_s)
                                   if len(set(scenario.segment_duration_s)) > 1 else [scenario.segment_duration_s[0]]),
            "epsilon": g.epsilon,
            "control_period_s": scenario.control_period_s,
            "stop_time_s": scenario.duration_s,
            **model,
        },
        "ctc_controller": {"kp": g.ctc_kp, "kd": g.ctc_kd, **model},
        "vc_controller": {"kp": g.vc_kp, "kd": g.vc_kd, **model},
        "supervisor": {"epsilon": g.epsilon, "controller": scenario.controller, **model},
    }
