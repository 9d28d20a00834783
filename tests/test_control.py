"""Control laws (fivebar_control): CTC (eq. 6), the virtual-constraint law (eqs. 8-36, five-bar eqs. 39-46),
the supervisor's blend (eq. 47), and what the model refuses to evaluate."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from fivebar_control.ctc import ComputedTorqueController
from fivebar_control.headless import simulate
from fivebar_control.model import MAX_LOOP_GAP, ControlModel, ModelEvaluationError, PlatformState
from fivebar_control.multi import ControlGains, MultiController
from fivebar_control.scenario import scenario_from_mapping
from fivebar_control.supervisor import NoFiniteCommandError, Supervisor, blend, blend_weight
from fivebar_control.trajectory import DesiredMotion
from fivebar_control.virtual_constraint import (GeneralVirtualConstraintLaw, StraightPathConstraint,
                                                VirtualConstraintController, orthonormal_rows)
from fivebar_sim.dynamics import RedundantKKTFiveBar
from fivebar_sim.kinematics import FiveBarKinematics, inverse_condition_number
from fivebar_sim.parameters import load_parameters
from fivebar_sim.plant import FiveBarPlant

PARAMS = load_parameters()
IDEAL = PARAMS.ideal_sensors()
KIN = FiveBarKinematics(PARAMS)
A_DIST, L, MASS = PARAMS.actuated_joint_distance_m, PARAMS.link_length_m, PARAMS.platform_mass_kg
ZZ = np.array(PARAMS.actuated_link_inertia_kgm2)
Y_LOCUS = math.sqrt(A_DIST * L - A_DIST ** 2 / 4)   # Type 2 locus at x = 0
IDEAL_SENSORS = {"sensors": {"encoder_resolution_rad": 0.0, "velocity_resolution_rad_s": 0.0,
                             "joint_position_noise_std_rad": 0.0, "joint_velocity_noise_std_rad_s": 0.0,
                             "imu_accel_noise_std_mps2": 0.0, "imu_gyro_noise_std_rad_s": 0.0}}


def platform_state(x, y, xd=0.0, yd=0.0):
    """Exact PlatformState of the working-mode configuration at (x, y) moving at (xd, yd)."""
    q11, q21 = KIN.inverse_kinematics(x, y)
    q12, q22, _ = KIN.passive_angles(q11, q21, x, y)
    A, B = KIN.constraint_matrices(x, y, q11, q21)
    qd = -np.linalg.solve(B, A @ np.array([xd, yd]))
    return PlatformState(q11, q21, q12, q22, float(qd[0]), float(qd[1]), x, y, xd, yd)


def kkt_state(s: PlatformState):
    return (s.q11, s.q21, s.x, s.y, s.qd11, s.qd21, s.xd, s.yd)


def desired(path_point, tangent, position=(0.0, 0.0), velocity=(0.0, 0.0), acceleration=(0.0, 0.0)):
    n = math.hypot(*tangent)
    return DesiredMotion(tuple(position), tuple(velocity), tuple(acceleration), tuple(path_point),
                         (tangent[0] / n, tangent[1] / n), 0)


# ---- computed torque control ---------------------------------------------------------------
@pytest.mark.parametrize("state", [(0.01, 0.13, 0.2, -0.1), (-0.02, 0.05, -0.3, 0.2), (0.0, 0.15, 0.0, 0.0)])
def test_ctc_with_the_exact_model_imposes_the_commanded_platform_acceleration(state):
    """Feedback linearisation (eq. 6): the plant's platform acceleration is xdd_d + Kd ev + Kp ep."""
    model = ControlModel(PARAMS)
    ctc = ComputedTorqueController(model, kp=900.0, kd=60.0)
    s = platform_state(*state)
    d = desired((0, 0), (1, 0), position=(s.x + 1e-3, s.y - 2e-3), velocity=(s.xd - 0.05, s.yd + 0.02),
                acceleration=(0.7, -0.4))
    tau = ctc.torque(s, model.terms(s), d)
    xdd = np.array(RedundantKKTFiveBar(PARAMS).acceleration(kkt_state(s), tau)[2:])
    expected = (np.array(d.acceleration) + 60.0 * (np.array(d.velocity) - [s.xd, s.yd])
                + 900.0 * (np.array(d.position) - [s.x, s.y]))
    assert np.max(np.abs(xdd - expected)) < 1e-9 * np.max(np.abs(expected))


