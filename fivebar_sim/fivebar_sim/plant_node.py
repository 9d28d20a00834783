"""`plant` node: the emulated five-bar on topics, a shell over FiveBarPlant and loop.StepScheduler.

Publishes joint_states (JointState: q11, q21, q12, q22, q13; with sensors.sensing actuated_only q11, q21
only; effort = applied torque), imu and, in lock-step, /clock; with actuated_only also plant/truth (the
noise-free state, for analysis only: no controller subscribes) and the IMU at once (the state estimator
needs it to answer the sample); takes the torque command (Float64MultiArray, fivebar_msgs_py.layout.COMMAND_FIELDS).
The stepping protocol (lock-step or real time, pipeline depth ``pipeline_periods``, which command
counts) is the scheduler's; this node wires its timers and topics to it:

* lockstep: sim time. A period is integrated once its command has arrived (or after ``lockstep_wait_s``
  of wall time, as a missed period under the watchdog, reported at once on diagnostics).
* realtime: a wall-clock timer; each tick integrates the elapsed periods, each under the command due
  then; a command that is not there at its tick is a missed deadline and the previous one is held.
Only stamped commands answering a published sample are taken, and only while ``command_source`` is
the one node publishing on ``command``; a second publisher is an ERROR and its commands are refused.
Watchdog: ``watchdog_periods`` periods without a valid command -> zero torque and an ERROR diagnostic.
The first sample waits until the graph has matched (and ``recorder_node`` subscribes to every topic
of ``recorded_topics``, each with its publisher in the graph), then ``start_delay_s``. The plant is the clock source: ``use_sim_time`` is refused.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from fivebar_msgs_py import layout, qos, rules, wire
from fivebar_msgs_py.convert import MessageError, command_fields
from fivebar_msgs_py.layout import array_stamp
from fivebar_msgs_py.node_tools import (REALTIME_PARAMETERS, InputGuard, Output, ParameterRefused, ParameterSpec,
                                        PathLogger, declare_parameters, run_nodes, subscriber_names,
                                        yaml_mapping_problem)
from fivebar_msgs_py.realtime import granted_scheduling
from fivebar_msgs_py.yamlfile import parse_yaml
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from .dynamics import BACKENDS, DEFAULT_BACKEND
from .loop import MODES, PIPELINE_PERIODS, StepScheduler
from .parameters import ParameterError, load_parameters
from .plant import FiveBarPlant

#: Topics the recorder of a cell records (and the plant waits for it to subscribe to).
RECORDED_TOPICS = [t for t in layout.MESSAGE_TYPES if t != layout.GOAL]
#: ... and those it may be told to wait for too (actuated-only sensing: the estimator's and plant/truth).
RECORDABLE_TOPICS = [t for t in layout.ALL_MESSAGE_TYPES if t != layout.GOAL]
#: The plant's own topics: their match with the recorder is its publishers' subscription count
#: (plant/truth's, when recorded, is the recorder's report, as for the other nodes' topics).
OWN_TOPICS = (layout.JOINT_STATES, layout.IMU, layout.CLOCK, layout.DIAGNOSTICS)

PARAMETERS = (
    ParameterSpec("mode", "lockstep", "lockstep (sim time, steps on each command) or realtime (wall clock)",
                  choices=MODES, read_only=True),
    ParameterSpec.from_rule(rules.CONTROL_PERIOD_S, 1e-3, read_only=True),
    ParameterSpec.from_rule(rules.SUBSTEPS, 2, read_only=True),
    ParameterSpec("backend", DEFAULT_BACKEND, "closed-chain dynamics formulation", choices=tuple(BACKENDS),
                  read_only=True),
    ParameterSpec("parameter_file", "", "parameter YAML of the plant truth ('' = the nominal file)",
                  read_only=True),
    ParameterSpec("plant_overrides_yaml", "", "nested parameter overrides as YAML (e.g. sensor noise, seed)",
                  read_only=True, check=yaml_mapping_problem),
    ParameterSpec.from_rule(rules.COORDINATE_M, 0.0, "start_x_m", read_only=True),
    ParameterSpec.from_rule(rules.COORDINATE_M, 0.15, "start_y_m", read_only=True),
    ParameterSpec.from_rule(rules.STOP_TIME_S, rules.NO_STOP_TIME_S),
    ParameterSpec.from_rule(PIPELINE_PERIODS, 1, read_only=True),
    ParameterSpec("watchdog_periods", 20, "periods without a valid command before the torque is zeroed",
                  minimum=1, maximum=1_000_000),
    ParameterSpec("lockstep_wait_s", 0.5, "lock-step: wall time to wait for a command before the period "
                  "counts as missed; real time: longest wait for the answer to sample 0 before the clock "
                  "starts [s]", minimum=1e-4, maximum=3600.0),
    ParameterSpec("lockstep_poll_period_s", 0.01, "lock-step: how often an overdue command is checked [s]",
                  minimum=1e-4, maximum=10.0, read_only=True),
    ParameterSpec("max_catch_up_periods", 1000, "real time: most periods integrated in one tick after a stall",
                  minimum=1, maximum=1_000_000, read_only=True),
    ParameterSpec("start_delay_s", 0.5, "settle time after the graph has matched, before the first sample [s]",
                  minimum=0.0, maximum=60.0),
    ParameterSpec("start_poll_period_s", 0.01, "how often the graph is checked before the first sample [s]",
                  minimum=1e-3, maximum=10.0, read_only=True),
    ParameterSpec("min_state_subscribers", 0, "joint_states subscribers to wait for before the first sample",
                  minimum=0, maximum=1000),
    ParameterSpec("recorder_node", "", "name of the recorder to wait for before the first sample ('' = none)",
                  read_only=True),
    ParameterSpec("recorded_topics", RECORDED_TOPICS, "topics the recorder must subscribe to, each with its "
                  "publisher in the graph, before the first sample (/clock: lock-step only)", read_only=True,
                  check=lambda v: None if set(v) <= set(RECORDABLE_TOPICS) else
                  f"unknown topic(s) {sorted(set(v) - set(RECORDABLE_TOPICS))}; the cell's are {RECORDABLE_TOPICS}"),
    ParameterSpec("command_source", "supervisor", "the one node allowed to publish on `command`", read_only=True),
    ParameterSpec("graph_check_period_s", 0.1, "how often the publishers of `command` are checked [s]",
                  minimum=1e-3, maximum=60.0, read_only=True),
    ParameterSpec("diagnostics_period_s", 1.0, "period of the diagnostics message [s]", minimum=0.01, maximum=60.0),
    ParameterSpec("diagnostics_event_interval_s", 0.1, "shortest interval between diagnostics sent at once for "
                  "a watchdog change or a lock-step miss [s]", minimum=0.0, maximum=60.0, read_only=True),
    ParameterSpec("exit_after_finish_s", -1.0, "end the node this long after stop_time_s was reached [s] "
                  "(-1: keep running); the launch file shuts down when the plant exits",
                  minimum=-1.0, maximum=3600.0, read_only=True),
    *REALTIME_PARAMETERS,
)


# rmw's name for a publisher whose node has not been announced in the graph yet (seen for the
# supervisor's publisher across processes at start-up)
UNRESOLVED_NODE_NAME = "_NODE_NAME_UNKNOWN_"


class PlantNode(Node):
    node_name = "plant"

    def __init__(self, **kwargs):
        super().__init__(self.node_name, **kwargs)
        if self.get_parameter("use_sim_time").value:
            raise ParameterRefused("plant: parameter 'use_sim_time' refused: the plant is the cell's clock "
                                   "(it publishes /clock in lock-step), it cannot follow one")
        p = declare_parameters(self, PARAMETERS, on_change=self._parameter_changed)
        self.mode = p["mode"]
        try:
            text = p["plant_overrides_yaml"]
            overrides = parse_yaml(text, "plant_overrides_yaml") if text else None
            self.params = load_parameters(p["parameter_file"] or None, overrides)
            self.plant = FiveBarPlant(self.params, (p["start_x_m"], p["start_y_m"]),
                                      control_period_s=p["control_period_s"], substeps=p["substeps"],
                                      backend=p["backend"])
        except (ParameterError, ValueError) as exc:
            raise ParameterRefused(f"plant: {exc}") from None
        self.dt_ns = int(round(p["control_period_s"] * 1e9))
        self.scheduler = StepScheduler(self.mode, self.dt_ns, p["pipeline_periods"],
                                       watchdog_periods=p["watchdog_periods"],
                                       lockstep_wait_ns=int(p["lockstep_wait_s"] * 1e9),
                                       max_catch_up_periods=p["max_catch_up_periods"])
        self.watchdog = self.scheduler.watchdog
        self.scheduling = granted_scheduling(0).as_dict()   # what this process really runs with
        self.scheduling["requested_priority"] = p["realtime_priority"]
        self.stop_time_s = p["stop_time_s"]
        self.scheduler.stop_at(self.stop_time_s)
        self.start_delay_ns = int(p["start_delay_s"] * 1e9)
        self.min_state_subscribers = p["min_state_subscribers"]
        self.recorder_node = p["recorder_node"]
        self.recorded_topics = [t for t in p["recorded_topics"] if t != layout.CLOCK or self.mode == "lockstep"]
        self.command_source = p["command_source"]
        self.foreign_publishers: list[str] = []
        self._command_publishers = 0    # publishers on `command` at the last check
        self._matched_command_publishers = None   # publishers DDS has matched on `command` (None: not told yet)
        self._unresolved_publishers = False     # one of them had no node name in the graph yet
        self.event_interval_ns = int(p["diagnostics_event_interval_s"] * 1e9)
        self._last_event_report_ns = -self.event_interval_ns
        self.started = False
        self.clock_started = False      # real time: the loop's wall clock runs
        self.finished = False
        self.finished_wall_ns = 0
        self.exit_after_finish_s = p["exit_after_finish_s"]
        self.sample_stamp_ns = 0        # array_stamp() of the last published sample
        self._imu_pending = None        # (stamp, ImuMeasurement) of that sample, not yet published
        self.origin_ns = 0              # stamp of step 0
        self._matched_since = None

        self.pub_joints = Output(self, JointState, layout.JOINT_STATES, qos.STREAM_PUBLISHER)
        self.pub_imu = Output(self, Imu, layout.IMU, qos.STREAM_PUBLISHER)
        self.actuated_only = self.params.sensing == "actuated_only"
        self.pub_truth = Output(self, Float64MultiArray, layout.PLANT_TRUTH, qos.STREAM_PUBLISHER) \
            if self.actuated_only else None
        self.pub_clock = Output(self, Clock, layout.CLOCK, qos.CLOCK) if self.mode == "lockstep" else None
        self.pub_diag = self.create_publisher(DiagnosticArray, layout.DIAGNOSTICS, qos.STREAM)
        self.log = PathLogger(self)
        self.inputs = InputGuard(self)
        self.inputs.subscribe(Float64MultiArray, layout.COMMAND, self._on_command, qos.STREAM,
                              on_matched=self._on_command_publishers_matched)
        # commands over DDS: a new publisher is checked at its first command; over the intra-process bus
        # no sample from outside the process arrives, and the periodic graph check finds foreign publishers
        self._check_publishers_each_command = not self.inputs.intra_process(layout.COMMAND)
        # the recorder's report of the publishers it has matched (DDS, not the graph): read until the start
        self._recorder_matched: dict[str, int] = {}
        self._match_sub = self.inputs.subscribe(DiagnosticArray, layout.DIAGNOSTICS, self._on_recorder_matches,
                                                qos.STREAM) if self.recorder_node else None
        self._start_timer = self.create_timer(p["start_poll_period_s"], self._try_start)
        self._lockstep_poll_period_s = p["lockstep_poll_period_s"]
        self.create_timer(p["graph_check_period_s"], self._watch_command_publishers)
        # real time: no tick timer; the spin loop wakes the plant (next_wakeup_ns, wake) on the grid
        self._last_wake_ns = 0
        self._diagnostics_due = False   # real time: the periodic diagnostics wait for the next answer
        self.create_timer(p["diagnostics_period_s"], self._diagnostics_timer)

    # ---- start-up ---------------------------------------------------------------------------
    def _parameter_changed(self, name, value) -> None:
        if name == "watchdog_periods":
            self.watchdog.timeout_periods = int(value)
        elif name == "stop_time_s":
            self.stop_time_s = float(value)
            self.scheduler.stop_at(self.stop_time_s)
            if self.started and not self.finished and self.scheduler.finished:
                self._finish()              # set below the plant's time: the run ends here
        elif name == "lockstep_wait_s":
            self.scheduler.lockstep_wait_ns = int(value * 1e9)

    def _recorder_ready(self) -> bool:
        """The recorder (if any) subscribes to every topic of ``recorded_topics``, each of them has its
        publisher in the graph, and the plant's own publishers have matched the recorder."""
        if not self.recorder_node:
            return True
        for topic in self.recorded_topics:
            if self.recorder_node not in subscriber_names(self, topic):
                return False
            if not self.get_publishers_info_by_topic(topic):
                return False
        # matched (DDS, or the recorder on the intra-process bus)
        own = [self.pub_imu, self.pub_diag] + ([self.pub_clock] if self.pub_clock is not None else [])
        if not all(pub.get_subscription_count() > 0 for pub in own):
            return False
        # the graph lists an endpoint before DDS has matched it: the recorder says what it matched
        return all(self._recorder_matched.get(t, 0) > 0 for t in self.recorded_topics if t not in OWN_TOPICS)

    def _on_recorder_matches(self, data: bytes) -> None:
        if self.started:
            return
        for status in deserialize_message(data, DiagnosticArray).status:
            if status.name == layout.RECORDER_MATCH_STATUS:
                self._recorder_matched = {kv.key: int(kv.value) for kv in status.values}

    def _try_start(self) -> None:
        if self.started:                    # a cancelled timer of the EventsExecutor may still fire
            return
        now = time.monotonic_ns()
        # with actuated-only sensing the estimator answers a sample once its IMU sample is in: it subscribes
        # to the IMU too (besides the recorder, when there is one)
        imu_short = self.actuated_only and \
            self.pub_imu.get_subscription_count() < 1 + (1 if self.recorder_node else 0)
        if self.pub_joints.get_subscription_count() < self.min_state_subscribers or imu_short or \
                not self._recorder_ready():
            self._matched_since = None
            return
        if self._matched_since is None:
            self._matched_since = now
        if now - self._matched_since < self.start_delay_ns:
            return
        self.destroy_timer(self._start_timer)   # cancel() alone left it firing (2 ms of graph queries each)
        if self._match_sub is not None:
            self.destroy_subscription(self._match_sub)
            self._match_sub = None
        self.started = True
        if self.stop_time_s == rules.NO_STOP_TIME_S:
            self.get_logger().info(f"stop_time_s = {rules.NO_STOP_TIME_S:g}: stepping until shut down")
        # stamps are origin + k period; an origin exact in a float64 lets the stamp of any later sample be
        # computed from an array stamp (the trajectory generator announces the next one)
        self.origin_ns = 0 if self.mode == "lockstep" else array_stamp(self.get_clock().now().nanoseconds)
        self.publish_sample()
        if self.mode == "lockstep":
            self._advance_lockstep()
            self.create_timer(self._lockstep_poll_period_s, self._advance_lockstep)

    def _start_clock(self, origin_ns: int) -> None:
        """Real time: the loop's wall clock starts once sample 0 is answered (the graph's first-call costs
        are behind it) or its wait expired; the grid is origin_ns + k period from then on."""
        self.clock_started = True
        self.scheduler.start_clock(origin_ns)

    # ---- samples ----------------------------------------------------------------------------
    def publish_sample(self) -> None:
        """joint_states (and /clock) now; the IMU sample, which no controller uses, once the answer to
        this sample is in (or before the next sample), off the critical path."""
        self._flush_imu()
        joints, imu = self.plant.measure()
        stamp = self.origin_ns + self.plant.step_count * self.dt_ns
        if self.pub_clock is not None:
            self.pub_clock.publish(wire.encode_clock(stamp))
        self.sample_stamp_ns = array_stamp(stamp)
        self.scheduler.published(self.sample_stamp_ns, time.monotonic_ns())
        self._imu_pending = (stamp, imu)
        if self.actuated_only:
            self.pub_joints.publish(wire.encode_actuated_joint_state(stamp, joints.position, joints.velocity,
                                                                     joints.effort))
            self._flush_imu()
            t = self.plant.truth()
            pos, vel = t.joint_position, t.joint_velocity
            self.pub_truth.publish(wire.encode_array((pos[0], pos[1], *t.platform_position, vel[0], vel[1],
                                                      *t.platform_velocity, t.assembly_mode, self.sample_stamp_ns),
                                                     layout.TRUTH_FIELDS))
        else:
            self.pub_joints.publish(wire.encode_joint_state(stamp, joints.position, joints.velocity, joints.effort))
        if self.scheduler.finished:
            self._finish()

    def _finish(self) -> None:
        """The sample at stop_time_s is out: step no more, say so."""
        self._flush_imu()
        self.finished = True
        self.finished_wall_ns = time.monotonic_ns()
        self.publish_diagnostics()

    def _flush_imu(self) -> None:
        if self._imu_pending is not None:
            (stamp, imu), p = self._imu_pending, self.params
            self._imu_pending = None
            self.pub_imu.publish(wire.encode_imu(stamp, imu.linear_acceleration, imu.angular_velocity,
                                                 p.imu_accel_noise_std_mps2, p.imu_gyro_noise_std_rad_s))

    def _advance(self, periods_due) -> bool:
        """Integrate the periods the scheduler says are due (``periods_due(wall_ns)`` -> one torque per
        period), report a watchdog change or a lock-step miss at once, publish the next sample."""
        was_fault, was_missed = self.watchdog.fault, self.scheduler.stats.missed_deadlines
        torques = periods_due(time.monotonic_ns())
        if not torques:
            return False
        for tau in torques:
            self.plant.step(tau)
        if self.watchdog.fault != was_fault:
            w = self.watchdog
            if w.fault:
                self.log("error", "fault", lambda: f"watchdog: no valid command for {w.timeout_periods} "
                                                   f"periods, torque zeroed ({w.faults_total} faults so far)")
            else:
                self.log("info", "clear", lambda: "watchdog: valid commands are back, fault cleared")
            self._report_event()
        elif self.mode == "lockstep" and self.scheduler.stats.missed_deadlines != was_missed:
            self._report_event()            # a lock-step wait expired: say so now, not after the watchdog
        self.publish_sample()
        return True

    def _advance_lockstep(self) -> None:
        while self.started and not self.finished and self._advance(self.scheduler.lockstep_periods):
            pass

    # ---- the real-time clock, driven by the spin loop (fivebar_msgs_py.node_tools.spin_until) --------
    def next_wakeup_ns(self) -> int | None:
        """Real time: when [ns, time.monotonic_ns] the spin loop is to call :meth:`wake`: the next grid
        point once the loop's clock runs, every period before it; None in lock-step or after the end. The
        spin loop's own wait ends there (ros2_control's loop: the update on the clock, the executor's
        callbacks in between), with no rcl timer (StepScheduler.next_tick_ns: why not) and no poll."""
        if self.mode != "realtime" or self.finished:
            return None
        if not self.clock_started:
            return self._last_wake_ns + self.dt_ns
        return self.scheduler.next_tick_ns()

    def wake(self, now_ns: int) -> None:
        """Real time: integrate the periods elapsed on the wall clock and publish the next sample (before
        the clock starts: start it once the first answer is in or its wait expired)."""
        if not self.clock_started:
            self._last_wake_ns = now_ns
            if self.started and self.scheduler.first_answer_ready(now_ns):
                self._start_clock(now_ns)
        elif not self.finished:
            self._advance(self.scheduler.realtime_tick)

    # ---- commands ---------------------------------------------------------------------------
    def _on_command(self, data: bytes) -> None:
        now = time.monotonic_ns()
        try:
            tau, stamp = command_fields(wire.decode_array(data))
        except MessageError as exc:
            self.watchdog.refuse(str(exc))
            raise                           # counted and reported by the input guard as well
        if not self.started or self.finished:
            return
        if self._check_publishers_each_command and self._matched_command_publishers != self._command_publishers \
                and self.count_publishers(layout.COMMAND) != self._command_publishers:
            # DDS matched or lost a publisher the last check did not count: when the graph shows it too,
            # who is it (the graph's count costs 21 us, so it is not asked on every command)
            self._check_command_publishers()
        if self.foreign_publishers:
            reason = self.scheduler.refuse_foreign(f"{self.foreign_publishers} also publish on `command`")
        else:
            reason = self.scheduler.answer(tau, stamp, now)
        if reason is not None:
            self.log("warning", "refused", lambda: f"command refused ({self.watchdog.rejected} so far): {reason}")
        elif self.mode == "lockstep":
            self._advance_lockstep()
        elif not self.clock_started:
            self._start_clock(time.monotonic_ns())
        self._flush_imu()                   # the answer is taken: the sample's IMU, off the critical path
        if self._diagnostics_due:
            self.publish_diagnostics()      # and the periodic diagnostics (0.3-2 ms), in the period's slack

    def _on_command_publishers_matched(self, count: int) -> None:
        """DDS matched or unmatched a publisher on `command`: the next command checks who publishes."""
        self._matched_command_publishers = count

    def _watch_command_publishers(self) -> None:
        """The periodic check: the publisher count (~20 us); the names (milliseconds) only when it changed
        or a name was not resolved yet."""
        if self.count_publishers(layout.COMMAND) != self._command_publishers or self._unresolved_publishers:
            self._check_command_publishers()

    def _check_command_publishers(self) -> None:
        """Any node but ``command_source`` publishing on `command` is a fault: no command is taken then."""
        publishers = self.get_publishers_info_by_topic(layout.COMMAND)
        self._command_publishers = len(publishers)
        names = [i.node_name for i in publishers]
        self._unresolved_publishers = UNRESOLVED_NODE_NAME in names
        if len(names) == 1 and names[0] == UNRESOLVED_NODE_NAME:
            names = []      # the one publisher's node is not resolved in the graph yet: not a second one
        foreign = sorted(set(names) - {self.command_source})
        if foreign != self.foreign_publishers:
            self.foreign_publishers = foreign
            if foreign:
                self.get_logger().error(f"nodes {foreign} publish on `command` besides {self.command_source!r}: "
                                        "no command is applied while they do")
            self.publish_diagnostics()

    # ---- diagnostics ------------------------------------------------------------------------
    def exit_due(self) -> bool:
        """The run finished ``exit_after_finish_s`` ago: run_nodes ends the node (exit code 0)."""
        return self.finished and self.exit_after_finish_s >= 0.0 and \
            time.monotonic_ns() - self.finished_wall_ns >= self.exit_after_finish_s * 1e9

    def statistics(self) -> dict:
        end = self.finished_wall_ns or time.monotonic_ns()
        wall = (end - self.scheduler.wall_origin_ns) * 1e-9 if self.started else 0.0
        return {"mode": self.mode, "steps": self.plant.step_count, "time_s": self.plant.time_s,
                "stepping_wall_s": wall, "finished": self.finished, **self.scheduler.summary(),
                "foreign_command_publishers": ",".join(self.foreign_publishers),
                "saturated_steps": self.plant.saturated_steps,
                **{f"scheduling_{k}": v for k, v in self.scheduling.items()}}

    def _report_event(self) -> None:
        """Diagnostics now for a watchdog change or a lock-step miss, at most every
        ``diagnostics_event_interval_s`` (a storm of faults would otherwise load every listener)."""
        now = time.monotonic_ns()
        if now - self._last_event_report_ns >= self.event_interval_ns:
            self._last_event_report_ns = now
            self.publish_diagnostics()

    def _diagnostics_timer(self) -> None:
        """The periodic diagnostics: now, or while the real-time clock runs after the next answer."""
        if self.clock_started and not self.finished:
            self._diagnostics_due = True
        else:
            self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        self._diagnostics_due = False
        if not self.context.ok():
            return
        stats = self.statistics()
        w = self.watchdog
        if w.fault:
            level, message = DiagnosticStatus.ERROR, "watchdog: no valid command, torque zeroed"
        elif self.foreign_publishers:
            level, message = DiagnosticStatus.ERROR, \
                f"foreign publishers on `command`: {self.foreign_publishers}; no command applied"
        elif w.missed_periods:
            level, message = DiagnosticStatus.WARN, \
                f"no command for the last {w.missed_periods} periods (watchdog at {w.timeout_periods})"
        elif w.rejected:
            level, message = DiagnosticStatus.WARN, f"{w.rejected} commands refused"
        else:
            level, message = DiagnosticStatus.OK, "running" if not self.finished else "finished"
        # serialized here (wire): the rclpy message objects cost ~0.8 ms a report, more than a period's slack
        self.pub_diag.publish(wire.encode_diagnostic_array(self.sample_stamp_ns, [
            (level, layout.PLANT_STATUS, message, "fivebar", [(k, str(v)) for k, v in stats.items()])]))


def main(args=None) -> int:
    return run_nodes([PlantNode], args, until=lambda nodes: nodes[0].exit_due())


if __name__ == "__main__":
    import sys
    sys.exit(main())
