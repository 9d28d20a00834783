"""The controllers' view of the robot: platform state from encoders and model terms of eqs. 1, 23, 37.

The platform pose is taken from the serial chains (actuated + passive encoders), averaged over both
legs: unlike the forward kinematics from (q11, q21) alone, this stays well-conditioned on the Type 2
locus, where the map q -> x degenerates.
"""
from __future__ import annotations

import dataclasses
import math

from fivebar_sim.kinematics import FiveBarKinematics
from fivebar_sim.parameters import FiveBarParameters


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


class ControlModel:
    """Identified-model form of eqs. 37-38 from a (possibly deliberately wrong) parameter set."""

    def __init__(self, params: FiveBarParameters):
        self.params = params
        self.kin = FiveBarKinematics(params)
        self.ZZ1, self.ZZ2 = params.actuated_link_inertia_kgm2
        self.m = params.platform_mass_kg

    def state(self, position, velocity) -> PlatformState:
        """From encoder arrays in JOINT_ORDER (q11, q21, q12, q22, q13)."""
        q11, q21, q12, q22 = float(position[0]), float(position[1]), float(position[2]), float(position[3])
        qd11, qd21, qd12, qd22 = float(velocity[0]), float(velocity[1]), float(velocity[2]), float(velocity[3])
        kin = self.kin
        x1, y1, x2, y2 = kin.chain_tips(q11, q12, q21, q22)
        v1x, v1y = kin.platform_velocity(q11, q12, qd11, qd12)
        v2x, v2y = kin.platform_velocity(q21, q22, qd21, qd22)
        return PlatformState(q11, q21, q12, q22, qd11, qd21, 0.5 * (x1 + x2), 0.5 * (y1 + y2),
                             0.5 * (v1x + v2x), 0.5 * (v1y + v2y))

    def terms(self, s: PlatformState) -> ModelTerms:
        l = self.kin.l
        bx1, bx2 = self.kin.base[0][0], self.kin.base[1][0]
        c1, s1, c2, s2 = math.cos(s.q11), math.sin(s.q11), math.cos(s.q21), math.sin(s.q21)
        r1x, r1y = s.x - bx1 - l * c1, s.y - l * s1   # x - A12
        r2x, r2y = s.x - bx2 - l * c2, s.y - l * s2   # x - A22
        b1 = -l * (r1y * c1 - r1x * s1)
        b2 = -l * (r2y * c2 - r2x * s2)
        v1x, v1y = s.xd + l * s1 * s.qd11, s.yd - l * c1 * s.qd11
        v2x, v2y = s.xd + l * s2 * s.qd21, s.yd - l * c2 * s.qd21
        bias1 = v1x * v1x + v1y * v1y + l * (r1x * c1 + r1y * s1) * s.qd11 * s.qd11
        bias2 = v2x * v2x + v2y * v2y + l * (r2x * c2 + r2y * s2) * s.qd21 * s.qd21
        f1, f2 = self.params.friction_torque(s.qd11, s.qd21)
        return ModelTerms(r1x, r1y, r2x, r2y, b1, b2, bias1, bias2, f1, f2)
