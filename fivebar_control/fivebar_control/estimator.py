"""State estimation from the actuated encoders and the platform IMU, through Type 2 crossings (ROS-free).

With q11, q21 alone the direct kinematics is two-valued at the Type 2 locus and ill-conditioned near it,
and the platform velocity along t_s (eq. 8) cannot be seen from qd at all (A t_s = 0 in eq. 1). The
filter therefore lives in the redundant coordinates z = (q11, q21, x, y) of the KKT formulation
(fivebar_sim.dynamics.RedundantKKTFiveBar), where the loop constraints phi(z) = 0 keep a full-rank
Jacobian G = [B A] through the singularity:

* state X = (z, zd) (8 values), covariance P (8 x 8) of rank 4, kept on the constraint's tangent space
  by the mass-metric projector Pi = I - M^-1 G^T (G M^-1 G^T)^-1 G, M = diag(ZZ1, ZZ2, m, m);
* prediction: one RK4 step of the constrained dynamics (eqs. 37-38) under the torque the plant applied
  during the period (the JointState effort), then the projection onto phi = 0, G zd = 0; the process
  noise is a random generalised force (actuator torque, platform force) mapped through the constrained
  dynamics, a = Pi M^-1 F, as white acceleration over the period;
* update (EKF): encoders q11, q21; their velocities when they are read directly (encoder differences
  carry nothing beyond the positions already used); the IMU gyro, theta1_dot = qd11 + qd12 =
  (x - A12) x (xd - dA12/dt) / l^2, well conditioned through the locus: on it the platform moves along
  t_s, perpendicular to the aligned distal links, so theta1_dot = |xd . t_s| / l.
  The IMU accelerometer is not used by the update (its model needs the constrained acceleration's
  state Jacobian; docs/estimator.md).

The assembly mode is a discrete state (:class:`AssemblyModeTracker`): it follows the sign of the signed
distance to the locus d = det A / |A22 - A12| [m] only when the estimate has crossed d = 0 moving along
t_s the same way (d * dd/dt > 0), coming from the tracked side, and |d| exceeds a hysteresis; a stop in
the band (|d| within max(hysteresis, 3 sigma_d) and |dd/dt| below a speed) is reported as ambiguous,
never resolved silently. After that, outside ``consistency_band_m`` the estimate is checked against the
direct kinematics of the measured q11, q21 on the branch of the tracked mode (:meth:`StateEstimator.step`).
"""
from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np

from fivebar_sim import kkt_kernels
from fivebar_sim.dynamics import RedundantKKTFiveBar
from fivebar_sim.kinematics import FiveBarKinematics, UnreachableError, assembly_mode, loop_constraint_terms
from fivebar_sim.kkt_kernels import _compile as compile_kernel
from fivebar_sim.parameters import FiveBarParameters

#: Field names of the estimated state vector X (SI units).
STATE_FIELDS = ("q11", "q21", "x", "y", "qd11", "qd21", "xd", "yd")
#: Index arrays of the (x, y, xd, yd) block of the covariance.
_PLATFORM_ROWS, _PLATFORM_COLUMNS = np.array([2, 3, 6, 7])[:, None], np.array([2, 3, 6, 7])[None, :]


class EstimatorError(ValueError):
    """A measurement the estimator cannot use (non-finite, wrong size, out of order); the message says which."""


@dataclasses.dataclass(frozen=True)
class EstimatorSettings:
    """Noise model and mode-tracking thresholds (SI units)."""

    #: random generalised force of the process noise: actuator torque [N m], platform force [N]
    torque_noise_std_Nm: float = 0.02
    platform_force_noise_std_N: float = 0.1
    #: |d| beyond which a crossing of d = 0 becomes a mode change [m]
    hysteresis_m: float = 1e-4
    #: |dd/dt| below which the platform counts as stopped for the ambiguity check [m/s]
    stop_speed_mps: float = 5e-3
    #: the direct-kinematics check runs only where |d| exceeds this [m]
    consistency_band_m: float = 1e-3
    #: largest distance between the estimate and the direct kinematics of the tracked branch [m] (at least
    #: 5 sigma of the direct kinematics' own error from the encoder noise, StateEstimator._branch_gate)
    consistency_gate_m: float = 1e-4
    #: initial standard deviations of the platform position [m] and velocity [m/s]
    initial_position_std_m: float = 1e-5
    initial_velocity_std_mps: float = 1e-3

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0.0:
                raise EstimatorError(f"estimator.{field.name}: must be a finite number > 0, got {value!r}")


