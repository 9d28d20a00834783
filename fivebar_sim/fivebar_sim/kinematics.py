"""Closed-form kinematics of the five-bar (paper §VI-A, Fig. 4).

Frame: A11 = (-a/2, 0), A21 = (a/2, 0); actuated angles q11, q21 from the x axis; elbows
A_i2 = A_i1 + l (cos q_i1, sin q_i1); platform A13 = x. Passive angles (eq. 40 convention):
q12 = angle of A12->A13 minus q11, q22 = angle of A22->A13 minus q21, q13 = (q21 + q22) - (q11 + q12),
so beta = q11 + q12 + q13 = q21 + q22.

Loop closure phi_i = (|x - A_i2(q_i1)|^2 - l^2) / 2 = 0 gives eq. 1, A xd + B qd = 0, with
A = [(x - A12)^T; (x - A22)^T] and B = diag(-(x - A_i2) . dA_i2/dq_i1) = diag(-l^2 sin q_i2); the one
place these are computed is :func:`loop_constraint_terms` (floats, arrays of samples, compiled plant).
Type 2 (A singular) <=> sin q13 = 0: the distal links are aligned. Type 1 (B singular) <=> sin q_i2 = 0.
"""
from __future__ import annotations

import math

import numpy as np

from .parameters import FiveBarParameters


#: math for floats, numpy for arrays of samples (``_TRIG[type(v) is np.ndarray]``): one formula serves both.
_TRIG = (math, np)


class UnreachableError(ValueError):
    """A platform position that no configuration of the requested working mode reaches."""


def wrap_angle(angle: float) -> float:
    """Angle in (-pi, pi] (returned unchanged when it already is)."""
    if -math.pi < angle <= math.pi:
        return angle
    return math.atan2(math.sin(angle), math.cos(angle))


def loop_constraint_terms(l, base1x, base2x, x, y, c1, s1, c2, s2, xd, yd, qd11, qd21) -> tuple:
    """Eq. 1 terms (a11, a12, a21, a22, b1, b2, c1, c2) from cos/sin of q11, q21 (c1, s1, c2, s2): plain
    arithmetic, so one formula serves floats, numpy arrays and the compiled plant (fivebar_sim.kkt_kernels)."""
    r1x, r1y = x - base1x - l * c1, y - l * s1   # x - A12
    r2x, r2y = x - base2x - l * c2, y - l * s2   # x - A22
    # d/dt[(x - P) . (xd - Pd)] - (x - P) . (xdd - P' qdd) = |xd - Pd|^2 - (x - P) . P'' qd^2
    v1x, v1y = xd + l * s1 * qd11, yd - l * c1 * qd11      # xd - d(A12)/dt
    v2x, v2y = xd + l * s2 * qd21, yd - l * c2 * qd21
    return (r1x, r1y, r2x, r2y, -l * (r1y * c1 - r1x * s1), -l * (r2y * c2 - r2x * s2),
            v1x * v1x + v1y * v1y + l * (r1x * c1 + r1y * s1) * qd11 * qd11,
            v2x * v2x + v2y * v2y + l * (r2x * c2 + r2y * s2) * qd21 * qd21)


