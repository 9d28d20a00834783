"""The replay page of a cell bag: one HTML file, no network, its script and data inline.

The mechanism (:mod:`fivebar_control.mechanism`: links coloured by assembly mode, joints, platform,
t_s arrow scaled by sigma) is drawn on a canvas over the Type 2 locus of the frame's working mode and
the planned path; a time slider, play/pause and a speed choice drive it, and the torque (commanded and
applied, with the +-limit), sigma and 1/cond(A) (with eps and 2 eps) traces carry a cursor at the
slider's time. The summary table is `fivebar analyze`'s (:func:`..bag.analyze.run_summary`).

A bag of more than ``max_frames`` samples is decimated: every k-th sample (and the last) is kept,
and the page says so with k; nothing is cut off. The page publishes what it draws for tests and
scripts: ``#mechanism`` carries data-frame, data-sample (row of the bag's joint_states), data-time-s
(since the first sample), data-platform-x-m and data-platform-y-m; ``body[data-ready]`` is set once
drawn; ``window.fivebarView.seek(t_s)`` moves the slider.
"""
from __future__ import annotations

import html
import json
import math
import os
from pathlib import Path

import numpy as np

from .. import mechanism as mech
from ..bag.summary import run_parameters, run_scenario, run_summary
from ..bag.reader import RunInfo, read_run
from ..metrics import RunRecord, inverse_condition_numbers

#: Frames in a page at most (about 100 bytes each).
DEFAULT_MAX_FRAMES = 4000
#: Positions are written with this many decimals [m] (0.1 um).
POSITION_DECIMALS = 7


def decimation(n: int, max_frames: int) -> tuple[int, np.ndarray]:
    """(stride k, kept rows): every k-th of n rows and the last, at most max_frames (+1 for the last)."""
    if max_frames < 2:
        raise ValueError(f"max_frames must be >= 2, got {max_frames}")
    stride = max(1, math.ceil(n / max_frames))
    rows = np.arange(0, n, stride)
    if n and rows[-1] != n - 1:
        rows = np.append(rows, n - 1)
    return stride, rows


def _numbers(values, decimals: int = 6) -> list:
    """A JSON-able list: rounded floats, None for non-finite values."""
    a = np.round(np.asarray(values, dtype=float), decimals)
    return [float(v) if math.isfinite(v) else None for v in a]


def flat_summary(summary: dict, prefix: str = "") -> dict:
    """The summary with nested mappings flattened ('loop.key'), non-finite floats as None (JSON)."""
    out = {}
    for key, value in summary.items():
        if isinstance(value, dict):
            out.update(flat_summary(value, f"{prefix}{key}."))
        elif isinstance(value, float) and not math.isfinite(value):
            out[f"{prefix}{key}"] = None
        elif isinstance(value, (str, int, float, bool)) or value is None:
            out[f"{prefix}{key}"] = value
        else:
            out[f"{prefix}{key}"] = str(value)
    return out


