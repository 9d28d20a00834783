"""`fivebar analyze` and `fivebar compare`: figures, summary.json and a one-page report from bags.

Figures (PNG, matplotlib Agg):
  path.png            planned vs actual platform path, the Type 2 locus (sin q13 = 0 in the working
                      mode) and the waypoints (paper Fig. 5)
  torques.png         both actuator torques over time, sigma > 0 stretches shaded (Fig. 6)
  accel_error.png     acceleration magnitude from the IMU vs desired, and the error (Fig. 7)
  conditioning.png    1/cond(A) and sigma over time
  assembly_mode.png   assembly mode (sign of sin q13, with hysteresis) over time
  timing.png          realtime bags only: period and latency histograms (from the recorder's
                      receive times) and the plant's diagnostics values, if present
summary.json is ``{"scenario": name, "mode": mode, **metrics.summarize(...)}`` - the keys of the live
`fivebar cell` summary (scenario name, mode and controller from the bag's 'fivebar_cell' metadata).
"""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from fivebar_sim.kinematics import FiveBarKinematics
from fivebar_sim.parameters import FiveBarParameters, ParameterError, load_parameters

from ..metrics import RunRecord, assembly_modes, inverse_condition_numbers, platform_positions, summarize
from .reader import BagError, read_run


def _plt():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


# ---- run description from the bag -----------------------------------------------------------------
def run_parameters(info: dict) -> tuple[FiveBarParameters, str]:
    """Plant parameters from the bag's metadata (parameters, else the scenario), else nominal."""
    if info.get("parameters"):
        try:
            return FiveBarParameters.from_mapping(info["parameters"]), "bag metadata (parameters)"
        except ParameterError:
            pass
    if info.get("scenario"):
        try:
            from ..scenario import scenario_from_mapping
            return scenario_from_mapping(info["scenario"]).plant_params, "bag metadata (scenario)"
        except Exception:  # noqa: BLE001 - fall back to nominal, said in the report
            pass
    return load_parameters(), "nominal (not in the bag)"


def planned_crossings(info: dict, params: FiveBarParameters) -> tuple[int | None, str]:
    """Type 2 crossings of the plan: from planned_path waypoints, else from the metadata scenario."""
    from ..trajectory import QuinticTrajectory, TrajectoryError
    wps = info.get("planned_waypoints")
    if wps and len(wps) >= 2:
        try:
            return QuinticTrajectory(params, wps, 1.0).planned_crossings(), "planned_path"
        except TrajectoryError:
            pass
    if info.get("scenario"):
        try:
            from ..scenario import scenario_from_mapping
            return scenario_from_mapping(info["scenario"]).planned_crossings(), "metadata scenario"
        except Exception:  # noqa: BLE001
            pass
    return None, "unknown"


def run_summary(record: RunRecord, info: dict, params: FiveBarParameters | None = None) -> dict:
    """The live (`fivebar cell`) summary's dict for a bag: {"scenario", "mode", **summarize(...)}."""
    if params is None:
        params, _ = run_parameters(info)
    crossings, _ = planned_crossings(info, params)
    name = info.get("scenario_name") or Path(info.get("path", "bag")).stem
    controller = info.get("controller") or "unknown"
    return {"scenario": name, "mode": info.get("mode") or "unknown",
            **summarize(record, params, crossings if crossings is not None else 0, controller)}


def is_realtime(info: dict) -> bool:
    return info.get("mode") == "realtime" or bool(info.get("diagnostics"))


