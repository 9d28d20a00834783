"""`fivebar cell`: start every node of the cell, run a scenario, record it, stop, summarise from the bag.

One process with one executor (default), or one process per node (``processes=True``). Every node
gets its own typed parameters, mapped from the scenario once (fivebar_control.node_parameters) plus
the run's (:func:`node_parameters`); no node reads the scenario file. The recorder writes
``bags/<name>-<controller>-<mode>.mcap`` (rosbag2 MCAP profile) unless told otherwise, and never
replaces an existing file unless ``overwrite``. The summary is computed from the bag with the same
function as `fivebar sim`, so both print the same keys.
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
import time
from pathlib import Path
from typing import Iterable

import rclpy
import yaml
from rclpy.context import Context
from rclpy.parameter import Parameter

from fivebar_msgs_py import intra_process, layout
from fivebar_msgs_py.node_tools import StopRequest, make_executor, spin_until
from fivebar_msgs_py.realtime import DEFAULT_RT_PRIORITY, SchedulingRequest, granted_scheduling, scheduled
from fivebar_sim.loop import PIPELINE_PERIODS, loop_summary
from fivebar_sim.plant_node import RECORDABLE_TOPICS

from .bag.summary import diagnostic_value, estimation_keys
from .node_parameters import scenario_parameters
from .scenario import Scenario, load_scenario
from .supervision import NodeFailure, ProcessSupervisor, node_command

#: node name -> (module, class, console-script function)
NODES = {
    "recorder": ("fivebar_control.nodes.recorder", "Recorder", "main"),
    # off the control path (listens only, normal priority): the drawing on `mechanism`
    "mechanism_publisher": ("fivebar_control.nodes.mechanism_publisher", "MechanismPublisher", "main"),
    "trajectory_generator": ("fivebar_control.nodes.trajectory_generator", "TrajectoryGeneratorNode", "main"),
    "ctc_controller": ("fivebar_control.nodes.ctc_controller", "CtcNode", "main"),
    "vc_controller": ("fivebar_control.nodes.vc_controller", "VcNode", "main"),
    "supervisor": ("fivebar_control.nodes.supervisor", "SupervisorNode", "main"),
    "plant": ("fivebar_sim.plant_node", "PlantNode", "main"),
}
#: The state estimator: started, and the control nodes fed from it (their state_topic), when the plant
#: senses the actuated joints only (sensors.sensing: actuated_only; :func:`cell_nodes`).
ESTIMATOR_NODE = {"state_estimator": ("fivebar_control.nodes.state_estimator", "StateEstimatorNode", "main")}
#: Nodes whose state samples come from the estimator when it runs.
ESTIMATE_READERS = ("trajectory_generator", "ctc_controller", "vc_controller", "supervisor", "mechanism_publisher")
MODES = ("lockstep", "realtime")
#: Watchers that run in child processes of a real-time "one process" cell (at normal priority): under the
#: control path's GIL a mechanism frame (~1 ms of Python every 20 ms) delays the chain past its deadlines.
#: The recorder stays in the cell's process on the bus and writes in a writer process (its ``writer``
#: parameter: only a queue append a message on the control path's thread): measured, a recorder process
#: fed over DDS cost the cell's process ~300 us a period in DDS copies, and the paper run's deadline
#: fraction was 0.971 against 0.984 at the median of six alternating pairs.
OUT_OF_PROCESS_WATCHERS = ("mechanism_publisher",)
#: Topics of the intra-process bus that a watcher publishes: a cell that runs that watcher in its own
#: process takes them over DDS (the in-process recorder records them from there).
WATCHER_TOPICS = {"mechanism_publisher": (layout.MECHANISM,)}
#: Nodes a --processes cell restarts when they die (the plant's watchdog holds the robot meanwhile);
#: a new plant would restart the physics and a new recorder would refuse the existing bag.
RESTARTABLE = ("trajectory_generator", "ctc_controller", "vc_controller", "supervisor")
#: How often a one-process cell looks at its watcher processes and the recorder's writer process [s] (a
#: dead one ends the run, as across processes: neither the recorder nor the drawing is restarted).
WATCHER_POLL_PERIOD_S = 0.1
#: Nodes with a file to finalise when their cell dies: they get SIGTERM, the others SIGKILL (supervision).
FINALISING_NODES = ("recorder",)
#: What happened to the run itself, in its summary: the signal that ended it early, node restarts.
RUN_EVENTS = ("interrupted_by", "supervision")
STATE_SUBSCRIBERS = 5  # trajectory_generator, ctc, vc, supervisor, recorder
ACTUATED_ONLY_STATE_SUBSCRIBERS = 2  # state_estimator, recorder
#: Wall time the plant waits after the graph has matched, before its first sample [s]: one process
#: matches at once; separate processes need imports and discovery to settle (first message 0.4-0.6 s).
#: (The recorder's own report of its DDS matches gates the first sample too: the graph lists endpoints
#: before they match, and a processes bag then missed the supervisor's first commands.)
START_DELAY_S = {"one process": 0.2, "processes": 1.0}
#: Wall-clock allowances of the runner [s]; none changes a result (lock-step is paced by the commands,
#: real time by the plant's timer). A run must end within base + per sim second x the scenario's duration
#: (generous: a loaded 2-core machine runs a lock-step cell at ~1/10 of real time); after the end the
#: runner waits up to `drain` for the answer to the last sample (`drain_after_signal` when a signal
#: ended the run), then `settle` for the last messages to reach the recorder.
TIMEOUT_BASE_S = {"one process": 60.0, "processes": 90.0}
TIMEOUT_PER_SIM_S = {"one process": 100.0, "processes": 200.0}
DRAIN_S = {"one process": 2.0, "processes": 1.0}
DRAIN_AFTER_SIGNAL_S = {"one process": 0.3, "processes": 0.0}
SETTLE_S = 0.1
#: Characters a scenario name keeps in the default bag file name (others become '_').
BAG_NAME_CHARACTERS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")
#: SCHED_FIFO priority of a real-time cell's nodes (ros2_control's convention): --rt-priority P (default
#: realtime.DEFAULT_RT_PRIORITY) plus the node's offset; the drawing (it only watches, and may drop frames)
#: stays at normal priority. The control path shares one priority: a subscriber above its publisher preempts it
#: inside ``publish`` (the wake-up of a higher SCHED_FIFO task is immediate), so the publisher pays for
#: the subscriber's callback. Measured across processes with the trajectory generator 2 below the plant
#: and 1 below the controllers: its publish took 560 us at the median, its queue grew to 60 ms and the
#: cell never recovered from its first watchdog fault (0 of 8 crossings); with one priority 6 of 8.
#: The recorder runs SCHED_FIFO too, 10 below: it never delays a control callback, and it is not starved
#: as it was at normal priority, when a real-time run across processes (both cores busy) lost up to two
#: thirds of joint_states in the recorder (the writers' histories overflowed); 0 lost at 10 below.
RT_PRIORITY_OFFSETS = {"plant": 0, "state_estimator": 0, "ctc_controller": 0, "vc_controller": 0,
                       "supervisor": 0, "trajectory_generator": 0, "recorder": -10}


#: One process per node in real time, opt-in (``split_cpus``, ``fivebar cell --cpu-split``): the nodes' CPU
#: sets (``realtime_cpus``), two groups on the two halves of the CPUs the cell may use (one CPU each on 2
#: cores). The chain of a period is plant -> (CTC, VC) -> supervisor -> plant: the plant, the CTC and the
#: supervisor share a half, the VC computes beside them on the other with the trajectory generator, the
#: recorder and the estimator. Unpinned, each SCHED_FIFO process migrated 100-2300 times a second between
#: the two cores; pinned, none. Measured here (2 cores, d = 2, SCHED_FIFO 40, alternating runs; docs/realtime.md):
#: paper runs better pinned in 8 of 12 pairs, the raw chain in 2 of 4 and the harness's blocks not at all,
#: so it is not the default.
RT_CPU_GROUPS = {"plant": 0, "ctc_controller": 0, "supervisor": 0,
                 "vc_controller": 1, "state_estimator": 1, "trajectory_generator": 1, "recorder": 1}


def cpu_split(cpus: Iterable[int]) -> dict[str, str]:
    """``realtime_cpus`` of each node of :data:`RT_CPU_GROUPS` for a cell that may use ``cpus``: group 0
    on the lower half, group 1 on the upper half ('0' and '1' on 2 CPUs); {} on fewer than 2 CPUs."""
    cpus = sorted(set(cpus))
    if len(cpus) < 2:
        return {}
    half = len(cpus) // 2
    halves = (",".join(map(str, cpus[:half])), ",".join(map(str, cpus[half:])))
    return {name: halves[group] for name, group in RT_CPU_GROUPS.items()}


#: Fast DDS publication mode of a real-time one-process cell (unless RMW_FASTRTPS_PUBLICATION_MODE is set):
#: with the intra-process bus, DDS serves only the watchers' processes, and the asynchronous mode hands
#: that to Fast DDS's thread. Measured (paper, SCHED_FIFO, quiet): deadline fraction 0.92-0.97
#: synchronous, 0.97-0.99 asynchronous.
REALTIME_PUBLICATION_MODE = "ASYNCHRONOUS"


@contextlib.contextmanager
def publication_mode(mode: str | None):
    """RMW_FASTRTPS_PUBLICATION_MODE = ``mode`` while a context is initialised (rmw reads it then), unless
    the user set it; None: unchanged."""
    name = "RMW_FASTRTPS_PUBLICATION_MODE"
    if mode is None or name in os.environ:
        yield
        return
    os.environ[name] = mode
    try:
        yield
    finally:
        os.environ.pop(name, None)


def ros_environment() -> dict[str, str]:
    """The environment every process of the cell runs in: DDS on localhost, a non-default domain, and
    the cell's Fast DDS profile (fivebar_msgs_py.dds: transports on loopback and shared memory only)."""
    from fivebar_msgs_py.dds import profile_environment
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", "61")
    env.update(profile_environment(env))
    return env


