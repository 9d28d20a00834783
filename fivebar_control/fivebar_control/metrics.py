"""Run records and the JSON summary shared by `fivebar sim`, `fivebar cell` and `fivebar analyze`.

A :class:`RunRecord` has one row per control period k: the sensor sample at t_k, the desired motion at
t_k, and the torque command computed from that sample (held over [t_k, t_k+1)). The summary is a pure
function of the record, so a bag read back gives the numbers of the live run.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from fivebar_sim.kinematics import FiveBarKinematics, inverse_condition_number
from fivebar_sim.parameters import FiveBarParameters

#: |sin q13| beyond which the assembly mode is counted as changed (hysteresis against sensor noise).
ASSEMBLY_MODE_HYSTERESIS = 0.02
#: Final tracking error below which a run can succeed [m].
FINAL_ERROR_LIMIT_M = 1e-3


@dataclasses.dataclass
class RunRecord:
    time_s: np.ndarray               # (N,)
    joint_position: np.ndarray       # (N, 5) layout.JOINT_NAMES order [rad]
    joint_velocity: np.ndarray       # (N, 5) [rad/s]
    applied_torque: np.ndarray       # (N, 2) torque applied during the period ending at t_k [N m]
    command: np.ndarray              # (N, 2) torque commanded from the sample at t_k [N m]
    imu_acceleration: np.ndarray     # (N, 3) specific force, IMU frame [m/s^2]
    desired_position: np.ndarray     # (N, 2) [m]
    desired_velocity: np.ndarray     # (N, 2) [m/s]
    desired_acceleration: np.ndarray # (N, 2) [m/s^2]
    sigma: np.ndarray                # (N,) supervisor weight of the VC law

    def __len__(self) -> int:
        return int(self.time_s.shape[0])


def platform_positions(kin: FiveBarKinematics, joint_position: np.ndarray) -> np.ndarray:
    """Platform (x, y) per sample [m] from both serial chains, averaged (as ControlModel.state): (N, 2)."""
    q11, q21, q12, q22 = (joint_position[:, i] for i in range(4))
    x, y, _, _, _ = kin.platform_from_chains(q11, q12, q21, q22)
    return np.column_stack([x, y])


def inverse_condition_numbers(kin: FiveBarKinematics, joint_position: np.ndarray) -> np.ndarray:
    """1/cond(A) per sample of a run (N,): eq. 1's A at the encoders' platform position, vectorised
    (the same functions as the controllers' ControlModel.terms and Supervisor.assess)."""
    q11, q21, q12, q22 = (joint_position[:, i] for i in range(4))
    x, y, _, _, _ = kin.platform_from_chains(q11, q12, q21, q22)
    a11, a12, a21, a22, *_ = kin.constraint_terms(x, y, q11, q21)
    return inverse_condition_number(a11, a12, a21, a22)


def assembly_modes(joint_position: np.ndarray, hysteresis: float = ASSEMBLY_MODE_HYSTERESIS) -> np.ndarray:
    """Assembly mode per sample (+1: sin q13 > 0) with hysteresis on sin q13."""
    s = np.sin(joint_position[:, 4])
    modes = np.empty(s.shape[0], dtype=int)
    mode = 1 if s.size == 0 or s[0] >= 0.0 else -1
    for k, value in enumerate(s):
        if mode > 0 and value < -hysteresis:
            mode = -1
        elif mode < 0 and value > hysteresis:
            mode = 1
        modes[k] = mode
    return modes


def summarize(record: RunRecord, params: FiveBarParameters, crossings_planned: int,
              controller: str) -> dict:
    """The run summary (keys documented in the README)."""
    kin = FiveBarKinematics(params)
    n = len(record)
    finite = all(bool(np.all(np.isfinite(a))) for a in (record.command, record.joint_position,
                                                            record.joint_velocity, record.applied_torque))
    modes = assembly_modes(record.joint_position)
    x = platform_positions(kin, record.joint_position)
    err = np.hypot(*(x - record.desired_position).T)
    limit = np.asarray(params.torque_limit_Nm)
    cmd = record.command
    steps = np.abs(np.diff(cmd, axis=0)) if n > 1 else np.zeros((1, 2))
    accel_mag = np.hypot(record.imu_acceleration[:, 0], record.imu_acceleration[:, 1])
    accel_err = accel_mag - np.hypot(*record.desired_acceleration.T)
    crossings_done = int(np.count_nonzero(np.diff(modes)))
    saturated = int(np.count_nonzero(np.any(np.abs(cmd) > limit, axis=1)))
    final_error = float(err[-1]) if n else math.nan
    summary = {
        "controller": controller,
        "duration_s": float(record.time_s[-1] - record.time_s[0]) if n else 0.0,
        "periods": n,
        "crossings_planned": int(crossings_planned),
        "crossings_done": crossings_done,
        "max_abs_torque_Nm": float(np.max(np.abs(cmd))) if n else 0.0,
        "max_abs_applied_torque_Nm": float(np.max(np.abs(record.applied_torque))) if n else 0.0,
        "max_torque_step_Nm": float(np.max(steps)) if n else 0.0,
        "saturated_periods": saturated,
        "rms_tracking_error_m": float(np.sqrt(np.mean(err ** 2))) if n else math.nan,
        "max_tracking_error_m": float(np.max(err)) if n else math.nan,
        "final_tracking_error_m": final_error,
        "rms_accel_magnitude_error_mps2": float(np.sqrt(np.mean(accel_err ** 2))) if n else math.nan,
        "min_inverse_condition": float(np.min(inverse_condition_numbers(kin, record.joint_position))) if n else math.nan,
        "vc_active_fraction": float(np.mean(record.sigma > 0.0)) if n else 0.0,
        "all_finite": finite,
    }
    summary["success"] = bool(finite and n > 0 and crossings_done == crossings_planned and saturated == 0
                              and final_error < FINAL_ERROR_LIMIT_M)
    return summary