class Estimate(typing.NamedTuple):
    """One period's estimate: X (STATE_FIELDS), its covariance, and the tracked assembly mode."""

    stamp_s: float
    state: tuple                     # X = (q11, q21, x, y, qd11, qd21, xd, yd)
    covariance: np.ndarray           # 8 x 8, rank 4 (the tangent space of the loop constraints)
    assembly_mode: int               # +1: sin q13 > 0 (kinematics.assembly_mode)
    locus_distance_m: float          # d = det A / |A22 - A12|, signed
    locus_distance_std_m: float
    locus_rate_mps: float            # dd/dt
    ambiguous: bool                  # a stop inside the band: the side of the locus is not known
    joint_position: tuple            # (q11, q21, q12, q22, q13) [rad], layout.JOINT_NAMES order
    joint_velocity: tuple            # their rates [rad/s]

    def platform_covariance(self) -> np.ndarray:
        """Covariance of (x, y, xd, yd) [m, m/s] (4 x 4, full rank)."""
        return self.covariance[_PLATFORM_ROWS, _PLATFORM_COLUMNS]


class AssemblyModeTracker:
    """The assembly mode as a discrete state with hysteresis (module docstring), counting its flips."""

    def __init__(self, mode: int, hysteresis_m: float, stop_speed_mps: float):
        if mode not in (-1, 1):
            raise EstimatorError(f"assembly mode must be +1 or -1, got {mode!r}")
        self.mode = mode
        self.hysteresis_m = hysteresis_m
        self.stop_speed_mps = stop_speed_mps
        self.crossings = 0
        self.ambiguous = False
        self.ambiguous_events = 0      # stops inside the band (each counted once)
        self.previous_d: float | None = None   # d of the previous sample [m] (None: none yet)
        self.armed = False             # a sample since the last flip was on the tracked side or in the band

    def update(self, d: float, d_std: float, d_rate: float) -> int:
        """Advance with the signed distance d [m], its standard deviation and its rate [m/s]. A flip needs
        an earlier sample (since the last flip) on the tracked side or within the hysteresis: the estimate
        crossed d = 0 (one sample may jump the whole band at speed), it did not start on the other side."""
        if self.previous_d is not None and self.previous_d * self.mode > -self.hysteresis_m:
            self.armed = True
        side = 1 if d > 0.0 else -1
        if side != self.mode and abs(d) > self.hysteresis_m and d * d_rate > 0.0 and self.armed:
            self.mode = side
            self.crossings += 1
            self.armed = False
        self.previous_d = d
        ambiguous = abs(d) <= max(self.hysteresis_m, 3.0 * d_std) and abs(d_rate) < self.stop_speed_mps
        if ambiguous and not self.ambiguous:
            self.ambiguous_events += 1
        self.ambiguous = ambiguous
        return self.mode


def estimator_model(params: FiveBarParameters) -> FiveBarParameters:
    """The estimator's model: ``params`` without the plant-only unmodelled friction (never known)."""
    return dataclasses.replace(params, unmodelled_viscous_friction_Nms_per_rad=(0.0, 0.0),
                               unmodelled_coulomb_friction_Nm=(0.0, 0.0))


# ---- the EKF's arithmetic as compiled kernels (fivebar_sim.kkt_kernels: numba, or plain Python) -------
# ``k`` = kkt_kernels.model_constants (l, A11x, A21x, 1/ZZ1, 1/ZZ2, 1/m, ...), X = STATE_FIELDS.
_terms = compile_kernel(loop_constraint_terms)


