"""The study report's tables: the outputs' statistics, the constants, the correlations,
the solver diagnostics, the failed cases with their reasons, and the runs; each as HTML.
:mod:`frictionstage.study.report` puts them on its page.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from frictionstage.study.reportsvg import (  # the units, ticks and SVG primitives
    Unit,
    _e,
    _num,
    _pearson,
    display_unit,
)
from frictionstage.study.results import CaseStatus, failure_reasons

__all__ = ["DIAGNOSTIC_OUTPUTS", "MAX_FAILURES"]

if TYPE_CHECKING:
    from frictionstage.study.report import _Output, _Report


#: The solver diagnostics, with their readable names.
DIAGNOSTIC_OUTPUTS: dict[str, str] = {
    "balance_residual_J": "energy balance residual",
    "unexplained_residual_J": "unexplained energy residual",
    "input_work_J": "work done by the drive",
    "steps": "accepted steps",
    "rejected_steps": "rejected steps",
    "rhs_evaluations": "right-hand side evaluations",
    "events": "contact switches",
    "free_flight_phases": "closed-form free-flight phases",
    "contact_periods": "contact periods (all actuators)",
    "wall_time_s": "wall time per case",
    "attempts": "attempts",
}


#: At most this many failed cases are listed.
MAX_FAILURES = 200


def _as_text(values: np.ndarray) -> np.ndarray:
    return np.asarray([str(v) for v in values.tolist()], dtype=object)


def _stats(out: _Output) -> str:
    v = out.shown[np.isfinite(out.shown)]
    if not v.size:
        return "no value"
    u = _e(out.unit.label)
    d = out.digits
    return (
        f"median {_num(float(np.median(v)), d)} {u}, range {_num(float(v.min()), d)} to "
        f"{_num(float(v.max()), d)} {u}"
    )


def _summary_table(varying: list[_Output], constant: list[_Output]) -> str:
    rows = []
    for out in varying + constant:
        v = out.shown[np.isfinite(out.shown)]
        u = _e(out.unit.label)
        d = out.digits
        if not v.size:
            cells = "<td>-</td><td>-</td><td>-</td>"
        elif out.constant is not None and out.constant.startswith("zero"):
            cells = f"<td colspan=3>0 {u} (rounding)</td>"  # noise is not a value
        else:
            cells = (
                f"<td>{_num(float(np.median(v)), d)} {u}</td><td>{_num(float(v.min()), d)} {u}"
                f"</td><td>{_num(float(v.max()), d)} {u}</td>"
            )
        note = "" if out.constant is None else "<td class='note'>constant</td>"
        rows.append(f"<tr><th>{_e(out.title)}</th>{cells}{note}</tr>")
    return (
        '<table class="physics"><tr><th></th><th>median</th><th>min</th><th>max</th></tr>'
        f"{''.join(rows)}</table>"
    )


def _constants(constant: list[_Output]) -> str:
    if not constant:
        return ""
    rows = []
    for out in constant:
        v = out.values[np.isfinite(out.values)]
        value = _num(float(np.median(v))) + f" {_e(out.si_units)}" if v.size else "-"
        rows.append(
            f"<tr><th>{_e(out.title)}</th><td><code>{_e(out.name)}</code></td><td>{value}</td>"
            f"<td class='why'>{out.constant}</td></tr>"
        )
    return (
        '<h2 id="constant">Constant outputs</h2><p class="note">They do not vary beyond '
        "rounding in this study, so they are neither plotted nor correlated.</p>"
        f'<table class="constant">{"".join(rows)}</table>'
    )


def _correlations(rep: _Report, varying: list[_Output]) -> str:
    numeric = [a for a in rep.axes if a.categories is None]
    if not numeric or rep.ok.sum() < 3 or not varying:
        return ""
    head = "".join(f"<th>{_e(a.name)}</th>" for a in numeric)
    rows = []
    for out in varying:
        cells = []
        for a in numeric:
            sel = rep.ok & np.isfinite(a.x) & np.isfinite(out.values)
            r = _pearson(a.x[sel], out.values[sel])
            shade = "" if not math.isfinite(r) else f"rgba(31,119,180,{abs(r) * 0.6:.2f})"
            text = f"{r:+.2f}" if math.isfinite(r) else "-"
            cells.append(f'<td style="background:{shade}">{text}</td>')
        rows.append(
            f'<tr data-output="{_e(out.name)}"><th>{_e(out.title)}</th>{"".join(cells)}</tr>'
        )
    return (
        "<h2>Correlation of each output with each axis</h2><p class='note'>Pearson's r over "
        "the finished cases: near &plusmn;1, the axis sets the output; near 0, it does not "
        "(on its own, linearly). Constant outputs are left out.</p>"
        f'<div class="wide"><table class="corr"><tr><th></th>{head}</tr>{"".join(rows)}'
        "</table></div>"
    )


def _diagnostics(rep: _Report, ds: Any) -> str:
    rows = []
    for name, title in DIAGNOSTIC_OUTPUTS.items():
        if name not in rep.sub:
            continue
        var = rep.sub[name]
        values = np.asarray(var.values, dtype=float)
        if values.ndim == 2:
            values = np.where(values < 0, np.nan, values).sum(axis=1)
        if np.issubdtype(var.dtype, np.integer):
            values = np.where(values < 0, np.nan, values)
        if name != "attempts":
            values = np.where(rep.ok, values, np.nan)
        v = values[np.isfinite(values)]
        unit = display_unit(var.attrs.get("units", ""), v)
        if not v.size:
            rows.append(f"<tr><th>{_e(title)}</th><td colspan=4>-</td></tr>")
            continue
        worst = int(rep.idx[int(np.nanargmax(np.abs(values)))])
        s = unit(v)
        u = _e(unit.label)
        rows.append(
            f"<tr><th>{_e(title)}</th><td>{_num(float(np.median(s)))} {u}</td>"
            f"<td>{_num(float(s.min()))} {u}</td><td>{_num(float(s.max()))} {u}</td>"
            f"<td>{worst}</td></tr>"
        )
    rel = ""
    if "balance_residual_J" in rep.sub and "input_work_J" in rep.sub:
        res = np.where(rep.ok, np.abs(rep.sub["balance_residual_J"].values), np.nan)
        work = np.where(rep.ok, np.abs(rep.sub["input_work_J"].values), np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = res / work
        ratio = ratio[np.isfinite(ratio)]
        if ratio.size:
            rel = (
                f"<p class='note'>Energy balance: the residual is at most {_num(ratio.max())} "
                "of the work done by the drive.</p>"
            )
    return (
        "<table class='diag'><tr><th></th><th>median</th><th>min</th><th>max</th>"
        f"<th>case of the largest</th></tr>{''.join(rows)}</table>{rel}"
    )


def _reasons_html(ds: Any, status: np.ndarray) -> str:
    bad = np.flatnonzero(status > 0)
    errors = _as_text(ds["error"].values[bad]) if bad.size else []
    reasons = failure_reasons(errors)
    items = "; ".join(f"{c} &times; <q>{_e(r)}</q>" for r, c in reasons[:5])
    if len(reasons) > 5:
        items += f"; and {len(reasons) - 5} other messages"
    return items


def _failures(ds: Any, axes: list[str], status: np.ndarray) -> str:
    bad = np.flatnonzero(status > 0)
    if not bad.size:
        return "<p>None.</p>"
    shown = bad[:MAX_FAILURES]
    sub = ds.isel(case=shown)
    err = _as_text(sub["error"].values)
    units = {}
    for a in axes:
        if np.issubdtype(ds[a].dtype, np.number):
            units[a] = display_unit(ds[a].attrs.get("units", ""), sub[a].values)
    head = "".join(
        f"<th>{_e(a)}"
        + (f" [{_e(units[a].label)}]" if a in units and units[a].label else "")
        + "</th>"
        for a in axes
    )
    rows = []
    for k, i in enumerate(shown):
        code = CaseStatus(int(status[i]))
        vals = "".join(f"<td>{_e(_axis_cell(sub[a].values[k], units.get(a)))}</td>" for a in axes)
        rows.append(
            f'<tr id="case-{int(i)}"><td>{int(i)}</td>{vals}<td>{_e(code.name.lower())}</td>'
            f'<td class="err">{_e(err[k])}</td></tr>'
        )
    more = f"<p class='note'>and {bad.size - shown.size} more.</p>" if bad.size > shown.size else ""
    return (
        f'<div class="wide"><table class="fail"><tr><th>case</th>{head}<th>status</th>'
        f"<th>error</th></tr>{''.join(rows)}</table></div>{more}"
    )


def _axis_cell(v: Any, unit: Unit | None) -> str:
    return _num(float(unit(v))) if unit is not None else _cell(v)


def _cell(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return _num(float(v))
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
