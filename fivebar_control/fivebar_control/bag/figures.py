"""The PNG figures of `fivebar analyze` (matplotlib Agg), one function each.

  path.png            planned vs actual platform path, the Type 2 locus (sin q13 = 0 in the working
                      mode) and the waypoints (paper Fig. 5)
  torques.png         commanded (solid) and applied (dashed) actuator torques, the ±limit, sigma > 0
                      stretches shaded (Fig. 6)
  accel_error.png     acceleration magnitude from the IMU vs desired, and the error (Fig. 7)
  conditioning.png    1/cond(A) (eq. 1, from the joint states and as the supervisor saw it), the ε
                      line, and sigma
  assembly_mode.png   assembly mode (sign of sin q13, with hysteresis) over time
  estimation.png      actuated-only bags with the estimate and the truth: the platform position error of
                      the estimate with its 3-sigma bound, and the tracked assembly mode vs the plant's
                      (ambiguous stops shaded)
  timing.png          real-time bags only: state -> command latency over time with the deadline line
                      and the missed deadlines marked, the period histogram, and each diagnostics
                      counter on its own axes
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fivebar_msgs_py import layout
from fivebar_sim.kinematics import FiveBarKinematics
from fivebar_sim.parameters import FiveBarParameters

from ..mechanism import type2_locus
from ..metrics import RunRecord, assembly_modes, inverse_condition_numbers, platform_positions
from .reader import RunInfo
from .summary import answer_latencies, control_period_s, is_realtime, run_scenario

DPI = 110


def _plt():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _save(fig, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=DPI)
    _plt().close(fig)
    return name


def _shade_sigma(ax, t, sigma, label=True) -> None:
    on = sigma > 0.0
    if not on.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    for i, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color="orange", alpha=0.2, lw=0,
                   label="σ > 0 (VC active)" if (i == 0 and label) else None)


def path_figure(record: RunRecord, info: RunInfo, params: FiveBarParameters):
    fig, ax = _plt().subplots(figsize=(6.4, 5.6))
    x = platform_positions(FiveBarKinematics(params), record.joint_position)
    pts = np.vstack([x, record.desired_position])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0) - 0.03, pts.max(axis=0) + 0.03
    locus = type2_locus(params, params.working_mode_branches, (lo[0], hi[0]), (max(lo[1], 1e-4), hi[1]), samples=401)
    for i, seg in enumerate(locus):
        ax.plot(seg[:, 0], seg[:, 1], color="red", lw=1.2, ls="--", label="Type 2 locus" if i == 0 else None)
    ax.plot(record.desired_position[:, 0], record.desired_position[:, 1], color="0.4", lw=2.5, alpha=0.6,
            label="planned")
    ax.plot(x[:, 0], x[:, 1], color="C0", lw=1.0, label="actual")
    if info.planned_waypoints:
        w = np.asarray(info.planned_waypoints)
        ax.plot(w[:, 0], w[:, 1], "ks", ms=5, label="waypoints")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Platform path", xlim=(lo[0], hi[0]), ylim=(max(lo[1], 0), hi[1]))
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=8)
    return fig


def torques_figure(record: RunRecord, t: np.ndarray, params: FiveBarParameters):
    fig, axes = _plt().subplots(2, 1, sharex=True, figsize=(8, 5))
    lim = params.torque_limit_Nm
    for i, ax in enumerate(axes):
        _shade_sigma(ax, t, record.sigma, label=(i == 0))
        ax.plot(t, record.command[:, i], color="C0", lw=1.2, label="commanded")
        ax.plot(t, record.applied_torque[:, i], color="C3", lw=0.9, ls="--", label="applied")
        ax.axhline(lim[i], color="k", lw=0.6, ls=":", label=f"±{lim[i]:g} N m limit")
        ax.axhline(-lim[i], color="k", lw=0.6, ls=":")
        ax.set_ylabel(f"τ{i + 1} [N m]")
        ax.legend(loc="upper right", fontsize=8)
    axes[0].set_title("Actuator torques")
    axes[-1].set_xlabel("t [s]")
    return fig


def acceleration_figure(record: RunRecord, t: np.ndarray):
    fig, axes = _plt().subplots(2, 1, sharex=True, figsize=(8, 5))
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
    return fig


def conditioning_figure(record: RunRecord, t: np.ndarray, info: RunInfo, params: FiveBarParameters):
    fig, ax = _plt().subplots(figsize=(8, 3.6))
    ax.plot(t, inverse_condition_numbers(FiveBarKinematics(params), record.joint_position), lw=1.0,
            label="1/cond(A) (from joint_states)")
    sup = info.arrays.inverse_condition
    if np.isfinite(sup).any():
        ax.plot(t, sup, lw=0.8, ls=":", label="1/cond(A) (supervisor)")
    ax.plot(t, record.sigma, lw=1.0, label="σ")
    scenario = run_scenario(info)
    if scenario is not None:
        ax.axhline(scenario.gains.epsilon, color="k", lw=0.6, ls="--", label=f"ε = {scenario.gains.epsilon:g}")
    ax.set(xlabel="t [s]", ylabel="1/cond(A), σ [-]", title="Distance to Type 2 and the VC weight")
    ax.legend(fontsize=8)
    return fig


def assembly_mode_figure(record: RunRecord, t: np.ndarray):
    fig, ax = _plt().subplots(figsize=(8, 2.8))
    ax.step(t, assembly_modes(record.joint_position), where="post", lw=1.0, label="assembly mode")
    q13 = record.joint_position[:, layout.JOINT_NAMES.index("q13")]
    ax.plot(t, np.sin(q13), lw=0.6, alpha=0.6, label="sin q13")
    ax.set(xlabel="t [s]", ylim=(-1.3, 1.3), title="Assembly mode")
    ax.legend(fontsize=8)
    return fig


def estimation_figure(info: RunInfo, t: np.ndarray):
    """Estimate vs truth (info.estimation): |x_hat - x| with 3 sqrt(trace of the pose covariance), and
    the tracked assembly mode over the plant's."""
    e = info.estimation
    fig, axes = _plt().subplots(2, 1, sharex=True, figsize=(8, 5.0))
    error = np.hypot(*(e.state[:, 2:4] - e.truth_state[:, 2:4]).T)
    bound = 3.0 * np.sqrt(e.platform_covariance[:, 0, 0] + e.platform_covariance[:, 1, 1])
    axes[0].semilogy(t, error * 1e6, lw=0.8, label="|x̂ − x| (estimate − truth)")
    axes[0].semilogy(t, bound * 1e6, lw=0.8, ls="--", label="3 σ (pose covariance)")
    axes[0].set(ylabel="[µm]", title="Estimation error of the platform position")
    axes[0].legend(fontsize=8)
    axes[1].step(t, e.truth_assembly_mode, where="post", lw=1.6, alpha=0.6, label="plant")
    axes[1].step(t, e.assembly_mode, where="post", lw=0.9, label="estimator (tracked)")
    if e.ambiguous.any():
        axes[1].fill_between(t, -1.3, 1.3, where=e.ambiguous, color="red", alpha=0.2, lw=0, label="ambiguous")
    axes[1].set(xlabel="t [s]", ylim=(-1.3, 1.3), title="Assembly mode")
    axes[1].legend(fontsize=8)
    return fig


