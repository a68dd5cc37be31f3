"""The datasheet's outputs: ``datasheet.json``, one HTML page, PNG and SVG figures, and
``problem.toml``.

The figures follow an engineer's conventions: the force-velocity curve with the stall and
maximum-power points marked (power on a second axis), velocity against direction on a
polar axis with the worst direction marked, and the step per cycle against amplitude near
the contact threshold on logarithmic axes.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from frictionstage.datasheet.sheet import Datasheet, _conditions
from frictionstage.params import ParameterError

__all__ = ["write_datasheet", "write_comparison", "FIGURES"]

#: The figure files (without extension) and their captions.
FIGURES: dict[str, str] = {
    "velocity_amplitude": "No-load velocity against drive amplitude",
    "velocity_frequency": "No-load velocity against drive frequency",
    "polar_velocity": "Speed against steered direction",
    "force_velocity": "Force-velocity curve along x",
    "torque_speed": "Torque-speed curve about z",
    "resolution": "Step per cycle near the contact threshold",
}

_SCALE = {"m/s": (1e3, "mm/s"), "rad/s": (1e3, "mrad/s")}


def _figure(width: float = 6.4, height: float = 4.0) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _plot_sweeps(sheet: Datasheet, key: str, xlabel: str, xname: str) -> Figure:
    fig = _figure(9.0, 3.2)
    axes = sheet.figures["no_load_velocity"]["axes"]
    for k, (axis, entry) in enumerate(axes.items()):
        ax = fig.add_subplot(1, len(axes), k + 1)
        scale, unit = _SCALE[entry["unit"]]
        ax.plot(entry[xname], np.asarray(entry[key]) * scale, "o-")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"{'omega' if axis == 'theta' else 'v' + axis} [{unit}]")
        ax.set_title(axis)
        ax.grid(True, alpha=0.3)
    return fig


def plot_polar(sheet: Datasheet) -> Figure:
    """Speed against steered direction (polar), worst direction marked."""
    d = sheet.figures["direction"]
    fig = _figure(4.8, 4.8)
    ax = fig.add_subplot(projection="polar")
    ang = np.radians(np.asarray(d["steered_direction_deg"] + d["steered_direction_deg"][:1]))
    speed = np.asarray(d["speed_m_s"] + d["speed_m_s"][:1]) * 1e3
    ax.plot(ang, speed, "o-", label="speed")
    if not d["isotropic"]:
        ax.plot(
            [math.radians(d["worst_direction_deg"])],
            [d["min_speed_m_s"] * 1e3],
            "rv",
            ms=10,
            label=f"worst {d['worst_direction_deg']:.0f} deg",
        )
    else:
        ax.plot([], [], " ", label=f"isotropic within {100 * d['anisotropy']:.1g}%")
    ax.set_ylim(0, 1.1 * speed.max())
    ax.set_title("speed [mm/s] against steered direction [deg]")
    ax.legend(loc="lower left", fontsize=8)
    return fig


def plot_force_curve(curve: dict) -> Figure:
    """Velocity and output power against load, stall and maximum power marked."""
    scale, vunit = _SCALE[curve["velocity_unit"]]
    funit = curve["load_unit"]
    f = np.asarray(curve["load"])
    v = np.asarray(curve["velocity"]) * scale
    p = np.asarray(curve["output_power_W"]) * 1e3
    fig = _figure()
    ax = fig.add_subplot()
    ax.plot(f, v, "o-", color="C0", label="velocity")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.plot([curve["stall"]], [0.0], "ks", ms=8, label=f"stall {curve['stall']:.4g} {funit}")
    ax.plot(
        [curve["held_stage"]["force"]],
        [0.0],
        "rx",
        ms=10,
        label=f"held stage {curve['held_stage']['force']:.4g} {funit}",
    )
    name = "torque" if curve["axis"] == "theta" else "load"
    ax.set_xlabel(f"{name} against the motion [{funit}]")
    ax.set_ylabel(f"{'angular velocity' if curve['axis'] == 'theta' else 'velocity'} [{vunit}]")
    ax.grid(True, alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(f, p, "^--", color="C1", label="output power")
    ax2.plot(
        [curve["load_at_max_power"]],
        [curve["max_output_power_W"] * 1e3],
        "o",
        color="C3",
        ms=9,
        label=f"max power {curve['max_output_power_W'] * 1e3:.3g} mW",
    )
    ax2.set_ylabel("output power [mW]")
    ax2.set_ylim(bottom=min(0.0, float(np.min(p)) * 1.1))
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="upper right")
    return fig


def plot_resolution(sheet: Datasheet) -> Figure:
    """Step per cycle against amplitude above the threshold (log-log)."""
    r = sheet.figures["resolution"]
    a = np.asarray(r["amplitude_V"]) - r["threshold_amplitude_V"]
    s = np.asarray(r["step_per_cycle_m"])
    fig = _figure()
    ax = fig.add_subplot()
    keep = s > 0
    ax.loglog(a[keep], s[keep] * 1e9, "o-")
    ax.set_xlabel(f"amplitude above the threshold {r['threshold_amplitude_V']:.4g} V [V]")
    ax.set_ylabel("step per cycle [nm]")
    ax.grid(True, which="both", alpha=0.3)
    return fig


def figures_of(sheet: Datasheet) -> dict[str, Figure]:
    """Every figure of the datasheet, by file name."""
    out = {
        "velocity_amplitude": _plot_sweeps(
            sheet, "velocity_against_amplitude", "amplitude [V]", "amplitude_V"
        ),
        "velocity_frequency": _plot_sweeps(
            sheet, "velocity_against_frequency", "frequency [Hz]", "frequency_Hz"
        ),
        "polar_velocity": plot_polar(sheet),
        "force_velocity": plot_force_curve(sheet.figures["force_velocity"]),
    }
    if "torque_speed" in sheet.figures:
        out["torque_speed"] = plot_force_curve(sheet.figures["torque_speed"])
    out["resolution"] = plot_resolution(sheet)
    return out


def _json_ready(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if value is None:
        return "-"
    return str(value)


#: The conditions every figure shares, stated once above the table; a row states the rest.
_COMMON = ("preset", "friction", "normal_contact", "gap_m", "drive", "ellipse_ratio", "start")


def _conditions_text(cond: dict, base: dict | None = None) -> str:
    """The conditions that are not those stated above the table (``base``)."""
    base = base or {}
    return "; ".join(
        f"{k} = {_fmt(v)}"
        for k, v in cond.items()
        if k not in _COMMON and (k not in base or base[k] != v)
    )


#: A row of the summary table: (figure, value, conditions).
_Row = tuple[str, str, str]


def _velocity_rows(nl: dict, base: dict) -> list[_Row]:
    """No-load velocity and start-up of each axis measured at the nominal drive."""
    rows = []
    cond = _conditions_text(nl["conditions"], base)
    for axis, e in nl["axes"].items():
        if "no_load_velocity" not in e:
            continue
        scale, unit = _SCALE[e["unit"]]
        rows.append(
            (
                f"no-load velocity, {axis}",
                f"{e['no_load_velocity'] * scale:.5g} {unit} (step {e['step_per_cycle']:.4g} "
                f"{'rad' if axis == 'theta' else 'm'}/cycle)",
                cond,
            )
        )
        rows.append(
            (
                f"start-up to 90% of steady velocity, {axis}",
                f"{e['startup_cycles_to_90_percent']} cycle(s) (first cycle "
                f"{100 * e['first_cycle_fraction_of_steady']:.1f}% of steady)",
                cond,
            )
        )
    return rows


def _direction_row(d: dict, base: dict) -> _Row:
    """Speed against direction: isotropic, or the best and the worst direction."""
    return (
        "speed against direction",
        (
            f"{d['max_speed_m_s'] * 1e3:.5g} mm/s in every direction (anisotropy "
            f"{100 * d['anisotropy']:.2g}%): isotropic, no worst direction"
            if d["isotropic"]
            else f"max {d['max_speed_m_s'] * 1e3:.5g} mm/s at {d['max_direction_deg']:.0f} "
            f"deg, min {d['min_speed_m_s'] * 1e3:.5g} mm/s at "
            f"{d['worst_direction_deg']:.0f} deg (worst); anisotropy "
            f"{100 * d['anisotropy']:.3g}%"
        ),
        _conditions_text(d["conditions"], base),
    )


def _curve_rows(key: str, c: dict, base: dict) -> list[_Row]:
    """Stall, maximum output power and efficiency of the force-velocity (``key``
    ``force_velocity``) or torque-speed (``torque_speed``) curve ``c``."""
    u = c["load_unit"]
    h = c["held_stage"]
    cond = _conditions_text(c["conditions"], base)
    label = "stall torque" if key == "torque_speed" else "stall force"
    return [
        (
            label,
            f"{c['stall']:.5g} {u} (held stage {h['force']:.5g} {u}, "
            f"{100 * h['relative_difference_to_stall']:+.3g}%)",
            cond + "; " + h["method"],
        ),
        (
            f"maximum output power ({'torque' if key == 'torque_speed' else 'force'})",
            f"{c['max_output_power_W'] * 1e3:.4g} mW at {c['load_at_max_power']:.4g} {u}",
            cond,
        ),
        (
            f"efficiency, maximum ({key.replace('_', '-')})",
            f"{c['max_efficiency']:.3e}",
            c["efficiency_definition"] + "; " + cond,
        ),
    ]


def _working_row(w: dict, base: dict) -> _Row:
    """Velocity at the working load."""
    return (
        "velocity at working load",
        f"{w['velocity_m_s'] * 1e3:.5g} mm/s at {w['load_N']:.4g} N "
        f"({100 * w['fraction_of_stall']:.0f}% of stall)",
        _conditions_text(w["conditions"], base),
    )


def _holding_rows(holding: dict) -> list[_Row]:
    """Holding force of each law, drive off and tips pressed (or that it cannot hold)."""
    rows = []
    for name, h in holding.items():
        if not h["holds"]:
            rows.append((f"holding force ({name})", "cannot hold", h["statement"]))
            continue
        for key, label in (("drive_off", "drive off"), ("dc_pressed", "tips pressed")):
            fig = h[key]
            if "stairs" not in fig:
                value, text = f"{_fmt(fig['holding_force_N'])} N", fig["statement"]
            else:
                value = (
                    f"{fig['holding_force_N']:.5g} N "
                    f"({'confirmed' if fig['confirmed'] else 'NOT confirmed'} by the load "
                    f"stairs; {abs(fig['presliding_displacement_m']) * 1e6:.3g} um of "
                    "presliding up to 95%)"
                )
                text = "; ".join(t for t in (fig.get("statement", ""), fig["method"]) if t)
            rows.append((f"holding force, {label} ({name})", value, text))
    return rows


def _resolution_rows(r: dict, base: dict) -> list[_Row]:
    """Contact threshold amplitude and the smallest step per cycle measured."""
    return [
        (
            "contact threshold amplitude",
            f"{r['threshold_amplitude_V']:.5g} V",
            r["threshold_method"],
        ),
        (
            "smallest step per cycle measured",
            f"{r['smallest_step_m'] * 1e9:.4g} nm at {r['amplitude_V'][0]:.5g} V",
            _conditions_text(r["conditions"], base),
        ),
    ]


def _incremental_row(mim: dict, base: dict) -> _Row:
    """Minimum incremental motion, with every step size tried."""
    tried = ", ".join(
        f"{e['step_m'] * 1e9:g} nm: {'placed' if e['placed'] else 'not placed'} "
        f"(worst {100 * e['worst_relative_error']:.0f}%)"
        for e in mim["series"]
    )
    return (
        "minimum incremental motion",
        ("at most " if mim["bounded_by_smallest_tried"] else "")
        + f"{mim['minimum_incremental_motion_m'] * 1e9:.4g} nm",
        _conditions_text(mim["conditions"], base) + "; " + mim["method"] + "; " + tried,
    )


def _amplifier_rows(a: dict, base: dict) -> list[_Row]:
    """Peak element voltage and voltage rate, and the elements' currents and powers."""
    rows = [
        (
            "peak element voltage",
            f"{a['peak_element_voltage_V']:.5g} V (drive amplitude {a['drive_amplitude_V']:g} V)",
            a["method"],
        ),
        (
            "peak voltage rate",
            f"{a['peak_voltage_rate_V_s'] / 1e6:.5g} V/us",
            a["method"],
        ),
    ]
    if "peak_element_current_A" in a:
        rows.append(
            (
                "peak element current, reactive power (charging)",
                f"{a['peak_charging_current_A']:.4g} A; {a['element_reactive_power_VA']:.4g} VA "
                f"per element, {a['total_reactive_power_VA']:.4g} VA in all",
                a["capacitance"],
            )
        )
    if "moving" in a:
        mv = a["moving"]
        rows.append(
            (
                "element current while moving, apparent and real power",
                f"{mv['peak_element_current_A']:.4g} A peak ({mv['peak_charging_current_A']:.4g} A "
                f"charging, {mv['peak_motional_current_A']:.4g} A motional); "
                f"{mv['total_apparent_power_VA']:.4g} VA, {mv['real_power_W']:.4g} W in all",
                _conditions_text(mv["conditions"], base) + "; " + a["capacitance"],
            )
        )
    return rows