@compile_kernel
def _matmul(a, b, transpose_b):
    """a b (or a b^T) by loops: for these 8 x 8 and smaller matrices a compiled loop beats a BLAS call."""
    n, m = a.shape[0], b.shape[0] if transpose_b else b.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for r in range(a.shape[1]):
                acc += a[i, r] * (b[j, r] if transpose_b else b[r, j])
            out[i, j] = acc
    return out


@compile_kernel
def _solve_spd(S, B):
    """S^-1 B for a symmetric positive definite S (Cholesky S = L L^T, then two triangular solves)."""
    n = S.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        acc = S[j, j]
        for r in range(j):
            acc -= L[j, r] * L[j, r]
        L[j, j] = math.sqrt(acc)
        for i in range(j + 1, n):
            acc = S[i, j]
            for r in range(j):
                acc -= L[i, r] * L[j, r]
            L[i, j] = acc / L[j, j]
    X = B.copy()
    for c in range(X.shape[1]):
        for i in range(n):
            acc = X[i, c]
            for r in range(i):
                acc -= L[i, r] * X[r, c]
            X[i, c] = acc / L[i, i]
        for i in range(n - 1, -1, -1):
            acc = X[i, c]
            for r in range(i + 1, n):
                acc -= L[r, i] * X[r, c]
            X[i, c] = acc / L[i, i]
    return X


@compile_kernel
def _projector(k, X):
    """Pi = I - M^-1 G^T (G M^-1 G^T)^-1 G on (q11, q21, x, y) at X, G = [B A] (eq. 1), M = diag(ZZ1, ZZ2, m, m)."""
    r1x, r1y, r2x, r2y, b1, b2, _, _ = _terms(k[0], k[1], k[2], X[2], X[3], math.cos(X[0]), math.sin(X[0]),
                                             math.cos(X[1]), math.sin(X[1]), 0.0, 0.0, 0.0, 0.0)
    g = np.zeros((2, 4))
    g[0, 0], g[0, 2], g[0, 3] = b1, r1x, r1y
    g[1, 1], g[1, 2], g[1, 3] = b2, r2x, r2y
    minv = (k[3], k[4], k[5], k[5])
    s00 = b1 * b1 * k[3] + (r1x * r1x + r1y * r1y) * k[5]
    s01 = (r1x * r2x + r1y * r2y) * k[5]
    s11 = b2 * b2 * k[4] + (r2x * r2x + r2y * r2y) * k[5]
    det = s00 * s11 - s01 * s01
    w00, w01, w11 = s11 / det, -s01 / det, s00 / det           # (G M^-1 G^T)^-1
    pi = np.eye(4)
    for i in range(4):
        a0, a1 = minv[i] * g[0, i], minv[i] * g[1, i]
        c0, c1 = a0 * w00 + a1 * w01, a0 * w01 + a1 * w11
        for j in range(4):
            pi[i, j] -= c0 * g[0, j] + c1 * g[1, j]
    return pi


@compile_kernel
def _tangent_projection(k, X, P):
    """diag(Pi, Pi) P diag(Pi, Pi)^T at X."""
    pi = _projector(k, X)
    T = np.zeros((8, 8))
    T[:4, :4] = pi
    T[4:, 4:] = pi
    return _matmul(_matmul(T, P, False), T, True)


@compile_kernel
def _covariance_predict(k, X, P, h, accel_var):
    """T P T^T + diag(Pi, Pi) Q diag(Pi, Pi)^T, T = diag(Pi, Pi) [[I, h I], [0, I]] at the predicted X: one step
    of h [s] and the projection onto the constraints' tangent space; Q = [[h^3/3, h^2/2], [h^2/2, h]] (x) q,
    a random generalised force as continuous white acceleration, q = M^-1 Sigma_F M^-1 h (so the velocity
    part is (h M^-1 sigma_F)^2 per step, and a velocity measurement leaves some position noise)."""
    pi = _projector(k, X)
    T = np.zeros((8, 8))
    T[:4, :4] = pi
    T[4:, 4:] = pi
    T[:4, 4:] = pi * h
    qa = np.zeros((4, 4))
    for i in range(4):
        for j in range(4):
            qa[i, j] = pi[i, j] * accel_var[j] * h
    qa = _matmul(qa, pi, True)
    P = _matmul(_matmul(T, P, False), T, True)
    c3, c2 = h * h * h / 3.0, h * h / 2.0
    for i in range(4):
        for j in range(4):
            P[i, j] += c3 * qa[i, j]
            P[i, j + 4] += c2 * qa[i, j]
            P[i + 4, j] += c2 * qa[i, j]
            P[i + 4, j + 4] += h * qa[i, j]
    return 0.5 * (P + P.T)


