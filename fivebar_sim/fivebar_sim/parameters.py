"""The one parameter type of the five-bar: plant truth and controller model alike.

Values come from ``config/dextar_nominal.yaml`` (nominal, not identified). A controller can be handed a
deliberately wrong model with :meth:`FiveBarParameters.with_model_error`. Plant-only options (defaults:
today's behaviour) model what a controller does not know: unmodelled friction (dynamics.unmodelled_*),
drive torque noise (actuators.torque_noise_std_Nm) and velocities from encoder differences
(sensors.velocity_measurement), the sensing mode (sensors.sensing: all joints or the actuated ones only) and
IMU bias and bandwidth (sensors.imu_*); keys absent from a file take these defaults (:data:`OPTIONAL_KEYS`).
"""
from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from fivebar_msgs_py.yamlfile import YamlInputError, read_yaml_file

WORKING_MODES = {
    # (branch of leg 1, branch of leg 2): q_i1 = atan2(x - A_i1) + branch_i * acos(|x - A_i1| / 2l)
    "elbows_out": (1, -1),
    "elbows_in": (-1, 1),
    "elbows_left": (1, 1),
    "elbows_right": (-1, -1),
}

#: How the joint velocities are measured: read directly (quantised to velocity_resolution_rad_s, with
#: joint_velocity_noise_std_rad_s) or as the difference of successive position readings over the period.
VELOCITY_MEASUREMENTS = ("direct", "encoder_difference")
#: What the joint encoders report: every joint (q11, q21 and the passive q12, q22, q13) or, as on a
#: DexTAR, the actuated q11, q21 only (a state estimator then supplies the rest, fivebar_control.estimator).
SENSING_MODES = ("all_joints", "actuated_only")