def _rows(sheet: Datasheet) -> list[_Row]:
    """(figure, value, conditions) rows of the summary table."""
    f = sheet.figures
    base = _conditions(sheet.problem)
    rows = _velocity_rows(f["no_load_velocity"], base)
    rows.append(_direction_row(f["direction"], base))
    for key in ("force_velocity", "torque_speed"):
        if key in f:
            rows += _curve_rows(key, f[key], base)
    if "working_point" in f:
        rows.append(_working_row(f["working_point"], base))
    rows += _holding_rows(f["holding"])
    rows += _resolution_rows(f["resolution"], base)
    if "minimum_incremental_motion" in f:
        rows.append(_incremental_row(f["minimum_incremental_motion"], base))
    rows += _amplifier_rows(f["amplifier"], base)
    return rows


def _page(sheet: Datasheet, images: dict[str, bytes]) -> str:
    pb = sheet.problem
    title = f"Datasheet: {pb.preset or 'custom'} stage, {pb.n_actuators} actuators"
    rows = "\n".join(
        f"<tr><td>{html.escape(a)}</td><td><b>{html.escape(b)}</b></td>"
        f"<td class='c'>{html.escape(c)}</td></tr>"
        for a, b, c in _rows(sheet)
    )
    figs = "\n".join(
        f"<figure><img alt='{html.escape(FIGURES[name])}' src='data:image/png;base64,"
        f"{base64.b64encode(png).decode()}'><figcaption>{html.escape(FIGURES[name])}"
        "</figcaption></figure>"
        for name, png in images.items()
    )
    desc = pb.model.describe(pb.parameters)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; max-width: 1150px; }}
