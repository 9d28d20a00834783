"""Forward dynamics of the closed five-bar in redundant coordinates, regular through Type 2.

Model (eqs. 37-38 with the sign of eqs. 2-3, see docs/paper-notes.md):
    ZZ qdd = tau - f(qd) + B^T lambda,     m xdd = A^T lambda,     A xd + B qd = 0.
Kinetic energy T = 1/2 (ZZ1 qd11^2 + ZZ2 qd21^2 + m |xd|^2); the plane is horizontal (no potential).

Two independent formulations of the same mechanism (the plant's default is :data:`DEFAULT_BACKEND`):
* :class:`PinocchioFiveBar` -- two serial RZ chains (q11, q12) and (q21, q22), the
  platform mass split m/2 at each distal tip, closed by a Pinocchio ``RigidConstraintModel`` and solved
  by ``constraintDynamics`` (proximal KKT; mu > 0 because the z row of a 3D point constraint is empty
  in a planar mechanism).
* :class:`RedundantKKTFiveBar` -- a hand KKT system in (q11, q21, x, y) with constant diagonal mass and
  the two loop constraints of eq. 1, solved in plain floats by its 2x2 Schur complement, a control period
  per compiled call (fivebar_sim.kkt_kernels, numba); several times faster than the Pinocchio call
  through Python (bench/bench_core.py), held against Pinocchio by the tests (accelerations to 1e-12
  relative, integrated trajectories through a crossing to 1e-7 rad).

In both, the loop-closure Jacobian keeps full rank at a Type 2 singularity (only its block A does not),
so the constrained accelerations stay bounded there. Drift is controlled by projecting positions and
velocities back onto the constraint manifold after each step.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from . import kkt_kernels
from .backends import DEFAULT_BACKEND
from .kinematics import FiveBarKinematics
from .parameters import FiveBarParameters


class FiveBarDynamicsBase:
    """Common interface: a state vector y = [z, zd] (8 values) in the formulation's own coordinates."""

    name = ""

    def __init__(self, params: FiveBarParameters):
        self.params = params
        self.kin = FiveBarKinematics(params)
        self.ZZ1, self.ZZ2 = params.actuated_link_inertia_kgm2
        self.m = params.platform_mass_kg
        #: f(qd) of eq. 37 as the plant applies it: identified + unmodelled friction [N m]
        self.friction_torque = params.plant_friction().friction_torque

    def net_actuator_torque(self, tau: tuple[float, float], qd11: float, qd21: float) -> tuple[float, float]:
        f1, f2 = self.friction_torque(qd11, qd21)
        return tau[0] - f1, tau[1] - f2

    def advance(self, y, tau: tuple[float, float], h: float, substeps: int) -> tuple[tuple, tuple]:
        """One control period: ``substeps`` RK4 steps of h [s] under the held torque, the projection, and
        the acceleration at the end of the period. Returns (y, acceleration)."""
        for _ in range(substeps):
            y = rk4_step(self, y, tau, h)
        y = self.project(y)
        return y, self.acceleration(y, tau)

    def project(self, y) -> tuple:
        """Drift control: a Gauss-Newton step of the positions onto phi = 0, then the velocities onto
        the constraint's tangent space (min-norm corrections G^T (G G^T)^-1 r)."""
        z = y[:4]
        g0, g1 = self.constraint_jacobian(z)
        r0, r1 = self.constraint_residual(z)
        l0, l1 = _min_norm_multipliers(g0, g1, r0, r1)
        z = (z[0] - g0[0] * l0 - g1[0] * l1, z[1] - g0[1] * l0 - g1[1] * l1,
             z[2] - g0[2] * l0 - g1[2] * l1, z[3] - g0[3] * l0 - g1[3] * l1)
        g0, g1 = self.constraint_jacobian(z)
        v = y[4:]
        r0 = g0[0] * v[0] + g0[1] * v[1] + g0[2] * v[2] + g0[3] * v[3]
        r1 = g1[0] * v[0] + g1[1] * v[1] + g1[2] * v[2] + g1[3] * v[3]
        l0, l1 = _min_norm_multipliers(g0, g1, r0, r1)
        return (*z, v[0] - g0[0] * l0 - g1[0] * l1, v[1] - g0[1] * l0 - g1[1] * l1,
                v[2] - g0[2] * l0 - g1[2] * l1, v[3] - g0[3] * l0 - g1[3] * l1)


