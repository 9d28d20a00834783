"""Random paths for a study: n rest waypoints in the working mode's reachable workspace, each straight
segment crossing the Type 2 locus, every rest point outside the VC band (unless told otherwise).

A segment crosses the locus when its end points lie in different assembly modes (sign of sin q13 of
the working-mode configuration, §VI-A); each is then checked like any scenario segment (reachable, no
Type 1 singularity on the way, QuinticTrajectory) and must have at least one planned crossing.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

import numpy as np

from fivebar_sim.kinematics import FiveBarKinematics, UnreachableError
from fivebar_sim.parameters import FiveBarParameters

from ..trajectory import TYPE1_MARGIN, QuinticTrajectory, TrajectoryError
from ..workspace import REST_BAND_MARGIN, point_measures, rest_limit

#: Candidate points drawn for one waypoint before the region is declared too small.
POINT_TRIES = 2000
#: Candidate segments tried for one waypoint.
SEGMENT_TRIES = 200
PATH_KEYS = {"waypoints", "region", "min_segment_m", "rest_outside_vc_band", "rest_band_margin", "start"}


def finite_number(value) -> bool:
    """A finite int or float (not a bool): what a study's numeric keys accept."""
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


class PathError(ValueError):
    """A random-path specification that cannot be met; the message names the key."""


@dataclasses.dataclass(frozen=True)
class RandomPathSpec:
    waypoints: int = 3                                   # rest points, the start included
    region_x_m: tuple[float, float] = (-0.12, 0.12)
    region_y_m: tuple[float, float] = (0.005, 0.17)
    min_segment_m: float = 0.03
    rest_outside_vc_band: bool = True
    rest_band_margin: float = REST_BAND_MARGIN
    start: tuple[float, float] | None = None

    @classmethod
    def from_mapping(cls, data: Any) -> "RandomPathSpec":
        if not isinstance(data, Mapping):
            raise PathError("random_path: expected a mapping {waypoints, region, min_segment_m, ...}")
        unknown = set(data) - PATH_KEYS
        if unknown:
            raise PathError(f"random_path.{sorted(unknown)[0]}: unknown (known: {sorted(PATH_KEYS)})")
        n = data.get("waypoints", cls.waypoints)
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise PathError(f"random_path.waypoints: expected an integer >= 2, got {n!r}")
        region = data.get("region") or {}
        if not isinstance(region, Mapping) or set(region) - {"x", "y"}:
            raise PathError("random_path.region: expected {x: [min, max], y: [min, max]} in metres")
        bounds = []
        for axis, default in (("x", cls.region_x_m), ("y", cls.region_y_m)):
            lo_hi = region.get(axis, list(default))
            if (not isinstance(lo_hi, (list, tuple)) or len(lo_hi) != 2
                    or not all(finite_number(v) for v in lo_hi) or not lo_hi[0] < lo_hi[1]):
                raise PathError(f"random_path.region.{axis}: expected [min, max] in metres, min < max, got {lo_hi!r}")
            bounds.append((float(lo_hi[0]), float(lo_hi[1])))
        min_seg = data.get("min_segment_m", cls.min_segment_m)
        margin = data.get("rest_band_margin", cls.rest_band_margin)
        for key, value in (("min_segment_m", min_seg), ("rest_band_margin", margin)):
            if not finite_number(value) or value < 0:
                raise PathError(f"random_path.{key}: expected a number >= 0, got {value!r}")
        outside = data.get("rest_outside_vc_band", True)
        if not isinstance(outside, bool):
            raise PathError(f"random_path.rest_outside_vc_band: expected true or false, got {outside!r}")
        start = data.get("start")
        if start is not None:
            if not (isinstance(start, (list, tuple)) and len(start) == 2 and all(finite_number(v) for v in start)):
                raise PathError(f"random_path.start: expected [x, y] in metres, got {start!r}")
            start = (float(start[0]), float(start[1]))
        return cls(n, bounds[0], bounds[1], float(min_seg), outside, float(margin), start)

    def generate(self, rng: np.random.Generator, params: FiveBarParameters, epsilon: float) -> list[list[float]]:
        """n waypoints [[x, y], ...] [m]; consecutive ones in different assembly modes."""
        kin = FiveBarKinematics(params)
        limit = rest_limit(epsilon, self.rest_band_margin) if self.rest_outside_vc_band else -math.inf
        points = [self.start if self.start is not None else self._point(rng, kin, limit, None)]
        for i in range(1, self.waypoints):
            points.append(self._next(rng, kin, params, limit, points[-1], i))
        return [[float(x), float(y)] for x, y in points]

    def _point(self, rng, kin: FiveBarKinematics, limit: float, mode: int | None) -> tuple[float, float]:
        for _ in range(POINT_TRIES):
            p = (float(rng.uniform(*self.region_x_m)), float(rng.uniform(*self.region_y_m)))
            try:
                inverse_condition, type1, point_mode = point_measures(kin, p)
            except UnreachableError:
                continue
            if inverse_condition >= limit and type1 >= TYPE1_MARGIN and mode in (None, point_mode):
                return p
        raise PathError(f"random_path.region: no reachable rest point with 1/cond(A) >= {limit:.3f}"
                        f"{'' if mode is None else f' in assembly mode {mode:+d}'} in {POINT_TRIES} draws")

    def _next(self, rng, kin, params, limit: float, prev, index: int) -> tuple[float, float]:
        mode = -point_measures(kin, prev)[2]
        for _ in range(SEGMENT_TRIES):
            p = self._point(rng, kin, limit, mode)
            if math.dist(p, prev) < self.min_segment_m:
                continue
            try:
                if QuinticTrajectory(params, [prev, p], 1.0).planned_crossings() >= 1:
                    return p
            except TrajectoryError:
                continue
        raise PathError(f"random_path: no feasible segment crossing the locus to waypoint {index} "
                        f"from {list(prev)} in {SEGMENT_TRIES} tries")
