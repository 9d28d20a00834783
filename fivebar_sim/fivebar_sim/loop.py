"""ROS-free pieces of the plant's control-period loop: the command watchdog, the loop statistics and
the stepping protocol (:class:`StepScheduler`) that the plant node wires to its timers and topics.

Pipeline depth d (``pipeline_periods``): the command answering sample k is due at tick k + d and is
applied from then on, i.e. the period from sample j to sample j + 1 is integrated under the command
of sample j - d + 1 (d = 1: the answer to the last sample, the headless loop's zero-delay contract).
"""
from __future__ import annotations

import collections
import math

import numpy as np
from fivebar_msgs_py.rules import Rule

from .command import CommandError, validate_torque_command

MODES = ("lockstep", "realtime")
#: Pipeline depth d: the command answering sample k is applied from tick k + d (delay of d - 1 periods).
PIPELINE_PERIODS = Rule("pipeline_periods", "pipeline depth d [periods]: the command answering sample k is "
                        "applied from tick k + d", 1, 100, integer=True)
#: The loop figures of a run's summary (``loop``): StepScheduler.summary's and the plant's counters; the
#: live cell (fivebar_control.cell) and a bag's analysis (the plant's last diagnostics) keep the same keys.
LOOP_SUMMARY_KEYS = ("pipeline_periods", "deadlines", "missed_deadlines", "deadline_met_fraction",
                     "longest_miss_run", "first_missed_period", "answers", "late_answers", "latency_p50_s",
                     "latency_p99_s", "latency_max_s", "period_p50_s", "period_p99_s", "period_max_s",
                     "jitter_p50_s", "jitter_p99_s", "jitter_max_s", "watchdog_faults", "watchdog_recoveries",
                     "watchdog_missed_periods", "watchdog_fault_log", "rejected_commands", "steps", "stepping_wall_s",
                     "scheduling")
#: Watchdog faults a run's log keeps (StepScheduler.fault_log), the latest ones (a storm of faults would
#: otherwise fill it before the one that matters).
FAULT_LOG_LENGTH = 32


def loop_summary(stats: dict) -> dict:
    """The ``loop`` part of a run's summary from the plant's statistics (every answer in the latency,
    late ones included)."""
    return {k: stats[k] for k in LOOP_SUMMARY_KEYS if k in stats}


NAN_PERCENTILES = {"p50": math.nan, "p99": math.nan, "max": math.nan}


class CommandWatchdog:
    """Holds the latest valid torque command; after ``timeout_periods`` periods without a fresh valid
    command it applies zero torque and reports a fault, cleared when valid commands return.

    Invalid commands (wrong size, non-finite) are refused and counted; they never reach the plant."""

    def __init__(self, timeout_periods: int = 20):
        self.timeout_periods = int(timeout_periods)
        self.held = (0.0, 0.0)
        self.missed_periods = 0        # consecutive periods without a fresh command (now)
        self.missed_total = 0          # every period without a fresh command
        self.fault = False
        self.faults_total = 0
        self.recoveries = 0
        self.rejected = 0
        self.last_rejection = ""

    def check(self, command) -> tuple[float, float] | None:
        """The command as (tau1, tau2) [N m], or None (counted, reason kept) when it is refused."""
        try:
            return validate_torque_command(command)
        except CommandError as exc:
            self.refuse(str(exc))
            return None

    def refuse(self, reason: str) -> None:
        self.rejected += 1
        self.last_rejection = reason

    def torque_for_period(self, fresh: tuple[float, float] | None) -> tuple[float, float]:
        """Torque to hold during the next period, given the period's fresh valid command (None: none
        arrived in time); advances the watchdog by one period."""
        if fresh is not None:
            self.held = fresh
            self.missed_periods = 0
            if self.fault:
                self.fault = False
                self.recoveries += 1
            return fresh
        self.missed_periods += 1
        self.missed_total += 1
        if self.missed_periods >= self.timeout_periods and not self.fault:
            self.fault = True
            self.faults_total += 1
        return (0.0, 0.0) if self.fault else self.held


