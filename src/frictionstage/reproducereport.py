"""The report of the reproduction of thesis chapter 4, ``report.md``: the parameters, the
key numbers, every claim of sections 4.2-4.4 with what was measured and its verdict, the
thesis's solver settings against the converged runs, convergence, the energy balance and the
figures (the numbers and the checks are :mod:`~frictionstage.reproducechecks`)."""

from __future__ import annotations

import datetime as _dt
import shlex
from collections.abc import Callable
from typing import Any

import numpy as np

from frictionstage.params import THESIS_CITATION, StageParameters
from frictionstage.reproducechecks import _Check, _g
from frictionstage.scenarios import THESIS_CASES, THESIS_ODE45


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
    sample_interval: float,
) -> str:
    """``report.md``: the parameters, the key numbers, each claim of sections 4.2-4.4 with
    what was measured, the thesis's solver settings against the converged runs, convergence,
    the energy balance, the consistency checks and the figures.

    Parameters
    ----------
    numbers : dict
        Per case name, :func:`~frictionstage.reproducechecks._case_numbers`.
    checks : list
        :func:`~frictionstage.reproducechecks._checks`.
    params : StageParameters
        The stage run.
    command : str
        The command that made the report.
    figures : dict
        File name -> caption.
    out_dir : str
        The output folder as given (for the equivalent command line).
    sample_interval : float
        Output sample interval of the converged runs [s].
    """
    cases = [numbers[n] for n in THESIS_CASES]
    header = ["quantity"] + [
        f"{c['name']} ({', '.join(f'{d:g}' for d in c['directions_deg'])} deg)" for c in cases
    ]
    out = _heading(checks, command, out_dir)
    out += _parameters_section(params, cases, sample_interval)
    out += _key_numbers_section(cases, header)
    out += _claims_section(checks)
    out += _thesis_solver_section(cases, header)
    out += _convergence_section(cases)
    out += _energy_section(cases, header)
    out += _consistency_section(checks)
    out += _figures_section(figures)
    return "\n".join(out)


def _row(cases: list[dict[str, Any]], label: str, fn: Callable[[dict], str]) -> list[str]:
    """A table row: ``label``, then ``fn`` of each case's numbers."""
    return [label] + [fn(c) for c in cases]


def _heading(checks: list[_Check], command: str, out_dir: str) -> list[str]:
    """The title, the command that made the report, the versions and the time, and the
    checks passed."""
    from frictionstage import __version__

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
    return out


def _parameters_section(
    params: StageParameters, cases: list[dict[str, Any]], sample_interval: float
) -> list[str]:
    """The stage's parameters with symbol, unit and meaning, the drive and the solvers."""
    drive_case = THESIS_CASES[next(iter(THESIS_CASES))].drive()
    out: list[str] = []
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
        f"{sample_interval * 1e6:g} us. Thesis solver settings: RK45 (Dormand-Prince 5(4), as "
        f"MATLAB ode45), rtol = {THESIS_ODE45['rtol']:g}, atol = {THESIS_ODE45['atol']:g}, "
        f"max step tf/10, contact decided inside the right-hand side, output refined "
        f"{int(THESIS_ODE45['refine'])}x."
    )
    out.append("")
    return out


def _key_numbers_section(cases: list[dict[str, Any]], header: list[str]) -> list[str]:
    """Final pose, direction, the last cycle's step, contact forces and periods, solver
    statistics and the largest excursions, per case."""
    out: list[str] = []
    out.append("## Key numbers")
    out.append("")

    def direction(c) -> str:
        if c["direction_deg"] is None:
            return "- (no translation)"
        return f"{c['direction_deg']:.10g}"

    rows = [
        _row(cases, "final x_s [um]", lambda c: _g(c["final"]["x_m"] * 1e6, 6)),
        _row(cases, "final y_s [um]", lambda c: _g(c["final"]["y_m"] * 1e6, 6)),
        _row(cases, "final theta_s [urad]", lambda c: _g(c["final"]["theta_rad"] * 1e6, 6)),
        _row(cases, "direction of motion [deg]", direction),
        _row(
            cases,
            "step over the last cycle (dx, dy) [nm]",
            lambda c: (
                f"({_g(c['step_last_cycle']['dx_m'] * 1e9, 5)}, "
                f"{_g(c['step_last_cycle']['dy_m'] * 1e9, 5)})"
            ),
        ),
        _row(
            cases,
            "step length per cycle [nm]",
            lambda c: _g(c["step_last_cycle"]["length_m"] * 1e9, 5),
        ),
        _row(
            cases,
            "rotation per cycle [urad]",
            lambda c: _g(c["step_last_cycle"]["dtheta_rad"] * 1e6, 5),
        ),
        _row(
            cases,
            "peak contact force, actuators 1-3 [N]",
            lambda c: ", ".join(f"{v:.5g}" for v in c["peak_contact_force_N"]),
        ),
        _row(
            cases,
            "contact periods, actuators 1-3",
            lambda c: ", ".join(str(v) for v in c["contact_periods"]),
        ),
        _row(
            cases,
            "solver steps / rejected / contact events",
            lambda c: (
                f"{c['solver']['steps']} / {c['solver']['rejected_steps']} / "
                f"{c['solver']['events']}"
            ),
        ),
        _row(
            cases,
            "max abs x_s, y_s [m]",
            lambda c: f"{_g(c['max_abs']['x_m'], 3)}, {_g(c['max_abs']['y_m'], 3)}",
        ),
        _row(cases, "max abs theta_s [rad]", lambda c: _g(c["max_abs"]["theta_rad"], 3)),
    ]
    out += _table(header, rows)
    out.append("")
    c0 = cases[0]["step_last_cycle"]
    out.append(
        f"The last full cycle is t = {c0['t_start_s'] * 1e3:g}-{c0['t_end_s'] * 1e3:g} ms. "
        "The direction is that of the final displacement, atan2(y_s, x_s)."
    )
    out.append("")
    return out


