"""Benchmark of the ROS 2 cell, with the transport's limit measured in the same run.

Prints: lock-step steps/s of the whole graph (one process, one process per node) as a multiple of real
time; real-time mode at 1 kHz: deadline-met fraction, period p50/p99/max, state->command latency
p50/p99; and the same figures for a raw rclpy chain with the cell's hops and message types but trivial
callbacks (bench/raw_chain.py). Run: .venv/bin/python bench/bench_cell.py [--seconds S]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "67")
sys.path.insert(0, str(Path(__file__).parent))

import raw_chain  # noqa: E402
import yaml  # noqa: E402

from fivebar_control.cell import run_cell  # noqa: E402


def scenario_file(directory: Path, seconds: float) -> Path:
    """The paper's A-B shuttle repeated to last about ``seconds`` of plant time."""
    n = max(2, int(seconds / 0.4))
    waypoints = [[0.0, 0.15] if i % 2 == 0 else [0.0, 0.035] for i in range(n + 1)]
    path = directory / "bench.yaml"
    path.write_text(yaml.safe_dump({"name": "bench", "waypoints": waypoints, "segment_duration_s": 0.4,
                                    "controller": "multi", "hold_s": 0.1}))
    return path


def fmt_us(seconds: float) -> str:
    return f"{seconds * 1e6:7.0f} us"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=4.0, help="plant time per run [s]")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        spec = str(scenario_file(Path(tmp), args.seconds))
        for processes in (False, True):
            where = "one process per node" if processes else "one process"
            run = run_cell(spec, "lockstep", processes=processes, bag=Path(tmp) / f"lock{processes}.mcap")
            stats = run.plant_statistics
            steps = float(stats["steps"])
            wall = stats["stepping_wall_s"]
            raw = raw_chain.run_chain("lockstep", 3.0, processes)
            rows.append((f"lock-step, {where}", f"{steps / wall:8.0f} steps/s = {steps / wall / 1000:5.2f}x real time; "
                         f"step {fmt_us(wall / steps)} vs raw chain {fmt_us(1 / raw['steps_per_s'])} "
                         f"({raw['steps_per_s']:.0f} steps/s): ratio {raw['steps_per_s'] * wall / steps:4.2f}; "
                         f"crossings {run.summary['crossings_done']}/{run.summary['crossings_planned']}"))
        for processes in (False, True):
            where = "one process per node" if processes else "one process"
            run = run_cell(spec, "realtime", processes=processes, bag=Path(tmp) / f"rt{processes}.mcap")
            s = run.plant_statistics
            raw = raw_chain.run_chain("realtime", args.seconds, processes)
            rows.append((f"real time 1 kHz, {where}",
                         f"deadlines met {s['deadline_met_fraction'] * 100:6.2f} % (raw {raw['deadline_met_fraction'] * 100:6.2f} %); "
                         f"period p50/p99/max {fmt_us(s['period_p50_s'])}/{fmt_us(s['period_p99_s'])}/{fmt_us(s['period_max_s'])}; "
                         f"latency p50/p99 {fmt_us(s['latency_p50_s'])}/{fmt_us(s['latency_p99_s'])} "
                         f"(raw {fmt_us(raw['latency_p50_s'])}/{fmt_us(raw['latency_p99_s'])}); "
                         f"crossings {run.summary['crossings_done']}/{run.summary['crossings_planned']}"))
    width = max(len(r[0]) for r in rows)
    for name, text in rows:
        print(f"{name:<{width}}  {text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