# ---- geometry ---------------------------------------------------------------------------------------
def type2_locus(params: FiveBarParameters, xlim, ylim, samples: int = 401) -> list[np.ndarray]:
    """Polylines (k, 2) of the Type 2 locus (sin q13 = 0) of the working mode inside the box."""
    import contourpy
    kin = FiveBarKinematics(params)
    xs = np.linspace(xlim[0], xlim[1], samples)
    ys = np.linspace(ylim[0], ylim[1], samples)
    X, Y = np.meshgrid(xs, ys)
    l = kin.l
    u = []
    ok = np.ones_like(X, dtype=bool)
    for (bx, by), branch in zip(kin.base, kin.branches):
        dx, dy = X - bx, Y - by
        d = np.hypot(dx, dy)
        ok &= (d > 0) & (d < 2 * l)
        q = np.arctan2(dy, dx) + branch * np.arccos(np.clip(d / (2 * l), -1, 1))
        u.append((X - (bx + l * np.cos(q)), Y - (by + l * np.sin(q))))
    cross = u[0][0] * u[1][1] - u[0][1] * u[1][0]
    z = np.ma.array(cross / (l * l), mask=~ok)
    lines = contourpy.contour_generator(xs, ys, z).lines(0.0)
    return [np.asarray(seg) for seg in lines if len(seg) > 1]


def _shade_sigma(ax, t, sigma, label=True) -> None:
    on = sigma > 0.0
    if not on.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    for i, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color="orange", alpha=0.2, lw=0,
                   label="σ > 0 (VC active)" if (i == 0 and label) else None)


# ---- figures ----------------------------------------------------------------------------------------
def figures(record: RunRecord, info: dict, params: FiveBarParameters, out: Path) -> list[str]:
    plt = _plt()
    kin = FiveBarKinematics(params)
    t = record.time_s - (record.time_s[0] if len(record) else 0.0)
    x = platform_positions(kin, record.joint_position)
    files = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)

    # path (Fig. 5)
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    pts = np.vstack([x, record.desired_position])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0) - 0.03, pts.max(axis=0) + 0.03
    for i, seg in enumerate(type2_locus(params, (lo[0], hi[0]), (max(lo[1], 1e-4), hi[1]))):
        ax.plot(seg[:, 0], seg[:, 1], color="red", lw=1.2, ls="--", label="Type 2 locus" if i == 0 else None)
    ax.plot(record.desired_position[:, 0], record.desired_position[:, 1], color="0.4", lw=2.5, alpha=0.6,
            label="planned")
    ax.plot(x[:, 0], x[:, 1], color="C0", lw=1.0, label="actual")
    wps = info.get("planned_waypoints")
    if wps:
        w = np.asarray(wps)
        ax.plot(w[:, 0], w[:, 1], "ks", ms=5, label="waypoints")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Platform path", xlim=(lo[0], hi[0]), ylim=(max(lo[1], 0), hi[1]))
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=8)
    save(fig, "path.png")

    # torques (Fig. 6)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    lim = params.torque_limit_Nm
    for i, ax in enumerate(axes):
        _shade_sigma(ax, t, record.sigma, label=(i == 0))
        ax.plot(t, record.command[:, i], lw=1.0, label="commanded")
        ax.plot(t, record.applied_torque[:, i], lw=0.8, ls=":", label="applied")
        peak = np.nanmax(np.abs(record.command[:, i])) if len(record) else 0.0
        if peak > 0.5 * lim[i]:   # the limit only where it matters, else it squashes the curves
            ax.axhline(lim[i], color="k", lw=0.5, ls="--", label="limit")
            ax.axhline(-lim[i], color="k", lw=0.5, ls="--")
        ax.set_ylabel(f"τ{i + 1} [N m]")
        ax.legend(loc="upper right", fontsize=8)
    axes[0].set_title("Actuator torques")
    axes[-1].set_xlabel("t [s]")
    save(fig, "torques.png")

    # acceleration magnitude (Fig. 7)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    am = np.hypot(record.imu_acceleration[:, 0], record.imu_acceleration[:, 1])
    dm = np.hypot(*record.desired_acceleration.T)
    axes[0].plot(t, am, lw=0.8, label="|a| IMU")
    axes[0].plot(t, dm, lw=1.2, label="|a| desired")
    axes[0].set_ylabel("[m/s²]")
    axes[0].legend(fontsize=8)
    axes[0].set_title("Acceleration magnitude")
    _shade_sigma(axes[1], t, record.sigma)
    axes[1].plot(t, am - dm, lw=0.8, color="C3")
    axes[1].set(xlabel="t [s]", ylabel="error [m/s²]")
    save(fig, "accel_error.png")

    # conditioning
    fig, ax = plt.subplots(figsize=(8, 3.6))
    inv = inverse_condition_numbers(kin, record.joint_position)
    ax.plot(t, inv, lw=1.0, label="1/cond(A) (from joint_states)")
    sup = info.get("arrays", {}).get("inverse_condition")
    if sup is not None and np.isfinite(sup).any():
        ax.plot(t, sup, lw=0.8, ls=":", label="1/cond(A) (supervisor)")
    ax.plot(t, record.sigma, lw=1.0, label="σ")
    eps = (info.get("scenario") or {}).get("epsilon")
    if isinstance(eps, (int, float)):
        ax.axhline(eps, color="k", lw=0.5, ls="--", label="ε")
    ax.set(xlabel="t [s]", title="Distance to Type 2 and the VC weight")
    ax.legend(fontsize=8)
    save(fig, "conditioning.png")

    # assembly mode
    fig, ax = plt.subplots(figsize=(8, 2.8))
    ax.step(t, assembly_modes(record.joint_position), where="post", lw=1.0, label="assembly mode")
    ax.plot(t, np.sin(record.joint_position[:, 4]), lw=0.6, alpha=0.6, label="sin q13")
    ax.set(xlabel="t [s]", ylim=(-1.3, 1.3), title="Assembly mode")
    ax.legend(fontsize=8)
    save(fig, "assembly_mode.png")

    if is_realtime(info):
        name = timing_figure(record, info, out)
        if name:
            files.append(name)
    return files