def percentiles(values: np.ndarray) -> dict:
    """p50, p99 and max of ``values`` (NaN for none): np.percentile's default (linear) interpolation,
    bit for bit, by one partial sort (np.percentile itself took ~0.3 ms for 4000 values here, numpy 2.4:
    three of them in every plant report, in the real-time period's slack)."""
    n = values.size
    if n == 0:
        return dict(NAN_PERCENTILES)
    ranks = [(q / 100.0) * (n - 1) for q in (50.0, 99.0)]
    low = [math.floor(r) for r in ranks]
    part = np.partition(values, sorted({*low, *(min(k + 1, n - 1) for k in low), n - 1}))
    out = [_lerp(float(part[k]), float(part[min(k + 1, n - 1)]), r - k) for k, r in zip(low, ranks)]
    return {"p50": out[0], "p99": out[1], "max": float(part[n - 1])}


def _lerp(a: float, b: float, t: float) -> float:
    """numpy's interpolation between neighbours (numpy.lib._function_base_impl._lerp)."""
    d = b - a
    return b - d * (1.0 - t) if t >= 0.5 else a + d * t


class LoopStatistics:
    """Tick periods, state-to-command latency of every answer (late ones included) and deadlines [s]."""

    def __init__(self, nominal_period_s: float = 1e-3, capacity: int = 1 << 20):
        self.nominal_period_s = nominal_period_s
        self.periods = np.empty(capacity)
        self.latencies = np.empty(capacity)
        self.n_periods = 0
        self.n_latencies = 0
        self.deadlines = 0
        self.missed_deadlines = 0
        self.late_answers = 0
        self.miss_run = 0              # consecutive missed deadlines now
        self.longest_miss_run = 0
        self.first_missed_period = -1  # index of the first period integrated without its command

    def add_period(self, period_s: float) -> None:
        if self.n_periods < self.periods.size:
            self.periods[self.n_periods] = period_s
            self.n_periods += 1

    def add_latency(self, latency_s: float, late: bool = False) -> None:
        """An answer arrived ``latency_s`` after its sample was published (``late``: after its deadline)."""
        self.late_answers += late
        if self.n_latencies < self.latencies.size:
            self.latencies[self.n_latencies] = latency_s
            self.n_latencies += 1

    def deadline(self, met: bool, period_index: int = -1) -> None:
        self.deadlines += 1
        if met:
            self.miss_run = 0
            return
        self.missed_deadlines += 1
        self.miss_run += 1
        self.longest_miss_run = max(self.longest_miss_run, self.miss_run)
        if self.first_missed_period < 0:
            self.first_missed_period = period_index

    def summary(self) -> dict:
        periods = self.periods[:self.n_periods]
        met = 1.0 - self.missed_deadlines / self.deadlines if self.deadlines else math.nan
        return {"period_s": percentiles(periods),
                "jitter_s": percentiles(np.abs(periods - self.nominal_period_s)),
                "latency_s": percentiles(self.latencies[:self.n_latencies]),
                "answers": self.n_latencies, "late_answers": self.late_answers,
                "deadlines": self.deadlines, "missed_deadlines": self.missed_deadlines,
                "deadline_met_fraction": met, "longest_miss_run": self.longest_miss_run,
                "first_missed_period": self.first_missed_period}


class AnswerDeadline:
    """Real time, at an answering node: is a state sample taken more than ``deadline_ns`` after its tick
    (its answer would be late, and answering it would put every later answer behind too)?

    The stamps are the plant's tick grid, offset from the node's clock by a constant (the grid starts when
    sample 0 is answered) plus the delivery time; the lateness of a sample is its lag (clock - stamp)
    beyond the smallest lag of the last ``window`` samples, so that a shift of the grid is absorbed within
    the window. Sample 0 precedes the grid: it is always answered and never a reference."""

    def __init__(self, deadline_ns: int, window: int = 64):
        self.deadline_ns = int(deadline_ns)
        self.lags_ns: collections.deque = collections.deque(maxlen=window)
        self.first_stamp_ns: int | None = None
        self.late_samples = 0

    def late(self, now_ns: int, stamp_ns: int) -> bool:
        if self.first_stamp_ns is None:
            self.first_stamp_ns = stamp_ns
            return False
        lags = self.lags_ns
        lags.append(now_ns - stamp_ns)
        late = lags[-1] - min(lags) > self.deadline_ns
        self.late_samples += late
        return late


