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

from fivebar_sim.kinematics import FiveBarKinematics, UnreachableError, type1_measure
from fivebar_sim.parameters import FiveBarParameters

#: The paper's waypoints [m] (§VI-D) and its sequence A-B-A-B-A-C-D-A-F-E-A (Fig. 5).
PAPER_WAYPOINTS = {"A": (0.0, 0.15), "B": (0.0, 0.035), "C": (-0.025, 0.025), "D": (-0.025, 0.125),
                   "E": (0.025, 0.125), "F": (0.025, 0.025)}
PAPER_SEQUENCE = "ABABACDAFEA"

#: A segment closer than this to a Type 1 singularity (min |sin q_i2|) is refused.
TYPE1_MARGIN = 0.05
#: Most path samples per segment used for validation and crossing counting.
PATH_SAMPLES = 400
#: Path sample spacing [m] below PATH_SAMPLES per segment (segments of the paper's size get 400; short
#: ones of a long plan get a few, so 10,000 waypoints validate in a fraction of a second).
PATH_RESOLUTION_M = 0.25e-3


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


def path_sample_counts(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Intervals per straight path starts[k] -> ends[k] ((n, 2) arrays [m]): one per PATH_RESOLUTION_M,
    at least 1 and at most PATH_SAMPLES."""
    lengths = np.hypot(ends[:, 0] - starts[:, 0], ends[:, 1] - starts[:, 1])
    return np.clip(np.ceil(lengths / PATH_RESOLUTION_M), 1, PATH_SAMPLES).astype(int)


def path_samples(starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points along every straight path starts[k] -> ends[k], both ends included (path_sample_counts
    intervals each), flat: (x [m], y [m], index k of the path of each point)."""
    counts = path_sample_counts(starts, ends) + 1
    path = np.repeat(np.arange(len(starts)), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    s = (np.arange(len(path)) - first) / (counts[path] - 1)
    return ((1 - s) * starts[path, 0] + s * ends[path, 0], (1 - s) * starts[path, 1] + s * ends[path, 1], path)


def path_assembly_modes(kin: FiveBarKinematics, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Assembly mode (sign of sin q13, as fivebar_sim.kinematics.assembly_mode) of the working-mode
    configuration at arrays of points [m]: +1 / -1."""
    q11, q21, _ = kin.inverse_kinematics_samples(x, y)
    e1x, e1y, e2x, e2y = kin.elbows(q11, q21)
    # q13 = theta2 - theta1, the angle between the distal links (FiveBarKinematics.passive_angles)
    return np.where(np.sin(np.arctan2(y - e2y, x - e2x) - np.arctan2(y - e1y, x - e1x)) > 0.0, 1, -1)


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
        self._validate_segments(pts)
        for i in range(n):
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
        array = np.array(pts)
        finite = np.all(np.isfinite(array), axis=1)
        _, _, reachable, type1 = self._working_mode(array[:, 0], array[:, 1])
        for i in np.flatnonzero(~finite | ~reachable | ~(type1 >= TYPE1_MARGIN)):   # the scalar check names it
            p = pts[i]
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

    def _working_mode(self, x: np.ndarray, y: np.ndarray) -> tuple:
        """(q11, q21, reachable, Type 1 measure min |sin q_i2|) of the working mode at arrays of points."""
        q11, q21, reachable = self.kin.inverse_kinematics_samples(x, y)
        b1, b2 = self.kin.constraint_terms(x, y, q11, q21)[4:6]
        with np.errstate(invalid="ignore"):
            return q11, q21, reachable, np.minimum(np.abs(b1), np.abs(b2)) / self.kin.l ** 2

    def _validate_segments(self, pts: list[np.ndarray]) -> None:
        """Every segment at once with arrays; a segment flagged there is checked (and named) by
        :meth:`_validate_segment`."""
        array = np.array(pts)
        starts, ends = array[:-1], array[1:]
        x, y, path = path_samples(starts, ends)
        _, _, reachable, type1 = self._working_mode(x, y)
        bad = np.zeros(len(starts), dtype=bool)
        bad[path[~reachable | ~(type1 >= TYPE1_MARGIN)]] = True
        for i in np.flatnonzero(bad | np.all(np.isclose(starts, ends), axis=1)):
            self._validate_segment(i, pts[i], pts[i + 1])

    def _validate_segment(self, i: int, p0: np.ndarray, p1: np.ndarray) -> None:
        name = f"segment {i} ({p0.tolist()} -> {p1.tolist()})"
        if np.allclose(p0, p1):
            raise TrajectoryError(f"{name}: start and end coincide")
        for s in np.linspace(0.0, 1.0, path_sample_counts(p0[None, :], p1[None, :])[0] + 1):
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
        x, y, path = path_samples(np.array([s.start for s in self.segments]), np.array([s.end for s in self.segments]))
        changes = np.diff(path_assembly_modes(self.kin, x, y)) != 0
        return int(np.count_nonzero(changes & (path[1:] == path[:-1])))
