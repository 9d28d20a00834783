"""The plant: closed-chain dynamics integrated over a control period, actuators and sensors.

The torque command is held during the period (zero-order hold), saturated at the actuator limit, with
optional drive noise (actuators.torque_noise_std_Nm, drawn once per period, the sum saturated again),
and opposed by friction (identified + unmodelled, FiveBarParameters.plant_friction); the integrator takes
``substeps`` RK4 steps, then projects onto the loop constraints. Sensors: quantised (and optionally
noisy) joint encoders on all five joints, or on the actuated q11, q21 only (sensors.sensing), velocities
read directly or as encoder differences (sensors.velocity_measurement), the applied torques, and an IMU
at A13 on chain 1's distal link (specific force in the sensor frame, incl. gravity; bias and a
first-order low-pass of bandwidth sensors.imu_bandwidth_hz, then white noise). Measurement arrays are in
layout.JOINT_NAMES order (its first two entries with actuated_only). :meth:`FiveBarPlant.truth` is the
noise-free state, for analysis only.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .command import validate_torque_command
from .dynamics import DEFAULT_BACKEND, make_dynamics
from .kinematics import assembly_mode, wrap_angle
from .parameters import FiveBarParameters

#: Gaussian samples drawn per generator call.
NOISE_BLOCK = 4096


@dataclasses.dataclass
class JointMeasurement:
    """Encoder readings in layout.JOINT_NAMES order [rad, rad/s] and applied actuator torques [N m]."""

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


class GaussianNoise:
    """Standard normal samples from a generator, drawn in blocks (one generator call per NOISE_BLOCK)."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self._block: list[float] = []
        self._at = 0

    def draw(self, std: float, size: int) -> list[float]:
        """``size`` samples of zero mean and standard deviation ``std``."""
        if self._at + size > len(self._block):
            self._block, self._at = self.rng.standard_normal(NOISE_BLOCK).tolist(), 0
        at = self._at
        self._at = at + size
        return [v * std for v in self._block[at:at + size]]


