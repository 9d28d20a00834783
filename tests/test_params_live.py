"""Node parameters on a running cell: a newcomer changes epsilon on the live supervisor with a parameter
call (the SetParameters service, as `ros2 param set supervisor epsilon 0.05` does) and sigma follows."""
from __future__ import annotations

import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import Float64MultiArray

from fivebar_control.cell import node_parameters
from fivebar_control.node_parameters import scenario_parameters
from fivebar_control.nodes.ctc_controller import CtcNode
from fivebar_control.nodes.supervisor import SupervisorNode
from fivebar_control.nodes.trajectory_generator import TrajectoryGeneratorNode
from fivebar_control.nodes.vc_controller import VcNode
from fivebar_control.scenario import load_scenario, scenario_from_mapping
from fivebar_control.supervisor import blend_weight
from fivebar_msgs_py import layout, qos
from fivebar_sim.plant_node import PlantNode

from rosgraph import graph

OLD, NEW = 0.1, 0.05


def call(g, future, timeout_s=5.0):
    assert g.spin_until(future.done, timeout_s), "no answer from the parameter service"
    return future.result()


def test_epsilon_set_by_a_parameter_call_changes_sigma_on_the_next_samples():
    scenario = load_scenario("paper")
    assert scenario.gains.epsilon == OLD
    params = node_parameters(scenario, "lockstep", bag_path=None, processes=False)
    with graph() as g:
        plant = g.add(PlantNode, **{**params["plant"], "min_state_subscribers": 4, "start_delay_s": 0.0,
                                    "recorder_node": ""})                  # no recorder here
        g.add(TrajectoryGeneratorNode, **params["trajectory_generator"])
        for cls in (CtcNode, VcNode):
            g.add(cls, **params[cls.node_name])
        supervisor = g.add(SupervisorNode, **params["supervisor"])
        newcomer = g.node("newcomer")
        status = []       # (stamp, 1/cond(A), sigma) in arrival order
        newcomer.create_subscription(Float64MultiArray, layout.SUPERVISOR_STATUS,
                                     lambda m: status.append((m.data[2], m.data[0], m.data[1])), qos.STREAM)
        client = AsyncParameterClient(newcomer, "supervisor")
        assert g.spin_until(lambda: client.services_are_ready(), 10.0)
        assert g.spin_until(lambda: plant.plant.time_s > 1.0, 60.0)

        refused = call(g, client.set_parameters([Parameter("epsilon", value=0.7)])).results[0]
        assert not refused.successful and "epsilon" in refused.reason and "0.5" in refused.reason
        assert supervisor.supervisor.epsilon == OLD                      # a refused value changes nothing
        answer = call(g, client.set_parameters([Parameter("epsilon", value=NEW)])).results[0]
        assert answer.successful, answer.reason
        changed_at = len(status)
        assert g.spin_until(lambda: plant.finished, 60.0)
        g.spin_for(0.1)
        got = call(g, client.get_parameters(["epsilon"])).values[0].double_value
        assert got == NEW

    # every sample's sigma is eq. 47's for the epsilon in force: the old one before the call, the new after
    before, after = status[:changed_at], status[changed_at + 1:]
    assert before and after
    assert all(sigma == blend_weight(r, OLD) for _, r, sigma in before)
    assert all(sigma == blend_weight(r, NEW) for _, r, sigma in after)
    # and the change shows: samples with OLD <= 1/cond(A) < 2 OLD would have had sigma > 0 before
    differs = [(r, sigma) for _, r, sigma in after if blend_weight(r, OLD) != blend_weight(r, NEW)]
    assert differs and all(sigma < blend_weight(r, OLD) for r, sigma in differs)


def test_gains_and_model_error_reach_the_controllers():
    scenario = scenario_from_mapping({"waypoints": [[0.0, 0.15], [0.0, 0.035]], "segment_duration_s": 0.4,
                                      "controller": "multi", "gains": {"ctc_kp": 400.0, "vc_kd": 30.0},
                                      "model_error": {"mass_scale": 1.1}, "epsilon": 0.08})
    params = scenario_parameters(scenario)
    with graph() as g:
        ctc = g.add(CtcNode, **params["ctc_controller"])
        vc = g.add(VcNode, **params["vc_controller"])
        supervisor = g.add(SupervisorNode, **params["supervisor"])
        assert (ctc.law.kp, ctc.law.kd, vc.law.kp, vc.law.kd) == (400.0, 60.0, 900.0, 30.0)
        assert supervisor.supervisor.epsilon == 0.08
        for node in (ctc, vc, supervisor):
            assert node.model.params == scenario.model_params        # the controller's model, error included
            assert node.model.params.platform_mass_kg == pytest.approx(1.1 * scenario.plant_params.platform_mass_kg)
        # gains are settable at run time too; a value outside the rule is refused and changes nothing
        assert ctc.set_parameters([Parameter("kp", value=625.0)])[0].successful and ctc.law.kp == 625.0
        result = ctc.set_parameters([Parameter("kd", value=0.0)])[0]
        assert not result.successful and "kd" in result.reason and ctc.law.kd == 60.0
        # the model is read-only: a run does not swap the controller's model under it
        assert not vc.set_parameters([Parameter("model_error.mass_scale", value=2.0)])[0].successful
