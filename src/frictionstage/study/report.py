"""The study's report: one self-contained HTML file (inline SVG and a few lines of script),
readable offline.

For every output (final pose, direction, derived outputs, energy residual, solver steps,
wall time) it plots the output against every axis: lines for a grid (one line per
combination of the other axes, or their mean and range when there are many), points for
random and latin-hypercube sampling.  A table gives the correlation of each output with each
numeric axis (for a tolerance study: which tolerance matters).  Then the failed cases with
their messages, the history of runs and the study file.  A large study is plotted from an
evenly spread subset of its cases (the report says how many).
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.study.results import CaseStatus

__all__ = ["write_report", "render_report", "PLOTTED_OUTPUTS"]

#: The outputs plotted, in order (derived outputs come after ``direction_deg``).
PLOTTED_OUTPUTS = (
    "x_m",
    "y_m",
    "theta_rad",
    "direction_deg",
    "energy_residual_J",
    "solver_steps",
    "wall_time_s",
)
#: At most this many cases are plotted (an evenly spread subset of a larger study).
MAX_PLOTTED = 20_000
#: At most this many lines per grid chart; beyond, the mean and range are drawn.
MAX_LINES = 10
#: At most this many failed cases are listed.
MAX_FAILURES = 200

_W, _H = 330, 230
_ML, _MR, _MT, _MB = 62, 12, 12, 44
_COLORS = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
    "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
)  # fmt: skip


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _fmt(v: float) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    if v == 0:
        return "0"
    a = abs(v)
    if 1e-3 <= a < 1e5:
        return f"{v:.4g}"
    return f"{v:.3e}".replace("e-0", "e-").replace("e+0", "e")


def _tick(v: float) -> str:
    text = f"{v:.6g}"
    if "e" in text:
        mant, exp = text.split("e")
        text = f"{mant}e{int(exp)}"
    return text


def _nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return []
    if hi <= lo:
        span = abs(lo) * 0.01 or 1.0
        lo, hi = lo - span, hi + span
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step) * step
    ticks = []
    t = first
    while t <= hi + step * 1e-9 and len(ticks) < 20:
        ticks.append(0.0 if abs(t) < step * 1e-9 else t)
        t += step
    return ticks


class _Frame:
    """An SVG chart's coordinate frame."""

    def __init__(self, xlo: float, xhi: float, ylo: float, yhi: float) -> None:
        if not xhi > xlo:
            pad = abs(xlo) * 0.05 or 1.0
            xlo, xhi = xlo - pad, xhi + pad
        if not (yhi - ylo) > 1e-9 * max(abs(ylo), abs(yhi)):
            # constant but for rounding: centre it rather than plot the rounding
            mid = 0.5 * (ylo + yhi)
            pad = abs(mid) * 0.01 or 1.0
            ylo, yhi = mid - pad, mid + pad
        ypad = 0.05 * (yhi - ylo)
        self.xlo, self.xhi, self.ylo, self.yhi = xlo, xhi, ylo - ypad, yhi + ypad

    def x(self, v: np.ndarray | float) -> np.ndarray | float:
        return _ML + (np.asarray(v) - self.xlo) / (self.xhi - self.xlo) * (_W - _ML - _MR)

    def y(self, v: np.ndarray | float) -> np.ndarray | float:
        return _H - _MB - (np.asarray(v) - self.ylo) / (self.yhi - self.ylo) * (_H - _MT - _MB)


def _axes_svg(
    frame: _Frame, xlabel: str, ylabel: str, xticks: Sequence[tuple[float, str]] | None
) -> list[str]:
    parts = [
        f'<rect x="{_ML}" y="{_MT}" width="{_W - _ML - _MR}" height="{_H - _MT - _MB}" '
        'fill="#fff" stroke="#999"/>'
    ]
    if xticks is None:
        xticks = [(t, _tick(t)) for t in _nice_ticks(frame.xlo, frame.xhi, 4)]
    for v, text in xticks:
        if not frame.xlo <= v <= frame.xhi:
            continue
        px = float(frame.x(v))
        parts.append(
            f'<line x1="{px:.1f}" y1="{_H - _MB}" x2="{px:.1f}" y2="{_H - _MB + 4}" stroke="#666"/>'
            f'<text x="{px:.1f}" y="{_H - _MB + 15}" text-anchor="middle">{_e(text)}</text>'
        )
    for v in _nice_ticks(frame.ylo, frame.yhi, 4):
        if not frame.ylo <= v <= frame.yhi:
            continue
        py = float(frame.y(v))
        parts.append(
            f'<line x1="{_ML}" y1="{py:.1f}" x2="{_W - _MR}" y2="{py:.1f}" stroke="#eee"/>'
            f'<text x="{_ML - 4}" y="{py + 3:.1f}" text-anchor="end">{_e(_tick(v))}</text>'
        )
    parts.append(
        f'<text x="{(_ML + _W - _MR) / 2:.0f}" y="{_H - 8}" text-anchor="middle" '
        f'class="label">{_e(xlabel)}</text>'
        f'<text transform="translate(12 {(_MT + _H - _MB) / 2:.0f}) rotate(-90)" '
        f'text-anchor="middle" class="label">{_e(ylabel)}</text>'
    )
    return parts


