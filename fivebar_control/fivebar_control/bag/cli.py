"""The bag subcommands of `fivebar`: analyze, compare, replay, bag recover, bag info.

``add_commands(subparsers)`` adds them to the `fivebar` parser (``subparsers`` from
``parser.add_subparsers(dest="command")``); each sets ``func`` to a handler that returns an exit code
and prints errors as ``fivebar <cmd>: error: ...`` on stderr (exit 2), without traceback. Output cut
by a closed pipe (``fivebar bag info BAG | head``) ends the command quietly (exit 0). Damage found in
a bag (excluded chunks, trailing bytes, ...) is printed by every command that reads it.
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import sys

from fivebar_msgs_py.rules import GATE_TIMEOUT_S, REPLAY_RATE, argparse_type


def print_summary(summary: dict, as_json: bool) -> None:
    """A run summary as ``key  value`` lines (nested mappings as ``key.sub``), or as JSON."""
    if as_json:
        print(json.dumps(summary, indent=2))
        return

    from .summary import flat_items
    rows = list(flat_items(summary))
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {text}")


def _pipe_safe(cmd):
    """Stop quietly when stdout is a pipe closed by its reader (``| head``)."""
    @functools.wraps(cmd)
    def run(args) -> int:
        try:
            code = cmd(args)
            sys.stdout.flush()
            return code
        except BrokenPipeError:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())   # so that the interpreter's final flush is quiet too
            return 0
    return run


def _error(cmd: str, exc) -> int:
    print(f"fivebar {cmd}: error: {exc}", file=sys.stderr)
    return 2


def _errors():
    from .definitions import DefinitionError
    from .mcapio import McapFormatError
    from .reader import BagError
    return (BagError, McapFormatError, DefinitionError, OSError, ValueError)


@_pipe_safe
def cmd_analyze(args) -> int:
    try:
        from .analyze import analyze
        summary = analyze(args.bag, args.out, args.namespace)
    except _errors() as exc:
        return _error("analyze", exc)
    print_summary(summary, args.json)
    return 0


@_pipe_safe
def cmd_compare(args) -> int:
    try:
        from .analyze import compare
        summaries = compare(args.bags, args.out, args.namespace)
    except _errors() as exc:
        return _error("compare", exc)
    from .summary import flat_items
    rows = [dict(flat_items(s)) for s in summaries]
    keys = list(dict.fromkeys(k for r in rows for k in r))
    width = max(len(k) for k in keys)
    for k in keys:
        vals = "  ".join(f"{r.get(k):.6g}" if isinstance(r.get(k), float) else str(r.get(k)) for r in rows)
        print(f"{k:<{width}}  {vals}")
    print(f"wrote {args.out}/compare.md, compare.json, torques.png")
    return 0


@_pipe_safe
def cmd_replay(args) -> int:
    import os
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        from .replay import plan_topics
        plan_topics(args.bag, args.topics)     # refuse before any ROS start-up
    except _errors() as exc:
        return _error("replay", exc)
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from .replay import replay
    rclpy.init()
    try:
        result = replay(args.bag, topics=args.topics, rate=1.0 if args.rate is None else args.rate,
                        lockstep=args.lockstep,
                        gate_topic=args.gate_topic, gate_timeout_s=args.gate_timeout_s,
                        wait_subscribers_s=args.wait_subscribers_s)
    except _errors() as exc:
        return _error("replay", exc)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        rclpy.try_shutdown()
    for problem in result["damage"]:
        print(f"fivebar replay: {args.bag}: damaged, not replayed: {problem}", file=sys.stderr)
    total = sum(result["published"].values())
    print(f"replayed {total} messages" + (f" in {result['instants']} instants" if args.lockstep else "")
          + ": " + ", ".join(f"{t} {n}" for t, n in sorted(result["published"].items())))
    return 0


@_pipe_safe
def cmd_recover(args) -> int:
    try:
        from .recover import recover
        rep = recover(args.input, args.output, overwrite=args.force)
    except _errors() as exc:
        return _error("bag recover", exc)
    state = "complete" if rep["source_complete"] else "truncated"
    print(f"recovered {rep['messages']} messages from a {state} bag into {rep['output']}"
          + (f" ({rep['partial_chunk_messages']} from a cut chunk; {rep['unread_s']:.3f} s of it unreadable)"
             if rep["partial_chunk_messages"] or rep["unread_s"] else ""))
    for problem in rep["damage"]:
        print(f"dropped: {problem}")
    return 0


@_pipe_safe
def cmd_info(args) -> int:
    try:
        from .reader import read_bag
        from .writer import WRITER_METADATA
        bag = read_bag(args.bag, keep_messages=False)
    except _errors() as exc:
        return _error("bag info", exc)
    r = bag.report
    state = ("complete" if r.complete else "TRUNCATED") + (", DAMAGED" if r.damaged else "")
    print(f"{bag.path}: profile {bag.profile!r}, {state}, {r.messages} messages, {r.chunks} chunks")
    if r.first_log_time is not None:
        print(f"duration {(r.last_log_time - r.first_log_time) * 1e-9:.3f} s")
    if not r.complete:
        print(f"unread: {r.unread_bytes} bytes, {r.unread_s:.3f} s announced by a cut chunk "
              f"({r.partial_chunk_messages} messages recovered from it)")
    print(f"log times: {bag.metadata.get(WRITER_METADATA, {}).get('log_time', 'wall')} clock")
    for t, d in sorted(bag.topics.items()):
        print(f"  {t:<24} {d.type:<36} {d.count}" + (f" ({d.rejected} rejected)" if d.rejected else ""))
    for name, meta in bag.metadata.items():
        print(f"  metadata {name}: {', '.join(sorted(meta))}")
    for problem in r.problems():
        print(f"  damaged: {problem}")
    return 0


def add_commands(subparsers) -> None:
    """Add analyze, compare, replay and bag {recover, info} to the `fivebar` subparsers."""
    p = subparsers.add_parser("analyze", help="figures, summary.json and report.md from a cell bag")
    p.add_argument("bag", help="the .mcap file")
    p.add_argument("--out", help="output directory (default: <bag>_analysis next to the bag)")
    p.add_argument("--namespace", help="the cell's namespace when the bag holds several cells")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_analyze)

    p = subparsers.add_parser("compare", help="torques on one figure and the metrics side by side")
    p.add_argument("bags", nargs="+", metavar="BAG", help="two or more .mcap files")
    p.add_argument("--out", default="compare", help="output directory (default: ./compare)")
    p.add_argument("--namespace", help="the cells' namespace")
    p.set_defaults(func=cmd_compare)

    p = subparsers.add_parser("replay", help="republish a cell bag's messages (raw CDR)")
    p.add_argument("bag", help="the .mcap file")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--rate", type=argparse_type(REPLAY_RATE), help="time scale (2: twice as fast; default 1)")
    g.add_argument("--lockstep", action="store_true",
                   help="instant by instant on /clock, as fast as possible (or gated, --gate-topic)")
    p.add_argument("--topics", nargs="+", help="only these topics (relative or full names)")
    p.add_argument("--gate-topic", help="lock-step: wait for a Float64MultiArray on this topic answering each stamp")
    p.add_argument("--gate-timeout-s", type=argparse_type(GATE_TIMEOUT_S), default=5.0, help="lock-step gate timeout per instant [s]")
    p.add_argument("--wait-subscribers-s", type=float, default=1.0,
                   help="wait up to this long for subscribers before the first message [s]")
    p.set_defaults(func=cmd_replay)

    p = subparsers.add_parser("bag", help="bag utilities (recover, info)")
    sub = p.add_subparsers(dest="bag_command", required=True)
    r = sub.add_parser("recover", help="copy every complete message of a (truncated) bag into a new indexed file")
    r.add_argument("input")
    r.add_argument("output")
    r.add_argument("--force", action="store_true", help="overwrite the output file")
    r.set_defaults(func=cmd_recover)
    i = sub.add_parser("info", help="topics, counts, completeness and metadata of a bag")
    i.add_argument("bag")
    i.set_defaults(func=cmd_info)


def build_parser() -> argparse.ArgumentParser:
    """A parser with only the bag commands (tests; the project's parser is fivebar_control.cli)."""
    parser = argparse.ArgumentParser(prog="fivebar")
    add_commands(parser.add_subparsers(dest="command", required=True))
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)