def view_data(record: RunRecord, info: RunInfo, max_frames: int = DEFAULT_MAX_FRAMES) -> dict:
    """Everything the page draws, as JSON-able data (positions [m], angles never: the geometry is
    computed here, once, by :class:`mechanism.MechanismView`)."""
    n = len(record)
    if n == 0:
        raise ValueError(f"{info.path}: no joint_states sample to show")
    params, params_source = run_parameters(info)
    stride, rows = decimation(n, max_frames)
    view = mech.MechanismView(params)
    inv = np.asarray(info.arrays.inverse_condition, dtype=float)
    inv_source = "supervisor/status"
    if not np.any(np.isfinite(inv)):
        inv, inv_source = inverse_condition_numbers(view.kin, record.joint_position), "joint positions"
    frames = [view.frame(record.joint_position[k], record.sigma[k]) for k in rows]
    modes = sorted({f.working_mode for f in frames})
    pts = [p for f in frames for p in (*f.base, *f.elbows, f.platform)]
    waypoints = info.planned_waypoints or None
    if waypoints:
        pts += [tuple(p) for p in waypoints]
    lo, hi = np.min(pts, axis=0), np.max(pts, axis=0)
    pad = 0.08 * max(hi - lo)
    box = ((float(lo[0] - pad), float(hi[0] + pad)), (float(lo[1] - pad), float(hi[1] + pad)))
    t = record.time_s[rows] - record.time_s[0]
    col = {
        "t": _numbers(t, 9), "sample": [int(k) for k in rows],
        "e1x": [f.elbows[0][0] for f in frames], "e1y": [f.elbows[0][1] for f in frames],
        "e2x": [f.elbows[1][0] for f in frames], "e2y": [f.elbows[1][1] for f in frames],
        "px": [f.platform[0] for f in frames], "py": [f.platform[1] for f in frames],
        "tx": [f.free_direction[0] for f in frames], "ty": [f.free_direction[1] for f in frames],
    }
    for key in ("e1x", "e1y", "e2x", "e2y", "px", "py"):
        col[key] = _numbers(col[key], POSITION_DECIMALS)
    col["tx"], col["ty"] = _numbers(col["tx"]), _numbers(col["ty"])
    col.update({
        "sigma": _numbers([f.sigma for f in frames]), "mode": [f.assembly_mode for f in frames],
        "wm": [modes.index(f.working_mode) for f in frames], "invc": _numbers(inv[rows]),
        "tau1": _numbers(record.command[rows, 0]), "tau2": _numbers(record.command[rows, 1]),
        "app1": _numbers(record.applied_torque[rows, 0]), "app2": _numbers(record.applied_torque[rows, 1]),
    })
    summary = flat_summary(run_summary(record, info, params))
    scenario = run_scenario(info)
    return {
        "title": f"{summary['scenario']} ({summary['controller']}, {summary['mode']})",
        "bag": os.path.basename(info.path), "samples": n, "stride": stride, "frames": len(rows),
        "params_source": params_source, "inverse_condition_source": inv_source,
        "base": [list(b) for b in view.kin.base], "link_length_m": view.kin.l,
        "arrow_links": mech.FREE_DIRECTION_ARROW_LINKS, "box": box,
        "loci": [[_numbers(line[:, 0], POSITION_DECIMALS) + _numbers(line[:, 1], POSITION_DECIMALS)
                  for line in view.locus(m, box, 401)] for m in modes],
        "working_modes": [list(m) for m in modes],
        "waypoints": [list(map(float, p)) for p in waypoints] if waypoints else None,
        "torque_limit_Nm": float(max(params.torque_limit_Nm)), "epsilon": float(scenario.gains.epsilon) if scenario else None,
        "colours": {"mode_pos": mech.MODE_COLOURS[1], "mode_neg": mech.MODE_COLOURS[-1],
                    "platform": mech.PLATFORM_COLOUR, "base_joint": mech.BASE_JOINT_COLOUR,
                    "base_link": mech.BASE_LINK_COLOUR, "locus": mech.LOCUS_COLOUR,
                    "path": mech.PLANNED_PATH_COLOUR, "free": mech.FREE_DIRECTION_COLOUR},
        "summary": summary, "columns": col,
    }


def decimation_note(data: dict) -> str:
    if data["stride"] == 1:
        return f"All {data['samples']} samples of the bag are shown (no decimation)."
    return (f"Decimated for the page by a factor of {data['stride']}: {data['frames']} of the bag's "
            f"{data['samples']} samples are shown (one in {data['stride']}, and the last); the bag is complete.")


def _summary_rows(summary: dict) -> str:
    out = []
    for key, value in summary.items():
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        out.append(f"<tr><th>{html.escape(str(key))}</th><td>{html.escape(text)}</td></tr>")
    return "\n".join(out)


def render_html(data: dict) -> str:
    """The page (no external resource: style, script and data inline)."""
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return (_TEMPLATE.replace("@TITLE@", html.escape(data["title"]))
            .replace("@BAG@", html.escape(data["bag"]))
            .replace("@NOTE@", html.escape(decimation_note(data), quote=False))
            .replace("@SUMMARY@", _summary_rows(data["summary"]))
            .replace("@DATA@", payload))


def write_page(record: RunRecord, info: RunInfo, out: str | os.PathLike,
               max_frames: int = DEFAULT_MAX_FRAMES) -> dict:
    """The page of a bag already read (e.g. by `fivebar analyze`) written to ``out``; returns its data
    (:func:`decimation_note` says how it was decimated)."""
    data = view_data(record, info, max_frames)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_html(data), encoding="utf-8")
    return data


