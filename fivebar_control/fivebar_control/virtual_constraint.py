"""Virtual-constraint-based control law in a Type 2 singularity (§§III-V, eqs. 8-36; five-bar §VI-B).

General law (n DOF, one degeneracy), :class:`GeneralVirtualConstraintLaw`:
  t_s   smallest right singular direction of A (its kernel on the locus, eq. 8), sign-continuous
  V     = [t_s^T; V_c] orthonormal (eq. 9);   A_s = A V_c^T (eq. 12, A_s^T = V_c A^T)
  xi    = V M_r x (eq. 14), xi_1 free, xi_c controlled;   xidd_1 = -t_s^T c_r (eq. 27)
  J_s   = -B^-1 A_s,  J_inv = -B^-1 A,  b = -B^-1 (Adot xd + Bdot qd)                (eq. 23)
  M_s   = J_s^T M_a J_inv M_r^-1 V_c^T + I
  c_s   = J_s^T (M_a b + c_a - M_a J_inv M_r^-1 t_s t_s^T c_r) + V_c c_r          (eq. 28, see notes)
  y     = xi_c - h(xi_1),  v = h' xidd_1 + h'' xid_1^2 - Kp y - Kd yd            (eqs. 31-34)
  tau   = (J_s^T)^+ (M_s v + c_s)                                                 (eq. 36)

Five-bar (eqs. 39-46): M_r = m I, c_r = 0, M_a = ZZ, c_a = f, so xidd_1 = 0 (eq. 44),
M_s = 1 + J_s^T ZZ J_s / m and c_s = J_s^T (ZZ b + f); :class:`VirtualConstraintController` evaluates
this in closed form (floats), and the tests check it against the general law.

The virtual constraint h (docs/paper-notes.md): the platform must stay on the planned straight
segment p0 + s d. In xi coordinates that line is xi_1 = m t_s.(p0 + s d), xi_c = m v_c.(p0 + s d), so
    h(xi_1) = m v_c.p0 + h' (xi_1 - m t_s.p0),   h' = (v_c.d) / (t_s.d),   h'' = 0,
and y = m n.(x - p0) / (t_s.d) with n the unit normal of the path: y is the (scaled) distance to the
planned path. For the paper's vertical crossing at x = 0 (t_s = (0, 1), d = (0, -1), p0 = (0, y0)) this
is the paper's xi_c = m x = 0. When the path is nearly orthogonal to t_s (|t_s.d| < 0.05), h' is
unbounded; h is then frozen at the nearest path point (h' = 0).
"""
from __future__ import annotations

import numpy as np

from fivebar_sim.kinematics import free_direction_2x2

from .ctc import check_gains
from .model import ControlModel, ModelEvaluationError, ModelTerms, PlatformState, finite_torque
from .trajectory import DesiredMotion

#: Below this |t_s . d| the straight-path constraint is frozen (h' = 0).
MIN_FREE_ALIGNMENT = 0.05


