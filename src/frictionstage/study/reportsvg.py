"""The study report's drawing: engineering units for a column of values
(:func:`display_unit`), tick marks, and the SVG primitives the charts are made of (axes,
dots, crosses, histograms, legends, the viridis scale), with HTML escaping.
:mod:`frictionstage.study.report` builds its page from them.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Unit", "display_unit", "RESOLUTION"]

#: A chart's size and margins (left, right, top, bottom) [px].
_W, _H = 330, 230
_ML, _MR, _MT, _MB = 62, 12, 12, 44


#: Magnitudes [SI unit] below which a quantity is zero but for rounding (a rotation of
#: 1e-19 rad, a displacement of 1e-19 m).
RESOLUTION = {"m": 1e-15, "m/s": 1e-15, "rad": 1e-12, "rad/s": 1e-12, "N": 1e-9, "V": 1e-9}


_COLORS = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
    "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
)  # fmt: skip


_FAIL = "#d62728"


# viridis at nine stops
_VIRIDIS = (
    (68, 1, 84), (71, 45, 123), (59, 82, 139), (44, 114, 142), (33, 145, 140),
    (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37),
)  # fmt: skip


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


# ---------------------------------------------------------------------------- units
#: Engineering units per SI unit: (largest magnitude below which it is used, unit, factor).
_SCALES: dict[str, tuple[tuple[float, str, float], ...]] = {
    "m": ((1e-6, "nm", 1e9), (1e-3, "µm", 1e6), (1.0, "mm", 1e3)),
    "m/s": ((1e-3, "µm/s", 1e6), (1.0, "mm/s", 1e3)),
    "rad": ((1e-3, "µrad", 1e6), (1.0, "mrad", 1e3)),
    "rad/s": ((1e-3, "µrad/s", 1e6), (1.0, "mrad/s", 1e3)),
    "s": ((1e-3, "µs", 1e6), (1.0, "ms", 1e3)),
    "N": ((1e-3, "µN", 1e6), (1.0, "mN", 1e3)),
    "J": ((1e-9, "pJ", 1e12), (1e-6, "nJ", 1e9), (1e-3, "µJ", 1e6), (1.0, "mJ", 1e3)),
    "N/m": ((1e3, "N/m", 1.0), (1e6, "kN/m", 1e-3), (1e9, "MN/m", 1e-6)),
}


@dataclass(frozen=True)
class Unit:
    """A display unit: ``value_in_unit = si_value * factor``."""

    label: str
    factor: float = 1.0

    def __call__(self, v: Any) -> Any:
        return np.asarray(v, dtype=float) * self.factor

    def text(self, si_value: float) -> str:
        return f"{_num(float(si_value) * self.factor)} {self.label}".rstrip()


def display_unit(units: str, values: np.ndarray) -> Unit:
    """The engineering unit for ``values`` [``units``]: nm, µm or mm for lengths in m,
    µm/s or mm/s for speeds, µrad for small rotations, the SI unit otherwise."""
    finite = np.abs(np.asarray(values, dtype=float))
    finite = finite[np.isfinite(finite) & (finite > 0)]
    if units in ("", "1") or units not in _SCALES or not finite.size:
        return Unit("" if units == "1" else units)
    top = float(finite.max())
    for limit, label, factor in _SCALES[units]:
        if top < limit:
            return Unit(label, factor)
    return Unit(units)


def _num(v: float, digits: int = 4) -> str:
    """A value with ``digits`` significant digits, without e-notation for everyday sizes."""
    if v is None or not math.isfinite(v):
        return "-"
    if v == 0:
        return "0"
    a = abs(v)
    if 1e-3 <= a < 1e6:
        text = f"{v:.{digits}g}"
        return text if "e" not in text else f"{v:.0f}"
    mant, exp = f"{v:.{digits - 1}e}".split("e")
    return f"{mant.rstrip('0').rstrip('.')}e{int(exp)}"


def _tick(v: float, step: float) -> str:
    if v == 0:
        return "0"
    a = abs(v)
    if 1e-3 <= a < 1e6 and step > 0:
        # as many decimals as the step needs (0.025: three)
        digits = next((d for d in range(7) if abs(round(step, d) - step) <= 1e-9 * step), 6)
        return f"{v:.{digits}f}"
    return _num(v)


def _nice_ticks(lo: float, hi: float, n: int = 5) -> tuple[list[float], float]:
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [], 0.0
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    t = math.ceil(lo / step) * step
    ticks = []
    while t <= hi + step * 1e-9 and len(ticks) < 20:
        ticks.append(0.0 if abs(t) < step * 1e-9 else t)
        t += step
    return ticks, step


# ---------------------------------------------------------------------------- drawing
class _Frame:
    """An SVG chart's coordinate frame (display units)."""

    def __init__(self, xlo: float, xhi: float, ylo: float, yhi: float, w=_W, h=_H) -> None:
        self.w, self.h = w, h
        if not xhi > xlo:
            pad = abs(xlo) * 0.05 or 1.0
            xlo, xhi = xlo - pad, xhi + pad
        if not yhi > ylo:
            pad = abs(ylo) * 0.05 or 1.0
            ylo, yhi = ylo - pad, yhi + pad
        ypad = 0.06 * (yhi - ylo)
        self.xlo, self.xhi, self.ylo, self.yhi = xlo, xhi, ylo - ypad, yhi + ypad

    def x(self, v: Any) -> Any:
        return _ML + (np.asarray(v) - self.xlo) / (self.xhi - self.xlo) * (self.w - _ML - _MR)

    def y(self, v: Any) -> Any:
        span = self.h - _MT - _MB
        return self.h - _MB - (np.asarray(v) - self.ylo) / (self.yhi - self.ylo) * span


