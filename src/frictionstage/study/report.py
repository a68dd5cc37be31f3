"""The study's report: one self-contained HTML file (inline SVG and a few lines of script),
readable offline, physics first.

1. The counts, and the failures summarised by their first lines.
2. The physics: mean speed, step per cycle, resultant displacement and its direction,
   rotation per cycle, peak contact force and peak element voltage, then the final pose and
   any derived outputs, each in an engineering unit chosen for its size (nm, µm, mm/s, µrad,
   N, V).  A grid of two axes (or more, with few combinations of the rest) gets a heat map
   per output; every grid gets lines against each axis (one per combination of the other
   axes, or their mean and range when there are many); a sampled study gets a scatter
   matrix of its axes and outputs, and points against each axis.  Failed cases are marked
   where they would be (a red cross; hover shows the full error, a click goes to the case in
   the table), and hovering a point or a cell shows its values.
3. The outputs that do not vary beyond rounding (relative to their own size, or below what
   the quantity can resolve, such as a rotation of 1e-19 rad) are listed as constant, and
   are neither plotted nor correlated.
4. The correlation of each varying output with each numeric axis.
5. The solver diagnostics (energy balance, steps, events, wall time), the failed cases with
   their full messages, the history of runs and the study file.

A large study is plotted from an evenly spread subset of its cases (the report says how many).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.quantities import with_current_names
from frictionstage.study.reportsvg import (  # the units, ticks and SVG primitives
    _COLORS,
    _H,
    _MB,
    _W,
    RESOLUTION,
    Unit,
    _axes_svg,
    _cross,
    _dots,
    _e,
    _empty,
    _Frame,
    _histogram,
    _legend,
    _num,
    _pearson,
    _scale,
    _short,
    _viridis,
    display_unit,
)
from frictionstage.study.reporttables import (  # the tables of the report
    DIAGNOSTIC_OUTPUTS,
    _as_text,
    _constants,
    _correlations,
    _diagnostics,
    _failures,
    _reasons_html,
    _runs_table,
    _stats,
    _summary_table,
)
from frictionstage.study.results import CaseStatus

__all__ = ["write_report", "render_report", "PHYSICS_OUTPUTS", "DIAGNOSTIC_OUTPUTS"]

#: The physics outputs, in the order of the report, with their readable names (derived
#: outputs follow them).
PHYSICS_OUTPUTS: dict[str, str] = {
    "speed_m_s": "mean speed",
    "per_cycle_step_m": "step per cycle",
    "displacement_m": "resultant displacement",
    "direction_deg": "direction of motion",
    "per_cycle_rotation_rad": "rotation per cycle",
    "peak_contact_force_N": "peak contact force (largest actuator)",
    "peak_element_voltage_V": "peak element voltage",
    "x_m": "final x",
    "y_m": "final y",
    "theta_rad": "final rotation",
}
#: The outputs of a sampled study's scatter matrix (beside the axes and derived outputs).
MATRIX_OUTPUTS = (
    "speed_m_s", "direction_deg", "per_cycle_rotation_rad", "peak_contact_force_N",
    "peak_element_voltage_V",
)  # fmt: skip
#: At most this many cases are plotted (an evenly spread subset of a larger study).
MAX_PLOTTED = 20_000
#: Up to this many plotted cases, every point carries its values for hovering.
MAX_HOVER = 1_500
#: At most this many lines per grid chart; beyond, the mean and range are drawn.
MAX_LINES = 10
#: At most this many heat maps per output (one per combination of the other axes).
MAX_PANELS = 6
#: At most this many cells per heat map (a finer grid gets its lines only).
MAX_HEAT_CELLS = 20_000
#: At most this many variables in a scatter matrix.
MAX_MATRIX = 7
#: An output whose spread is below this fraction of its magnitude is constant (rounding).
RELATIVE_ROUNDING = 1e-9


# ---------------------------------------------------------------------------- the data
@dataclass
class _Axis:
    name: str
    x: np.ndarray  # display values, or category positions 0..k-1
    text: np.ndarray  # each case's value as shown ("10 µm", "lugre")
    categories: list[str] | None
    unit: Unit

    @property
    def label(self) -> str:
        return f"{self.name} [{self.unit.label}]" if self.unit.label else self.name

    @property
    def short_label(self) -> str:
        short = self.name.rsplit(".", 1)[-1]
        return f"{short} [{self.unit.label}]" if self.unit.label else short


@dataclass
class _Output:
    name: str
    title: str
    si_units: str
    long_name: str
    values: np.ndarray  # SI, NaN where not finished
    unit: Unit
    constant: str | None = None  # why it is constant, if it is

    @property
    def label(self) -> str:
        short = self.title.split(" (")[0]  # the axis label: without the explanation
        return f"{short} [{self.unit.label}]" if self.unit.label else short

    @property
    def digits(self) -> int:
        """Significant digits that resolve the spread of the values (at least 4)."""
        v = self.values[np.isfinite(self.values)]
        if v.size < 2 or not v.max() > v.min():
            return 4
        ratio = float(np.max(np.abs(v))) / float(v.max() - v.min())
        return int(min(10, max(4, math.ceil(math.log10(ratio)) + 3)))

    @property
    def shown(self) -> np.ndarray:
        return self.unit(self.values)


def _constant(values: np.ndarray, units: str) -> str | None:
    """Why ``values`` do not vary beyond rounding, or None if they do."""
    finite = values[np.isfinite(values)]
    if not finite.size:
        return "no value in any finished case"
    scale = float(np.max(np.abs(finite)))
    spread = float(finite.max() - finite.min())
    if units in RESOLUTION and scale < RESOLUTION[units]:
        return f"zero but for rounding (|value| &lt; {_num(RESOLUTION[units])} {_e(units)})"
    if spread <= RELATIVE_ROUNDING * scale:
        rel = spread / scale if scale else 0.0
        return f"constant to {_num(rel, 2)} of its value" if rel else "exactly constant"
    return None


def _subset(n: int) -> np.ndarray:
    if n <= MAX_PLOTTED:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, MAX_PLOTTED).round().astype(np.int64))


class _Report:
    """The pieces of one report, from a loaded subset of the store."""

    def __init__(self, sub: Any, idx: np.ndarray, axes: list[str], sampling: str) -> None:
        self.sub = sub
        self.idx = idx
        self.status = np.asarray(sub["status"].values, dtype=int)
        self.ok = self.status == CaseStatus.OK
        self.failed = self.status > 0
        self.errors = _as_text(sub["error"].values) if "error" in sub else None
        self.grid = sampling == "grid"
        self.hover = len(idx) <= MAX_HOVER
        self.axes = [self._axis(a) for a in axes]

    def _axis(self, name: str) -> _Axis:
        vals = self.sub[name].values
        units = self.sub[name].attrs.get("units", "")
        if np.issubdtype(vals.dtype, np.number):
            unit = display_unit(units, vals)
            x = unit(vals)
            text = np.asarray([f"{_num(v)} {unit.label}".rstrip() for v in x], dtype=object)
            return _Axis(name, x, text, None, unit)
        text = _as_text(vals)
        cats = list(dict.fromkeys(text.tolist()))
        x = np.asarray([cats.index(t) for t in text], dtype=float)
        return _Axis(name, x, text, cats, Unit(""))

    def output(self, name: str, title: str) -> _Output:
        var = self.sub[name]
        values = np.asarray(var.values, dtype=float)
        if var.ndim == 2:  # per actuator: the largest
            with np.errstate(invalid="ignore"):
                values = np.nanmax(np.where(np.isfinite(values), values, -np.inf), axis=1)
            values = np.where(np.isfinite(values), values, np.nan)
        if np.issubdtype(var.dtype, np.integer):
            values = np.where(values < 0, np.nan, values)
        values = np.where(self.ok, values, np.nan)
        units = var.attrs.get("units", "")
        out = _Output(name, title, units, var.attrs.get("long_name", ""), values,
                      display_unit(units, values))  # fmt: skip
        out.constant = _constant(values, units)
        return out

    # ------------------------------------------------------------------ hover texts
    def case_text(self, k: int) -> str:
        vals = ", ".join(f"{a.name} = {a.text[k]}" for a in self.axes)
        return f"case {int(self.idx[k])}: {vals}"

    def fail_title(self, k: int) -> str:
        code = CaseStatus(int(self.status[k])).name.lower().replace("_", " ")
        err = str(self.errors[k]) if self.errors is not None else ""
        return _e(f"{self.case_text(k)}\nFAILED ({code}): {err}\n(click: the case in the table)")

    def point_titles(self, sel: np.ndarray, out: _Output) -> list[str] | None:
        if not self.hover:
            return None
        shown = out.shown
        return [
            _e(f"{self.case_text(k)}\n{out.title} = {_num(shown[k])} {out.unit.label}")
            for k in np.flatnonzero(sel)
        ]

    # ------------------------------------------------------------------ line/point charts
    def chart(self, out: _Output, axis: _Axis) -> str:
        ys = out.shown
        xs = axis.x
        good = np.isfinite(ys) & np.isfinite(xs)
        if not good.any():
            return _empty("no finished cases with a value")
        xlo, xhi = float(xs[np.isfinite(xs)].min()), float(xs[np.isfinite(xs)].max())
        if axis.categories is not None:
            xlo, xhi = -0.5, len(axis.categories) - 0.5
        frame = _Frame(xlo, xhi, float(ys[good].min()), float(ys[good].max()))
        parts = [
            f'<svg class="chart" width="{_W}" height="{_H}" viewBox="0 0 {_W} {_H}" role="img" '
            f'aria-label="{_e(out.label)} against {_e(axis.label)}">',
            *_axes_svg(frame, axis.label, out.label, axis.categories),
        ]
        others = [b for b in self.axes if b is not axis]
        legend = ""
        if not self.grid:
            parts.append(
                _dots(frame.x(xs[good]), frame.y(ys[good]), _COLORS[0], 5.0,
                      self.point_titles(good, out))
            )  # fmt: skip
        else:
            keys = [tuple(b.text[k] for b in others) for k in range(len(xs))]
            uniq = list(dict.fromkeys(keys))
            lookup = {key: j for j, key in enumerate(uniq)}
            groups = np.asarray([lookup[key] for key in keys])
            labels = [", ".join(f"{b.name} = {v}" for b, v in zip(others, key, strict=True))
                      for key in uniq]  # fmt: skip
            if len(uniq) <= MAX_LINES:
                for g in range(len(uniq)):
                    sel = good & (groups == g)
                    if not sel.any():
                        continue
                    order = np.argsort(xs[sel], kind="stable")
                    px, py = frame.x(xs[sel][order]), frame.y(ys[sel][order])
                    color = _COLORS[g % len(_COLORS)]
                    pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(px, py, strict=True))
                    titles = self.point_titles(sel, out)
                    if titles is not None:
                        titles = [titles[i] for i in order]
                    parts.append(
                        f'<g><title>{_e(labels[g])}</title><polyline points="{pts}" '
                        f'fill="none" stroke="{color}" stroke-width="1.6"/>'
                        f"{_dots(px, py, color, 6.0, titles)}</g>"
                    )
                if len(uniq) > 1:
                    legend = _legend(labels)
            else:
                parts.append(self._band(frame, xs, ys, good, len(uniq)))
                legend = (
                    f'<p class="note">Line: the mean (band: the range) over the {len(uniq)} '
                    "combinations of the other axes.</p>"
                )
        parts.extend(self._fail_marks(frame, xs))
        parts.append("</svg>")
        return "".join(parts) + legend

    def _band(self, frame: _Frame, xs, ys, good, n_groups: int) -> str:
        ux = np.unique(xs[good])
        stats = [ys[good & (xs == u)] for u in ux]
        mean = [float(np.mean(s)) for s in stats]
        low = [float(np.min(s)) for s in stats]
        high = [float(np.max(s)) for s in stats]
        band = [f"{frame.x(a):.1f},{frame.y(b):.1f}" for a, b in zip(ux, high, strict=True)]
        band += [f"{frame.x(a):.1f},{frame.y(b):.1f}"
                 for a, b in zip(ux[::-1], low[::-1], strict=True)]  # fmt: skip
        pts = " ".join(f"{frame.x(a):.1f},{frame.y(b):.1f}" for a, b in zip(ux, mean, strict=True))
        return (
            f"<g><title>mean and range over {n_groups} combinations of the other axes</title>"
            f'<polygon points="{" ".join(band)}" fill="{_COLORS[0]}" opacity="0.2"/>'
            f'<polyline points="{pts}" fill="none" stroke="{_COLORS[0]}" stroke-width="1.8"/></g>'
        )

    def _fail_marks(self, frame: _Frame, xs: np.ndarray) -> list[str]:
        # at the case's place along the axis, in a strip at the bottom of the chart
        y = frame.h - _MB - 7
        return [
            _cross(float(frame.x(xs[k])), y, self.fail_title(k), int(self.idx[k]))
            for k in np.flatnonzero(self.failed)
            if np.isfinite(xs[k])
        ]

    # ------------------------------------------------------------------ heat maps
    def heat_axes(self) -> tuple[_Axis, _Axis, list[_Axis]] | None:
        """The two axes of the heat maps (the ones with most values) and the rest, if the
        study is a full grid of two or more axes with at most MAX_PANELS combinations of
        the rest."""
        if not self.grid or len(self.axes) < 2:
            return None
        ranked = sorted(self.axes, key=lambda a: -len(set(a.text.tolist())))
        ax, ay = ranked[0], ranked[1]
        rest = [a for a in self.axes if a is not ax and a is not ay]
        panels = len({tuple(a.text[k] for a in rest) for k in range(len(self.idx))})
        cells = len({(ax.text[k], ay.text[k]) for k in range(len(self.idx))})
        if panels > MAX_PANELS or cells < 4 or cells > MAX_HEAT_CELLS * panels:
            return None
        return ax, ay, rest

    def heatmaps(self, out: _Output, ax: _Axis, ay: _Axis, rest: list[_Axis]) -> str:
        xs_text = _ordered(ax)
        ys_text = _ordered(ay)
        shown = out.shown
        finite = shown[np.isfinite(shown)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        keys = [tuple(a.text[k] for a in rest) for k in range(len(self.idx))]
        figures = []
        for key in dict.fromkeys(keys):
            sel = [k for k in range(len(self.idx)) if keys[k] == key]
            where = ", ".join(f"{a.name} = {v}" for a, v in zip(rest, key, strict=True))
            svg = self._heatmap(out, ax, ay, xs_text, ys_text, sel, lo, hi)
            caption = f"heat map: {_e(out.label)}" + (f" at {_e(where)}" if where else "")
            figures.append(f'<figure class="heat">{svg}<figcaption>{caption}</figcaption></figure>')
        return "".join(figures)

    def _heatmap(self, out, ax, ay, xs_text, ys_text, sel, lo, hi) -> str:
        nx, ny = len(xs_text), len(ys_text)
        left, top, bar = 92, 10, 60
        cw = max(1.5, min(64.0, 300 / max(nx, 1)))
        ch = max(1.5, min(40.0, 220 / max(ny, 1)))
        # label every value while they fit, else every k-th (about 6 labels an axis)
        every_x = 1 if cw >= 30 else max(1, math.ceil(nx / 6))
        every_y = 1 if ch >= 12 else max(1, math.ceil(ny / 6))
        w = math.ceil(left + nx * cw + bar + 50)
        h = math.ceil(top + ny * ch + 36)
        parts = [
            f'<svg class="chart heat" width="{w}" height="{h}" viewBox="0 0 {w} {h}" role="img" '
            f'aria-label="heat map of {_e(out.label)} over {_e(ax.name)} and {_e(ay.name)}">'
        ]
        shown = out.shown
        span = hi - lo
        for k in sel:
            i, j = xs_text.index(ax.text[k]), ys_text.index(ay.text[k])
            x0, y0 = left + i * cw, top + (ny - 1 - j) * ch
            box = f'x="{x0:.1f}" y="{y0:.1f}" width="{cw:.2f}" height="{ch:.2f}"'
            if self.failed[k]:
                parts.append(
                    f'<rect {box} fill="#eee" '
                    'stroke="#fff"/>'
                    + _cross(x0 + cw / 2, y0 + ch / 2, self.fail_title(k), int(self.idx[k]),
                             min(cw, ch) / 3)
                )  # fmt: skip
                continue
            v = shown[k]
            if not np.isfinite(v):
                fill = "#fff"
            else:
                fill = _viridis((v - lo) / span if span > 0 else 0.5)
            if not self.hover:  # a fine grid: the colours only
                parts.append(f'<rect {box} fill="{fill}"/>')
                continue
            title = _e(f"{self.case_text(k)}\n{out.title} = {_num(v)} {out.unit.label}")
            parts.append(f'<rect {box} fill="{fill}" stroke="#fff"><title>{title}</title></rect>')
        for i, t in enumerate(xs_text):
            if i % every_x:
                continue
            parts.append(
                f'<text x="{left + (i + 0.5) * cw:.1f}" y="{top + ny * ch + 13:.1f}" '
                f'text-anchor="middle">{_e(_short(t, max(cw * every_x, 30)))}</text>'
            )
        for j, t in enumerate(ys_text):
            if j % every_y:
                continue
            parts.append(
                f'<text x="{left - 4}" y="{top + (ny - 1 - j + 0.5) * ch + 3:.1f}" '
                f'text-anchor="end">{_e(_short(t, left))}</text>'
            )
        parts.append(
            f'<text x="{left + nx * cw / 2:.0f}" y="{top + ny * ch + 30:.0f}" text-anchor="middle" '
            f'class="label">{_e(ax.label)}</text>'
            f'<text transform="translate(12 {top + ny * ch / 2:.0f}) rotate(-90)" '
            f'text-anchor="middle" class="label">{_e(_short(ay.short_label, ny * ch))}'
            f"<title>{_e(ay.label)}</title></text>"
        )
        # the colour bar, labelled in the output's unit
        bx, by, bh = round(left + nx * cw + 14, 1), top, ny * ch
        for s in range(20):
            parts.append(
                f'<rect x="{bx}" y="{by + bh * (1 - (s + 1) / 20):.1f}" width="12" '
                f'height="{bh / 20 + 0.5:.1f}" fill="{_viridis((s + 0.5) / 20)}"/>'
            )
        for frac, v in ((0.0, lo), (0.5, 0.5 * (lo + hi)), (1.0, hi)):
            parts.append(
                f'<text x="{bx + 16}" y="{by + bh * (1 - frac) + 3:.1f}">{_e(_num(v))}</text>'
            )
        parts.append(
            f'<text x="{bx}" y="{by + bh + 13}" class="label">{_e(out.unit.label)}</text></svg>'
        )
        return "".join(parts)

    # ------------------------------------------------------------------ scatter matrix
    def scatter_matrix(self, outputs: list[_Output]) -> str:
        numeric = [a for a in self.axes if a.categories is None]
        chosen: list[tuple[str, np.ndarray, bool]] = [(a.short_label, a.x, True) for a in numeric]
        room = max(0, MAX_MATRIX - len(chosen))
        chosen = chosen[:MAX_MATRIX]
        chosen += [(o.label, o.shown, False) for o in outputs[:room]]
        n = len(chosen)
        if n < 2:
            return ""
        c, pad, lab = 132, 8, 16
        size = lab + n * c
        parts = [
            f'<svg class="chart matrix" width="{size}" height="{size}" '
            f'viewBox="0 0 {size} {size}" role="img" aria-label="scatter matrix">'
        ]
        for i, (ylabel, yv, _) in enumerate(chosen):
            for j, (xlabel, xv, x_is_axis) in enumerate(chosen):
                x0, y0 = lab + j * c, i * c
                parts.append(
                    f'<rect x="{x0 + 2}" y="{y0 + 2}" width="{c - 4}" height="{c - 4}" '
                    'fill="#fff" stroke="#bbb"/>'
                )
                if i == j:
                    parts.append(_histogram(xv[self.ok], x0, y0, c, pad))
                    parts.append(
                        f'<text x="{x0 + c / 2}" y="{y0 + 14}" text-anchor="middle" '
                        f'class="mlabel">{_e(_short(xlabel, c))}<title>{_e(xlabel)}</title></text>'
                    )
                    continue
                good = self.ok & np.isfinite(xv) & np.isfinite(yv)
                if i < j:  # upper triangle: the correlation
                    r = _pearson(xv[good], yv[good])
                    shade = (
                        "#fff" if not math.isfinite(r) else f"rgba(31,119,180,{abs(r) * 0.6:.2f})"
                    )
                    text = f"r = {r:+.2f}" if math.isfinite(r) else "-"
                    parts.append(
                        f'<rect x="{x0 + 3}" y="{y0 + 3}" width="{c - 6}" height="{c - 6}" '
                        f'fill="{shade}"/><text x="{x0 + c / 2}" y="{y0 + c / 2 + 4}" '
                        f'text-anchor="middle">{text}<title>{_e(ylabel)} against '
                        f"{_e(xlabel)}: Pearson's r</title></text>"
                    )
                    continue
                if not good.any():
                    continue
                sx = _scale(xv, x0 + pad, x0 + c - pad)
                sy = _scale(yv, y0 + c - pad, y0 + pad)
                titles = None
                if self.hover:
                    titles = [_e(f"{self.case_text(k)}\n{ylabel} = {_num(yv[k])}; {xlabel} = "
                                 f"{_num(xv[k])}") for k in np.flatnonzero(good)]  # fmt: skip
                parts.append(_dots(sx(xv[good]), sy(yv[good]), _COLORS[0], 3.0, titles))
                y_is_axis = chosen[i][2]
                if x_is_axis and y_is_axis:  # failed cases: where they were in the design
                    for k in np.flatnonzero(self.failed):
                        parts.append(_cross(float(sx(xv[k])), float(sy(yv[k])),
                                            self.fail_title(k), int(self.idx[k]), 3.0))  # fmt: skip
            parts.append(
                f'<text transform="translate(11 {i * c + c / 2:.0f}) rotate(-90)" '
                f'text-anchor="middle" class="mlabel">{_e(_short(ylabel, c))}</text>'
            )
        parts.append("</svg>")
        return "".join(parts)


def _sensitivities(rep: _Report, outputs: list[_Output]) -> str:
    """Bar charts of a linear fit of each output on the numeric axes: the change of the
    output when one axis moves by half its sampled range (the others held), in % of the
    output's median (in its unit for a direction), as the tolerance example draws them."""
    numeric = [a for a in rep.axes if a.categories is None]
    if not numeric or not outputs:
        return ""
    figures = []
    for out in outputs:
        good = rep.ok & np.isfinite(out.values)
        for a in numeric:
            good &= np.isfinite(a.x)
        if good.sum() < len(numeric) + 3:
            continue
        centre = [0.5 * (a.x[good].max() + a.x[good].min()) for a in numeric]
        half = [0.5 * (a.x[good].max() - a.x[good].min()) for a in numeric]
        usable = [k for k, h in enumerate(half) if h > 0]
        if not usable:
            continue
        X = np.column_stack([(numeric[k].x[good] - centre[k]) / half[k] for k in usable])
        y = out.values[good]
        median = float(np.median(y))
        relative = out.si_units != "deg" and median != 0.0
        target = (y / median - 1.0) * 100.0 if relative else out.unit(y)
        A = np.column_stack([np.ones(len(X)), X])
        coef, *_ = np.linalg.lstsq(A, target, rcond=None)
        fit = A @ coef
        spread = float(np.sum((target - target.mean()) ** 2))
        r2 = 1.0 - float(np.sum((target - fit) ** 2)) / spread if spread > 0 else math.nan
        unit = "%" if relative else out.unit.label
        bars = sorted(zip(coef[1:], (numeric[k] for k in usable), strict=True),
                      key=lambda cb: -abs(cb[0]))[:12]  # fmt: skip
        figures.append(
            f"<figure>{_bars(bars, unit)}<figcaption>{_e(out.title)}: change for half the "
            f"range of each axis [{_e(unit)}] (linear fit, R&sup2; {r2:.3f})"
            "</figcaption></figure>"
        )
    if not figures:
        return ""
    return (
        "<h3>Sensitivities</h3><p class='note'>Which axis matters: a linear fit of each output "
        "on the axes, each scaled to half its sampled range (for a tolerance study: the effect "
        "of a change by the full tolerance).</p>"
        f'<div class="charts">{"".join(figures)}</div>'
    )


