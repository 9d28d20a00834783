"""Recovery of the plan after a watchdog fault (ROS-free): hold where the platform is, then re-plan.

While the plant's watchdog reports a fault (no valid command, torque zeroed), the desired motion is the
measured platform position at rest, so controllers that come back find nothing to catch up. When the
fault clears, a new rest-to-rest quintic segment (:class:`.trajectory.QuinticSegment`, §VI-D) goes from
the measured position to the end of the segment the fault interrupted, and the rest of the plan follows,
delayed by the time lost. The segment's duration keeps its peak acceleration at the plan's own peak
(a rest-to-rest quintic over a distance D in T peaks at 10/sqrt(3) D / T^2), so the catch-up asks no
more torque than the nominal plan. Without a fault the plan is sampled unchanged (plan time = t).
"""
from __future__ import annotations

import math

from .planner import Planner
from .trajectory import DesiredMotion, QuinticSegment

#: max |d^2 s / d tau^2| of the rest-to-rest quintic s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5
QUINTIC_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)
#: A measured position closer than this to the re-plan's target needs no new segment [m].
AT_TARGET_M = 1e-6


def segment_at(planner: Planner, t: float) -> tuple[QuinticSegment, int]:
    """The plan's segment active at plan time t [s] (the last one after the plan's end) and its index."""
    piece = next((p for p in reversed(planner.pieces) if p.segments[0].start_time_s <= t), planner.pieces[0])
    i = piece.segment_index(t)
    return piece.segments[i], i


def peak_acceleration(planner: Planner) -> float:
    """The plan's largest desired platform acceleration [m/s^2] (every segment rest-to-rest)."""
    return max(QUINTIC_PEAK_ACCELERATION * math.dist(s.start, s.end) / s.duration_s ** 2
               for p in planner.pieces for s in p.segments)


class Recovery:
    """The desired motion of a plan through watchdog faults: :meth:`fault` (the plant reports one),
    :meth:`observe` (every measured platform position [m] meanwhile), :meth:`clear` (valid commands are
    back); :meth:`sample` at any time t [s] of the plant's clock since the plan's origin."""

    def __init__(self, planner: Planner, min_duration_s: float = 0.05):
        self.planner = planner
        self.min_duration_s = min_duration_s
        self.delay_s = 0.0                     # plan time = t - delay_s once a re-plan has run
        self.hold: tuple[float, float] | None = None
        self.join: QuinticSegment | None = None
        self._interrupted: tuple[QuinticSegment, int] | None = None
        self.faults = 0
        self.replans = 0

    @property
    def holding(self) -> bool:
        return self.hold is not None

    def fault(self, t_s: float, position) -> None:
        """The watchdog zeroed the torque at about t_s: hold at ``position`` from now on."""
        if self.hold is None:
            self.faults += 1
            self.join = None
            self._interrupted = segment_at(self.planner, t_s - self.delay_s)
        self.hold = (float(position[0]), float(position[1]))

    def observe(self, position) -> None:
        """A measured platform position [m]: the hold follows it while the fault lasts."""
        if self.hold is not None:
            self.hold = (float(position[0]), float(position[1]))

    def clear(self, t_s: float, position) -> QuinticSegment | None:
        """Valid commands are back at t_s with the platform at ``position``: re-plan (the new segment,
        or None when the platform already is at the interrupted segment's end)."""
        if self.hold is None:
            return None
        segment, _ = self._interrupted
        start, target = (float(position[0]), float(position[1])), segment.end
        target_time_s = segment.start_time_s + segment.duration_s
        self.hold = None
        self.replans += 1
        distance = math.dist(start, target)
        if distance < AT_TARGET_M:
            self.join = None
            self.delay_s = max(t_s - target_time_s, self.delay_s)
            return None
        duration = max(self.min_duration_s,
                       math.sqrt(QUINTIC_PEAK_ACCELERATION * distance / peak_acceleration(self.planner)))
        self.join = QuinticSegment(start, target, t_s, duration)
        self.delay_s = t_s + duration - target_time_s
        return self.join

    def sample(self, t: float) -> DesiredMotion:
        """Desired motion at time t [s]: the hold, the re-planned segment, or the (delayed) plan."""
        if self.hold is not None:
            segment, index = self._interrupted
            return DesiredMotion(self.hold, (0.0, 0.0), (0.0, 0.0), self.hold, segment.tangent, index)
        if self.join is not None and t < self.join.start_time_s + self.join.duration_s:
            return self.join.sample(t, self._interrupted[1])
        return self.planner.sample(t - self.delay_s)
