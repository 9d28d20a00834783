"""`plant` node: the emulated five-bar on topics (a thin shell over FiveBarPlant).

Publishes joint_states (JointState: q11, q21, q12, q22, q13; effort = applied torque), imu and, in
lock-step, /clock; takes the torque command (Float64MultiArray, fivebar_msgs_py.layout.COMMAND_FIELDS).

* lockstep: sim time. The plant advances one period only when the command answering its last sample
  has arrived (or, after ``lockstep_wait_s`` of wall time, as a missed period under the watchdog).
* realtime: a wall-clock timer; each tick integrates the elapsed periods under the held command; a
  command that did not answer the previous sample before the tick is a missed deadline.
Watchdog: ``watchdog_periods`` periods without a valid command -> zero torque and an ERROR diagnostic;
it clears when valid commands return. Invalid commands are refused, counted and logged, never applied.
"""
from __future__ import annotations

import time

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from fivebar_msgs_py import layout, qos, wire
from fivebar_msgs_py.layout import array_stamp
from fivebar_msgs_py.convert import MessageError, command_fields, imu_msg, ns_to_time
from fivebar_msgs_py.node_tools import (InputGuard, ParameterRefused, ParameterSpec, declare_parameters, run_nodes,
                                        yaml_mapping_problem)
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from .dynamics import BACKENDS
from .loop import CommandWatchdog, LoopStatistics
from .parameters import ParameterError, load_parameters
from .plant import FiveBarPlant


PARAMETERS = (
    ParameterSpec("mode", "lockstep", "lockstep (sim time, steps on each command) or realtime (wall clock)",
                  choices=("lockstep", "realtime"), read_only=True),
    ParameterSpec("control_period_s", 1e-3, "control period [s]; the torque is held during it",
                  minimum=1e-5, maximum=0.1, read_only=True),
    ParameterSpec("substeps", 2, "RK4 steps per control period", minimum=1, maximum=1000, read_only=True),
    ParameterSpec("backend", "pinocchio", "closed-chain dynamics formulation", choices=tuple(BACKENDS),
                  read_only=True),
    ParameterSpec("parameter_file", "", "parameter YAML of the plant truth ('' = the nominal file)",
                  read_only=True),
    ParameterSpec("plant_overrides_yaml", "", "nested parameter overrides as YAML (e.g. sensor noise, seed)",
                  read_only=True, check=yaml_mapping_problem),
    ParameterSpec("start_x_m", 0.0, "initial platform x [m] (at rest)", minimum=-1.0, maximum=1.0, read_only=True),
    ParameterSpec("start_y_m", 0.15, "initial platform y [m] (at rest)", minimum=-1.0, maximum=1.0, read_only=True),
    ParameterSpec("stop_time_s", 0.0, "stop stepping at this plant time [s] (0: run until shut down)",
                  minimum=0.0, maximum=1e6),
    ParameterSpec("watchdog_periods", 20, "periods without a valid command before the torque is zeroed",
                  minimum=1, maximum=1_000_000),
    ParameterSpec("lockstep_wait_s", 0.5, "lock-step: wall time to wait for a command before the period "
                  "counts as missed [s]", minimum=1e-4, maximum=3600.0),
    ParameterSpec("start_delay_s", 0.5, "settle time after the graph has matched, before the first sample [s]",
                  minimum=0.0, maximum=60.0),
    ParameterSpec("min_state_subscribers", 0, "joint_states subscribers to wait for before the first sample",
                  minimum=0, maximum=1000),
    ParameterSpec("diagnostics_period_s", 1.0, "period of the diagnostics message [s]", minimum=0.01, maximum=60.0),
)