class StepScheduler:
    """When the plant integrates a period and under which command: lock-step or real time, pipeline
    depth d. The node reports what it published (:meth:`published`) and what arrived
    (:meth:`answer`) and integrates the torques that :meth:`lockstep_periods` / :meth:`realtime_tick`
    return, one per control period, then publishes the next sample.

    Only commands answering a published sample count: an unstamped command, a stamp the plant never
    published, a second answer to the same sample are refused and counted per reason. In lock-step a
    command whose wait exceeded ``lockstep_wait_ns`` is a missed period for the watchdog exactly as a
    missed real-time deadline is."""

    REFUSALS = ("invalid", "unstamped", "unknown_stamp", "duplicate", "foreign_publisher")

    def __init__(self, mode: str, period_ns: int, pipeline_periods: int = 1, *, watchdog_periods: int = 20,
                 lockstep_wait_ns: int = 500_000_000, max_catch_up_periods: int = 1000,
                 answer_window_periods: int = 1000):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        PIPELINE_PERIODS.check(pipeline_periods)
        self.mode = mode
        self.period_ns = int(period_ns)
        self.d = int(pipeline_periods)
        self.lockstep_wait_ns = int(lockstep_wait_ns)
        self.max_catch_up_periods = int(max_catch_up_periods)
        self.answer_window = max(int(answer_window_periods), self.d + 1)
        self.watchdog = CommandWatchdog(watchdog_periods)
        self.stats = LoopStatistics(period_ns * 1e-9)
        self.refused = dict.fromkeys(self.REFUSALS, 0)
        self.steps = 0                  # periods integrated = index of the latest published sample
        self.wall_origin_ns = 0         # wall time period 0 began (sample 0, or the real-time clock's start)
        self.last_tick_ns = 0
        self.sent: dict[int, tuple[int, int]] = {}     # array stamp -> (sample index, wall ns published)
        self.sent_order: collections.deque[int] = collections.deque()
        self.answered: set[int] = set()                # sample indices whose answer arrived
        self.on_time: dict[int, tuple[float, float]] = {}   # sample index -> valid torque, not yet due
        self.wait_since_ns = 0          # lock-step: wall time the plant started waiting for its command
        self.stop_steps: int | None = None   # periods of the whole run (None: no end)
        self.last_on_time_index = -1    # sample answered by the latest command applied on time
        #: per watchdog fault (the latest FAULT_LOG_LENGTH): (index of the first sample whose applied torque
        #: is the fault's zero, index of the sample the last on-time command before it answered)
        self.fault_log: collections.deque[tuple[int, int]] = collections.deque(maxlen=FAULT_LOG_LENGTH)

    def stop_at(self, stop_time_s: float) -> None:
        """The run ends with the sample at ``stop_time_s`` (to half a period; 0: no end) [s]: no period
        beyond it is integrated, not even in a real-time catch-up."""
        self.stop_steps = math.ceil(stop_time_s / (self.period_ns * 1e-9) - 0.5) if stop_time_s > 0 else None

    @property
    def finished(self) -> bool:
        return self.stop_steps is not None and self.steps >= self.stop_steps

    # ---- what the node reports -----------------------------------------------------------------
    def published(self, stamp: int, wall_ns: int) -> None:
        """Sample ``self.steps`` went out with array stamp ``stamp`` at ``wall_ns``."""
        if self.steps == 0 and not self.sent:
            self.wall_origin_ns = self.last_tick_ns = wall_ns
        self.sent[stamp] = (self.steps, wall_ns)
        self.sent_order.append(stamp)
        self.wait_since_ns = wall_ns
        if len(self.sent_order) > self.answer_window:
            k, _ = self.sent.pop(self.sent_order.popleft())
            self.answered.discard(k)

    def answer(self, command, stamp: int | None, wall_ns: int) -> str | None:
        """A command arrived; returns the refusal reason (counted) or None when it is taken."""
        if stamp is None:
            return self._refuse("unstamped", "a command must carry the stamp of the sample it answers")
        entry = self.sent.get(stamp)
        if entry is None:
            return self._refuse("unknown_stamp", f"stamp {stamp} ns answers no sample the plant published")
        k, sent_ns = entry
        if k in self.answered:
            return self._refuse("duplicate", f"a second answer to the sample of stamp {stamp} ns")
        tau = self.watchdog.check(command)
        if tau is None:
            self.refused["invalid"] += 1
            return self.watchdog.last_rejection
        self.answered.add(k)
        late = self._due_index() > k      # its period was integrated already without it
        self.stats.add_latency((wall_ns - sent_ns) * 1e-9, late)
        if not late:
            self.on_time[k] = tau
        return None

    def refuse_foreign(self, reason: str) -> str:
        """A command that arrived while another node publishes on the command topic."""
        return self._refuse("foreign_publisher", reason)

    def _refuse(self, key: str, reason: str) -> str:
        self.refused[key] += 1
        self.watchdog.refuse(reason)
        return reason

    # ---- when to integrate -----------------------------------------------------------------------
    def _due_index(self) -> int:
        """Sample index whose command the next period to integrate applies (k - d + 1)."""
        return self.steps - self.d + 1

    def _integrate_one(self) -> tuple[float, float]:
        i = self._due_index()
        fresh = self.on_time.pop(i, None) if i >= 0 else None
        if i >= 0:
            self.stats.deadline(fresh is not None, self.steps)
        if fresh is not None:
            self.last_on_time_index = i
        for old in [k for k in self.on_time if k < i]:
            del self.on_time[old]
        self.steps += 1
        if i < 0:                       # the first d - 1 periods: no command can exist yet, zero torque
            return (0.0, 0.0)
        w, was_fault = self.watchdog, self.watchdog.fault
        tau = w.torque_for_period(fresh)
        if w.fault and not was_fault:
            self.fault_log.append((self.steps, self.last_on_time_index))   # sample `steps` carries this torque
        return tau

    def lockstep_periods(self, wall_ns: int) -> list[tuple[float, float]]:
        """Lock-step: the period's torque when its command is there (or none can exist yet), or after
        ``lockstep_wait_ns`` without it (a missed period); else nothing (keep waiting)."""
        i = self._due_index()
        if self.finished:
            return []
        if i < 0 or i in self.on_time or wall_ns - self.wait_since_ns > self.lockstep_wait_ns:
            return [self._integrate_one()]
        return []

    def start_clock(self, wall_ns: int) -> None:
        """Real time: the wall clock of the loop starts now (period 0 begins at ``wall_ns``)."""
        self.wall_origin_ns = self.last_tick_ns = wall_ns

    def first_answer_ready(self, wall_ns: int) -> bool:
        """Real time, before the clock starts: the first period can run on the answer to sample 0 (or the
        wait for it expired). The first answer also carries every node's first-call costs."""
        return 0 in self.answered or wall_ns - self.wait_since_ns > self.lockstep_wait_ns

    def next_tick_ns(self) -> int | None:
        """Real time, once the clock runs: the wall time [ns] of the next grid point, where the next period
        is due (None when the run is over). The node's spin loop sleeps until then (the plant's
        ``next_wakeup_ns``): a periodic rcl timer neither keeps the grid (rclpy's EventsExecutor here: a
        1 ms timer fired 1931 times in 2 s, 1.036 ms mean) nor fires on the same side of a grid point each
        time (a tick a few us early integrates nothing, the next one two periods: a miss)."""
        return None if self.finished else self.wall_origin_ns + (self.steps + 1) * self.period_ns

    def realtime_tick(self, wall_ns: int) -> list[tuple[float, float]]:
        """Real time: the torque of every period that has elapsed on the wall clock (at most
        ``max_catch_up_periods``); a period whose command has not arrived is a missed deadline."""
        due = min(max((wall_ns - self.wall_origin_ns) // self.period_ns - self.steps, 0), self.max_catch_up_periods)
        if self.stop_steps is not None:
            due = min(due, self.stop_steps - self.steps)
        if due <= 0:                    # woken before the next grid point
            return []
        self.stats.add_period((wall_ns - self.last_tick_ns) * 1e-9)
        self.last_tick_ns = wall_ns
        return [self._integrate_one() for _ in range(int(due))]

    def summary(self) -> dict:
        """Flat loop statistics (SI units) for diagnostics and the run summary."""
        s = self.stats.summary()
        w = self.watchdog
        out = {"pipeline_periods": self.d, "deadlines": s["deadlines"], "missed_deadlines": s["missed_deadlines"],
               "deadline_met_fraction": s["deadline_met_fraction"], "longest_miss_run": s["longest_miss_run"],
               "first_missed_period": s["first_missed_period"], "answers": s["answers"],
               "late_answers": s["late_answers"]}
        for name in ("latency", "period", "jitter"):
            for q, v in s[f"{name}_s"].items():
                out[f"{name}_{q}_s"] = v
        out.update({"watchdog_fault": w.fault, "watchdog_faults": w.faults_total,
                    "watchdog_recoveries": w.recoveries, "watchdog_missed_periods": w.missed_total,
                    # "zero:answered" sample indices per fault (fault_log), space separated
                    "watchdog_fault_log": " ".join(f"{z}:{a}" for z, a in self.fault_log),
                    "rejected_commands": w.rejected,
                    **{f"refused_{k}": v for k, v in self.refused.items()}})
        return out
