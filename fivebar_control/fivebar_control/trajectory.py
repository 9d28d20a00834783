"""Quintic point-to-point segments through waypoints (paper §VI-D).

Each segment is a straight line p(t) = p0 + (p1 - p0) s(tau), tau = t / T, with the quintic time law
s = 10 tau^3 - 15 tau^4 + 6 tau^5 (null velocity and acceleration at both ends). Nothing here knows
about Type 2 singularities: the multi-controller handles the crossings. Waypoints are validated:
unreachable points and segments that pass through a Type 1 singularity of the working mode are refused.
"""
from __future__ import annotations

import bisect
import dataclasses
import math
import typing
from typing import Sequence

import numpy as np

from fivebar_sim.kinematics import FiveBarKinematics, UnreachableError, assembly_mode, type1_measure
from fivebar_sim.parameters import FiveBarParameters

#: The paper's waypoints [m] (§VI-D) and its sequence A-B-A-B-A-C-D-A-F-E-A (Fig. 5).
PAPER_WAYPOINTS = {"A": (0.0, 0.15), "B": (0.0, 0.035), "C": (-0.025, 0.025), "D": (-0.025, 0.125),
                   "E": (0.025, 0.125), "F": (0.025, 0.025)}
PAPER_SEQUENCE = "ABABACDAFEA"

#: A segment closer than this to a Type 1 singularity (min |sin q_i2|) is refused.
TYPE1_MARGIN = 0.05
#: Path samples per segment used for validation and crossing counting.
PATH_SAMPLES = 400


class TrajectoryError(ValueError):
    """Unreachable waypoint or infeasible segment; the message names it."""


class DesiredMotion(typing.NamedTuple):
    """Desired platform motion at one instant [m, m/s, m/s^2] and the straight path it lies on
    (an immutable record, one per control period)."""

    position: tuple[float, float]
    velocity: tuple[float, float]
    acceleration: tuple[float, float]
    path_point: tuple[float, float]    # start of the active segment
    path_tangent: tuple[float, float]  # unit direction of the active segment
    segment_index: int


def quintic(tau: float) -> tuple[float, float, float]:
    """s, ds/dtau, d2s/dtau2 of the rest-to-rest quintic."""
    tau = min(max(tau, 0.0), 1.0)
    t2, t3 = tau * tau, tau * tau * tau
    return (10 * t3 - 15 * t3 * tau + 6 * t3 * t2, 30 * t2 - 60 * t3 + 30 * t2 * t2,
            60 * tau - 180 * t2 + 120 * t3)


@dataclasses.dataclass(frozen=True)
class QuinticSegment:
    start: tuple[float, float]
    end: tuple[float, float]
    start_time_s: float
    duration_s: float
    tangent: tuple[float, float] = dataclasses.field(init=False)   # unit direction start -> end

    def __post_init__(self) -> None:
        dx, dy = self.end[0] - self.start[0], self.end[1] - self.start[1]
        n = math.hypot(dx, dy)
        object.__setattr__(self, "tangent", (dx / n, dy / n))

    def sample(self, t: float, index: int) -> DesiredMotion:
        s, ds, dds = quintic((t - self.start_time_s) / self.duration_s)
        (x0, y0), (x1, y1) = self.start, self.end
        dx, dy, T = x1 - x0, y1 - y0, self.duration_s
        v, a = ds / T, dds / (T * T)
        return DesiredMotion((x0 + s * dx, y0 + s * dy), (v * dx, v * dy), (a * dx, a * dy),
                             (x0, y0), self.tangent, index)


def path_assembly_modes(kin: FiveBarKinematics, start, end, samples: int = PATH_SAMPLES) -> np.ndarray:
    """Assembly mode (sign of sin q13) of the working-mode configuration along a straight path."""
    modes = np.empty(samples + 1, dtype=int)
    for k, s in enumerate(np.linspace(0.0, 1.0, samples + 1)):
        x, y = (1 - s) * start[0] + s * end[0], (1 - s) * start[1] + s * end[1]
        q11, q21 = kin.inverse_kinematics(x, y)
        modes[k] = assembly_mode(kin.passive_angles(q11, q21, x, y)[2])
    return modes


