"""The HTML report: one self-contained page of interactive plots.

The page carries everything it shows: its CSS, the plotting library
(uPlot, MIT licence, vendored in ``epslog/batch/vendor/`` with its licence)
and each plot's data as JSON, inline; it fetches nothing when opened.

Layout: the summary table first, then one section per log, collapsed when
the log passed (``<details>``), open when it failed or could not be
processed.  Per quantity, two plots over the evaluation window: the estimate
against its reference, and the error with the tolerance band shaded.  The
plots of one log share their x axis: a zoom (drag a box; the mouse wheel
zooms about the cursor), a pan (shift and drag) or a reset (double-click)
in one applies to every plot of the log, and the cursor's values show in
the legend under each plot.  Segments (``--segment``) and hands-off windows
(``--hands-off``) are shaded on the time axis.  Plots are as wide as the
window and follow it when it is resized.
"""

from __future__ import annotations

import html
import json
import math
from functools import cache
from importlib.resources import files

import numpy as np

from ..quantities import UNITS

#: The colours of the plots: reference, estimate, error, band, segments, hands-off windows.
COLOURS = {"reference": "#e08a1e", "estimate": "#1f5fbf", "error": "#b22222", "band": "rgba(120,120,120,0.18)",
           "segment": "rgba(31,95,191,0.07)", "hands_off": "rgba(34,139,34,0.10)"}  # fmt: skip

_CSS = """
body{font-family:sans-serif;margin:1.5em;color:#222;max-width:none}
table{border-collapse:collapse;margin:.5em 0}
td,th{border:1px solid #ccc;padding:.25em .5em;text-align:right}
td:first-child,th:first-child{text-align:left}
.passed{color:#176317}.failed{color:#b00}.error{color:#b00;font-weight:bold}
code{background:#f4f4f4;padding:0 .2em}
details.log{margin-top:1.2em;border-top:1px solid #ddd;padding-top:.4em}
details.log>summary{cursor:pointer;font-size:1.25em;font-weight:bold}
.plot{width:100%;margin:.6em 0 1.4em 0}
.plot .title{font-weight:bold;margin-bottom:.2em;overflow-wrap:anywhere}
.hint{color:#666;font-size:.9em}
"""