def test_ctc_degenerates_on_the_type2_locus():
    model = ControlModel(PARAMS)
    s = platform_state(0.0, Y_LOCUS)
    t = model.terms(s)
    det = t.a11 * t.a22 - t.a12 * t.a21
    # asked to accelerate the platform along t_s = (0, 1), which no torque can do there
    tau = ComputedTorqueController(model).torque(s, t, desired((0, Y_LOCUS), (0, -1), position=(0.0, Y_LOCUS - 1e-3)))
    assert abs(det) < 1e-12 * (t.a11 ** 2 + t.a12 ** 2 + t.a21 ** 2 + t.a22 ** 2)
    # A^-T is unbounded there: the candidate is non-finite (det = 0) or absurdly large (det ~ rounding)
    finite = all(map(math.isfinite, tau))
    assert not finite or max(map(abs, tau)) > 1e3 * max(PARAMS.torque_limit_Nm)


def ctc_segment_run(control_period_s):
    data = {"waypoints": [[0.0, 0.15], [0.03, 0.13]], "segment_duration_s": 0.4, "controller": "ctc",
            "control_period_s": control_period_s, "substeps": 1, "hold_s": 0.05, "plant": IDEAL_SENSORS}
    scenario = scenario_from_mapping(data)
    assert scenario.planned_crossings() == 0
    _, summary = simulate(scenario)
    return summary


def test_ctc_tracks_a_singularity_free_segment():
    length = math.hypot(0.03, 0.02)
    fine = ctc_segment_run(2e-4)
    assert fine["max_tracking_error_m"] < 1e-4 * length
    assert fine["crossings_done"] == 0 and fine["min_inverse_condition"] > 0.5
    # the residual is the zero-order hold of the torque: first order in the control period
    coarse, medium = ctc_segment_run(1e-3), ctc_segment_run(5e-4)
    ratio = coarse["max_tracking_error_m"] / medium["max_tracking_error_m"]
    assert 1.8 < ratio < 2.2
    assert medium["max_tracking_error_m"] / fine["max_tracking_error_m"] == pytest.approx(2.5, rel=0.1)


def test_multicontroller_in_ctc_mode_is_the_ctc_alone():
    gains = ControlGains()
    mc = MultiController(PARAMS, gains, controller="ctc")
    plant = FiveBarPlant(IDEAL, (0.0, Y_LOCUS + 1e-3))
    joints, _ = plant.measure()
    d = desired((0, 0.15), (0, -1), position=(0.0, Y_LOCUS))
    out = mc.compute(joints.position, joints.velocity, d)
    assert out.sigma == 0.0 and out.torque == out.ctc_torque
    multi = MultiController(PARAMS, gains).compute(joints.position, joints.velocity, d)
    assert multi.sigma == 1.0 and multi.torque == multi.vc_torque
    with pytest.raises(ValueError, match="controller"):
        MultiController(PARAMS, gains, controller="pid")


# ---- virtual constraint: closed loop ----------------------------------------------------------
def analytic_output(y0, yd0, kp, kd, times):
    """Solution of eq. 35, ydd + Kd yd + Kp y = 0."""
    F = np.array([[0.0, 1.0], [-kp, -kd]])
    return np.array([(expm(F * t) @ np.array([y0, yd0]))[0] for t in times])


