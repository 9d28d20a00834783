"""Start the whole five-bar cell: plant, trajectory generator, supervisor, both controllers, recorder.

    ros2 launch fivebar_control cell.launch.py [scenario:=paper|FILE.yaml] [mode:=lockstep|realtime]
        [bag:=FILE.mcap] [use_sim_time:=true|false] [namespace:=NS]

Every node gets the parameters that `fivebar cell` gives it (fivebar_control.cell.node_parameters):
its own typed parameters mapped from the scenario once (the plant its truth, start pose and stop time;
the controllers their gains kp, kd and the model; the supervisor epsilon and the model; the generator
its waypoints and durations), so no node reads the scenario file; the recorder writes ``bag``, by
default bags/<scenario>-<controller>-<mode>.mcap under the current directory.

mode=lockstep: the plant steps when the command for its last state arrives and publishes /clock;
use_sim_time (default: true in lock-step, false in realtime) then puts every other node on that
clock. The plant owns the clock, so it never takes use_sim_time itself.

A node that dies is respawned (the control nodes, as `fivebar cell --processes` restarts them), and its
DDS participant is announced gone to its peers at once, as the cell's supervisor does: every node records
its participant at its start, and on an unplanned exit the launch sends the dead participant's SPDP
dispose for it (fivebar_msgs_py.dds.dispose); otherwise its peers keep it for Fast DDS's 20 s lease.
"""
import atexit
import os
import shutil
from pathlib import Path

import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

#: (package, executable, node name) of every node of the cell.
NODES = (
    ("fivebar_sim", "plant", "plant"),
    ("fivebar_control", "trajectory_generator", "trajectory_generator"),
    ("fivebar_control", "supervisor", "supervisor"),
    ("fivebar_control", "ctc_controller", "ctc_controller"),
    ("fivebar_control", "vc_controller", "vc_controller"),
    ("fivebar_control", "recorder", "recorder"),
    ("fivebar_control", "mechanism_publisher", "mechanism_publisher"),
)
MODES = ("lockstep", "realtime")
#: The plant ends this long after the scenario's stop time [s] (the recorder has the last messages by
#: then); its exit shuts the launch down, and Ctrl-C or the end stop every node with SIGINT.
EXIT_AFTER_FINISH_S = 1.0
#: Nodes restarted when they die, as `fivebar cell --processes` does (fivebar_control.cell.RESTARTABLE):
#: the plant's watchdog zeroes the torque meanwhile; a new plant or recorder would restart the run.
RESPAWN_DELAY_S = 0.5
RESPAWN_MAX_RETRIES = 3


def _cell_nodes(context, *args, **kwargs):
    """The Node actions of the cell, with parameters computed from the scenario once the arguments are known,
    and the shutdown of the launch when the plant exits."""
    from fivebar_control.cell import RESTARTABLE, default_bag_path, node_parameters
    from fivebar_control.scenario import load_scenario
    from fivebar_msgs_py.dds.dispose import RECORDS_VARIABLE, announce_gone, records_directory

    mode = LaunchConfiguration("mode").perform(context)
    scenario = load_scenario(LaunchConfiguration("scenario").perform(context))
    bag = LaunchConfiguration("bag").perform(context)
    bag_path = (Path(bag).expanduser() if bag else default_bag_path(scenario, mode)).absolute()
    bag_path.parent.mkdir(parents=True, exist_ok=True)
    use_sim_time = yaml.safe_load(LaunchConfiguration("use_sim_time").perform(context))
    if not isinstance(use_sim_time, bool):
        raise ValueError(f"use_sim_time must be true or false, got {use_sim_time!r}")
    namespace = LaunchConfiguration("namespace").perform(context)

    params = node_parameters(scenario, mode, bag_path, processes=True)
    records = records_directory()       # where each node records its DDS participant
    atexit.register(shutil.rmtree, records, True)
    domain_id = int(os.environ.get("ROS_DOMAIN_ID") or 0)

    def dispose_if_died(event, context):
        """A node process ended other than by a clean exit: its participant announced gone to its peers."""
        if event.returncode == 0:
            return None
        prefix = announce_gone(records, event.pid, domain_id)
        if prefix is None:
            return None
        return LogInfo(msg=f"{event.process_name} gone (code {event.returncode}): its DDS participant "
                           f"{prefix.hex()} announced gone to its peers")
    nodes = []
    for package, executable, name in NODES:
        values = dict(params[name])
        if name != "plant":
            values["use_sim_time"] = use_sim_time
        else:
            values["exit_after_finish_s"] = EXIT_AFTER_FINISH_S
        respawn = {"respawn": True, "respawn_delay": RESPAWN_DELAY_S, "respawn_max_retries": RESPAWN_MAX_RETRIES} \
            if name in RESTARTABLE else {}
        nodes.append(Node(package=package, executable=executable, name=name, namespace=namespace,
                          parameters=[values], output="screen", emulate_tty=True,
                          additional_env={RECORDS_VARIABLE: str(records)}, **respawn))
    plant = nodes[[n for _, _, n in NODES].index("plant")]
    return nodes + [RegisterEventHandler(OnProcessExit(on_exit=dispose_if_died)),
                    RegisterEventHandler(OnProcessExit(
                        target_action=plant,
                        on_exit=[EmitEvent(event=Shutdown(reason="the plant finished the scenario"))]))]


def generate_launch_description() -> LaunchDescription:
    mode = LaunchConfiguration("mode")
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="paper",
                              description="'paper' (built in) or a scenario YAML file"),
        DeclareLaunchArgument("mode", default_value="lockstep", choices=list(MODES),
                              description="lockstep: the plant steps on each command and publishes /clock; "
                                          "realtime: the plant steps on a wall-clock timer"),
        DeclareLaunchArgument("bag", default_value="",
                              description="MCAP file the recorder writes "
                                          "('' = bags/<scenario>-<controller>-<mode>.mcap)"),
        DeclareLaunchArgument("use_sim_time", default_value=PythonExpression(["'", mode, "' == 'lockstep'"]),
                              description="every node but the plant follows /clock "
                                          "(default: true in lockstep mode, false in realtime)"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the cell's (relative) topics"),
        OpaqueFunction(function=_cell_nodes),
    ])
