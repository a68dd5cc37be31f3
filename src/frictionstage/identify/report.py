"""The outputs of a fit: ``fitted.toml``, one problem file per experiment, ``fit.json``, the
residual plots (PNG) and ``fit.html``, one self-contained page.

``fitted.toml`` is the experiment file's common problem with the fitted values: a problem
file every command takes (``frictionstage simulate --params DIR/fitted.toml``).  Its header
comments say what was fitted and which values are not estimates (parameters the data
cannot identify take the values nearest the start that fit the data as well).
``fitted-NAME.toml`` is experiment NAME's problem with the fitted values and its duration
(``[run]``), so ``simulate --params`` repeats the experiment.
"""

from __future__ import annotations

import base64
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from frictionstage.identify.results import ChannelFit, FitResult, Profile
from frictionstage.study.report import _PAGE
from frictionstage.study.reportsvg import _e, _num, display_unit

__all__ = ["write_fit", "render_html", "residual_figure", "profile_figure", "FIT_FILES"]

#: The files every fit writes (besides the residual and profile plots).
FIT_FILES = ("fitted.toml", "fit.json", "fit.html")


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _channel_key(c: ChannelFit) -> tuple[str, str]:
    return c.experiment, c.channel


def residual_figure(columns: list[ChannelFit]) -> Figure:
    """One channel: per value column, the measured values and the model (top) and the
    residuals in units of the stated noise with the 1 and 3 sigma bands (bottom)."""
    fig = _figure(3.6 * len(columns) + 0.6, 4.6)
    grid = fig.add_gridspec(2, len(columns), height_ratios=(2, 1))
    for k, c in enumerate(columns):
        unit = display_unit(c.unit, np.concatenate((c.measured, c.model)))
        xs = np.asarray(c.x, dtype=float)
        top = fig.add_subplot(grid[0, k])
        top.plot(xs, unit(c.measured), ".", ms=3, color="#444", label="measured")
        top.plot(xs, unit(c.model), "-", lw=1.2, color="#1f77b4", label="fitted model")
        top.set_ylabel(f"{c.column} [{unit.label}]" if unit.label else c.column)
        top.set_title(c.column, fontsize=10)
        top.grid(True, alpha=0.3)
        if k == 0:
            top.legend(fontsize=7, loc="best")
        bottom = fig.add_subplot(grid[1, k], sharex=top)
        z = c.normalized
        for band, alpha in ((3.0, 0.12), (1.0, 0.22)):
            bottom.axhspan(-band, band, color="#2ca02c", alpha=alpha, lw=0)
        bottom.axhline(0.0, color="#666", lw=0.8)
        out = np.abs(z) > 3
        bottom.plot(xs[~out], z[~out], ".", ms=3, color="#333")
        bottom.plot(xs[out], z[out], ".", ms=5, color="#d62728")
        bottom.set_ylabel("residual / sigma")
        xunit = display_unit(c.x_unit, xs) if c.x_unit else None
        if xunit is not None and xunit.factor != 1.0:
            ticks = bottom.get_xticks()
            bottom.set_xticks(ticks)
            bottom.set_xticklabels([_num(float(t) * xunit.factor, 3) for t in ticks])
            bottom.set_xlim(xs.min() - 0.02 * np.ptp(xs), xs.max() + 0.02 * np.ptp(xs))
        label = c.x_label + (f" [{xunit.label}]" if xunit is not None and xunit.label else "")
        bottom.set_xlabel(label)
        bottom.grid(True, alpha=0.3)
    first = columns[0]
    held = " (held back: predicted)" if first.held_back else ""
    fig.suptitle(f"{first.experiment}: {first.channel} ({first.kind}){held}", fontsize=11)
    return fig