def _min_norm_multipliers(g0, g1, r0: float, r1: float) -> tuple[float, float]:
    """(G G^T)^-1 r for the 2x4 Jacobian with rows g0, g1."""
    s00 = g0[0] * g0[0] + g0[1] * g0[1] + g0[2] * g0[2] + g0[3] * g0[3]
    s01 = g0[0] * g1[0] + g0[1] * g1[1] + g0[2] * g1[2] + g0[3] * g1[3]
    s11 = g1[0] * g1[0] + g1[1] * g1[1] + g1[2] * g1[2] + g1[3] * g1[3]
    return kkt_kernels.solve_symmetric_2x2(s00, s01, s11, r0, r1)


class PinocchioFiveBar(FiveBarDynamicsBase):
    """Full coordinates z = (q11, q12, q21, q22), Pinocchio closed-loop constraint dynamics."""

    name = "pinocchio"

    def __init__(self, params: FiveBarParameters, proximal_mu: float = 1e-8, proximal_iterations: int = 4):
        super().__init__(params)
        a, l = params.actuated_joint_distance_m, params.link_length_m
        eye = np.eye(3)
        model = pin.Model()
        tip = pin.SE3(eye, np.array([l, 0.0, 0.0]))
        joints = []
        for leg, side, zz in ((1, -1.0, self.ZZ1), (2, 1.0, self.ZZ2)):
            j_act = model.addJoint(0, pin.JointModelRZ(), pin.SE3(eye, np.array([side * a / 2, 0.0, 0.0])),
                                   f"q{leg}1")
            model.appendBodyToJoint(j_act, pin.Inertia(0.0, np.zeros(3), np.diag([0.0, 0.0, zz])),
                                    pin.SE3.Identity())
            j_pas = model.addJoint(j_act, pin.JointModelRZ(), tip, f"q{leg}2")
            model.appendBodyToJoint(j_pas, pin.Inertia(self.m / 2.0, np.array([l, 0.0, 0.0]), np.zeros((3, 3))),
                                    pin.SE3.Identity())
            joints.append(j_pas)
        self.model = model
        self.data = model.createData()
        cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model, joints[0], tip, joints[1], tip,
                                      pin.ReferenceFrame.LOCAL)
        self.constraint_models = pin.StdVec_RigidConstraintModel()
        self.constraint_models.append(cm)
        self.constraint_datas = pin.StdVec_RigidConstraintData()
        self.constraint_datas.append(cm.createData())
        pin.initConstraintDynamics(model, self.data, self.constraint_models, self.constraint_datas)
        self.prox = pin.ProximalSettings(1e-12, proximal_mu, proximal_iterations)
        self._q, self._v, self._tau = np.zeros(4), np.zeros(4), np.zeros(4)

    def state_from_platform(self, x: float, y: float, xd: float = 0.0, yd: float = 0.0) -> tuple:
        q11, q21 = self.kin.inverse_kinematics(x, y)
        q12, q22, _ = self.kin.passive_angles(q11, q21, x, y)
        G = np.array(self.constraint_jacobian((q11, q12, q21, q22)))
        v1 = np.linalg.solve(G[:, :2], [xd, yd])     # chain 1 produces the platform velocity
        v2 = np.linalg.solve(-G[:, 2:], [xd, yd])    # and so does chain 2
        return (q11, q12, q21, q22, float(v1[0]), float(v1[1]), float(v2[0]), float(v2[1]))

    def acceleration(self, y, tau: tuple[float, float]) -> tuple[float, float, float, float]:
        q, v, t = self._q, self._v, self._tau
        q[0], q[1], q[2], q[3] = y[0], y[1], y[2], y[3]
        v[0], v[1], v[2], v[3] = y[4], y[5], y[6], y[7]
        t[0], t[2] = self.net_actuator_torque(tau, y[4], y[6])
        a = pin.constraintDynamics(self.model, self.data, q, v, t, self.constraint_models,
                                   self.constraint_datas, self.prox)
        return float(a[0]), float(a[1]), float(a[2]), float(a[3])

    def constraint_residual(self, z) -> tuple[float, float]:
        """Chain 1 tip minus chain 2 tip [m]."""
        x1, y1, x2, y2 = self.kin.chain_tips(z[0], z[1], z[2], z[3])
        return x1 - x2, y1 - y2

    def constraint_jacobian(self, z):
        l = self.kin.l
        t1, t2 = z[0] + z[1], z[2] + z[3]
        s1, c1, s2, c2 = math.sin(z[0]), math.cos(z[0]), math.sin(z[2]), math.cos(z[2])
        st1, ct1, st2, ct2 = math.sin(t1), math.cos(t1), math.sin(t2), math.cos(t2)
        return ((-l * (s1 + st1), -l * st1, l * (s2 + st2), l * st2),
                (l * (c1 + ct1), l * ct1, -l * (c2 + ct2), -l * ct2))

    def loop_closure_error(self, y) -> float:
        """Distance between the two chains' tips [m]."""
        return math.hypot(*self.constraint_residual(y))

    def kinetic_energy(self, y) -> float:
        return float(pin.computeKineticEnergy(self.model, self.data, np.array(y[:4]), np.array(y[4:])))

    def joints(self, y, ydd):
        """(q11, q21, q12, q22, q13), their rates, and platform position/velocity/acceleration from chain 1."""
        q11, q12, q21, q22, qd11, qd12, qd21, qd22 = y
        q13 = math.atan2(math.sin(q21 + q22 - q11 - q12), math.cos(q21 + q22 - q11 - q12))
        pos = (q11, q21, q12, q22, q13)
        vel = (qd11, qd21, qd12, qd22, qd21 + qd22 - qd11 - qd12)
        x1, y1, _, _ = self.kin.chain_tips(q11, q12, q21, q22)
        xd = self.kin.platform_velocity(q11, q12, qd11, qd12)
        xdd = self.kin.platform_acceleration(q11, q12, qd11, qd12, ydd[0], ydd[1])
        return pos, vel, (x1, y1), xd, xdd


