"""`vc_controller` node: the virtual-constraint candidate (VirtualConstraintController, eq. 36) per state sample.

Joins joint_states and desired_motion of the same stamp (nodes.common.CandidateNode) and publishes the
candidate on vc/command. Parameters: kp [1/s^2], kd [1/s] of the error dynamics of eq. 34 (settable at
run time), model.*, model_error.*.
"""
from __future__ import annotations

from fivebar_msgs_py import layout
from fivebar_msgs_py.node_tools import run_nodes

from ..virtual_constraint import VirtualConstraintController
from .common import CandidateNode


class VcNode(CandidateNode):
    node_name, topic = "vc_controller", layout.VC_COMMAND

    def make_law(self, model, kp, kd):
        return VirtualConstraintController(model, kp, kd)


def main(args=None) -> int:
    return run_nodes([VcNode], args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