def timing_stats(info: dict) -> dict:
    """Period and loop latency statistics [ms] from the recorder's receive times."""
    arr = info.get("arrays", {})
    out = {}
    js = np.asarray(arr.get("joint_log_time_ns", []), dtype=np.int64)
    if js.size > 2:
        period = np.diff(js) * 1e-6
        out["period_ms"] = period
    cmd = np.asarray(arr.get("command_log_time_ns", []), dtype=np.int64)
    if cmd.size and js.size == cmd.size:
        ok = cmd >= 0
        if ok.any():
            out["latency_ms"] = (cmd[ok] - js[ok]) * 1e-6
    return out


def timing_figure(record: RunRecord, info: dict, out: Path) -> str | None:
    stats = timing_stats(info)
    diag = _diagnostic_series(info.get("diagnostics") or [])
    if not stats and not diag:
        return None
    plt = _plt()
    n = len(stats) + (1 if diag else 0)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.4))
    axes = np.atleast_1d(axes)
    i = 0
    for key, label in (("period_ms", "joint_states period [ms] (receive times)"),
                       ("latency_ms", "state → command latency [ms] (receive times)")):
        if key in stats:
            v = stats[key]
            axes[i].hist(v, bins=60, log=True)
            p50, p99 = np.percentile(v, [50, 99])
            axes[i].set(xlabel=label, ylabel="count", title=f"p50 {p50:.3f}  p99 {p99:.3f}")
            i += 1
    if diag and max(len(v) for v in diag.values()) > 2:
        t0 = min(v[0][0] for v in diag.values())
        for key, series in list(diag.items())[:8]:
            v = np.asarray(series)
            axes[i].plot((v[:, 0] - t0) * 1e-9, v[:, 1], label=key)
        axes[i].set(xlabel="t [s]", title="diagnostics")
        axes[i].legend(fontsize=6)
    elif diag:   # one or two reports (the plant's final statistics): a table, not a plot
        last = last_diagnostics(info.get("diagnostics") or [])
        text = "\n".join(f"{k}: {v}" for k, v in list(last.items())[:22])
        axes[i].axis("off")
        axes[i].set_title("last diagnostics")
        axes[i].text(0.0, 1.0, text, va="top", ha="left", family="monospace", fontsize=7,
                     transform=axes[i].transAxes)
    fig.tight_layout()
    fig.savefig(out / "timing.png", dpi=110)
    plt.close(fig)
    return "timing.png"


def last_diagnostics(diagnostics) -> dict:
    """'status name/key' -> value of the last DiagnosticArray of the bag."""
    if not diagnostics:
        return {}
    return {(f"{st['name']}/{k}" if len(diagnostics[-1][1]) > 1 else k): v
            for st in diagnostics[-1][1] for k, v in st["values"].items()}