#: Builds each plot from its JSON, links the x axes of one log's plots, adds wheel zoom and shift-drag pan.
_SCRIPT = r"""
(function(){
  const groups = {}, busy = {};
  function shade(regions) {
    return (u) => {
      const ctx = u.ctx, top = u.bbox.top, height = u.bbox.height;
      for (const r of regions) {
        const a = u.valToPos(r[0], "x", true), b = u.valToPos(r[1], "x", true);
        ctx.fillStyle = r[2];
        ctx.fillRect(Math.min(a, b), top, Math.abs(b - a), height);
      }
    };
  }
  function setAll(group, min, max, from) {
    for (const u of groups[group]) {
      if (u !== from) u.setScale("x", {min: min, max: max});
    }
  }
  function build(holder, spec) {
    const series = [{label: "time [s]", value: (u, v) => v == null ? "-" : v.toFixed(4)}];
    for (const s of spec.series) {
      series.push({label: s.label, stroke: s.color, width: s.width, fill: s.fill || undefined,
                   value: (u, v) => v == null ? "-" : v.toPrecision(5)});
    }
    const opts = {
      width: Math.max(320, holder.clientWidth), height: spec.height,
      scales: {x: {time: false}, y: spec.ymin == null ? {} :
               {range: (u, lo, hi) => [spec.ymin, hi > spec.ymin ? hi * 1.1 : spec.ymin + 1]}},
      axes: [{label: "time [s]"}, {label: spec.ylabel, size: 70, space: 20}],  // a tick every 20 px or more
      series: series,
      bands: spec.bands || [],
      cursor: {sync: {key: spec.group}, drag: {x: true, y: false}, y: false},  // no horizontal line: the
      // other plots of the log would draw it at the same height, which is no value of theirs
      legend: {live: true},
      hooks: {
        drawClear: [shade(spec.regions)],
        setScale: [(u, key) => {
          if (key !== "x" || busy[spec.group]) return;  // one pass over the log's other plots
          busy[spec.group] = true;
          setAll(spec.group, u.scales.x.min, u.scales.x.max, u);
          busy[spec.group] = false;
        }],
      },
    };
    const u = new uPlot(opts, [spec.x, ...spec.series.map(s => s.values)], holder);
    (groups[spec.group] = groups[spec.group] || []).push(u);
    const over = u.over;
    over.addEventListener("wheel", (e) => {
      e.preventDefault();
      const x = u.posToVal(e.offsetX, "x"), f = e.deltaY < 0 ? 0.8 : 1.25;
      const min = x - (x - u.scales.x.min) * f, max = x + (u.scales.x.max - x) * f;
      u.setScale("x", {min: min, max: max});
    }, {passive: false});
    over.addEventListener("mousedown", (e) => {
      if (!e.shiftKey) return;
      e.stopPropagation(); e.preventDefault();
      const x0 = e.clientX, min0 = u.scales.x.min, max0 = u.scales.x.max;
      const per = (max0 - min0) / u.bbox.width * devicePixelRatio;
      const move = (m) => { const d = (m.clientX - x0) * per; u.setScale("x", {min: min0 - d, max: max0 - d}); };
      const up = () => { document.removeEventListener("mousemove", move); document.removeEventListener("mouseup", up); };
      document.addEventListener("mousemove", move);
      document.addEventListener("mouseup", up);
    }, true);
    over.addEventListener("dblclick", () => setAll(spec.group, spec.x[0], spec.x[spec.x.length - 1], null));
    new ResizeObserver(() => u.setSize({width: Math.max(320, holder.clientWidth), height: spec.height}))
      .observe(holder);
  }
  function init(details) {
    for (const holder of details.querySelectorAll(".plot[data-pending]")) {
      holder.removeAttribute("data-pending");
      build(holder, JSON.parse(holder.querySelector("script").textContent));
    }
  }
  for (const d of document.querySelectorAll("details.log")) {
    if (d.open) init(d);
    d.addEventListener("toggle", () => { if (d.open) init(d); });
  }
  function openTarget() {  // a link from the summary table opens the log's section
    const d = location.hash && document.getElementById(location.hash.slice(1));
    if (d && d.tagName === "DETAILS") d.open = true;
  }
  window.addEventListener("hashchange", openTarget);
  openTarget();
})();
"""


@cache
def _vendored(name: str) -> str:
    return files("epslog.batch").joinpath("vendor").joinpath(name).read_text(encoding="utf-8")


def head(title: str, extra_css: str = "") -> str:
    """The page's head: its title, the CSS and the plotting library, inline."""
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{_vendored('uPlot.min.css')}\n{_CSS}{extra_css}</style>",
        f"<script>{_vendored('uPlot.iife.min.js')}</script>",
        "</head><body>",
    ])  # fmt: skip


def tail() -> str:
    """The end of the page: the script that draws every plot of an open section."""
    return f"<noscript><p>The plots need JavaScript.</p></noscript><script>{_SCRIPT}</script></body></html>"


def _numbers(values: np.ndarray, digits: int = 7) -> list[float | None]:
    """``values`` as JSON numbers of ``digits`` significant digits, ``None`` (a gap) for a non-finite one."""
    out: list[float | None] = []
    for v in np.asarray(values, dtype=np.float64).tolist():
        out.append(float(f"{v:.{digits}g}") if math.isfinite(v) else None)
    return out


