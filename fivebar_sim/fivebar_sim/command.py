"""What may reach the actuators: a torque command checked for size and finiteness (no model, no
dynamics: the loop and the plant share it, and a control node imports it without the plant)."""
from __future__ import annotations

import math

import numpy as np


class CommandError(ValueError):
    """A torque command that must not reach the actuators (wrong size or non-finite)."""


def validate_torque_command(command) -> tuple[float, float]:
    """Return (tau1, tau2) [N m] or raise :class:`CommandError` with the reason."""
    if type(command) is tuple and len(command) == 2 and type(command[0]) is float and type(command[1]) is float:
        if math.isfinite(command[0]) and math.isfinite(command[1]):
            return command
    try:
        raw = np.asarray(command)
        if raw.dtype.kind not in "iuf":  # strings, booleans, None, objects: not a torque in N m
            raise TypeError(f"elements of type {raw.dtype} in {command!r}")
        values = raw.astype(float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CommandError(f"torque command is not numeric: {exc}") from exc
    if values.size != 2:
        raise CommandError(f"torque command must have 2 values (q11, q21), got {values.size}")
    if not np.all(np.isfinite(values)):
        raise CommandError(f"torque command has a non-finite value: {values.tolist()}")
    return float(values[0]), float(values[1])
