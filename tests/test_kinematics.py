"""Kinematics of the five-bar (fivebar_sim.kinematics): closed-form IK/FK, eq. 1 matrices, Type 1/2 measures."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from fivebar_sim.kinematics import (FiveBarKinematics, UnreachableError, assembly_mode, inverse_condition_number,
                                    smallest_singular_direction, type1_measure, wrap_angle)
from fivebar_sim.parameters import WORKING_MODES, load_parameters

PARAMS = load_parameters()
KIN = FiveBarKinematics(PARAMS)
A_DIST, L = PARAMS.actuated_joint_distance_m, PARAMS.link_length_m


def sin_q13(kin, x, y):
    q11, q21 = kin.inverse_kinematics(x, y)
    return math.sin(kin.passive_angles(q11, q21, x, y)[2])


def type2_locus_y(kin, x, lo=0.05, hi=0.12):
    """y of the Type 2 locus (sin q13 = 0) on the vertical line through x, working mode of ``kin``."""
    return brentq(lambda y: sin_q13(kin, x, y), lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)


def angle_diff(a, b):
    return abs(wrap_angle(a - b))


def workspace_points(kin, branches, n=25):
    """Grid points reachable in a working mode, away from Type 1 (|sin q_i2| >= 0.05) and from Type 2
    (|sin q13| >= 0.05), where FK from the actuated angles is well conditioned."""
    pts = []
    for x in np.linspace(-0.12, 0.12, n):
        for y in np.linspace(-0.12, 0.17, n):
            try:
                q11, q21 = kin.inverse_kinematics(x, y, branches)
            except UnreachableError:
                continue
            q12, q22, q13 = kin.passive_angles(q11, q21, x, y)
            if min(abs(math.sin(q12)), abs(math.sin(q22)), abs(math.sin(q13))) >= 0.05:
                pts.append((float(x), float(y)))
    return pts


# ---- positions -------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", sorted(WORKING_MODES))
def test_fk_of_ik_is_identity_in_both_assembly_modes(mode):
    branches = WORKING_MODES[mode]
    pts = workspace_points(KIN, branches)
    assert len(pts) > 100
    seen_modes = set()
    for x, y in pts:
        q11, q21 = KIN.inverse_kinematics(x, y, branches)
        q12, q22, q13 = KIN.passive_angles(q11, q21, x, y)
        am = assembly_mode(q13)
        seen_modes.add(am)
        xf, yf = KIN.forward_kinematics(q11, q21, am)
        assert math.hypot(xf - x, yf - y) < 1e-12
        # the other assembly mode is a different point (mirror about the elbow line)
        xo, yo = KIN.forward_kinematics(q11, q21, -am)
        assert math.hypot(xo - x, yo - y) > 1e-6
    assert seen_modes == {-1, 1}


def test_ik_of_fk_is_identity():
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(400):
        q11, q21 = rng.uniform(-math.pi, math.pi, 2)
        for am in (1, -1):
            try:
                x, y = KIN.forward_kinematics(q11, q21, am)
            except UnreachableError:
                continue
            # each leg's branch, from the geometry: +1 when the elbow is left of A_i1 -> platform
            e1x, e1y, e2x, e2y = KIN.elbows(q11, q21)
            branches = []
            for (bx, by), (ex, ey) in zip(KIN.base, ((e1x, e1y), (e2x, e2y))):
                cross = (x - bx) * (ey - by) - (y - by) * (ex - bx)
                branches.append(1 if cross > 0 else -1)
            # stay away from the legs' Type 1 (stretched/folded) configurations, where IK is ill-posed
            q12, q22, q13 = KIN.passive_angles(q11, q21, x, y)
            if min(abs(math.sin(q12)), abs(math.sin(q22))) < 0.05:
                continue
            r11, r21 = KIN.inverse_kinematics(x, y, tuple(branches))
            assert angle_diff(r11, q11) < 1e-10 and angle_diff(r21, q21) < 1e-10
            assert assembly_mode(q13) == am
            checked += 1
    assert checked > 200


@pytest.mark.parametrize("mode", sorted(WORKING_MODES))
def test_passive_angles_close_the_loop_and_satisfy_eq40(mode):
    branches = WORKING_MODES[mode]
    for x, y in workspace_points(KIN, branches, n=15):
        q11, q21 = KIN.inverse_kinematics(x, y, branches)
        q12, q22, q13 = KIN.passive_angles(q11, q21, x, y)
        beta1, beta2 = q11 + q12 + q13, q21 + q22
        assert angle_diff(beta1, beta2) < 1e-12          # eq. 40, mod 2 pi
        x1, y1, x2, y2 = KIN.chain_tips(q11, q12, q21, q22)
        assert math.hypot(x1 - x, y1 - y) < 1e-12
        assert math.hypot(x2 - x, y2 - y) < 1e-12
        # each leg has its links of length l
        e1x, e1y, e2x, e2y = KIN.elbows(q11, q21)
        assert math.hypot(e1x - KIN.base[0][0], e1y) == pytest.approx(L, abs=1e-15)
        assert math.hypot(x - e1x, y - e1y) == pytest.approx(L, abs=1e-12)
        assert math.hypot(x - e2x, y - e2y) == pytest.approx(L, abs=1e-12)


# ---- eq. 1: A, B and the bias ------------------------------------------------------------------
def phi(kin, x, q):
    """Loop closure phi_i = (|x - A_i2(q_i1)|^2 - l^2) / 2."""
    e1x, e1y, e2x, e2y = kin.elbows(q[0], q[1])
    return np.array([0.5 * ((x[0] - e1x) ** 2 + (x[1] - e1y) ** 2 - kin.l ** 2),
                     0.5 * ((x[0] - e2x) ** 2 + (x[1] - e2y) ** 2 - kin.l ** 2)])


def test_A_and_B_are_the_jacobians_of_the_loop_closure():
    rng = np.random.default_rng(2)
    pts = workspace_points(KIN, KIN.branches, n=15)
    h = 1e-6
    for k in rng.choice(len(pts), 20, replace=False):
        x = np.array(pts[k])
        q = np.array(KIN.inverse_kinematics(*x))
        A, B = KIN.constraint_matrices(x[0], x[1], q[0], q[1])
        A_fd = np.column_stack([(phi(KIN, x + h * e, q) - phi(KIN, x - h * e, q)) / (2 * h) for e in np.eye(2)])
        B_fd = np.column_stack([(phi(KIN, x, q + h * e) - phi(KIN, x, q - h * e)) / (2 * h) for e in np.eye(2)])
        assert np.max(np.abs(A - A_fd)) < 1e-8 * L          # entries of A are O(l) [m]
        assert np.max(np.abs(B - B_fd)) < 1e-8 * L * L      # entries of B are O(l^2) [m^2/rad]
        assert B[0, 1] == 0.0 and B[1, 0] == 0.0
        # B_ii = -l^2 sin q_i2 (Type 1 <=> a leg stretched or folded)
        q12, q22, _ = KIN.passive_angles(q[0], q[1], *x)
        assert B[0, 0] == pytest.approx(-L * L * math.sin(q12), abs=1e-15)
        assert B[1, 1] == pytest.approx(-L * L * math.sin(q22), abs=1e-15)
        assert type1_measure(B[0, 0], B[1, 1], L) == pytest.approx(min(abs(math.sin(q12)), abs(math.sin(q22))), abs=1e-12)


def test_constraint_bias_is_the_time_derivative_term_of_eq1():
    """d/dt (A xd + B qd) = A xdd + B qdd + constraint_bias, along an arbitrary smooth motion."""
    x0, q0 = np.array([0.01, 0.12]), np.array(KIN.inverse_kinematics(0.01, 0.12))
    v, w = np.array([0.3, -0.7]), np.array([2.0, -1.5])
    acc, alpha = np.array([-1.1, 0.4]), np.array([5.0, 3.0])

    def motion(t):
        return (x0 + v * t + 0.5 * acc * t * t, v + acc * t, acc,
                q0 + w * t + 0.5 * alpha * t * t, w + alpha * t, alpha)

    def g(t):
        x, xd, _, q, qd, _ = motion(t)
        A, B = KIN.constraint_matrices(x[0], x[1], q[0], q[1])
        return A @ xd + B @ qd

    h = 1e-5
    for t in (0.0, 0.01, 0.03):
        x, xd, xdd, q, qd, qdd = motion(t)
        A, B = KIN.constraint_matrices(x[0], x[1], q[0], q[1])
        dg = (g(t + h) - g(t - h)) / (2 * h)
        bias = KIN.constraint_bias(x[0], x[1], xd[0], xd[1], q[0], q[1], qd[0], qd[1])
        expected = dg - A @ xdd - B @ qdd
        assert np.max(np.abs(bias - expected)) < 1e-8 * np.max(np.abs(bias))
        assert np.max(np.abs(bias)) > 1e-4  # the motion is not trivial


# ---- Type 2 locus ----------------------------------------------------------------------------
def test_type2_locus_on_the_symmetry_axis_matches_geometry():
    y_star = type2_locus_y(KIN, 0.0)
    # at x = 0 the elbows and the platform are collinear and horizontal: y = sqrt(a l - a^2/4)
    assert y_star == pytest.approx(math.sqrt(A_DIST * L - A_DIST ** 2 / 4), abs=1e-12)
    assert y_star == pytest.approx(0.0845, abs=5e-4)   # the figure
    # the locus separates the two assembly modes along the vertical line
    assert assembly_mode(KIN.passive_angles(*KIN.inverse_kinematics(0, y_star + 1e-3), 0, y_star + 1e-3)[2]) \
        != assembly_mode(KIN.passive_angles(*KIN.inverse_kinematics(0, y_star - 1e-3), 0, y_star - 1e-3)[2])


@pytest.mark.parametrize("x", [0.0, 0.025, -0.025, 0.01])
def test_on_type2_locus_A_is_singular_and_ts_is_normal_to_the_distal_links(x):
    y = type2_locus_y(KIN, x)
    if abs(x) == 0.025:
        assert y == pytest.approx(0.08, abs=1e-3)   # the figure
        assert y == pytest.approx(type2_locus_y(KIN, -x), abs=1e-13)  # mirror symmetry
    q11, q21 = KIN.inverse_kinematics(x, y)
    q12, q22, q13 = KIN.passive_angles(q11, q21, x, y)
    e1x, e1y, e2x, e2y = KIN.elbows(q11, q21)
    # aligned distal links: the elbows are 2 l apart
    assert math.hypot(e2x - e1x, e2y - e1y) == pytest.approx(2 * L, abs=1e-12)
    A, B = KIN.constraint_matrices(x, y, q11, q21)
    assert inverse_condition_number(*A.ravel()) < 1e-12
    t_s = smallest_singular_direction(A)
    assert np.linalg.norm(t_s) == pytest.approx(1.0, abs=1e-15)
    assert np.linalg.norm(A @ t_s) < 1e-12 * np.linalg.norm(A)
    beta = q21 + q22                     # eq. 40: orientation of the aligned distal links
    expected = np.array([-math.sin(beta), math.cos(beta)])   # first row of V, eq. 41
    assert min(np.linalg.norm(t_s - expected), np.linalg.norm(t_s + expected)) < 1e-12
    # eq. 39: A^T = [[cos b, -cos b], [sin b, -sin b]] up to the links' length l and a sign per row
    assert abs(abs(A[0] @ np.array([math.cos(beta), math.sin(beta)])) - L) < 1e-12
    assert abs(abs(A[1] @ np.array([math.cos(beta), math.sin(beta)])) - L) < 1e-12
    # B stays regular (Type 2 is not Type 1)
    assert type1_measure(B[0, 0], B[1, 1], L) > 0.5


def test_inverse_condition_grows_away_from_the_locus():
    y_star = type2_locus_y(KIN, 0.0)
    values = []
    for dy in (0.0, 1e-4, 1e-3, 1e-2):
        q11, q21 = KIN.inverse_kinematics(0.0, y_star + dy)
        values.append(inverse_condition_number(*KIN.constraint_matrices(0.0, y_star + dy, q11, q21)[0].ravel()))
    assert values == sorted(values) and values[0] < 1e-12 < values[1]


def test_closed_form_svd_measures_match_numpy():
    rng = np.random.default_rng(3)
    mats = [rng.normal(size=(2, 2)) for _ in range(300)]
    mats += [np.outer(rng.normal(size=2), rng.normal(size=2)) + 1e-9 * rng.normal(size=(2, 2)) for _ in range(50)]
    mats += [np.diag([2.0, 1.0]), np.diag([1.0, 3.0]), np.eye(2), np.array([[0.0, 1.0], [1.0, 0.0]])]
    for A in mats:
        _, s, vt = np.linalg.svd(A)
        assert inverse_condition_number(*A.ravel()) == pytest.approx(s[-1] / s[0], rel=1e-9, abs=1e-15)
        if s[0] - s[-1] > 1e-6 * s[0]:   # the direction is defined only when the singular values differ
            t = smallest_singular_direction(A)
            assert abs(abs(t @ vt[-1]) - 1.0) < 1e-9
            assert np.linalg.norm(A @ t) == pytest.approx(s[-1], rel=1e-9, abs=1e-15)
    assert inverse_condition_number(0.0, 0.0, 0.0, 0.0) == 0.0


def test_smallest_singular_direction_sign_follows_previous():
    rng = np.random.default_rng(4)
    for _ in range(100):
        A = rng.normal(size=(2, 2))
        t = smallest_singular_direction(A)
        for prev in (t, -t, t + 0.3 * rng.normal(size=2), -t + 0.3 * rng.normal(size=2)):
            if abs(prev @ t) < 1e-6:
                continue
            tp = smallest_singular_direction(A, previous=prev)
            assert tp @ prev > 0.0
            assert abs(abs(tp @ t) - 1.0) < 1e-12
    # continuity along a path across the locus: no flip between neighbouring samples
    y_star = type2_locus_y(KIN, 0.0)
    prev = None
    for y in np.linspace(y_star + 0.02, y_star - 0.02, 81):
        q11, q21 = KIN.inverse_kinematics(0.0, y)
        t = smallest_singular_direction(KIN.constraint_matrices(0.0, y, q11, q21)[0], prev)
        if prev is not None:
            assert t @ prev > 0.99
        prev = t


# ---- reach and Type 1 ----------------------------------------------------------------------
@pytest.mark.parametrize("point", [(0.0, 0.2), (0.3, 0.0), (-0.13, 0.12), (0.0, -0.19)])
def test_out_of_reach_points_raise(point):
    with pytest.raises(UnreachableError, match="out of reach of leg"):
        KIN.inverse_kinematics(*point)


def test_forward_kinematics_refuses_open_loops():
    # elbows further apart than 2 l: no closed configuration
    with pytest.raises(UnreachableError):
        KIN.forward_kinematics(math.pi, 0.0, 1)


def test_type1_measure_vanishes_when_a_leg_is_stretched():
    bx = KIN.base[0][0]
    prev = 1.0
    for frac in (0.99, 0.9999, 1 - 1e-8):
        r = 2 * L * frac
        x, y = bx + r * math.cos(1.2), r * math.sin(1.2)   # leg 1 almost stretched
        q11, q21 = KIN.inverse_kinematics(x, y)
        _, B = KIN.constraint_matrices(x, y, q11, q21)
        m = type1_measure(B[0, 0], B[1, 1], L)
        # |sin q12| = 2 sin(q12/2) cos(q12/2) with cos(q12/2) = r / 2l
        assert m == pytest.approx(2 * frac * math.sqrt(1 - frac ** 2), rel=1e-6)
        assert m < prev
        prev = m
    assert prev < 1e-3


def test_eq1_terms_of_a_run_are_the_per_sample_terms():
    """constraint_terms, platform_from_chains and inverse_condition_number take numpy arrays of samples
    (metrics, bag analysis) and give each sample's scalar result (the controllers' path)."""
    rng = np.random.default_rng(7)
    pts = workspace_points(KIN, KIN.branches, n=12)
    rows = []
    for x, y in pts:
        q11, q21 = KIN.inverse_kinematics(x, y)
        q12, q22, _ = KIN.passive_angles(q11, q21, x, y)
        rows.append((q11, q21, q12, q22, *rng.normal(size=4)))
    q11, q21, q12, q22, qd11, qd12, qd21, qd22 = np.array(rows).T
    px, py, vx, vy, gap = KIN.platform_from_chains(q11, q12, q21, q22, qd11, qd12, qd21, qd22)
    terms = KIN.constraint_terms(px, py, q11, q21, vx, vy, qd11, qd21)
    inv = inverse_condition_number(*terms[:4])
    assert isinstance(inv, np.ndarray) and inv.shape == (len(rows),)
    for k, row in enumerate(rows):
        scalar = KIN.platform_from_chains(row[0], row[2], row[1], row[3], *row[4:])
        assert np.allclose([px[k], py[k], vx[k], vy[k], gap[k]], scalar, rtol=1e-14, atol=1e-16)
        t = KIN.constraint_terms(*scalar[:2], row[0], row[1], *scalar[2:4], row[4], row[6])
        assert np.allclose([v[k] for v in terms], t, rtol=1e-13, atol=1e-16)
        assert inv[k] == pytest.approx(inverse_condition_number(*t[:4]), rel=1e-13)
        assert gap[k] < 1e-15                     # exact configurations close the loop
    assert inverse_condition_number(*(np.zeros(3),) * 4).tolist() == [0.0, 0.0, 0.0]