def _plot(spec: dict) -> str:
    """A plot's holder: its title, and its data as JSON for the page's script (``</`` escaped)."""
    data = json.dumps(spec, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return (f'<div class="plot" data-pending><div class="title">{html.escape(spec["title"])}</div>'
            f'<script type="application/json">{data}</script></div>')  # fmt: skip


def quantity_plots(q: str, trace, result, *, group: str, regions: list[list]) -> str:
    """The two plots of quantity ``q``: estimate against reference, and the error with its band shaded.

    ``trace`` is the quantity's :class:`~epslog.validation.result.Trace` (decimated min/max per bucket, so
    the error plot spans exactly the table's ``max_abs``); ``regions`` the ``[start, end, colour]`` spans
    shaded on the time axis; ``group`` the log's plots, whose x axes are linked.
    """
    source = result.references.get(q, "reference")
    m = result.quantities[q]
    unit = UNITS[q]
    x = _numbers(trace.time, 10)
    signals = {
        "title": f"{q}: estimate against {source}", "ylabel": f"{q} [{unit}]", "height": 260, "group": group,
        "x": x, "regions": regions, "series": [
            {"label": f"reference: {source}", "color": COLOURS["reference"], "width": 2.2,
             "values": _numbers(trace.reference)},
            {"label": "estimate", "color": COLOURS["estimate"], "width": 1.2, "values": _numbers(trace.estimate)},
        ],
    }  # fmt: skip
    band = float(m.band)
    ones = np.ones_like(trace.time)
    error = {
        "title": f"{q}: error, estimate - reference (max |error| {m.max_abs:.4g} {unit}, band +-{band:.4g} {unit})",
        "ylabel": f"error [{unit}]", "height": 200, "group": group, "x": x, "regions": regions,
        "series": [
            {"label": "error", "color": COLOURS["error"], "width": 1.0, "values": _numbers(trace.estimate - trace.reference)},
            {"label": "band +", "color": "#888", "width": 0.8, "values": _numbers(band * ones)},
            {"label": "band -", "color": "#888", "width": 0.8, "values": _numbers(-band * ones)},
        ],
        "bands": [{"series": [2, 3], "fill": COLOURS["band"]}],
    }  # fmt: skip
    return _plot(signals) + "\n" + _plot(error)


#: The plots of the inputs and the adaptive gain: title, y label, the signals (name, label, colour) in each.
_SIGNAL_PLOTS = (
    ("inputs: y1, the steering-wheel velocity", "y1 [rad/s]", (("wheel_velocity", "y1 wheel velocity", "#555"),)),
    ("inputs: y2, the torsion-bar torque, and T_m, the motor torque", "torque [Nm]",
     (("torsion_bar_torque", "y2 torsion-bar torque", "#6a3d9a"), ("motor_torque", "T_m motor torque", "#2a9d8f"))),
    ("adaptive gain k5 of observer C [rad^(1/2)/s^(3/2)] (from 0)", "k5", (("kappa5", "k5", "#8c564b"),)),
)  # fmt: skip


def signal_plots(result, *, group: str, regions: list[list]) -> str:
    """The plots of what the observers were fed (y1; y2 and T_m) and of the adaptive gain k5 (from 0, so that its
    drift near the lower bound does not read as activity), where the result holds them."""
    out = []
    for title, ylabel, names in _SIGNAL_PLOTS:
        present = [(n, label, colour) for n, label, colour in names if n in result.signals]
        if not present:
            continue
        t = result.signals[present[0][0]][0]
        spec = {"title": title, "ylabel": ylabel, "height": 220, "group": group, "x": _numbers(t, 10),
                "regions": regions, "series": [{"label": label, "color": colour, "width": 1.0,
                                                "values": _numbers(result.signals[n][1])} for n, label, colour in present]}
        if present[0][0] == "kappa5":
            spec["ymin"] = 0.0
        out.append(_plot(spec))
    return "\n".join(out)


def regions_of(result, log: str) -> list[list]:
    """The spans shaded in a log's plots: its segments and the hands-off windows that apply to it."""
    out: list[list] = []
    for seg in (result.segments or {}).values():
        a, b = seg.window
        out.append([float(a), float(b), COLOURS["segment"]])
    sensors = getattr(result.settings, "sensors", None)
    for w in getattr(sensors, "hands_off", ()) or ():
        if w.applies_to(log):
            out.append([float(w.start), float(w.end), COLOURS["hands_off"]])
    return out


def legend_note() -> str:
    """What the shading and the gestures mean, once under the summary."""
    return ('<p class="hint">Plots: drag a box to zoom in time, the mouse wheel zooms about the cursor, shift and '
            "drag pans, a double-click shows the whole window; the plots of one log follow each other. Shaded: "
            "the error band (grey), segments (blue), hands-off windows (green).</p>")  # fmt: skip


__all__ = ["COLOURS", "head", "legend_note", "quantity_plots", "regions_of", "signal_plots", "tail"]
