"""`fivebar sweep` on a Dask LocalCluster: a 20-run study end to end, resume after an interruption (no
run done twice, none lost), a row reproduced from its inputs, the report, the command line."""
import json
import math

import pyarrow.parquet as pq
import pytest

from fivebar_control import cli
from fivebar_control.study.report import wilson_interval, write_report
from fivebar_control.study.runner import CAUSES, find_row, read_table, rerun, run_sweep, study_of_table
from fivebar_control.study.spec import StudyError, study_from_mapping

#: Bound on one sweep call in these tests [s].
SWEEP_TIMEOUT_S = 240
STUDY = {
    "name": "tiny", "runs": 20, "seed": 5, "base": "paper",
    "set": {"segment_duration_s": 0.3, "hold_s": 0.05},
    "sample": {"epsilon": {"dist": "uniform", "low": 0.05, "high": 0.2},
               "model_error.mass_scale": {"dist": "uniform", "low": 0.85, "high": 1.15}},
    "random_path": {"waypoints": 2},
}


@pytest.fixture(scope="module")
def client():
    import logging
    from dask.distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    c = Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


def sweep(study, out, client, **kw):
    return run_sweep(study, out, client=client, progress=False, timeout_s=SWEEP_TIMEOUT_S, **kw)


def test_a_20_run_study_end_to_end(client, tmp_path):
    study = study_from_mapping(STUDY)
    out = sweep(study, tmp_path / "t", client)
    assert (out.ran, out.skipped, out.interrupted) == (20, 0, False)
    rows = out.table.to_pylist()
    assert [r["run"] for r in rows] == list(range(20))
    for r in rows:
        assert json.loads(r["inputs"]) == study.inputs(r["run"])       # the row holds its inputs
        assert r["input.epsilon"] == study.inputs(r["run"])["epsilon"]
        assert r["wall_time_s"] > 0.0
        assert r["success"] == (r["failure"] == "")
        assert r["failure"] in ("",) + CAUSES
        assert r["failure"] == "refused" or r["crossings_planned"] >= 1   # every random segment crosses
    assert pq.read_table(tmp_path / "t" / "results.parquet").num_rows == 20
    assert not list((tmp_path / "t" / "parts").iterdir())             # parts merged
    # the same study again: nothing to run
    again = sweep(study, tmp_path / "t", client)
    assert (again.ran, again.skipped) == (0, 20)

    report = write_report(out.table, study, tmp_path / "report", "tiny.yaml")
    text = report.read_text()
    k = sum(r["success"] for r in rows)
    lo, hi = wilson_interval(k, 20)
    assert f"**{k}/20" in text and f"[{100 * lo:.1f} %, {100 * hi:.1f} %]" in text
    assert all(c in text for c in CAUSES)
    assert "fivebar sweep tiny.yaml --rerun" in text
    assert (tmp_path / "report" / "torques.png").stat().st_size > 0
    assert (tmp_path / "report" / "map_epsilon__model_error_mass_scale.png").stat().st_size > 0


def test_resume_after_an_interruption_runs_each_run_once(client, tmp_path):
    study = study_from_mapping(STUDY)

    def stop(row, done):
        if done == 7:
            raise KeyboardInterrupt

    first = sweep(study, tmp_path / "r", client, on_row=stop)
    assert first.interrupted and first.ran == 7
    assert first.table.num_rows == 7                                  # every finished row saved
    saved = {r["run"]: r for r in first.table.to_pylist()}
    second = sweep(study, tmp_path / "r", client)
    assert second.ran == 20 - 7 and second.skipped == 7               # none done twice
    final = read_table(tmp_path / "r").to_pylist()
    assert sorted(r["run"] for r in final) == list(range(20))         # none lost
    for r in final:
        if r["run"] in saved:
            assert r["inputs"] == saved[r["run"]]["inputs"] and r["wall_time_s"] == saved[r["run"]]["wall_time_s"]


def test_extending_runs_resumes_but_changed_inputs_are_refused(client, tmp_path):
    small = study_from_mapping({**STUDY, "runs": 4})
    sweep(small, tmp_path / "e", client)
    bigger = sweep(study_from_mapping({**STUDY, "runs": 6}), tmp_path / "e", client)
    assert (bigger.ran, bigger.skipped, bigger.table.num_rows) == (2, 4, 6)
    with pytest.raises(StudyError, match="another study"):
        sweep(study_from_mapping({**STUDY, "seed": 6}), tmp_path / "e", client)


def test_a_row_is_reproduced_from_its_inputs(client, tmp_path):
    study = study_from_mapping({**STUDY, "runs": 6})
    table = sweep(study, tmp_path / "p", client).table
    stored = study_of_table(tmp_path / "p" / "results.parquet")      # the table carries its study
    assert stored.fingerprint == study.fingerprint
    for run in range(6):
        row = find_row(table, run)
        again = rerun(stored, row)
        for key, value in again.items():
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(row[key])
            else:
                assert row[key] == value, (run, key)


def test_the_command_line_reruns_a_row_and_reports_from_a_table(client, tmp_path, capsys):
    study = study_from_mapping({**STUDY, "runs": 3})
    table = sweep(study, tmp_path / "c", client).table
    assert cli.main(["sweep", str(tmp_path / "c"), "--rerun", "1", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["run"] == 1 and printed["success"] == find_row(table, 1)["success"]
    assert cli.main(["sweep", str(tmp_path / "c" / "results.parquet"), "--report", str(tmp_path / "rep"),
                     "--map", "epsilon,seed"]) == 0
    assert (tmp_path / "rep" / "map_epsilon__seed.png").exists()
    assert cli.main(["sweep", str(tmp_path / "c"), "--rerun", "9"]) == 2     # no such run: a named error
    assert "--rerun 9" in capsys.readouterr().err


def test_wilson_interval():
    assert wilson_interval(0, 10)[0] == 0.0 and 0.0 < wilson_interval(0, 10)[1] < 0.35
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0)
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(1 - hi) and hi - lo == pytest.approx(2 * 1.96 * 0.05, rel=0.03)


def test_the_command_line_runs_a_study_on_its_own_local_cluster(tmp_path):
    import subprocess
    import sys
    import yaml
    study_file = tmp_path / "own.yaml"
    study_file.write_text(yaml.safe_dump({**STUDY, "name": "own", "runs": 4}))
    cmd = [sys.executable, "-m", "fivebar_control.cli", "sweep", str(study_file), "--out", str(tmp_path / "own"),
           "--workers", "1", "--no-progress"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=SWEEP_TIMEOUT_S)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "own: 4/4 runs in the table (4 run now, 0 already there)" in done.stdout
    assert read_table(tmp_path / "own").column("run").to_pylist() == [0, 1, 2, 3]
