"""`ctc_controller` node: the computed-torque candidate (ComputedTorqueController, eq. 6) per state sample.

Joins joint_states and desired_motion of the same stamp (nodes.common.CandidateNode) and publishes the
candidate on ctc/command. It can be non-finite exactly on the Type 2 locus; the supervisor then gives
it no weight. Parameters: kp [1/s^2], kd [1/s] (settable at run time), model.*, model_error.*.
"""
from __future__ import annotations

from fivebar_msgs_py import layout
from fivebar_msgs_py.node_tools import run_nodes

from ..ctc import ComputedTorqueController
from .common import CandidateNode


class CtcNode(CandidateNode):
    node_name, topic = "ctc_controller", layout.CTC_COMMAND

    def make_law(self, model, kp, kd):
        return ComputedTorqueController(model, kp, kd)


def main(args=None) -> int:
    return run_nodes([CtcNode], args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
