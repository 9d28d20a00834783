"""Wiring shared by the control nodes: the scenario parameter, state samples and stamp joins."""
from __future__ import annotations

import functools
import os

from fivebar_msgs_py import layout, qos, wire
from fivebar_msgs_py.node_tools import InputGuard, ParameterRefused, ParameterSpec
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..scenario import Scenario, ScenarioError, load_scenario


@functools.lru_cache(maxsize=16)
def _load(spec: str, mtime_ns: int) -> Scenario:
    return load_scenario(spec)


def cached_scenario(spec: str) -> Scenario:
    """load_scenario, once per file version (the nodes of a one-process cell share it)."""
    try:
        mtime = os.stat(spec).st_mtime_ns
    except OSError:
        mtime = 0  # a built-in name, or a missing file that load_scenario will report
    return _load(spec, mtime)


def _scenario_problem(spec: str) -> str | None:
    try:
        cached_scenario(spec)
    except ScenarioError as exc:
        return str(exc)
    return None


SCENARIO_PARAMETER = ParameterSpec(
    "scenario", "paper", "scenario: 'paper' or a YAML file (waypoints, gains, epsilon, model error)",
    read_only=True, check=_scenario_problem)


def node_scenario(values: dict) -> Scenario:
    try:
        return cached_scenario(values["scenario"])
    except ScenarioError as exc:  # pragma: no cover - refused by the parameter check first
        raise ParameterRefused(str(exc)) from None


class StampJoin:
    """Collects the parts of one state sample that arrive on different topics (keyed by the sample's
    stamp in ns) and hands them over once complete. Older incomplete samples are dropped and counted."""

    def __init__(self, keys: tuple[str, ...], capacity: int = 64):
        self.keys = keys
        self.capacity = capacity
        self.pending: dict[int, dict] = {}
        self.dropped = 0

    def add(self, stamp_ns: int, key: str, value) -> dict | None:
        parts = self.pending.setdefault(stamp_ns, {})
        parts[key] = value
        if len(parts) < len(self.keys):
            if len(self.pending) > self.capacity:
                oldest = min(self.pending)
                del self.pending[oldest]
                self.dropped += 1
            return None
        del self.pending[stamp_ns]
        for old in [s for s in self.pending if s < stamp_ns]:
            del self.pending[old]
            self.dropped += 1
        return parts


class SampleJoinNode(Node):
    """A node that acts once per state sample, when joint_states and its other inputs of the same stamp
    have all arrived. Subclasses subscribe through ``self.inputs`` (:class:`InputGuard`), call
    ``offer(stamp, key, value)`` from their handlers and implement ``on_sample(stamp, parts)``; a sample
    that cannot be decoded or evaluated is refused, counted per reason, reported on `diagnostics` and
    produces no output. The per-period topics are taken and sent serialized (:mod:`fivebar_msgs_py.wire`)."""

    def __init__(self, name: str, keys: tuple[str, ...], **kwargs):
        super().__init__(name, **kwargs)
        self.join = StampJoin(keys)
        self.inputs = InputGuard(self)
        self.inputs.subscribe(JointState, layout.JOINT_STATES, self._on_state, qos.STREAM)

    def offer(self, stamp: int, key: str, value) -> None:
        parts = self.join.add(stamp, key, value)
        if parts is not None:
            self.on_sample(stamp, parts)

    def on_sample(self, stamp: int, parts: dict) -> None:
        raise NotImplementedError

    def _on_state(self, data: bytes) -> None:
        stamp, position, velocity, _ = wire.decode_joint_state(data)
        self.offer(stamp, "state", (position, velocity))
