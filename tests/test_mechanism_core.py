"""The drawing geometry shared by the `mechanism` topic and the replay page (fivebar_control.mechanism)."""
import math

import numpy as np
import pytest

from fivebar_control import mechanism as mech
from fivebar_control.metrics import ASSEMBLY_MODE_HYSTERESIS
from fivebar_sim.kinematics import FiveBarKinematics
from fivebar_sim.parameters import load_parameters

PARAMS = load_parameters()
KIN = FiveBarKinematics(PARAMS)
L, A = PARAMS.link_length_m, PARAMS.actuated_joint_distance_m


def joints(x, y, branches=None):
    """Encoder angles (JOINT_NAMES order) of the platform at (x, y) in a working mode."""
    q11, q21 = KIN.inverse_kinematics(x, y, branches)
    q12, q22, q13 = KIN.passive_angles(q11, q21, x, y)
    return np.array([q11, q21, q12, q22, q13])


def a_matrix(frame):
    (e1x, e1y), (e2x, e2y) = frame.elbows
    x, y = frame.platform
    return np.array([[x - e1x, y - e1y], [x - e2x, y - e2y]])


@pytest.mark.parametrize("branches", [(1, 1), (1, -1), (-1, 1), (-1, -1)])
def test_frame_has_the_robots_links_and_working_mode(branches):
    for x, y in ((0.0, 0.15), (-0.025, 0.025), (0.03, 0.1)):
        f = mech.MechanismView(PARAMS).frame(joints(x, y, branches), 0.0)
        assert f.platform == pytest.approx((x, y), abs=1e-12)
        lengths = [math.dist(p, q) for p, q in f.links()]
        assert lengths == pytest.approx([L, L, L, L, A], abs=1e-12)        # four links of l, the base a
        assert f.base == ((-A / 2, 0.0), (A / 2, 0.0))
        assert f.working_mode == branches == mech.working_mode_of(joints(x, y, branches))


def test_free_direction_is_the_kernel_of_A_on_the_locus_and_keeps_its_sign():
    view = mech.MechanismView(PARAMS)
    (x0, y0), = [p for line in view.locus(KIN.branches) for p in line if abs(p[0]) < 2e-3][:1]
    f = view.frame(joints(x0, y0), 1.0)
    A_ = a_matrix(f)
    assert np.linalg.norm(A_ @ np.array(f.free_direction)) < 1e-2 * np.linalg.norm(A_, 2)
    assert math.hypot(*f.free_direction) == pytest.approx(1.0)
    # along the vertical path A -> B through the locus, t_s never flips from one sample to the next
    view = mech.MechanismView(PARAMS)
    previous = None
    for y in np.linspace(0.15, 0.035, 400):
        f = view.frame(joints(0.0, y), 0.5)
        _, _, vt = np.linalg.svd(a_matrix(f))
        assert abs(np.dot(vt[-1], f.free_direction)) == pytest.approx(1.0, abs=1e-9)   # smallest singular dir.
        if previous is not None:
            assert np.dot(previous, f.free_direction) > 0.0
        previous = f.free_direction


@pytest.mark.parametrize("sigma, length", [(0.0, None), (0.4, 0.4), (1.0, 1.0), (3.0, 1.0), (-1.0, None),
                                           (math.nan, None)])
def test_free_arrow_is_scaled_by_sigma(sigma, length):
    f = mech.MechanismView(PARAMS).frame(joints(0.0, 0.1), sigma)
    tip = f.free_arrow_tip()
    if length is None:
        assert tip is None and f.sigma == 0.0
    else:
        assert math.dist(tip, f.platform) == pytest.approx(length * mech.FREE_DIRECTION_ARROW_LINKS * L)


def test_colour_follows_the_assembly_mode_with_hysteresis():
    q = joints(0.0, 0.15)
    view = mech.MechanismView(PARAMS)
    h = ASSEMBLY_MODE_HYSTERESIS
    modes = []
    for s in (0.5, -0.5 * h, -2.0 * h, 0.5 * h, 2.0 * h):
        q[4] = math.asin(s)
        modes.append(view.frame(q, 0.0).assembly_mode)
    assert modes == [1, 1, -1, -1, 1]
    assert view.frame(q, 0.0).colour == mech.MODE_COLOURS[1] != mech.MODE_COLOURS[-1]


@pytest.mark.parametrize("branches", [(1, -1), (-1, 1)])
def test_type2_locus_is_where_the_distal_links_align_in_that_working_mode(branches):
    lines = mech.MechanismView(PARAMS).locus(branches, ((-0.08, 0.08), (-0.16, 0.16)), 401)
    pts = np.vstack(lines)
    assert len(pts) > 100
    # (the grid cannot resolve the locus within a few mm of A11, A21: the inverse kinematics degenerates
    # there, d -> 0)
    pts = pts[np.min([np.hypot(pts[:, 0] - bx, pts[:, 1]) for bx in (-A / 2, A / 2)], axis=0) > 5e-3]
    for x, y in pts[:: max(1, len(pts) // 50)]:
        q = joints(x, y, branches)
        assert abs(math.sin(q[4])) < 5e-3
    # ... and only there: in the opposite working mode the same points are mostly far from Type 2
    other = [abs(math.sin(joints(x, y, (-branches[0], -branches[1]))[4])) for x, y in pts[::10]]
    assert np.median(other) > 0.1


def test_bad_joint_positions_are_refused_by_name():
    view = mech.MechanismView(PARAMS)
    with pytest.raises(ValueError, match="joint positions"):
        view.frame([0.0, 1.0, math.nan, 0.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="joint positions"):
        view.frame([0.0, 1.0], 0.0)
