"""Computed torque control in Cartesian space (eq. 6 with a PD on the platform position).

    xdd_c = xdd_d + Kd (xd_d - xd) + Kp (x_d - x)
    qdd   = J_inv xdd_c + b = -B^-1 (A xdd_c + Adot xd + Bdot qd)          (eq. 23)
    tau   = ZZ qdd + f - B^T A^-T m xdd_c                                 (eqs. 6, 37-38)
A^-T is unbounded on the Type 2 locus: that is the degeneracy the multi-controller avoids. There the
candidate is (nan, nan): the supervisor gives it no weight, and `supervisor.blend` refuses it if needed.
"""
from __future__ import annotations

import math

from fivebar_msgs_py import rules

from .model import ControlModel, ModelTerms, PlatformState
from .trajectory import DesiredMotion


def check_gains(kp: float, kd: float, name: str) -> tuple[float, float]:
    """(kp, kd) by their rules (fivebar_msgs_py.rules.KP, KD); RuleError names ``name``.kp / .kd."""
    return rules.KP.check(kp, f"{name}.kp"), rules.KD.check(kd, f"{name}.kd")


class ComputedTorqueController:
    """u_ctc (u2 of Fig. 3). Gains in 1/s^2 and 1/s."""

    def __init__(self, model: ControlModel, kp: float = 900.0, kd: float = 60.0):
        self.model = model
        self.kp, self.kd = check_gains(kp, kd, "ctc")

    def torque(self, s: PlatformState, t: ModelTerms, d: DesiredMotion) -> tuple[float, float]:
        """Torque candidate [N m]; (nan, nan) where A^-T m xdd_c is not representable (det A = 0 on the
        Type 2 locus, or overflow next to it). The model terms are evaluable (ControlModel.terms)."""
        p, v, a = d.position, d.velocity, d.acceleration
        ax = a[0] + self.kd * (v[0] - s.xd) + self.kp * (p[0] - s.x)
        ay = a[1] + self.kd * (v[1] - s.yd) + self.kp * (p[1] - s.y)
        m = self.model
        qdd1 = -(t.a11 * ax + t.a12 * ay + t.c1) / t.b1
        qdd2 = -(t.a21 * ax + t.a22 * ay + t.c2) / t.b2
        det = t.a11 * t.a22 - t.a12 * t.a21
        if det == 0.0:
            return math.nan, math.nan
        fx, fy = m.m * ax, m.m * ay
        lam1 = (t.a22 * fx - t.a21 * fy) / det   # A^T lambda = m xdd_c
        lam2 = (-t.a12 * fx + t.a11 * fy) / det
        tau1, tau2 = m.ZZ1 * qdd1 + t.f1 - t.b1 * lam1, m.ZZ2 * qdd2 + t.f2 - t.b2 * lam2
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            return math.nan, math.nan
        return tau1, tau2
