"""The plant loop's ROS-free pieces: the command watchdog, the loop statistics and the stepping protocol."""
import math

import numpy as np
import pytest

from fivebar_sim.loop import CommandWatchdog, LoopStatistics, StepScheduler

MS = 1_000_000


@pytest.mark.parametrize("n", [1, 3, 20])
def test_watchdog_holds_then_zeroes_after_exactly_n_silent_periods(n):
    w = CommandWatchdog(n)
    assert w.torque_for_period((0.2, -0.1)) == (0.2, -0.1)
    applied = [w.torque_for_period(None) for _ in range(n + 3)]
    assert applied[:n - 1] == [(0.2, -0.1)] * (n - 1)         # held while fewer than n periods missed
    assert applied[n - 1:] == [(0.0, 0.0)] * 4                 # zero from the n-th silent period on
    assert w.fault and w.faults_total == 1 and w.missed_total == n + 3
    assert w.torque_for_period((0.3, 0.3)) == (0.3, 0.3)
    assert not w.fault and w.recoveries == 1


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.1,), (0.1, 0.2, 0.3), ("a", 1.0), (math.inf, 1.0)])
def test_watchdog_refuses_invalid_commands(bad):
    w = CommandWatchdog(5)
    assert w.check(bad) is None
    assert w.rejected == 1 and w.last_rejection


def test_loop_statistics_percentiles_jitter_and_deadlines():
    s = LoopStatistics(nominal_period_s=0.001, capacity=1000)
    for p in np.linspace(0.0009, 0.0011, 101):
        s.add_period(float(p))
    for met in [True] * 9 + [False]:
        s.deadline(met)
    out = s.summary()
    assert out["period_s"]["p50"] == pytest.approx(0.001)
    assert out["period_s"]["max"] == pytest.approx(0.0011)
    assert out["jitter_s"]["max"] == pytest.approx(0.0001) and out["jitter_s"]["p50"] == pytest.approx(5e-5)
    assert out["deadline_met_fraction"] == pytest.approx(0.9) and out["missed_deadlines"] == 1
    assert math.isnan(out["latency_s"]["p50"])


def test_longest_run_of_misses_and_first_miss():
    s = LoopStatistics()
    pattern = [True, False, False, True, False, False, False, True, False]
    for k, met in enumerate(pattern):
        s.deadline(met, k)
    out = s.summary()
    assert out["longest_miss_run"] == 3 and out["first_missed_period"] == 1 and out["missed_deadlines"] == 6


def publish(sched, k, wall_ns):
    sched.published(k * MS, wall_ns)


def test_late_answers_count_in_the_latency_and_are_not_applied():
    """Real time, d = 1: an answer after its tick is a missed deadline, its latency is kept, the previous
    command is held."""
    s = StepScheduler("realtime", MS, 1)
    publish(s, 0, 0)
    assert s.answer((0.1, 0.1), 0, 300_000) is None              # 0.3 ms: on time
    assert s.realtime_tick(MS) == [(0.1, 0.1)]
    publish(s, 1, MS)
    assert s.realtime_tick(2 * MS) == [(0.1, 0.1)]               # no answer yet: missed, held
    publish(s, 2, 2 * MS)
    assert s.answer((0.5, 0.5), MS, 2 * MS + 500_000) is None    # the answer to sample 1, 1.5 ms late
    assert s.answer((0.2, 0.2), 2 * MS, 2 * MS + 600_000) is None
    assert s.realtime_tick(3 * MS) == [(0.2, 0.2)]               # the late one was never applied
    out = s.summary()
    assert out["deadlines"] == 3 and out["missed_deadlines"] == 1 and out["late_answers"] == 1
    assert out["answers"] == 3
    assert out["latency_max_s"] == pytest.approx(1.5e-3)         # the late answer is in the latency
    assert out["first_missed_period"] == 1


def test_only_answers_to_published_samples_are_taken():
    s = StepScheduler("lockstep", MS, 1)
    publish(s, 0, 0)
    assert s.answer((0.1, 0.1), None, 10) is not None            # unstamped
    assert s.answer((0.1, 0.1), 7 * MS, 10) is not None          # a stamp never published
    assert s.answer((math.nan, 0.1), 0, 10) is not None          # invalid
    assert s.lockstep_periods(20) == []                          # nothing taken: keep waiting
    assert s.answer((0.1, 0.1), 0, 30) is None
    assert s.answer((0.9, 0.9), 0, 40) is not None               # a second answer
    assert s.lockstep_periods(50) == [(0.1, 0.1)]
    assert s.refused == {"invalid": 1, "unstamped": 1, "unknown_stamp": 1, "duplicate": 1, "foreign_publisher": 0}
    assert s.watchdog.rejected == 4


