"""`fivebar cell`: start every node of the cell, run a scenario, record it, stop, summarise from the bag.

One process with one executor (default), or one process per node (``processes=True``). The plant,
trajectory generator, both controllers and the supervisor get their parameters from the scenario;
the recorder writes ``bags/<name>.mcap`` (rosbag2 MCAP profile). The summary is computed from the
bag with the same function as `fivebar sim`, so both print the same keys.
"""
from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from pathlib import Path

import rclpy
import yaml
from rclpy.context import Context
from rclpy.parameter import Parameter

from fivebar_msgs_py import layout
from fivebar_msgs_py.node_tools import StopRequest, make_executor, spin_until

from .scenario import Scenario, load_scenario
from .supervision import ProcessSupervisor, node_command

#: node name -> (module, class, console-script function)
NODES = {
    "recorder": ("fivebar_control.nodes.recorder", "Recorder", "main"),
    "trajectory_generator": ("fivebar_control.nodes.trajectory_generator", "TrajectoryGeneratorNode", "main"),
    "ctc_controller": ("fivebar_control.nodes.controllers", "CtcNode", "ctc_main"),
    "vc_controller": ("fivebar_control.nodes.controllers", "VcNode", "vc_main"),
    "supervisor": ("fivebar_control.nodes.supervisor", "SupervisorNode", "main"),
    "plant": ("fivebar_sim.plant_node", "PlantNode", "main"),
}
MODES = ("lockstep", "realtime")
#: Nodes a --processes cell restarts when they die (the plant's watchdog holds the robot meanwhile);
#: a new plant would restart the physics and a new recorder would refuse the existing bag.
RESTARTABLE = ("trajectory_generator", "ctc_controller", "vc_controller", "supervisor")
STATE_SUBSCRIBERS = 5  # trajectory_generator, ctc, vc, supervisor, recorder


def ros_environment() -> dict[str, str]:
    """The environment every process of the cell runs in: DDS on localhost, a non-default domain, and
    the cell's Fast DDS profile (fivebar_msgs_py.dds: transports on loopback and shared memory only)."""
    from fivebar_msgs_py.dds import profile_environment
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", "61")
    env.update(profile_environment(env))
    return env


@dataclasses.dataclass
class CellRun:
    summary: dict
    bag_path: Path
    plant_statistics: dict
    message_counts: dict


def node_parameters(scenario: Scenario, scenario_spec: str, mode: str, bag_path: Path,
                    processes: bool) -> dict[str, dict]:
    """Parameters of every node for one run (ROS parameter names and values)."""
    plant = {
        "mode": mode,
        "control_period_s": scenario.control_period_s,
        "substeps": scenario.substeps,
        "backend": scenario.backend,
        # the complete plant truth, so the node builds exactly the scenario's parameters
        "plant_overrides_yaml": yaml.safe_dump(scenario.plant_params.to_mapping()),
        "start_x_m": float(scenario.waypoints[0][0]),
        "start_y_m": float(scenario.waypoints[0][1]),
        "stop_time_s": scenario.duration_s,
        "min_state_subscribers": STATE_SUBSCRIBERS,
        "start_delay_s": 1.0 if processes else 0.2,
    }
    metadata = yaml.safe_dump({"scenario": dict(scenario.source), "scenario_name": scenario.name, "mode": mode,
                               "controller": scenario.controller,
                               "parameters": scenario.plant_params.to_mapping(),
                               "model_parameters": scenario.model_params.to_mapping()})
    control = {"scenario": scenario_spec}
    return {"plant": plant, "trajectory_generator": control, "ctc_controller": control,
            "vc_controller": control, "supervisor": control,
            "recorder": {"path": str(bag_path), "metadata_yaml": metadata}}


def write_parameter_file(params: dict[str, dict], path: Path) -> None:
    """A ROS 2 parameter file (``--params-file``) with one section per node."""
    # one dict per node: a shared dict would be dumped as a YAML alias, which rcl refuses
    path.write_text(yaml.safe_dump({name: {"ros__parameters": dict(values)} for name, values in params.items()}))


def _import(module: str, name: str):
    mod = __import__(module, fromlist=[name])
    return getattr(mod, name)


def resolve_scenario_spec(spec: str) -> str:
    """Built-in names stay; files become absolute paths (the nodes may run elsewhere)."""
    return spec if spec in ("paper",) else str(Path(spec).resolve())


def default_bag_path(scenario: Scenario, mode: str) -> Path:
    return Path("bags") / f"{scenario.name}-{scenario.controller}-{mode}.mcap"