@compile_kernel
def _gyro(k, X):
    """theta1_dot = (x - A12) x (xd - dA12/dt) / l^2 at X [rad/s] and its gradient over X."""
    q11, x, y, qd11, vx, vy = X[0], X[2], X[3], X[4], X[6], X[7]
    l = k[0]
    c1, s1 = math.cos(q11), math.sin(q11)
    rx, ry = x - k[1] - l * c1, y - l * s1
    ux, uy = vx + l * s1 * qd11, vy - l * c1 * qd11
    il2 = 1.0 / (l * l)
    grad = np.zeros(8)
    grad[0] = (l * s1 * uy + l * c1 * ux + l * qd11 * (rx * s1 - ry * c1)) * il2
    grad[2], grad[3] = uy * il2, -ux * il2
    grad[4] = -(rx * l * c1 + ry * l * s1) * il2
    grad[6], grad[7] = -ry * il2, rx * il2
    return (rx * uy - ry * ux) * il2, grad


@compile_kernel
def _update(k, X, P, measured, variance, use_velocity):
    """EKF update by q11, q21, (qd11, qd21 when ``use_velocity``) and the gyro: (dX, P)."""
    gyro, grad = _gyro(k, X)
    m = 5 if use_velocity else 3
    H = np.zeros((m, 8))
    innov = np.zeros(m)
    H[0, 0] = H[1, 1] = 1.0
    innov[0], innov[1] = measured[0] - X[0], measured[1] - X[1]
    if use_velocity:
        H[2, 4] = H[3, 5] = 1.0
        innov[2], innov[3] = measured[2] - X[4], measured[3] - X[5]
    H[m - 1] = grad
    innov[m - 1] = measured[4] - gyro
    PHt = _matmul(P, H, True)
    S = _matmul(H, PHt, False)
    for i in range(m):
        S[i, i] += variance[i] if i < m - 1 else variance[4]
    Kt = _solve_spd(S, PHt.T.copy())                  # K^T = S^-1 (P H^T)^T
    dx = np.zeros(8)
    for i in range(8):
        for j in range(m):
            dx[i] += Kt[j, i] * innov[j]
    return dx, P - _matmul(PHt, Kt, False)      # P - K S K^T = (I - K H) P: stays on the tangent space of P


@compile_kernel
def _locus(k, X, P):
    """(d, sigma_d, dd/dt): d = det A / |A22 - A12| [m] at X, sigma from P (gradient of det A at fixed
    |A22 - A12|, exact on the locus)."""
    q11, q21 = X[0], X[1]
    r1x, r1y, r2x, r2y, _, _, _, _ = _terms(k[0], k[1], k[2], X[2], X[3], math.cos(q11), math.sin(q11),
                                           math.cos(q21), math.sin(q21), 0.0, 0.0, 0.0, 0.0)
    l = k[0]
    inv = 1.0 / math.hypot(r1x - r2x, r1y - r2y)
    g = np.array((l * (math.sin(q11) * r2y + math.cos(q11) * r2x) * inv,
                  -l * (math.cos(q21) * r1x + math.sin(q21) * r1y) * inv, (r2y - r1y) * inv, (r1x - r2x) * inv))
    rate = g[0] * X[4] + g[1] * X[5] + g[2] * X[6] + g[3] * X[7]
    var = 0.0
    for i in range(4):
        for j in range(4):
            var += g[i] * P[i, j] * g[j]
    return (r1x * r2y - r1y * r2x) * inv, math.sqrt(max(var, 0.0)), rate