@pytest.mark.parametrize("d", [1, 2, 3])
def test_lockstep_applies_the_command_of_sample_k_minus_d_plus_1(d):
    """The period from sample k is integrated under the answer to sample k - d + 1 (zero before)."""
    s = StepScheduler("lockstep", MS, d)
    applied, answered = [], 0
    publish(s, 0, 0)
    for _ in range(10):
        torques = s.lockstep_periods(0)
        if not torques:                      # waiting: the controllers answer the oldest open sample
            assert s.answer((float(answered), 0.0), answered * MS, 0) is None
            answered += 1
            continue
        applied += [t[0] for t in torques]
        publish(s, s.steps, 0)
    assert applied[:d - 1] == [0.0] * (d - 1)
    assert applied[d - 1:] == [float(k) for k in range(len(applied) - d + 1)]
    assert s.summary()["missed_deadlines"] == 0


def test_lockstep_wait_that_expires_is_a_missed_period_for_the_watchdog():
    s = StepScheduler("lockstep", MS, 1, watchdog_periods=3, lockstep_wait_ns=100)
    publish(s, 0, 0)
    s.answer((0.4, 0.4), 0, 1)
    assert s.lockstep_periods(2) == [(0.4, 0.4)]
    applied = []
    for k in range(1, 5):                    # the controller is dead
        publish(s, k, 1000 * k)
        assert s.lockstep_periods(1000 * k + 50) == []           # within the wait
        applied += s.lockstep_periods(1000 * k + 101)            # expired
    assert applied == [(0.4, 0.4), (0.4, 0.4), (0.0, 0.0), (0.0, 0.0)]
    out = s.summary()
    assert out["missed_deadlines"] == 4 and out["watchdog_missed_periods"] == 4 and out["watchdog_fault"]


@pytest.mark.parametrize("d", [1, 2])
def test_realtime_and_lockstep_apply_the_same_commands_while_no_deadline_is_missed(d):
    """Same answers (each one a function of its sample index) -> same applied torques."""
    def run(mode):
        s = StepScheduler(mode, MS, d)
        applied, answered = [], 0
        publish(s, 0, 0)
        for tick in range(1, 30):
            for k in range(answered, s.steps + 1):              # the controllers answer every sample
                assert s.answer((0.01 * (k + 1), 0.0), k * MS, tick * MS - 100) is None
            answered = s.steps + 1
            torques = s.lockstep_periods(tick * MS) if mode == "lockstep" else s.realtime_tick(tick * MS)
            while torques:
                applied += torques
                publish(s, s.steps, tick * MS)
                torques = s.lockstep_periods(tick * MS) if mode == "lockstep" else []
        return applied, s.summary()
    lock, lock_summary = run("lockstep")
    rt, rt_summary = run("realtime")
    n = min(len(lock), len(rt))
    assert n >= 20 and lock[:n] == rt[:n]
    assert rt_summary["missed_deadlines"] == 0 == lock_summary["missed_deadlines"]


def test_realtime_catch_up_after_a_stall_counts_every_period_and_is_bounded():
    s = StepScheduler("realtime", MS, 1, max_catch_up_periods=5)
    publish(s, 0, 0)
    s.answer((0.3, 0.0), 0, 100)
    torques = s.realtime_tick(8 * MS + 1)            # an 8 ms stall
    assert len(torques) == 5 and torques[0] == (0.3, 0.0)
    assert s.summary()["missed_deadlines"] == 4 and s.summary()["longest_miss_run"] == 4
    assert s.realtime_tick(8 * MS + 2) == [(0.3, 0.0)] * 3    # the rest on the next tick, held


def test_next_tick_is_the_grid_point_where_the_next_period_becomes_due():
    """Waking exactly at next_tick_ns integrates one period, a nanosecond before it none; after a
    catch-up the next tick is the grid point after the periods integrated; none after the end."""
    s = StepScheduler("realtime", MS, 1, max_catch_up_periods=5)
    s.stop_at(0.012)
    publish(s, 0, 7)                                # the grid's origin: sample 0 at 7 ns
    assert s.next_tick_ns() == 7 + MS
    assert s.realtime_tick(s.next_tick_ns() - 1) == [] and len(s.realtime_tick(s.next_tick_ns())) == 1
    assert s.next_tick_ns() == 7 + 2 * MS
    assert len(s.realtime_tick(7 + 9 * MS + 500)) == 5     # a stall: the catch-up bound
    assert s.next_tick_ns() == 7 + 7 * MS                  # in the past: the loop wakes again at once
    assert len(s.realtime_tick(7 + 9 * MS + 600)) == 3 and s.next_tick_ns() == 7 + 10 * MS
    s.realtime_tick(7 + 20 * MS)
    assert s.finished and s.next_tick_ns() is None


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_no_period_beyond_the_stop_time_is_integrated(mode):
    s = StepScheduler(mode, MS, 1, lockstep_wait_ns=0)
    s.stop_at(0.005)
    publish(s, 0, 0)
    torques = s.realtime_tick(50 * MS) if mode == "realtime" else \
        [t for k in range(50) for t in s.lockstep_periods(k + 1)]
    assert len(torques) == 5 and s.steps == 5 and s.finished
    s.stop_at(0.0)
    assert not s.finished                         # 0: no end