def _bars(bars: list[tuple[float, _Axis]], unit: str) -> str:
    left, width, row = 150, 170, 18
    h = 20 + row * len(bars) + 24
    top = max((abs(c) for c, _ in bars), default=0.0) or 1.0
    zero = left + width / 2
    parts = [
        f'<svg class="chart bars" width="{left + width + 20}" height="{h}" '
        f'viewBox="0 0 {left + width + 20} {h}" role="img" aria-label="sensitivities">',
        f'<line x1="{zero}" y1="10" x2="{zero}" y2="{h - 24}" stroke="#999"/>',
    ]
    for k, (c, axis) in enumerate(bars):
        y = 14 + k * row
        length = c / top * (width / 2 - 4)
        x = zero + min(0.0, length)
        color = _COLORS[0] if c >= 0 else _COLORS[1]
        parts.append(
            f'<text x="{left - 4}" y="{y + 11}" text-anchor="end">'
            f"{_e(_short(axis.name.rsplit('.', 1)[-1], left))}</text>"
            f'<rect x="{x:.1f}" y="{y}" width="{abs(length):.1f}" height="{row - 5}" '
            f'fill="{color}"><title>{_e(axis.name)}: {_e(f"{c:+.4g}")} {_e(unit)}</title></rect>'
        )
    for frac in (-1.0, 0.0, 1.0):
        parts.append(
            f'<text x="{zero + frac * (width / 2 - 4):.1f}" y="{h - 10}" text-anchor="middle">'
            f"{_e(_num(frac * top, 3))}</text>"
        )
    parts.append("</svg>")
    return "".join(parts)


