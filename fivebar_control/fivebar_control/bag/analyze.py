"""`fivebar analyze` and `fivebar compare`: figures (:mod:`.figures`), summary.json and a one-page report.

summary.json is :func:`.summary.run_summary`: the keys of the live `fivebar cell` summary (scenario
name, mode and controller from the bag's 'fivebar_cell' metadata), then the loop statistics for a
real-time bag. A damaged or truncated bag is said on stderr and at the top of the report.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Sequence

from fivebar_msgs_py import layout

from ..view.page import decimation_note, write_page
from .figures import _plt, _save, figures
from .reader import BagError, RunInfo, read_run
from .summary import flat_items, last_diagnostics, planned_crossings, run_parameters, run_summary


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def warnings(info: RunInfo) -> list[str]:
    """What the reader could not use: a truncated end, damaged parts (each excluded)."""
    out = []
    if info.truncated:
        out.append(f"truncated (the recorder did not close it): read every complete message, "
                   f"{info.unread_s:.3f} s announced by a cut chunk could not be read, up to "
                   f"{info.possible_loss_s} s buffered at the end may be lost unseen")
    out += [f"damaged: {p}" for p in info.damage]
    return out


def write_report(out: Path, bag: str, summary: dict, info: RunInfo, files: Sequence[str], params_source: str,
                 crossings_source: str, page: str | None = None) -> Path:
    """report.md: the run's summary, damage, diagnostics and figures; ``page``: a line linking the replay
    page (fivebar view) written beside it."""
    lines = [f"# Run report: {Path(bag).name}", ""]
    if page:
        lines += [page, ""]
    lines.append(f"Scenario **{summary.get('scenario')}**, controller **{summary.get('controller')}**, "
                 f"mode **{info.mode or 'unknown'}** (log times: {info.log_time} clock); parameters from "
                 f"{params_source}; planned crossings from {crossings_source}.")
    if info.joint_source != layout.JOINT_STATES:
        lines.append(f"Actuated-only sensing: the joints of this report are from `{info.joint_source}`"
                     + (" (the robot's, as headless)." if info.joint_source == layout.PLANT_TRUTH else
                        " (the estimate: the bag has no plant/truth)."))
    lines.append("")
    for w in warnings(info):
        lines += [f"> **Bag {w.split(':', 1)[0]}**:{w.split(':', 1)[1]}", ""]
    lines += ["| metric | value |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in flat_items(summary)]
    lines.append("")
    miss = {k: v for k, v in info.missing.items() if v}
    if miss or info.duplicates:
        lines.append(f"Unmatched rows (held from the previous sample): {miss or 'none'}; "
                     f"duplicated joint_states stamps: {info.duplicates}.")
        lines.append("")
    last = last_diagnostics(info.diagnostics)
    if last:
        lines += ["The plant's last diagnostics in the bag:", "", "| key | value |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in last.items()]
        lines.append("")
    lines.append("Topics: " + ", ".join(f"`{t}` {d['count']}" for t, d in info.topics.items()))
    lines.append("")
    for f in files:
        lines += [f"![{f[:-4]}]({f})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


#: The replay page (fivebar view) that analyze writes beside the report.
REPLAY_PAGE = "run.html"


def analyze(bag: str | os.PathLike, out: str | os.PathLike | None = None, namespace: str | None = None) -> dict:
    """Write figures, summary.json and report.md for ``bag`` into ``out``; returns the summary."""
    record, info = read_run(bag, namespace)
    for w in warnings(info):
        print(f"fivebar analyze: {bag} is {w}", file=sys.stderr)
    if len(record) == 0:
        raise BagError(f"{bag}: no joint_states sample to analyze")
    out = Path(out) if out is not None else Path(bag).with_suffix("").parent / (Path(bag).stem + "_analysis")
    out.mkdir(parents=True, exist_ok=True)
    params, psrc = run_parameters(info)
    _, csrc = planned_crossings(info, params)
    summary = run_summary(record, info, params)
    files = figures(record, info, params, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    page = write_page(record, info, out / REPLAY_PAGE)
    write_report(out, str(bag), summary, info, files, psrc, csrc,
                 page=f"Replay page (mechanism, torques, sigma, 1/cond(A) on a time slider): "
                      f"[{REPLAY_PAGE}]({REPLAY_PAGE}). {decimation_note(page)}")
    return summary


def compare(bags: Sequence[str | os.PathLike], out: str | os.PathLike, namespace: str | None = None) -> list[dict]:
    """Torques of every bag on one figure and the summaries side by side (compare.md, compare.json)."""
    if len(bags) < 2:
        raise BagError("compare needs at least two bags")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for bag in bags:
        record, info = read_run(bag, namespace)
        for w in warnings(info):
            print(f"fivebar compare: {bag} is {w}", file=sys.stderr)
        runs.append((Path(bag).stem, record, info, run_summary(record, info)))
    fig, axes = _plt().subplots(2, 1, sharex=True, figsize=(9, 5.5))
    for label, record, info, summ in runs:
        t = record.time_s - record.time_s[0]
        for i, ax in enumerate(axes):
            ax.plot(t, record.command[:, i], lw=0.9, label=f"{label} ({summ['controller']})")
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"τ{i + 1} [N m]")
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_title("Commanded torques")
    axes[-1].set_xlabel("t [s]")
    _save(fig, out, "torques.png")
    summaries = [s for *_, s in runs]
    rows = [dict(flat_items(s)) for s in summaries]
    keys = list(dict.fromkeys(k for r in rows for k in r))
    names = [r[0] for r in runs]
    lines = ["# Comparison", "", "| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    lines += [f"| {k} | " + " | ".join(_fmt(r.get(k)) for r in rows) + " |" for k in keys]
    lines += ["", "![torques](torques.png)", ""]
    (out / "compare.md").write_text("\n".join(lines))
    (out / "compare.json").write_text(json.dumps(dict(zip(names, summaries)), indent=2))
    return summaries
