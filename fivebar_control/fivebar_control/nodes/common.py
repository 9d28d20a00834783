"""Wiring shared by the control nodes: the controller's model parameters, state samples and stamp joins.

Every control node declares the controller's model as ``model.<section>.<key>`` and
``model_error.<scale>`` (fivebar_control.node_parameters) and builds it with :func:`node_model`.
Defaults of every parameter: the built-in paper scenario, so a node run alone runs the paper's setup.
"""
from __future__ import annotations

from fivebar_msgs_py import layout, qos, rules, wire
from fivebar_msgs_py.convert import MessageError, desired_values
from fivebar_msgs_py.node_tools import InputGuard, Output, ParameterRefused, ParameterSpec, declare_parameters
from fivebar_sim.loop import AnswerDeadline
from fivebar_sim.parameters import FiveBarParameters, ParameterError
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..model import ControlModel
from ..node_parameters import MODEL_ERROR_PREFIX, MODEL_PREFIX, nest, scenario_parameters
from ..scenario import MODEL_ERROR_KEYS, load_scenario, model_with_error
from ..trajectory import DesiredMotion

#: Every node's parameters for the built-in paper scenario: the defaults of the node parameters.
PAPER_DEFAULTS = scenario_parameters(load_scenario("paper"))

#: The controller's model (read-only): ``model.*`` as in the parameter file, ``model_error.*`` factors.
MODEL_PARAMETERS = tuple(
    ParameterSpec(name, value, f"controller model: {name[len(MODEL_PREFIX) + 1:]} (SI units, as in the "
                  "parameter file)", read_only=True)
    for name, value in PAPER_DEFAULTS["supervisor"].items() if name.startswith(MODEL_PREFIX + ".")
) + tuple(ParameterSpec.from_rule(rules.MODEL_ERROR_SCALE, 1.0, f"{MODEL_ERROR_PREFIX}.{key}", read_only=True)
          for key in MODEL_ERROR_KEYS)


#: Where a control node takes its state samples (JointState, layout.JOINT_NAMES): the plant's joint_states,
#: or the state estimator's estimate when the plant senses the actuated joints only (sensors.sensing).
STATE_TOPIC = ParameterSpec("state_topic", layout.JOINT_STATES, "topic of the state samples: joint_states, or "
                            f"{layout.ESTIMATED_JOINT_STATES} when the state estimator runs", read_only=True,
                            choices=(layout.JOINT_STATES, layout.ESTIMATED_JOINT_STATES))

#: Real time, opt-in: a state sample taken later than this after its tick is not answered (its answer would
#: be late, and answering it puts later answers behind: fivebar_sim.loop.AnswerDeadline); 0 (the default,
#: and the cell's) answers every sample. Across processes the cell recovers from stalls better without it
#: (measured: tests/test_faults_cell.py), so it is a node option only.
ANSWER_DEADLINE = ParameterSpec("answer_deadline_s", 0.0, "real time: state samples older than this are not "
                                "answered (counted as stale) [s]; 0: answer every sample (lock-step)",
                                minimum=0.0, maximum=10.0, read_only=True)


def node_model(node: Node, values: dict) -> FiveBarParameters:
    """The controller's model from the node's ``model.*`` and ``model_error.*`` parameter values."""
    try:
        base = FiveBarParameters.from_mapping(nest(values, MODEL_PREFIX))
    except ParameterError as exc:
        raise ParameterRefused(f"{node.get_name()}: parameter {MODEL_PREFIX}.{exc}") from None
    return model_with_error(base, nest(values, MODEL_ERROR_PREFIX))


class StampJoin:
    """Collects the parts of one state sample that arrive on different topics (keyed by the sample's
    stamp in ns) and hands them over once complete. Older incomplete samples are dropped and counted."""

    def __init__(self, keys: tuple[str, ...], capacity: int = 64):
        self.keys = keys
        self.capacity = capacity
        self.pending: dict[int, dict] = {}
        self.dropped = 0

    def add(self, stamp_ns: int, key: str, value) -> dict | None:
        parts = self.pending.setdefault(stamp_ns, {})
        parts[key] = value
        if len(parts) < len(self.keys):
            if len(self.pending) > self.capacity:
                oldest = min(self.pending)
                del self.pending[oldest]
                self.dropped += 1
            return None
        del self.pending[stamp_ns]
        for old in [s for s in self.pending if s < stamp_ns]:
            del self.pending[old]
            self.dropped += 1
        return parts