class FiveBarKinematics:
    """Geometry of one five-bar; all methods take and return SI floats or small numpy arrays."""

    def __init__(self, params: FiveBarParameters):
        self.a = params.actuated_joint_distance_m
        self.l = params.link_length_m
        self.base = ((-self.a / 2.0, 0.0), (self.a / 2.0, 0.0))
        self._base1x, self._base2x = self.base[0][0], self.base[1][0]
        self.branches = params.working_mode_branches

    # ---- positions (floats, or numpy arrays of samples) -------------------------------------
    def elbows(self, q11, q21) -> tuple:
        """(A12x, A12y, A22x, A22y) [m]."""
        trig = _TRIG[type(q11) is np.ndarray]
        l, (b1, b2) = self.l, self.base
        return (b1[0] + l * trig.cos(q11), l * trig.sin(q11),
                b2[0] + l * trig.cos(q21), l * trig.sin(q21))

    def _chain(self, base_x, q, q_passive, qd, qd_passive) -> tuple:
        """Tip position [m] and velocity [m/s] of one serial chain (actuated angle q, passive q_passive)."""
        trig = _TRIG[type(q) is np.ndarray]
        l, t, w = self.l, q + q_passive, qd + qd_passive
        c, s, ct, st = trig.cos(q), trig.sin(q), trig.cos(t), trig.sin(t)
        return base_x + l * c + l * ct, l * s + l * st, -l * s * qd - l * st * w, l * c * qd + l * ct * w

    def chain_tips(self, q11, q12, q21, q22) -> tuple:
        """Platform position reached by chain 1 and by chain 2 as open serial chains [m]."""
        x1, y1, _, _ = self._chain(self._base1x, q11, q12, 0.0, 0.0)
        x2, y2, _, _ = self._chain(self._base2x, q21, q22, 0.0, 0.0)
        return x1, y1, x2, y2

    def inverse_kinematics(self, x: float, y: float, branches: tuple[int, int] | None = None) -> tuple[float, float]:
        """Actuated angles (q11, q21) [rad] for platform (x, y) in a working mode (default: the configured one)."""
        branches = branches or self.branches
        out = []
        for (bx, by), branch, leg in zip(self.base, branches, (1, 2)):
            dx, dy = x - bx, y - by
            dist = math.hypot(dx, dy)
            if not (0.0 < dist < 2.0 * self.l):
                raise UnreachableError(
                    f"platform ({x:.4f}, {y:.4f}) m is out of reach of leg {leg}: distance {dist:.4f} m "
                    f"to its actuated joint, reachable range (0, {2 * self.l:.4f}) m")
            out.append(math.atan2(dy, dx) + branch * math.acos(dist / (2.0 * self.l)))
        return out[0], out[1]

    def inverse_kinematics_samples(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`inverse_kinematics` of the configured working mode for arrays of points [m]:
        (q11, q21, reachable); the angles are NaN where a leg does not reach."""
        angles, reachable = [], np.ones(np.shape(x), dtype=bool)
        for (bx, by), branch in zip(self.base, self.branches):
            dx, dy = x - bx, y - by
            dist = np.hypot(dx, dy)
            ok = (dist > 0.0) & (dist < 2.0 * self.l)
            reachable &= ok
            with np.errstate(invalid="ignore"):
                angles.append(np.where(ok, np.arctan2(dy, dx) + branch * np.arccos(dist / (2.0 * self.l)), np.nan))
        return angles[0], angles[1], reachable

    def forward_kinematics(self, q11: float, q21: float, assembly_mode: int) -> tuple[float, float]:
        """Platform (x, y) [m] from the actuated angles in an assembly mode (+1: sin q13 > 0)."""
        e1x, e1y, e2x, e2y = self.elbows(q11, q21)
        mx, my = 0.5 * (e1x + e2x), 0.5 * (e1y + e2y)
        ux, uy = e2x - e1x, e2y - e1y
        half = 0.5 * math.hypot(ux, uy)
        if half >= self.l or half == 0.0:
            raise UnreachableError(f"actuated angles ({q11:.4f}, {q21:.4f}) rad close no loop "
                                   f"(elbow distance {2 * half:.4f} m, links {self.l} m)")
        h = math.sqrt(self.l ** 2 - half ** 2)
        nx, ny = -uy / (2 * half), ux / (2 * half)  # unit normal to the elbow line, left of A12->A22
        # left of A12->A22 gives e1 x e2 > 0, i.e. sin q13 > 0
        s = 1.0 if assembly_mode > 0 else -1.0
        return mx + s * h * nx, my + s * h * ny

    def passive_angles(self, q11: float, q21: float, x: float, y: float) -> tuple[float, float, float]:
        """(q12, q22, q13) [rad] of eq. 40 for a closed configuration."""
        e1x, e1y, e2x, e2y = self.elbows(q11, q21)
        th1 = math.atan2(y - e1y, x - e1x)
        th2 = math.atan2(y - e2y, x - e2x)
        return wrap_angle(th1 - q11), wrap_angle(th2 - q21), wrap_angle(th2 - th1)

    # ---- first and second order ------------------------------------------------------------
    def constraint_terms(self, x, y, q11, q21, xd=0.0, yd=0.0, qd11=0.0, qd21=0.0) -> tuple:
        """Eq. 1 and its time derivative in one pass: (a11, a12, a21, a22, b1, b2, c1, c2).

        A = [(x - A12)^T; (x - A22)^T] [m], B = diag(b1, b2) [m^2/rad] and the bias c = Adot xd + Bdot qd
        [m^2/s^2] of A xdd + B qdd + c = 0. Floats, or numpy arrays of samples (then vectorised)."""
        trig = _TRIG[type(q11) is np.ndarray]
        return loop_constraint_terms(self.l, self._base1x, self._base2x, x, y, trig.cos(q11), trig.sin(q11),
                                     trig.cos(q21), trig.sin(q21), xd, yd, qd11, qd21)

    def constraint_matrices(self, x: float, y: float, q11: float, q21: float) -> tuple[np.ndarray, np.ndarray]:
        """A and B of eq. 1 (A xd + B qd = 0) as 2x2 arrays [m], [m^2/rad]."""
        a11, a12, a21, a22, b1, b2, _, _ = self.constraint_terms(x, y, q11, q21)
        return np.array([[a11, a12], [a21, a22]]), np.array([[b1, 0.0], [0.0, b2]])

    def constraint_bias(self, x: float, y: float, xd: float, yd: float,
                        q11: float, q21: float, qd11: float, qd21: float) -> np.ndarray:
        """Adot xd + Bdot qd [m^2/s^2]: the time derivative of eq. 1 is A xdd + B qdd + this = 0."""
        return np.array(self.constraint_terms(x, y, q11, q21, xd, yd, qd11, qd21)[6:])

    def platform_velocity(self, q11, q12, qd11, qd12) -> tuple:
        """Platform velocity [m/s] from one chain (well-conditioned at Type 2, unlike FK from q11, q21)."""
        return self._chain(0.0, q11, q12, qd11, qd12)[2:]

    def platform_from_chains(self, q11, q12, q21, q22, qd11=0.0, qd12=0.0, qd21=0.0, qd22=0.0) -> tuple:
        """Platform (x, y, xd, yd) [m, m/s] from both serial chains' encoders, averaged over the legs.

        Unlike the forward kinematics from (q11, q21) alone, this stays well-conditioned on the Type 2
        locus. Also returns the loop gap |tip 1 - tip 2| [m] (0 for an assembled mechanism)."""
        x1, y1, v1x, v1y = self._chain(self._base1x, q11, q12, qd11, qd12)
        x2, y2, v2x, v2y = self._chain(self._base2x, q21, q22, qd21, qd22)
        gap = _TRIG[type(q11) is np.ndarray].hypot(x1 - x2, y1 - y2)
        return 0.5 * (x1 + x2), 0.5 * (y1 + y2), 0.5 * (v1x + v2x), 0.5 * (v1y + v2y), gap

    def platform_acceleration(self, q11: float, q12: float, qd11: float, qd12: float,
                              qdd11: float, qdd12: float) -> tuple[float, float]:
        """Platform acceleration [m/s^2] from chain 1's joint motion."""
        l = self.l
        t, w, wd = q11 + q12, qd11 + qd12, qdd11 + qdd12
        s1, c1, st, ct = math.sin(q11), math.cos(q11), math.sin(t), math.cos(t)
        return (-l * (s1 * qdd11 + c1 * qd11 * qd11) - l * (st * wd + ct * w * w),
                l * (c1 * qdd11 - s1 * qd11 * qd11) + l * (ct * wd - st * w * w))


# ---- Type 1 / Type 2 measures ------------------------------------------------------------------
def inverse_condition_number(a11, a12, a21, a22):
    """1/cond(A) = sigma_min / sigma_max of A = [[a11, a12], [a21, a22]] (0 on the Type 2 locus).

    Closed form sigma^2 = (S -+ sqrt(S^2 - 4 det^2)) / 2, S = |A|_F^2; floats, or numpy arrays."""
    s = a11 * a11 + a12 * a12 + a21 * a21 + a22 * a22
    det = a11 * a22 - a12 * a21
    if isinstance(s, np.ndarray):
        smax2 = 0.5 * (s + np.sqrt(np.maximum(s * s - 4.0 * det * det, 0.0)))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(s == 0.0, 0.0, np.abs(det) / smax2)
    if s == 0.0:
        return 0.0
    smax2 = 0.5 * (s + math.sqrt(max(s * s - 4.0 * det * det, 0.0)))
    return abs(det) / smax2  # sigma_min = abs(det) / sigma_max


def smallest_singular_direction(A: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """Unit right singular vector of A's smallest singular value (t_s of eq. 8 on the locus).

    The sign is chosen continuous with ``previous`` (t_s . previous >= 0)."""
    tx, ty = free_direction_2x2(float(A[0, 0]), float(A[0, 1]), float(A[1, 0]), float(A[1, 1]),
                                *((0.0, 0.0) if previous is None else (float(previous[0]), float(previous[1]))))
    return np.array([tx, ty])


def free_direction_2x2(a: float, b: float, c: float, d: float, prev_x: float = 0.0, prev_y: float = 0.0
                       ) -> tuple[float, float]:
    """t_s of [[a, b], [c, d]] in closed form, sign continuous with (prev_x, prev_y) when given."""
    # A^T A = [[p, r], [r, s]]; its larger eigenvector is at phi, tan(2 phi) = 2r / (p - s)
    p, r, s = a * a + c * c, a * b + c * d, b * b + d * d
    phi = 0.5 * math.atan2(2.0 * r, p - s)
    tx, ty = -math.sin(phi), math.cos(phi)
    if tx * prev_x + ty * prev_y < 0.0:
        tx, ty = -tx, -ty
    return tx, ty


def type1_measure(b1: float, b2: float, link_length_m: float) -> float:
    """min_i |sin q_i2| = min_i |b_i| / l^2 from B = diag(b1, b2) of eq. 1 (0 on a Type 1 singularity)."""
    return min(abs(b1), abs(b2)) / link_length_m ** 2


def assembly_mode(q13: float) -> int:
    """+1 when sin q13 > 0 (distal links turn counter-clockwise from chain 1 to chain 2), else -1."""
    return 1 if math.sin(q13) > 0.0 else -1