class StateEstimator:
    """EKF in (q11, q21, x, y) with the assembly mode tracked through Type 2 crossings.

    ``params``: the controller's model (sensor noise figures included); ``start_position_m``: the known
    start pose (homing) and ``initial_mode`` its assembly mode (default: that of the working mode's
    inverse kinematics there). :meth:`step` takes one sample and returns its :class:`Estimate`."""

    def __init__(self, params: FiveBarParameters, start_position_m, *, control_period_s: float = 1e-3,
                 initial_mode: int | None = None, use_joint_velocity: bool | None = None,
                 settings: EstimatorSettings = EstimatorSettings()):
        if not (math.isfinite(control_period_s) and control_period_s > 0.0):
            raise EstimatorError(f"control_period_s must be a positive number, got {control_period_s!r}")
        self.params = estimator_model(params)
        self.settings = settings
        self.dt = float(control_period_s)
        self.dyn = RedundantKKTFiveBar(self.params)
        self.kin = self.dyn.kin
        self.l = self.kin.l
        self.use_joint_velocity = (params.velocity_measurement == "direct") if use_joint_velocity is None \
            else bool(use_joint_velocity)
        p = self.params
        self.var_q = p.encoder_resolution_rad ** 2 / 12.0 + p.joint_position_noise_std_rad ** 2
        self.var_qd = p.velocity_resolution_rad_s ** 2 / 12.0 + p.joint_velocity_noise_std_rad_s ** 2
        self.var_gyro = p.imu_gyro_noise_std_rad_s ** 2
        if self.var_q <= 0.0 or self.var_gyro <= 0.0 or (self.use_joint_velocity and self.var_qd <= 0.0):
            raise EstimatorError("sensor noise model: encoder resolution/noise, velocity resolution/noise "
                                 "(when used) and imu_gyro_noise_std_rad_s must not all be zero")
        self._k = kkt_kernels.model_constants(self.params, self.kin.base[0][0], self.kin.base[1][0])
        inv_mass = (1.0 / self.dyn.ZZ1, 1.0 / self.dyn.ZZ2, 1.0 / self.dyn.m, 1.0 / self.dyn.m)
        force_var = (settings.torque_noise_std_Nm ** 2,) * 2 + (settings.platform_force_noise_std_N ** 2,) * 2
        #: M^-1 Sigma_F M^-1 (diagonal) [per s^4 in rad^2 or m^2]
        self._accel_var = np.array([(mi * mi) * fv for mi, fv in zip(inv_mass, force_var)])
        #: variances of (q11, q21, qd11, qd21, gyro) and the sample buffer in that order
        self._variance = np.array((self.var_q, self.var_q, self.var_qd, self.var_qd, self.var_gyro))
        self._measured = np.zeros(5)
        x0, y0 = float(start_position_m[0]), float(start_position_m[1])
        try:
            self.X = self.dyn.state_from_platform(x0, y0)
        except UnreachableError as exc:
            raise EstimatorError(f"start position: {exc}") from None
        mode = assembly_mode(self.kin.passive_angles(self.X[0], self.X[1], x0, y0)[2]) if initial_mode is None \
            else initial_mode
        self.tracker = AssemblyModeTracker(mode, settings.hysteresis_m, settings.stop_speed_mps)
        self.P = self._initial_covariance()
        # every kernel runs once now (loading compiled code takes ~0.1 s): none of that on the control path
        self.dyn.advance(self.X, (0.0, 0.0), self.dt, 1)
        _covariance_predict(self._k, self.X, self.P, self.dt, self._accel_var)
        _update(self._k, self.X, self.P, self._measured, self._variance, self.use_joint_velocity)
        _locus(self._k, self.X, self.P)
        self.dyn.project(self.X)              # the update's projection (~7 ms to load at a first real-time step)
        self.stamp_s: float | None = None
        self.periods = 0
        self.consistency_failures = 0     # samples whose estimate left the tracked branch's direct kinematics
        self.estimate: Estimate | None = None

    # ---- pieces -------------------------------------------------------------------------------
    def _initial_covariance(self) -> np.ndarray:
        """Encoder variance on q11, q21, the settings' initial figures on the platform, projected at X."""
        s = self.settings
        P = np.diag([self.var_q, self.var_q, s.initial_position_std_m ** 2, s.initial_position_std_m ** 2]
                    + [s.initial_velocity_std_mps ** 2 / self.l ** 2] * 2 + [s.initial_velocity_std_mps ** 2] * 2)
        return _tangent_projection(self._k, self.X, P)

    def predict(self, torque: tuple[float, float], elapsed_s: float) -> None:
        """Propagate X and P over ``elapsed_s`` under the applied ``torque`` [N m]: RK4 steps of at most one
        control period, each followed by the projection onto the loop constraints (dynamics.advance)."""
        steps = max(1, int(math.ceil(elapsed_s / self.dt - 1e-6)))
        # whole periods step by exactly dt, however the stamps were rounded (sim seconds or ns differences)
        h = self.dt if abs(elapsed_s - steps * self.dt) <= 1e-6 * self.dt else elapsed_s / steps
        for _ in range(steps):
            self.X = self.dyn.advance(self.X, torque, h, 1)[0]
            self.P = _covariance_predict(self._k, self.X, self.P, h, self._accel_var)

    def update(self, q_actuated, qd_actuated, gyro_z: float) -> None:
        """EKF update by the encoders (and their velocities when used) and the gyro."""
        m = self._measured
        m[0], m[1], m[4] = q_actuated[0], q_actuated[1], gyro_z
        if self.use_joint_velocity:
            m[2], m[3] = qd_actuated[0], qd_actuated[1]
        dx, self.P = _update(self._k, self.X, self.P, m, self._variance, self.use_joint_velocity)
        dx = dx.tolist()
        X = self.X
        self.X = self.dyn.project((X[0] + dx[0], X[1] + dx[1], X[2] + dx[2], X[3] + dx[3], X[4] + dx[4],
                                   X[5] + dx[5], X[6] + dx[6], X[7] + dx[7]))

    def locus_distance(self) -> tuple[float, float, float]:
        """(d, sigma_d, dd/dt): the signed distance d = det A / |A22 - A12| to the Type 2 locus [m] at X."""
        return _locus(self._k, self.X, self.P)

    def _check_branch(self, q_actuated, d: float) -> bool:
        """Outside the band: the estimate must agree with the direct kinematics of the measured q11, q21 on
        the tracked mode's branch; if it does not, it is re-anchored there with its initial covariance
        (counted, never silent). Returns whether it was re-anchored."""
        if abs(d) <= self.settings.consistency_band_m:
            return False
        try:
            fx, fy = self.kin.forward_kinematics(q_actuated[0], q_actuated[1], self.tracker.mode)
        except UnreachableError:
            self.consistency_failures += 1
            return False
        if math.hypot(fx - self.X[2], fy - self.X[3]) <= self._branch_gate():
            return False
        self.consistency_failures += 1
        X = self.X
        self.X = self.dyn.project((float(q_actuated[0]), float(q_actuated[1]), fx, fy, *X[4:]))
        self.P = self._initial_covariance()
        return True

    def _branch_gate(self) -> float:
        """Largest distance [m] between the estimate and the direct kinematics: ``consistency_gate_m``, or 5
        standard deviations of the direct kinematics' own error from the encoder noise where that is more
        (dx = -A^-1 B dq, eq. 1: amplified near the locus; Frobenius norm, an upper bound of the gain)."""
        q11, q21, x, y = self.X[:4]
        r1x, r1y, r2x, r2y, b1, b2, _, _ = self.kin.constraint_terms(x, y, q11, q21)
        det = abs(r1x * r2y - r1y * r2x)
        gain = math.sqrt((r2y * b1) ** 2 + (r1y * b2) ** 2 + (r2x * b1) ** 2 + (r1x * b2) ** 2) / det
        return max(self.settings.consistency_gate_m, 5.0 * math.sqrt(self.var_q) * gain)

    # ---- one sample ---------------------------------------------------------------------------
    def step(self, stamp_s: float, q_actuated, qd_actuated, gyro_z: float, applied_torque) -> Estimate:
        """One sample: encoders (q11, q21) [rad] and, when used, their rates [rad/s] (else None), the gyro's
        z rate [rad/s] and the torque applied during the period that ended at ``stamp_s`` [N m]."""
        values = [stamp_s, q_actuated[0], q_actuated[1], gyro_z, applied_torque[0], applied_torque[1]]
        if self.use_joint_velocity:
            if qd_actuated is None:
                raise EstimatorError("joint velocities: the estimator uses them but the sample has none")
            values += [qd_actuated[0], qd_actuated[1]]
        values = [float(v) for v in values]
        if not all(map(math.isfinite, values)):
            raise EstimatorError(f"sample at {stamp_s!r} s has a non-finite value: {values}")
        before = self.X, self.P
        if self.stamp_s is not None:
            elapsed = values[0] - self.stamp_s
            if not elapsed > 0.0:
                raise EstimatorError(f"sample at {values[0]!r} s is not after the previous one ({self.stamp_s!r} s)")
            self.predict((values[4], values[5]), elapsed)
        self.update(values[1:3], values[6:8] if self.use_joint_velocity else None, values[3])
        if not (all(map(math.isfinite, self.X)) and np.isfinite(self.P).all()):
            self.X, self.P = before       # the filter keeps its last finite state; this sample is refused
            raise EstimatorError(f"sample at {values[0]!r} s: the filter's state is not finite after it; refused")
        self.stamp_s = values[0]
        self.periods += 1
        d, d_std, d_rate = self.locus_distance()
        mode = self.tracker.update(d, d_std, d_rate)      # a crossing first, then the check on its branch
        if self._check_branch(values[1:3], d):
            d, d_std, d_rate = self.locus_distance()
            self.tracker.previous_d = d
        pos, vel, _, _, _ = self.dyn.joints(self.X, (0.0, 0.0, 0.0, 0.0))
        self.estimate = Estimate(self.stamp_s, self.X, self.P, mode, d, d_std, d_rate, self.tracker.ambiguous,
                                 pos, vel)
        return self.estimate


