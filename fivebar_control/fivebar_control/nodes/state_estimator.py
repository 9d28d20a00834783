"""`state_estimator` node: the platform and joint state from the actuated encoders and the IMU
(fivebar_control.estimator.StateEstimator), for a plant with ``sensors.sensing: actuated_only``.

Joins joint_states (q11, q21: any JointState that has them) and imu of the same stamp, steps the
estimator with the torque the plant applied (the JointState effort), and publishes, stamped with the
sample's stamp:
* estimator/joint_states (JointState, layout.JOINT_NAMES): the estimated joints, what the controllers,
  the supervisor and the trajectory generator take instead of joint_states (their ``state_topic``);
* estimator/state (layout.ESTIMATOR_FIELDS): platform position and velocity, their covariance, the
  tracked assembly mode, the ambiguity flag and the signed distance to the Type 2 locus;
* diagnostics: WARN while a stop inside the band leaves the assembly mode ambiguous (said at once when it
  starts or ends), the counters (crossings, ambiguous stops, direct-kinematics check failures) every
  ``diagnostics_period_s``.
It never reads the plant's truth topic. Parameters: model.*, model_error.* (the controller's model, sensor noise
figures included), start_x_m, start_y_m (the known start pose), initial_assembly_mode (+1, -1; 0: that of
the working mode at the start pose), control_period_s.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from fivebar_msgs_py import layout, qos, rules, wire
from fivebar_msgs_py.node_tools import InputGuard, Output, ParameterRefused, ParameterSpec, declare_parameters, run_nodes
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from ..estimator import EstimatorError, StateEstimator
from .common import MODEL_PARAMETERS, PAPER_DEFAULTS, StampJoin, node_model

PARAMETERS = (
    ParameterSpec.from_rule(rules.COORDINATE_M, PAPER_DEFAULTS["plant"]["start_x_m"], "start_x_m", read_only=True),
    ParameterSpec.from_rule(rules.COORDINATE_M, PAPER_DEFAULTS["plant"]["start_y_m"], "start_y_m", read_only=True),
    ParameterSpec("initial_assembly_mode", 0, "assembly mode at the start pose: +1 (sin q13 > 0), -1, or 0 for "
                  "that of the working mode there", minimum=-1, maximum=1, read_only=True),
    ParameterSpec.from_rule(rules.CONTROL_PERIOD_S, PAPER_DEFAULTS["plant"]["control_period_s"], read_only=True),
    ParameterSpec("diagnostics_period_s", 1.0, "period of the estimator's diagnostics [s]", minimum=0.01,
                  maximum=60.0, read_only=True),
) + MODEL_PARAMETERS


class StateEstimatorNode(Node):
    node_name = "state_estimator"

    def __init__(self, **kwargs):
        super().__init__(self.node_name, **kwargs)
        p = declare_parameters(self, PARAMETERS)
        mode = p["initial_assembly_mode"]
        try:
            self.estimator = StateEstimator(node_model(self, p), (p["start_x_m"], p["start_y_m"]),
                                            control_period_s=p["control_period_s"], initial_mode=mode or None)
        except EstimatorError as exc:
            raise ParameterRefused(f"{self.node_name}: {exc}") from None
        self.join = StampJoin(("state", "imu"))
        self.origin_ns: int | None = None       # stamp of the first sample: the estimator's time origin
        self.pub_joints = Output(self, JointState, layout.ESTIMATED_JOINT_STATES, qos.STREAM_PUBLISHER)
        self.pub_state = Output(self, Float64MultiArray, layout.ESTIMATOR_STATE, qos.STREAM_PUBLISHER)
        self.pub_diag = self.create_publisher(DiagnosticArray, layout.DIAGNOSTICS, qos.STREAM)
        self.inputs = InputGuard(self)
        self.inputs.subscribe(JointState, layout.JOINT_STATES, self._on_state, qos.STREAM)
        self.inputs.subscribe(Imu, layout.IMU, self._on_imu, qos.STREAM)
        self._ambiguous = False
        self.create_timer(p["diagnostics_period_s"], self.publish_diagnostics)

    def _on_state(self, data: bytes) -> None:
        stamp, position, velocity, effort = wire.decode_actuated_joint_state(data)
        self._offer(stamp, "state", (position, velocity, effort))

    def _on_imu(self, data: bytes) -> None:
        stamp, rate, _ = wire.decode_imu(data)
        self._offer(stamp, "imu", rate[2])

    def _offer(self, stamp: int, key: str, value) -> None:
        parts = self.join.add(stamp, key, value)
        if parts is None:
            return
        if self.origin_ns is None:
            self.origin_ns = stamp
        position, velocity, effort = parts["state"]
        e = self.estimator.step((stamp - self.origin_ns) * 1e-9, position, velocity, parts["imu"], effort)
        self.pub_joints.publish(wire.encode_joint_state(stamp, e.joint_position, e.joint_velocity, effort))
        x, y, vx, vy = e.state[2], e.state[3], e.state[6], e.state[7]
        self.pub_state.publish(wire.encode_array(
            (x, y, vx, vy, *e.platform_covariance().reshape(16).tolist(), e.assembly_mode, float(e.ambiguous),
             e.locus_distance_m, e.locus_distance_std_m, stamp), layout.ESTIMATOR_FIELDS))
        if e.ambiguous != self._ambiguous:
            self._ambiguous = e.ambiguous
            self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        if not self.context.ok():
            return
        t = self.estimator.tracker
        if t.ambiguous:
            level, message = DiagnosticStatus.WARN, "stopped inside the Type 2 band: assembly mode ambiguous"
        else:
            level, message = DiagnosticStatus.OK, f"assembly mode {t.mode:+d}"
        values = {"assembly_mode": t.mode, "ambiguous": t.ambiguous, "crossings": t.crossings,
                  "ambiguous_stops": t.ambiguous_events, "periods": self.estimator.periods,
                  "consistency_failures": self.estimator.consistency_failures, "dropped_samples": self.join.dropped}
        stamp = 0
        if self.estimator.estimate is not None and self.origin_ns is not None:
            stamp = self.origin_ns + int(round(self.estimator.estimate.stamp_s * 1e9))
        self.pub_diag.publish(wire.encode_diagnostic_array(stamp, [
            (level, layout.ESTIMATOR_STATUS, message, "fivebar", [(k, str(v)) for k, v in values.items()])]))


def main(args=None) -> int:
    return run_nodes([StateEstimatorNode], args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