def _dots(px: np.ndarray, py: np.ndarray, color: str, width: float = 4.0) -> str:
    # One path of zero-length segments with round caps: a point each, in few bytes.
    d = "".join(f"M{x:.1f} {y:.1f}h0" for x, y in zip(px, py, strict=True))
    return (
        f'<path d="{d}" stroke="{color}" stroke-width="{width}" stroke-linecap="round" '
        'fill="none" opacity="0.75"/>'
    )


def _chart(
    xs: np.ndarray,
    ys: np.ndarray,
    groups: np.ndarray | None,
    group_labels: list[str],
    *,
    xlabel: str,
    ylabel: str,
    categories: list[str] | None,
    lines: bool,
) -> str:
    ok = np.isfinite(ys) & np.isfinite(xs)
    if not ok.any():
        return (
            f'<svg class="chart" width="{_W}" height="{_H}" viewBox="0 0 {_W} {_H}" role="img">'
            f'<text x="{_W / 2}" y="{_H / 2}" text-anchor="middle">no finished cases with a '
            f"value</text></svg>"
        )
    xlo, xhi = float(xs[ok].min()), float(xs[ok].max())
    if categories is not None:
        xlo, xhi = -0.5, len(categories) - 0.5
    frame = _Frame(xlo, xhi, float(ys[ok].min()), float(ys[ok].max()))
    xticks = None
    if categories is not None:
        xticks = [(float(i), c if len(c) <= 14 else c[:13] + "…") for i, c in enumerate(categories)]
    parts = [
        f'<svg class="chart" width="{_W}" height="{_H}" viewBox="0 0 {_W} {_H}" role="img" '
        f'aria-label="{_e(ylabel)} against {_e(xlabel)}">',
        *_axes_svg(frame, xlabel, ylabel, xticks),
    ]
    if not lines or groups is None:
        parts.append(_dots(frame.x(xs[ok]), frame.y(ys[ok]), _COLORS[0], 4.0))
    else:
        keys = list(dict.fromkeys(groups[ok].tolist()))
        if len(keys) <= MAX_LINES:
            for k, key in enumerate(keys):
                sel = ok & (groups == key)
                order = np.argsort(xs[sel], kind="stable")
                px, py = frame.x(xs[sel][order]), frame.y(ys[sel][order])
                color = _COLORS[k % len(_COLORS)]
                pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(px, py, strict=True))
                title = _e(group_labels[key]) if key < len(group_labels) else ""
                parts.append(
                    f'<g><title>{title}</title><polyline points="{pts}" fill="none" '
                    f'stroke="{color}" stroke-width="1.6"/>{_dots(px, py, color, 5.0)}</g>'
                )
        else:
            ux = np.unique(xs[ok])
            mean = np.array([np.mean(ys[ok & (xs == u)]) for u in ux])
            low = np.array([np.min(ys[ok & (xs == u)]) for u in ux])
            high = np.array([np.max(ys[ok & (xs == u)]) for u in ux])
            band = [f"{frame.x(a):.1f},{frame.y(b):.1f}" for a, b in zip(ux, high, strict=True)]
            band += [
                f"{frame.x(a):.1f},{frame.y(b):.1f}"
                for a, b in zip(ux[::-1], low[::-1], strict=True)
            ]
            pts = " ".join(
                f"{frame.x(a):.1f},{frame.y(b):.1f}" for a, b in zip(ux, mean, strict=True)
            )
            parts.append(
                f"<g><title>mean and range over {len(keys)} combinations of the other axes"
                f'</title><polygon points="{" ".join(band)}" fill="{_COLORS[0]}" '
                f'opacity="0.2"/><polyline points="{pts}" fill="none" stroke="{_COLORS[0]}" '
                'stroke-width="1.8"/></g>'
            )
    parts.append("</svg>")
    return "".join(parts)