def _ordered(axis: _Axis) -> list[str]:
    """An axis's values as shown, in increasing order (categories in their order)."""
    uniq = dict.fromkeys(axis.text.tolist())
    if axis.categories is not None:
        return list(uniq)
    first = {}
    for t, x in zip(axis.text.tolist(), axis.x.tolist(), strict=True):
        first.setdefault(t, x)
    return sorted(uniq, key=lambda t: first[t])


# ---------------------------------------------------------------------------- the page
def _physics(
    rep: _Report, ds: Any, outputs_info: dict[str, dict]
) -> tuple[list[_Output], list[_Output], list[_Output]]:
    """The physics outputs in the store ``ds`` (then the derived ones of ``outputs_info``)
    that vary, those that are constant, and the varying ones the scatter matrix shows."""
    known = {*PHYSICS_OUTPUTS, *DIAGNOSTIC_OUTPUTS, "vx_m_s", "vy_m_s", "omega_rad_s"}
    known |= {"status", "error"}
    derived = [name for name in outputs_info if name in ds and name not in known]
    physics = [rep.output(name, title) for name, title in PHYSICS_OUTPUTS.items() if name in ds]
    physics += [rep.output(name, name) for name in derived]
    varying = [o for o in physics if o.constant is None]
    constant = [o for o in physics if o.constant is not None]
    # the matrix shows distinct quantities (speed, step and displacement are one here)
    distinct = [o for o in varying if o.name in MATRIX_OUTPUTS or o.name in derived]
    return varying, constant, distinct


