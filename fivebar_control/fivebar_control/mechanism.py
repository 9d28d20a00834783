"""What a picture of the five-bar shows (paper Fig. 4), ROS-free: shared by the `mechanism` marker topic
and the replay page (`fivebar view`).

One :class:`MechanismFrame` per state sample: the base joints A11, A21, the elbows A12, A22, the platform
A13 (both chains averaged, as :func:`metrics.platform_positions`), the five links (A11-A12-A13-A22-A21
and the base A21-A11), the free direction t_s (smallest right singular vector of A, eq. 8) with the
supervisor weight sigma (eq. 47), the assembly mode (sign of sin q13, with the hysteresis of
:func:`metrics.assembly_modes`) and the working mode (the leg branches of the inverse kinematics).
The Type 2 locus of a working mode is :func:`type2_locus`. Colours: :data:`MODE_COLOURS` by assembly
mode; the platform and the base joints have colours used nowhere else (a screenshot can find them).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from fivebar_sim.kinematics import FiveBarKinematics, free_direction_2x2
from fivebar_sim.parameters import WORKING_MODES, FiveBarParameters

from .metrics import ASSEMBLY_MODE_HYSTERESIS, platform_positions

#: Links and elbows by assembly mode (+1: sin q13 > 0).
MODE_COLOURS = {1: "#1f77b4", -1: "#e66101"}
PLATFORM_COLOUR = "#ff00ff"
BASE_JOINT_COLOUR = "#00b050"
BASE_LINK_COLOUR = "#404040"
LOCUS_COLOUR = "#d62728"
PLANNED_PATH_COLOUR = "#8c8c8c"
FREE_DIRECTION_COLOUR = "#2ca02c"
#: Length of the t_s arrow at sigma = 1, in link lengths (the arrow is sigma * this * l long).
FREE_DIRECTION_ARROW_LINKS = 0.5


def colour_rgb(hex_colour: str) -> tuple[float, float, float]:
    """'#rrggbb' -> (r, g, b) in [0, 1]."""
    h = hex_colour.lstrip("#")
    return tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4))


@dataclasses.dataclass(frozen=True)
class MechanismFrame:
    """The drawing of one state sample [m]; ``free_direction`` is the unit t_s."""

    base: tuple[tuple[float, float], tuple[float, float]]
    elbows: tuple[tuple[float, float], tuple[float, float]]
    platform: tuple[float, float]
    free_direction: tuple[float, float]
    sigma: float
    assembly_mode: int
    working_mode: tuple[int, int]
    link_length_m: float

    @property
    def colour(self) -> str:
        return MODE_COLOURS[self.assembly_mode]

    def links(self) -> tuple[tuple[tuple[float, float], tuple[float, float]], ...]:
        """The five links as segments: A11-A12, A12-A13, A13-A22, A22-A21 and the base A21-A11."""
        (a11, a21), (a12, a22), p = self.base, self.elbows, self.platform
        return (a11, a12), (a12, p), (p, a22), (a22, a21), (a21, a11)

    def free_arrow_tip(self) -> tuple[float, float] | None:
        """End of the t_s arrow drawn from the platform, sigma * FREE_DIRECTION_ARROW_LINKS * l long;
        None when sigma = 0 (the VC law has no weight: nothing to show)."""
        if not self.sigma > 0.0:
            return None
        k = self.sigma * FREE_DIRECTION_ARROW_LINKS * self.link_length_m
        return self.platform[0] + k * self.free_direction[0], self.platform[1] + k * self.free_direction[1]


def working_mode_of(position) -> tuple[int, int]:
    """Leg branches of the inverse kinematics from encoder angles (JOINT_NAMES order): the branch +1
    folds the distal link clockwise of the proximal one, so branch_i = -sign(sin q_i2)."""
    return (-1 if math.sin(position[2]) > 0.0 else 1, -1 if math.sin(position[3]) > 0.0 else 1)


def workspace_box(params: FiveBarParameters) -> tuple[tuple[float, float], tuple[float, float]]:
    """A box holding every platform position both legs reach [m]."""
    a, l = params.actuated_joint_distance_m, params.link_length_m
    return (-a / 2 - 2 * l, a / 2 + 2 * l), (-2 * l, 2 * l)


def type2_locus(params: FiveBarParameters, branches: tuple[int, int], xlim, ylim,
                samples: int = 301) -> list[np.ndarray]:
    """Polylines (k, 2) [m] of the Type 2 locus (det A = 0 of eq. 1: distal links aligned, sin q13 = 0)
    of the working mode ``branches`` inside the box: the zero contour of det A / l^2 over a grid, A from
    the inverse kinematics of that working mode (FiveBarKinematics.inverse_kinematics_samples and
    constraint_terms)."""
    import contourpy
    mode = next(name for name, b in WORKING_MODES.items() if b == tuple(branches))
    kin = FiveBarKinematics(dataclasses.replace(params, working_mode=mode))
    xs = np.linspace(xlim[0], xlim[1], samples)
    ys = np.linspace(ylim[0], ylim[1], samples)
    X, Y = np.meshgrid(xs, ys)
    q11, q21, reachable = kin.inverse_kinematics_samples(X, Y)
    a11, a12, a21, a22, *_ = kin.constraint_terms(X, Y, np.where(reachable, q11, 0.0), np.where(reachable, q21, 0.0))
    z = np.ma.array((a11 * a22 - a12 * a21) / (kin.l * kin.l), mask=~reachable)
    return [np.asarray(seg) for seg in contourpy.contour_generator(xs, ys, z).lines(0.0) if len(seg) > 1]


class MechanismView:
    """Frames of a sequence of state samples: t_s keeps its sign from frame to frame and the assembly
    mode changes only past the hysteresis; Type 2 loci are computed once per working mode and box."""

    def __init__(self, params: FiveBarParameters, hysteresis: float = ASSEMBLY_MODE_HYSTERESIS):
        self.params = params
        self.kin = FiveBarKinematics(params)
        self.hysteresis = hysteresis
        self._t_s: tuple[float, float] = (0.0, 0.0)
        self._mode: int | None = None
        self._loci: dict = {}

    def frame(self, position, sigma: float) -> MechanismFrame:
        """The drawing of one sample: encoder angles (JOINT_NAMES order) [rad] and sigma."""
        q = np.asarray(position, dtype=float)
        if q.shape != (5,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint positions must be 5 finite angles (q11, q21, q12, q22, q13), got {position!r}")
        kin = self.kin
        e1x, e1y, e2x, e2y = kin.elbows(q[0], q[1])
        x, y = (float(v) for v in platform_positions(kin, q[None, :])[0])
        self._t_s = free_direction_2x2(x - e1x, y - e1y, x - e2x, y - e2y, *self._t_s)
        s = math.sin(q[4])
        if self._mode is None:
            self._mode = 1 if s >= 0.0 else -1
        elif self._mode > 0 and s < -self.hysteresis:
            self._mode = -1
        elif self._mode < 0 and s > self.hysteresis:
            self._mode = 1
        sigma = float(sigma) if math.isfinite(sigma) else 0.0
        return MechanismFrame(base=(kin.base[0], kin.base[1]), elbows=((e1x, e1y), (e2x, e2y)), platform=(x, y),
                              free_direction=self._t_s, sigma=min(max(sigma, 0.0), 1.0),
                              assembly_mode=self._mode, working_mode=working_mode_of(q), link_length_m=kin.l)

    def locus(self, working_mode: tuple[int, int], box=None, samples: int = 301) -> list[np.ndarray]:
        """type2_locus of ``working_mode`` in ``box`` (default: the whole workspace), cached."""
        box = workspace_box(self.params) if box is None else (tuple(box[0]), tuple(box[1]))
        key = (tuple(working_mode), box, samples)
        if key not in self._loci:
            self._loci[key] = type2_locus(self.params, working_mode, box[0], box[1], samples)
        return self._loci[key]
