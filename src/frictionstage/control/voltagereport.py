"""The report of the voltage-input analysis: the numbers of
:func:`~frictionstage.control.voltages.analyze_voltages` and what they mean, in prose.
"""

from __future__ import annotations

import numpy as np

from frictionstage.control.operatingpoint import OperatingPointAnalysis
from frictionstage.control.voltages import VoltageAnalysis
from frictionstage.params import ParameterError

__all__ = ["format_voltage_analysis"]


def _fmt_dir(v: np.ndarray) -> str:
    return f"({v[0]:+.2f} x, {v[1]:+.2f} y, {v[2]:+.2f} r_a theta)"


def _fmt_groups(groups: dict, total: float) -> str:
    parts = [f"{name} {value:.1f}" for name, value in groups.items() if value > 0.05]
    return ", ".join(parts) if parts and total > 0.5 else "none"


def _drive_line(d) -> str:
    return (
        f"  drive: directions {', '.join(f'{a:g}' for a in d.directions_deg)} deg, amplitude "
        f"{', '.join(f'{a:g}' for a in d.amplitudes)} V, {min(d.frequencies):g} Hz"
    )


def _operating_point_row(p: OperatingPointAnalysis) -> str:
    lin = p.linearisation
    on = [j for j, m in enumerate(lin.mode) if m]
    slip = f"{min(lin.slip_speed[on]):.3f}" if on else "-"
    direct = (
        f"{p.pose.instantaneous_rank}@{p.pose.relative_degree + 1}"
        if p.pose.relative_degree >= 0
        else "0"
    )
    return (
        f"   {p.label:<38}{1e3 * lin.time:>8.3f}{slip:>8}{p.controllable_dimension:>6}"
        f"{p.pbh_uncontrollable:>5}{p.ctrb_rank:>6}{p.pose.rank:>6}{direct:>8}"
        f"{p.pose.gramian_condition_number:>11.3g}{p.observable_with_pose:>10}"
        f"{p.observable_with_velocity:>9}"
    )


def _linearisation_section(result: VoltageAnalysis) -> list[str]:
    """Part 1 of the report: the linearised model at the operating points."""
    n = result.n_actuators
    order = 6 + 10 * n
    pts = result.operating_points
    lines = [
        f"1. The hybrid model ({order} states of d77.m) linearised about in-contact states of a",
        f"   simulated trajectory, contact mode frozen, inputs the {3 * n} element voltages e_ji.",
        "   Dimensionless: states by their characteristic sizes, time by 1/omega, voltages by",
        "   the amplitude; ranks by an orthogonal Krylov basis (block Arnoldi) and PBH.",
    ]
    if pts:
        fd = max(p.linearisation.finite_difference_discrepancy for p in pts)
        bd = max(p.linearisation.input_discrepancy for p in pts)
        lines.append(
            f"   Finite differences: two step sizes agree to {fd:.1e}; dF/de matches its exact "
            f"value N/ma to {bd:.1e}."
        )
    lines.append("")
    lines.append(
        f"   {'operating point':<38}{'t [ms]':>8}{'slip':>8}{'ctrl':>6}{'PBH':>5}{'ctrb':>6}"
        f"{'pose':>6}{'direct':>8}{'Gram. cond':>11}{'obs(pose)':>10}{'obs(vel)':>9}"
    )
    lines += [_operating_point_row(p) for p in pts]
    lines += [
        "   (slip: smallest slip speed of the tips in contact [m/s]; ctrl: dimension of the",
        f"   controllable subspace of {order}; PBH: uncontrollable directions by the PBH test;",
        "   ctrb: rank of python-control's ctrb of the same scaled model; pose: rank of the pose",
        "   reachable; direct: rank of C A^k B, the pose directions the voltages act on through",
        "   the fewest integrations (@ how many); Gram. cond: condition number of the pose",
        f"   Gramian over {result.horizon:g} drive period; obs: observable subspace with the",
        "   pose or the stage velocity measured)",
        "",
        "   What it means:",
    ]
    lines += [f"   - {s}" for s in _operating_point_findings(pts)]
    return lines