class QuinticTrajectory:
    """Rest-to-rest quintic segments through ``waypoints`` (the first is the start), then a hold."""

    def __init__(self, params: FiveBarParameters, waypoints: Sequence[Sequence[float]],
                 segment_duration_s: float | Sequence[float] = 0.4, start_time_s: float = 0.0):
        self.kin = FiveBarKinematics(params)
        pts = self._validate_points(waypoints)
        n = len(pts) - 1
        if isinstance(segment_duration_s, (int, float)) and not isinstance(segment_duration_s, bool):
            durations = [float(segment_duration_s)] * n
        else:
            durations = [float(d) for d in segment_duration_s]
            if len(durations) != n:
                raise TrajectoryError(f"segment_duration_s: {len(durations)} durations given for {n} segments")
        for i, d in enumerate(durations):
            if not (math.isfinite(d) and d > 0.0):
                raise TrajectoryError(f"segment_duration_s[{i}]: must be a positive number of seconds, got {d!r}")
        self.segments: list[QuinticSegment] = []
        t = float(start_time_s)
        for i in range(n):
            self._validate_segment(i, pts[i], pts[i + 1])
            self.segments.append(QuinticSegment(tuple(pts[i].tolist()), tuple(pts[i + 1].tolist()), t, durations[i]))
            t += durations[i]
        self.waypoints = pts
        self.end_time_s = t
        self._starts = [s.start_time_s for s in self.segments]

    def _validate_points(self, waypoints) -> list[np.ndarray]:
        try:
            pts = [np.array(p, dtype=float).reshape(2) for p in waypoints]
        except (TypeError, ValueError) as exc:
            raise TrajectoryError(f"waypoints: each must be [x, y] in metres ({exc})") from exc
        if len(pts) < 2:
            raise TrajectoryError("waypoints: need at least two points (the first is the start)")
        for i, p in enumerate(pts):
            if not np.all(np.isfinite(p)):
                raise TrajectoryError(f"waypoint {i} {p.tolist()}: non-finite coordinate")
            try:
                q11, q21 = self.kin.inverse_kinematics(*p)
            except UnreachableError as exc:
                raise TrajectoryError(f"waypoint {i} {p.tolist()} is unreachable: {exc}") from None
            b1, b2 = self.kin.constraint_terms(float(p[0]), float(p[1]), q11, q21)[4:6]
            if type1_measure(b1, b2, self.kin.l) < TYPE1_MARGIN:
                raise TrajectoryError(f"waypoint {i} {p.tolist()} is at a Type 1 singularity of the working mode")
        return pts

    def _validate_segment(self, i: int, p0: np.ndarray, p1: np.ndarray) -> None:
        name = f"segment {i} ({p0.tolist()} -> {p1.tolist()})"
        if np.allclose(p0, p1):
            raise TrajectoryError(f"{name}: start and end coincide")
        for s in np.linspace(0.0, 1.0, PATH_SAMPLES + 1):
            x, y = (1 - s) * p0 + s * p1
            try:
                q11, q21 = self.kin.inverse_kinematics(x, y)
            except UnreachableError as exc:
                raise TrajectoryError(f"{name} leaves the workspace at ({x:.4f}, {y:.4f}) m: {exc}") from None
            b1, b2 = self.kin.constraint_terms(float(x), float(y), q11, q21)[4:6]
            if type1_measure(b1, b2, self.kin.l) < TYPE1_MARGIN:
                raise TrajectoryError(f"{name} passes a Type 1 singularity of the working mode near "
                                      f"({x:.4f}, {y:.4f}) m")

    def segment_index(self, t: float) -> int:
        return max(bisect.bisect_right(self._starts, t) - 1, 0)

    def sample(self, t: float) -> DesiredMotion:
        """Desired motion at time t [s]; after the last segment, rest at the last waypoint."""
        i = self.segment_index(t)
        return self.segments[i].sample(t, i)

    def planned_crossings(self) -> int:
        """Number of Type 2 crossings along the planned straight paths (assembly-mode changes)."""
        return sum(int(np.count_nonzero(np.diff(path_assembly_modes(self.kin, s.start, s.end)))) for s in self.segments)
