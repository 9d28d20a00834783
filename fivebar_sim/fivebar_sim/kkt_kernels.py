"""The KKT plant's hot path as plain float functions, compiled by numba (docs/dependencies.md).

One control period of :class:`fivebar_sim.dynamics.RedundantKKTFiveBar` -- RK4 substeps of the KKT
accelerations (eqs. 37-38 with eq. 1), the projection onto the loop constraints and the acceleration at
the end of the period -- runs in one compiled call, :func:`period`. The functions take floats and tuples
only, so the same source also runs as plain Python: ``@njit(cache=True, fastmath=False)`` keeps IEEE
order and rounding, and the compiled results equal the Python ones bit for bit (tests/test_dynamics.py).
Without numba (ImportError) the same functions run uncompiled, after one warning.

Compiled code is cached on disk (:func:`cache_dir`), so a process -- a cell node, a Dask worker --
compiles once per machine and loads the cache after that.

``k``, the model constants of :func:`model_constants`: (l, A11x, A21x, 1/ZZ1, 1/ZZ2, 1/m, fv1, fc1, fv2,
fc2, qd scale of the Coulomb tanh); ``y`` = (q11, q21, x, y, qd11, qd21, xd, yd) in SI units.
"""
from __future__ import annotations

import hashlib
import marshal
import math
import os
import tempfile
import warnings

from .kinematics import loop_constraint_terms
from .parameters import FiveBarParameters, actuator_friction

try:
    import numba
except ImportError:   # same functions, run by the interpreter (about 18x instead of 25x real time)
    numba = None
    warnings.warn("numba is not installed: the KKT plant runs uncompiled (slower, same results); "
                  "install the pinned requirements.txt", RuntimeWarning, stacklevel=2)

#: the cache's base dir when neither NUMBA_CACHE_DIR nor the sources' __pycache__ is writable (a read-only
#: install)
FALLBACK_CACHE_DIR = os.path.join(tempfile.gettempdir(), f"fivebar-numba-cache-{os.getuid()}")

#: whether the functions below are compiled (numba importable, and not switched off by NUMBA_DISABLE_JIT)
COMPILED = numba is not None and not numba.config.DISABLE_JIT


def _writable(path: str) -> bool:
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK)


def cache_dir() -> str | None:
    """Where numba caches the kernels: under NUMBA_CACHE_DIR, else the sources' ``__pycache__``, else
    :data:`FALLBACK_CACHE_DIR` (the first writable), in a subdir keyed by the code of the functions the
    kernels take from other modules -- numba checks a cached function against its own file only, so
    an edit of loop_constraint_terms or actuator_friction would otherwise load stale kernels."""
    code = b"".join(marshal.dumps(f.__code__) for f in (loop_constraint_terms, actuator_friction))
    key = hashlib.sha256(code).hexdigest()[:16]
    for base in (os.environ.get("NUMBA_CACHE_DIR"), os.path.join(os.path.dirname(__file__), "__pycache__"),
                 FALLBACK_CACHE_DIR):
        if base and _writable(base):
            return os.path.join(base, f"kkt_kernels-{key}")
    return None   # nothing writable: numba's own search (which refuses to cache, loudly)


if COMPILED:
    numba.config.CACHE_DIR = cache_dir() or numba.config.CACHE_DIR


def _compile(function):
    """``numba.njit(cache=True, fastmath=False)``, or the function itself without numba."""
    return function if numba is None else numba.njit(cache=True, fastmath=False)(function)


_terms = _compile(loop_constraint_terms)
_friction = _compile(actuator_friction)


def model_constants(params: FiveBarParameters, base1x: float, base2x: float) -> tuple:
    """``k`` for the plant: geometry, inverse diagonal mass and the plant's friction (identified +
    unmodelled, FiveBarParameters.plant_friction)."""
    f = params.plant_friction()
    zz1, zz2 = params.actuated_link_inertia_kgm2
    return tuple(float(v) for v in (
        params.link_length_m, base1x, base2x, 1.0 / zz1, 1.0 / zz2, 1.0 / params.platform_mass_kg,
        f.viscous_friction_Nms_per_rad[0], f.coulomb_friction_Nm[0], f.viscous_friction_Nms_per_rad[1],
        f.coulomb_friction_Nm[1], f.coulomb_velocity_scale_rad_s))


@_compile
def solve_symmetric_2x2(s00, s01, s11, r0, r1):
    """[[s00, s01], [s01, s11]]^-1 (r0, r1) by Cramer's rule."""
    det = s00 * s11 - s01 * s01
    return (s11 * r0 - s01 * r1) / det, (-s01 * r0 + s00 * r1) / det


@_compile
def acceleration(k, y, tau1, tau2):
    """(qdd11, qdd21, xdd, ydd) of ZZ qdd = tau - f(qd) + B^T lambda, m xdd = A^T lambda with
    A xdd + B qdd + c = 0 (eqs. 37-38, eq. 1), by the 2x2 Schur complement S = Phi M^-1 Phi^T of
    Phi = [B A]: S lambda = -c - Phi M^-1 F."""
    l, base1x, base2x, iz1, iz2, im, fv1, fc1, fv2, fc2, vs = k
    q11, q21, px, py, qd11, qd21, vx, vy = y
    t1 = tau1 - _friction(fv1, fc1, vs, qd11)
    t2 = tau2 - _friction(fv2, fc2, vs, qd21)
    r1x, r1y, r2x, r2y, b1, b2, c1, c2 = _terms(l, base1x, base2x, px, py, math.cos(q11), math.sin(q11),
                                               math.cos(q21), math.sin(q21), vx, vy, qd11, qd21)
    s00 = (r1x * r1x + r1y * r1y) * im + b1 * b1 * iz1
    s01 = (r1x * r2x + r1y * r2y) * im
    s11 = (r2x * r2x + r2y * r2y) * im + b2 * b2 * iz2
    lam1, lam2 = solve_symmetric_2x2(s00, s01, s11, -c1 - b1 * t1 * iz1, -c2 - b2 * t2 * iz2)
    return ((t1 + b1 * lam1) * iz1, (t2 + b2 * lam2) * iz2,
            (r1x * lam1 + r2x * lam2) * im, (r1y * lam1 + r2y * lam2) * im)