def _legend(group_labels: list[str], n_groups: int) -> str:
    if n_groups <= 1 or n_groups > MAX_LINES:
        if n_groups > MAX_LINES:
            return (
                f'<p class="note">Lines: the mean (band: the range) over the {n_groups} '
                "combinations of the other axes.</p>"
            )
        return ""
    items = "".join(
        f'<span class="key"><span class="swatch" style="background:{_COLORS[k % 10]}"></span>'
        f"{_e(lbl)}</span>"
        for k, lbl in enumerate(group_labels[:n_groups])
    )
    return f'<p class="legend">{items}</p>'


def _subset(n: int) -> np.ndarray:
    if n <= MAX_PLOTTED:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, MAX_PLOTTED).round().astype(np.int64))


def _as_text(values: np.ndarray) -> np.ndarray:
    return np.asarray([str(v) for v in values.tolist()], dtype=object)


def render_report(store: str | Path) -> str:
    """The report of the store at ``store``, as HTML text."""
    import xarray as xr

    from frictionstage.study.store import STUDY_FILE, read_study_json

    store = Path(store)
    info = read_study_json(store) or {}
    ds = xr.open_zarr(store, chunks=None)
    n = int(ds.sizes["case"])
    idx = _subset(n)
    axes: list[str] = [a for a in info.get("axes", ds.attrs.get("axes", [])) if a in ds]
    outputs_info: dict[str, dict] = info.get("outputs", {})
    derived = [name for name in outputs_info if name in ds and name not in _BUILTIN_NAMES]
    plotted = [*PLOTTED_OUTPUTS[:4], *derived, *PLOTTED_OUTPUTS[4:]]
    plotted = [p for p in plotted if p in ds]
    sub = (ds.isel(case=idx) if len(idx) < n else ds).load()
    status = np.asarray(sub["status"].values, dtype=int)
    ok = status == CaseStatus.OK
    all_status = np.asarray(ds["status"].values, dtype=int)
    sampling = info.get("sampling", ds.attrs.get("sampling", "grid"))
    lines = sampling == "grid"

    # axis values: numbers, or categories placed at 0..k-1
    axis_x: dict[str, np.ndarray] = {}
    axis_cats: dict[str, list[str] | None] = {}
    axis_text = {a: _as_text(sub[a].values) for a in axes}
    for a in axes:
        vals = sub[a].values
        if np.issubdtype(vals.dtype, np.number):
            axis_x[a] = np.asarray(vals, dtype=float)
            axis_cats[a] = None
        else:
            text = _as_text(vals)
            cats = list(dict.fromkeys(text.tolist()))
            axis_x[a] = np.asarray([cats.index(t) for t in text], dtype=float)
            axis_cats[a] = cats

    sections = []
    for out in plotted:
        y = np.asarray(sub[out].values, dtype=float)
        if out in ("solver_steps",):
            y = np.where(y < 0, np.nan, y)
        y = np.where(ok, y, np.nan)
        units = sub[out].attrs.get("units", "")
        ylabel = f"{out} [{units}]" if units else out
        charts = []
        for a in axes:
            others = [b for b in axes if b != a]
            groups = None
            labels: list[str] = []
            if lines and others:
                keys = list(zip(*(axis_text[b].tolist() for b in others), strict=True))
                uniq = list(dict.fromkeys(keys))
                lookup = {k: j for j, k in enumerate(uniq)}
                groups = np.asarray([lookup[k] for k in keys])
                labels = [
                    ", ".join(f"{b} = {v}" for b, v in zip(others, k, strict=True)) for k in uniq
                ]
            elif lines:
                groups = np.zeros(len(idx), dtype=int)
                labels = [""]
            aunits = sub[a].attrs.get("units", "")
            xlabel = f"{a} [{aunits}]" if aunits else a
            svg = _chart(
                axis_x[a], y, groups, labels, xlabel=xlabel, ylabel=ylabel,
                categories=axis_cats[a], lines=lines,
            )  # fmt: skip
            legend = _legend(labels, len(labels)) if groups is not None else ""
            charts.append(
                f'<figure data-axis="{_e(a)}">{svg}<figcaption>{_e(out)} against '
                f"<b>{_e(a)}</b></figcaption>{legend}</figure>"
            )
        long_name = sub[out].attrs.get("long_name", "")
        finite = y[np.isfinite(y)]
        stats = ""
        if finite.size:
            stats = (
                f" &middot; mean {_e(_fmt(float(finite.mean())))}, std "
                f"{_e(_fmt(float(finite.std())))}, range {_e(_fmt(float(finite.min())))} to "
                f"{_e(_fmt(float(finite.max())))}"
            )
        sections.append(
            f'<section class="output" data-output="{_e(out)}"><h3>{_e(out)}'
            f'<span class="units">{_e(units)}</span></h3><p class="note">{_e(long_name)}'
            f'{stats}</p><div class="charts">{"".join(charts)}</div></section>'
        )

    corr = _correlations(sub, plotted, axes, axis_cats, ok)
    failures = _failures(ds, axes, all_status)
    title = info.get("title") or ds.attrs.get("title") or "frictionstage study"
    counts = {
        "total": n,
        "ok": int(np.count_nonzero(all_status == CaseStatus.OK)),
        "failed": int(np.count_nonzero(all_status > 0)),
        "pending": int(np.count_nonzero(all_status == CaseStatus.PENDING)),
    }
    study_text = ""
    if (store / STUDY_FILE).is_file():
        study_text = (store / STUDY_FILE).read_text(encoding="utf-8")
    runs = info.get("runs", [])
    subset_note = (
        f"<p class='note'>Plotted: {len(idx)} of the {n} cases, evenly spread.</p>"
        if len(idx) < n
        else ""
    )
    options = "".join(f'<option value="{_e(o)}">{_e(o)}</option>' for o in plotted)
    axis_list = ", ".join(f"<code>{_e(a)}</code>" for a in axes) or "(none)"
    body = f"""
<h1>{_e(title)}</h1>
<p class="note">Store <code>{_e(store)}</code> &middot; {_e(sampling)} sampling &middot;
frictionstage {_e(info.get("version", ""))}</p>
<table class="counts"><tr><th>cases</th><th>finished</th><th>failed</th><th>pending</th></tr>
<tr><td>{counts["total"]}</td><td>{counts["ok"]}</td><td>{counts["failed"]}</td>
<td>{counts["pending"]}</td></tr></table>
<p>Axes: {axis_list}</p>
<h2>Outputs against the axes</h2>
<p><label>Show <select id="pick"><option value="">all outputs</option>{options}</select></label>
<span id="shown" class="note"></span></p>
{subset_note}
{"".join(sections)}
{corr}
<h2 id="failures">Failed cases ({counts["failed"]})</h2>
{failures}
<h2>Runs</h2>
{_runs_table(runs)}
<h2>Study file</h2>
<pre class="study">{_e(study_text)}</pre>
"""
    return _PAGE.format(title=_e(title), body=body, script=_SCRIPT, data=json.dumps(counts))


