"""Reproduce thesis chapter 4: the three cases, figures 9-32, and a report that checks every claim.

:func:`reproduce` runs the linear, rotation and combined cases of
:data:`frictionstage.scenarios.THESIS_CASES` with the converged default solver, reruns each with
the tolerance tightened 100x and with the thesis's own ``ode45`` settings
(:func:`frictionstage.scenarios.thesis_solver_run`), and writes ``fig09.png`` ... ``fig32.png``
and ``report.md`` into a folder.  The folder is written under a temporary name beside the target
and renamed into place only when complete, so a failed run never leaves a folder that looks
finished.

Examples
--------
>>> numbers = reproduce("chapter4")  # doctest: +SKIP
>>> all(numbers["verdicts"].values())  # doctest: +SKIP
True
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from frictionstage.drive import STEERABLE, DriveSignal
from frictionstage.engine.layout import I_FCZ as FCZ
from frictionstage.engine.layout import I_THETA as THETA
from frictionstage.engine.layout import I_X as X
from frictionstage.engine.layout import I_Y as Y
from frictionstage.outputs import check_output_folder, output_folder
from frictionstage.params import THESIS_CITATION, ParameterError, StageParameters
from frictionstage.plots import plot_schematic, plot_time_response, plot_voltages, plot_xy
from frictionstage.problem import Problem
from frictionstage.scenarios import (
    THESIS_CASES,
    THESIS_ODE45,
    ThesisCase,
    ThesisSolverResult,
    thesis_solver_run,
)
from frictionstage.simulate import simulate, summary

__all__ = ["SAMPLE_INTERVAL", "THRESHOLDS", "reproduce"]

#: Output sample interval of the converged runs [s].
SAMPLE_INTERVAL = 1e-6

#: Pass thresholds of the checks (SI units unless the name says otherwise).
THRESHOLDS: dict[str, float] = {
    # Rounding level of a quantity that is zero by symmetry.
    "zero_angle_rad": 1e-15,
    "zero_displacement_m": 1e-15,
    "zero_velocity_m_s": 1e-15,
    "direction_deg": 1e-9,
    "equal_voltages_V": 1e-9,
    # "Almost zero" velocity at the end of a non-contact period, relative to the peak.
    "near_zero_fraction": 0.01,
    # Free-flight decay against exp(-t b / M), relative to the value at contact end.
    "free_decay_relative": 1e-6,
    # Displacement against the integral of the velocity (trapezoid on the samples), relative.
    "integral_relative": 1e-4,
    # "Non-zero": a million times the rounding level, and far above it in velocity.
    "nonzero_displacement_m": 1e-9,
    "nonzero_angle_rad": 1e-9,
    "nonzero_velocity_m_s": 1e-6,
    "nonzero_angular_velocity_rad_s": 1e-6,
    # Energy balance left unexplained, relative to the input work.
    "energy_relative": 1e-6,
    # Pose change when the tolerance is tightened 100x.
    "convergence_m": 1e-10,
    "convergence_rad": 1e-10,
}

_CAPTIONS = {
    "schematic": "Schematic view of the stage ({motion})",
    "time_x": "Time response of x velocity v_sx and displacement x_s ({motion})",
    "time_y": "Time response of y velocity v_sy and displacement y_s ({motion})",
    "time_theta": "Time response of angular velocity v_s_theta and angle theta_s ({motion})",
    "xy": "Trajectory of the stage in the XY plane ({motion})",
    "voltages_1": "Voltage inputs of the first actuation system ({motion})",
    "voltages_2": "Voltage inputs of the second actuation system ({motion})",
    "voltages_3": "Voltage inputs of the third actuation system ({motion})",
}


@dataclass
class _CaseRuns:
    case: ThesisCase
    drive: DriveSignal
    ds: xr.Dataset
    tight: xr.Dataset
    thesis: ThesisSolverResult


@dataclass
class _Check:
    id: str
    case: str
    section: str
    claim: str
    measured: str
    passed: bool
    kind: str = "thesis"  # "thesis" (a claim of section 4) or "consistency"

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "case": self.case,
            "section": self.section,
            "claim": self.claim,
            "measured": self.measured,
            "passed": bool(self.passed),
            "kind": self.kind,
        }


# ---------------------------------------------------------------------------- helpers
def _say(progress: bool, text: str) -> None:
    if progress:
        print(f"reproduce: {text}", file=sys.stderr, flush=True)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges ``[start, stop)`` of the runs of True in a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _rise_and_decay(
    t: np.ndarray, v: np.ndarray, in_contact: np.ndarray, decay_rate: float
) -> dict[str, Any]:
    """How a stage velocity behaves in and out of contact.

    In contact it should rise (peak above its value when contact starts); out of contact no
    force acts on the stage, so it decays as ``exp(-decay_rate t)`` exactly.
    """
    contact_runs = _runs(in_contact)
    free_runs = _runs(~in_contact)
    peak = float(np.max(np.abs(v))) if v.size else 0.0
    rises = []
    for i0, i1 in contact_runs:
        start = float(v[i0 - 1]) if i0 > 0 else 0.0  # last free sample before the contact
        top = float(np.max(np.abs(v[i0:i1])))
        rises.append((start, top))
    decay_errors = []
    monotone = []
    end_fractions = []
    for i0, i1 in free_runs:
        seg_t, seg_v = t[i0:i1], v[i0:i1]
        pred = seg_v[0] * np.exp(-decay_rate * (seg_t - seg_t[0]))
        ref = abs(seg_v[0])
        err = float(np.max(np.abs(seg_v - pred)) / ref) if ref > 0 else float(np.max(np.abs(seg_v)))
        decay_errors.append(err)
        monotone.append(bool(np.all(np.diff(np.abs(seg_v)) <= 0.0)))
        # A complete non-contact period: between two contacts.
        if i0 > 0 and i1 < t.size and peak > 0:
            end_fractions.append(abs(float(seg_v[-1])) / peak)
    # Rises: the peak in contact is well above the value when the contact starts.
    rise_ok = bool(rises) and all(top > 0.0 and top > 10.0 * abs(s) for s, top in rises)
    return {
        "contact_periods": len(contact_runs),
        "free_periods": len(free_runs),
        "rises": rises,
        "peak": peak,
        "decay_error": max(decay_errors) if decay_errors else 0.0,
        "monotone": all(monotone),
        "end_fractions": end_fractions,
        "rise_ok": rise_ok,
    }


def _interp_state(t: np.ndarray, y: np.ndarray, at: float) -> np.ndarray:
    return np.array([np.interp(at, t, y[:, k]) for k in range(y.shape[1])])


def _g(value: float, digits: int = 4) -> str:
    """A number for the report, with ``digits`` significant digits."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if value == 0:
        return "0"
    return f"{value:.{digits}g}"


