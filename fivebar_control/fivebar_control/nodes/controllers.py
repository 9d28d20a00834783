"""`ctc_controller` and `vc_controller` nodes: one torque candidate per state sample.

Each joins joint_states and desired_motion of the same stamp, evaluates its law from the scenario's
controller model (ComputedTorqueController, eq. 6 / VirtualConstraintController, eq. 36) and publishes
the candidate on ctc/command or vc/command (layout.COMMAND_FIELDS, stamped with the state's stamp).
The CTC candidate can be non-finite exactly on the Type 2 locus; the supervisor then gives it no weight.
"""
from __future__ import annotations

from fivebar_msgs_py import layout, qos, wire
from fivebar_msgs_py.convert import desired_values
from fivebar_msgs_py.node_tools import declare_parameters, run_nodes
from std_msgs.msg import Float64MultiArray

from ..ctc import ComputedTorqueController
from ..model import ControlModel
from ..trajectory import DesiredMotion
from ..virtual_constraint import VirtualConstraintController
from .common import SCENARIO_PARAMETER, SampleJoinNode, node_scenario


class CandidateNode(SampleJoinNode):
    """Shared shell: join (state, desired) by stamp -> law -> candidate."""

    node_name = ""
    topic = ""

    def make_law(self, model: ControlModel, gains):
        raise NotImplementedError

    def __init__(self, **kwargs):
        super().__init__(self.node_name, ("state", "desired"), **kwargs)
        scenario = node_scenario(declare_parameters(self, (SCENARIO_PARAMETER,)))
        self.model = ControlModel(scenario.model_params)
        self.law = self.make_law(self.model, scenario.gains)
        self.pub = self.create_publisher(Float64MultiArray, self.topic, qos.STREAM)
        self.inputs.subscribe(Float64MultiArray, layout.DESIRED_MOTION, self._on_desired, qos.STREAM)

    def _on_desired(self, data: bytes) -> None:
        pos, vel, acc, point, tangent, segment, stamp = desired_values(wire.decode_array(data))
        self.offer(stamp, "desired", DesiredMotion(pos, vel, acc, point, tangent, segment))

    def on_sample(self, stamp: int, parts: dict) -> None:
        position, velocity = parts["state"]
        s = self.model.state(position, velocity)
        torque = self.law.torque(s, self.model.terms(s), parts["desired"])
        self.pub.publish(wire.encode_command(torque, stamp))


class CtcNode(CandidateNode):
    node_name, topic = "ctc_controller", layout.CTC_COMMAND

    def make_law(self, model, gains):
        return ComputedTorqueController(model, gains.ctc_kp, gains.ctc_kd)


class VcNode(CandidateNode):
    node_name, topic = "vc_controller", layout.VC_COMMAND

    def make_law(self, model, gains):
        return VirtualConstraintController(model, gains.vc_kp, gains.vc_kd)


def ctc_main(args=None) -> int:
    return run_nodes([CtcNode], args)


def vc_main(args=None) -> int:
    return run_nodes([VcNode], args)