def _axes_svg(frame: _Frame, xlabel: str, ylabel: str, categories: list[str] | None) -> list[str]:
    w, h = frame.w, frame.h
    parts = [
        f'<rect x="{_ML}" y="{_MT}" width="{w - _ML - _MR}" height="{h - _MT - _MB}" '
        'fill="#fff" stroke="#999"/>'
    ]
    if categories is not None:
        xticks = [(float(i), c if len(c) <= 14 else c[:13] + "…") for i, c in enumerate(categories)]
    else:
        ticks, step = _nice_ticks(frame.xlo, frame.xhi, 4)
        xticks = [(t, _tick(t, step)) for t in ticks]
    for v, text in xticks:
        if not frame.xlo <= v <= frame.xhi:
            continue
        px = float(frame.x(v))
        parts.append(
            f'<line x1="{px:.1f}" y1="{h - _MB}" x2="{px:.1f}" y2="{h - _MB + 4}" stroke="#666"/>'
            f'<text x="{px:.1f}" y="{h - _MB + 15}" text-anchor="middle">{_e(text)}</text>'
        )
    ticks, step = _nice_ticks(frame.ylo, frame.yhi, 4)
    for v in ticks:
        py = float(frame.y(v))
        parts.append(
            f'<line x1="{_ML}" y1="{py:.1f}" x2="{w - _MR}" y2="{py:.1f}" stroke="#eee"/>'
            f'<text x="{_ML - 4}" y="{py + 3:.1f}" text-anchor="end">{_e(_tick(v, step))}</text>'
        )
    parts.append(
        f'<text x="{(_ML + w - _MR) / 2:.0f}" y="{h - 8}" text-anchor="middle" '
        f'class="label">{_e(xlabel)}</text>'
        f'<text transform="translate(12 {(_MT + h - _MB) / 2:.0f}) rotate(-90)" '
        f'text-anchor="middle" class="label">{_e(ylabel)}</text>'
    )
    return parts


def _dots(px: Any, py: Any, color: str, width: float, titles: Sequence[str] | None) -> str:
    if titles is None:
        # One path of zero-length segments with round caps: a point each, in few bytes.
        d = "".join(f"M{x:.1f} {y:.1f}h0" for x, y in zip(px, py, strict=True))
        return (
            f'<path d="{d}" stroke="{color}" stroke-width="{width}" stroke-linecap="round" '
            'fill="none" opacity="0.75"/>'
        )
    return "".join(
        f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{width / 2:.1f}" fill="{color}" opacity="0.8">'
        f"<title>{t}</title></circle>"
        for x, y, t in zip(px, py, titles, strict=True)
    )


def _cross(px: float, py: float, title: str, case: int, size: float = 4.0) -> str:
    return (
        f'<a href="#case-{case}" class="fail-mark"><g><title>{title}</title>'
        f'<path d="M{px - size:.1f} {py - size:.1f}l{2 * size} {2 * size}m0 {-2 * size}'
        f'l{-2 * size} {2 * size}" stroke="{_FAIL}" stroke-width="2"/>'
        f'<rect x="{px - size:.1f}" y="{py - size:.1f}" width="{2 * size}" height="{2 * size}" '
        'fill="transparent"/></g></a>'
    )


def _viridis(u: float) -> str:
    u = min(1.0, max(0.0, u)) * (len(_VIRIDIS) - 1)
    k = min(int(u), len(_VIRIDIS) - 2)
    f = u - k
    c = [round(a + (b - a) * f) for a, b in zip(_VIRIDIS[k], _VIRIDIS[k + 1], strict=True)]
    return f"rgb({c[0]},{c[1]},{c[2]})"


def _scale(v: np.ndarray, a: float, b: float):
    finite = v[np.isfinite(v)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if not hi > lo:
        lo, hi = lo - 1, hi + 1
    return lambda u: a + (np.asarray(u, dtype=float) - lo) / (hi - lo) * (b - a)


def _histogram(v: np.ndarray, x0: float, y0: float, c: float, pad: float) -> str:
    v = v[np.isfinite(v)]
    if v.size < 2 or not v.max() > v.min():
        return ""
    counts, _ = np.histogram(v, bins=12)
    w = (c - 2 * pad) / len(counts)
    top = counts.max()
    return "".join(
        f'<rect x="{x0 + pad + k * w:.1f}" y="{y0 + c - pad - (c - 30) * n / top:.1f}" '
        f'width="{w - 1:.1f}" height="{(c - 30) * n / top:.1f}" fill="#9ecae1"/>'
        for k, n in enumerate(counts)
    )


def _pearson(x: np.ndarray, y: np.ndarray) -> float:
    if x.size < 3 or not np.std(x) > 0 or not np.std(y) > 0:
        return math.nan
    return float(np.corrcoef(x, y)[0, 1])


def _short(text: str, px: float) -> str:
    most = max(4, int(px / 6.5))
    return text if len(text) <= most else text[: most - 1] + "…"


def _empty(message: str) -> str:
    return (
        f'<svg class="chart" width="{_W}" height="{_H}" viewBox="0 0 {_W} {_H}" role="img">'
        f'<text x="{_W / 2}" y="{_H / 2}" text-anchor="middle">{_e(message)}</text></svg>'
    )


def _legend(labels: list[str]) -> str:
    items = "".join(
        f'<span class="key"><span class="swatch" style="background:{_COLORS[k % 10]}"></span>'
        f"{_e(lbl)}</span>"
        for k, lbl in enumerate(labels)
    )
    return f'<p class="legend">{items}</p>'
