"""Wiring shared by every node of the cell (plant and controllers alike): validated parameters with
descriptors, the executor choice and a spin loop that ends cleanly on SIGINT/SIGTERM.

rclpy 7.1.6's EventsExecutor hangs in ``spin()`` (measured here, docs/measured-here); a loop of
``spin_once(timeout_sec=...)`` works and exits on signals, so that is the only way nodes are spun.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any, Callable, Iterable, Sequence

import rclpy
import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

EXECUTORS = ("events", "single")


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One node parameter: default, unit-bearing description, bounds, choices, read-only flag."""

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple | None = None
    read_only: bool = False
    check: Callable[[Any], str | None] | None = None  # extra rule: returns a reason or None

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is refused, or None."""
        if isinstance(self.default, bool) != isinstance(value, bool):
            return f"expected {type(self.default).__name__}, got {value!r}"
        if isinstance(self.default, (int, float)) and not isinstance(self.default, bool):
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                return f"expected a number, got {value!r}"
            if not math.isfinite(value):
                return f"must be finite, got {value!r}"
            if self.minimum is not None and value < self.minimum:
                return f"must be >= {self.minimum}, got {value!r}"
            if self.maximum is not None and value > self.maximum:
                return f"must be <= {self.maximum}, got {value!r}"
        if self.choices is not None and value not in self.choices:
            return f"must be one of {list(self.choices)}, got {value!r}"
        return self.check(value) if self.check else None

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.choices is not None:
            d.additional_constraints = f"one of {list(self.choices)}"
        lo = -sys.float_info.max if self.minimum is None else self.minimum
        hi = sys.float_info.max if self.maximum is None else self.maximum
        if isinstance(self.default, float) and (self.minimum is not None or self.maximum is not None):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        elif isinstance(self.default, int) and not isinstance(self.default, bool) and (
                self.minimum is not None or self.maximum is not None):
            d.integer_range = [IntegerRange(from_value=int(max(lo, -2 ** 63)), to_value=int(min(hi, 2 ** 63 - 1)),
                                            step=0)]
        return d


def yaml_mapping_problem(text: str) -> str | None:
    """ParameterSpec check for a string parameter holding a YAML mapping ('' allowed)."""
    if not text:
        return None
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        return f"not valid YAML: {exc}"
    return None if isinstance(value, dict) else "must be a YAML mapping (key: value)"


class ParameterRefused(ValueError):
    """A start-up parameter value that the node refuses; the message names it and says why."""


def declare_parameters(node: Node, specs: Sequence[ParameterSpec],
                       on_change: Callable[[str, Any], None] | None = None) -> dict[str, Any]:
    """Declare and validate ``specs``; later changes are validated the same way and, once accepted,
    passed to ``on_change(name, value)``. Returns the start-up values."""
    by_name = {s.name: s for s in specs}
    values = {}
    for spec in specs:
        try:
            value = node.declare_parameter(spec.name, spec.default, spec.descriptor()).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            raise ParameterRefused(f"{node.get_name()}: parameter {spec.name!r} refused: {exc}") from None
        reason = spec.problem(value)
        if reason:
            raise ParameterRefused(f"{node.get_name()}: parameter {spec.name!r} refused: {reason}")
        values[spec.name] = value

    def validate(params) -> SetParametersResult:
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue
            reason = spec.problem(p.value)
            if reason:
                node.get_logger().warning(f"parameter {p.name!r} refused: {reason}")
                return SetParametersResult(successful=False, reason=f"{p.name}: {reason}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(validate)
    if on_change is not None:
        node.add_post_set_parameters_callback(
            lambda params: [on_change(p.name, p.value) for p in params if p.name in by_name])
    return values


def make_executor(kind: str = "events", context=None):
    """EventsExecutor (fast; spin only with spin_once(timeout)) or SingleThreadedExecutor."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor must be one of {EXECUTORS}, got {kind!r}")


def spin_until(executor, context, done: Callable[[], bool] = lambda: False, timeout_s: float = 0.05) -> None:
    """spin_once in a loop until ``done()`` or the context shuts down (SIGINT/SIGTERM)."""
    while context.ok() and not done():
        executor.spin_once(timeout_sec=timeout_s)


def run_nodes(factories: Iterable[Callable[[], Node]], args: list[str] | None = None,
              executor: str = "events") -> int:
    """Console-script main: init, build the nodes, spin until shutdown, clean up. Returns an exit code."""
    rclpy.init(args=args)
    context = rclpy.get_default_context()
    nodes = []
    try:
        nodes = [f() for f in factories]
        ex = make_executor(executor, context)
        for n in nodes:
            ex.add_node(n)
        spin_until(ex, context)
        return 0
    except ParameterRefused as exc:
        print(exc, file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