#: Keys that a parameter file may omit, with their defaults (each default is today's behaviour).
OPTIONAL_KEYS = {
    "dynamics": {"unmodelled_viscous_friction_Nms_per_rad": [0.0, 0.0], "unmodelled_coulomb_friction_Nm": [0.0, 0.0]},
    "actuators": {"torque_noise_std_Nm": [0.0, 0.0]},
    "sensors": {"velocity_measurement": "direct", "sensing": "all_joints", "imu_gyro_bias_rad_s": 0.0,
                "imu_accel_bias_mps2": 0.0, "imu_bandwidth_hz": 0.0},
}


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type, non-finite or out of range; the message names it."""


def _number(value: Any, key: str, *, positive: bool = False, non_negative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{key}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{key}: must be finite, got {value!r}")
    if positive and value <= 0.0:
        raise ParameterError(f"{key}: must be > 0, got {value!r}")
    if non_negative and value < 0.0:
        raise ParameterError(f"{key}: must be >= 0, got {value!r}")
    return value


def _pair(value: Any, key: str, **kw) -> tuple[float, float]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value, value]
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ParameterError(f"{key}: expected two numbers (one per actuator), got {value!r}")
    return (_number(value[0], f"{key}[0]", **kw), _number(value[1], f"{key}[1]", **kw))


@dataclasses.dataclass(frozen=True)
class FiveBarParameters:
    """Geometry, identified-model dynamics (eqs. 37-38), actuators and sensors. SI units."""

    actuated_joint_distance_m: float
    link_length_m: float
    working_mode: str
    actuated_link_inertia_kgm2: tuple[float, float]
    platform_mass_kg: float
    viscous_friction_Nms_per_rad: tuple[float, float]
    coulomb_friction_Nm: tuple[float, float]
    coulomb_velocity_scale_rad_s: float
    gravity_mps2: float
    torque_limit_Nm: tuple[float, float]
    encoder_resolution_rad: float
    velocity_resolution_rad_s: float
    joint_position_noise_std_rad: float
    joint_velocity_noise_std_rad_s: float
    imu_accel_noise_std_mps2: float
    imu_gyro_noise_std_rad_s: float
    seed: int
    label: str = "nominal"
    # plant-only options (the controllers' model never uses them)
    unmodelled_viscous_friction_Nms_per_rad: tuple[float, float] = (0.0, 0.0)
    unmodelled_coulomb_friction_Nm: tuple[float, float] = (0.0, 0.0)
    torque_noise_std_Nm: tuple[float, float] = (0.0, 0.0)
    velocity_measurement: str = "direct"
    sensing: str = "all_joints"
    #: IMU: constant bias of the gyro's z rate [rad/s] and of each accelerometer axis [m/s^2]; bandwidth of
    #: a first-order low-pass on both [Hz] (0: none)
    imu_gyro_bias_rad_s: float = 0.0
    imu_accel_bias_mps2: float = 0.0
    imu_bandwidth_hz: float = 0.0

    def __post_init__(self) -> None:
        a, l = self.actuated_joint_distance_m, self.link_length_m
        if self.working_mode not in WORKING_MODES:
            raise ParameterError(
                f"geometry.working_mode: {self.working_mode!r} is not one of {sorted(WORKING_MODES)}")
        if self.velocity_measurement not in VELOCITY_MEASUREMENTS:
            raise ParameterError(f"sensors.velocity_measurement: {self.velocity_measurement!r} is not one of "
                                 f"{list(VELOCITY_MEASUREMENTS)}")
        if self.sensing not in SENSING_MODES:
            raise ParameterError(f"sensors.sensing: {self.sensing!r} is not one of {list(SENSING_MODES)}")
        if not a < 4.0 * l:
            raise ParameterError("geometry.actuated_joint_distance_m: must be < 4 link lengths "
                                 f"(a={a}, l={l}), or no point is reachable by both legs")

    @property
    def working_mode_branches(self) -> tuple[int, int]:
        return WORKING_MODES[self.working_mode]

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "FiveBarParameters":
        """Build from the nested YAML layout; every error names the offending key."""
        if not isinstance(data, Mapping):
            raise ParameterError("parameter file: expected a mapping at the top level")

        def section(name: str) -> Mapping[str, Any]:
            value = data.get(name)
            if not isinstance(value, Mapping):
                raise ParameterError(f"{name}: missing section")
            return value

        def get(sec: str, key: str) -> Any:
            s = section(sec)
            if key not in s:
                if key in OPTIONAL_KEYS.get(sec, {}):
                    return OPTIONAL_KEYS[sec][key]
                raise ParameterError(f"{sec}.{key}: missing")
            return s[key]

        g, d, act, sen = "geometry", "dynamics", "actuators", "sensors"
        seed = get(sen, "seed")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ParameterError(f"sensors.seed: expected a non-negative integer, got {seed!r}")
        velocity_measurement = get(sen, "velocity_measurement")
        if not isinstance(velocity_measurement, str):
            raise ParameterError(f"sensors.velocity_measurement: expected one of {list(VELOCITY_MEASUREMENTS)}, "
                                 f"got {velocity_measurement!r}")
        sensing = get(sen, "sensing")
        if not isinstance(sensing, str):
            raise ParameterError(f"sensors.sensing: expected one of {list(SENSING_MODES)}, got {sensing!r}")
        mode = get(g, "working_mode")
        if not isinstance(mode, str):
            raise ParameterError(f"geometry.working_mode: expected a string, got {mode!r}")
        return cls(
            actuated_joint_distance_m=_number(get(g, "actuated_joint_distance_m"),
                                              f"{g}.actuated_joint_distance_m", positive=True),
            link_length_m=_number(get(g, "link_length_m"), f"{g}.link_length_m", positive=True),
            working_mode=mode,
            actuated_link_inertia_kgm2=_pair(get(d, "actuated_link_inertia_kgm2"),
                                             f"{d}.actuated_link_inertia_kgm2", positive=True),
            platform_mass_kg=_number(get(d, "platform_mass_kg"), f"{d}.platform_mass_kg", positive=True),
            viscous_friction_Nms_per_rad=_pair(get(d, "viscous_friction_Nms_per_rad"),
                                               f"{d}.viscous_friction_Nms_per_rad", non_negative=True),
            coulomb_friction_Nm=_pair(get(d, "coulomb_friction_Nm"), f"{d}.coulomb_friction_Nm",
                                      non_negative=True),
            coulomb_velocity_scale_rad_s=_number(get(d, "coulomb_velocity_scale_rad_s"),
                                                 f"{d}.coulomb_velocity_scale_rad_s", positive=True),
            gravity_mps2=_number(get(d, "gravity_mps2"), f"{d}.gravity_mps2", non_negative=True),
            torque_limit_Nm=_pair(get(act, "torque_limit_Nm"), f"{act}.torque_limit_Nm", positive=True),
            encoder_resolution_rad=_number(get(sen, "encoder_resolution_rad"),
                                           f"{sen}.encoder_resolution_rad", non_negative=True),
            velocity_resolution_rad_s=_number(get(sen, "velocity_resolution_rad_s"),
                                              f"{sen}.velocity_resolution_rad_s", non_negative=True),
            joint_position_noise_std_rad=_number(get(sen, "joint_position_noise_std_rad"),
                                                 f"{sen}.joint_position_noise_std_rad", non_negative=True),
            joint_velocity_noise_std_rad_s=_number(get(sen, "joint_velocity_noise_std_rad_s"),
                                                   f"{sen}.joint_velocity_noise_std_rad_s",
                                                   non_negative=True),
            imu_accel_noise_std_mps2=_number(get(sen, "imu_accel_noise_std_mps2"),
                                             f"{sen}.imu_accel_noise_std_mps2", non_negative=True),
            imu_gyro_noise_std_rad_s=_number(get(sen, "imu_gyro_noise_std_rad_s"),
                                             f"{sen}.imu_gyro_noise_std_rad_s", non_negative=True),
            seed=seed,
            label=str(data.get("label", "nominal")),
            unmodelled_viscous_friction_Nms_per_rad=_pair(
                get(d, "unmodelled_viscous_friction_Nms_per_rad"), f"{d}.unmodelled_viscous_friction_Nms_per_rad",
                non_negative=True),
            unmodelled_coulomb_friction_Nm=_pair(get(d, "unmodelled_coulomb_friction_Nm"),
                                                 f"{d}.unmodelled_coulomb_friction_Nm", non_negative=True),
            torque_noise_std_Nm=_pair(get(act, "torque_noise_std_Nm"), f"{act}.torque_noise_std_Nm",
                                      non_negative=True),
            velocity_measurement=velocity_measurement,
            sensing=sensing,
            imu_gyro_bias_rad_s=_number(get(sen, "imu_gyro_bias_rad_s"), f"{sen}.imu_gyro_bias_rad_s"),
            imu_accel_bias_mps2=_number(get(sen, "imu_accel_bias_mps2"), f"{sen}.imu_accel_bias_mps2"),
            imu_bandwidth_hz=_number(get(sen, "imu_bandwidth_hz"), f"{sen}.imu_bandwidth_hz", non_negative=True),
        )

    def to_mapping(self) -> dict[str, Any]:
        """The nested YAML layout (inverse of :meth:`from_mapping`)."""
        return {
            "label": self.label,
            "geometry": {"actuated_joint_distance_m": self.actuated_joint_distance_m,
                         "link_length_m": self.link_length_m, "working_mode": self.working_mode},
            "dynamics": {"actuated_link_inertia_kgm2": list(self.actuated_link_inertia_kgm2),
                         "platform_mass_kg": self.platform_mass_kg,
                         "viscous_friction_Nms_per_rad": list(self.viscous_friction_Nms_per_rad),
                         "coulomb_friction_Nm": list(self.coulomb_friction_Nm),
                         "coulomb_velocity_scale_rad_s": self.coulomb_velocity_scale_rad_s,
                         "gravity_mps2": self.gravity_mps2,
                         "unmodelled_viscous_friction_Nms_per_rad": list(self.unmodelled_viscous_friction_Nms_per_rad),
                         "unmodelled_coulomb_friction_Nm": list(self.unmodelled_coulomb_friction_Nm)},
            "actuators": {"torque_limit_Nm": list(self.torque_limit_Nm),
                          "torque_noise_std_Nm": list(self.torque_noise_std_Nm)},
            "sensors": {"encoder_resolution_rad": self.encoder_resolution_rad,
                        "velocity_resolution_rad_s": self.velocity_resolution_rad_s,
                        "joint_position_noise_std_rad": self.joint_position_noise_std_rad,
                        "joint_velocity_noise_std_rad_s": self.joint_velocity_noise_std_rad_s,
                        "imu_accel_noise_std_mps2": self.imu_accel_noise_std_mps2,
                        "imu_gyro_noise_std_rad_s": self.imu_gyro_noise_std_rad_s,
                        "velocity_measurement": self.velocity_measurement,
                        "sensing": self.sensing,
                        "imu_gyro_bias_rad_s": self.imu_gyro_bias_rad_s,
                        "imu_accel_bias_mps2": self.imu_accel_bias_mps2,
                        "imu_bandwidth_hz": self.imu_bandwidth_hz,
                        "seed": self.seed},
        }

    def with_model_error(self, mass_scale: float = 1.0, inertia_scale: float = 1.0,
                         friction_scale: float = 1.0) -> "FiveBarParameters":
        """A deliberately wrong copy (e.g. m +10 %: mass_scale=1.1; ZZ -10 %: inertia_scale=0.9)."""
        for key, s in (("mass_scale", mass_scale), ("inertia_scale", inertia_scale),
                       ("friction_scale", friction_scale)):
            _number(s, key, positive=True)
        return dataclasses.replace(
            self,
            platform_mass_kg=self.platform_mass_kg * mass_scale,
            actuated_link_inertia_kgm2=tuple(z * inertia_scale for z in self.actuated_link_inertia_kgm2),
            viscous_friction_Nms_per_rad=tuple(f * friction_scale for f in self.viscous_friction_Nms_per_rad),
            coulomb_friction_Nm=tuple(f * friction_scale for f in self.coulomb_friction_Nm),
            label=f"{self.label} (model error: m x{mass_scale:g}, ZZ x{inertia_scale:g}, "
                  f"f x{friction_scale:g})",
        )

    def ideal_sensors(self) -> "FiveBarParameters":
        """Same mechanism with perfect sensors (no quantisation, no noise, velocities read directly)."""
        return dataclasses.replace(
            self, encoder_resolution_rad=0.0, velocity_resolution_rad_s=0.0, velocity_measurement="direct",
            joint_position_noise_std_rad=0.0, joint_velocity_noise_std_rad_s=0.0,
            imu_accel_noise_std_mps2=0.0, imu_gyro_noise_std_rad_s=0.0, imu_gyro_bias_rad_s=0.0,
            imu_accel_bias_mps2=0.0, imu_bandwidth_hz=0.0)

    def without_friction(self) -> "FiveBarParameters":
        return dataclasses.replace(self, viscous_friction_Nms_per_rad=(0.0, 0.0), coulomb_friction_Nm=(0.0, 0.0),
                                   unmodelled_viscous_friction_Nms_per_rad=(0.0, 0.0),
                                   unmodelled_coulomb_friction_Nm=(0.0, 0.0))

    def plant_friction(self) -> "FiveBarParameters":
        """The friction the plant applies as the f of :meth:`friction_torque`: identified + unmodelled
        (a model never sees the unmodelled part; with it at 0 this is the same friction bit for bit)."""
        fv, fc = self.viscous_friction_Nms_per_rad, self.coulomb_friction_Nm
        uv, uc = self.unmodelled_viscous_friction_Nms_per_rad, self.unmodelled_coulomb_friction_Nm
        return dataclasses.replace(self, viscous_friction_Nms_per_rad=(fv[0] + uv[0], fv[1] + uv[1]),
                                   coulomb_friction_Nm=(fc[0] + uc[0], fc[1] + uc[1]),
                                   unmodelled_viscous_friction_Nms_per_rad=(0.0, 0.0),
                                   unmodelled_coulomb_friction_Nm=(0.0, 0.0))

    def friction_torque(self, qd1: float, qd2: float) -> tuple[float, float]:
        """Actuator friction f of eq. 37 [N m]: viscous + smoothed Coulomb (tanh, see paper-notes)."""
        vs = self.coulomb_velocity_scale_rad_s
        fv, fc = self.viscous_friction_Nms_per_rad, self.coulomb_friction_Nm
        return actuator_friction(fv[0], fc[0], vs, qd1), actuator_friction(fv[1], fc[1], vs, qd2)


def actuator_friction(viscous_Nms_per_rad: float, coulomb_Nm: float, velocity_scale_rad_s: float,
                      qd: float) -> float:
    """f of eq. 37 for one actuator [N m]: viscous + Coulomb smoothed by tanh(qd / scale) (paper-notes);
    plain arithmetic, also compiled by the plant (fivebar_sim.kkt_kernels)."""
    return viscous_Nms_per_rad * qd + coulomb_Nm * math.tanh(qd / velocity_scale_rad_s)


NOMINAL_PARAMETER_FILE = "dextar_nominal.yaml"


def nominal_parameter_path() -> Path:
    return Path(str(resources.files("fivebar_sim") / "config" / NOMINAL_PARAMETER_FILE))


def load_parameters(path: str | Path | None = None,
                    overrides: Mapping[str, Mapping[str, Any]] | None = None) -> FiveBarParameters:
    """Read a parameter YAML (default: the nominal file; a regular, size-capped file, fivebar_msgs_py.yamlfile)
    and apply nested ``overrides``."""
    path = Path(path) if path is not None else nominal_parameter_path()
    try:
        data = read_yaml_file(path, "parameter file")
    except YamlInputError as exc:
        raise ParameterError(f"{path}: cannot read parameter file: {exc}") from None
    if overrides:
        data = _merge(_with_optional_keys(data), overrides)
    return FiveBarParameters.from_mapping(data)


def _with_optional_keys(data: Any) -> Any:
    """``data`` with the :data:`OPTIONAL_KEYS` it omits filled in, so that overrides can name them."""
    if not isinstance(data, Mapping):
        return data
    out = dict(data)
    for sec, keys in OPTIONAL_KEYS.items():
        if isinstance(out.get(sec), Mapping):
            out[sec] = {**keys, **out[sec]}
    return out


def _merge(base: Any, over: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    if not isinstance(base, Mapping):
        raise ParameterError(f"{prefix or 'parameters'}: expected a mapping")
    out = dict(base)
    for key, value in over.items():
        name = f"{prefix}{key}"
        if key not in out:
            raise ParameterError(f"{name}: unknown parameter")
        if isinstance(value, Mapping) or isinstance(out[key], Mapping):
            if not isinstance(value, Mapping):
                raise ParameterError(f"{name}: a section: expected a mapping of overrides, got {value!r:.80}")
            out[key] = _merge(out[key], value, prefix=f"{name}.")
        else:
            out[key] = value
    return out
