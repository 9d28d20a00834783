"""`fivebar`: the project's one command line.

    fivebar sim  --scenario paper|FILE.yaml [--controller multi|ctc] [--json]
    fivebar cell --scenario paper|FILE.yaml --mode lockstep|realtime [--processes] [--bag PATH [--overwrite]] [--json]
    fivebar sweep STUDY.yaml [--out DIR] [--scheduler ADDRESS] [--report DIR] [--rerun RUN]
    fivebar analyze BAG [--out DIR] | compare BAG_A BAG_B ... | replay BAG [--rate R | --lockstep] | bag recover IN OUT
    fivebar view BAG [--out run.html] [--max-frames N] | foxglove [--host H] [--port P]
"""
from __future__ import annotations

import argparse
import sys

from fivebar_msgs_py.realtime import DEFAULT_RT_PRIORITY, MAX_PRIORITY
from fivebar_msgs_py.rules import argparse_type
from fivebar_sim.loop import PIPELINE_PERIODS

from .bag.cli import add_commands, print_summary
from .scenario import ScenarioError, load_scenario




def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="paper", help="'paper' (built in) or a scenario YAML file")
    parser.add_argument("--controller", choices=("multi", "ctc"),
                        help="override the scenario's controller (ctc: computed torque control alone)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def scenario_from_args(args):
    scenario = load_scenario(args.scenario)
    return scenario.with_controller(args.controller) if args.controller else scenario


def cmd_sim(args) -> int:
    from .headless import simulate
    _, summary = simulate(scenario_from_args(args))
    print_summary(summary, args.json)
    return 0


def cmd_cell(args) -> int:
    from fivebar_msgs_py.node_tools import StopRequest
    from .cell import ros_environment, run_cell
    import os
    os.environ.update(ros_environment())
    with StopRequest():     # a signal ends the run early (run_cell says so), never the summary of it
        run = run_cell(scenario_from_args(args), args.mode, processes=args.processes, bag=args.bag,
                       overwrite=args.overwrite, executor=args.executor, rt_priority=args.rt_priority, pipeline_periods=args.pipeline_periods,
                       split_cpus=args.cpu_split)
    print_summary(run.summary, args.json)
    if not args.json:
        print(f"bag: {run.bag_path}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fivebar", description="Five-bar robot cell crossing Type 2 singularities")
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("sim", help="run a scenario headless (no ROS) and print its summary")
    add_scenario_arguments(sim)
    sim.set_defaults(func=cmd_sim)
    cell = sub.add_parser("cell", help="run a scenario on the ROS 2 node graph, record it, summarise the bag")
    add_scenario_arguments(cell)
    cell.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                      help="lockstep: sim time, deterministic, as fast as the graph goes; realtime: 1 kHz wall clock")
    cell.add_argument("--processes", action="store_true", help="one process per node (default: one process)")
    cell.add_argument("--bag", help="MCAP file to record (default bags/<scenario>-<controller>-<mode>.mcap, "
                      "replaced by each run); an existing file is refused unless --overwrite")
    cell.add_argument("--overwrite", action="store_true", help="replace the --bag file if it exists")
    cell.add_argument("--executor", choices=("events", "single"), default="events",
                      help="executor of the one-process cell (EventsExecutor by default)")
    cell.add_argument("--rt-priority", type=int, default=DEFAULT_RT_PRIORITY, metavar="P",
                      help=f"realtime mode: SCHED_FIFO priority P of the control path (plant, estimator, "
                      f"trajectory generator, controllers, supervisor); the recorder P-10, the drawing "
                      f"normal; 0: normal scheduling (default {DEFAULT_RT_PRIORITY}, at most {MAX_PRIORITY})")
    cell.add_argument("--pipeline-periods", type=argparse_type(PIPELINE_PERIODS), metavar="D",
                      help="pipeline depth d: the command answering sample k is applied at tick k + d "
                      "(default: the scenario's pipeline_periods, 1)")
    cell.add_argument("--cpu-split", action="store_true",
                      help="realtime mode with --processes: pin the plant, CTC and supervisor to one half of "
                      "the CPUs and the other nodes to the other half (default: unpinned)")
    cell.set_defaults(func=cmd_cell)
    add_commands(sub)
    from .view.cli import add_command as add_view_command
    add_view_command(sub)
    from .study.cli import add_command as add_sweep_command
    add_sweep_command(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ScenarioError, ValueError, TimeoutError, RuntimeError, OSError) as exc:
        print(f"fivebar {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