class SampleJoinNode(Node):
    """A node that acts once per state sample, when the state (joint_states, or the estimate: parameter
    ``state_topic``) and its other inputs of the same stamp have all arrived. Subclasses subscribe through ``self.inputs`` (:class:`InputGuard`), call
    ``offer(stamp, key, value)`` from their handlers and implement ``on_sample(stamp, parts)``; a sample
    that cannot be decoded or evaluated is refused, counted per reason, reported on `diagnostics` and
    produces no output. The per-period topics are taken and sent serialized (:mod:`fivebar_msgs_py.wire`)."""

    def __init__(self, name: str, keys: tuple[str, ...], **kwargs):
        super().__init__(name, **kwargs)
        self.join = StampJoin(keys)
        self.inputs = InputGuard(self)
        values = declare_parameters(self, (STATE_TOPIC, ANSWER_DEADLINE))
        deadline_ns = int(values[ANSWER_DEADLINE.name] * 1e9)
        self.answer_gate = AnswerDeadline(deadline_ns) if deadline_ns else None
        self.inputs.subscribe(JointState, values[STATE_TOPIC.name], self._on_state, qos.STREAM)

    def offer(self, stamp: int, key: str, value) -> None:
        parts = self.join.add(stamp, key, value)
        if parts is not None:
            self.on_sample(stamp, parts)

    def on_sample(self, stamp: int, parts: dict) -> None:
        raise NotImplementedError

    def _on_state(self, data: bytes) -> None:
        stamp, position, velocity, _ = wire.decode_joint_state(data)
        if self.answer_gate is not None and self.answer_gate.late(self.get_clock().now().nanoseconds, stamp):
            raise MessageError("state sample taken later than answer_deadline_s after its tick: its answer "
                               "would be late", reason="stale")
        self.offer(stamp, "state", (position, velocity))


class CandidateNode(SampleJoinNode):
    """Shared shell of ctc_controller and vc_controller: join (state, desired) by stamp -> law -> candidate
    on ``topic`` (layout.COMMAND_FIELDS, stamped with the state's stamp). Parameters: the law's gains
    ``kp`` [1/s^2] and ``kd`` [1/s] (settable at run time; the next sample uses them) and the model."""

    node_name = ""
    topic = ""

    def make_law(self, model: ControlModel, kp: float, kd: float):
        raise NotImplementedError

    def __init__(self, **kwargs):
        super().__init__(self.node_name, ("state", "desired"), **kwargs)
        defaults = PAPER_DEFAULTS[self.node_name]
        values = declare_parameters(self, (
            ParameterSpec.from_rule(rules.KP, defaults["kp"]),
            ParameterSpec.from_rule(rules.KD, defaults["kd"]),
        ) + MODEL_PARAMETERS, on_change=self._parameter_changed)
        self.model = ControlModel(node_model(self, values))
        self.law = self.make_law(self.model, values["kp"], values["kd"])
        self.pub = Output(self, Float64MultiArray, self.topic, qos.STREAM_PUBLISHER)
        self.inputs.subscribe(Float64MultiArray, layout.DESIRED_MOTION, self._on_desired, qos.STREAM)

    def _parameter_changed(self, name: str, value) -> None:
        if name in ("kp", "kd"):
            self.law = self.make_law(self.model, self.get_parameter("kp").value, self.get_parameter("kd").value)

    def _on_desired(self, data: bytes) -> None:
        pos, vel, acc, point, tangent, segment, stamp = desired_values(wire.decode_array(data))
        self.offer(stamp, "desired", DesiredMotion(pos, vel, acc, point, tangent, segment))

    def on_sample(self, stamp: int, parts: dict) -> None:
        position, velocity = parts["state"]
        s = self.model.state(position, velocity)
        torque = self.law.torque(s, self.model.terms(s), parts["desired"])
        self.pub.publish(wire.encode_command(torque, stamp))