def cell_nodes(scenario: Scenario) -> dict:
    """The nodes of a run: :data:`NODES`, and the state estimator when the plant senses the actuated joints only."""
    return {**NODES, **ESTIMATOR_NODE} if scenario.plant_params.sensing == "actuated_only" else NODES


@dataclasses.dataclass
class CellRun:
    summary: dict
    bag_path: Path
    plant_statistics: dict
    message_counts: dict


def node_parameters(scenario: Scenario, mode: str, bag_path: Path, processes: bool,
                    rt_priority: int = DEFAULT_RT_PRIORITY, pipeline_periods: int | None = None,
                    split_cpus: bool = False) -> dict[str, dict]:
    """Parameters of every node for one run (ROS parameter names and values): the scenario's
    (node_parameters.scenario_parameters) and the run's (mode, start-up, the recorder's bag, the
    real-time ones of :func:`realtime_parameters`; ``pipeline_periods`` None: the scenario's; with
    ``split_cpus`` a real-time cell across processes pins its nodes as :func:`cpu_split`)."""
    params = scenario_parameters(scenario)
    d = scenario.pipeline_periods if pipeline_periods is None else PIPELINE_PERIODS.check(pipeline_periods)
    for name, extra in realtime_parameters(scenario, mode, rt_priority, d).items():
        params[name] = {**params.get(name, {}), **extra}
    if processes and split_cpus and mode == "realtime" and rt_priority > 0:
        for name, cpus in cpu_split(os.sched_getaffinity(0)).items():
            if name in params:
                params[name]["realtime_cpus"] = cpus
    params["plant"].update(mode=mode, min_state_subscribers=STATE_SUBSCRIBERS,
                           start_delay_s=START_DELAY_S["processes" if processes else "one process"])
    if "state_estimator" in cell_nodes(scenario):
        plant = params["plant"]
        params["state_estimator"].update(start_x_m=plant["start_x_m"], start_y_m=plant["start_y_m"],
                                         control_period_s=scenario.control_period_s,
                                         **{k: v for k, v in params["supervisor"].items()
                                            if k.startswith(("model.", "model_error."))})
        for name in ESTIMATE_READERS:
            params[name] = {**params.get(name, {}), "state_topic": layout.ESTIMATED_JOINT_STATES}
        plant["min_state_subscribers"] = ACTUATED_ONLY_STATE_SUBSCRIBERS
        # the bag holds the estimate and the truth too (the summary's estimation keys); the plant waits for them
        params["recorder"] = {**params["recorder"], "topics": list(layout.ALL_MESSAGE_TYPES)}
        plant["recorded_topics"] = RECORDABLE_TOPICS
    metadata = yaml.safe_dump({"scenario": dict(scenario.source), "scenario_name": scenario.name, "mode": mode,
                               "controller": scenario.controller,
                               "parameters": scenario.plant_params.to_mapping(),
                               "model_parameters": scenario.model_params.to_mapping()})
    model = {k: v for k, v in params["supervisor"].items() if k.startswith(("model.", "model_error."))}
    params["mechanism_publisher"] = {**params["mechanism_publisher"], **model}
    # a one-process cell records in its own process (on the bus): the writing goes to a writer process,
    # off the control path's GIL (measured in lock-step: ~100 us of every period otherwise)
    params["recorder"] = {**params["recorder"], "path": str(bag_path), "metadata_yaml": metadata,
                          "writer": "thread" if processes else "process"}
    return params