def diagnostic_series(diagnostics) -> dict:
    """'status/key' -> [(log_time_ns, value)] of every numeric diagnostics value."""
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


def timing_figure(info: RunInfo):
    """Latency over time (all answers) with the deadline and the misses, the period histogram, and the
    diagnostics counters that change, each on its own axes."""
    a = info.arrays
    period = control_period_s(info)
    scenario = run_scenario(info)
    deadline = period * (scenario.pipeline_periods if scenario is not None else 1)
    series = {k: np.asarray(v) for k, v in diagnostic_series(info.diagnostics).items()}
    counters = {k: v for k, v in series.items() if len(v) > 1 and np.ptp(v[:, 1]) > 0}
    plt = _plt()
    fig, axes = plt.subplots(2 + len(counters), 1, figsize=(8, 3.0 * (2 + len(counters))), squeeze=False)
    axes = axes[:, 0]
    t0 = a.stamp_ns[0] if a.stamp_ns.size else 0
    answered, latency, first = answer_latencies(a.stamp_ns, a.answers_log_time_ns, a.answers_state_stamp_ns)
    ax = axes[0]
    ax.plot((answered - t0) * 1e-9, latency * 1e3, ".", ms=1.5,
            label="state → command latency (all answers)")
    ax.axhline(deadline * 1e3, color="r", lw=0.8, ls="--", label=f"deadline {deadline * 1e3:g} ms")
    late = (first < 0) | (first > a.stamp_ns + int(round(deadline * 1e9)))
    if late.any():
        ax.plot((a.stamp_ns[late] - t0) * 1e-9, np.full(np.count_nonzero(late), deadline * 1e3), "rx", ms=3,
                label=f"missed ({np.count_nonzero(late)})")
    ax.set(xlabel="t [s]", ylabel="latency [ms]", title="Loop latency (recorder receive times)")
    ax.legend(fontsize=7, loc="upper right")
    if a.stamp_ns.size > 2:
        axes[1].hist(np.diff(a.stamp_ns) * 1e-6, bins=60, log=True)
    axes[1].axvline(period * 1e3, color="k", lw=0.6, ls="--")
    axes[1].set(xlabel="period between samples [ms]", ylabel="count", title="Tick period")
    for ax, (key, v) in zip(axes[2:], counters.items()):
        ax.step((v[:, 0] - t0) * 1e-9, v[:, 1], where="post", lw=1.0)
        ax.set(xlabel="t [s]", ylabel=key.split("/")[-1], title=f"diagnostics: {key}")
    return fig


def run_figures(record: RunRecord, info: RunInfo, params: FiveBarParameters) -> dict:
    """{file name: matplotlib Figure} of every figure for the run (estimation.png for actuated-only bags
    with the estimate and the truth, timing.png for real-time bags only)."""
    t = record.time_s - (record.time_s[0] if len(record) else 0.0)
    out = {"path.png": path_figure(record, info, params), "torques.png": torques_figure(record, t, params),
           "accel_error.png": acceleration_figure(record, t),
           "conditioning.png": conditioning_figure(record, t, info, params),
           "assembly_mode.png": assembly_mode_figure(record, t)}
    if info.estimation is not None:
        out["estimation.png"] = estimation_figure(info, t)
    if is_realtime(info):
        out["timing.png"] = timing_figure(info)
    return out


def figures(record: RunRecord, info: RunInfo, params: FiveBarParameters, out: Path) -> list[str]:
    """Every figure for the run saved into ``out``; returns the file names."""
    return [_save(fig, out, name) for name, fig in run_figures(record, info, params).items()]
