"""Supervisor of the multi-controller (eq. 47): proximity to Type 2 from 1/cond(A), and the blend.

The printed piecewise sigma of §VI-C gives sigma = 0 on the locus, contradicting the text ("equal to 1
in the singularity locus"); the continuous ramp implemented here gives the virtual-constraint law
weight 1 there (docs/paper-notes.md):
    sigma = 1                 if r <= eps
    sigma = 2 - r / eps       if eps < r < 2 eps
    sigma = 0                 if r >= 2 eps,          r = 1/cond(A).
:meth:`Supervisor.assess` and :func:`blend` are the one wiring of eq. 47, used by the headless
multi-controller and by the supervisor node alike.
"""
from __future__ import annotations

import math

from fivebar_msgs_py import rules
from fivebar_sim.kinematics import inverse_condition_number

from .model import ModelEvaluationError, ModelTerms

#: The multi-controller blends both laws; 'ctc' forces sigma = 0 (the CTC alone).
CONTROLLERS = ("multi", "ctc")


class NoFiniteCommandError(ModelEvaluationError):
    """A candidate that the blend needs is not finite: no torque may be sent."""


def blend_weight(inverse_condition: float, epsilon: float) -> float:
    """sigma(1/cond(A); eps), continuous, 1 on the Type 2 locus."""
    if inverse_condition <= epsilon:
        return 1.0
    if inverse_condition >= 2.0 * epsilon:
        return 0.0
    return 2.0 - inverse_condition / epsilon


def blend(sigma: float, u_vc, u_ctc) -> tuple[float, float]:
    """u = sigma u_vc + (1 - sigma) u_ctc (eq. 47); a candidate with weight 0 is ignored (it may be
    non-finite, e.g. the CTC's on the locus)."""
    if sigma >= 1.0:
        u = (float(u_vc[0]), float(u_vc[1]))
    elif sigma <= 0.0:
        u = (float(u_ctc[0]), float(u_ctc[1]))
    else:
        u = (sigma * u_vc[0] + (1.0 - sigma) * u_ctc[0], sigma * u_vc[1] + (1.0 - sigma) * u_ctc[1])
    if not (math.isfinite(u[0]) and math.isfinite(u[1])):
        raise NoFiniteCommandError(f"blended torque is not finite (sigma={sigma:.3g}, u_vc={tuple(u_vc)}, "
                                   f"u_ctc={tuple(u_ctc)})")
    return u


class Supervisor:
    """Chooses the weight of each law from the state sample's A (eq. 47)."""

    def __init__(self, epsilon: float = 0.1, controller: str = "multi"):
        rules.EPSILON.check(epsilon)
        if controller not in CONTROLLERS:
            raise ValueError(f"controller: {controller!r} is not one of {CONTROLLERS}")
        self.epsilon = float(epsilon)
        self.controller = controller

    def weight(self, inverse_condition: float) -> float:
        """sigma for 1/cond(A); always 0 with controller 'ctc'."""
        return blend_weight(inverse_condition, self.epsilon) if self.controller == "multi" else 0.0

    def assess(self, t: ModelTerms) -> tuple[float, float]:
        """(1/cond(A), sigma) of one state sample's model terms."""
        r = inverse_condition_number(t.a11, t.a12, t.a21, t.a22)
        return r, self.weight(r)