class RedundantKKTFiveBar(FiveBarDynamicsBase):
    """Independent formulation: z = (q11, q21, x, y), M = diag(ZZ1, ZZ2, m, m), constraint Jacobian [B A]."""

    name = "kkt"

    def state_from_platform(self, x: float, y: float, xd: float = 0.0, yd: float = 0.0) -> tuple:
        q11, q21 = self.kin.inverse_kinematics(x, y)
        A, B = self.kin.constraint_matrices(x, y, q11, q21)
        qd = -np.linalg.solve(B, A @ np.array([xd, yd]))
        return (q11, q21, float(x), float(y), float(qd[0]), float(qd[1]), float(xd), float(yd))

    def __init__(self, params: FiveBarParameters):
        super().__init__(params)
        self._k = kkt_kernels.model_constants(params, self.kin._base1x, self.kin._base2x)

    def advance(self, y, tau: tuple[float, float], h: float, substeps: int) -> tuple[tuple, tuple]:
        """The base class's period in one compiled call (kkt_kernels.period, the same arithmetic)."""
        return kkt_kernels.period(self._k, y, tau[0], tau[1], h, substeps)

    def acceleration(self, y, tau: tuple[float, float]) -> tuple[float, float, float, float]:
        return kkt_kernels.acceleration(self._k, _floats(y), float(tau[0]), float(tau[1]))

    def constraint_residual(self, z) -> tuple[float, float]:
        """phi_i = (|x - A_i2|^2 - l^2) / 2 [m^2]."""
        e1x, e1y, e2x, e2y = self.kin.elbows(z[0], z[1])
        l2 = self.kin.l ** 2
        return (0.5 * ((z[2] - e1x) ** 2 + (z[3] - e1y) ** 2 - l2),
                0.5 * ((z[2] - e2x) ** 2 + (z[3] - e2y) ** 2 - l2))

    def constraint_jacobian(self, z):
        """[B A] (eq. 1) as two rows over (q11, q21, x, y)."""
        r1x, r1y, r2x, r2y, b1, b2, _, _ = self.kin.constraint_terms(z[2], z[3], z[0], z[1])
        return ((b1, 0.0, r1x, r1y), (0.0, b2, r2x, r2y))

    def project(self, y) -> tuple:
        """The base class's min-norm projection, written for the sparsity of [B A] (kkt_kernels.project)."""
        return kkt_kernels.project(self._k, _floats(y))

    def loop_closure_error(self, y) -> float:
        """Largest | |x - A_i2| - l | [m]."""
        e1x, e1y, e2x, e2y = self.kin.elbows(y[0], y[1])
        return max(abs(math.hypot(y[2] - e1x, y[3] - e1y) - self.kin.l),
                   abs(math.hypot(y[2] - e2x, y[3] - e2y) - self.kin.l))

    def kinetic_energy(self, y) -> float:
        return 0.5 * (self.ZZ1 * y[4] ** 2 + self.ZZ2 * y[5] ** 2 + self.m * (y[6] ** 2 + y[7] ** 2))

    def joints(self, y, ydd):
        q11, q21, px, py, qd11, qd21, vx, vy = y
        q12, q22, q13 = self.kin.passive_angles(q11, q21, px, py)
        e1x, e1y, e2x, e2y = self.kin.elbows(q11, q21)
        l, l2 = self.kin.l, self.kin.l ** 2
        # angular rate of each distal link: cross(x - A_i2, xd - d(A_i2)/dt) / l^2
        w1 = ((px - e1x) * (vy - l * math.cos(q11) * qd11) - (py - e1y) * (vx + l * math.sin(q11) * qd11)) / l2
        w2 = ((px - e2x) * (vy - l * math.cos(q21) * qd21) - (py - e2y) * (vx + l * math.sin(q21) * qd21)) / l2
        return ((q11, q21, q12, q22, q13), (qd11, qd21, w1 - qd11, w2 - qd21, w2 - w1),
                (px, py), (vx, vy), (ydd[2], ydd[3]))


