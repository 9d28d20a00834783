"""`fivebar`: the project's one command line.

    fivebar sim --scenario paper|FILE.yaml [--controller multi|ctc] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys

from .scenario import ScenarioError, load_scenario


def print_summary(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, indent=2))
        return
    width = max(len(k) for k in summary)
    for key, value in summary.items():
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {text}")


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fivebar", description="Five-bar robot cell crossing Type 2 singularities")
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("sim", help="run a scenario headless (no ROS) and print its summary")
    add_scenario_arguments(sim)
    sim.set_defaults(func=cmd_sim)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ScenarioError, ValueError) as exc:
        print(f"fivebar {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
