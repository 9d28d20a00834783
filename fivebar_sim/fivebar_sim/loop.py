"""ROS-free pieces of the plant's control-period loop: command watchdog and loop statistics."""
from __future__ import annotations

import dataclasses

import numpy as np

from .plant import CommandError, validate_torque_command


@dataclasses.dataclass
class WatchdogState:
    fault: bool
    missed_periods: int


class CommandWatchdog:
    """Holds the latest valid torque command; after ``timeout_periods`` periods without a fresh valid
    command it applies zero torque and reports a fault, cleared when valid commands return.

    Invalid commands (wrong size, non-finite) are refused and counted; they never reach the plant."""

    def __init__(self, timeout_periods: int = 20):
        self.timeout_periods = int(timeout_periods)
        self.held = (0.0, 0.0)
        self.fresh = False
        self.missed_periods = 0
        self.fault = False
        self.faults_total = 0
        self.recoveries = 0
        self.rejected = 0
        self.last_rejection = ""

    def offer(self, command) -> bool:
        """A command arrived; returns False (and counts it) if it is refused."""
        try:
            self.held = validate_torque_command(command)
        except CommandError as exc:
            self.rejected += 1
            self.last_rejection = str(exc)
            return False
        self.fresh = True
        return True

    def torque_for_period(self) -> tuple[float, float]:
        """Torque to hold during the next period; advances the watchdog by one period."""
        if self.fresh:
            self.fresh = False
            self.missed_periods = 0
            if self.fault:
                self.fault = False
                self.recoveries += 1
            return self.held
        self.missed_periods += 1
        if self.missed_periods >= self.timeout_periods and not self.fault:
            self.fault = True
            self.faults_total += 1
        return (0.0, 0.0) if self.fault else self.held


class LoopStatistics:
    """Period jitter, state-to-command latency and missed deadlines of the real-time loop [s]."""

    def __init__(self, capacity: int = 1 << 20):
        self.periods = np.empty(capacity)
        self.latencies = np.empty(capacity)
        self.n_periods = 0
        self.n_latencies = 0
        self.missed_deadlines = 0
        self.deadlines = 0

    def add_period(self, period_s: float) -> None:
        if self.n_periods < self.periods.size:
            self.periods[self.n_periods] = period_s
            self.n_periods += 1

    def add_latency(self, latency_s: float) -> None:
        if self.n_latencies < self.latencies.size:
            self.latencies[self.n_latencies] = latency_s
            self.n_latencies += 1

    def deadline(self, met: bool) -> None:
        self.deadlines += 1
        self.missed_deadlines += not met

    def summary(self) -> dict:
        def pct(a: np.ndarray, n: int) -> dict:
            if n == 0:
                return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
            v = a[:n]
            return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}
        met = 1.0 - self.missed_deadlines / self.deadlines if self.deadlines else float("nan")
        return {"period_s": pct(self.periods, self.n_periods), "latency_s": pct(self.latencies, self.n_latencies),
                "deadlines": self.deadlines, "missed_deadlines": self.missed_deadlines, "deadline_met_fraction": met}