def _claims_section(checks: list[_Check]) -> list[str]:
    """The claims of section 4, each with what was measured and its verdict."""
    out: list[str] = []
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
    return out


def _thesis_solver_section(cases: list[dict[str, Any]], header: list[str]) -> list[str]:
    """The runs with the thesis's ``ode45`` settings against the converged ones."""
    out: list[str] = []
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
        _row(
            cases,
            "final x_s, y_s [um] (thesis settings)",
            lambda c: (
                f"{_g(c['thesis_solver']['final']['x_m'] * 1e6, 6)}, "
                f"{_g(c['thesis_solver']['final']['y_m'] * 1e6, 6)}"
            ),
        ),
        _row(
            cases,
            "final theta_s [urad] (thesis settings)",
            lambda c: _g(c["thesis_solver"]["final"]["theta_rad"] * 1e6, 6),
        ),
        _row(
            cases,
            "difference dx, dy [nm]",
            lambda c: (
                f"{_g(c['thesis_solver']['difference']['dx_m'] * 1e9, 4)}, "
                f"{_g(c['thesis_solver']['difference']['dy_m'] * 1e9, 4)}"
            ),
        ),
        _row(
            cases,
            "difference in position [nm] (relative)",
            lambda c: (
                f"{_g(c['thesis_solver']['difference']['translation_m'] * 1e9, 4)} "
                f"({rel(c['thesis_solver']['difference']['relative_translation'])})"
            ),
        ),
        _row(
            cases,
            "difference in theta [nrad] (relative)",
            lambda c: (
                f"{_g(c['thesis_solver']['difference']['dtheta_rad'] * 1e9, 4)} "
                f"({rel(c['thesis_solver']['difference']['relative_rotation'])})"
            ),
        ),
        _row(
            cases,
            "direction of motion [deg] (thesis settings)",
            lambda c: (
                "-"
                if c["thesis_solver"]["direction_deg"] is None
                else f"{c['thesis_solver']['direction_deg']:.10g}"
            ),
        ),
        _row(
            cases,
            "max abs theta_s [rad], max abs x_s, y_s [m] (thesis settings)",
            lambda c: (
                f"{_g(c['thesis_solver']['max_abs_theta_rad'], 3)}, "
                f"{_g(c['thesis_solver']['max_abs_xy_m'], 3)}"
            ),
        ),
        _row(
            cases,
            "residual Fcz state at the end, actuators 1-3 [N]",
            lambda c: ", ".join(f"{v:.3g}" for v in c["thesis_solver"]["residual_contact_force_N"]),
        ),
        _row(
            cases,
            "steps / rhs evaluations (thesis settings)",
            lambda c: f"{c['thesis_solver']['steps']} / {c['thesis_solver']['rhs_evaluations']}",
        ),
    ]
    out += _table(header, rows)
    out.append("")
    return out


def _convergence_section(cases: list[dict[str, Any]]) -> list[str]:
    """How far the final pose moves when the tolerance is tightened 100x."""
    out: list[str] = []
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
    return out


def _energy_section(cases: list[dict[str, Any]], header: list[str]) -> list[str]:
    """The energy balance over each run [J]."""
    out: list[str] = []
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
        _row(cases, label, lambda c, k=key: _g(c["energy"].get(k, float("nan")), 6))
        for label, key in keys
    ]
    out += _table(header, rows)
    out.append("")
    return out


def _consistency_section(checks: list[_Check]) -> list[str]:
    """The consistency checks (energy balance, convergence) and their verdicts."""
    out: list[str] = []
    out.append("## Consistency checks")
    out.append("")
    rows = [
        [c.case, c.claim, c.measured, "PASS" if c.passed else "FAIL"]
        for c in checks
        if c.kind == "consistency"
    ]
    out += _table(["case", "check", "measured", "verdict"], rows)
    out.append("")
    return out


def _figures_section(figures: dict[str, str]) -> list[str]:
    """How the figures are scaled, and each figure with its caption."""
    out: list[str] = []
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
    return out


def _first(value: Any) -> float:
    return float(value[0]) if isinstance(value, (tuple, list)) else float(value)


def _version(module: str) -> str:
    try:
        return __import__(module).__version__
    except Exception:  # pragma: no cover - informational only
        return "?"