class PlantNode(Node):
    def __init__(self, **kwargs):
        super().__init__("plant", **kwargs)
        p = declare_parameters(self, PARAMETERS, on_change=self._parameter_changed)
        self.mode = p["mode"]
        try:
            overrides = yaml.safe_load(p["plant_overrides_yaml"]) if p["plant_overrides_yaml"] else None
            self.params = load_parameters(p["parameter_file"] or None, overrides)
            self.plant = FiveBarPlant(self.params, (p["start_x_m"], p["start_y_m"]),
                                      control_period_s=p["control_period_s"], substeps=p["substeps"],
                                      backend=p["backend"])
        except (ParameterError, ValueError) as exc:
            raise ParameterRefused(f"plant: {exc}") from None
        self.dt_ns = int(round(p["control_period_s"] * 1e9))
        self.stop_time_s = p["stop_time_s"]
        self.lockstep_wait_ns = int(p["lockstep_wait_s"] * 1e9)
        self.start_delay_ns = int(p["start_delay_s"] * 1e9)
        self.min_state_subscribers = p["min_state_subscribers"]
        self.watchdog = CommandWatchdog(p["watchdog_periods"])
        self.stats = LoopStatistics()
        self.started = False
        self.finished = False
        self.finished_wall_ns = 0
        self.stale_commands = 0
        self.sample_stamp_ns = 0        # array_stamp() of the last published sample
        self.sample_wall_ns = 0         # wall time it was published
        self.answered = True            # the command for the last sample has arrived
        self.origin_ns = 0              # stamp of step 0
        self.wall_origin_ns = 0
        self.last_tick_ns = 0
        self._matched_since = None

        self.pub_joints = self.create_publisher(JointState, layout.JOINT_STATES, qos.STREAM)
        self.pub_imu = self.create_publisher(Imu, layout.IMU, qos.STREAM)
        self.pub_clock = self.create_publisher(Clock, layout.CLOCK, qos.CLOCK) if self.mode == "lockstep" else None
        self.pub_diag = self.create_publisher(DiagnosticArray, layout.DIAGNOSTICS, qos.STREAM)
        self.inputs = InputGuard(self)
        self.inputs.subscribe(Float64MultiArray, layout.COMMAND, self._on_command, qos.STREAM)
        self._start_timer = self.create_timer(0.01, self._try_start)
        self._wait_timer = None
        self._tick_timer = None
        self.create_timer(p["diagnostics_period_s"], self.publish_diagnostics)

    # ---- start-up ---------------------------------------------------------------------------
    def _parameter_changed(self, name, value) -> None:
        if name == "watchdog_periods":
            self.watchdog.timeout_periods = int(value)
        elif name == "stop_time_s":
            self.stop_time_s = float(value)
        elif name == "lockstep_wait_s":
            self.lockstep_wait_ns = int(value * 1e9)

    def _try_start(self) -> None:
        matched = (self.pub_joints.get_subscription_count() >= self.min_state_subscribers)
        now = time.monotonic_ns()
        if not matched:
            self._matched_since = None
            return
        if self._matched_since is None:
            self._matched_since = now
        if now - self._matched_since < self.start_delay_ns:
            return
        self._start_timer.cancel()
        self.started = True
        self.wall_origin_ns = now
        self.origin_ns = 0 if self.mode == "lockstep" else self.get_clock().now().nanoseconds
        self.publish_sample()
        if self.mode == "lockstep":
            self._wait_timer = self.create_timer(min(self.lockstep_wait_ns * 1e-9 / 4, 0.05), self._lockstep_wait)
        else:
            self.last_tick_ns = now
            self._tick_timer = self.create_timer(self.dt_ns * 1e-9, self._realtime_tick)

    # ---- samples ----------------------------------------------------------------------------
    def publish_sample(self) -> None:
        joints, imu = self.plant.measure()
        stamp = self.origin_ns + self.plant.step_count * self.dt_ns
        if self.pub_clock is not None:
            self.pub_clock.publish(Clock(clock=ns_to_time(stamp)))
        self.sample_stamp_ns, self.sample_wall_ns, self.answered = array_stamp(stamp), time.monotonic_ns(), False
        self.pub_joints.publish(wire.encode_joint_state(stamp, joints.position, joints.velocity, joints.effort))
        p = self.params
        self.pub_imu.publish(imu_msg(stamp, imu.linear_acceleration, imu.angular_velocity,
                                     p.imu_accel_noise_std_mps2, p.imu_gyro_noise_std_rad_s))
        if self.stop_time_s > 0.0 and self.plant.time_s >= self.stop_time_s - 0.5 * self.plant.dt:
            if not self.finished:
                self.finished = True
                self.finished_wall_ns = time.monotonic_ns()
                self.publish_diagnostics()

    def advance(self, periods: int = 1) -> None:
        """Integrate ``periods`` control periods under the watchdog's torque, then sample."""
        for _ in range(periods):
            was_fault = self.watchdog.fault
            self.plant.step(self.watchdog.torque_for_period())
            if self.watchdog.fault != was_fault:
                if self.watchdog.fault:
                    self.get_logger().error(f"watchdog: no valid command for {self.watchdog.timeout_periods} "
                                            "periods, torque zeroed")
                else:
                    self.get_logger().info("watchdog: valid commands are back, fault cleared")
                self.publish_diagnostics()
        self.publish_sample()

    # ---- commands ---------------------------------------------------------------------------
    def _on_command(self, data: bytes) -> None:
        try:
            tau, stamp = command_fields(wire.decode_array(data))
        except MessageError as exc:
            self.watchdog.rejected += 1
            self.watchdog.last_rejection = str(exc)
            self.get_logger().warning(f"command refused ({self.watchdog.rejected} so far): {exc}",
                                      throttle_duration_sec=1.0)
            return
        if not self.started or self.finished:
            return
        if stamp is not None and stamp != self.sample_stamp_ns:
            # a command for another sample: ignored in lock-step; in real time an older one is late
            # but still the newest torque there is, so it is held
            self.stale_commands += 1
            if self.mode == "lockstep" or stamp > self.sample_stamp_ns:
                return
        elif self.answered:
            if self.mode == "lockstep":
                return  # a second answer to the same sample
        else:
            self.answered = True
            self.stats.add_latency((time.monotonic_ns() - self.sample_wall_ns) * 1e-9)
        if not self.watchdog.offer(tau):
            self.get_logger().warning(f"command refused: {self.watchdog.last_rejection}", throttle_duration_sec=1.0)
            return
        if self.mode == "lockstep":
            self.advance()

    def _lockstep_wait(self) -> None:
        if self.started and not self.finished and not self.answered and \
                time.monotonic_ns() - self.sample_wall_ns > self.lockstep_wait_ns:
            self.stats.deadline(False)
            self.advance()

    def _realtime_tick(self) -> None:
        if self.finished:
            return
        now = time.monotonic_ns()
        self.stats.add_period((now - self.last_tick_ns) * 1e-9)
        self.last_tick_ns = now
        due = (now - self.wall_origin_ns) // self.dt_ns - self.plant.step_count
        if due < 1:
            return
        self.stats.deadline(self.answered)
        self.advance(int(min(due, 1000)))

    # ---- diagnostics ------------------------------------------------------------------------
    def statistics(self) -> dict:
        s = self.stats.summary()
        w = self.watchdog
        end = self.finished_wall_ns or time.monotonic_ns()
        return {"mode": self.mode, "steps": self.plant.step_count, "time_s": self.plant.time_s,
                "stepping_wall_s": (end - self.wall_origin_ns) * 1e-9 if self.started else 0.0,
                "finished": self.finished, "watchdog_fault": w.fault, "watchdog_faults": w.faults_total,
                "watchdog_recoveries": w.recoveries, "rejected_commands": w.rejected,
                "stale_commands": self.stale_commands, "saturated_steps": self.plant.saturated_steps, **{
                    "deadlines": s["deadlines"], "missed_deadlines": s["missed_deadlines"],
                    "deadline_met_fraction": s["deadline_met_fraction"],
                    "period_p50_s": s["period_s"]["p50"], "period_p99_s": s["period_s"]["p99"],
                    "period_max_s": s["period_s"]["max"], "latency_p50_s": s["latency_s"]["p50"],
                    "latency_p99_s": s["latency_s"]["p99"], "latency_max_s": s["latency_s"]["max"]}}

    def publish_diagnostics(self) -> None:
        stats = self.statistics()
        status = DiagnosticStatus(name="fivebar plant", hardware_id="fivebar")
        if self.watchdog.fault:
            status.level, status.message = DiagnosticStatus.ERROR, "watchdog: no valid command, torque zeroed"
        elif self.watchdog.rejected:
            status.level, status.message = DiagnosticStatus.WARN, f"{self.watchdog.rejected} commands refused"
        else:
            status.level, status.message = DiagnosticStatus.OK, "running" if not self.finished else "finished"
        status.values = [KeyValue(key=k, value=str(v)) for k, v in stats.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = ns_to_time(self.sample_stamp_ns)
        self.pub_diag.publish(msg)


def main(args=None) -> int:
    return run_nodes([PlantNode], args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