class StraightPathConstraint:
    """h(xi_1) keeping the platform on the line through ``point`` along unit ``tangent`` (n-DOF form)."""

    def __init__(self, point, tangent):
        self.point = np.asarray(point, dtype=float)
        self.tangent = np.asarray(tangent, dtype=float)

    def evaluate(self, t_s: np.ndarray, V_c: np.ndarray, M_r: np.ndarray, x: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(h, h', h'') at the current xi_1; arrays of size n - 1."""
        align = float(t_s @ self.tangent)
        if abs(align) >= MIN_FREE_ALIGNMENT:
            a0, a1 = t_s @ M_r @ self.point, t_s @ M_r @ self.tangent
            g0, g1 = V_c @ M_r @ self.point, V_c @ M_r @ self.tangent
            xi1 = t_s @ M_r @ x
            return g0 + (g1 / a1) * (xi1 - a0), g1 / a1, np.zeros_like(g0)
        nearest = self.point + self.tangent * float(self.tangent @ (x - self.point))
        g = V_c @ M_r @ nearest
        return g, np.zeros_like(g), np.zeros_like(g)


def orthonormal_rows(t_s: np.ndarray) -> np.ndarray:
    """V_c: rows completing t_s to an orthonormal basis (for n = 2: (t_y, -t_x) as in eq. 41)."""
    n = t_s.size
    if n == 2:
        return np.array([[t_s[1], -t_s[0]]])
    q, _ = np.linalg.qr(np.column_stack([t_s, np.eye(n)]))
    basis = q[:, 1:n]
    return basis.T


class GeneralVirtualConstraintLaw:
    """eqs. 8-36 for an n-DOF parallel robot with one degeneracy, on numpy arrays."""

    def __init__(self, kp: np.ndarray, kd: np.ndarray):
        self.kp, self.kd = np.atleast_2d(kp), np.atleast_2d(kd)
        self.previous_free_direction: np.ndarray | None = None

    def free_direction(self, A: np.ndarray) -> np.ndarray:
        t_s = np.linalg.svd(A)[2][-1]
        if self.previous_free_direction is not None and t_s @ self.previous_free_direction < 0.0:
            t_s = -t_s
        self.previous_free_direction = t_s
        return t_s

    def torque(self, *, A, B, bias, M_a, c_a, M_r, c_r, x, xd, constraint: StraightPathConstraint
               ) -> tuple[np.ndarray, dict]:
        t_s = self.free_direction(A)
        V_c = orthonormal_rows(t_s)
        B_inv = np.linalg.inv(B)
        A_s = A @ V_c.T
        J_s = -B_inv @ A_s
        J_inv = -B_inv @ A
        b = -B_inv @ bias
        M_r_inv = np.linalg.inv(M_r)
        xi1, xid1 = t_s @ M_r @ x, t_s @ M_r @ xd
        xi_c, xid_c = V_c @ M_r @ x, V_c @ M_r @ xd
        xidd1 = -t_s @ c_r                                                           # eq. 27
        M_s = J_s.T @ M_a @ J_inv @ M_r_inv @ V_c.T + np.eye(V_c.shape[0])
        c_s = J_s.T @ (M_a @ b + c_a - M_a @ J_inv @ M_r_inv @ t_s * (t_s @ c_r)) + V_c @ c_r
        h, dh, ddh = constraint.evaluate(t_s, V_c, M_r, x)
        y = xi_c - h                                                                 # eq. 31
        yd = xid_c - dh * xid1
        v = dh * xidd1 + ddh * xid1 ** 2 - self.kp @ y - self.kd @ yd                # eq. 34
        tau = np.linalg.pinv(J_s.T) @ (M_s @ v + c_s)                                # eq. 36
        return tau, {"free_direction": t_s, "xi_1": xi1, "y": y, "yd": yd}


class VirtualConstraintController:
    """u_vc (u1 of Fig. 3) for the five-bar, eqs. 39-46 in closed form with the path constraint h."""

    def __init__(self, model: ControlModel, kp: float = 900.0, kd: float = 60.0):
        self.model = model
        self.kp, self.kd = check_gains(kp, kd, "vc")
        self.free_direction = (0.0, 1.0)
        self.output = 0.0       # y of eq. 31 [kg m]
        self.output_rate = 0.0  # dy/dt [kg m/s]

    def torque(self, s: PlatformState, t: ModelTerms, d: DesiredMotion) -> tuple[float, float]:
        """Torque [N m] (eq. 36); :class:`ModelEvaluationError` if it is not finite (the law's state,
        t_s and y, then stays as it was)."""
        m = self.model
        tx, ty = free_direction_2x2(t.a11, t.a12, t.a21, t.a22, *self.free_direction)
        vx, vy = ty, -tx                                             # V_c (eq. 41)
        mass = m.m
        xi1, xid1 = mass * (tx * s.x + ty * s.y), mass * (tx * s.xd + ty * s.yd)
        xic, xidc = mass * (vx * s.x + vy * s.y), mass * (vx * s.xd + vy * s.yd)
        (px, py), (dx, dy) = d.path_point, d.path_tangent
        align = tx * dx + ty * dy
        if abs(align) >= MIN_FREE_ALIGNMENT:
            dh = (vx * dx + vy * dy) / align
            h = mass * (vx * px + vy * py) + dh * (xi1 - mass * (tx * px + ty * py))
        else:
            k = dx * (s.x - px) + dy * (s.y - py)
            dh, h = 0.0, mass * (vx * (px + k * dx) + vy * (py + k * dy))
        y, yd = xic - h, xidc - dh * xid1
        v = -self.kp * y - self.kd * yd                              # eq. 34 with xidd_1 = 0, h'' = 0
        j1 = -(t.a11 * vx + t.a12 * vy) / t.b1                      # J_s = -B^-1 A V_c^T
        j2 = -(t.a21 * vx + t.a22 * vy) / t.b2
        bb1, bb2 = -t.c1 / t.b1, -t.c2 / t.b2                        # b of eq. 23
        ms = 1.0 + (m.ZZ1 * j1 * j1 + m.ZZ2 * j2 * j2) / mass
        cs = j1 * (m.ZZ1 * bb1 + t.f1) + j2 * (m.ZZ2 * bb2 + t.f2)
        norm2 = j1 * j1 + j2 * j2
        if norm2 == 0.0:
            raise ModelEvaluationError("virtual-constraint law: J_s = -B^-1 A V_c^T is zero at this state")
        k = (ms * v + cs) / norm2                                    # (J_s^T)^+ = J_s / |J_s|^2
        tau = finite_torque(k * j1, k * j2, "virtual-constraint law")
        self.free_direction, self.output, self.output_rate = (tx, ty), y, yd
        return tau