def _cycle_map_section(result: VoltageAnalysis) -> list[str]:
    """Part 2 of the report: the per-cycle maps."""
    n = result.n_actuators
    lines = [
        "",
        "2. The per-cycle map: drive settings of one cycle -> pose change over it, from rest,",
        "   full hybrid model; Jacobian by central differences (pose as dx, dy, r_a dtheta).",
    ]
    for m in result.cycle_maps:
        what = (
            f"directions [rad] and relative amplitudes of the {n} actuators"
            if m.parametrisation == "directions-amplitudes"
            else f"relative amplitudes of the {3 * n} element voltages"
        )
        lines.append(
            f"   {what}: rank {m.rank}, singular values "
            + ", ".join(f"{v:.3g}" for v in m.singular_values)
            + f" m, condition number {m.condition_number:.3g}; weakest pose change "
            f"{_fmt_dir(m.weakest_direction)}; step sizes agree to "
            f"{m.finite_difference_discrepancy:.1e}"
        )
    if result.below_threshold is not None:
        b = result.below_threshold
        lines.append(
            f"   at half the threshold amplitude (the tips never reach the stage): rank "
            f"{b.rank}, largest singular value {b.singular_values[0]:.3g} m"
        )
    lines += ["", "   What it means:"]
    lines += [f"   - {s}" for s in _cycle_findings(result)]
    return lines


def format_voltage_analysis(result: VoltageAnalysis) -> str:
    """A readable report of :func:`~frictionstage.control.voltages.analyze_voltages`: the
    numbers and what they mean.

    Parameters
    ----------
    result : VoltageAnalysis
        The analysis.

    Returns
    -------
    str
        The report (no trailing newline).
    """
    if not isinstance(result, VoltageAnalysis):
        raise ParameterError(f"result: expected VoltageAnalysis, got {type(result).__name__}")
    lines = [
        "Voltage-input controllability and observability (thesis section 3.6, left open there)",
        _drive_line(result.drive),
        "",
        *_linearisation_section(result),
    ]
    if result.cycle_maps:
        lines += _cycle_map_section(result)
    design = _design_findings(result)
    if design:
        lines += ["", "For the design:"]
        lines += [f"  - {s}" for s in design]
    return "\n".join(lines)


def _design_findings(result: VoltageAnalysis) -> list[str]:
    out = []
    by_count: dict[int, list[float]] = {}
    for p in result.operating_points:
        n_on = sum(p.linearisation.mode)
        if n_on:
            by_count.setdefault(n_on, []).append(p.pose.gramian_condition_number)
    if len(by_count) > 1:
        parts = [
            f"{n} tip{'s' if n > 1 else ''} {min(v):.3g}"
            + (f"-{max(v):.3g}" if max(v) > min(v) * 1.01 else "")
            for n, v in sorted(by_count.items(), reverse=True)
        ]
        out.append(
            "Conditioning of the pose reach falls with fewer tips in contact (Gramian "
            "condition numbers: " + ", ".join(parts) + "), and one tip alone acts on only two "
            "pose directions directly: at the points analysed, drives that keep most tips in "
            "contact together (the thesis's in-phase drive) are better conditioned than "
            "staggered ones."
        )
    weakest = [
        p.pose.weakest_direction for p in result.operating_points if any(p.linearisation.mode)
    ] + [m.weakest_direction for m in result.cycle_maps if m.rank == 3]
    if weakest and all(int(np.argmax(np.abs(w))) == 2 for w in weakest):
        out.append(
            "Rotation is the largest component of every weakest direction found, in the "
            "linearised model and in the per-cycle map alike."
        )
    if any(not any(p.linearisation.mode) for p in result.operating_points) or (
        result.below_threshold is not None and result.below_threshold.rank == 0
    ):
        out.append(
            "The voltages reach the stage only while a tip touches it, and a pose sensor sees "
            "nothing of the actuators in free flight: a voltage-level controller can act only "
            "during contact, which the per-cycle map (one decision per drive cycle) matches."
        )
    out.append(
        "Limits: the continuous analysis freezes the contact mode at single states (a local, "
        "frozen-time statement about a periodic hybrid system); the per-cycle map starts from "
        "rest. Neither is a proof of controllability of the hybrid system over many cycles."
    )
    return out


