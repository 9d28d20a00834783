"""Wiring shared by the control nodes: the scenario parameter, state samples and stamp joins."""
from __future__ import annotations

import functools
import os

from fivebar_msgs_py.node_tools import ParameterRefused, ParameterSpec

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
