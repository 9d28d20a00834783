"""Where the robot may rest: the waypoint check against the band where the VC law is active.

Every waypoint of a scenario is a rest point (the quintic segments are rest-to-rest, §VI-D). The
supervisor (eq. 47) gives the virtual-constraint law weight sigma > 0 wherever 1/cond(A) < 2 eps; the
VC law controls the motion *along* the path only, so a robot at rest there has its free direction t_s
(eq. 8) uncontrolled: it drifts, saturates, misses or adds a crossing (issue 10's 40-run survey). A
rest waypoint is therefore refused when 1/cond(A) < 2 eps + REST_BAND_MARGIN, unless the scenario sets
``allow_rest_in_vc_band: true`` on purpose, and then the run reports those waypoints.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

from fivebar_sim.kinematics import FiveBarKinematics, assembly_mode, inverse_condition_number, type1_measure
from fivebar_sim.parameters import FiveBarParameters

#: Margin on 1/cond(A) above the VC band 2 eps that a rest waypoint must keep (sensor noise and the
#: end of a quintic approach stay outside the band).
REST_BAND_MARGIN = 0.05


class WaypointBandError(ValueError):
    """A rest waypoint inside the VC band (plus margin); the message names it, its 1/cond(A) and the band."""


def vc_band(epsilon: float) -> float:
    """Upper edge of the band where the VC law has weight sigma > 0: 1/cond(A) < 2 eps (eq. 47)."""
    return 2.0 * epsilon


def rest_limit(epsilon: float, margin: float = REST_BAND_MARGIN) -> float:
    """Smallest 1/cond(A) a rest waypoint may have: 2 eps + margin."""
    return vc_band(epsilon) + margin


def point_measures(kin: FiveBarKinematics, point: Sequence[float]) -> tuple[float, float, int]:
    """(1/cond(A), Type 1 measure min |sin q_i2|, assembly mode) of the working-mode configuration at
    platform ``point`` [m] (A, B of eq. 1; raises UnreachableError out of reach)."""
    x, y = float(point[0]), float(point[1])
    q11, q21 = kin.inverse_kinematics(x, y)
    a11, a12, a21, a22, b1, b2 = kin.constraint_terms(x, y, q11, q21)[:6]
    return (inverse_condition_number(a11, a12, a21, a22), type1_measure(b1, b2, kin.l),
            assembly_mode(kin.passive_angles(q11, q21, x, y)[2]))


def point_inverse_condition(kin: FiveBarKinematics, point: Sequence[float]) -> float:
    """1/cond(A) at platform ``point`` [m] in the working mode."""
    return point_measures(kin, point)[0]


@dataclasses.dataclass(frozen=True)
class RestInBand:
    """A rest waypoint whose 1/cond(A) is below the rest limit."""

    index: int
    point: tuple[float, float]
    inverse_condition: float

    def describe(self, epsilon: float, margin: float) -> str:
        return (f"waypoint {self.index} [{self.point[0]:g}, {self.point[1]:g}]: 1/cond(A) = "
                f"{self.inverse_condition:.3f} at rest, inside the VC band 1/cond(A) < 2 eps = "
                f"{vc_band(epsilon):.3f} (+ margin {margin:g} = {rest_limit(epsilon, margin):.3f})")


def rest_waypoints_in_band(params: FiveBarParameters, waypoints, epsilon: float,
                           margin: float = REST_BAND_MARGIN) -> tuple[RestInBand, ...]:
    """The waypoints (all are rest points) with 1/cond(A) < 2 eps + margin."""
    kin = FiveBarKinematics(params)
    limit = rest_limit(epsilon, margin)
    found = []
    for i, p in enumerate(waypoints):
        r = point_inverse_condition(kin, p)
        if r < limit:
            found.append(RestInBand(i, (float(p[0]), float(p[1])), r))
    return tuple(found)


def check_rest_waypoints(params: FiveBarParameters, waypoints, epsilon: float, allow: bool,
                         margin: float = REST_BAND_MARGIN) -> tuple[RestInBand, ...]:
    """Refuse rest waypoints in the VC band (WaypointBandError), or return them when ``allow``."""
    found = rest_waypoints_in_band(params, waypoints, epsilon, margin)
    if found and not allow:
        raise WaypointBandError(
            f"{found[0].describe(epsilon, margin)}; the VC law does not hold the free direction at rest "
            f"there: move the waypoint or set allow_rest_in_vc_band: true"
            + (f" ({len(found)} waypoints in the band)" if len(found) > 1 else ""))
    return found