def _operating_point_findings(pts: tuple[OperatingPointAnalysis, ...]) -> list[str]:
    out = []
    free = [p for p in pts if not any(p.linearisation.mode)]
    contact = [p for p in pts if any(p.linearisation.mode)]
    for p in free:
        out.append(
            f"In free flight the stage is uncontrollable from the voltages: pose and velocity "
            f"rank {p.pose.rank} and {p.velocity.rank}; only {p.controllable_dimension} element "
            f"states respond (two per element: Fcm and z move together). A pose sensor then "
            f"observes only {p.observable_with_pose} states (the stage's own), nothing of the "
            f"actuators."
        )
    for p in contact:
        unc = p.order - p.controllable_dimension
        explained = min(p.known_conserved, unc)
        text = (
            f"{p.label[0].upper()}{p.label[1:]}: {p.controllable_dimension} of {p.order} states "
            f"controllable; the {unc} others are invariants (PBH finds them all at lambda = "
            f"0), {explained} of them the model's known ones (Fcm - z/Cm per element, "
            f"Fcz - kz za per tip)"
        )
        for groups in p.extra_invariants:
            share = ", ".join(
                f"{name} {100 * v:.0f}%" for name, v in sorted(groups.items(), key=lambda g: -g[1])
            )
            text += f", plus one more tying together {share}"
        text += ". "
        if p.pose.rank == 3:
            text += (
                f"The pose is output-controllable; the voltages act on "
                f"{p.pose.instantaneous_rank} pose direction(s) directly (through "
                f"{p.pose.relative_degree + 1} integrations)"
            )
            if p.pose.instantaneous_rank < 3:
                text += (
                    ", the others only through the dynamics (a single point force cannot make "
                    "an independent torque)"
                )
            text += (
                f"; within the horizon the weakest pose direction "
                f"{_fmt_dir(p.pose.weakest_direction)} is reached "
                f"{p.pose.gramian_condition_number:.3g} times less than the strongest."
            )
        else:
            text += f"Only {p.pose.rank} pose direction(s) can be steered."
        out.append(text)
    if contact:
        ctrb = sorted({p.ctrb_rank for p in contact})
        dims = sorted({p.controllable_dimension for p in contact})
        if ctrb != dims:
            out.append(
                f"python-control's ctrb gives rank {', '.join(map(str, ctrb))} where the "
                f"orthogonal basis and PBH agree on {', '.join(map(str, dims))}: at "
                f"{contact[0].order} states the powers A^k B span too many orders of magnitude; "
                f"do not trust ctrb on the full model."
            )
        for p in (p for p in contact if all(p.linearisation.mode)):
            hidden = p.order - p.observable_with_pose
            lost = _fmt_groups(p.unobservable_groups_pose or {}, hidden)
            text = (
                f"Observability with all tips in contact: a pose sensor observes "
                f"{p.observable_with_pose} of {p.order} states (unobservable: {lost}); a velocity "
                f"sensor {p.observable_with_velocity} (it cannot see the pose, as in the force "
                f"model)."
            )
            groups = p.unobservable_groups_pose or {}
            if groups.get("element elongation z", 0) > 0.95 * hidden > 0:
                text += (
                    " The elongations z enter the frozen-mode dynamics nowhere (Fcm carries the "
                    "element spring force; z only decides the contact switches), so their "
                    "invisibility belongs to the linearisation: in the hybrid system the switch "
                    "times reveal them."
                )
            out.append(text)
        single = [p for p in contact if sum(p.linearisation.mode) == 1]
        if single:
            out.append(
                f"With a single tip in contact a pose sensor observes "
                f"{min(p.observable_with_pose for p in single)} states: the lifted actuators' "
                f"states are invisible until their tips touch again."
            )
    return out


def _cycle_findings(result: VoltageAnalysis) -> list[str]:
    out = []
    n = result.n_actuators
    names = {
        "directions-amplitudes": f"{n} directions and {n} amplitudes",
        "voltage-amplitudes": f"{3 * n} element-voltage amplitudes",
    }
    for m in result.cycle_maps:
        what = names[m.parametrisation]
        if m.rank == 3:
            main = ["x", "y", "rotation"][int(np.argmax(np.abs(m.weakest_direction)))]
            out.append(
                f"With the {what} as per-cycle inputs every pose change can be commanded "
                f"(rank 3), with a condition number of {m.condition_number:.3g}: the weakest "
                f"direction, mostly {main}, needs that many times the setting change of the "
                f"strongest; {len(m.inputs) - 3} settings are redundant for positioning."
            )
        else:
            out.append(f"With the {what} the map has rank {m.rank}: not every pose change.")
        if m.finite_difference_discrepancy > 1e-3:
            out.append(
                f"The map of the {what} is reproducible only to about "
                f"{m.finite_difference_discrepancy:.0e}: central differences at two step sizes "
                f"differ by that much and the gap does not close as the steps shrink, so the "
                f"map is rough at that level (the cause was not isolated; a tighter integrator "
                f"tolerance does not change it). Its singular values, rank and conditioning are "
                f"good to about that level, not better."
            )
    if len(result.cycle_maps) == 2 and all(m.rank == 3 for m in result.cycle_maps):
        a, b = result.cycle_maps
        out.append(
            f"Per-element voltage control adds no pose authority over the per-actuator "
            f"settings: both reach all three pose directions, with condition numbers "
            f"{a.condition_number:.3g} and {b.condition_number:.3g}."
        )
    b = result.below_threshold
    if b is not None:
        out.append(
            f"Below the threshold amplitude the map is exactly zero (rank {b.rank}): no contact, "
            f"no control; per-cycle control must keep the amplitude above it."
        )
    return out