@_compile
def rk4(k, y, tau1, tau2, h):
    """One classical Runge-Kutta step, torque held (ZOH): the same arithmetic as dynamics.rk4_step."""
    q0, q1, q2, q3, v0, v1, v2, v3 = y
    hh = 0.5 * h
    a = acceleration(k, y, tau1, tau2)
    k2v = (v0 + hh * a[0], v1 + hh * a[1], v2 + hh * a[2], v3 + hh * a[3])
    b = acceleration(k, (q0 + hh * v0, q1 + hh * v1, q2 + hh * v2, q3 + hh * v3,
                         k2v[0], k2v[1], k2v[2], k2v[3]), tau1, tau2)
    k3v = (v0 + hh * b[0], v1 + hh * b[1], v2 + hh * b[2], v3 + hh * b[3])
    c = acceleration(k, (q0 + hh * k2v[0], q1 + hh * k2v[1], q2 + hh * k2v[2], q3 + hh * k2v[3],
                         k3v[0], k3v[1], k3v[2], k3v[3]), tau1, tau2)
    k4v = (v0 + h * c[0], v1 + h * c[1], v2 + h * c[2], v3 + h * c[3])
    d = acceleration(k, (q0 + h * k3v[0], q1 + h * k3v[1], q2 + h * k3v[2], q3 + h * k3v[3],
                         k4v[0], k4v[1], k4v[2], k4v[3]), tau1, tau2)
    s = h / 6.0
    return (q0 + s * (v0 + 2.0 * (k2v[0] + k3v[0]) + k4v[0]), q1 + s * (v1 + 2.0 * (k2v[1] + k3v[1]) + k4v[1]),
            q2 + s * (v2 + 2.0 * (k2v[2] + k3v[2]) + k4v[2]), q3 + s * (v3 + 2.0 * (k2v[3] + k3v[3]) + k4v[3]),
            v0 + s * (a[0] + 2.0 * (b[0] + c[0]) + d[0]), v1 + s * (a[1] + 2.0 * (b[1] + c[1]) + d[1]),
            v2 + s * (a[2] + 2.0 * (b[2] + c[2]) + d[2]), v3 + s * (a[3] + 2.0 * (b[3] + c[3]) + d[3]))


@_compile
def _sparse_multipliers(r1x, r1y, r2x, r2y, b1, b2, p0, p1):
    """(G G^T)^-1 p for G = [[b1, 0, r1x, r1y], [0, b2, r2x, r2y]]."""
    return solve_symmetric_2x2(b1 * b1 + r1x * r1x + r1y * r1y, r1x * r2x + r1y * r2y,
                               b2 * b2 + r2x * r2x + r2y * r2y, p0, p1)


@_compile
def project(k, y):
    """Drift control: a Gauss-Newton step of the positions onto phi_i = (|x - A_i2|^2 - l^2) / 2 = 0, then
    the velocities onto [B A] v = 0 (min-norm corrections G^T (G G^T)^-1 r, written for the sparsity of
    G = [B A], whose rows of A are r_i = x - A_i2)."""
    l, base1x, base2x = k[0], k[1], k[2]
    q11, q21, px, py, qd11, qd21, vx, vy = y
    r1x, r1y, r2x, r2y, b1, b2, _, _ = _terms(l, base1x, base2x, px, py, math.cos(q11), math.sin(q11),
                                             math.cos(q21), math.sin(q21), 0.0, 0.0, 0.0, 0.0)
    l2 = l * l
    m0, m1 = _sparse_multipliers(r1x, r1y, r2x, r2y, b1, b2, 0.5 * (r1x * r1x + r1y * r1y - l2),
                                 0.5 * (r2x * r2x + r2y * r2y - l2))
    q11, q21 = q11 - b1 * m0, q21 - b2 * m1
    px, py = px - r1x * m0 - r2x * m1, py - r1y * m0 - r2y * m1
    r1x, r1y, r2x, r2y, b1, b2, _, _ = _terms(l, base1x, base2x, px, py, math.cos(q11), math.sin(q11),
                                             math.cos(q21), math.sin(q21), 0.0, 0.0, 0.0, 0.0)
    m0, m1 = _sparse_multipliers(r1x, r1y, r2x, r2y, b1, b2, b1 * qd11 + r1x * vx + r1y * vy,
                                 b2 * qd21 + r2x * vx + r2y * vy)
    return (q11, q21, px, py, qd11 - b1 * m0, qd21 - b2 * m1, vx - r1x * m0 - r2x * m1, vy - r1y * m0 - r2y * m1)


@_compile
def period(k, y, tau1, tau2, h, substeps):
    """One control period: ``substeps`` RK4 steps of length h [s], the projection, and the acceleration
    at the end under the torque held during the period. Returns (y, (qdd11, qdd21, xdd, ydd))."""
    for _ in range(substeps):
        y = rk4(k, y, tau1, tau2, h)
    y = project(k, y)
    return y, acceleration(k, y, tau1, tau2)