@pytest.mark.parametrize("kp,kd", [(900.0, 60.0), (1600.0, 30.0)])
def test_vc_output_follows_eq35_from_the_type2_locus(kp, kd):
    dt = 1e-4
    plant = FiveBarPlant(IDEAL, (1e-3, Y_LOCUS), control_period_s=dt, substeps=1)
    model = ControlModel(IDEAL)
    vc = VirtualConstraintController(model, kp=kp, kd=kd)
    d = desired((0.0, Y_LOCUS), (0.0, -1.0))     # vertical path through the locus at x = 0
    times, ys = [], []
    yd0 = None
    for _ in range(2001):
        joints, _ = plant.measure()
        s = model.state(joints.position, joints.velocity)
        tau = vc.torque(s, model.terms(s), d)
        if yd0 is None:
            yd0 = vc.output_rate
            r0 = inverse_condition_number(*KIN.constraint_matrices(s.x, s.y, s.q11, s.q21)[0].ravel())
        times.append(joints.stamp_s)
        ys.append(vc.output)
        plant.step(tau)
    ys = np.array(ys)
    assert r0 < 1e-3                              # started (next to) on the locus
    assert ys[0] == pytest.approx(MASS * 1e-3, rel=1e-3) and abs(yd0) < 1e-9   # y = m x for this path, at rest
    expected = analytic_output(ys[0], yd0, kp, kd, np.array(times))
    assert np.max(np.abs(ys - expected)) < 0.02 * abs(ys[0])
    truth = plant.truth()
    # y = m x for this path: the platform returned towards x = 0 as eq. 35 says ...
    assert truth.platform_position[0] == pytest.approx(expected[-1] / MASS, abs=0.02 * 1e-3)
    assert abs(truth.platform_position[0]) < 0.1 * 1e-3
    # ... while the free direction, at rest on the locus, stayed at rest (xidd_1 = 0, eq. 44)
    assert abs(truth.platform_position[1] - Y_LOCUS) < 1e-4


@pytest.mark.parametrize("state", [(0.0, Y_LOCUS, 0.0, 0.3), (0.0, Y_LOCUS, 0.05, -0.4),
                                   (0.0, Y_LOCUS, -0.02, 0.0)])
@pytest.mark.parametrize("path", [((0.002, 0.15), (0.0, -1.0)), ((0.002, 0.1), (0.1, -1.0))])
def test_vc_torque_imposes_the_controlled_acceleration_on_the_locus(state, path):
    """On the locus, eq. 36 makes the plant realise xidd_c = v (eq. 34) while xidd_1 = 0 (eq. 44),
    i.e. the output obeys eq. 35 exactly at that instant."""
    model = ControlModel(PARAMS)
    s = platform_state(*state)
    vc = VirtualConstraintController(model, kp=900.0, kd=60.0)
    d = desired(*path)
    tau = vc.torque(s, model.terms(s), d)
    xdd = np.array(RedundantKKTFiveBar(PARAMS).acceleration(kkt_state(s), tau)[2:])
    tx, ty = vc.free_direction
    t_s, v_c = np.array([tx, ty]), np.array([ty, -tx])
    (dx, dy) = d.path_tangent
    dh = (v_c @ [dx, dy]) / (t_s @ [dx, dy])
    xidd1, xiddc = MASS * t_s @ xdd, MASS * v_c @ xdd
    ydd = xiddc - dh * xidd1
    scale = 900.0 * abs(vc.output) + 60.0 * abs(vc.output_rate)
    assert abs(xidd1) < 1e-12 * (1.0 + scale)
    assert ydd == pytest.approx(-900.0 * vc.output - 60.0 * vc.output_rate, abs=1e-9 * scale)


# ---- virtual constraint: closed form vs general law -----------------------------------------
VC_STATES = [(0.0, Y_LOCUS, 0.0, 0.0), (0.0, Y_LOCUS, 0.1, -0.3), (0.001, Y_LOCUS + 2e-4, -0.05, 0.2),
             (0.02, 0.0810, 0.2, 0.1), (0.01, 0.12, -0.3, 0.2), (-0.02, 0.05, 0.1, 0.4)]
