"""The multi-controller of Fig. 3: u = sigma u_vc + (1 - sigma) u_ctc (eq. 47) on one state sample."""
from __future__ import annotations

import dataclasses

from fivebar_sim.kinematics import inverse_condition_2x2
from fivebar_sim.parameters import FiveBarParameters

from .ctc import ComputedTorqueController
from .model import ControlModel
from .supervisor import Supervisor, blend
from .trajectory import DesiredMotion
from .virtual_constraint import VirtualConstraintController

CONTROLLERS = ("multi", "ctc")


@dataclasses.dataclass(frozen=True)
class ControlGains:
    """PD gains: CTC on the platform position [1/s^2, 1/s], VC on y of eq. 31 [1/s^2, 1/s]."""

    ctc_kp: float = 900.0
    ctc_kd: float = 60.0
    vc_kp: float = 900.0
    vc_kd: float = 60.0
    epsilon: float = 0.1


@dataclasses.dataclass(frozen=True)
class ControlOutput:
    torque: tuple[float, float]          # [N m], what the plant is sent
    sigma: float
    inverse_condition: float             # 1/cond(A) of the state sample
    ctc_torque: tuple[float, float]
    vc_torque: tuple[float, float]


class MultiController:
    """Supervisor + CTC + VC. ``controller='ctc'`` forces sigma = 0 (the CTC alone)."""

    def __init__(self, model_params: FiveBarParameters, gains: ControlGains = ControlGains(),
                 controller: str = "multi"):
        if controller not in CONTROLLERS:
            raise ValueError(f"controller: {controller!r} is not one of {CONTROLLERS}")
        self.controller = controller
        self.model = ControlModel(model_params)
        self.supervisor = Supervisor(gains.epsilon)
        self.ctc = ComputedTorqueController(self.model, gains.ctc_kp, gains.ctc_kd)
        self.vc = VirtualConstraintController(self.model, gains.vc_kp, gains.vc_kd)

    def sigma(self, inverse_condition: float) -> float:
        return self.supervisor.weight(inverse_condition) if self.controller == "multi" else 0.0

    def compute(self, position, velocity, desired: DesiredMotion) -> ControlOutput:
        """Torque from encoder arrays (JOINT_ORDER) and the desired motion of the same instant."""
        s = self.model.state(position, velocity)
        t = self.model.terms(s)
        r = inverse_condition_2x2(t.a11, t.a12, t.a21, t.a22)
        sigma = self.sigma(r)
        u_ctc = self.ctc.torque(s, t, desired)
        u_vc = self.vc.torque(s, t, desired)
        return ControlOutput(blend(sigma, u_vc, u_ctc), sigma, r, u_ctc, u_vc)
