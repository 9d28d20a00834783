"""The study report: success rate with its 95 % Wilson interval, failures by cause, success maps over
two inputs, peak-torque and torque-step distributions, the worst runs with the command to re-run them.

Writes ``report.md`` and PNG figures into a directory, from a study table (fivebar_control.study.runner).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Sequence

import numpy as np
import pyarrow as pa

from .runner import CAUSES
from .spec import Study, StudyError

#: z of the two-sided 95 % normal quantile.
Z95 = 1.959963984540054
#: Runs listed as the worst.
WORST_RUNS = 10
#: Above this many distinct values an input is binned on a map.
MAX_CATEGORIES = 8
MAP_BINS = 6
#: Ratio of the largest to the smallest value beyond which a histogram uses log bins.
LOG_SPAN = 100.0


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (exact at 0 and n, unlike the normal one)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _column(table: pa.Table, name: str) -> np.ndarray:
    if name not in table.column_names:
        return np.full(table.num_rows, np.nan)
    return np.array([np.nan if v is None else v for v in table.column(name).to_pylist()], dtype=float)


def _bins(raw: list) -> tuple[np.ndarray, list[str]]:
    """Bin index per value (-1: missing) and the bin labels: distinct values, or equal-width bins."""
    if any(isinstance(v, str) or isinstance(v, bool) for v in raw):
        labels = sorted({str(v) for v in raw if v is not None})
        return np.array([-1 if v is None else labels.index(str(v)) for v in raw]), labels
    values = np.array([np.nan if v is None else v for v in raw], dtype=float)
    finite = np.isfinite(values)
    distinct = np.unique(values[finite])
    if distinct.size <= MAX_CATEGORIES:
        index = np.where(finite, np.searchsorted(distinct, np.where(finite, values, 0.0)), -1)
        return index, [f"{v:.3g}" for v in distinct]
    edges = np.linspace(distinct[0], distinct[-1], MAP_BINS + 1)
    index = np.where(finite, np.clip(np.searchsorted(edges, values, side="right") - 1, 0, MAP_BINS - 1), -1)
    return index, [f"{edges[i]:.3g}-{edges[i + 1]:.3g}" for i in range(MAP_BINS)]


def success_map(table: pa.Table, x_key: str, y_key: str, path: Path) -> None:
    """Heat map of the success fraction over two inputs, each cell annotated k/n."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    success = np.array(table.column("success").to_pylist(), dtype=bool)
    xi, xl = _bins(table.column(f"input.{x_key}").to_pylist())
    yi, yl = _bins(table.column(f"input.{y_key}").to_pylist())
    ok = np.zeros((len(yl), len(xl)))
    total = np.zeros_like(ok)
    for x, y, s in zip(xi, yi, success):
        if x >= 0 and y >= 0:
            total[y, x] += 1
            ok[y, x] += s
    with np.errstate(invalid="ignore"):
        frac = ok / total
    fig, ax = plt.subplots(figsize=(max(1.1 * len(xl) + 3.5, 7.0), 0.7 * len(yl) + 2.2))
    im = ax.imshow(frac, origin="lower", cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for (y, x), n in np.ndenumerate(total):
        if n:
            ax.text(x, y, f"{int(ok[y, x])}/{int(n)}", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(xl)), xl, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(yl)), yl, fontsize=8)
    ax.set_xlabel(x_key)
    ax.set_ylabel(y_key)
    ax.set_title("success fraction (successes/runs per cell)", fontsize=10)
    fig.colorbar(im, ax=ax, label="success fraction")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def torque_distributions(table: pa.Table, limit_Nm: float, path: Path) -> None:
    """Histograms of the peak commanded torque and of the largest torque step, by outcome."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    success = np.array(table.column("success").to_pylist(), dtype=bool)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, key, label in ((axes[0], "max_abs_torque_Nm", "peak |torque command| [N m]"),
                           (axes[1], "max_torque_step_Nm", "largest torque step per period [N m]")):
        values = _column(table, key)
        finite = np.isfinite(values)
        if finite.any():
            lo, hi = values[finite].min(), values[finite].max()
            wide = lo > 0.0 and hi / lo > LOG_SPAN       # a tail of blown-up runs: log bins show both
            bins = np.geomspace(lo, hi, 31) if wide else np.histogram_bin_edges(values[finite], bins=30)
            if wide:
                ax.set_xscale("log")
            ax.hist([values[finite & success], values[finite & ~success]], bins=bins, stacked=True,
                    color=["tab:green", "tab:red"], label=["success", "failure"])
        if key == "max_abs_torque_Nm":
            ax.axvline(limit_Nm, color="k", ls="--", lw=1, label=f"limit {limit_Nm:g} N m")
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def worst_runs(table: pa.Table, count: int = WORST_RUNS) -> list[dict]:
    """Failures first (by cause order, then largest final error), then the least accurate successes."""
    rows = table.to_pylist()
    order = {c: i for i, c in enumerate(CAUSES)}

    def key(row):
        err = row.get("final_tracking_error_m")
        err = -err if isinstance(err, float) and math.isfinite(err) else -math.inf
        return (bool(row["success"]), order.get(row["failure"], len(order)), err)
    return sorted(rows, key=key)[:count]


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def write_report(table: pa.Table, study: Study, out_dir: str | Path, study_ref: str,
                 maps: Sequence[tuple[str, str]] = ()) -> Path:
    """report.md and its figures in ``out_dir``; ``study_ref`` is the study argument of the re-run command."""
    if table is None or table.num_rows == 0:
        raise StudyError("report: the study table has no rows yet")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = table.num_rows
    success = table.column("success").to_pylist()
    k = int(sum(success))
    lo, hi = wilson_interval(k, n)
    failures = table.column("failure").to_pylist()
    by_cause = {c: failures.count(c) for c in CAUSES}
    all_causes = [c for row in table.column("failure_causes").to_pylist() for c in (row or "").split(",") if c]
    lines = [f"# Study {study.name}", "",
             f"{n} of {study.runs} runs in the table. Re-run one: `fivebar sweep {study_ref} --rerun RUN`.", "",
             "## Success", "",
             f"**{k}/{n} = {100 * k / n:.1f} %** succeeded; 95 % Wilson interval "
             f"[{100 * lo:.1f} %, {100 * hi:.1f} %].", "",
             "A run succeeds when every value is finite, no period saturates, the crossings done equal the "
             "planned ones and the final tracking error is below 1 mm (fivebar_control.metrics).", "",
             "## Failures by cause", "",
             "| cause | runs (primary cause) | runs (any cause) |", "| --- | --- | --- |"]
    lines += [f"| {c} | {by_cause[c]} | {all_causes.count(c)} |" for c in CAUSES]
    in_band = _column(table, "rest_waypoints_in_vc_band")
    if np.nansum(in_band) > 0:
        lines += ["", f"{int(np.count_nonzero(in_band > 0))} runs rested in the VC band on purpose "
                      f"(allow_rest_in_vc_band)."]
    wall = _column(table, "wall_time_s")
    lines += ["", f"Wall time per run: median {np.nanmedian(wall):.3f} s, max {np.nanmax(wall):.3f} s.", ""]

    maps = list(maps) or list(study.maps) or _default_maps(study)
    if maps:
        lines += ["## Success maps", ""]
    inputs = sorted(c[len("input."):] for c in table.column_names if c.startswith("input."))
    for key in {k for pair in maps for k in pair}:
        if key not in inputs:
            raise StudyError(f"map: {key!r} is not an input of the table (inputs: {inputs})")
    for x_key, y_key in maps:
        name = f"map_{_slug(x_key)}__{_slug(y_key)}.png"
        success_map(table, x_key, y_key, out / name)
        lines += [f"![success over {x_key} x {y_key}]({name})", ""]
    limit = min(study.base_scenario().plant_params.torque_limit_Nm)
    torque_distributions(table, limit, out / "torques.png")
    peak, step = _column(table, "max_abs_torque_Nm"), _column(table, "max_torque_step_Nm")
    lines += ["## Torques", "", "![peak torque and torque step](torques.png)", "",
              f"Peak |command|: median {np.nanmedian(peak):.3g} N m, 95th percentile "
              f"{np.nanpercentile(peak, 95):.3g} N m (limit {limit:g} N m). Largest step: median "
              f"{np.nanmedian(step):.3g} N m, 95th percentile {np.nanpercentile(step, 95):.3g} N m.", ""
              ] if np.isfinite(peak).any() else ["## Torques", "", "No run produced a summary.", ""]
    keys = [k for k in study.input_keys if k != "waypoints"]
    lines += ["## Worst runs", "",
              "| run | cause | final error [m] | peak torque [N m] | " + " | ".join(keys) + " | re-run |",
              "| --- " * (5 + len(keys)) + "|"]
    for row in worst_runs(table):
        inputs = json.loads(row["inputs"])
        cells = [str(row["run"]), row["failure"] or "success", _fmt(row.get("final_tracking_error_m")),
                 _fmt(row.get("max_abs_torque_Nm"))] + [_fmt(inputs.get(k)) for k in keys]
        cells.append(f"`fivebar sweep {study_ref} --rerun {row['run']}`")
        lines.append("| " + " | ".join(cells) + " |")
    errors = [(r["run"], r["error"]) for r in worst_runs(table) if r.get("error")]
    if errors:
        lines += ["", "Messages of the worst runs:", ""] + [f"- run {r}: {e}" for r, e in errors]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _default_maps(study: Study) -> list[tuple[str, str]]:
    keys = [d.key for d in (*study.grid, *study.sampled) if d.key not in ("seed", "waypoints")]
    return [(keys[i], keys[i + 1]) for i in range(0, len(keys) - 1, 2)][:3]


def _slug(key: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in key)