def _pose_diff(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Difference ``b - a`` of two poses (x, y, theta) [m, m, rad] and its relative size."""
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    r_a = math.hypot(a[0], a[1])
    return {
        "dx_m": float(d[0]),
        "dy_m": float(d[1]),
        "dtheta_rad": float(d[2]),
        "translation_m": float(math.hypot(d[0], d[1])),
        "relative_translation": (
            float(math.hypot(d[0], d[1]) / r_a)
            if r_a > 1e3 * THRESHOLDS["zero_displacement_m"]
            else None
        ),
        "relative_rotation": (
            float(abs(d[2]) / abs(a[2])) if abs(a[2]) > 1e3 * THRESHOLDS["zero_angle_rad"] else None
        ),
    }


def _command(out: Path, command: str | None) -> str:
    if command:
        return command
    if Path(sys.argv[0]).name == "frictionstage":
        return shlex.join(["frictionstage", *sys.argv[1:]])
    return f'python -c "from frictionstage.reproduce import reproduce; reproduce({str(out)!r})"'


# ---------------------------------------------------------------------------- numbers
def _case_numbers(runs: _CaseRuns, params: StageParameters) -> dict[str, Any]:
    ds, case = runs.ds, runs.case
    s = summary(ds)
    t = ds["time"].values
    y = ds["states"].values
    final = np.array([s["final"]["x_m"], s["final"]["y_m"], s["final"]["theta_rad"]])
    r = math.hypot(final[0], final[1])
    translates = r > 1e3 * THRESHOLDS["zero_displacement_m"]
    direction = math.degrees(math.atan2(final[1], final[0])) if translates else None
    period = runs.drive.period
    n_cycles = int(math.floor(case.duration / period * (1 + 1e-12)))
    t_a, t_b = (n_cycles - 1) * period, n_cycles * period
    pose_a = _interp_state(t, y[:, [X, Y, THETA]], t_a)
    pose_b = _interp_state(t, y[:, [X, Y, THETA]], t_b)
    step = pose_b - pose_a

    tight_final = np.array(_final_pose(runs.tight))
    thesis_final = runs.thesis.states[-1, [X, Y, THETA]]
    thesis_r = math.hypot(thesis_final[0], thesis_final[1])
    thesis_direction = (
        math.degrees(math.atan2(thesis_final[1], thesis_final[0]))
        if thesis_r > 1e3 * THRESHOLDS["zero_displacement_m"]
        else None
    )
    solver = s["solver"]
    return {
        "name": case.name,
        "title": case.title,
        "section": case.section,
        "directions_deg": list(case.directions_deg),
        "duration_s": case.duration,
        "figures": case.figure_numbers,
        "final": {"x_m": float(final[0]), "y_m": float(final[1]), "theta_rad": float(final[2])},
        "direction_deg": direction,
        "step_last_cycle": {
            "t_start_s": t_a,
            "t_end_s": t_b,
            "dx_m": float(step[0]),
            "dy_m": float(step[1]),
            "length_m": float(math.hypot(step[0], step[1])),
            "dtheta_rad": float(step[2]),
        },
        "max_abs": {
            "x_m": float(np.max(np.abs(ds["x_m"].values))),
            "y_m": float(np.max(np.abs(ds["y_m"].values))),
            "theta_rad": float(np.max(np.abs(ds["theta_rad"].values))),
            "vx_m_s": float(np.max(np.abs(ds["vx_m_s"].values))),
            "vy_m_s": float(np.max(np.abs(ds["vy_m_s"].values))),
            "omega_rad_s": float(np.max(np.abs(ds["omega_rad_s"].values))),
        },
        "peak_contact_force_N": [float(v) for v in s["peak_contact_force_N"]],
        "contact_periods": [int(v) for v in s["contact_periods"]],
        "solver": {
            "steps": int(solver["steps"]),
            "rejected_steps": int(solver["rejected_steps"]),
            "events": int(solver["events"]),
            "rhs_evaluations": int(solver["rhs_evaluations"]),
            "rtol": float(solver["rtol"]),
            "method": solver["method"],
        },
        "energy": s["energy"],
        "convergence": {
            "rtol": float(solver["rtol"]),
            "rtol_tight": float(summary(runs.tight)["solver"]["rtol"]),
            **_pose_diff(final, tight_final),
        },
        "thesis_solver": {
            "final": {
                "x_m": float(thesis_final[0]),
                "y_m": float(thesis_final[1]),
                "theta_rad": float(thesis_final[2]),
            },
            "direction_deg": thesis_direction,
            "max_abs_theta_rad": float(np.max(np.abs(runs.thesis.states[:, THETA]))),
            "max_abs_xy_m": float(np.max(np.abs(runs.thesis.states[:, [X, Y]]))),
            "residual_contact_force_N": [float(v) for v in runs.thesis.states[-1, FCZ : FCZ + 3]],
            "steps": runs.thesis.steps,
            "rhs_evaluations": runs.thesis.rhs_evaluations,
            "difference": _pose_diff(final, thesis_final),
        },
    }


def _final_pose(ds: xr.Dataset) -> tuple[float, float, float]:
    f = summary(ds)["final"]
    return f["x_m"], f["y_m"], f["theta_rad"]


# ---------------------------------------------------------------------------- checks
def _checks(all_runs: dict[str, _CaseRuns], numbers: dict[str, Any], params) -> list[_Check]:
    th = THRESHOLDS
    checks: list[_Check] = []
    bs_rate = params.bearing_damping / params.stage_mass
    bth_rate = params.rotational_damping / params.stage_inertia

    def in_contact(ds: xr.Dataset) -> np.ndarray:
        return np.asarray(ds["contact"].values).any(axis=1)

    # ------------------------------------------------------------------ linear (4.2)
    lin = all_runs["linear"]
    nl = numbers["linear"]
    ds = lin.ds
    target = lin.case.directions_deg[0]
    xs, ys = ds["x_m"].values, ds["y_m"].values
    far = np.hypot(xs, ys) > th["nonzero_displacement_m"]
    traj_dev = float(np.max(np.abs(np.degrees(np.arctan2(ys[far], xs[far])) - target)))
    final_dev = abs(nl["direction_deg"] - target) if nl["direction_deg"] is not None else math.inf
    checks.append(
        _Check(
            "linear_direction",
            "linear",
            "4.2, Fig. 13",
            f"The stage moves in a straight line at {target:g} deg, the input direction.",
            f"direction of the final displacement {nl['direction_deg']:.12f} deg "
            f"(deviation {_g(final_dev, 3)} deg); largest deviation along the trajectory "
            f"(|r| > 1 nm) {_g(traj_dev, 3)} deg; limit {th['direction_deg']:g} deg",
            final_dev < th["direction_deg"] and traj_dev < th["direction_deg"],
        )
    )
    max_theta = nl["max_abs"]["theta_rad"]
    checks.append(
        _Check(
            "linear_no_rotation",
            "linear",
            "4.2, Fig. 12",
            "Zero angle of rotation and zero angular velocity.",
            f"max |theta_s| = {_g(max_theta, 3)} rad (< {th['zero_angle_rad']:g} rad, rounding "
            f"level; the rotation case turns {_g(numbers['rotation']['final']['theta_rad'], 3)} "
            f"rad); max |v_s_theta| = {_g(nl['max_abs']['omega_rad_s'], 3)} rad/s",
            max_theta < th["zero_angle_rad"],
        )
    )
    e = lin.drive.voltages(params, ds["time"].values)
    diff_e = float(np.max(np.abs(e[..., 0] - e[..., 1])))
    checks.append(
        _Check(
            "linear_voltages_overlap",
            "linear",
            "4.2, Figs 14-16",
            "e_1j = e_2j for j = 1, 2, 3: those graphs overlap.",
            f"max over j and 0-3 ms of |e_1j - e_2j| = {_g(diff_e, 3)} V "
            f"(limit {th['equal_voltages_V']:g} V; amplitudes up to "
            f"{_g(float(np.max(np.abs(e))), 4)} V)",
            diff_e <= th["equal_voltages_V"],
        )
    )
    parts, ok = [], True
    near_parts, near_ok = [], True
    for comp, name in (("vx_m_s", "v_sx"), ("vy_m_s", "v_sy")):
        rd = _rise_and_decay(ds["time"].values, ds[comp].values, in_contact(ds), bs_rate)
        ok &= rd["rise_ok"] and rd["monotone"] and rd["decay_error"] < th["free_decay_relative"]
        tops = [top for _, top in rd["rises"]]
        starts = [abs(s0) for s0, _ in rd["rises"]]
        parts.append(
            f"{name}: in all {rd['contact_periods']} contact periods it rises from "
            f"|v| <= {_g(max(starts) * 1e3, 3)} mm/s to peaks of "
            f"{_g(min(tops) * 1e3, 4)}-{_g(max(tops) * 1e3, 4)} mm/s; out of contact it "
            f"decays {'monotonically' if rd['monotone'] else 'NOT monotonically'} as "
            f"exp(-t bs/Ms) (max relative deviation {_g(rd['decay_error'], 2)})"
        )
        fr = rd["end_fractions"]
        near_ok &= bool(fr) and max(fr) < th["near_zero_fraction"]
        near_parts.append(
            f"{name} at the end of the {len(fr)} complete non-contact periods: "
            f"{', '.join(f'{100 * f:.3g} %' for f in fr)} of its peak"
        )
    checks.append(
        _Check(
            "linear_velocity_contact",
            "linear",
            "4.2, Figs 10-11",
            "Both x and y velocity increase during the contact period and decrease during the "
            "non-contact period.",
            "; ".join(parts),
            ok,
        )
    )
    checks.append(
        _Check(
            "linear_velocity_near_zero",
            "linear",
            "4.2, Figs 10-11",
            "The stage velocity is reduced to almost zero during the non-contact period of "
            "every cycle.",
            "; ".join(near_parts) + f" (limit {100 * th['near_zero_fraction']:g} %)",
            near_ok,
        )
    )
    from scipy.integrate import cumulative_trapezoid

    t = ds["time"].values
    worst = 0.0
    for comp, vel in (("x_m", "vx_m_s"), ("y_m", "vy_m_s")):
        integral = cumulative_trapezoid(ds[vel].values, t, initial=0.0)
        worst = max(
            worst,
            float(np.max(np.abs(integral - ds[comp].values)) / np.max(np.abs(ds[comp].values))),
        )
    checks.append(
        _Check(
            "linear_velocity_displacement_consistent",
            "linear",
            "4.2, Figs 10-11",
            "Velocity and displacement are consistent.",
            f"displacement against the integral of velocity (trapezoid on the 1 us samples): "
            f"max relative difference {_g(worst, 2)} (limit {th['integral_relative']:g})",
            worst < th["integral_relative"],
        )
    )

    # ------------------------------------------------------------------ rotation (4.3)
    rot = all_runs["rotation"]
    nr = numbers["rotation"]
    mv = max(nr["max_abs"]["vx_m_s"], nr["max_abs"]["vy_m_s"])
    checks.append(
        _Check(
            "rotation_zero_xy_velocity",
            "rotation",
            "4.3, Figs 18-19",
            "The x and y components of the stage velocity are always zero.",
            f"max |v_sx| = {_g(nr['max_abs']['vx_m_s'], 3)} m/s, max |v_sy| = "
            f"{_g(nr['max_abs']['vy_m_s'], 3)} m/s (limit {th['zero_velocity_m_s']:g} m/s; the "
            f"linear case reaches {_g(numbers['linear']['max_abs']['vy_m_s'], 3)} m/s)",
            mv < th["zero_velocity_m_s"],
        )
    )
    mxy = max(nr["max_abs"]["x_m"], nr["max_abs"]["y_m"])
    checks.append(
        _Check(
            "rotation_zero_xy",
            "rotation",
            "4.3, Fig. 21",
            "The x and y displacements are always zero during the pure rotational motion.",
            f"max |x_s| = {_g(nr['max_abs']['x_m'], 3)} m, max |y_s| = "
            f"{_g(nr['max_abs']['y_m'], 3)} m over the run (limit "
            f"{th['zero_displacement_m']:g} m)",
            mxy < th["zero_displacement_m"],
        )
    )
    rd = _rise_and_decay(
        rot.ds["time"].values, rot.ds["omega_rad_s"].values, in_contact(rot.ds), bth_rate
    )
    tops = [top for _, top in rd["rises"]]
    starts = [abs(s0) for s0, _ in rd["rises"]]
    checks.append(
        _Check(
            "rotation_angular_velocity_contact",
            "rotation",
            "4.3, Fig. 20",
            "The angular velocity increases during the contact period and decreases during the "
            "non-contact period.",
            f"in all {rd['contact_periods']} contact periods it rises from |v_s_theta| <= "
            f"{_g(max(starts), 3)} rad/s to peaks of {_g(min(tops), 4)}-{_g(max(tops), 4)} rad/s; "
            f"out of contact it decays {'monotonically' if rd['monotone'] else 'NOT monotonically'}"
            f" as exp(-t b_theta/I) (max relative deviation {_g(rd['decay_error'], 2)})",
            rd["rise_ok"] and rd["monotone"] and rd["decay_error"] < th["free_decay_relative"],
        )
    )

    # ------------------------------------------------------------------ combined (4.4)
    nc = numbers["combined"]
    f = nc["final"]
    m = nc["max_abs"]
    nonzero = (
        abs(f["x_m"]) > th["nonzero_displacement_m"]
        and abs(f["y_m"]) > th["nonzero_displacement_m"]
        and abs(f["theta_rad"]) > th["nonzero_angle_rad"]
        and m["vx_m_s"] > th["nonzero_velocity_m_s"]
        and m["vy_m_s"] > th["nonzero_velocity_m_s"]
        and m["omega_rad_s"] > th["nonzero_angular_velocity_rad_s"]
    )
    checks.append(
        _Check(
            "combined_all_nonzero",
            "combined",
            "4.4, Figs 26-29",
            "x, y and theta velocities and displacements are all non-zero (linear plus "
            "rotational motion).",
            f"final x_s = {_g(f['x_m'] * 1e6)} um, y_s = {_g(f['y_m'] * 1e6)} um, theta_s = "
            f"{_g(f['theta_rad'] * 1e6)} urad (limits {th['nonzero_displacement_m'] * 1e9:g} nm, "
            f"{th['nonzero_angle_rad'] * 1e9:g} nrad); peak |v_sx| = {_g(m['vx_m_s'] * 1e3)} mm/s,"
            f" |v_sy| = {_g(m['vy_m_s'] * 1e3)} mm/s, |v_s_theta| = "
            f"{_g(m['omega_rad_s'] * 1e3)} mrad/s",
            nonzero,
        )
    )

    # ------------------------------------------------------------------ consistency
    for name in THESIS_CASES:
        n = numbers[name]
        en = n["energy"]
        rel = abs(en["unexplained_residual_J"]) / abs(en["input_work_J"])
        checks.append(
            _Check(
                f"{name}_energy_balance",
                name,
                "-",
                "Energy balance closes: input work = dissipation + stored change + lever-arm "
                "mismatch.",
                f"unexplained residual {_g(en['unexplained_residual_J'], 3)} J = "
                f"{_g(rel, 2)} of the input work {_g(en['input_work_J'], 5)} J "
                f"(limit {th['energy_relative']:g})",
                rel < th["energy_relative"],
                kind="consistency",
            )
        )
        c = n["convergence"]
        checks.append(
            _Check(
                f"{name}_converged",
                name,
                "-",
                f"Converged: the final pose moves less than {th['convergence_m'] * 1e9:g} nm and "
                f"{th['convergence_rad'] * 1e9:g} nrad when rtol is tightened 100x.",
                f"rtol {c['rtol']:g} -> {c['rtol_tight']:g}: final pose changes by "
                f"{_g(c['translation_m'] * 1e9, 3)} nm and {_g(abs(c['dtheta_rad']) * 1e9, 3)} "
                f"nrad",
                c["translation_m"] < th["convergence_m"]
                and abs(c["dtheta_rad"]) < th["convergence_rad"],
                kind="consistency",
            )
        )
    return checks


# ---------------------------------------------------------------------------- report
def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table; ``|`` inside a cell (as in ``|theta|``) is escaped."""

    def cells(items: list[str]) -> str:
        return "| " + " | ".join(str(v).replace("|", "\\|") for v in items) + " |"

    lines = [cells(header), "|" + "|".join("---" for _ in header) + "|"]
    lines += [cells(r) for r in rows]
    return lines


def _report(
    numbers: dict[str, Any],
    checks: list[_Check],
    params: StageParameters,
    command: str,
    figures: dict[str, str],
    out_dir: str,
) -> str:
    from frictionstage import __version__

    names = list(THESIS_CASES)
    cases = [numbers[n] for n in names]
    drive_case = THESIS_CASES[names[0]].drive()
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    out: list[str] = []
    out.append("# Reproduction of thesis chapter 4: 3 DOF motion simulation")
    out.append("")
    cli = shlex.join(["frictionstage", "reproduce", "--out", out_dir])
    out.append(f"Made by: `{command}`  ")
    if command != cli:
        out.append(f"(the same as `{cli}`)  ")
    out.append(
        f"frictionstage {__version__}, numpy {np.__version__}, scipy {_version('scipy')}, {now}."
    )
    out.append("")
    n_pass = sum(c.passed for c in checks)
    out.append(f"**{n_pass} of {len(checks)} checks PASS.**")
    out.append("")

    out.append("## Parameters")
    out.append("")
    out.append(
        f"Preset `thesis`: {THESIS_CITATION}. The gap is delta = {params.gap * 1e6:g} um, as "
        "`s77.m` sets it (`delta=10*10^(-6)`), which is the thesis's simulated case; section 4.1 "
        "says 1 um."
    )
    out.append("")
    desc = StageParameters.describe()
    rows = []
    for name, value in params.to_dict().items():
        d = desc[name]
        shown = ", ".join(f"{v:g}" for v in value) if isinstance(value, list) else f"{value:g}"
        rows.append([f"`{name}`", d["symbol"], shown, d["unit"], d["doc"]])
    out += _table(["parameter", "symbol", "value", "unit", "meaning"], rows)
    out.append("")
    out.append(
        f"Drive (equations 80-82): amplitude {drive_case.amplitudes[0]:g} V, ellipse ratio "
        f"a_r = {_first(drive_case.ellipse_ratio):g}, f = {drive_case.frequencies[0]:g} Hz; "
        f"duration {cases[0]['duration_s'] * 1e3:g} ms from rest. Converged runs: "
        f"{cases[0]['solver']['method']}, rtol = {cases[0]['solver']['rtol']:g}, samples every "
        f"{SAMPLE_INTERVAL * 1e6:g} us. Thesis solver settings: RK45 (Dormand-Prince 5(4), as "
        f"MATLAB ode45), rtol = {THESIS_ODE45['rtol']:g}, atol = {THESIS_ODE45['atol']:g}, "
        f"max step tf/10, contact decided inside the right-hand side, output refined "
        f"{int(THESIS_ODE45['refine'])}x."
    )
    out.append("")

    out.append("## Key numbers")
    out.append("")
    header = ["quantity"] + [
        f"{c['name']} ({', '.join(f'{d:g}' for d in c['directions_deg'])} deg)" for c in cases
    ]

    def row(label: str, fn) -> list[str]:
        return [label] + [fn(c) for c in cases]

    def direction(c) -> str:
        if c["direction_deg"] is None:
            return "- (no translation)"
        return f"{c['direction_deg']:.10g}"

    rows = [
        row("final x_s [um]", lambda c: _g(c["final"]["x_m"] * 1e6, 6)),
        row("final y_s [um]", lambda c: _g(c["final"]["y_m"] * 1e6, 6)),
        row("final theta_s [urad]", lambda c: _g(c["final"]["theta_rad"] * 1e6, 6)),
        row("direction of motion [deg]", direction),
        row(
            "step over the last cycle (dx, dy) [nm]",
            lambda c: (
                f"({_g(c['step_last_cycle']['dx_m'] * 1e9, 5)}, "
                f"{_g(c['step_last_cycle']['dy_m'] * 1e9, 5)})"
            ),
        ),
        row("step length per cycle [nm]", lambda c: _g(c["step_last_cycle"]["length_m"] * 1e9, 5)),
        row(
            "rotation per cycle [urad]",
            lambda c: _g(c["step_last_cycle"]["dtheta_rad"] * 1e6, 5),
        ),
        row(
            "peak contact force, actuators 1-3 [N]",
            lambda c: ", ".join(f"{v:.5g}" for v in c["peak_contact_force_N"]),
        ),
        row(
            "contact periods, actuators 1-3",
            lambda c: ", ".join(str(v) for v in c["contact_periods"]),
        ),
        row(
            "solver steps / rejected / contact events",
            lambda c: (
                f"{c['solver']['steps']} / {c['solver']['rejected_steps']} / "
                f"{c['solver']['events']}"
            ),
        ),
        row(
            "max abs x_s, y_s [m]",
            lambda c: f"{_g(c['max_abs']['x_m'], 3)}, {_g(c['max_abs']['y_m'], 3)}",
        ),
        row("max abs theta_s [rad]", lambda c: _g(c["max_abs"]["theta_rad"], 3)),
    ]
    out += _table(header, rows)
    out.append("")
    c0 = cases[0]["step_last_cycle"]
    out.append(
        f"The last full cycle is t = {c0['t_start_s'] * 1e3:g}-{c0['t_end_s'] * 1e3:g} ms. "
        "The direction is that of the final displacement, atan2(y_s, x_s)."
    )
    out.append("")

    out.append("## Claims of section 4")
    out.append("")
    rows = []
    for k, c in enumerate([c for c in checks if c.kind == "thesis"], start=1):
        rows.append(
            [str(k), c.case, c.section, c.claim, c.measured, "PASS" if c.passed else "FAIL"]
        )
    out += _table(["#", "case", "section", "claim (thesis)", "measured", "verdict"], rows)
    out.append("")
    out.append(
        "Section 4.5 sums up: the stage moves linearly and/or rotationally as expected "
        "with proper voltage inputs; the checks above are its parts."
    )
    out.append("")

    out.append("## Thesis solver settings against the converged result")
    out.append("")
    out.append(
        "The thesis integrated with `ode45` defaults and the contact switch inside `d77.m`; "
        "steps that straddle a switch leave a residual normal force in the Fcz state, which "
        "the next contact inherits. The faint gray lines in the time-response and XY figures "
        "are this run. SciPy's RK45 is the same Dormand-Prince pair as ode45 but measures the "
        "error with an RMS instead of a max norm, so this emulates the thesis's accuracy "
        "level, not its exact rounding."
    )
    out.append("")

    def rel(v) -> str:
        return "-" if v is None else f"{100 * v:.3g} %"

    rows = [
        row(
            "final x_s, y_s [um] (thesis settings)",
            lambda c: (
                f"{_g(c['thesis_solver']['final']['x_m'] * 1e6, 6)}, "
                f"{_g(c['thesis_solver']['final']['y_m'] * 1e6, 6)}"
            ),
        ),
        row(
            "final theta_s [urad] (thesis settings)",
            lambda c: _g(c["thesis_solver"]["final"]["theta_rad"] * 1e6, 6),
        ),
        row(
            "difference dx, dy [nm]",
            lambda c: (
                f"{_g(c['thesis_solver']['difference']['dx_m'] * 1e9, 4)}, "
                f"{_g(c['thesis_solver']['difference']['dy_m'] * 1e9, 4)}"
            ),
        ),
        row(
            "difference in position [nm] (relative)",
            lambda c: (
                f"{_g(c['thesis_solver']['difference']['translation_m'] * 1e9, 4)} "
                f"({rel(c['thesis_solver']['difference']['relative_translation'])})"
            ),
        ),
        row(
            "difference in theta [nrad] (relative)",
            lambda c: (
                f"{_g(c['thesis_solver']['difference']['dtheta_rad'] * 1e9, 4)} "
                f"({rel(c['thesis_solver']['difference']['relative_rotation'])})"
            ),
        ),
        row(
            "direction of motion [deg] (thesis settings)",
            lambda c: (
                "-"
                if c["thesis_solver"]["direction_deg"] is None
                else f"{c['thesis_solver']['direction_deg']:.10g}"
            ),
        ),
        row(
            "max abs theta_s [rad], max abs x_s, y_s [m] (thesis settings)",
            lambda c: (
                f"{_g(c['thesis_solver']['max_abs_theta_rad'], 3)}, "
                f"{_g(c['thesis_solver']['max_abs_xy_m'], 3)}"
            ),
        ),
        row(
            "residual Fcz state at the end, actuators 1-3 [N]",
            lambda c: ", ".join(f"{v:.3g}" for v in c["thesis_solver"]["residual_contact_force_N"]),
        ),
        row(
            "steps / rhs evaluations (thesis settings)",
            lambda c: f"{c['thesis_solver']['steps']} / {c['thesis_solver']['rhs_evaluations']}",
        ),
    ]
    out += _table(header, rows)
    out.append("")

    out.append("## Convergence")
    out.append("")
    for c in cases:
        cv = c["convergence"]
        out.append(
            f"- {c['name']}: rtol {cv['rtol']:g} -> {cv['rtol_tight']:g} moves the final pose by "
            f"{_g(cv['translation_m'] * 1e9, 3)} nm (dx {_g(cv['dx_m'] * 1e9, 3)} nm, "
            f"dy {_g(cv['dy_m'] * 1e9, 3)} nm) and {_g(cv['dtheta_rad'] * 1e9, 3)} nrad."
        )
    out.append("")

    out.append("## Energy balance")
    out.append("")
    out.append(
        "Over the run [J]: residual = input work - dissipated - stored change; the lever-arm "
        "mismatch is the model's own inconsistency (stage velocity at the fixed actuator "
        "position, equations 58-59, against the torque about the moving centre, equation 66); "
        "what is left is integration error."
    )
    out.append("")
    keys = [
        ("input work", "input_work_J"),
        ("dissipated (total)", "dissipated_total_J"),
        ("  element damping", "element_damping_J"),
        ("  bearing damping", "bearing_damping_J"),
        ("  Coulomb friction", "coulomb_friction_J"),
        ("  viscous friction", "viscous_friction_J"),
        ("stored change", "stored_change_J"),
        ("balance residual", "balance_residual_J"),
        ("lever-arm mismatch", "lever_arm_mismatch_J"),
        ("unexplained residual", "unexplained_residual_J"),
    ]
    rows = [
        row(label, lambda c, k=key: _g(c["energy"].get(k, float("nan")), 6)) for label, key in keys
    ]
    out += _table(header, rows)
    out.append("")

    out.append("## Consistency checks")
    out.append("")
    rows = [
        [c.case, c.claim, c.measured, "PASS" if c.passed else "FAIL"]
        for c in checks
        if c.kind == "consistency"
    ]
    out += _table(["case", "check", "measured", "verdict"], rows)
    out.append("")

    out.append("## Figures")
    out.append("")
    out.append(
        "Scalings as `s77.m`: velocity [mm/s] solid, displacement [um] dashed, Fcz/100 "
        "(actuator 1) [100 N] dotted; angular velocity omega*1e2 [10 mrad/s], angle theta*1e5 "
        "[10 urad]; voltages e_1j, e_2j, e_3j solid, dashed, dotted."
    )
    out.append("")
    for fname, caption in figures.items():
        out.append(f"- [{fname}]({fname}): {caption}")
    out.append("")
    return "\n".join(out)


def _first(value: Any) -> float:
    return float(value[0]) if isinstance(value, (tuple, list)) else float(value)


def _version(module: str) -> str:
    try:
        return __import__(module).__version__
    except Exception:  # pragma: no cover - informational only
        return "?"


# ---------------------------------------------------------------------------- entry point
def reproduce(
    out_dir: str | os.PathLike[str],
    *,
    progress: bool = False,
    command: str | None = None,
    overwrite: bool = False,
    problem: Problem | None = None,
    flag: str = "out_dir",
) -> dict[str, Any]:
    """Run the thesis's three cases and write figures 9-32 and ``report.md`` into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Output folder, written by :func:`frictionstage.outputs.output_folder`: a new folder
        appears only when complete; an existing one is written into only if it is empty or an
        earlier frictionstage output, and never loses files frictionstage did not write.
    progress : bool
        Print what runs to standard error and show the simulations' progress bars.
    command : str, optional
        The command to name in the report (default: taken from ``sys.argv`` for the CLI, else
        the equivalent Python call).
    overwrite : bool
        Write into an existing folder that holds other files (they are kept).
    problem : Problem, optional
        The base problem (default: the thesis preset): its stage, model and solver
        tolerance; each case sets the drive's directions.  The problems run are written
        into the folder as ``problem_<case>.toml``.

    Returns
    -------
    dict
        ``cases`` (per case: final pose [m, rad], direction [deg], per-cycle step, peak contact
        forces [N], contact periods, solver statistics, energy balance [J], convergence and
        thesis-solver differences [m, rad]), ``checks`` (claim, measured, passed), ``verdicts``
        (check id -> bool), ``all_pass``, ``figures`` (file -> caption), ``report`` (path),
        ``out_dir``, ``command`` and ``parameters``.
    """
    out = Path(out_dir)
    check_output_folder(out, overwrite=overwrite, flag=flag)  # before minutes of work
    command = _command(out, command)
    if problem is None:
        problem = Problem.from_preset("thesis")
    if not isinstance(problem, Problem):
        raise ParameterError(f"problem: expected a Problem, got {type(problem).__name__}")
    params = problem.parameters
    options = problem.solver.replace(sample_interval=SAMPLE_INTERVAL)
    tight_options = options.replace(rtol=max(options.rtol / 100, 1e-14))

    all_runs: dict[str, _CaseRuns] = {}
    problems: dict[str, Problem] = {}
    for name, case in THESIS_CASES.items():
        drive = case.drive()
        if problem.drive.supports(STEERABLE) and problem.n_actuators == 3:
            drive = problem.drive.steered(case.directions_deg, problem.drive.amplitudes)
        run_problem = problem.replace(drive=drive, solver=options)
        problems[name] = run_problem
        _say(progress, f"{name}: converged run (rtol {options.rtol:g})")
        ds = simulate(run_problem, case.duration, progress=progress)
        _say(progress, f"{name}: rtol tightened 100x")
        tight = simulate(
            run_problem.replace(solver=tight_options),
            case.duration,
            keep_samples=False,
            progress=progress,
        )
        _say(progress, f"{name}: thesis solver settings (ode45 defaults)")
        thesis = thesis_solver_run(params, drive, case.duration)
        all_runs[name] = _CaseRuns(case, drive, ds, tight, thesis)

    numbers = {name: _case_numbers(r, params) for name, r in all_runs.items()}
    checks = _checks(all_runs, numbers, params)

    captions: dict[str, str] = {}
    with output_folder(out, overwrite=overwrite, command="reproduce", flag=flag) as tmp:
        for r in all_runs.values():
            case = r.case
            motion = case.title
            dirs = ", ".join(f"{d:g}" for d in case.directions_deg)
            label = f"{motion[0].upper()}{motion[1:]} ({dirs} deg)"
            for kind, num in case.figure_numbers.items():
                fname = f"fig{num:02d}.png"
                _say(progress, f"writing {fname}")
                if kind == "schematic":
                    fig = plot_schematic(params, case.directions_deg, f"Fig. {num}: {label}")
                elif kind.startswith("time_"):
                    which = kind.removeprefix("time_")
                    fig = plot_time_response(
                        r.ds, which, r.thesis, title=f"Fig. {num}: {which} response, {motion}"
                    )
                elif kind == "xy":
                    fig = plot_xy(r.ds, r.thesis, title=f"Fig. {num}: XY trajectory, {motion}")
                else:
                    j = int(kind.removeprefix("voltages_"))
                    fig = plot_voltages(
                        params,
                        r.drive,
                        j,
                        r.ds["time"].values,
                        title=f"Fig. {num}: voltages of actuation system {j}, {motion}",
                    )
                fig.savefig(tmp / fname)
                fig.clear()
                captions[fname] = f"Fig. {num}: " + _CAPTIONS[kind].format(motion=motion)
        captions = dict(sorted(captions.items()))
        text = _report(numbers, checks, params, command, captions, str(out))
        (tmp / "report.md").write_text(text, encoding="utf-8")
        for name, run_problem in problems.items():
            run_problem.to_toml(
                tmp / f"problem_{name}.toml", run={"duration": THESIS_CASES[name].duration}
            )

    verdicts = {c.id: bool(c.passed) for c in checks}
    _say(progress, f"wrote {out} ({sum(verdicts.values())}/{len(verdicts)} checks pass)")
    return {
        "out_dir": str(out),
        "report": str(out / "report.md"),
        "command": command,
        "figures": captions,
        "parameters": params.to_dict(),
        "cases": numbers,
        "checks": [c.as_dict() for c in checks],
        "verdicts": verdicts,
        "all_pass": all(verdicts.values()),
    }
