"""The controllers' view of the robot: platform state from encoders and model terms of eqs. 1, 23, 37.

The platform pose is taken from the serial chains (actuated + passive encoders), averaged over both
legs (:meth:`FiveBarKinematics.platform_from_chains`): unlike the forward kinematics from (q11, q21)
alone, this stays well-conditioned on the Type 2 locus, where the map q -> x degenerates.

A state sample the model cannot evaluate raises :class:`ModelEvaluationError` (never a
ZeroDivisionError or a NaN): non-numeric or non-finite readings, encoders whose two chains do not close
the loop (not an assembly of the mechanism), a Type 1 singularity (B singular) or terms that overflow.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from fivebar_sim.kinematics import FiveBarKinematics
from fivebar_sim.parameters import FiveBarParameters

#: Largest distance between the two chains' tips [fraction of the link length] of an evaluable sample;
#: encoder quantisation and noise open the measured loop by orders of magnitude less.
MAX_LOOP_GAP = 0.02
#: Largest sum of |q11|, |q21|, |q12|, |q22| [rad] (and of their rates [rad/s]) of an evaluable sample.
MAX_READING = 1e9


class ModelEvaluationError(ValueError):
    """A state sample the control model cannot evaluate; no command may be computed from it."""


@dataclasses.dataclass(slots=True)
class PlatformState:
    """Measured state [rad, rad/s, m, m/s]."""

    q11: float
    q21: float
    q12: float
    q22: float
    qd11: float
    qd21: float
    x: float
    y: float
    xd: float
    yd: float


@dataclasses.dataclass(slots=True)
class ModelTerms:
    """A (row-major a11, a12, a21, a22) [m], diagonal B (b1, b2) [m^2/rad], the bias Adot xd + Bdot qd
    (c1, c2) [m^2/s^2] and actuator friction f (f1, f2) [N m], all at one state sample."""

    a11: float
    a12: float
    a21: float
    a22: float
    b1: float
    b2: float
    c1: float
    c2: float
    f1: float
    f2: float


_JOINT_KEYS = ("q11", "q21", "q12", "q22")


def _readings(values, name: str) -> tuple[float, float, float, float]:
    """The first four readings (q11, q21, q12, q22 order) as finite floats."""
    try:
        if type(values) is np.ndarray and values.dtype == np.float64 and values.ndim == 1:
            a, b, c, d = values[:4].tolist()          # the plant's and the nodes' arrays: floats already
        else:
            a, b, c, d = float(values[0]), float(values[1]), float(values[2]), float(values[3])
    except (TypeError, ValueError, IndexError, KeyError, OverflowError) as exc:
        raise ModelEvaluationError(f"joint {name}: expected at least 4 numbers (q11, q21, q12, q22), "
                                   f"got {values!r} ({exc})") from None
    if not abs(a) + abs(b) + abs(c) + abs(d) <= MAX_READING:   # also false for a NaN
        for key, v in zip(_JOINT_KEYS, (a, b, c, d)):
            if not math.isfinite(v):
                raise ModelEvaluationError(f"joint {name} of {key} is not finite: {v!r}")
        raise ModelEvaluationError(f"joint {name}s {(a, b, c, d)!r}: beyond {MAX_READING:g} rad (rad/s) in sum, "
                                   "not a measurement")
    return a, b, c, d


class ControlModel:
    """Identified-model form of eqs. 37-38 from a (possibly deliberately wrong) parameter set."""

    def __init__(self, params: FiveBarParameters):
        self.params = params
        self.kin = FiveBarKinematics(params)
        self.ZZ1, self.ZZ2 = params.actuated_link_inertia_kgm2
        self.m = params.platform_mass_kg
        self.max_loop_gap_m = MAX_LOOP_GAP * params.link_length_m
        self._from_chains, self._terms = self.kin.platform_from_chains, self.kin.constraint_terms
        self._friction = params.friction_torque

    def state(self, position, velocity) -> PlatformState:
        """From encoder arrays in layout.JOINT_NAMES order (q11, q21, q12, q22, q13)."""
        q11, q21, q12, q22 = _readings(position, "position")
        qd11, qd21, qd12, qd22 = _readings(velocity, "velocity")
        x, y, xd, yd, gap = self._from_chains(q11, q12, q21, q22, qd11, qd12, qd21, qd22)
        if not gap <= self.max_loop_gap_m:
            raise ModelEvaluationError(
                f"joint positions (q11, q21, q12, q22) = ({q11:.6g}, {q21:.6g}, {q12:.6g}, {q22:.6g}) rad are "
                f"not an assembly of the five-bar: the chains' tips are {gap:.3g} m apart "
                f"(at most {self.max_loop_gap_m:.3g} m)")
        total = xd + yd
        if total - total != 0.0:
            raise ModelEvaluationError(f"platform velocity from the joint velocities overflows: ({xd!r}, {yd!r})")
        return PlatformState(q11, q21, q12, q22, qd11, qd21, x, y, xd, yd)

    def terms(self, s: PlatformState) -> ModelTerms:
        """A, B, bias (eq. 1, :meth:`FiveBarKinematics.constraint_terms`) and friction f (eq. 37)."""
        a11, a12, a21, a22, b1, b2, c1, c2 = self._terms(s.x, s.y, s.q11, s.q21, s.xd, s.yd, s.qd11, s.qd21)
        f1, f2 = self._friction(s.qd11, s.qd21)
        if b1 == 0.0 or b2 == 0.0:
            raise ModelEvaluationError(f"Type 1 singularity: B = diag({b1!r}, {b2!r}) is singular at "
                                       f"q11={s.q11:.6g}, q21={s.q21:.6g} rad")
        total = c1 + c2 + f1 + f2
        if total - total != 0.0:
            raise ModelEvaluationError(f"model terms overflow at this state: bias ({c1!r}, {c2!r}) m^2/s^2, "
                                       f"friction ({f1!r}, {f2!r}) N m")
        return ModelTerms(a11, a12, a21, a22, b1, b2, c1, c2, f1, f2)


def finite_torque(tau1: float, tau2: float, law: str) -> tuple[float, float]:
    """(tau1, tau2) [N m] if both are finite, else :class:`ModelEvaluationError` naming the law."""
    if not (math.isfinite(tau1) and math.isfinite(tau2)):
        raise ModelEvaluationError(f"{law}: torque ({tau1!r}, {tau2!r}) N m is not finite at this state")
    return tau1, tau2