def write_view(bag: str | os.PathLike, out: str | os.PathLike, max_frames: int = DEFAULT_MAX_FRAMES) -> dict:
    """Read ``bag`` (:func:`..bag.reader.read_run`) and write its page to ``out``; returns the page's data."""
    record, info = read_run(bag)
    return write_page(record, info, out, max_frames)


_TEMPLATE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<link rel="icon" href="data:,">
<title>fivebar view: @TITLE@</title>
<style>
body { font: 14px system-ui, sans-serif; margin: 12px; color: #222; background: #fff; }
h1 { font-size: 18px; margin: 0 0 4px 0; }
.note { color: #555; margin: 2px 0 8px 0; }
.row { display: flex; gap: 16px; align-items: flex-start; }
canvas { border: 1px solid #ccc; display: block; }
.controls { display: flex; gap: 10px; align-items: center; margin: 8px 0; }
#slider { width: 520px; }
table { border-collapse: collapse; margin-top: 12px; }
th, td { border: 1px solid #ddd; padding: 2px 8px; text-align: left; font-weight: normal; }
th { color: #555; }
.legend { max-width: 520px; } .legend span { margin-right: 12px; white-space: nowrap; }
</style>
</head>
<body>
<h1>fivebar view: @TITLE@</h1>
<div class="note">bag: @BAG@ &mdash; <span id="note">@NOTE@</span></div>
<div class="controls">
  <button id="play" type="button">play</button>
  <label>speed <select id="speed">
    <option value="0.05">0.05x</option><option value="0.1">0.1x</option><option value="0.25">0.25x</option>
    <option value="0.5">0.5x</option><option value="1" selected>1x</option><option value="2">2x</option>
    <option value="5">5x</option></select></label>
  <input id="slider" type="range" min="0" max="1" step="any" value="0">
  <span id="time">t = 0 s</span>
</div>
<div class="row">
  <div>
    <canvas id="mechanism" width="520" height="470"></canvas>
    <div class="legend" id="legend"></div>
  </div>
  <div>
    <canvas id="trace-torque" width="640" height="170"></canvas>
    <canvas id="trace-sigma" width="640" height="150"></canvas>
    <canvas id="trace-invc" width="640" height="150"></canvas>
  </div>
</div>
<table id="summary"><caption>summary (as <code>fivebar analyze</code>)</caption>
@SUMMARY@
</table>
<script type="application/json" id="fivebar-data">@DATA@</script>
<script>
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("fivebar-data").textContent);
  const C = D.columns, N = C.t.length, T_END = C.t[N - 1], COL = D.colours;
  const slider = document.getElementById("slider"), playBtn = document.getElementById("play");
  const speedSel = document.getElementById("speed"), timeLabel = document.getElementById("time");
  const mech = document.getElementById("mechanism"), mctx = mech.getContext("2d");
  slider.max = String(T_END);
  slider.step = N > 1 ? String(T_END / (N - 1)) : "any";

  // world [m] -> canvas [px], uniform scale, y up
  const bx = D.box[0], by = D.box[1];
  const scale = Math.min(mech.width / (bx[1] - bx[0]), mech.height / (by[1] - by[0]));
  const ox = (mech.width - scale * (bx[1] - bx[0])) / 2, oy = (mech.height - scale * (by[1] - by[0])) / 2;
  const X = (x) => ox + (x - bx[0]) * scale, Y = (y) => mech.height - oy - (y - by[0]) * scale;

  function frameAt(t) {           // the frame nearest to t [s]
    let lo = 0, hi = N - 1;
    while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (C.t[mid] <= t) lo = mid; else hi = mid; }
    return (Math.abs(C.t[hi] - t) < Math.abs(t - C.t[lo])) ? hi : lo;
  }
  function line(ctx, pts, colour, width, dash) {
    ctx.beginPath(); ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.setLineDash(dash || []);
    pts.forEach((p, i) => (i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])));
    ctx.stroke(); ctx.setLineDash([]);
  }
  function disk(ctx, x, y, r, colour) {
    ctx.beginPath(); ctx.fillStyle = colour; ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.fill();
  }

  // ---- static layers of the mechanism view, one per working mode --------------------------------
  const backgrounds = D.working_modes.map((_, w) => {
    const c = document.createElement("canvas"); c.width = mech.width; c.height = mech.height;
    const ctx = c.getContext("2d");
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, c.width, c.height);
    for (const xy of D.loci[w]) {
      const k = xy.length / 2, pts = [];
      for (let i = 0; i < k; i++) pts.push([X(xy[i]), Y(xy[k + i])]);
      line(ctx, pts, COL.locus, 1.5, [6, 4]);
    }
    if (D.waypoints) line(ctx, D.waypoints.map((p) => [X(p[0]), Y(p[1])]), COL.path, 1.5);
    return c;
  });
  document.getElementById("legend").innerHTML =
    '<span style="color:' + COL.locus + '">- - Type 2 locus (working mode)</span>' +
    '<span style="color:' + COL.path + '">&mdash; planned path</span>' +
    '<span style="color:' + COL.mode_pos + '">&#9632; assembly mode +1</span>' +
    '<span style="color:' + COL.mode_neg + '">&#9632; assembly mode &minus;1</span>' +
    '<span style="color:' + COL.free + '">&rarr; t<sub>s</sub> &times; &sigma;</span>';

  function drawMechanism(i) {
    mctx.drawImage(backgrounds[C.wm[i]], 0, 0);
    const trail = [];
    for (let j = 0; j <= i; j++) trail.push([X(C.px[j]), Y(C.py[j])]);
    line(mctx, trail, "#9ecae1", 1);
    const colour = C.mode[i] > 0 ? COL.mode_pos : COL.mode_neg;
    const a11 = [X(D.base[0][0]), Y(D.base[0][1])], a21 = [X(D.base[1][0]), Y(D.base[1][1])];
    const a12 = [X(C.e1x[i]), Y(C.e1y[i])], a22 = [X(C.e2x[i]), Y(C.e2y[i])], p = [X(C.px[i]), Y(C.py[i])];
    line(mctx, [a21, a11], COL.base_link, 4);
    line(mctx, [a11, a12, p, a22, a21], colour, 4);
    disk(mctx, a12[0], a12[1], 5, colour); disk(mctx, a22[0], a22[1], 5, colour);
    const s = C.sigma[i] || 0;
    if (s > 0 && C.tx[i] !== null) {
      const k = s * D.arrow_links * D.link_length_m;
      const tip = [X(C.px[i] + k * C.tx[i]), Y(C.py[i] + k * C.ty[i])];
      line(mctx, [p, tip], COL.free, 3);
      const ang = Math.atan2(tip[1] - p[1], tip[0] - p[0]);
      mctx.beginPath(); mctx.fillStyle = COL.free; mctx.moveTo(tip[0], tip[1]);
      mctx.lineTo(tip[0] - 10 * Math.cos(ang - 0.4), tip[1] - 10 * Math.sin(ang - 0.4));
      mctx.lineTo(tip[0] - 10 * Math.cos(ang + 0.4), tip[1] - 10 * Math.sin(ang + 0.4)); mctx.fill();
    }
    disk(mctx, a11[0], a11[1], 7, COL.base_joint); disk(mctx, a21[0], a21[1], 7, COL.base_joint);
    disk(mctx, p[0], p[1], 7, COL.platform);
  }

  // ---- traces ------------------------------------------------------------------------------------
  function trace(id, title, series, refs) {
    const cv = document.getElementById(id), W = cv.width, H = cv.height, L = 52, R = 10, TOP = 20, B = 22;
    let lo = Infinity, hi = -Infinity;
    for (const s of series) for (const v of C[s.key]) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    for (const r of refs) { lo = Math.min(lo, r.value); hi = Math.max(hi, r.value); }
    if (!isFinite(lo)) { lo = 0; hi = 1; }
    if (hi - lo < 1e-12) { hi += 0.5; lo -= 0.5; }
    const pad = 0.05 * (hi - lo); lo -= pad; hi += pad;
    const tx = (t) => L + (W - L - R) * (T_END > 0 ? t / T_END : 0), ty = (v) => TOP + (H - TOP - B) * (hi - v) / (hi - lo);
    const bg = document.createElement("canvas"); bg.width = W; bg.height = H;
    const ctx = bg.getContext("2d");
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, W, H);
    ctx.strokeStyle = "#999"; ctx.lineWidth = 1; ctx.strokeRect(L, TOP, W - L - R, H - TOP - B);
    ctx.fillStyle = "#222"; ctx.font = "12px sans-serif"; ctx.fillText(title, L, 14);
    ctx.fillStyle = "#555"; ctx.font = "11px sans-serif";
    ctx.fillText(hi.toPrecision(3), 2, TOP + 10); ctx.fillText(lo.toPrecision(3), 2, H - B);
    ctx.fillText("0 s", L, H - 6); ctx.fillText(T_END.toFixed(3) + " s", W - R - 50, H - 6);
    for (const r of refs) {
      line(ctx, [[L, ty(r.value)], [W - R, ty(r.value)]], r.colour, 1, [5, 4]);
      ctx.fillStyle = r.colour; ctx.fillText(r.label, W - R - 70, ty(r.value) - 3);
    }
    let x0 = L + ctx.measureText(title).width + 24;
    for (const s of series) {
      const pts = [];
      for (let i = 0; i < N; i++) if (C[s.key][i] !== null) pts.push([tx(C.t[i]), ty(C[s.key][i])]);
      line(ctx, pts, s.colour, s.width || 1.2, s.dash);
      ctx.fillStyle = s.colour; ctx.fillText(s.label, x0, 14); x0 += ctx.measureText(s.label).width + 14;
    }
    const c2 = cv.getContext("2d");
    return function (t) { c2.drawImage(bg, 0, 0); line(c2, [[tx(t), TOP], [tx(t), H - B]], "#000000", 1); };
  }
  const lim = D.torque_limit_Nm, eps = D.epsilon;
  const traces = [
    trace("trace-torque", "torque [N m]", [
      {key: "tau1", label: "τ1 commanded", colour: "#1f77b4"}, {key: "tau2", label: "τ2 commanded", colour: "#d62728"},
      {key: "app1", label: "τ1 applied", colour: "#7fb2d9", dash: [3, 3]},
      {key: "app2", label: "τ2 applied", colour: "#eb9394", dash: [3, 3]}],
      [{value: lim, label: "+" + lim + " N m", colour: "#555"}, {value: -lim, label: "−" + lim + " N m", colour: "#555"}]),
    trace("trace-sigma", "σ (weight of the VC law)", [{key: "sigma", label: "σ", colour: "#2ca02c"}], []),
    trace("trace-invc", "1/cond(A) (" + D.inverse_condition_source + ")" + (eps === null ? ", ε unknown" : ""),
      [{key: "invc", label: "1/cond(A)", colour: "#9467bd"}],
      eps === null ? [] : [{value: eps, label: "ε = " + eps, colour: "#555"}, {value: 2 * eps, label: "2ε", colour: "#999"}]),
  ];

  // ---- state, slider, playback -------------------------------------------------------------------
  let current = -1, playing = false, clock = 0, lastWall = null;
  function show(t) {
    const i = frameAt(t);
    if (i !== current) { current = i; drawMechanism(i); }
    for (const tr of traces) tr(C.t[i]);
    mech.dataset.frame = String(i); mech.dataset.sample = String(C.sample[i]);
    mech.dataset.timeS = String(C.t[i]);
    mech.dataset.platformXM = String(C.px[i]); mech.dataset.platformYM = String(C.py[i]);
    timeLabel.textContent = "t = " + C.t[i].toFixed(4) + " s (sample " + C.sample[i] + ")";
  }
  function seek(t) { clock = Math.min(Math.max(t, 0), T_END); slider.value = String(clock); show(clock); }
  slider.addEventListener("input", () => { clock = parseFloat(slider.value); show(clock); });
  function tick(now) {
    if (!playing) return;
    if (lastWall !== null) clock += (now - lastWall) / 1000 * parseFloat(speedSel.value);
    lastWall = now;
    if (clock >= T_END) { clock = T_END; playing = false; playBtn.textContent = "play"; }
    slider.value = String(clock); show(clock);
    if (playing) requestAnimationFrame(tick);
  }
  playBtn.addEventListener("click", () => {
    playing = !playing; playBtn.textContent = playing ? "pause" : "play"; lastWall = null;
    if (playing) { if (clock >= T_END) clock = 0; requestAnimationFrame(tick); }
  });
  window.fivebarView = {seek: seek, frameAt: frameAt, data: D,
                        toCanvas: (x, y) => [X(x), Y(y)]};
  seek(0);
  document.body.dataset.ready = "1";
})();
</script>
</body>
</html>
"""