def write_parameter_file(params: dict[str, dict], path: Path) -> None:
    """A ROS 2 parameter file (``--params-file``) with one section per node."""
    # rcl refuses YAML aliases, which PyYAML writes for any object (dict, list) shared between nodes
    class NoAliases(yaml.SafeDumper):
        def ignore_aliases(self, data):
            return True
    path.write_text(yaml.dump({name: {"ros__parameters": dict(values)} for name, values in params.items()},
                              Dumper=NoAliases))


def _import(module: str, name: str):
    mod = __import__(module, fromlist=[name])
    return getattr(mod, name)


def run_timeout_s(scenario: Scenario, arrangement: str) -> float:
    """Wall time a run of ``scenario`` may take before the runner gives up [s] (``arrangement``: 'one process'
    or 'processes')."""
    return TIMEOUT_BASE_S[arrangement] + TIMEOUT_PER_SIM_S[arrangement] * scenario.duration_s


def default_bag_path(scenario: Scenario, mode: str) -> Path:
    """bags/<name>-<controller>-<mode>.mcap; the name keeps BAG_NAME_CHARACTERS only (no '/' and no
    leading '.'), so no scenario name moves the bag out of bags/."""
    name = "".join(c if c in BAG_NAME_CHARACTERS else "_" for c in scenario.name).lstrip(".") or "scenario"
    return Path("bags") / f"{name}-{scenario.controller}-{mode}.mcap"