def _output_section(
    rep: _Report, out: _Output, heat: tuple[_Axis, _Axis, list[_Axis]] | None
) -> str:
    """The section of a varying output: its heat maps (``heat``: their axes, or None) and
    a chart against each axis."""
    charts = rep.heatmaps(out, *heat) if heat is not None else ""
    charts += "".join(
        f'<figure data-axis="{_e(a.name)}">{rep.chart(out, a)}<figcaption>'
        f"{_e(out.title)} against <b>{_e(a.name)}</b></figcaption></figure>"
        for a in rep.axes
        if len(set(a.text.tolist())) > 1  # an axis of one value has nothing to show
    )
    return (
        f'<section class="output" data-output="{_e(out.name)}"><h3>{_e(out.title)}'
        f'<span class="units">[{_e(out.unit.label)}]</span> <code>{_e(out.name)}</code>'
        f'</h3><p class="note">{_e(out.long_name)} &middot; {_stats(out)}</p>'
        f'<div class="charts">{charts}</div></section>'
    )


def _matrix_section(rep: _Report, distinct: list[_Output]) -> str:
    """A sampled study's scatter matrix of the axes and the ``distinct`` outputs (if it
    has one), then the sensitivities."""
    matrix = ""
    svg = rep.scatter_matrix(distinct)
    if svg:
        matrix = (
            "<h3>Scatter matrix</h3><p class='note'>The numeric axes and the varying "
            "outputs, each against each (diagonal: the distribution; above it: Pearson's "
            "r; red crosses: failed cases where the design put them).</p>"
            f'<div class="wide">{svg}</div>'
        )
    return matrix + _sensitivities(rep, distinct)


