"""The numbers and the checks of the reproduction of thesis chapter 4.

Per case of :data:`frictionstage.scenarios.THESIS_CASES`, :func:`_case_numbers` reads the key
numbers from its runs (the converged run, the run with the tolerance tightened 100x, the run
with the thesis's ``ode45`` settings); :func:`_checks` tests each claim of sections 4.2-4.4
and the runs' consistency (energy balance, convergence) against :data:`THRESHOLDS`.  What
:func:`frictionstage.reproduce.reproduce` writes in ``report.md``
(:mod:`~frictionstage.reproducereport`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr

from frictionstage.drive import DriveSignal
from frictionstage.engine.layout import I_FCZ as FCZ
from frictionstage.engine.layout import I_THETA as THETA
from frictionstage.engine.layout import I_X as X
from frictionstage.engine.layout import I_Y as Y
from frictionstage.params import StageParameters
from frictionstage.scenarios import THESIS_CASES, ThesisCase, ThesisSolverResult
from frictionstage.simulate import summary

__all__ = ["THRESHOLDS"]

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


def _checks(all_runs: dict[str, _CaseRuns], numbers: dict[str, Any], params) -> list[_Check]:
    """Every check of the report, in its order: the claims of sections 4.2, 4.3 and 4.4,
    then the consistency of each case."""
    return (
        _linear_checks(all_runs["linear"], numbers, params)
        + _rotation_checks(all_runs["rotation"], numbers, params)
        + _combined_checks(numbers)
        + _consistency_checks(numbers)
    )


def _in_contact(ds: xr.Dataset) -> np.ndarray:
    """Per sample: whether any actuator is in contact."""
    return np.asarray(ds["contact"].values).any(axis=1)


def _linear_checks(
    lin: _CaseRuns, numbers: dict[str, Any], params: StageParameters
) -> list[_Check]:
    """The claims of section 4.2 (the linear case): direction, no rotation, overlapping
    voltages, then the velocities (:func:`_linear_velocity_checks`)."""
    th = THRESHOLDS
    checks: list[_Check] = []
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
    checks += _linear_velocity_checks(ds, params)
    return checks


def _linear_velocity_checks(ds: xr.Dataset, params: StageParameters) -> list[_Check]:
    """Section 4.2's claims on the linear case's velocities: rise in contact, decay out of
    it to almost zero, consistent with the displacement."""
    th = THRESHOLDS
    checks: list[_Check] = []
    bs_rate = params.bearing_damping / params.stage_mass
    parts, ok = [], True
    near_parts, near_ok = [], True
    for comp, name in (("vx_m_s", "v_sx"), ("vy_m_s", "v_sy")):
        rd = _rise_and_decay(ds["time"].values, ds[comp].values, _in_contact(ds), bs_rate)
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

    return checks


def _rotation_checks(
    rot: _CaseRuns, numbers: dict[str, Any], params: StageParameters
) -> list[_Check]:
    """The claims of section 4.3 (the rotation case): no translation, and the angular
    velocity rises in contact and decays out of it."""
    th = THRESHOLDS
    checks: list[_Check] = []
    bth_rate = params.rotational_damping / params.stage_inertia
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
        rot.ds["time"].values, rot.ds["omega_rad_s"].values, _in_contact(rot.ds), bth_rate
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

    return checks


def _combined_checks(numbers: dict[str, Any]) -> list[_Check]:
    """The claim of section 4.4 (the combined case): every motion non-zero."""
    th = THRESHOLDS
    checks: list[_Check] = []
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

    return checks


def _consistency_checks(numbers: dict[str, Any]) -> list[_Check]:
    """Per case: the energy balance closes and the run is converged."""
    th = THRESHOLDS
    checks: list[_Check] = []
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