class BagPathError(ValueError):
    """A bag path the recorder cannot or may not write; the message says why."""


def prepare_bag_path(path: str | Path, overwrite: bool = False) -> Path:
    """Check that the recorder can write ``path`` (its folder is created) and may (an existing file only
    with ``overwrite``, then removed). Raises BagPathError naming the path and the reason."""
    path = Path(path).expanduser()
    if path.is_dir():
        raise BagPathError(f"bag {str(path)!r}: is a directory; give the path of an .mcap file")
    if path.exists() or path.is_symlink():
        if not overwrite:
            raise BagPathError(f"bag {str(path)!r}: exists; pass --overwrite to replace it")
        if not path.is_file():
            raise BagPathError(f"bag {str(path)!r}: exists and is not a regular file; not replaced")
    existing = next(p for p in path.parents if p.exists())
    if not existing.is_dir():
        raise BagPathError(f"bag {str(path)!r}: {str(existing)!r} is not a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BagPathError(f"bag {str(path)!r}: cannot create its folder ({exc.strerror})") from None
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise BagPathError(f"bag {str(path)!r}: its folder {str(path.parent)!r} is not writable")
    if path.exists():
        path.unlink()
    return path


def run_in_process(scenario: Scenario, params: dict[str, dict], mode: str, executor: str = "events",
                   timeout_s: float | None = None) -> tuple[dict, dict]:
    """All nodes in this process, one executor, a private context, the process scheduled as the
    highest node asks (restored afterwards). Returns (plant stats, counts)."""
    priority = max(p.get("realtime_priority", 0) for p in params.values())
    with scheduled(SchedulingRequest(priority), "fivebar cell") as grant:
        stats, counts = _run_in_process(scenario, params, mode, executor, timeout_s)
    return {**stats, "scheduling": {"every node (one process)": scheduling_text(grant)}}, counts


def _run_in_process(scenario: Scenario, params: dict[str, dict], mode: str, executor: str,
                    timeout_s: float | None) -> tuple[dict, dict]:
    context = Context()
    with publication_mode(REALTIME_PUBLICATION_MODE if mode == "realtime" else None):
        rclpy.init(context=context, args=[])
    nodes = {}
    outside = [n for n in cell_nodes(scenario) if mode == "realtime" and n in OUT_OF_PROCESS_WATCHERS]
    # the control path's samples between its nodes without DDS
    intra_process.attach(context, intra_process.IntraProcessBus(intra_process.INTRA_PROCESS_TOPICS.difference(
        *(WATCHER_TOPICS.get(n, ()) for n in outside))))
    # from StopRequest on SIGINT/SIGTERM (any number) only end the stepping early
    with node_processes(scenario, params, outside) as watchers, StopRequest() as stop:
        try:
            watchers.start()
            for name, (module, cls, _) in cell_nodes(scenario).items():
                if name in outside:
                    continue
                overrides = [Parameter(k, value=v) for k, v in params[name].items()]
                nodes[name] = _import(module, cls)(context=context, parameter_overrides=overrides)
            ex = make_executor(executor, context)
            for n in nodes.values():
                ex.add_node(n)
            plant, recorder = nodes["plant"], nodes.get("recorder")
            limit = timeout_s if timeout_s is not None else run_timeout_s(scenario, "one process")
            t_end = time.monotonic() + limit
            poll_watchers = watchers.poller(WATCHER_POLL_PERIOD_S, *([] if recorder is None else [
                lambda: recorder_failure(recorder)]))

            def done() -> bool:
                poll_watchers()             # a dead watcher or writer process ends the run (NodeFailure)
                return plant.finished or stop.requested or time.monotonic() > t_end
            spin_until(ex, context, done, timeout_s=0.01)
            if not plant.finished and not stop.requested:
                raise TimeoutError(f"the cell did not finish the scenario within {limit:.0f} s "
                                   f"(plant at t = {plant.plant.time_s:.3f} s)")
            # let the answer to the last sample and the last messages reach the recorder (a recorder in
            # its own process: the drain time, then SIGINT finishes its bag)
            counts = recorder.message_counts if recorder is not None else {}
            t_drain = time.monotonic() + (DRAIN_AFTER_SIGNAL_S if stop.requested else DRAIN_S)["one process"]
            spin_until(ex, context, lambda: recorder is not None and
                       counts.get(layout.COMMAND, 0) >= counts.get(layout.JOINT_STATES, 0)
                       or time.monotonic() > t_drain, timeout_s=0.01)
            t_settle = time.monotonic() + SETTLE_S
            spin_until(ex, context, lambda: time.monotonic() > t_settle, timeout_s=0.01)
            stats = plant.statistics()
            if recorder is not None:
                recorder.close()
            watchers.stop(order=("recorder",))
            return {**stats, **({"interrupted_by": stop.describe()} if stop.requested else {})}, dict(counts)
        finally:
            watchers.stop()
            for n in nodes.values():
                n.destroy_node()
            rclpy.try_shutdown(context=context)
            intra_process.detach(context)


def recorder_failure(recorder) -> None:
    """NodeFailure when ``recorder`` can no longer write its bag (its writer process died, a full disk): a
    run goes on only while it is recorded, and a new recorder would refuse the bag."""
    failure = recorder.failure()
    if failure is not None:
        raise NodeFailure(f"node recorder: {failure}; the run stops (the recorder is not restarted)")


@contextlib.contextmanager
def node_processes(scenario: Scenario, params: dict[str, dict], names, restartable=(), warm_spares: bool = False):
    """A ProcessSupervisor (not started) of the nodes ``names``, each run as its console script with
    ``-r __node:=<name> --params-file F``, one parameter file F for all of them, removed on exit; no
    process for no names. ``warm_spares``: a spare process per restartable node (ProcessSupervisor)."""
    commands, params_file = {}, None
    if names:
        with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
            params_file = Path(f.name)
        write_parameter_file({n: params[n] for n in names}, params_file)
        nodes = cell_nodes(scenario)
        commands = {n: node_command(nodes[n][0], nodes[n][2], ["-r", f"__node:={n}", "--params-file", str(params_file)],
                                    finalises=n in FINALISING_NODES)
                    for n in names}
    try:
        yield ProcessSupervisor(commands, ros_environment(), restartable=restartable, warm_spares=warm_spares)
    finally:
        if params_file is not None:
            params_file.unlink(missing_ok=True)


def run_processes(scenario: Scenario, params: dict[str, dict], timeout_s: float | None = None) -> tuple[dict, dict]:
    """One process per node, supervised (:class:`.supervision.ProcessSupervisor`: a dead control node is
    restarted while the plant's watchdog holds the robot); this process watches the plant's diagnostics
    for the end. SIGINT/SIGTERM stop every node in order; the run is then summarised from the bag so far."""
    from diagnostic_msgs.msg import DiagnosticArray
    from fivebar_msgs_py import qos

    # real time: a restart activates a spare that has done its imports (a process importing at normal
    # priority beside the cell's SCHED_FIFO processes on both cores gets little CPU)
    with node_processes(scenario, params, list(cell_nodes(scenario)), restartable=RESTARTABLE,
                        warm_spares=params["plant"]["mode"] == "realtime") as procs:
        context = Context()
        # no /rosout writer (this monitor logs nothing there): seen once after a killed node, destroying it
        # at shutdown deadlocked inside Fast DDS 2.14 (the event thread checking the dead peer's lease waited
        # for the PDP mutex, held by a receive thread removing a writer proxy that waited for the event
        # thread), holding rclpy's logging lock so that no later context in the process could start
        rclpy.init(context=context, args=["--ros-args", "--disable-rosout-logs"])
        status: dict = {}
        with StopRequest() as stop:     # from here on SIGINT/SIGTERM (any number) end the run in order
            try:
                procs.start()
                node = rclpy.create_node("fivebar_cell_monitor", context=context)

                def on_diag(msg: DiagnosticArray) -> None:
                    for s in msg.status:
                        if s.name == layout.PLANT_STATUS:
                            status.update({kv.key: kv.value for kv in s.values})
                node.create_subscription(DiagnosticArray, layout.DIAGNOSTICS, on_diag, qos.STREAM)
                ex = make_executor("events", context)
                ex.add_node(node)
                limit = timeout_s if timeout_s is not None else run_timeout_s(scenario, "processes")
                t_end = time.monotonic() + limit

                def done() -> bool:
                    if stop.requested:
                        return True
                    procs.poll()
                    return status.get("finished") == "True" or time.monotonic() > t_end
                spin_until(ex, context, done, timeout_s=0.05)
                if status.get("finished") != "True" and not stop.requested:
                    raise TimeoutError(f"the cell did not finish the scenario within {limit:.0f} s")
                scheduling = {n: process_scheduling(pid) for n, pid in procs.pids().items()}
                t_drain = time.monotonic() + (DRAIN_AFTER_SIGNAL_S if stop.requested else DRAIN_S)["processes"]
                spin_until(ex, context, lambda: time.monotonic() > t_drain, timeout_s=0.05)
                node.destroy_node()
                run = {"supervision": procs.report(), **({"interrupted_by": stop.describe()} if stop.requested else {})}
                return {**{k: diagnostic_value(v) for k, v in status.items()}, "scheduling": scheduling, **run}, {}
            finally:
                procs.stop(order=("plant", "recorder"))
                rclpy.try_shutdown(context=context)


def realtime_parameters(scenario: Scenario, mode: str, rt_priority: int, pipeline_periods: int) -> dict[str, dict]:
    """The run's real-time parameters per node: SCHED_FIFO priorities (real-time mode only: a lock-step
    cell runs flat out and under SCHED_FIFO would take the cores from everything else), the plant's
    pipeline depth and the recorder it waits for before its first sample, the period and end of the
    desired motion that the trajectory generator publishes one period ahead."""
    rt_priority = SchedulingRequest(rt_priority).priority     # refused outside 0..MAX_PRIORITY
    out = {}
    for name in cell_nodes(scenario):
        offset = RT_PRIORITY_OFFSETS.get(name)
        on = mode == "realtime" and rt_priority > 0 and offset is not None
        out[name] = {"realtime_priority": max(rt_priority + offset, 1) if on else 0}
    out["plant"].update(pipeline_periods=pipeline_periods, recorder_node="recorder")
    out["trajectory_generator"].update(control_period_s=scenario.control_period_s, stop_time_s=scenario.duration_s)
    return out


def scheduling_text(grant) -> str:
    """'SCHED_FIFO 40' (+ ', CPUs 1' when pinned to part of the machine, + what was refused): what a
    process really got."""
    text = f"{grant.policy} {grant.priority}" + (", memory locked" if grant.memory_locked else "")
    if grant.cpus and len(grant.cpus) < (os.cpu_count() or 0):
        text += f", CPUs {','.join(map(str, grant.cpus))}"
    return text + (f" (requested {grant.requested.priority}; refused: {'; '.join(grant.refusals)})"
                   if grant.refusals else "")


def process_scheduling(pid: int) -> str:
    """The scheduling of a running node process, read from the OS."""
    try:
        return scheduling_text(granted_scheduling(pid))
    except OSError as exc:         # the process is gone
        return f"unknown ({exc.strerror})"


def run_cell(scenario: str | Path | Scenario, mode: str = "lockstep", *, processes: bool = False,
             bag: str | Path | None = None, overwrite: bool = False, controller: str | None = None,
             executor: str = "events", timeout_s: float | None = None,
             rt_priority: int = DEFAULT_RT_PRIORITY, pipeline_periods: int | None = None,
             split_cpus: bool = False) -> CellRun:
    """Run a scenario ('paper', a YAML path or a Scenario) on the node graph and summarise it from its
    bag. ``bag``: the MCAP file (default :func:`default_bag_path`; an existing file is replaced only
    with ``overwrite``); ``rt_priority``: SCHED_FIFO priority of the real-time cell's control path
    (0: normal scheduling); ``pipeline_periods``: the pipeline depth d (None: the scenario's);
    ``split_cpus``: real time with ``processes``, the nodes' CPU sets of :func:`cpu_split` (default: unpinned)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if controller:
        scenario = scenario.with_controller(controller)
    bag_path = prepare_bag_path(bag if bag else default_bag_path(scenario, mode), overwrite or not bag)
    params = node_parameters(scenario, mode, bag_path, processes, rt_priority, pipeline_periods, split_cpus)
    if processes:
        stats, counts = run_processes(scenario, params, timeout_s)
    else:
        stats, counts = run_in_process(scenario, params, mode, executor, timeout_s)
    from .bag.reader import BagError, read_run
    from .metrics import summarize
    events = {k: stats[k] for k in RUN_EVENTS if k in stats}
    try:
        record, info = read_run(bag_path)
    except BagError:
        if "interrupted_by" not in stats:
            raise
        # stopped before the first sample reached the bag: what ran is the start-up only
        return CellRun({"scenario": scenario.name, "mode": mode, "periods": 0, **events}, bag_path, stats, counts)
    summary = {"scenario": scenario.name, "mode": mode,
               **summarize(record, scenario.plant_params, scenario.planned_crossings(), scenario.controller),
               **estimation_keys(info, scenario.model_params), **scenario.summary_notes(),
               "loop": loop_summary(stats), **events}
    return CellRun(summary, bag_path, stats, counts or dict(info.counts))