VC_PATHS = [((0.0, 0.15), (0.0, -1.0)), ((0.025, 0.125), (0.0, -1.0)), ((-0.025, 0.025), (0.0, 1.0)),
            ((0.0, 0.15), (-0.25, -1.0)), ((-0.02, Y_LOCUS), (1.0, 0.0))]   # the last is frozen (t_s . d ~ 0)


def general_inputs(s: PlatformState):
    A, B = KIN.constraint_matrices(s.x, s.y, s.q11, s.q21)
    bias = KIN.constraint_bias(s.x, s.y, s.xd, s.yd, s.q11, s.q21, s.qd11, s.qd21)
    return dict(A=A, B=B, bias=bias, M_a=np.diag(ZZ), c_a=np.array(PARAMS.friction_torque(s.qd11, s.qd21)),
                M_r=MASS * np.eye(2), c_r=np.zeros(2), x=np.array([s.x, s.y]), xd=np.array([s.xd, s.yd]))


@pytest.mark.parametrize("state", VC_STATES)
@pytest.mark.parametrize("path", VC_PATHS)
def test_five_bar_vc_equals_the_general_law(state, path):
    model = ControlModel(PARAMS)
    s = platform_state(*state)
    vc = VirtualConstraintController(model, kp=900.0, kd=60.0)
    law = GeneralVirtualConstraintLaw(np.array([[900.0]]), np.array([[60.0]]))
    d = desired(*path)
    tau = np.array(vc.torque(s, model.terms(s), d))
    law.previous_free_direction = np.array(vc.free_direction)
    inputs = general_inputs(s)
    tau_g, info = law.torque(**inputs, constraint=StraightPathConstraint(d.path_point, d.path_tangent))
    scale = 1e-3 + np.max(np.abs(tau_g))
    assert np.max(np.abs(tau - tau_g)) < 1e-9 * scale
    assert np.allclose(info["free_direction"], vc.free_direction, atol=1e-12)
    assert info["y"][0] == pytest.approx(vc.output, abs=1e-12)
    assert info["yd"][0] == pytest.approx(vc.output_rate, abs=1e-10)
    # eq. 28 with the five-bar terms of §VI-B, and the minimum-norm solution (eq. 29)
    A, B = inputs["A"], inputs["B"]
    t_s = info["free_direction"]
    V_c = np.array([[t_s[1], -t_s[0]]])
    A_s = A @ V_c.T
    J_s = -np.linalg.solve(B, A_s)                       # (2 x 1)
    b = -np.linalg.solve(B, inputs["bias"])
    M_s = 1.0 + (J_s.T @ np.diag(ZZ) @ J_s) / MASS
    c_s = J_s.T @ (np.diag(ZZ) @ b + inputs["c_a"])
    v = -900.0 * info["y"] - 60.0 * info["yd"]          # eq. 46 form: xidd_1 = 0 (eq. 44) and h'' = 0
    rhs = M_s @ v + c_s
    assert J_s.T @ tau_g == pytest.approx(rhs, rel=1e-9, abs=1e-12)
    perp = np.array([-J_s[1, 0], J_s[0, 0]])
    assert abs(perp @ tau_g) < 1e-9 * np.linalg.norm(perp) * scale      # tau in range(J_s): minimum norm


def random_spd(rng, n):
    X = rng.normal(size=(n, n))
    return X @ X.T + n * np.eye(n)


