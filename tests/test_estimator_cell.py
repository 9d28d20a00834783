"""The cell's node graph in lock-step with actuated-only sensing: the plant, the state estimator, the
trajectory generator, both laws and the supervisor (the cell's own parameters, fivebar_control.cell),
watched by a monitor that alone reads plant/truth. The commands are the headless run's (to rounding)."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from fivebar_control.cell import NODES, _import, cell_nodes, node_parameters
from fivebar_control.headless import run_loop
from fivebar_control.scenario import load_scenario, scenario_from_mapping
from fivebar_msgs_py import layout, qos

from rosgraph import graph

SHORT = {"waypoints": [[0.0, 0.15], [0.0, 0.04], [-0.02, 0.13]], "segment_duration_s": 0.4,
         "controller": "multi", "hold_s": 0.1}
WATCHERS = ("recorder", "mechanism_publisher")


@pytest.mark.parametrize("path", [SHORT, dict(load_scenario("paper").source)], ids=["short", "paper"])
def test_lockstep_graph_with_the_estimator_crosses_like_the_headless_run(tmp_path, path):
    scenario = scenario_from_mapping({**path, "sensing": "actuated_only"}, "actuated_only")
    nodes = cell_nodes(scenario)
    assert set(nodes) - set(NODES) == {"state_estimator"}
    params = node_parameters(scenario, "lockstep", tmp_path / "unused.mcap", processes=False)
    params["plant"].update(recorder_node="", start_delay_s=0.0, min_state_subscribers=1)   # no recorder here
    with graph() as g:
        built = {}
        for name, (module, cls, _) in nodes.items():
            if name not in WATCHERS:
                built[name] = _import(module, cls)(context=g.context, parameter_overrides=[
                    Parameter(k, value=v) for k, v in params[name].items()])
                g.executor.add_node(built[name])
                g.nodes.append(built[name])
        monitor = g.node("analysis_monitor")
        truth, commands = {}, {}
        monitor.create_subscription(Float64MultiArray, layout.PLANT_TRUTH,
                                    lambda m: truth.setdefault(int(m.data[-1]), m.data[8]), qos.STREAM)
        monitor.create_subscription(Float64MultiArray, layout.COMMAND,
                                    lambda m: commands.setdefault(int(m.data[2]), tuple(m.data[:2])), qos.STREAM)
        plant = built["plant"]
        assert g.spin_until(lambda: plant.finished, 120.0), plant.statistics()
        g.spin_for(0.2)
        stats = plant.statistics()
        # in the running graph, the analysis monitor is the only reader of the truth
        assert {i.node_name for i in monitor.get_subscriptions_info_by_topic(layout.PLANT_TRUTH)} == \
            {"analysis_monitor"}
    assert stats["missed_deadlines"] == 0 and stats["watchdog_faults"] == 0
    record, estimation = run_loop(scenario)
    stamps = sorted(commands)
    assert len(stamps) == len(record) - 1 or len(stamps) == len(record)
    cell = np.array([commands[s] for s in stamps])
    # as tests/test_cell.py: the graph samples the plan at k * period_ns * 1e-9, the headless loop at k * dt
    # (the last bit of the time differs now and then), so the commands agree to rounding, not bit for bit
    assert np.max(np.abs(cell - record.command[:len(stamps)])) < 1e-9
    modes = np.array([truth[s] for s in sorted(truth)])
    assert np.count_nonzero(np.diff(modes)) == scenario.planned_crossings() > 0
    assert np.array_equal(modes, estimation.truth_assembly_mode[:len(modes)])
