"""Bags of actuated-only runs (``sensing: actuated_only``): joint_states carries q11, q21 only.

The RunRecord's five joints are the robot's, as in the headless run (fivebar_control.headless): from
``plant/truth`` (q11, q21, x, y and their rates), the passive angles and rates by the KKT formulation's
``joints`` - the plant's own ``FiveBarPlant.truth`` of the default backend, so the same numbers. Without
the truth they are the estimate (``estimator/joint_states``) and the summary is the estimate's
(:attr:`.reader.RunInfo.joint_source` says which).

Beside them, an :class:`fivebar_control.estimator.EstimationRecord` per joint_states sample: the estimate
from ``estimator/state`` (platform position and velocity, their covariance, tracked assembly mode,
ambiguity) and ``estimator/joint_states`` (q11, q21 and their rates), the truth from ``plant/truth``
(each matched by its stamp; a missing one holds the previous, counted in ``RunInfo.missing``);
estimation_summary gives it the headless run's keys. The estimator's crossings and ambiguous stops are
counted from the per-period mode and flag (exactly its counters: a flip changes the mode, a stop raises
the flag once); its direct-kinematics check failures are not in the per-period state and come from its
last ``diagnostics`` report (layout.ESTIMATOR_STATUS: every diagnostics_period_s of wall time and when an
ambiguous stop begins or ends), so a failure after that report is not counted.
"""
from __future__ import annotations

import typing

import numpy as np

from fivebar_msgs_py import layout
from fivebar_sim.dynamics import RedundantKKTFiveBar
from fivebar_sim.parameters import FiveBarParameters

from ..estimator import EstimationRecord
from .join import Matched, hold, index_by_stamp
from .summary import diagnostic_value, last_diagnostics

#: The truth's fields in the estimator's state order (estimator.STATE_FIELDS), then its assembly mode.
TRUTH = layout.TRUTH_FIELDS[:9]
#: The estimator/state fields of an EstimationRecord row: platform state, covariance, mode, ambiguity.
ESTIMATE = ("x_m", "y_m", "vx_mps", "vy_mps", *(f for f in layout.ESTIMATOR_FIELDS if f.startswith("cov_")),
            "assembly_mode", "ambiguous")


class ActuatedRun(typing.NamedTuple):
    joint_position: np.ndarray         # (n, 5) layout.JOINT_NAMES [rad]
    joint_velocity: np.ndarray         # (n, 5) [rad/s]
    joint_source: str                  # plant/truth or estimator/joint_states
    estimation: EstimationRecord | None
    missing: dict                      # topic -> rows without a matching message


def truth_joints(params: FiveBarParameters, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Five joint angles and rates (layout.JOINT_NAMES) from rows of (q11, q21, x, y, qd11, qd21, xd, yd)
    of the truth, as the plant computes them (RedundantKKTFiveBar.joints); NaN rows stay NaN."""
    dyn = RedundantKKTFiveBar(params)
    position, velocity = np.full((truth.shape[0], 5), np.nan), np.full((truth.shape[0], 5), np.nan)
    no_acceleration = (0.0, 0.0, 0.0, 0.0)
    for k in np.flatnonzero(np.isfinite(truth).all(axis=1)).tolist():
        position[k], velocity[k], *_ = dyn.joints(tuple(truth[k].tolist()), no_acceleration)
    return position, velocity


def _joint_states(data, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """(position, velocity (n, 5), rows without a message) of the estimator's JointState at ``stamps``:
    matched as float64, since the estimator stamps its output with the sample's stamp as the decoders
    give it (layout.array_stamp: a wall-clock stamp rounded to 256 ns)."""
    if data is None or "stamp_ns" not in data.fields or data.fields["stamp_ns"].size == 0 \
            or data.fields["position"].shape[1] != len(layout.JOINT_NAMES):
        nan = np.full((stamps.shape[0], len(layout.JOINT_NAMES)), np.nan)
        return nan, nan.copy(), int(stamps.shape[0])
    idx, ok = index_by_stamp(data.fields["stamp_ns"].astype(np.float64), stamps.astype(np.float64))
    return (hold(data.fields["position"][idx], ok, np.nan), hold(data.fields["velocity"][idx], ok, np.nan),
            int(stamps.shape[0] - np.count_nonzero(ok)))


def estimation_record(estimate: Matched, truth: Matched, joints: tuple[np.ndarray, np.ndarray], stamps: np.ndarray,
                      consistency_failures: int) -> EstimationRecord:
    """The run's EstimationRecord from the matched estimator/state and plant/truth rows and the estimated
    joints (module docstring)."""
    e, t = estimate.held(ESTIMATE, np.nan), truth.held(TRUTH, np.nan)
    q, qd = joints
    n = stamps.shape[0]
    mode, ambiguous = e[:, -2], e[:, -1] == 1.0
    tracked = mode[np.isfinite(mode)]
    rising = np.diff(np.concatenate([[False], ambiguous]).astype(np.int8)) > 0
    return EstimationRecord(
        time_s=stamps / 1e9,
        state=np.column_stack([q[:, 0], q[:, 1], e[:, 0], e[:, 1], qd[:, 0], qd[:, 1], e[:, 2], e[:, 3]]),
        platform_covariance=np.ascontiguousarray(e[:, 4:20]).reshape(n, 4, 4),
        assembly_mode=np.nan_to_num(mode).astype(int), ambiguous=ambiguous, truth_state=t[:, :8],
        truth_assembly_mode=np.nan_to_num(t[:, 8]).astype(int),
        crossings=int(np.count_nonzero(np.diff(tracked))), ambiguous_events=int(np.count_nonzero(rising)),
        consistency_failures=consistency_failures, matched=estimate.found & truth.found)


def actuated_run(topic: dict, stamps: np.ndarray, params: FiveBarParameters, diagnostics: list) -> ActuatedRun:
    """The five joints and the estimation record of an actuated-only bag (``topic``: layout name ->
    TopicData or None, as read_run has them; ``stamps``: the joint_states rows; ``params``: the plant's)."""
    keys = stamps.astype(np.float64)
    truth = Matched(topic[layout.PLANT_TRUTH], layout.TRUTH_FIELDS, "stamp_ns", keys)
    estimate = Matched(topic[layout.ESTIMATOR_STATE], layout.ESTIMATOR_FIELDS, "state_stamp_ns", keys)
    *joints, unmatched = _joint_states(topic[layout.ESTIMATED_JOINT_STATES], stamps)
    missing = {layout.PLANT_TRUTH: truth.missing, layout.ESTIMATOR_STATE: estimate.missing,
               layout.ESTIMATED_JOINT_STATES: unmatched}
    if truth.rows is None:
        return ActuatedRun(joints[0], joints[1], layout.ESTIMATED_JOINT_STATES, None, missing)
    position, velocity = truth_joints(params, truth.held(TRUTH[:8], np.nan))
    estimation = None
    if estimate.rows is not None:
        report = last_diagnostics(diagnostics, layout.ESTIMATOR_STATUS)
        failures = diagnostic_value(report.get("consistency_failures", "0"))
        estimation = estimation_record(estimate, truth, joints, stamps, failures if isinstance(failures, int) else 0)
    return ActuatedRun(position, velocity, layout.PLANT_TRUTH, estimation, missing)