_BUILTIN_NAMES = {
    "x_m", "y_m", "theta_rad", "vx_m_s", "vy_m_s", "omega_rad_s", "direction_deg",
    "contact_periods", "energy_residual_J", "unexplained_energy_residual_J", "input_work_J",
    "solver_steps", "rejected_steps", "rhs_evaluations", "contact_events",
    "free_flight_phases", "wall_time_s", "attempts", "status", "error",
}  # fmt: skip


def _correlations(sub, plotted, axes, axis_cats, ok) -> str:
    numeric = [a for a in axes if axis_cats[a] is None]
    if not numeric or ok.sum() < 3:
        return ""
    head = "".join(f"<th>{_e(a)}</th>" for a in numeric)
    rows = []
    for out in plotted:
        y = np.asarray(sub[out].values, dtype=float)
        cells = []
        for a in numeric:
            x = np.asarray(sub[a].values, dtype=float)
            sel = ok & np.isfinite(x) & np.isfinite(y)
            r = math.nan
            if sel.sum() >= 3 and np.std(x[sel]) > 0 and np.std(y[sel]) > 0:
                r = float(np.corrcoef(x[sel], y[sel])[0, 1])
            shade = "" if not math.isfinite(r) else f"rgba(31,119,180,{abs(r) * 0.6:.2f})"
            text = f"{r:+.2f}" if math.isfinite(r) else "-"
            cells.append(f'<td style="background:{shade}">{text}</td>')
        rows.append(f"<tr><th>{_e(out)}</th>{''.join(cells)}</tr>")
    return (
        "<h2>Correlation of each output with each axis</h2><p class='note'>Pearson's r over "
        "the finished cases: near &plusmn;1, the axis sets the output; near 0, it does not "
        "(on its own, linearly).</p>"
        f'<div class="wide"><table class="corr"><tr><th></th>{head}</tr>{"".join(rows)}'
        "</table></div>"
    )