table {{ border-collapse: collapse; width: 100%; font-size: 0.9em; }}
td, th {{ border: 1px solid #bbb; padding: 0.3em 0.5em; vertical-align: top; }}
td.c {{ color: #555; font-size: 0.85em; }}
figure {{ display: inline-block; margin: 0.5em; }}
img {{ max-width: 540px; }}
</style></head><body>
<h1>{html.escape(title)}</h1>
<p>Computed by frictionstage from the full hybrid model: friction law
<b>{html.escape(str(desc["friction"]))}</b>, normal contact {html.escape(desc["normal_contact"])},
gap {pb.parameters.gap:.3g} m, kinematics {html.escape(desc["kinematics"])}, tripod
{html.escape(desc["tripod"])}. Every figure below is stated with its conditions; the whole
problem is in problem.toml beside this page and every number in datasheet.json.</p>
<p><b>Conditions of every figure</b> unless its row says otherwise:
{html.escape("; ".join(f"{k} = {_fmt(v)}" for k, v in _conditions(pb).items()))}.</p>
<table><tr><th>figure</th><th>value</th><th>conditions</th></tr>
{rows}
</table>
{figs}
</body></html>
"""


def write_datasheet(sheet: Datasheet, folder: str | Path) -> list[Path]:
    """Write ``datasheet.json``, ``datasheet.html``, the figures (PNG and SVG) and
    ``problem.toml`` into ``folder`` (made if missing; files of the same names in it are
    replaced); returns the files written."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ParameterError(f"folder: {str(folder)!r} exists and is not a folder")
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    path = folder / "datasheet.json"
    path.write_text(json.dumps(_json_ready(sheet.to_dict()), indent=2), encoding="utf-8")
    written.append(path)
    images: dict[str, bytes] = {}
    for name, fig in figures_of(sheet).items():
        for ext in ("png", "svg"):
            out = folder / f"{name}.{ext}"
            fig.savefig(out, dpi=110)
            written.append(out)
        images[name] = (folder / f"{name}.png").read_bytes()
    path = folder / "datasheet.html"
    path.write_text(_page(sheet, images), encoding="utf-8")
    written.append(path)
    path = folder / "problem.toml"
    sheet.problem.to_toml(path)
    written.append(path)
    return written


def _summary_numbers(sheet: Datasheet) -> dict[str, tuple[float, str]]:
    f = sheet.figures
    out: dict[str, tuple[float, str]] = {}
    for axis, e in f["no_load_velocity"]["axes"].items():
        if "no_load_velocity" in e:
            out[f"no-load velocity {axis}"] = (e["no_load_velocity"], e["unit"])
    d = f["direction"]
    out["max speed"] = (d["max_speed_m_s"], "m/s")
    out["min speed (worst direction)"] = (d["min_speed_m_s"], "m/s")
    out["anisotropy"] = (d["anisotropy"], "1")
    for key, label in (("force_velocity", "stall force"), ("torque_speed", "stall torque")):
        if key in f:
            c = f[key]
            out[label] = (c["stall"], c["load_unit"])
            out[f"{label}, held stage"] = (c["held_stage"]["force"], c["load_unit"])
            out[f"max output power ({key.replace('_', '-')})"] = (c["max_output_power_W"], "W")
            out[f"max efficiency ({key.replace('_', '-')})"] = (c["max_efficiency"], "1")
    out["threshold amplitude"] = (f["resolution"]["threshold_amplitude_V"], "V")
    out["smallest step per cycle"] = (f["resolution"]["smallest_step_m"], "m")
    out["peak element voltage"] = (f["amplifier"]["peak_element_voltage_V"], "V")
    out["peak voltage rate"] = (f["amplifier"]["peak_voltage_rate_V_s"], "V/s")
    if "peak_element_current_A" in f["amplifier"]:
        out["peak element current"] = (f["amplifier"]["peak_element_current_A"], "A")
        out["reactive power, all elements"] = (f["amplifier"]["total_reactive_power_VA"], "VA")
    if "moving" in f["amplifier"]:
        out["electrical power while moving"] = (f["amplifier"]["moving"]["real_power_W"], "W")
    return out


def write_comparison(sheet: Datasheet, other: Datasheet, folder: str | Path) -> list[Path]:
    """Put two designs side by side: ``other``'s datasheet in ``folder/other``, and
    ``comparison.json``, ``comparison.html`` and overlaid force-velocity and polar figures
    (PNG and SVG) in ``folder``."""
    folder = Path(folder)
    written = write_datasheet(other, folder / "other")
    a, b = _summary_numbers(sheet), _summary_numbers(other)
    names = [k for k in a if k in b]
    label_a = f"{sheet.problem.preset or 'this'} ({sheet.problem.n_actuators} actuators)"
    label_b = f"{other.problem.preset or 'other'} ({other.problem.n_actuators} actuators)"
    table = {k: {"unit": a[k][1], "this": a[k][0], "other": b[k][0]} for k in names}
    path = folder / "comparison.json"
    path.write_text(
        json.dumps(_json_ready({"this": label_a, "other": label_b, "figures": table}), indent=2),
        encoding="utf-8",
    )
    written.append(path)
    images: dict[str, bytes] = {}
    fig = _figure()
    ax = fig.add_subplot()
    for s, label in ((sheet, label_a), (other, label_b)):
        c = s.figures["force_velocity"]
        ax.plot(c["load"], np.asarray(c["velocity"]) * 1e3, "o-", label=label)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("load against the motion along x [N]")
    ax.set_ylabel("velocity [mm/s]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    images["compare_force_velocity"] = _save(fig, folder / "compare_force_velocity", written)
    fig = _figure(4.8, 4.8)
    ax = fig.add_subplot(projection="polar")
    for s, label in ((sheet, label_a), (other, label_b)):
        d = s.figures["direction"]
        ang = np.radians(np.asarray(d["steered_direction_deg"] + d["steered_direction_deg"][:1]))
        ax.plot(ang, np.asarray(d["speed_m_s"] + d["speed_m_s"][:1]) * 1e3, "o-", label=label)
    top = max(max(s.figures["direction"]["speed_m_s"]) for s in (sheet, other))
    ax.set_ylim(0, 1.1e3 * top)
    ax.set_title("speed [mm/s] against steered direction [deg]")
    ax.legend(loc="lower left", fontsize=8)
    images["compare_polar"] = _save(fig, folder / "compare_polar", written)
    rows = "\n".join(
        f"<tr><td>{html.escape(k)}</td><td>{t['this']:.6g}</td><td>{t['other']:.6g}</td>"
        f"<td>{html.escape(t['unit'])}</td></tr>"
        for k, t in table.items()
    )
    figs = "\n".join(
        f"<figure><img alt='{name}' src='data:image/png;base64,"
        f"{base64.b64encode(png).decode()}'></figure>"
        for name, png in images.items()
    )
    path = folder / "comparison.html"
    path.write_text(
        f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Datasheet comparison</title>
<style>body {{ font-family: sans-serif; margin: 1.5em; }} td, th {{ border: 1px solid #bbb;
padding: 0.3em 0.6em; }} table {{ border-collapse: collapse; }} img {{ max-width: 540px; }}
</style></head><body><h1>Datasheet comparison</h1>
<p>Each design's own conditions: datasheet.html and other/datasheet.html.</p>
<table><tr><th>figure</th><th>{html.escape(label_a)}</th><th>{html.escape(label_b)}</th>
<th>unit</th></tr>{rows}</table>{figs}</body></html>
""",
        encoding="utf-8",
    )
    written.append(path)
    return written


def _save(fig: Figure, stem: Path, written: list[Path]) -> bytes:
    for ext in ("png", "svg"):
        fig.savefig(stem.with_suffix(f".{ext}"), dpi=110)
        written.append(stem.with_suffix(f".{ext}"))
    return stem.with_suffix(".png").read_bytes()