def _counts(n: int, all_status: np.ndarray) -> dict[str, int]:
    """The cases in all, finished, failed and pending."""
    return {
        "total": n,
        "ok": int(np.count_nonzero(all_status == CaseStatus.OK)),
        "failed": int(np.count_nonzero(all_status > 0)),
        "pending": int(np.count_nonzero(all_status == CaseStatus.PENDING)),
    }


def _subset_note(plotted: int, n: int, hover: bool) -> str:
    """The notes that only ``plotted`` of the ``n`` cases are plotted, and that the points
    carry no hover text (empty if neither)."""
    note = (
        f"<p class='note'>Plotted: {plotted} of the {n} cases, evenly spread.</p>"
        if plotted < n
        else ""
    )
    if not hover:
        note += f"<p class='note'>More than {MAX_HOVER} cases: the points carry no hover text.</p>"
    return note


def render_report(store: str | Path) -> str:
    """The report of the store at ``store``, as HTML text."""
    import xarray as xr

    from frictionstage.study.store import STUDY_FILE, read_study_json

    store = Path(store)
    info = read_study_json(store) or {}
    ds = with_current_names(xr.open_zarr(store, chunks=None), "study: the report")
    n = int(ds.sizes["case"])
    idx = _subset(n)
    axes: list[str] = [a for a in info.get("axes", ds.attrs.get("axes", [])) if a in ds]
    sampling = info.get("sampling", ds.attrs.get("sampling", "grid"))
    sub = (ds.isel(case=idx) if len(idx) < n else ds).load()
    rep = _Report(sub, idx, axes, sampling)
    all_status = np.asarray(ds["status"].values, dtype=int)
    varying, constant, distinct = _physics(rep, ds, info.get("outputs", {}))
    heat = rep.heat_axes() if len(idx) == n else None
    sections = [_output_section(rep, out, heat) for out in varying]
    matrix = "" if rep.grid else _matrix_section(rep, distinct)
    counts = _counts(n, all_status)
    title = info.get("title") or ds.attrs.get("title") or "frictionstage study"
    study_text = ""
    if (store / STUDY_FILE).is_file():
        study_text = (store / STUDY_FILE).read_text(encoding="utf-8")
    subset_note = _subset_note(len(idx), n, rep.hover)
    options = "".join(f'<option value="{_e(o.name)}">{_e(o.title)}</option>' for o in varying)
    axis_list = ", ".join(f"<code>{_e(a.label)}</code>" for a in rep.axes) or "(none)"
    failed_note = ""
    if counts["failed"]:
        failed_note = (
            f'<p class="bad">{counts["failed"]} of {n} cases failed: '
            f"{_reasons_html(ds, all_status)} &middot; <a href='#failures'>the list</a>. "
            "They are marked with red crosses in the charts.</p>"
        )
    body = f"""
<h1>{_e(title)}</h1>
<p class="note">Store <code>{_e(store)}</code> &middot; {_e(sampling)} sampling &middot;
frictionstage {_e(info.get("version", ""))}</p>
<table class="counts"><tr><th>cases</th><th>finished</th><th>failed</th><th>pending</th></tr>
<tr><td>{counts["total"]}</td><td>{counts["ok"]}</td><td>{counts["failed"]}</td>
<td>{counts["pending"]}</td></tr></table>
{failed_note}
<p>Axes: {axis_list}</p>
<h2>Physics</h2>
{_summary_table(varying, constant)}
{subset_note}
{matrix}
<h2>Outputs against the axes</h2>
<p><label>Show <select id="pick"><option value="">all outputs</option>{options}</select></label>
<span id="shown" class="note"></span></p>
{"".join(sections)}
{_constants(constant)}
{_correlations(rep, varying)}
<h2 id="diagnostics">Solver diagnostics</h2>
{_diagnostics(rep, ds)}
<h2 id="failures">Failed cases ({counts["failed"]})</h2>
{_failures(ds, axes, all_status)}
<h2>Runs</h2>
{_runs_table(info.get("runs", []))}
<h2>Study file</h2>
<pre class="study">{_e(study_text)}</pre>
"""
    return _PAGE.format(title=_e(title), body=body, script=_SCRIPT, data=json.dumps(counts))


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
  function mark() {
    var old = document.querySelector("tr.target");
    if (old) old.classList.remove("target");
    var row = location.hash && document.getElementById(location.hash.slice(1));
    if (row) row.classList.add("target");
  }
  window.addEventListener("hashchange", mark);
  mark();
})();
"""

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 1.5em; color: #222; max-width: 1500px; }}
h3 {{ margin-bottom: 0.1em; }} .units {{ color: #555; font-weight: normal; margin: 0 0.4em; }}
h3 code {{ font-size: 0.7em; color: #888; font-weight: normal; }}
.note {{ color: #666; font-size: 0.9em; margin-top: 0.2em; }}
.bad {{ color: #a00; font-weight: 600; }}
.charts {{ display: flex; flex-wrap: wrap; gap: 0.6em; align-items: flex-start; }}
figure {{ margin: 0; max-width: 340px; }} figure.heat {{ max-width: none; }}
figcaption {{ font-size: 0.85em; color: #444; }}
svg.chart text {{ font-size: 10px; fill: #333; }} svg.chart text.label {{ font-size: 11px; }}
svg.chart text.mlabel {{ font-size: 9px; font-weight: 600; }}
a.fail-mark {{ cursor: pointer; }}
table {{ border-collapse: collapse; font-size: 0.9em; }}
td, th {{ border: 1px solid #ccc; padding: 2px 6px; text-align: right; }}
table.constant td.why {{ text-align: left; color: #555; }}
td.err {{ text-align: left; white-space: pre-wrap; }} .wide {{ overflow-x: auto; }}
tr.target td {{ background: #ffe9a8; }}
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