def test_bad_scheduler_arguments_are_refused():
    with pytest.raises(ValueError, match="pipeline_periods"):
        StepScheduler("realtime", MS, 0)
    with pytest.raises(ValueError, match="mode"):
        StepScheduler("fast", MS, 1)


def test_answer_deadline_skips_a_backlog_and_absorbs_a_shift_of_the_grid():
    """An answering node fed samples late (a backlog after an overload) skips those taken more than the
    deadline after their tick and answers again once it is back on time; a constant offset between the
    tick grid and the node's clock is no lateness, and a lasting shift of the grid is absorbed."""
    from fivebar_sim.loop import AnswerDeadline
    period, deadline, offset = 1_000_000, 1_000_000, 7_654_321
    gate = AnswerDeadline(deadline, window=16)
    assert not gate.late(0, 0)                               # sample 0: answered, whatever its lag
    on_time = [gate.late(k * period + offset + 50_000, k * period) for k in range(1, 11)]
    assert not any(on_time)
    # a 5 ms stall: samples 11..15 are taken together at t = 16 ms; 11..14 would be late, 15 is not
    stalled = [gate.late(16 * period + offset, k * period) for k in range(11, 16)]
    assert stalled == [True, True, True, True, False]
    assert gate.late_samples == 4
    # the plant's grid shifts by 3 ms for good (it skipped periods): late for at most one window
    shifted = [gate.late(k * period + offset + 3 * period, k * period) for k in range(16, 40)]
    assert any(shifted[:16]) and not any(shifted[16:])


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize("d", [1, 2, 3])
def test_fault_log_names_the_zeroed_sample_and_the_last_answer_applied_before_it(mode, d):
    """The controllers answer samples 0..9 on time, then fall silent: the applied torque (what sample k's
    effort reports: the torque of the period before it) is zero from exactly sample 9 + d + n on, and the
    log says so; a recovery and a second fault add a second entry."""
    n = 4
    s = StepScheduler(mode, MS, d, watchdog_periods=n, lockstep_wait_ns=100)
    publish(s, 0, 0)
    effort = [(0.0, 0.0)]                            # sample 0: nothing applied yet

    def tick(answer: bool):
        k = s.steps
        if answer:
            assert s.answer((0.1 + k, 0.0), k * MS, k * MS + 10) is None
        if mode == "lockstep":               # the command due is there, or the wait expires
            torques = s.lockstep_periods(k * MS + 10) or s.lockstep_periods(k * MS + 200)
        else:
            torques = s.realtime_tick((k + 1) * MS)
        assert len(torques) == 1
        effort.append(torques[0])
        publish(s, s.steps, (k + 1) * MS)
    for k in range(40):
        tick(answer=k < 10 or 20 <= k < 25)
    zero = [k for k, tau in enumerate(effort) if tau == (0.0, 0.0) and k >= d]
    assert zero[0] == 9 + d + n and effort[zero[0] - 1] == (0.1 + 9, 0.0)
    first_after_recovery = 24 + d + n
    assert list(s.fault_log) == [(9 + d + n, 9), (first_after_recovery, 24)]
    assert zero == list(range(9 + d + n, 20 + d)) + list(range(first_after_recovery, len(effort)))
    assert s.summary()["watchdog_fault_log"] == f"{9 + d + n}:9 {first_after_recovery}:24"


@pytest.mark.parametrize("n", [1, 2, 3, 99, 100, 101, 4000, 4301])
def test_loop_percentiles_are_numpys_linear_percentiles_bit_for_bit(n):
    from fivebar_sim.loop import percentiles
    values = np.random.default_rng(n).exponential(1e-4, n)
    p50, p99 = np.percentile(values, (50, 99))
    assert percentiles(values) == {"p50": p50, "p99": p99, "max": values.max()}
