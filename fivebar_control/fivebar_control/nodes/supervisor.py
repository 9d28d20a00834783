"""`supervisor` node: 1/cond(A) and sigma from the measured state, and the blended command (eq. 47).

For each state sample it waits for the candidates computed from that same sample (ctc/command and
vc/command with the sample's stamp), publishes supervisor/status (layout.SUPERVISOR_FIELDS) and the
command u = sigma u_vc + (1 - sigma) u_ctc. With the parameter controller 'ctc', sigma = 0 and only
the CTC candidate is awaited. A blend with no finite answer is not sent (the plant's watchdog acts).
Parameters: epsilon (settable at run time, e.g. ``ros2 param set supervisor epsilon 0.05``: the next
sample uses it), controller (multi | ctc), model.*, model_error.*.
"""
from __future__ import annotations

from fivebar_msgs_py import layout, qos, rules, wire
from fivebar_msgs_py.convert import MessageError, command_fields
from fivebar_msgs_py.node_tools import Output, ParameterSpec, PathLogger, declare_parameters, run_nodes
from std_msgs.msg import Float64MultiArray

from ..model import ControlModel
from ..supervisor import CONTROLLERS, NoFiniteCommandError, Supervisor, blend
from .common import MODEL_PARAMETERS, PAPER_DEFAULTS, SampleJoinNode, StampJoin, node_model

PARAMETERS = (
    ParameterSpec.from_rule(rules.EPSILON, PAPER_DEFAULTS["supervisor"]["epsilon"]),
    ParameterSpec("controller", PAPER_DEFAULTS["supervisor"]["controller"],
                  "multi: blend CTC and VC by sigma; ctc: the CTC alone (sigma = 0)", choices=CONTROLLERS,
                  read_only=True),
) + MODEL_PARAMETERS


class SupervisorNode(SampleJoinNode):
    node_name = "supervisor"

    def __init__(self, **kwargs):
        super().__init__(self.node_name, ("state", "ctc", "vc"), **kwargs)
        values = declare_parameters(self, PARAMETERS, on_change=self._parameter_changed)
        self.model = ControlModel(node_model(self, values))
        self.supervisor = Supervisor(values["epsilon"], values["controller"])
        self.ctc_only = values["controller"] == "ctc"
        if self.ctc_only:
            self.join = StampJoin(("state", "ctc"))
        self.no_finite = 0
        self.log = PathLogger(self)
        self.pub_command = Output(self, Float64MultiArray, layout.COMMAND, qos.STREAM_PUBLISHER)
        self.pub_status = Output(self, Float64MultiArray, layout.SUPERVISOR_STATUS, qos.STREAM_PUBLISHER)
        self.inputs.subscribe(Float64MultiArray, layout.CTC_COMMAND, lambda m: self._on_candidate("ctc", m),
                              qos.STREAM)
        if not self.ctc_only:
            self.inputs.subscribe(Float64MultiArray, layout.VC_COMMAND, lambda m: self._on_candidate("vc", m),
                                  qos.STREAM)

    def _parameter_changed(self, name: str, value) -> None:
        if name == "epsilon":
            self.supervisor.epsilon = float(value)

    def _on_candidate(self, key: str, data: bytes) -> None:
        torque, stamp = command_fields(wire.decode_array(data), allow_non_finite=True)
        if stamp is None:
            raise MessageError("a candidate must carry the stamp of its state sample", reason="stamp")
        self.offer(stamp, key, torque)

    def on_sample(self, stamp: int, parts: dict) -> None:
        position, velocity = parts["state"]
        t = self.model.terms(self.model.state(position, velocity))
        r, sigma = self.supervisor.assess(t)
        self.pub_status.publish(wire.encode_supervisor(r, sigma, stamp))
        try:
            torque = blend(sigma, parts.get("vc", (0.0, 0.0)), parts["ctc"])
        except NoFiniteCommandError as exc:
            self.no_finite += 1
            self.log("error", "no_finite", lambda: f"no command sent: {exc}")
            return
        self.pub_command.publish(wire.encode_command(torque, stamp))


def main(args=None) -> int:
    return run_nodes([SupervisorNode], args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
