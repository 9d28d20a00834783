"""`fivebar sweep STUDY.yaml [--out DIR] [--scheduler ADDRESS] [--workers N] [--report DIR] [--rerun RUN]`.

STUDY may also be an existing table (its directory or results.parquet): then nothing runs, and
``--report`` or ``--rerun`` work from the table's own copy of the study.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

#: Default parent of a study's table directory (sweeps/<study name>/).
DEFAULT_ROOT = Path("sweeps")


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def add_command(sub) -> None:
    p = sub.add_parser("sweep", help="run a robustness study (many headless runs on Dask) into a Parquet table")
    p.add_argument("study", help="study YAML, or an existing study table (directory or results.parquet)")
    p.add_argument("--runs", type=positive_int, metavar="N",
                   help="run the study's first N runs only (the same rows as in the full study, which resumes them)")
    p.add_argument("--out", help="table directory (default sweeps/<study name>/); a re-run resumes it")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (default: a LocalCluster here)")
    p.add_argument("--workers", type=positive_int, help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--report", metavar="DIR", help="write report.md and its figures into DIR")
    p.add_argument("--map", action="append", default=[], metavar="X,Y",
                   help="success map over two inputs (repeatable; default: the study's report.maps)")
    p.add_argument("--rerun", type=int, metavar="RUN", help="run row RUN again from its inputs, print its summary")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="--rerun: print the summary as JSON")
    p.set_defaults(func=cmd_sweep)


def _is_table(path: Path) -> bool:
    return path.suffix == ".parquet" or (path.is_dir() and (path / "study.json").exists())


def cmd_sweep(args) -> int:
    try:
        return sweep(args)
    except KeyboardInterrupt:      # ^C before or after the runs (during them, run_sweep stops cleanly)
        print("fivebar sweep: interrupted", file=sys.stderr)
        return 130


def sweep(args) -> int:
    from ..cli import print_summary
    from .runner import find_row, read_table, rerun, run_sweep, study_of_table, table_summary_lines
    from .spec import StudyError, load_study

    source = Path(args.study)
    maps = []
    for text in args.map:
        pair = [k.strip() for k in text.split(",")]
        if len(pair) != 2 or not all(pair):
            raise StudyError(f"--map {text!r}: expected two input keys X,Y")
        maps.append((pair[0], pair[1]))
    if _is_table(source):
        study = study_of_table(source)
        out_dir = source.parent if source.suffix == ".parquet" else source
    else:
        study = load_study(source)
        if args.runs is not None:
            study = study.with_runs(args.runs)
        out_dir = Path(args.out) if args.out else DEFAULT_ROOT / study.name
    for key in {k for pair in maps for k in pair}:
        if key not in study.input_keys:
            raise StudyError(f"--map: {key!r} is not a varying input of the study (inputs: {list(study.input_keys)})")
    ref = str(source) if args.out is None or _is_table(source) else f"{source} --out {out_dir}"

    if args.rerun is not None:
        table = read_table(out_dir)
        if table is None:
            raise StudyError(f"--rerun: {out_dir} has no table yet")
        row = find_row(table, args.rerun)
        again = rerun(study_of_table(out_dir), row)      # the study that made the row, as stored with it
        print_summary(again, args.json)
        differ = [k for k, v in again.items() if k in row and row[k] != v and k != "wall_time_s"]
        print(f"run {args.rerun}: " + ("same outcome as its row" if not differ else
                                         f"differs from its row in {differ}"), file=sys.stderr)
        return 0 if not differ else 1

    if _is_table(source):
        table = read_table(out_dir)
        interrupted = False
        if not args.report:
            raise StudyError(f"{source}: a table; give --report DIR or --rerun RUN (or the study YAML to run it)")
    else:
        outcome = run_sweep(study, out_dir, scheduler=args.scheduler, workers=args.workers,
                            progress=not args.no_progress)
        for line in table_summary_lines(outcome, study):
            print(line)
        if outcome.table is not None:
            print(f"table: {out_dir / 'results.parquet'}")
        table, interrupted = outcome.table, outcome.interrupted
    if args.report:
        from .report import write_report
        path = write_report(table, study, args.report, ref, maps)
        print(f"report: {path}")
    return 130 if interrupted else 0