def run_in_process(scenario: Scenario, params: dict[str, dict], mode: str, executor: str = "events",
                   timeout_s: float | None = None) -> tuple[dict, dict]:
    """All nodes in this process, one executor, a private context. Returns (plant stats, counts)."""
    context = Context()
    rclpy.init(context=context, args=[])
    nodes = {}
    try:
        for name, (module, cls, _) in NODES.items():
            overrides = [Parameter(k, value=v) for k, v in params[name].items()]
            nodes[name] = _import(module, cls)(context=context, parameter_overrides=overrides)
        ex = make_executor(executor, context)
        for n in nodes.values():
            ex.add_node(n)
        plant, recorder = nodes["plant"], nodes["recorder"]
        limit = timeout_s if timeout_s is not None else 60.0 + 100.0 * scenario.duration_s
        t_end = time.monotonic() + limit
        with StopRequest() as stop:
            spin_until(ex, context, lambda: plant.finished or stop.requested or time.monotonic() > t_end,
                       timeout_s=0.01)
            if not plant.finished and not stop.requested:
                raise TimeoutError(f"the cell did not finish the scenario within {limit:.0f} s "
                                   f"(plant at t = {plant.plant.time_s:.3f} s)")
        # let the answer to the last sample and the last messages reach the recorder
        counts = recorder.message_counts
        t_drain = time.monotonic() + (0.3 if stop.requested else 2.0)
        spin_until(ex, context, lambda: counts.get(layout.COMMAND, 0) >= counts.get(layout.JOINT_STATES, 0)
                   or time.monotonic() > t_drain, timeout_s=0.01)
        t_settle = time.monotonic() + 0.1
        spin_until(ex, context, lambda: time.monotonic() > t_settle, timeout_s=0.01)
        stats = plant.statistics()
        recorder.close()
        return {**stats, **({"interrupted_by": stop.describe()} if stop.requested else {})}, \
            dict(recorder.message_counts)
    finally:
        for n in nodes.values():
            n.destroy_node()
        rclpy.try_shutdown(context=context)


def run_processes(scenario: Scenario, params: dict[str, dict], timeout_s: float | None = None) -> tuple[dict, dict]:
    """One process per node, supervised (:class:`.supervision.ProcessSupervisor`: a dead control node is
    restarted while the plant's watchdog holds the robot); this process watches the plant's diagnostics
    for the end. SIGINT/SIGTERM stop every node in order; the run is then summarised from the bag so far."""
    from diagnostic_msgs.msg import DiagnosticArray
    from fivebar_msgs_py import qos

    env = ros_environment()
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        params_file = f.name
    write_parameter_file(params, Path(params_file))
    commands = {name: node_command(module, func, ["-r", f"__node:={name}", "--params-file", params_file])
                for name, (module, _, func) in NODES.items()}
    procs = ProcessSupervisor(commands, env, restartable=RESTARTABLE)
    context = Context()
    rclpy.init(context=context, args=[])
    status: dict = {}
    try:
        procs.start()
        node = rclpy.create_node("fivebar_cell_monitor", context=context)

        def on_diag(msg: DiagnosticArray) -> None:
            for s in msg.status:
                if s.name == "fivebar plant":
                    status.update({kv.key: kv.value for kv in s.values})
        node.create_subscription(DiagnosticArray, layout.DIAGNOSTICS, on_diag, qos.STREAM)
        ex = make_executor("events", context)
        ex.add_node(node)
        limit = timeout_s if timeout_s is not None else 90.0 + 200.0 * scenario.duration_s
        t_end = time.monotonic() + limit

        def done() -> bool:
            if stop.requested:
                return True
            procs.poll()
            return status.get("finished") == "True" or time.monotonic() > t_end
        with StopRequest() as stop:
            spin_until(ex, context, done, timeout_s=0.05)
            if status.get("finished") != "True" and not stop.requested:
                raise TimeoutError(f"the cell did not finish the scenario within {limit:.0f} s")
        t_drain = time.monotonic() + (0.0 if stop.requested else 1.0)
        spin_until(ex, context, lambda: time.monotonic() > t_drain, timeout_s=0.05)
        node.destroy_node()
        run = {"supervision": procs.report(), **({"interrupted_by": stop.describe()} if stop.requested else {})}
        return {**{k: _diagnostic_value(v) for k, v in status.items()}, **run}, {}
    finally:
        with StopRequest():                     # a second Ctrl-C does not cut the orderly stop short
            procs.stop()
        rclpy.try_shutdown(context=context)
        os.unlink(params_file)


def _diagnostic_value(text: str):
    """A diagnostics KeyValue string back to the number or flag the plant's statistics() held."""
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def run_cell(scenario_spec: str, mode: str = "lockstep", *, processes: bool = False, bag: str | Path | None = None,
             controller: str | None = None, executor: str = "events", timeout_s: float | None = None) -> CellRun:
    """Run a scenario on the node graph and summarise it from its bag."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    spec = resolve_scenario_spec(scenario_spec)
    scenario = load_scenario(spec)
    if controller:
        scenario = scenario.with_controller(controller)
        with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False, dir=None) as f:
            yaml.safe_dump(dict(scenario.source), f)
        spec = f.name
    bag_path = Path(bag) if bag else default_bag_path(scenario, mode)
    bag_path.parent.mkdir(parents=True, exist_ok=True)
    if bag_path.exists():
        bag_path.unlink()
    params = node_parameters(scenario, spec, mode, bag_path, processes)
    try:
        if processes:
            stats, counts = run_processes(scenario, params, timeout_s)
        else:
            stats, counts = run_in_process(scenario, params, mode, executor, timeout_s)
    finally:
        if controller:
            os.unlink(spec)
    from .bag.reader import read_run
    from .metrics import summarize
    record, info = read_run(bag_path)
    summary = {"scenario": scenario.name, "mode": mode,
               **summarize(record, scenario.plant_params, scenario.planned_crossings(), scenario.controller)}
    return CellRun(summary, bag_path, stats, counts or dict(info.get("counts", {})))