def _floats(y) -> tuple:
    """A state (any sequence of 8 numbers) as the tuple of floats the compiled kernels take."""
    return tuple(float(v) for v in y)


#: Every formulation by its name (backends.BACKEND_NAMES, the names a scenario may give).
BACKENDS = {PinocchioFiveBar.name: PinocchioFiveBar, RedundantKKTFiveBar.name: RedundantKKTFiveBar}


def make_dynamics(params: FiveBarParameters, backend: str = DEFAULT_BACKEND) -> FiveBarDynamicsBase:
    try:
        return BACKENDS[backend](params)
    except KeyError:
        raise ValueError(f"unknown dynamics backend {backend!r}; choose one of {sorted(BACKENDS)}") from None


def rk4_step(dyn: FiveBarDynamicsBase, y, tau: tuple[float, float], h: float) -> tuple:
    """One classical Runge-Kutta step of the constrained dynamics, torque held constant (ZOH)."""
    q0, q1, q2, q3, v0, v1, v2, v3 = y
    hh = 0.5 * h
    acceleration = dyn.acceleration
    a = acceleration(y, tau)
    k2v = (v0 + hh * a[0], v1 + hh * a[1], v2 + hh * a[2], v3 + hh * a[3])
    b = acceleration((q0 + hh * v0, q1 + hh * v1, q2 + hh * v2, q3 + hh * v3, *k2v), tau)
    k3v = (v0 + hh * b[0], v1 + hh * b[1], v2 + hh * b[2], v3 + hh * b[3])
    c = acceleration((q0 + hh * k2v[0], q1 + hh * k2v[1], q2 + hh * k2v[2], q3 + hh * k2v[3], *k3v), tau)
    k4v = (v0 + h * c[0], v1 + h * c[1], v2 + h * c[2], v3 + h * c[3])
    d = acceleration((q0 + h * k3v[0], q1 + h * k3v[1], q2 + h * k3v[2], q3 + h * k3v[3], *k4v), tau)
    s = h / 6.0
    return (q0 + s * (v0 + 2.0 * (k2v[0] + k3v[0]) + k4v[0]), q1 + s * (v1 + 2.0 * (k2v[1] + k3v[1]) + k4v[1]),
            q2 + s * (v2 + 2.0 * (k2v[2] + k3v[2]) + k4v[2]), q3 + s * (v3 + 2.0 * (k2v[3] + k3v[3]) + k4v[3]),
            v0 + s * (a[0] + 2.0 * (b[0] + c[0]) + d[0]), v1 + s * (a[1] + 2.0 * (b[1] + c[1]) + d[1]),
            v2 + s * (a[2] + 2.0 * (b[2] + c[2]) + d[2]), v3 + s * (a[3] + 2.0 * (b[3] + c[3]) + d[3]))