@pytest.mark.parametrize("seed", range(5))
def test_general_law_in_three_dof_realises_eq35_and_is_minimum_norm(seed):
    """A 3-DOF robot at a Type 2 singularity (A of rank 2) with a coupled, non-diagonal model: the law's
    torque, applied to the constrained dynamics tau = M_a qdd + c_a - B^T lambda, M_r xdd + c_r = A^T lambda,
    A xdd + B qdd + bias = 0, gives xidd_1 = -t_s^T c_r (eq. 27) and ydd + Kd yd + Kp y = 0 (eq. 35)."""
    rng = np.random.default_rng(seed)
    n = 3
    U, _ = np.linalg.qr(rng.normal(size=(n, n)))
    W, _ = np.linalg.qr(rng.normal(size=(n, n)))
    A = U @ np.diag([2.0, 0.7, 0.0]) @ W.T
    B = np.diag(rng.uniform(0.5, 2.0, n)) + 0.2 * rng.normal(size=(n, n))
    M_a, M_r = random_spd(rng, n), random_spd(rng, n)
    c_a, c_r, bias = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    x, xd = rng.normal(size=n), rng.normal(size=n)
    kp, kd = np.diag([900.0, 400.0]), np.diag([60.0, 35.0])
    point, tangent = rng.normal(size=n), W[:, 2] + 0.3 * rng.normal(size=n)
    constraint = StraightPathConstraint(point, tangent / np.linalg.norm(tangent))
    law = GeneralVirtualConstraintLaw(kp, kd)
    tau, info = law.torque(A=A, B=B, bias=bias, M_a=M_a, c_a=c_a, M_r=M_r, c_r=c_r, x=x, xd=xd,
                           constraint=constraint)
    t_s = info["free_direction"]
    assert np.linalg.norm(A @ t_s) < 1e-12 and abs(abs(t_s @ W[:, 2]) - 1.0) < 1e-12
    # forward dynamics under tau
    Z = np.zeros((n, n))
    K = np.block([[M_a, Z, -B.T], [Z, M_r, -A.T], [B, A, Z]])
    sol = np.linalg.solve(K, np.concatenate([tau - c_a, -c_r, -bias]))
    xdd = sol[n:2 * n]
    V_c = orthonormal_rows(t_s)
    assert np.allclose(V_c @ V_c.T, np.eye(n - 1), atol=1e-12) and np.allclose(V_c @ t_s, 0.0, atol=1e-12)
    xidd1, xiddc = t_s @ M_r @ xdd, V_c @ M_r @ xdd
    assert xidd1 == pytest.approx(-t_s @ c_r, abs=1e-9)
    h, dh, ddh = constraint.evaluate(t_s, V_c, M_r, x)
    assert np.all(dh != 0.0)                       # the constraint is not frozen here
    ydd = xiddc - dh * xidd1 - ddh * (t_s @ M_r @ xd) ** 2
    assert ydd == pytest.approx(-kp @ info["y"] - kd @ info["yd"], rel=1e-8, abs=1e-8)
    # the law's tau solves eq. 28 with the least norm: it lies in range(J_s), J_s = -B^-1 A V_c^T
    J_s = -np.linalg.solve(B, A @ V_c.T)
    null = np.linalg.svd(J_s.T)[2][-1]             # kernel of J_s^T (dimension 1 for n = 3)
    assert abs(null @ tau) < 1e-9 * np.linalg.norm(tau)
    # any other solution of J_s^T tau' = J_s^T tau is longer
    assert np.linalg.norm(tau + 0.1 * null) > np.linalg.norm(tau)


# ---- supervisor ------------------------------------------------------------------------------
@pytest.mark.parametrize("eps", [0.01, 0.1, 0.3])
def test_blend_weight_is_a_continuous_monotone_ramp(eps):
    assert blend_weight(0.0, eps) == 1.0
    assert blend_weight(eps, eps) == 1.0
    assert blend_weight(2 * eps, eps) == 0.0
    assert blend_weight(1.0, eps) == 0.0
    r = np.linspace(0.0, 1.0, 20001)
    w = np.array([blend_weight(v, eps) for v in r])
    assert np.all(w[r <= eps] == 1.0) and np.all(w[r >= 2 * eps] == 0.0)
    assert np.all(np.diff(w) <= 0.0)
    assert np.max(np.abs(np.diff(w))) <= (r[1] - r[0]) / eps * (1 + 1e-9)   # Lipschitz: no jump
    mid = (r > eps) & (r < 2 * eps)
    assert np.all((w[mid] > 0.0) & (w[mid] < 1.0))
    assert Supervisor(eps).weight(1.5 * eps) == pytest.approx(0.5)