def _failures(ds, axes, status) -> str:
    bad = np.flatnonzero(status > 0)
    if not bad.size:
        return "<p>None.</p>"
    shown = bad[:MAX_FAILURES]
    sub = ds.isel(case=shown)
    err = sub["error"].values
    head = "".join(f"<th>{_e(a)}</th>" for a in axes)
    rows = []
    for k, i in enumerate(shown):
        code = CaseStatus(int(status[i]))
        vals = "".join(f"<td>{_e(_cell(sub[a].values[k]))}</td>" for a in axes)
        rows.append(
            f"<tr><td>{int(i)}</td>{vals}<td>{_e(code.name.lower())}</td>"
            f'<td class="err">{_e(err[k])}</td></tr>'
        )
    more = f"<p class='note'>and {bad.size - shown.size} more.</p>" if bad.size > shown.size else ""
    return (
        f'<div class="wide"><table class="fail"><tr><th>case</th>{head}<th>status</th>'
        f"<th>error</th></tr>{''.join(rows)}</table></div>{more}"
    )


def _cell(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return _fmt(float(v))
    return str(v)


def _runs_table(runs: list[dict]) -> str:
    if not runs:
        return "<p>None yet.</p>"
    rows = "".join(
        f"<tr><td>{_e(r.get('started', ''))}</td><td>{_e(r.get('scheduler', ''))}</td>"
        f"<td>{_e(r.get('computed', ''))}</td><td>{_e(r.get('reused', ''))}</td>"
        f"<td>{_e(r.get('failed', ''))}</td><td>{_e(r.get('retried', ''))}</td>"
        f"<td>{_e(r.get('wall_time_s', ''))}</td><td>{_e(r.get('state', ''))}</td></tr>"
        for r in runs
    )
    return (
        "<table><tr><th>started (UTC)</th><th>scheduler</th><th>computed</th><th>reused</th>"
        f"<th>failed</th><th>retried</th><th>wall time [s]</th><th>state</th></tr>{rows}</table>"
    )


_SCRIPT = """
(function () {
  var pick = document.getElementById("pick");
  var shown = document.getElementById("shown");
  var sections = document.querySelectorAll("section.output");
  function update() {
    var want = pick.value, n = 0;
    for (var i = 0; i < sections.length; i++) {
      var on = !want || sections[i].getAttribute("data-output") === want;
      sections[i].style.display = on ? "" : "none";
      if (on) n++;
    }
    shown.textContent = n + " of " + sections.length + " outputs shown";
  }
  pick.addEventListener("change", update);
  update();
})();
"""

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 1.5em; color: #222; max-width: 1500px; }}
h3 {{ margin-bottom: 0.1em; }} .units {{ color: #777; font-weight: normal; margin-left: 0.5em; }}
.note {{ color: #666; font-size: 0.9em; margin-top: 0.2em; }}
.charts {{ display: flex; flex-wrap: wrap; gap: 0.6em; }}
figure {{ margin: 0; max-width: 340px; }} figcaption {{ font-size: 0.85em; color: #444; }}
svg.chart text {{ font-size: 10px; fill: #333; }} svg.chart text.label {{ font-size: 11px; }}
table {{ border-collapse: collapse; font-size: 0.9em; }}
td, th {{ border: 1px solid #ccc; padding: 2px 6px; text-align: right; }}
td.err {{ text-align: left; }} .wide {{ overflow-x: auto; }}
pre.study {{ background: #f6f6f6; padding: 0.8em; overflow-x: auto; }}
.legend {{ font-size: 0.8em; margin: 0.2em 0; }}
.key {{ display: block; overflow-wrap: anywhere; }}
.swatch {{ display: inline-block; width: 10px; height: 10px; margin-right: 3px; }}
</style></head>
<body data-counts='{data}'>
{body}
<script>{script}</script>
</body></html>
"""


def write_report(store: str | Path) -> Path:
    """Write ``report.html`` into the store (atomically) and return its path."""
    import os

    from frictionstage.study.store import REPORT_FILE

    store = Path(store)
    text = render_report(store)
    path = store / REPORT_FILE
    tmp = store / f".frictionstage-tmp-{os.getpid()}-{REPORT_FILE}"
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path