# ---- analysis against the plant's truth (never an input of the estimator or the controllers) ----------
#: Periods whose true distance to the locus exceeds this must have the plant's assembly mode [m].
MODE_CHECK_BAND_M = 1e-3
#: Two-sided 95 % interval of a chi-square variable with 2 degrees of freedom (pose NEES).
NEES_2DOF_95 = (0.0506, 7.378)


@dataclasses.dataclass
class EstimationRecord:
    """Per period: the estimate (X, covariance of (x, y, xd, yd), tracked mode, ambiguity) beside the
    plant's truth X and assembly mode, and the estimator's counters at the end of the run."""

    time_s: np.ndarray                   # (N,)
    state: np.ndarray                    # (N, 8) STATE_FIELDS
    platform_covariance: np.ndarray      # (N, 4, 4) of (x, y, xd, yd)
    assembly_mode: np.ndarray            # (N,)
    ambiguous: np.ndarray                # (N,) bool
    truth_state: np.ndarray              # (N, 8)
    truth_assembly_mode: np.ndarray      # (N,)
    crossings: int = 0
    ambiguous_events: int = 0
    consistency_failures: int = 0
    #: (N,) bool: the rows with both the estimator's estimate and the plant's truth of that very sample (a
    #: bag's other rows hold the previous ones: a real-time estimator or recorder that missed samples);
    #: None: every row (headless)
    matched: np.ndarray | None = None

    @classmethod
    def empty(cls, n: int) -> "EstimationRecord":
        return cls(np.empty(n), np.empty((n, 8)), np.empty((n, 4, 4)), np.empty(n, dtype=int),
                   np.empty(n, dtype=bool), np.empty((n, 8)), np.empty(n, dtype=int))

    def add(self, k: int, estimate: Estimate, truth) -> None:
        """Row k from an :class:`Estimate` and the plant's PlantTruth of the same instant."""
        self.time_s[k] = estimate.stamp_s
        self.state[k] = estimate.state
        self.platform_covariance[k] = estimate.platform_covariance()
        self.assembly_mode[k], self.ambiguous[k] = estimate.assembly_mode, estimate.ambiguous
        pos, vel = truth.joint_position, truth.joint_velocity
        self.truth_state[k] = (pos[0], pos[1], *truth.platform_position, vel[0], vel[1], *truth.platform_velocity)
        self.truth_assembly_mode[k] = truth.assembly_mode

    def finish(self, estimator: StateEstimator) -> None:
        t = estimator.tracker
        self.crossings, self.ambiguous_events = t.crossings, t.ambiguous_events
        self.consistency_failures = estimator.consistency_failures