def test_supervisor_refuses_bad_epsilon():
    for eps in (0.0, -0.1, 0.5, math.nan):
        with pytest.raises(ValueError, match="epsilon"):
            Supervisor(eps)


def test_blend_is_eq47_and_refuses_needed_non_finite_candidates():
    u_vc, u_ctc = (0.2, -0.1), (1.0, 0.5)
    assert blend(0.25, u_vc, u_ctc) == pytest.approx((0.25 * 0.2 + 0.75 * 1.0, 0.25 * -0.1 + 0.75 * 0.5))
    nan2 = (math.nan, math.nan)
    # a candidate with weight 0 is ignored
    assert blend(1.0, u_vc, nan2) == u_vc
    assert blend(0.0, nan2, u_ctc) == u_ctc
    assert blend(1.0, u_vc, (math.inf, 0.0)) == u_vc
    # a needed one is not
    for sigma, a, b in ((1.0, nan2, u_ctc), (0.0, u_vc, nan2), (0.5, u_vc, nan2), (0.5, (0.0, math.inf), u_ctc)):
        with pytest.raises(NoFiniteCommandError):
            blend(sigma, a, b)


def test_multicontroller_blends_on_the_locus_without_a_finite_ctc():
    """Exactly on the locus the CTC candidate degenerates; the multi-controller still returns the VC law."""
    mc = MultiController(PARAMS, ControlGains())
    s = platform_state(0.0, Y_LOCUS)
    pos = np.array([s.q11, s.q21, s.q12, s.q22, 0.0])
    vel = np.array([s.qd11, s.qd21, 0.0, 0.0, 0.0])
    out = mc.compute(pos, vel, desired((0.0, 0.15), (0.0, -1.0), position=(0.0, Y_LOCUS)))
    assert out.sigma == 1.0 and out.inverse_condition < 1e-12
    assert all(map(math.isfinite, out.torque)) and out.torque == out.vc_torque


# ---- states the model cannot evaluate --------------------------------------------------------
def assembled_joints(x, y, xd=0.0, yd=0.0):
    """Encoder arrays (q11, q21, q12, q22, q13) and rates of the exact configuration at (x, y)."""
    s = platform_state(x, y, xd, yd)
    q13 = KIN.passive_angles(s.q11, s.q21, x, y)[2]
    pos = [s.q11, s.q21, s.q12, s.q22, q13]
    e1x, e1y, e2x, e2y = KIN.elbows(s.q11, s.q21)
    w1 = ((x - e1x) * (yd - L * math.cos(s.q11) * s.qd11) - (y - e1y) * (xd + L * math.sin(s.q11) * s.qd11)) / L ** 2
    w2 = ((x - e2x) * (yd - L * math.cos(s.q21) * s.qd21) - (y - e2y) * (xd + L * math.sin(s.q21) * s.qd21)) / L ** 2
    return np.array(pos), np.array([s.qd11, s.qd21, w1 - s.qd11, w2 - s.qd21, w2 - w1])


def test_an_all_zero_joint_state_is_refused_not_divided_by():
    """Issue 9: zeros in every field (a JointState nobody measured) used to raise ZeroDivisionError."""
    mc = MultiController(PARAMS, ControlGains())
    d = desired((0.0, 0.15), (0.0, -1.0), position=(0.0, 0.15))
    with pytest.raises(ModelEvaluationError, match="not an assembly"):
        mc.compute(np.zeros(5), np.zeros(5), d)
    model = ControlModel(PARAMS)
    # the laws called on their own (as the candidate nodes do) get the same answer from the model
    with pytest.raises(ModelEvaluationError):
        model.state([0.0] * 5, [0.0] * 5)
    for position, velocity, rule in (([math.nan] * 5, [0.0] * 5, "not finite"), ([0.1] * 3, [0.0] * 5, "at least 4"),
                                     (["a"] * 5, [0.0] * 5, "at least 4"), ([0.0] * 5, [math.inf] * 5, "not finite")):
        with pytest.raises(ModelEvaluationError, match=rule):
            model.state(position, velocity)


