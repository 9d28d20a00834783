"""The trajectory generator's plan: the scenario's quintic segments, extended by run-time goals.

A goal received while a motion runs is queued after it (from the last planned point); a goal received
at rest starts now from where the platform is. Each goal is a rest-to-rest quintic segment; nothing
here knows about singularities. An infeasible goal raises TrajectoryError and leaves the plan as it was.
"""
from __future__ import annotations

from fivebar_sim.parameters import FiveBarParameters

from .trajectory import DesiredMotion, QuinticTrajectory, TrajectoryError


class Planner:
    def __init__(self, params: FiveBarParameters, waypoints, segment_duration_s):
        self.params = params
        self.pieces = [QuinticTrajectory(params, waypoints, segment_duration_s)]

    @property
    def end_time_s(self) -> float:
        return self.pieces[-1].end_time_s

    @property
    def waypoints(self) -> list[tuple[float, float]]:
        points = [tuple(p.tolist()) for p in self.pieces[0].waypoints]
        for piece in self.pieces[1:]:
            points.extend(tuple(p.tolist()) for p in piece.waypoints[1:])
        return points

    def sample(self, t: float) -> DesiredMotion:
        piece = self.pieces[-1]
        for candidate in reversed(self.pieces):
            piece = candidate
            if candidate.segments[0].start_time_s <= t:
                break
        return piece.sample(t)

    def add_goal(self, goal, duration_s: float, now_s: float, platform_position) -> QuinticTrajectory:
        """Plan a segment to ``goal`` [m]; raises TrajectoryError (plan unchanged) if infeasible."""
        if now_s >= self.end_time_s:
            start, t0 = tuple(platform_position), now_s
        else:
            start, t0 = tuple(self.pieces[-1].waypoints[-1].tolist()), self.end_time_s
        try:
            piece = QuinticTrajectory(self.params, [start, tuple(goal)], duration_s, start_time_s=t0)
        except TrajectoryError as exc:
            raise TrajectoryError(f"goal {list(goal)} refused: {exc}") from None
        self.pieces.append(piece)
        return piece
