"""The plant: closed-chain dynamics integrated over a control period, actuators and sensors.

The torque command is held during the period (zero-order hold), saturated at the actuator limit and
opposed by friction; the integrator takes ``substeps`` RK4 steps, then projects onto the loop constraints. Sensors: quantised (and optionally noisy) joint encoders on all five joints, the applied
torques, and an IMU at A13 on chain 1's distal link (specific force in the sensor frame, incl. gravity).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from fivebar_msgs_py.layout import JOINT_NAMES

from .dynamics import make_dynamics, rk4_step
from .kinematics import assembly_mode
from .parameters import FiveBarParameters

#: Order of the five joints in every measurement array (actuated first).
JOINT_ORDER = JOINT_NAMES


class CommandError(ValueError):
    """A torque command that must not reach the actuators (wrong size or non-finite)."""


def validate_torque_command(command) -> tuple[float, float]:
    """Return (tau1, tau2) [N m] or raise :class:`CommandError` with the reason."""
    if type(command) is tuple and len(command) == 2 and type(command[0]) is float and type(command[1]) is float:
        if math.isfinite(command[0]) and math.isfinite(command[1]):
            return command
    try:
        raw = np.asarray(command)
        if raw.dtype.kind not in "iuf":  # strings, booleans, None, objects: not a torque in N m
            raise TypeError(f"elements of type {raw.dtype} in {command!r}")
        values = raw.astype(float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CommandError(f"torque command is not numeric: {exc}") from exc
    if values.size != 2:
        raise CommandError(f"torque command must have 2 values (q11, q21), got {values.size}")
    if not np.all(np.isfinite(values)):
        raise CommandError(f"torque command has a non-finite value: {values.tolist()}")
    return float(values[0]), float(values[1])


@dataclasses.dataclass
class JointMeasurement:
    """Encoder readings in :data:`JOINT_ORDER` [rad, rad/s] and applied actuator torques [N m]."""

    stamp_s: float
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray  # torque applied during the period that ended at stamp_s (q11, q21)


@dataclasses.dataclass
class ImuMeasurement:
    """Specific force [m/s^2] and angular rate [rad/s] in the IMU frame (z up)."""

    stamp_s: float
    linear_acceleration: np.ndarray
    angular_velocity: np.ndarray


@dataclasses.dataclass
class PlantTruth:
    """Noise-free state at the current time, for tests and metrics."""

    stamp_s: float
    joint_position: tuple
    joint_velocity: tuple
    platform_position: tuple
    platform_velocity: tuple
    platform_acceleration: tuple
    assembly_mode: int


class FiveBarPlant:
    """Emulated DexTAR-like five-bar: ``step(command)`` advances one control period."""

    def __init__(self, params: FiveBarParameters, start_position_m=(0.0, 0.15), *,
                 control_period_s: float = 1e-3, substeps: int = 2, backend: str = "pinocchio",
                 start_velocity_mps=(0.0, 0.0)):
        if not (math.isfinite(control_period_s) and control_period_s > 0.0):
            raise ValueError(f"control_period_s must be a positive number, got {control_period_s!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.params = params
        self.dt = float(control_period_s)
        self.substeps = int(substeps)
        self.dyn = make_dynamics(params, backend)
        self.y = self.dyn.state_from_platform(*start_position_m, *start_velocity_mps)
        self.step_count = 0
        self.applied = (0.0, 0.0)
        self.saturated_steps = 0
        self.rng = np.random.default_rng(params.seed)
        self._noise, self._noise_at = np.empty(0), 0
        self._ydd = self.dyn.acceleration(self.y, self.applied)

    @property
    def time_s(self) -> float:
        return self.step_count * self.dt

    def saturate(self, tau: tuple[float, float]) -> tuple[tuple[float, float], bool]:
        lim = self.params.torque_limit_Nm
        sat = (min(max(tau[0], -lim[0]), lim[0]), min(max(tau[1], -lim[1]), lim[1]))
        return sat, sat != tau

    def step(self, command) -> None:
        """Apply a torque command [N m] (q11, q21) for one control period. Invalid commands raise."""
        tau, saturated = self.saturate(validate_torque_command(command))
        self.saturated_steps += saturated
        h = self.dt / self.substeps
        y = self.y
        for _ in range(self.substeps):
            y = rk4_step(self.dyn, y, tau, h)
        self.y = y = self.dyn.project(y)
        self.applied = tau
        self.step_count += 1
        # acceleration at the end of the period, under the torque that was held during it
        self._ydd = self.dyn.acceleration(y, tau)

    def truth(self) -> PlantTruth:
        pos, vel, x, xd, xdd = self.dyn.joints(self.y, self._ydd)
        return PlantTruth(self.time_s, pos, vel, x, xd, xdd, assembly_mode(pos[4]))

    def _normal(self, std: float, size: int) -> np.ndarray:
        """Gaussian noise drawn from a pre-filled block (one generator call per 4096 samples)."""
        if self._noise_at + size > self._noise.size:
            self._noise, self._noise_at = self.rng.standard_normal(4096), 0
        out = self._noise[self._noise_at:self._noise_at + size] * std
        self._noise_at += size
        return out

    def _quantise(self, values: list, resolution: float, noise_std: float) -> np.ndarray:
        if noise_std > 0.0:
            noise = self._normal(noise_std, len(values))
            values = [v + n for v, n in zip(values, noise.tolist())]
        if resolution > 0.0:
            values = [round(v / resolution) * resolution for v in values]
        return np.array(values)

    def measure(self) -> tuple[JointMeasurement, ImuMeasurement]:
        """Sensor readings at the current time (one encoder/IMU sample)."""
        p = self.params
        pos, vel, _, _, xdd = self.dyn.joints(self.y, self._ydd)
        joints = JointMeasurement(
            self.time_s,
            self._quantise(pos, p.encoder_resolution_rad, p.joint_position_noise_std_rad),
            self._quantise(vel, p.velocity_resolution_rad_s, p.joint_velocity_noise_std_rad_s),
            np.array(self.applied))
        # IMU at A13 on chain 1's distal link: frame rotated by theta1 = q11 + q12 about z
        theta, omega = pos[0] + pos[2], vel[0] + vel[2]
        c, s = math.cos(theta), math.sin(theta)
        accel = np.array([c * xdd[0] + s * xdd[1], -s * xdd[0] + c * xdd[1], p.gravity_mps2])
        gyro = np.array([0.0, 0.0, omega])
        if p.imu_accel_noise_std_mps2 > 0.0:
            accel += self._normal(p.imu_accel_noise_std_mps2, 3)
        if p.imu_gyro_noise_std_rad_s > 0.0:
            gyro += self._normal(p.imu_gyro_noise_std_rad_s, 3)
        return joints, ImuMeasurement(self.time_s, accel, gyro)