def locus_distances(params: FiveBarParameters, state: np.ndarray) -> np.ndarray:
    """Signed distance to the Type 2 locus d = det A / |A22 - A12| [m] for rows of X (vectorised)."""
    r1x, r1y, r2x, r2y, *_ = FiveBarKinematics(params).constraint_terms(state[:, 2], state[:, 3], state[:, 0],
                                                                       state[:, 1])
    return (r1x * r2y - r1y * r2x) / np.hypot(r1x - r2x, r1y - r2y)


def estimation_summary(record: EstimationRecord, params: FiveBarParameters) -> dict:
    """Estimation error against the truth, crossings seen by the estimator vs the plant's, mode agreement
    outside +-MODE_CHECK_BAND_M of the locus, ambiguous stops and the pose NEES (2 dof), over the rows where
    both are of the same sample (``record.matched``: a held estimate beside a later truth is no error of the
    estimator; in a per-node real-time run all 28 "wrong mode" rows were such); the others are counted."""
    have = np.ones(len(record.time_s), dtype=bool) if record.matched is None else np.asarray(record.matched, bool)
    truth = record.truth_state[have]
    err = record.state[have] - truth
    pose = np.hypot(err[:, 2], err[:, 3])
    vel = np.hypot(err[:, 6], err[:, 7])
    outside = np.abs(locus_distances(params, truth)) > MODE_CHECK_BAND_M
    wrong = record.assembly_mode[have] != record.truth_assembly_mode[have]
    cov = record.platform_covariance[have, :2, :2]
    e = err[:, 2:4]
    det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        nees = (cov[:, 1, 1] * e[:, 0] ** 2 - 2.0 * cov[:, 0, 1] * e[:, 0] * e[:, 1] + cov[:, 0, 0] * e[:, 1] ** 2) / det
    n = len(pose)
    return {
        "estimation_rms_pose_error_m": float(np.sqrt(np.mean(pose ** 2))) if n else math.nan,
        "estimation_max_pose_error_m": float(np.max(pose)) if n else math.nan,
        "estimation_rms_velocity_error_mps": float(np.sqrt(np.mean(vel ** 2))) if n else math.nan,
        "estimator_crossings": int(record.crossings),
        "plant_crossings": int(np.count_nonzero(np.diff(record.truth_assembly_mode))),
        "assembly_mode_mismatches_outside_band": int(np.count_nonzero(wrong & outside)),
        "assembly_mode_mismatch_periods": int(np.count_nonzero(wrong)),
        "ambiguous_stops": int(record.ambiguous_events),
        "ambiguous_periods": int(np.count_nonzero(record.ambiguous[have])),
        "estimation_unmatched_periods": int(np.count_nonzero(~have)),
        "estimation_consistency_failures": int(record.consistency_failures),
        "nees_pose_mean": float(np.mean(nees)) if n else math.nan,
        "nees_pose_in_95_fraction": float(np.mean((nees >= NEES_2DOF_95[0]) & (nees <= NEES_2DOF_95[1]))) if n
        else math.nan,
    }
