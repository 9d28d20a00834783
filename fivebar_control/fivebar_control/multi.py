"""The multi-controller of Fig. 3: u = sigma u_vc + (1 - sigma) u_ctc (eq. 47) on one state sample."""
from __future__ import annotations

import dataclasses
import typing

from fivebar_sim.parameters import FiveBarParameters

from .ctc import ComputedTorqueController
from .model import ControlModel
from .supervisor import CONTROLLERS, Supervisor, blend
from .trajectory import DesiredMotion
from .virtual_constraint import VirtualConstraintController

__all__ = ["CONTROLLERS", "ControlGains", "ControlOutput", "MultiController"]


@dataclasses.dataclass(frozen=True)
class ControlGains:
    """Gains of both laws and the supervisor's threshold: CTC on the platform position [1/s^2, 1/s],
    VC on y of eq. 31 [1/s^2, 1/s], and epsilon of the blend (eq. 47, on 1/cond(A))."""

    ctc_kp: float = 900.0
    ctc_kd: float = 60.0
    vc_kp: float = 900.0
    vc_kd: float = 60.0
    epsilon: float = 0.1


class ControlOutput(typing.NamedTuple):
    """One control period's answer (an immutable record)."""

    torque: tuple[float, float]          # [N m], what the plant is sent
    sigma: float
    inverse_condition: float             # 1/cond(A) of the state sample
    ctc_torque: tuple[float, float]
    vc_torque: tuple[float, float]


class MultiController:
    """Supervisor + CTC + VC. ``controller='ctc'`` forces sigma = 0 (the CTC alone).

    :meth:`compute` returns a finite torque or raises model.ModelEvaluationError (never another error)."""

    def __init__(self, model_params: FiveBarParameters, gains: ControlGains = ControlGains(),
                 controller: str = "multi"):
        self.supervisor = Supervisor(gains.epsilon, controller)
        self.controller = controller
        self.model = ControlModel(model_params)
        self.ctc = ComputedTorqueController(self.model, gains.ctc_kp, gains.ctc_kd)
        self.vc = VirtualConstraintController(self.model, gains.vc_kp, gains.vc_kd)

    def compute(self, position, velocity, desired: DesiredMotion) -> ControlOutput:
        """Torque from encoder arrays (layout.JOINT_NAMES order) and the desired motion of the same instant."""
        s = self.model.state(position, velocity)
        t = self.model.terms(s)
        r, sigma = self.supervisor.assess(t)
        u_ctc = self.ctc.torque(s, t, desired)
        u_vc = self.vc.torque(s, t, desired)
        return ControlOutput(blend(sigma, u_vc, u_ctc), sigma, r, u_ctc, u_vc)
