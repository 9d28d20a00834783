"""Running a study: one headless run per row, on Dask distributed, into a resumable Parquet table.

The table lives in a directory: ``results.parquet`` (merged) and ``parts/*.parquet`` written while the
study runs (every few seconds and on ^C), so an interrupted study loses nothing and a re-run submits
only the runs that have no row yet. ``study.json`` holds the study with its base scenario; a table
whose study changed (other than ``runs``) is refused. Each row: ``run``, ``inputs`` (JSON of the run's
varying inputs, enough with the study to rebuild its scenario), one ``input.<key>`` column per scalar
input, every summary key, ``rest_waypoints_in_vc_band``, ``failure`` (primary cause, '' on success),
``failure_causes``, ``error`` (message), ``wall_time_s``.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Callable, Iterable

import pyarrow as pa
import pyarrow.parquet as pq

from ..metrics import FINAL_ERROR_LIMIT_M
from ..scenario import ScenarioError
from .spec import InputsError, Study, StudyError, study_from_mapping

#: Failure causes, in the order that decides a run's primary cause.
CAUSES = ("refused", "non-finite", "saturation", "missed crossing", "extra crossing", "unconverged", "error")
STUDY_FILE = "study.json"
TABLE_FILE = "results.parquet"
PARTS_DIR = "parts"
#: Seconds between part files while a study runs.
FLUSH_INTERVAL_S = 5.0


def summary_causes(summary: dict) -> list[str]:
    """Why a run summary is not a success (metrics.summarize's success rule, cause by cause)."""
    causes = []
    if not summary["all_finite"]:
        causes.append("non-finite")
    if summary["saturated_periods"] > 0:
        causes.append("saturation")
    if summary["crossings_done"] < summary["crossings_planned"]:
        causes.append("missed crossing")
    elif summary["crossings_done"] > summary["crossings_planned"]:
        causes.append("extra crossing")
    if not summary["final_tracking_error_m"] < FINAL_ERROR_LIMIT_M:
        causes.append("unconverged")
    return causes


def refused(message: str) -> dict:
    return {"success": False, "failure": "refused", "failure_causes": "refused", "error": message}


def simulate_inputs(study: Study, inputs: dict) -> dict:
    """Build and run one scenario from its inputs; the row's outcome part (never raises)."""
    from ..headless import simulate
    from ..supervisor import NoFiniteCommandError
    from fivebar_sim.command import CommandError

    try:
        scenario = study.build(inputs)
    except (ScenarioError, ValueError) as exc:
        return refused(str(exc))
    try:
        _, summary = simulate(scenario)
    except (NoFiniteCommandError, CommandError, FloatingPointError) as exc:
        return {"success": False, "failure": "non-finite", "failure_causes": "non-finite", "error": str(exc)}
    except Exception as exc:  # noqa: BLE001 - a study records every way a run can end
        return {"success": False, "failure": "error", "failure_causes": "error",
                "error": f"{type(exc).__name__}: {exc}"}
    causes = [] if summary["success"] else (summary_causes(summary) or ["error"])
    return {**summary, "rest_waypoints_in_vc_band": len(scenario.rest_waypoints_in_vc_band),
            "failure": causes[0] if causes else "", "failure_causes": ",".join(causes), "error": ""}


def input_columns(inputs: dict) -> dict:
    """One ``input.<key>`` column per input; non-scalar values (waypoints, lists) as JSON text."""
    out = {}
    for key, value in inputs.items():
        scalar = value is None or isinstance(value, (bool, int, float, str))
        out[f"input.{key}"] = value if scalar else json.dumps(value)
    return out


def run_one(study: Study, run: int) -> dict:
    """Row of run ``run``: its inputs (drawn from the study's seed and the index) and its outcome."""
    t0 = time.perf_counter()
    try:
        inputs = study.inputs(run)
    except InputsError as exc:
        inputs, outcome = exc.inputs, refused(str(exc))
    else:
        outcome = simulate_inputs(study, inputs)
    return {"run": run, "inputs": json.dumps(inputs), **input_columns(inputs), **outcome,
            "wall_time_s": time.perf_counter() - t0}


# ---- the table ----------------------------------------------------------------------------------
def _write_atomic(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def rows_table(rows: list[dict], study: Study) -> pa.Table:
    """Rows as a table with every column any row has (a refused run has no summary keys)."""
    names = list(dict.fromkeys(k for row in rows for k in row))
    table = pa.Table.from_pylist([{k: row.get(k) for k in names} for row in rows])
    return table.replace_schema_metadata({b"fivebar_study": json.dumps(study.source).encode()})


def read_table(out_dir: Path) -> pa.Table | None:
    """All rows of a study directory (merged table and parts), one per run, sorted by run."""
    files = ([out_dir / TABLE_FILE] if (out_dir / TABLE_FILE).exists() else []) + \
        sorted((out_dir / PARTS_DIR).glob("*.parquet"))
    if not files:
        return None
    tables = [pq.read_table(f) for f in files]
    table = pa.concat_tables(tables, promote_options="permissive")
    runs = table.column("run").to_pylist()
    first: dict[int, int] = {}
    for i, r in enumerate(runs):
        first.setdefault(r, i)
    keep = sorted(first.values(), key=lambda i: runs[i])
    return table.take(keep).replace_schema_metadata(tables[0].schema.metadata)


def merge_parts(out_dir: Path) -> pa.Table | None:
    """Fold the part files into results.parquet (duplicates dropped), then remove them."""
    table = read_table(out_dir)
    parts = sorted((out_dir / PARTS_DIR).glob("*.parquet"))
    if table is not None and parts:
        _write_atomic(table, out_dir / TABLE_FILE)
        for p in parts:
            p.unlink()
    return table


def study_of_table(path: Path) -> Study:
    """The study stored with a table (a results.parquet file or its directory)."""
    path = Path(path)
    file = path / TABLE_FILE if path.is_dir() else path
    if path.is_dir() and not file.exists():
        data = json.loads((path / STUDY_FILE).read_text())
    else:
        meta = pq.read_schema(file).metadata or {}
        if b"fivebar_study" not in meta:
            raise StudyError(f"{file}: not a fivebar sweep table (no study in its metadata)")
        data = json.loads(meta[b"fivebar_study"])
    return study_from_mapping(data, name=data.get("name", "study"))


def prepare_dir(study: Study, out_dir: Path) -> None:
    """Create the table directory, or check that the one there belongs to this study."""
    (out_dir / PARTS_DIR).mkdir(parents=True, exist_ok=True)
    stored = out_dir / STUDY_FILE
    if stored.exists():
        old = study_from_mapping(json.loads(stored.read_text()))
        if old.fingerprint != study.fingerprint:
            raise StudyError(f"{out_dir}: holds the table of another study (inputs changed); "
                             f"give another --out or remove the directory")
    stored.write_text(json.dumps(study.source, indent=1))


# ---- the sweep ----------------------------------------------------------------------------------
@dataclasses.dataclass
class SweepOutcome:
    table: pa.Table | None
    ran: int               # runs executed by this call
    skipped: int           # runs already in the table
    interrupted: bool
    wall_s: float

    @property
    def rate_runs_per_s(self) -> float:
        return self.ran / self.wall_s if self.wall_s > 0 else math.nan


def pending_runs(study: Study, out_dir: Path) -> list[int]:
    table = read_table(out_dir)
    done = set(table.column("run").to_pylist()) if table is not None else set()
    return [r for r in range(study.runs) if r not in done]


def check_first_run(study: Study) -> None:
    """Refuse a study whose first run's scenario is refused (an unknown key, a bad value) before any
    cluster starts, instead of filling a table with refused rows."""
    try:
        study.build(study.inputs(0))
    except (ScenarioError, ValueError) as exc:
        raise StudyError(f"run 0 of study {study.name!r} is refused: {exc}") from None


def start_client(scheduler: str | None, workers: int | None):
    """A Dask client: on ``scheduler`` if given, else on a LocalCluster of one single-threaded worker
    process per core. Returns (client, cluster or None).

    The local workers start with SIGINT ignored (a child keeps an ignored signal, and Python then
    installs no KeyboardInterrupt handler): a ^C reaches the driver alone, which stops them cleanly."""
    import logging
    import signal
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    finally:
        signal.signal(signal.SIGINT, previous)
    return Client(cluster), cluster


class _PartWriter:
    """Rows buffered and written as a new part file every FLUSH_INTERVAL_S (atomically)."""

    def __init__(self, study: Study, out_dir: Path):
        self.study, self.out_dir, self.rows = study, out_dir, []
        self.last = time.monotonic()

    def add(self, row: dict) -> None:
        self.rows.append(row)
        if time.monotonic() - self.last > FLUSH_INTERVAL_S:
            self.flush()

    def flush(self) -> None:
        if self.rows:
            name = f"part-{time.time_ns()}-{os.getpid()}.parquet"
            _write_atomic(rows_table(self.rows, self.study), self.out_dir / PARTS_DIR / name)
            self.rows = []
        self.last = time.monotonic()


def run_sweep(study: Study, out_dir: str | Path, *, client=None, scheduler: str | None = None,
              workers: int | None = None, progress: bool = True, timeout_s: float | None = None,
              on_row: Callable[[dict, int], None] | None = None) -> SweepOutcome:
    """Run the study's missing rows; resumable (rows are flushed to part files as they come).

    ``client``: an existing dask.distributed Client (else one is started and shut down here).
    ``timeout_s``: bound on the whole call (TimeoutError past it; the finished rows are saved).
    ``on_row(row, n_done)`` is called after each row; raising KeyboardInterrupt there (or ^C at any
    point) stops the sweep cleanly: pending runs are cancelled, every finished row is saved."""
    from dask.distributed import as_completed
    from tqdm import tqdm

    out_dir = Path(out_dir)
    prepare_dir(study, out_dir)
    todo = pending_runs(study, out_dir)
    skipped = study.runs - len(todo)
    t0 = time.perf_counter()
    interrupted, ran, failed = False, 0, 0
    writer, own, cluster, futures, bar = _PartWriter(study, out_dir), client is None, None, [], None
    try:
        if todo:
            check_first_run(study)
            bar = tqdm(total=study.runs, initial=skipped, unit="run", desc=study.name, disable=not progress,
                       smoothing=0.05)
            if own:
                client, cluster = start_client(scheduler, workers)
            futures = client.map(run_one, [study] * len(todo), todo, pure=False)
            for future in as_completed(futures, timeout=timeout_s):
                row = future.result()
                writer.add(row)
                ran += 1
                failed += not row["success"]
                bar.set_postfix(failed=failed, refresh=False)
                bar.update(1)
                if on_row is not None:
                    on_row(row, ran)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
        writer.flush()
        if futures:
            client.cancel(futures)
        if own and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    table = merge_parts(out_dir)
    return SweepOutcome(table, ran, skipped, interrupted, time.perf_counter() - t0)


def find_row(table: pa.Table, run: int) -> dict:
    runs = table.column("run").to_pylist()
    if run not in runs:
        raise StudyError(f"--rerun {run}: no such run in the table (runs {min(runs)}..{max(runs)})")
    return table.slice(runs.index(run), 1).to_pylist()[0]


def rerun(study: Study, row: dict) -> dict:
    """Run a row again from its stored inputs: the same outcome, summary keys and all. A row whose
    inputs could not all be drawn is drawn again from the study's seed and its index."""
    inputs = json.loads(row["inputs"])
    if not study.complete(inputs):
        try:
            inputs = study.inputs(row["run"])
        except InputsError as exc:
            return {"run": row["run"], **refused(str(exc))}
    return {"run": row["run"], **simulate_inputs(study, inputs)}


def table_summary_lines(outcome: SweepOutcome, study: Study) -> Iterable[str]:
    table = outcome.table
    n = 0 if table is None else table.num_rows
    ok = 0 if table is None else sum(table.column("success").to_pylist())
    yield (f"{study.name}: {n}/{study.runs} runs in the table ({outcome.ran} run now, {outcome.skipped} "
           f"already there), {ok} succeeded")
    if outcome.ran:
        yield f"this call: {outcome.wall_s:.1f} s, {outcome.rate_runs_per_s:.2f} runs/s"
    if outcome.interrupted:
        yield "interrupted: every finished run is saved; run the same command again to resume"
