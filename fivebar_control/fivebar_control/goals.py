"""Which run-time goals the trajectory generator accepts. A goal is a rest point: the quintic segment
planned to it (Planner.add_goal) ends at rest there. A goal is refused, with the reason, when it is

* not a coordinate (non-finite, or outside rules.COORDINATE_M);
* outside the working mode's workspace: behind the base line (y <= 0 in the base frame: the cell
  works in front of the actuated joints A11, A21, and a path there takes the platform through the
  line between them), or out of reach of a leg;
* on the Type 2 locus or in the VC band: 1/cond(A) < 2 eps + margin (workspace.rest_limit), where
  the supervisor hands the motion to the VC law (eq. 47), which leaves the free direction t_s
  uncontrolled at rest.

Type 1 singularities at or on the way to the goal are refused by QuinticTrajectory's own checks.
"""
from __future__ import annotations

from fivebar_msgs_py import rules
from fivebar_sim.kinematics import FiveBarKinematics, UnreachableError

from .workspace import point_inverse_condition, rest_limit


def goal_problem(kin: FiveBarKinematics, goal: tuple[float, float], epsilon: float) -> str | None:
    """Why ``goal`` (x, y) [m] may not be a rest point of the plan, or None."""
    for axis, value in zip("xy", goal):
        reason = rules.COORDINATE_M.problem(value)
        if reason:
            return f"{axis} {reason}"
    x, y = goal
    if y <= 0.0:
        return (f"outside the working mode's workspace: y = {y:g} m is on or behind the base line "
                "A11-A21 (the platform works at y > 0)")
    try:
        r = point_inverse_condition(kin, goal)
    except UnreachableError as exc:
        return f"outside the working mode's workspace: {exc}"
    limit = rest_limit(epsilon)
    if r < limit:
        where = "on the Type 2 locus" if r < epsilon else "in the VC band"
        return (f"{where}: 1/cond(A) = {r:.4f} there, below 2 eps + margin = {limit:.3f} (eps = {epsilon:g}); "
                "at rest the VC law leaves the free direction uncontrolled")
    return None