def _diagnostic_series(diagnostics) -> dict:
    series: dict = {}
    for lt, statuses in diagnostics:
        for st in statuses:
            for k, v in st["values"].items():
                try:
                    f = float(v)
                except ValueError:
                    continue
                if math.isfinite(f):
                    series.setdefault(f"{st['name']}/{k}", []).append((lt, f))
    return series


# ---- report -----------------------------------------------------------------------------------------
def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def write_report(out: Path, bag: str, summary: dict, info: dict, files: Sequence[str], params_source: str,
                 crossings_source: str) -> Path:
    lines = [f"# Run report: {Path(bag).name}", ""]
    lines.append(f"Scenario **{summary.get('scenario')}**, controller **{summary.get('controller')}**, "
                 f"mode **{info.get('mode') or 'unknown'}**; parameters from {params_source}; "
                 f"planned crossings from {crossings_source}.")
    lines.append("")
    if info.get("truncated"):
        lines.append(f"> **Truncated bag** (no summary: the recorder did not close it). Read every complete "
                     f"message; {info.get('unread_s', 0):.3f} s announced by a cut chunk could not be read; "
                     f"up to {info.get('possible_loss_s')} s buffered at the end may be lost unseen.")
        lines.append("")
    lines += ["| metric | value |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in summary.items()]
    lines.append("")
    miss = {k: v for k, v in info.get("missing", {}).items() if v}
    if miss or info.get("duplicates"):
        lines.append(f"Unmatched rows (held from the previous sample): {miss or 'none'}; "
                     f"duplicated joint_states stamps: {info.get('duplicates', 0)}.")
        lines.append("")
    last = last_diagnostics(info.get("diagnostics") or [])
    if last:
        lines += ["Last diagnostics of the bag:", "", "| key | value |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in last.items()]
        lines.append("")
    lines.append("Topics: " + ", ".join(f"`{t}` {d['count']}" for t, d in info.get("topics", {}).items()))
    lines.append("")
    for f in files:
        lines += [f"![{f[:-4]}]({f})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def analyze(bag: str | os.PathLike, out: str | os.PathLike | None = None, namespace: str | None = None) -> dict:
    """Write figures, summary.json and report.md for ``bag`` into ``out``; returns the summary."""
    record, info = read_run(bag, namespace)
    if info.get("truncated"):
        print(f"fivebar analyze: {bag} is truncated (the recorder did not close it): read every complete "
              f"message, {info.get('unread_s', 0):.3f} s could not be read, up to {info.get('possible_loss_s')} s "
              "buffered at the end may be lost unseen", file=sys.stderr)
    if len(record) == 0:
        raise BagError(f"{bag}: no joint_states sample to analyze")
    out = Path(out) if out is not None else Path(bag).with_suffix("").parent / (Path(bag).stem + "_analysis")
    out.mkdir(parents=True, exist_ok=True)
    params, psrc = run_parameters(info)
    crossings, csrc = planned_crossings(info, params)
    summary = run_summary(record, info, params)
    files = figures(record, info, params, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    write_report(out, str(bag), summary, info, files, psrc, csrc)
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
        runs.append((Path(bag).stem, record, info, run_summary(record, info)))
    plt = _plt()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 5.5))
    for label, record, info, summ in runs:
        t = record.time_s - record.time_s[0]
        for i, ax in enumerate(axes):
            ax.plot(t, record.command[:, i], lw=0.9, label=f"{label} ({summ['controller']})")
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"τ{i + 1} [N m]")
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_title("Commanded torques")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "torques.png", dpi=110)
    plt.close(fig)
    summaries = [s for *_, s in runs]
    keys = list(summaries[0])
    names = [r[0] for r in runs]
    lines = ["# Comparison", "", "| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    lines += [f"| {k} | " + " | ".join(_fmt(s.get(k)) for s in summaries) + " |" for k in keys]
    lines += ["", "![torques](torques.png)", ""]
    (out / "compare.md").write_text("\n".join(lines))
    (out / "compare.json").write_text(json.dumps(dict(zip(names, summaries)), indent=2))
    return summaries
