"""The run a bag describes: its scenario and parameters, the live summary's dict, loop statistics.

:func:`run_summary` gives ``{"scenario", "mode", **metrics.summarize(...)}`` - the keys of the live
`fivebar cell` summary, with an actuated-only run's estimation keys (:func:`estimation_keys`, those of
`fivebar sim`) - then ``loop``: the plant's own loop figures as its last diagnostics report
gives them (every key, values parsed back to numbers and flags), and for a real-time bag
``loop_recorded``: the loop statistics computed from the bag's messages (:func:`loop_statistics`).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fivebar_msgs_py.layout import PLANT_STATUS
from fivebar_sim.loop import loop_summary
from fivebar_sim.parameters import FiveBarParameters

from ..metrics import RunRecord, summarize
from .reader import BagError, RunInfo, run_parameters, run_scenario

#: Period of the cell when the bag does not say [s].
DEFAULT_PERIOD_S = 1e-3


def planned_crossings(info: RunInfo, params: FiveBarParameters) -> tuple[int | None, str]:
    """Type 2 crossings of the plan: from planned_path waypoints, else from the metadata scenario."""
    from ..trajectory import QuinticTrajectory, TrajectoryError
    wps = info.planned_waypoints
    if wps and len(wps) >= 2:
        try:
            return QuinticTrajectory(params, wps, 1.0).planned_crossings(), "planned_path"
        except TrajectoryError as exc:
            raise BagError(f"{info.path}: the planned_path of the bag is not a plan: {exc}") from None
    scenario = run_scenario(info)
    if scenario is not None:
        return scenario.planned_crossings(), "metadata scenario"
    return None, "unknown"


def is_realtime(info: RunInfo) -> bool:
    return info.mode == "realtime"


def control_period_s(info: RunInfo) -> float:
    scenario = run_scenario(info)
    return scenario.control_period_s if scenario is not None else DEFAULT_PERIOD_S


def _percentiles(v: np.ndarray, key: str) -> dict:
    if v.size == 0:
        return {f"{key}_p50_s": math.nan, f"{key}_p99_s": math.nan, f"{key}_max_s": math.nan}
    p50, p99 = np.percentile(v, [50, 99])
    return {f"{key}_p50_s": float(p50), f"{key}_p99_s": float(p99), f"{key}_max_s": float(v.max())}


def longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of True in ``flags``."""
    if not flags.any():
        return 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(np.int8), [0]])))
    return int((edges[1::2] - edges[::2]).max())


def answer_latencies(stamp_ns: np.ndarray, answers_log_ns: np.ndarray, answers_stamp_ns: np.ndarray):
    """(stamp answered [ns] and latency [s] of every answer to a known sample, late ones included;
    first answer time per sample [ns], -1 where none). Answers name their sample by
    :func:`fivebar_msgs_py.layout.array_stamp` of its stamp (a float64: 256 ns grid for wall clock)."""
    keys = stamp_ns.astype(np.float64).astype(np.int64)     # the stamps as they travel in arrays
    order = np.argsort(keys)
    pos = np.clip(np.searchsorted(keys[order], answers_stamp_ns), 0, max(keys.size - 1, 0))
    known = (answers_stamp_ns >= 0) & (keys.size > 0)
    if keys.size:
        known &= keys[order][pos] == answers_stamp_ns
    sample = order[pos[known]]
    answered = stamp_ns[sample]
    latency = (answers_log_ns[known] - answered) * 1e-9
    first = np.full(stamp_ns.size, np.iinfo(np.int64).max, np.int64)
    np.minimum.at(first, sample, answers_log_ns[known])
    return answered, latency, np.where(first == np.iinfo(np.int64).max, -1, first)


