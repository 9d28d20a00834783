"""The machine's own floor for a 1 kHz loop (issue 8): what any chain could reach on this machine.

    .venv/bin/python bench/machine_floor.py [--seconds 3] [--rt-priority 40] [--language python c]

A loop with no ROS and no work wakes where the real-time plant does (once a period, on the grid:
``fivebar_sim.loop.StepScheduler.next_tick_ns``) on absolute deadlines, at the given SCHED_FIFO priority
with its memory locked. With pipeline depth d, period k counts as met when the loop woke between its
tick and its deadline (tick k + d): a chain that answered at once would have met it, so the fraction is
an upper bound for every chain on this machine. A period in which the machine did not run the loop at
all (the hypervisor took the CPU, an interrupt storm, a higher priority) is lost to every chain. The same loop in C (compiled with the machine's ``cc`` when there is one) separates the
interpreter from the machine. Also printed: the longest gap between two wake-ups and the steal time
the kernel counted during the run (/proc/stat: time the hypervisor ran something else).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fivebar_msgs_py.realtime import SchedulingRequest, apply_scheduling
PERIOD_S = 1e-3
WAKES_PER_PERIOD = 1      # as the real-time plant's spin loop
ANSWER_PERIODS = 0.0      # the chain's answer time the floor leaves before each deadline [periods]: none
C_SOURCE = Path(__file__).with_name("machine_floor.c")


def steal_s() -> float:
    """Steal time of all CPUs so far [s] (/proc/stat, USER_HZ ticks); 0 where the kernel has none."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def met_fraction(wakes_s: list[float], seconds: float, d: int = 1) -> tuple[float, float]:
    """(fraction of whole periods k with a wake-up in [k, k + d - ANSWER_PERIODS) periods, longest gap
    [s]) of wake-up times [s] since the loop's origin."""
    periods = int(seconds / PERIOD_S)
    met = set()
    for w in wakes_s:
        t = w / PERIOD_S
        met.update(range(math.floor(t - (d - ANSWER_PERIODS)) + 1, math.floor(t) + 1))
    counted = range(1, periods - d)
    gaps = [b - a for a, b in zip(wakes_s, wakes_s[1:])]
    return sum(k in met for k in counted) / len(counted), max(gaps, default=float("nan"))


def python_loop(seconds: float, rt_priority: int, d: int = 1) -> dict:
    """The loop in this interpreter (call it in a child process: it changes the scheduling)."""
    apply_scheduling(SchedulingRequest(rt_priority, lock_memory=rt_priority > 0), "machine floor")
    poll = PERIOD_S / WAKES_PER_PERIOD
    wakes = []
    t0 = time.monotonic()
    for i in range(1, int(seconds / poll)):
        delay = t0 + i * poll - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        wakes.append(time.monotonic() - t0)
    fraction, gap = met_fraction(wakes, seconds, d)
    return {"deadline_met_fraction": fraction, "max_gap_s": gap}


def c_loop(seconds: float, rt_priority: int, workdir: Path, d: int = 1) -> dict | None:
    """The same loop in C, or None without a C compiler."""
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        return None
    exe = workdir / "machine_floor"
    if not exe.exists():
        subprocess.run([compiler, "-O2", "-o", str(exe), str(C_SOURCE)], check=True)
    out = subprocess.run([str(exe), str(seconds), str(rt_priority), str(WAKES_PER_PERIOD)],
                         check=True, capture_output=True, text=True).stdout
    wakes = [int(line) / 1e9 for line in out.split()]
    fraction, gap = met_fraction(wakes, seconds, d)
    return {"deadline_met_fraction": fraction, "max_gap_s": gap}


def run_floor(seconds: float, rt_priority: int, language: str, workdir: Path, d: int = 1) -> dict | None:
    """One run of the floor loop in a child process; adds the steal time seen during it."""
    before = steal_s()
    if language == "c":
        result = c_loop(seconds, rt_priority, workdir, d)
    else:
        out = subprocess.run([sys.executable, __file__, "--child", "--seconds", str(seconds),
                              "--rt-priority", str(rt_priority), "--pipeline-periods", str(d)],
                             check=True, capture_output=True, text=True)
        result = json.loads(out.stdout)
    if result is not None:
        result["steal_s"] = steal_s() - before
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--rt-priority", type=int, default=40, help="SCHED_FIFO priority (0: normal)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--pipeline-periods", type=int, default=1, help="pipeline depth d of the deadlines")
    ap.add_argument("--language", nargs="+", default=["python", "c"], choices=["python", "c"])
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(python_loop(args.seconds, args.rt_priority, args.pipeline_periods)))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        for language in args.language:
            for _ in range(args.repeats):
                r = run_floor(args.seconds, args.rt_priority, language, Path(tmp), args.pipeline_periods)
                if r is None:
                    print(f"{language}: no C compiler here")
                    break
                print(f"{language:<6} SCHED_FIFO {args.rt_priority}, d = {args.pipeline_periods}: met {r['deadline_met_fraction']:.4f}, "
                      f"longest gap {r['max_gap_s'] * 1e3:.2f} ms, steal {r['steal_s'] * 1e3:.0f} ms", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