def test_type1_singularity_and_an_open_loop_are_refused():
    model = ControlModel(PARAMS)
    # leg 1 stretched along the x axis (q11 = q12 = 0, platform at y = 0): b1 = 0 exactly, B singular
    stretched = PlatformState(0.0, 2.0, 0.0, 1.0, 0.0, 0.0, -A_DIST / 2 + 2 * L, 0.0, 0.0, 0.0)
    with pytest.raises(ModelEvaluationError, match="Type 1"):
        model.terms(stretched)
    # an assembled sample passes; opening its loop by more than the tolerance does not
    pos, vel = assembled_joints(0.01, 0.12)
    model.state(pos, vel)
    gap = MAX_LOOP_GAP * L
    opened = pos.copy()
    opened[2] += 1.5 * gap / L               # the distal link of leg 1 turns: its tip moves ~1.5 gap
    with pytest.raises(ModelEvaluationError, match="not an assembly"):
        model.state(opened, vel)


FUZZ_FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10.0, 10.0),
                        st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e150, 1e300, -1e308, math.pi]))
FUZZ_SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))


def check_laws(position, velocity, d):
    """Every law on one sample: a finite torque or ModelEvaluationError, never another error or a
    non-finite torque (the CTC candidate alone may be (nan, nan), its value where A^-T is not
    representable; the blend then refuses it unless its weight is 0)."""
    mc = MultiController(PARAMS, ControlGains())
    try:
        out = mc.compute(position, velocity, d)
    except ModelEvaluationError:
        out = None
    if out is not None:
        assert all(map(math.isfinite, out.torque)) and 0.0 <= out.sigma <= 1.0
    model = ControlModel(PARAMS)
    try:
        s = model.state(position, velocity)
        t = model.terms(s)
    except ModelEvaluationError:
        assert out is None
        return
    ctc = ComputedTorqueController(model).torque(s, t, d)
    assert all(map(math.isfinite, ctc)) or all(map(math.isnan, ctc))
    try:
        vc = VirtualConstraintController(model).torque(s, t, d)
        assert all(map(math.isfinite, vc))
    except ModelEvaluationError:
        assert out is None


@FUZZ_SETTINGS
@given(st.lists(FUZZ_FLOATS, min_size=5, max_size=5), st.lists(FUZZ_FLOATS, min_size=5, max_size=5))
def test_any_joint_state_gives_a_finite_command_or_a_model_error(position, velocity):
    check_laws(np.array(position), np.array(velocity), desired((0.0, 0.15), (0.0, -1.0), position=(0.0, 0.1)))


@FUZZ_SETTINGS
@given(st.floats(-0.04, 0.04), st.floats(0.03, 0.16), st.lists(FUZZ_FLOATS, min_size=5, max_size=5),
       st.floats(-1e-3, 1e-3), st.integers(0, 4))
def test_assembled_states_with_any_velocity_or_a_perturbed_joint(x, y, velocity, delta, joint):
    """Near the evaluable set: an assembled pose (also on the Type 2 locus) with arbitrary rates, one
    joint perturbed up to 1 mrad."""
    try:
        pos, vel = assembled_joints(x, y)
    except Exception:   # noqa: BLE001 - outside the working mode's workspace: not this property's input
        assume(False)
    pos[joint] += delta
    d = desired((0.0, 0.15), (0.0, -1.0), position=(x, y))
    check_laws(pos, vel, d)
    check_laws(pos, np.array(velocity), d)
    on_locus = assembled_joints(0.0, Y_LOCUS)
    check_laws(on_locus[0], np.array(velocity), d)