def loop_statistics(info: RunInfo, period_s: float, pipeline_periods: int = 1) -> dict:
    """Deadlines and latencies of a real-time bag, from its messages (receive times of the recorder).

    Sample k (stamp s_k, wall clock) meets its deadline when a command answering it (state_stamp_ns
    = s_k) is logged by ``s_k + pipeline_periods * period_s``; the last ``pipeline_periods`` samples
    have no deadline in the bag. Latency: log time of every answer minus the stamp it answers, late
    answers included. Jitter: |period between consecutive samples - period_s|. Keys of the plant's
    diagnostics under ``loop.`` and the watchdog counters are added as the last report gives them."""
    a = info.arrays
    _, latency, first = answer_latencies(a.stamp_ns, a.answers_log_time_ns, a.answers_state_stamp_ns)
    d = int(pipeline_periods)
    due = a.stamp_ns + int(round(d * period_s * 1e9))
    missed = (first < 0) | (first > due)
    missed = missed[:max(missed.size - d, 0)]
    deadlines = int(missed.size)
    out = {"deadlines": deadlines, "missed_deadlines": int(np.count_nonzero(missed)),
           "deadline_met_fraction": 1.0 - np.count_nonzero(missed) / deadlines if deadlines else math.nan,
           "answers": int(latency.size), **_percentiles(latency, "latency"),
           **_percentiles(np.abs(np.diff(a.stamp_ns) * 1e-9 - period_s), "jitter"),
           "longest_miss_run": longest_run(missed)}
    out.update({k: v for k, v in plant_loop(info).items() if k.startswith("watchdog_")})
    return out


def diagnostic_value(text: str):
    """A diagnostics KeyValue string back to the int, float or flag it was (else the text)."""
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def plant_loop(info: RunInfo) -> dict:
    """The loop figures (fivebar_sim.loop.loop_summary) of the plant's last diagnostics report, values
    parsed ({} when the bag has none): the live summary's ``loop``, as the bag saw it."""
    return loop_summary({k: diagnostic_value(v) for k, v in last_diagnostics(info.diagnostics).items()})


def last_diagnostics(diagnostics, name: str = PLANT_STATUS) -> dict:
    """key -> value of the last status ``name`` (the plant's) in the bag's diagnostics; other nodes
    report there too (refused inputs, the recorder's matches)."""
    for _, statuses in reversed(diagnostics or ()):
        for st in statuses:
            if st["name"] == name:
                return dict(st["values"])
    return {}


def flat_items(summary: dict, prefix: str = ""):
    """(key, value) of a summary, nested mappings as ``key.sub``."""
    for key, value in summary.items():
        if isinstance(value, dict):
            yield from flat_items(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def estimation_keys(info: RunInfo, model: FiveBarParameters) -> dict:
    """An actuated-only run's estimation summary (estimator.estimation_summary: the keys `fivebar sim` adds;
    ``model``: the controller's, as there), {} for a bag without the estimate and the truth."""
    if info.estimation is None:
        return {}
    from ..estimator import estimation_summary
    return estimation_summary(info.estimation, model)


def run_summary(record: RunRecord, info: RunInfo, params: FiveBarParameters | None = None) -> dict:
    """The live (`fivebar cell`) summary's dict for a bag: {"scenario", "mode", **summarize(...)}, the
    estimation keys of an actuated-only run, then the loop statistics for a real-time bag."""
    if params is None:
        params, _ = run_parameters(info)
    crossings, _ = planned_crossings(info, params)
    name = info.scenario_name or Path(info.path or "bag").stem
    scenario = run_scenario(info)
    out = {"scenario": name, "mode": info.mode or "unknown",
           **summarize(record, params, crossings if crossings is not None else 0, info.controller or "unknown"),
           **estimation_keys(info, scenario.model_params if scenario is not None else params)}
    if scenario is not None:
        out.update(scenario.summary_notes())
    loop = plant_loop(info)
    if loop:
        out["loop"] = loop
    if is_realtime(info):
        out["loop_recorded"] = loop_statistics(info, control_period_s(info),
                                               scenario.pipeline_periods if scenario else 1)
    return out