def profile_figure(profile: Profile, unit: str) -> Figure:
    """chi2 - chi2_min along one parameter, with the delta chi2 = 1 level."""
    fig = _figure(4.8, 3.4)
    ax = fig.add_subplot()
    ax.plot(profile.values, profile.chi2 - profile.chi2_min, "o-")
    ax.axhline(1.0, color="#d62728", lw=0.8, ls="--", label="delta chi2 = 1 (1 sigma)")
    for v in profile.interval:
        if v is not None:
            ax.axvline(v, color="#d62728", lw=0.6)
    name = profile.path.removeprefix("parameters.")
    ax.set_xlabel(f"{name} [{unit}]" if unit and unit != "1" else name)
    ax.set_ylabel("chi2 - chi2_min")
    ax.set_title(f"profile of {name}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def _png(fig: Figure, path: Path) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    data = buf.getvalue()
    path.write_bytes(data)
    return data


def _fitted_header(result: FitResult, source: str) -> str:
    lines = [
        "# Fitted by frictionstage fit" + (f" from {source}" if source else ""),
        f"# chi2/dof = {result.chi2_per_dof:.4g} ({result.n_data} values, {result.dof} dof)",
    ]
    for e in result.estimates:
        p = e.parameter
        if e.identifiable:
            unit = p.unit if p.unit not in ("", "1") else ""
            lines.append(f"# {p.path} = {e.value:.6g} +- {e.stderr:.2g} {unit}".rstrip())
        else:
            lines.append(
                f"# {p.path} = {e.value:.6g}: NOT AN ESTIMATE, not identifiable ({e.note})"
            )
    return "\n".join(lines) + "\n"


def _with_header(path: Path, header: str) -> None:
    path.write_text(header + path.read_text(encoding="utf-8"), encoding="utf-8")


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


def write_fit(result: FitResult, folder: str | Path, *, source: str = "") -> list[Path]:
    """Write the fit's files into ``folder`` (it must exist); returns their paths."""
    folder = Path(folder)
    written: list[Path] = []
    header = _fitted_header(result, source)
    path = folder / "fitted.toml"
    result.problem.to_toml(path)
    _with_header(path, header)
    written.append(path)
    for name, problem in result.experiment_problems.items():
        p = folder / f"fitted-{_safe(name)}.toml"
        schedule = result.schedules.get(name)
        if schedule is None:
            problem.to_toml(p, run={"duration": result.durations[name]})
        else:
            problem.to_toml(p, run={"schedule": schedule.to_list()})
        _with_header(p, header)
        written.append(p)
    data = result.to_dict()
    data["source"] = source
    figures: list[tuple[str, str, bytes]] = []
    groups: dict[tuple[str, str], list[ChannelFit]] = {}
    for c in result.channels:
        groups.setdefault(_channel_key(c), []).append(c)
    for (exp, chan), cols in groups.items():
        name = f"residuals-{_safe(exp)}-{_safe(chan)}.png"
        png = _png(residual_figure(cols), folder / name)
        caption = f"{exp}: {chan}" + (" (held back)" if cols[0].held_back else "")
        figures.append((name, caption, png))
        written.append(folder / name)
    for prof in result.profiles:
        est = result.estimate(prof.path)
        name = f"profile-{_safe(est.parameter.name)}.png"
        png = _png(profile_figure(prof, est.parameter.unit), folder / name)
        figures.append((name, f"profile of {est.parameter.name}", png))
        written.append(folder / name)
    data["files"] = [p.name for p in written] + ["fit.json", "fit.html"]
    (folder / "fit.json").write_text(json.dumps(_jsonable(data), indent=2) + "\n")
    written.append(folder / "fit.json")
    (folder / "fit.html").write_text(render_html(result, figures, source), encoding="utf-8")
    written.append(folder / "fit.html")
    return written


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


# ---------------------------------------------------------------------------- the page
def _value_text(value: float | None, unit: str) -> str:
    if value is None:
        return "-"
    return f"{_num(value, 5)} {_e(unit) if unit not in ('', '1') else ''}".rstrip()


def _parameters_table(result: FitResult) -> str:
    rows = []
    for e in result.estimates:
        p = e.parameter
        bounds = (
            f"{_num(p.lower) if p.lower is not None else '-inf'} : "
            f"{_num(p.upper) if p.upper is not None else 'inf'}"
        )
        if e.identifiable:
            rel = f"{100 * e.relative_error:.2g} %" if e.relative_error is not None else "-"
            lo, hi = e.interval or (None, None)
            verdict = "identified" + (" (at a bound)" if e.at_bound else "")
            css = "ok"
            if not e.reliable:
                verdict += "; the linearised error is unreliable (see a profile)"
                css = "bad"
            cells = (
                f"<td>{_value_text(e.value, p.unit)}</td><td>{_value_text(e.stderr, p.unit)}</td>"
                f"<td>{rel}</td><td>{_num(lo, 5)} to {_num(hi, 5)}</td>"
                f'<td class="{css}">{verdict}</td>'
            )
        else:
            cells = (
                f'<td colspan="4" class="why">not an estimate (the fit ended at '
                f"{_value_text(e.value, p.unit)})</td>"
                f'<td class="bad">not identifiable: {_e(e.note)}</td>'
            )
        rows.append(
            f"<tr><td><b>{_e(p.name)}</b><br><code>{_e(p.path)}</code></td>"
            f"<td>{_value_text(p.start, p.unit)}</td><td>{_e(bounds)} ({_e(p.scale)})</td>"
            f"{cells}</tr>"
        )
    return (
        '<table class="params"><tr><th>parameter</th><th>start</th><th>bounds (scale)</th>'
        "<th>estimate</th><th>standard error</th><th>relative</th><th>1-sigma interval</th>"
        f"<th>verdict</th></tr>{''.join(rows)}</table>"
    )


def _corr_color(v: float) -> str:
    if not math.isfinite(v):
        return "#eee"
    a = min(1.0, abs(v))
    if v >= 0:
        return f"rgb({255 - int(150 * a)},{255 - int(120 * a)},255)"
    return f"rgb(255,{255 - int(150 * a)},{255 - int(150 * a)})"


def _corr_text(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.3f}"


def _correlation_table(result: FitResult) -> str:
    names = [e.parameter.name for e in result.estimates]
    head = "".join(f"<th>{_e(n)}</th>" for n in names)
    rows = []
    for i, n in enumerate(names):
        cells = "".join(
            f'<td style="background:{_corr_color(v)}">{_corr_text(v)}</td>'
            for v in result.correlation[i]
        )
        rows.append(f"<tr><th>{_e(n)}</th>{cells}</tr>")
    return f'<table class="corr"><tr><th></th>{head}</tr>{"".join(rows)}</table>'


def _combinations(result: FitResult) -> str:
    if not result.combinations:
        return "<p>None: the data determine every direction in parameter space.</p>"
    items = []
    for c in result.combinations:
        value = ""
        if c.value is not None and c.stderr is not None:
            value = (
                f" Determined: <b>{_e(c.determined)} = {_num(c.value, 5)} +- "
                f"{_num(c.stderr, 2)}</b>"
                + ("" if c.reliable else " (linearised error unreliable: see a profile)")
                + "."
            )
        kind = "structural (exactly)" if c.kind == "structural" else "practical (beyond the data)"
        items.append(f"<li>{_e(c.text)} <span class='note'>[{kind}]</span>.{value}</li>")
    return f"<ul>{''.join(items)}</ul>"


def _strong(result: FitResult) -> str:
    pairs = result.strong_correlations()
    if not pairs:
        return ""
    items = "".join(
        f"<li>{_e(a)} and {_e(b)}: {r:+.4f}; the data determine mostly a combination of the "
        "two (each is still within its stated error)</li>"
        for a, b, r in pairs
    )
    return f"<ul>{items}</ul>"


def _residual_table(result: FitResult) -> str:
    rows = []
    for c in result.channels:
        n = c.norms()
        unit = display_unit(c.unit, np.asarray([n["rms"], n["max_abs"], n["sigma"]]))
        # beyond the noise: chi2 above its mean by 3 standard deviations
        cls = ' class="bad"' if n["chi2"] > n["n"] + 3 * math.sqrt(2 * n["n"]) else ""
        rows.append(
            f"<tr><td>{_e(c.experiment)}{' (held back)' if c.held_back else ''}</td>"
            f"<td>{_e(c.channel)}</td><td>{_e(c.column)}</td><td>{n['n']}</td>"
            f"<td>{_e(unit.text(n['sigma']))}</td><td>{_e(unit.text(n['rms']))}</td>"
            f"<td>{_e(unit.text(n['max_abs']))}</td><td{cls}>{n['rms_over_sigma']:.3g}</td></tr>"
        )
    return (
        "<table><tr><th>experiment</th><th>channel</th><th>column</th><th>values</th>"
        "<th>stated sigma</th><th>rms residual</th><th>largest residual</th>"
        f"<th>rms / sigma</th></tr>{''.join(rows)}</table>"
    )


def _validation(result: FitResult) -> str:
    if not result.validation:
        return (
            "<p>No experiment was held back (mark one <code>validate = true</code>, or give "
            "<code>--validate FILE</code>).</p>"
        )
    rows = "".join(
        f"<tr><td>{_e(v.experiment)}</td><td>{v.n_data}</td><td>{_num(v.chi2, 4)}</td>"
        f"<td>{_num(v.rms_over_sigma, 3)}</td>"
        f"<td class='{'ok' if v.ok else 'bad'}'>"
        f"{'within its noise' if v.ok else _e(v.status)}</td></tr>"
        for v in result.validation
    )
    return (
        "<table><tr><th>held-back experiment</th><th>values</th><th>chi2</th>"
        f"<th>rms residual / sigma</th><th>prediction</th></tr>{rows}</table>"
    )


_SCRIPT = """
(function () {
  var figs = document.querySelectorAll("figure.residuals");
  var el = document.getElementById("nfig");
  if (el) el.textContent = figs.length + " residual plots";
})();
"""

_STYLE = """<style>
table.params td.why, td.why { text-align: left; color: #555; }
td.ok { color: #060; text-align: left; } td.bad, p.bad { color: #a00; text-align: left; }
table.corr td { min-width: 4em; }
figure.residuals img, figure.profile img { max-width: 100%; border: 1px solid #ddd; }
figure.residuals, figure.profile { max-width: 1100px; margin: 0.8em 0; }
.verdict { font-size: 1.05em; padding: 0.5em 0.8em; border-left: 4px solid #888; }
.verdict.good { border-color: #2ca02c; } .verdict.poor { border-color: #d62728; }
</style>"""


def _nonlinear(result: FitResult) -> str:
    note = result.linearity_note()
    return f'<br><span class="bad">{_e(note.capitalize())}.</span>' if note else ""


def _not_converged(result: FitResult) -> str:
    if result.converged:
        return ""
    return (
        f'<br><span class="bad">The optimiser stopped before converging '
        f"({_e(result.optimizer)}): raise --max-evaluations or start nearer.</span>"
    )


def render_html(result: FitResult, figures: list[tuple[str, str, bytes]], source: str = "") -> str:
    """The fit's page: the verdict, the estimates, what cannot be separated, the quality
    against the stated noise, the correlations, the residual plots, the validation."""
    good = result.identifiable and result.noise_consistent and result.converged and result.linear
    figs = []
    for name, caption, png in figures:
        cls = "profile" if name.startswith("profile-") else "residuals"
        data = base64.b64encode(png).decode("ascii")
        figs.append(
            f'<figure class="{cls}"><img alt="{_e(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_e(caption)} (<code>{_e(name)}</code>)</figcaption></figure>"
        )
    for prof in result.profiles:
        lo, hi = prof.interval
        show = "open" if lo is None else _num(lo, 6), "open" if hi is None else _num(hi, 6)
        figs.append(
            f"<p>Profile of <code>{_e(prof.path)}</code>: delta chi2 &lt;= 1 on "
            f"[{show[0]}, {show[1]}]"
            + (f'; <span class="bad">{_e(prof.note)}</span>' if prof.note else "")
            + ".</p>"
        )
    body = f"""{_STYLE}
<h1>Fit{": " + _e(source) if source else ""}</h1>
<p class="verdict {"good" if good else "poor"}">{_e(result.verdict().capitalize())}.<br>
{_e(result.noise_note())}.{_not_converged(result)}{_nonlinear(result)}</p>
<h2>Estimates</h2>
<p class="note">Standard errors from the Jacobian at the optimum, under the stated noise of
each channel (not scaled by chi2/dof); for a log-scaled parameter the interval is
value &times; exp(&plusmn;&sigma;<sub>u</sub>).</p>
{_parameters_table(result)}
<h2>What the data cannot separate</h2>
{_combinations(result)}
<h2>Fit quality</h2>
<p>chi2 = {_num(result.chi2, 6)} over {result.n_data} values, {result.dof} degrees of
freedom: chi2/dof = <b>{_num(result.chi2_per_dof, 4)}</b>.  {result.evaluations} model runs
in {result.wall_time_s:.1f} s on {_e(result.scheduler)}; {_e(result.optimizer)}.</p>
{_residual_table(result)}
<h2>Correlations</h2>
{_correlation_table(result)}
{_strong(result)}
<h2>Validation</h2>
{_validation(result)}
<h2>Residuals</h2>
<p class="note" id="nfig"></p>
{"".join(figs)}
<h2>The fitted problem</h2>
<pre class="study">{_e(result.problem.to_toml_string())}</pre>
"""
    counts = json.dumps({"identifiable": result.identifiable, "chi2_per_dof": result.chi2_per_dof})
    return _PAGE.format(
        title=_e(f"fit {source}".strip()), data=_e(counts), body=body, script=_SCRIPT
    )
