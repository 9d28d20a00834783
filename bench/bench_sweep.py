"""Sweep throughput (issue 10: >= 1.8x from 1 to 2 workers): runs/s of `fivebar sweep` on a LocalCluster
of 1 and of 2 single-threaded worker processes, cluster start-up excluded (each cluster is warmed up on
a few runs of another table first).

    .venv/bin/python bench/bench_sweep.py [--study PATH] [--runs N] [--workers 1 2]

The default study is the shipped robustness study (random paths, model error, noise, delay, eps),
cut to --runs runs. Figures are printed, never asserted.
"""
from __future__ import annotations

import argparse
import logging
import tempfile
import time
from importlib import resources
from pathlib import Path

from fivebar_control.study.runner import run_sweep
from fivebar_control.study.spec import load_study, study_from_mapping

WARM_UP_RUNS = 4


def measure(study, workers: int, root: Path) -> tuple[float, float]:
    """(runs/s on ``workers`` processes, cluster start-up [s])."""
    from dask.distributed import Client, LocalCluster

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    client = Client(cluster)
    try:
        startup = time.perf_counter() - t0
        warm = study_from_mapping({**study.source, "runs": WARM_UP_RUNS * workers, "seed": study.seed + 1})
        run_sweep(warm, root / f"warm-{workers}", client=client, progress=False, timeout_s=300)
        out = run_sweep(study, root / f"w{workers}", client=client, progress=False, timeout_s=600)
        return out.rate_runs_per_s, startup
    finally:
        client.close()
        cluster.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default=str(resources.files("fivebar_control") / "studies" / "robustness.yaml"))
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    study = load_study(args.study).with_runs(args.runs)
    rates = {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in args.workers:
            rate, startup = measure(study, w, Path(tmp))
            rates[w] = rate
            print(f"sweep {study.name}, {args.runs} runs, {w} worker(s): {rate:.2f} runs/s "
                  f"({w / rate:.3f} s of a worker per run), cluster start-up {startup:.2f} s")
    if 1 in rates:
        for w, rate in rates.items():
            if w != 1:
                print(f"speed-up 1 -> {w} workers: {rate / rates[1]:.2f}x (goal >= 1.8x for 2 workers)")


if __name__ == "__main__":
    main()