class FiveBarPlant:
    """Emulated DexTAR-like five-bar: ``step(command)`` advances one control period."""

    def __init__(self, params: FiveBarParameters, start_position_m=(0.0, 0.15), *,
                 control_period_s: float = 1e-3, substeps: int = 2, backend: str = DEFAULT_BACKEND,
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
        self.sensor_noise = GaussianNoise(np.random.default_rng(params.seed))
        self.drive_noise = GaussianNoise(np.random.default_rng((params.seed, 1)))   # an independent stream
        self._velocity_from_encoders = params.velocity_measurement == "encoder_difference"
        self._reading: tuple[int, list[float]] | None = None           # (step, encoder positions)
        self._previous_reading: tuple[int, list[float]] | None = None
        self._actuated_only = params.sensing == "actuated_only"
        #: IMU low-pass: (step, (ax, ay, omega)) filtered, and its gain per period (None: no filter)
        self._imu_filtered: tuple[int, tuple[float, float, float]] | None = None
        self._imu_gain = 1.0 - math.exp(-2.0 * math.pi * params.imu_bandwidth_hz * self.dt) \
            if params.imu_bandwidth_hz > 0.0 else None
        self._ydd = self.dyn.acceleration(self.y, self.applied)
        # the period's compiled kernel loads now (or compiles, ~1 s with a cold cache: a fresh clone's first
        # real-time run lost 867 periods to it mid-run, a watchdog fault), never in a period of the run
        self.dyn.advance(self.y, self.applied, self.dt / self.substeps, self.substeps)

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
        noise_std = self.params.torque_noise_std_Nm
        if noise_std[0] > 0.0 or noise_std[1] > 0.0:
            n1, n2 = self.drive_noise.draw(1.0, 2)
            tau = self.saturate((tau[0] + noise_std[0] * n1, tau[1] + noise_std[1] * n2))[0]
        # RK4 substeps, projection, and the acceleration at the end of the period under the held torque
        self.y, self._ydd = self.dyn.advance(self.y, tau, self.dt / self.substeps, self.substeps)
        self.applied = tau
        self.step_count += 1

    def truth(self) -> PlantTruth:
        pos, vel, x, xd, xdd = self.dyn.joints(self.y, self._ydd)
        return PlantTruth(self.time_s, pos, vel, x, xd, xdd, assembly_mode(pos[4]))

    def _quantise(self, values, resolution: float, noise_std: float) -> list[float]:
        if noise_std > 0.0:
            values = [v + n for v, n in zip(values, self.sensor_noise.draw(noise_std, len(values)))]
        if resolution > 0.0:
            return [round(v / resolution) * resolution for v in values]
        return list(values)

    def _encoder_difference(self, position: list[float]) -> list[float]:
        """(reading_k - reading_j) / ((k - j) dt) with j the last earlier sample read, angles wrapped;
        zero before any earlier reading."""
        if self._reading is not None and self._reading[0] != self.step_count:
            self._previous_reading = self._reading
        self._reading = (self.step_count, position)
        if self._previous_reading is None:
            return [0.0] * len(position)
        step, previous = self._previous_reading
        elapsed = (self.step_count - step) * self.dt
        out = []
        for a, b in zip(position, previous):
            d = a - b
            out.append((d if -math.pi <= d <= math.pi else wrap_angle(d)) / elapsed)
        return out

    def _imu_low_pass(self, ax: float, ay: float, omega: float) -> tuple[float, float, float]:
        """First-order low-pass of the IMU's in-plane specific force and z rate, advanced once per period."""
        if self._imu_filtered is None:
            self._imu_filtered = (self.step_count, (ax, ay, omega))
        step, previous = self._imu_filtered
        if step != self.step_count:
            g = self._imu_gain
            self._imu_filtered = (self.step_count, tuple(v + g * (u - v) for v, u in zip(previous, (ax, ay, omega))))
        return self._imu_filtered[1]

    def measure(self) -> tuple[JointMeasurement, ImuMeasurement]:
        """Sensor readings at the current time (one encoder/IMU sample)."""
        p = self.params
        pos, vel, _, _, xdd = self.dyn.joints(self.y, self._ydd)
        position = self._quantise(pos, p.encoder_resolution_rad, p.joint_position_noise_std_rad)
        if self._velocity_from_encoders:
            velocity = self._encoder_difference(position)
        else:
            velocity = self._quantise(vel, p.velocity_resolution_rad_s, p.joint_velocity_noise_std_rad_s)
        if self._actuated_only:
            position, velocity = position[:2], velocity[:2]
        stamp_s = self.step_count * self.dt
        joints = JointMeasurement(stamp_s, np.array(position), np.array(velocity), np.array(self.applied))
        # IMU at A13 on chain 1's distal link: frame rotated by theta1 = q11 + q12 about z
        theta, omega = pos[0] + pos[2], vel[0] + vel[2]
        c, s = math.cos(theta), math.sin(theta)
        ax, ay, az = c * xdd[0] + s * xdd[1], -s * xdd[0] + c * xdd[1], p.gravity_mps2
        if self._imu_gain is not None:
            ax, ay, omega = self._imu_low_pass(ax, ay, omega)
        ax, ay, omega = ax + p.imu_accel_bias_mps2, ay + p.imu_accel_bias_mps2, omega + p.imu_gyro_bias_rad_s
        gx = gy = 0.0
        if p.imu_accel_noise_std_mps2 > 0.0:
            n = self.sensor_noise.draw(p.imu_accel_noise_std_mps2, 3)
            ax, ay, az = ax + n[0], ay + n[1], az + n[2]
        gz = omega
        if p.imu_gyro_noise_std_rad_s > 0.0:
            n = self.sensor_noise.draw(p.imu_gyro_noise_std_rad_s, 3)
            gx, gy, gz = gx + n[0], gy + n[1], gz + n[2]
        return joints, ImuMeasurement(stamp_s, np.array((ax, ay, az)), np.array((gx, gy, gz)))
