"""One validation rule per quantity of the cell (pure Python: no ROS import).

The scenario loader, the nodes' parameter declarations (node_tools.ParameterSpec.from_rule) and the
command line all check a quantity with the same :class:`Rule`, so a value that one of them accepts is
accepted by every other, and every refusal says the key and the rule.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any


class RuleError(ValueError):
    """A value outside its quantity's rule; the message names the key and the rule."""


@dataclasses.dataclass(frozen=True)
class Rule:
    """A finite number (or integer) in [minimum, maximum]; an exclusive bound excludes its end."""

    key: str
    description: str            # with the SI unit, e.g. "control period [s]"
    minimum: float
    maximum: float
    integer: bool = False
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False

    @property
    def text(self) -> str:
        """The rule in words, e.g. 'a number in [1e-05, 0.1]'."""
        kind = "an integer" if self.integer else "a number"
        return (f"{kind} in {'(' if self.exclusive_minimum else '['}{self.minimum:g}, "
                f"{self.maximum:g}{')' if self.exclusive_maximum else ']'}")

    def problem(self, value: Any) -> str | None:
        """Why ``value`` breaks the rule (naming the rule), or None."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"must be {self.text}, got {value!r}"
        if self.integer and not (isinstance(value, int) or (math.isfinite(value) and value == int(value))):
            return f"must be {self.text}, got {value!r}"
        if not math.isfinite(value):
            return f"must be {self.text}, got {value!r}"
        low = value <= self.minimum if self.exclusive_minimum else value < self.minimum
        high = value >= self.maximum if self.exclusive_maximum else value > self.maximum
        if low or high:
            return f"must be {self.text}, got {value!r}"
        return None

    def check(self, value: Any, key: str | None = None) -> float | int:
        """``value`` as float (or int), or RuleError naming ``key`` (default: the rule's key)."""
        reason = self.problem(value)
        if reason:
            raise RuleError(f"{key or self.key}: {reason}")
        return int(value) if self.integer else float(value)


#: Time step of the control loop; the plant holds each command for one period.
CONTROL_PERIOD_S = Rule("control_period_s", "control period [s]", 1e-5, 0.1)
#: RK4 steps per control period.
SUBSTEPS = Rule("substeps", "RK4 steps per control period", 1, 1000, integer=True)
#: Duration of one quintic segment.
SEGMENT_DURATION_S = Rule("segment_duration_s", "duration of a quintic segment [s]", 1e-3, 3600.0)
#: Rest at the last waypoint after the motion.
HOLD_S = Rule("hold_s", "rest at the last waypoint [s]", 0.0, 3600.0)
#: Supervisor threshold on 1/cond(A) (eq. 47); 1/cond(A) <= 1, so 2 eps <= 1.
EPSILON = Rule("epsilon", "supervisor threshold on 1/cond(A) (eq. 47)", 0.0, 0.5, exclusive_minimum=True,
               exclusive_maximum=True)
#: Proportional and derivative gains of the CTC (eq. 6) and VC (eq. 36) error dynamics.
KP = Rule("kp", "proportional gain [1/s^2]", 0.0, 1e8, exclusive_minimum=True)
KD = Rule("kd", "derivative gain [1/s]", 0.0, 1e5, exclusive_minimum=True)
#: The controller's model vs. the plant: a factor on the mass, the inertias or the friction.
MODEL_ERROR_SCALE = Rule("model_error", "factor of the controller's model vs. the plant", 0.0, 100.0,
                         exclusive_minimum=True)
#: A platform coordinate (start pose, waypoints, goals) in the base frame.
COORDINATE_M = Rule("coordinate_m", "platform coordinate [m]", -1.0, 1.0)
#: Plant time at which the run ends (0: never).
#: The plant steps until its time reaches stop_time_s; the largest value (NO_STOP_TIME_S, 11.6 days) is
#: the default of a node run by hand: until shut down. 0 would be a run that never steps: refused.
NO_STOP_TIME_S = 1e6
STOP_TIME_S = Rule("stop_time_s", f"stop time of the plant [s] ({NO_STOP_TIME_S:g}: until shut down)", 0.0,
                   NO_STOP_TIME_S, exclusive_minimum=True)
#: Bounds of one run (a scenario may raise them explicitly under `limits`).
MAX_SIM_TIME_S = Rule("limits.sim_time_s", "longest sim time of one run [s]", 0.0, 1e6, exclusive_minimum=True)
MAX_PERIODS = Rule("limits.periods", "most control periods of one run", 1, 1e9, integer=True)
MAX_INTEGRATOR_STEPS = Rule("limits.integrator_steps", "most RK4 steps of one run (periods x substeps)",
                            1, 1e10, integer=True)
#: Default bounds: ten minutes of sim time, a million periods, ten million RK4 steps.
DEFAULT_LIMITS = {"sim_time_s": 600.0, "periods": 1_000_000, "integrator_steps": 10_000_000}
#: Replay of a bag: time scale and the lock-step gate's wait per instant.
REPLAY_RATE = Rule("rate", "replay time scale (2: twice as fast)", 0.0, 1e6, exclusive_minimum=True)
GATE_TIMEOUT_S = Rule("gate_timeout_s", "lock-step gate timeout per instant [s]", 0.0, 3600.0,
                      exclusive_minimum=True)


def argparse_type(rule: Rule):
    """An argparse ``type`` that checks a command-line number with its quantity's rule."""
    def parse(text: str):
        try:
            value = int(text) if rule.integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{rule.key}: must be {rule.text}, got {text!r}") from None
        try:
            return rule.check(value)
        except RuleError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = rule.key
    return parse
