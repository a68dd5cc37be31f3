"""The measurements behind the datasheet, each one run of the full hybrid model.

Every measurement drives all actuators with the problem's elliptical drive steered to one
direction, from rest, and reads the stage's pose and the input work (the energy balance's
quadrature) at whole drive cycles.  A steady figure is the mean over ``measure_cycles``
cycles after ``settle_cycles`` cycles of start-up; the window's two halves must agree (the
start-up transient is gone) or the figure says it is not converged.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.drive import STEERABLE, EllipticalDrive
from frictionstage.params import PRESET_DRIVES, ParameterError
from frictionstage.problem import Problem

__all__ = [
    "AXES",
    "ElementCurrents",
    "SteadyMotion",
    "HeldForce",
    "axis_directions",
    "nominal_drive",
    "steady_motion",
    "held_force",
    "element_voltage_peaks",
    "element_currents",
]

#: The stage's degrees of freedom: name, unit of the velocity, unit of the load.
AXES: dict[str, tuple[int, str, str]] = {
    "x": (0, "m/s", "N"),
    "y": (1, "m/s", "N"),
    "theta": (2, "rad/s", "N m"),
}

#: The two halves of the measuring window must agree within this (relative to the mean);
#: with the thesis stage they agree to 1e-9 (its bearings damp the stage in 0.1 ms).
CONVERGED = 1e-3

#: A held stage is this many times heavier (mass and inertia) than the stage: it keeps
#: the contact conditions of the model, and its velocity stays below 1e-9 of the tips'.
HELD_MASS_FACTOR = 1e9


def _check_axis(axis: str) -> int:
    if axis not in AXES:
        raise ParameterError(f"axis: unknown axis {axis!r}; valid: {', '.join(AXES)}")
    return AXES[axis][0]


def nominal_drive(problem: Problem) -> EllipticalDrive:
    """The problem's elliptical drive, or the preset's when it has another kind of drive."""
    drive = problem.drive
    if drive.supports(STEERABLE):
        return EllipticalDrive(
            tuple(drive.directions_deg),
            amplitude=max(drive.amplitudes),
            ellipse_ratio=drive.ellipse_ratios[0],
            frequency=drive.frequencies[0],
        )
    settings = PRESET_DRIVES.get(problem.preset or "thesis", PRESET_DRIVES["thesis"])
    return EllipticalDrive((0.0,) * problem.n_actuators, **settings)


def axis_directions(problem: Problem, axis: str | float) -> tuple[float, ...]:
    """Ellipse directions [deg] that move the stage along ``axis``: every actuator the
    same direction for ``"x"`` (0 deg), ``"y"`` (90 deg) or an angle in degrees; tangent
    to the actuator circle (counter-clockwise) for ``"theta"``."""
    n = problem.n_actuators
    if axis == "theta":
        return tuple((a + 90.0) % 360.0 for a in problem.parameters.actuator_angles_deg)
    if axis == "x":
        return (0.0,) * n
    if axis == "y":
        return (90.0,) * n
    if isinstance(axis, (int, float)) and not isinstance(axis, bool) and math.isfinite(axis):
        return (float(axis) % 360.0,) * n
    raise ParameterError(f"axis: expected x, y, theta or a direction in degrees, got {axis!r}")


@dataclass(frozen=True)
class SteadyMotion:
    """The stage's motion from rest under one drive and one constant load.

    Attributes
    ----------
    velocity : ndarray (3,)
        Steady velocity ``(vx [m/s], vy [m/s], omega [rad/s])``: the pose change over the
        measuring window divided by its duration.
    per_cycle : ndarray (cycles, 3)
        The pose change of every cycle from the start [m, m, rad].
    input_power : float
        Mean electrical power the elements take over the window [W]: the energy
        balance's input work (which counts the external load's work as input too) less
        the load's work, divided by the window's duration.
    startup_cycles : int or None
        Cycles from rest until a cycle's pose change first reaches 90% of the steady one
        (projected on it); None if the stage does not move.
    converged : bool
        The two halves of the window agree within :data:`CONVERGED`.
    half_difference : float
        Their difference relative to the mean velocity [-].
    settle_cycles, measure_cycles : int
        Cycles left out for start-up, and cycles averaged.
    period : float
        Drive period [s].
    """

    velocity: np.ndarray
    per_cycle: np.ndarray
    input_power: float
    startup_cycles: int | None
    converged: bool
    half_difference: float
    settle_cycles: int
    measure_cycles: int
    period: float


def _problem_for(problem: Problem, directions, amplitude, frequency, load) -> Problem:
    base = nominal_drive(problem)
    drive = dataclasses.replace(
        base,
        directions_deg=tuple(directions),
        amplitude=base.amplitudes[0] if amplitude is None else float(amplitude),
        frequency=base.frequencies[0] if frequency is None else float(frequency),
    )
    model = problem.model.replace(external_load=tuple(float(v) for v in load))
    return problem.replace(drive=drive, model=model)


def steady_motion(
    problem: Problem,
    directions: tuple[float, ...],
    *,
    amplitude: float | None = None,
    frequency: float | None = None,
    load: tuple[float, float, float] = (0.0, 0.0, 0.0),
    settle_cycles: int = 10,
    measure_cycles: int = 10,
) -> SteadyMotion:
    """Run from rest and measure the steady motion (see :class:`SteadyMotion`).

    Parameters
    ----------
    problem : Problem
        The stage and model (its drive gives the ellipse ratio and the defaults).
    directions : N floats
        Ellipse direction of each actuator [deg].
    amplitude, frequency : float, optional
        Drive amplitude [V] and frequency [Hz] (default: the problem's).
    load : three floats
        Constant external load ``(Fx [N], Fy [N], Tz [N m])`` on the stage.
    settle_cycles, measure_cycles : int
        Cycles left out for start-up, and cycles averaged (an even number >= 2).
    """
    from frictionstage.stepping import Stepper

    if measure_cycles < 2 or measure_cycles % 2:
        raise ParameterError(f"measure_cycles: must be even and >= 2, got {measure_cycles}")
    if settle_cycles < 1:
        raise ParameterError(f"settle_cycles: must be >= 1, got {settle_cycles}")
    pb = _problem_for(problem, directions, amplitude, frequency, load)
    plant = Stepper(pb)
    work = plant.layout.quadratures  # input work, the first quadrature
    total = settle_cycles + measure_cycles
    poses = np.empty((total + 1, 3))
    works = np.empty(total + 1)
    poses[0], works[0] = plant.pose, plant.full_state[work]
    for k in range(1, total + 1):
        plant.advance_cycles(1)
        poses[k], works[k] = plant.pose, plant.full_state[work]
    period = plant.period
    window = measure_cycles * period
    s = settle_cycles
    velocity = (poses[-1] - poses[s]) / window
    half = measure_cycles // 2
    first = (poses[s + half] - poses[s]) / (half * period)
    second = (poses[-1] - poses[s + half]) / (half * period)
    scale = float(np.linalg.norm(velocity))
    half_difference = float(np.linalg.norm(first - second) / max(scale, 1e-300))
    converged = bool(half_difference <= CONVERGED)
    per_cycle = np.diff(poses, axis=0)
    steady = velocity * period
    startup: int | None = None
    norm2 = float(steady @ steady)
    if norm2 > 0.0:
        reached = np.nonzero(per_cycle @ steady / norm2 >= 0.9)[0]
        startup = int(reached[0]) + 1 if reached.size else None
    return SteadyMotion(
        velocity=velocity,
        per_cycle=per_cycle,
        # the model's input quadrature counts the external load's work as input too
        input_power=float(works[-1] - works[s] - np.dot(load, poses[-1] - poses[s])) / window,
        startup_cycles=startup,
        converged=converged,
        half_difference=half_difference,
        settle_cycles=settle_cycles,
        measure_cycles=measure_cycles,
        period=period,
    )


def _sampled_cycles(pb: Problem, settle: int, measure: int, samples_per_cycle: int):
    """A run of ``settle + measure`` cycles from rest sampled ``samples_per_cycle`` times a
    cycle, and the mask of the samples of the ``measure`` cycles after start-up."""
    from frictionstage.simulate import simulate

    period = pb.drive.period
    pb = pb.replace(solver=pb.solver.replace(sample_interval=period / samples_per_cycle))
    ds = simulate(pb, (settle + measure) * period)
    return ds, ds.time.values >= settle * period * (1.0 - 1e-12)


@dataclass(frozen=True)
class HeldForce:
    """Time-averaged contact forces on a stage held at rest (the blocked force).

    Attributes
    ----------
    force : float
        Mean tangential force of all tips along the axis [N], or their torque about the
        stage centre [N m] for ``theta``.
    normal_force : float
        Mean normal force summed over the tips [N] (zero off contact).
    viscous_bound : float
        ``Rv`` times the mean of ``|slip|`` along the axis summed over the tips in contact
        [N] (times the actuator radius for ``theta``): the most the viscous friction can add.
    friction_coefficient : float
        The law's Coulomb coefficient ``mu`` [-].
    stage_speed : float
        Largest stage speed of the held stage over the window [m/s] (a check of the hold).
    tip_speed : float
        Largest tangential slip over the window [m/s] (what the hold is compared with).
    settle_cycles, measure_cycles : int
    samples_per_cycle : int
    """

    force: float
    normal_force: float
    viscous_bound: float
    friction_coefficient: float
    stage_speed: float
    tip_speed: float
    settle_cycles: int
    measure_cycles: int
    samples_per_cycle: int


def held_force(
    problem: Problem,
    axis: str,
    *,
    amplitude: float | None = None,
    frequency: float | None = None,
    settle_cycles: int = 4,
    measure_cycles: int = 4,
    samples_per_cycle: int = 2000,
) -> HeldForce:
    """Drive the tips against a held stage and average the friction force they apply.

    The model has no option that pins the stage, so the stage is made
    :data:`HELD_MASS_FACTOR` times heavier (mass and moment of inertia): it starts at rest
    and its velocity stays negligible against the tips' (``stage_speed`` reports it).  The
    friction forces come from the law itself at the sampled slips and normal forces
    (:func:`frictionstage.simulate.tangential_forces`), averaged with the trapezoidal rule
    over whole cycles; for a law with a stick phase the force while sticking is a
    constraint force the samples do not hold, so this measurement needs a law without one.
    """
    from frictionstage.simulate import contact_slip, tangential_forces

    index = _check_axis(axis)
    law = problem.model.law(problem.parameters)
    if law.has_stick:
        raise ParameterError(
            f"friction: the held-stage force is measured from the slip, which the "
            f"{law.name} law does not define while sticking"
        )
    params = problem.parameters
    heavy = params.replace(
        stage_mass=params.stage_mass * HELD_MASS_FACTOR,
        stage_inertia=params.stage_inertia * HELD_MASS_FACTOR,
    )
    pb = _problem_for(problem.replace(parameters=heavy), axis_directions(problem, axis),
                      amplitude, frequency, (0.0, 0.0, 0.0))  # fmt: skip
    ds, keep = _sampled_cycles(pb, settle_cycles, measure_cycles, samples_per_cycle)
    t = ds.time.values[keep]
    force = tangential_forces(ds).values[keep]  # (time, actuator, xy)
    slip = contact_slip(ds).values[keep]
    fz = ds["contact_force_N"].values[keep]
    in_contact = ds["contact"].values[keep] > 0
    pos = params.actuator_positions()
    if index == 2:
        along = force[..., 1] * pos[None, :, 0] - force[..., 0] * pos[None, :, 1]
        # the slip along the tangent of each actuator's circle, times its lever
        tangent = np.column_stack([-pos[:, 1], pos[:, 0]])
        lever = np.linalg.norm(pos, axis=1)
        slip_along = np.abs(np.einsum("tjc,jc->tj", slip, tangent / lever[:, None])) * lever
    else:
        along = force[..., index]
        slip_along = np.abs(slip[..., index])
    duration = t[-1] - t[0]

    def mean(v: np.ndarray) -> float:
        return float(np.trapezoid(v, t) / duration)

    rv = float(getattr(law, "Rv", 0.0))
    vel = np.column_stack([ds["vx_m_s"].values[keep], ds["vy_m_s"].values[keep]])
    return HeldForce(
        force=mean(np.sum(along, axis=1)),
        normal_force=mean(np.sum(np.where(in_contact, fz, 0.0), axis=1)),
        viscous_bound=rv * mean(np.sum(np.where(in_contact, slip_along, 0.0), axis=1)),
        friction_coefficient=float(getattr(law, "mu", getattr(law, "mu_k", math.nan))),
        stage_speed=float(np.max(np.hypot(vel[:, 0], vel[:, 1]))),
        tip_speed=float(np.max(np.linalg.norm(slip, axis=2))),
        settle_cycles=settle_cycles,
        measure_cycles=measure_cycles,
        samples_per_cycle=samples_per_cycle,
    )


def element_voltage_peaks(problem: Problem, drive: Any, samples: int = 4096) -> dict[str, float]:
    """Peak element voltage [V] and peak rate of change [V/s] of a drive over one period,
    from its element voltages sampled ``samples`` times per period (the rate by the
    periodic central difference, relative error about ``(2 pi / samples)^2 / 6``), and
    what the elements' capacitance ``C0`` draws: the peak charging current ``C0 dv/dt``
    [A] of an element and the apparent power ``V_rms C0 (dv/dt)_rms`` [VA] of the largest
    element and of all ``3 N`` (a capacitor's is all reactive: for a sinusoid of amplitude
    ``V`` at ``w``, ``C0 V^2 w / 2``)."""
    period = drive.period
    t = np.arange(samples) * (period / samples)
    v = drive.voltages(problem.parameters, t)  # (time, actuator, element)
    rate = (np.roll(v, -1, axis=0) - np.roll(v, 1, axis=0)) / (2.0 * period / samples)
    c0 = problem.parameters.element_capacitance
    apparent = np.sqrt(np.mean(v**2, axis=0)) * c0 * np.sqrt(np.mean(rate**2, axis=0))
    return {
        "peak_element_voltage_V": float(np.max(np.abs(v))),
        "peak_voltage_rate_V_s": float(np.max(np.abs(rate))),
        "peak_element_current_A": float(c0 * np.max(np.abs(rate))),
        "element_reactive_power_VA": float(np.max(apparent)),
        "total_reactive_power_VA": float(np.sum(apparent)),
    }


@dataclass(frozen=True)
class ElementCurrents:
    """What the amplifier delivers to the elements while the stage moves (one run).

    Each element is a capacitance ``C0`` in parallel with the electromechanical
    transformer: its current is ``i = C0 de/dt + N v``, the charging current and the
    motional current of its velocity ``v`` (the state ``v_ij`` of the model; ``N`` the
    transformer modulus, in N/V = C/m).

    Attributes
    ----------
    peak_current : float
        Largest ``|i|`` of any element over the window [A].
    peak_charging_current, peak_motional_current : float
        Largest ``|C0 de/dt|`` and ``|N v|`` of any element [A].
    element_apparent_power : float
        Largest ``V_rms I_rms`` of one element [VA].
    total_apparent_power : float
        ``V_rms I_rms`` summed over the ``3 N`` elements [VA].
    real_power : float
        Mean of ``e i`` summed over the elements [W]: the charging part averages to zero
        over whole cycles, so it is ``N e v``, the energy balance's electrical input.
    settle_cycles, measure_cycles, samples_per_cycle : int
    """

    peak_current: float
    peak_charging_current: float
    peak_motional_current: float
    element_apparent_power: float
    total_apparent_power: float
    real_power: float
    settle_cycles: int
    measure_cycles: int
    samples_per_cycle: int


def element_currents(
    problem: Problem,
    directions: tuple[float, ...],
    *,
    amplitude: float | None = None,
    settle_cycles: int = 4,
    measure_cycles: int = 2,
    samples_per_cycle: int = 2000,
) -> ElementCurrents:
    """Run the stage from rest under the nominal drive steered to ``directions`` [deg] and
    measure the elements' currents over ``measure_cycles`` whole cycles after
    ``settle_cycles`` (see :class:`ElementCurrents`).  The voltages and their rates come
    from the drive itself at the samples (the rate by a central difference over a
    millionth of a period), the element velocities from the run's states, and the means
    are trapezoidal over whole cycles."""

    if settle_cycles < 0 or measure_cycles < 1 or samples_per_cycle < 16:
        raise ParameterError(
            "element_currents: need settle_cycles >= 0, measure_cycles >= 1 and "
            f"samples_per_cycle >= 16, got {settle_cycles}, {measure_cycles}, "
            f"{samples_per_cycle}"
        )
    pb = _problem_for(problem, directions, amplitude, None, (0.0, 0.0, 0.0))
    ds, keep = _sampled_cycles(pb, settle_cycles, measure_cycles, samples_per_cycle)
    t = ds.time.values[keep]
    n = pb.n_actuators
    names = [f"v{i + 1}{j + 1}" for j in range(n) for i in range(3)]
    v = ds["states"].sel(state=names).values[keep].reshape(t.size, n, 3)  # (time, act, elem)
    params = pb.parameters
    e = pb.drive.voltages(params, t)
    dt = 1e-6 * pb.drive.period
    rate = (pb.drive.voltages(params, t + dt) - pb.drive.voltages(params, t - dt)) / (2 * dt)
    charging = params.element_capacitance * rate
    motional = params.transformer_modulus * v
    current = charging + motional
    duration = t[-1] - t[0]

    def mean(x: np.ndarray) -> np.ndarray:
        return np.trapezoid(x, t, axis=0) / duration

    apparent = np.sqrt(mean(e**2)) * np.sqrt(mean(current**2))
    return ElementCurrents(
        peak_current=float(np.max(np.abs(current))),
        peak_charging_current=float(np.max(np.abs(charging))),
        peak_motional_current=float(np.max(np.abs(motional))),
        element_apparent_power=float(np.max(apparent)),
        total_apparent_power=float(np.sum(apparent)),
        real_power=float(np.sum(mean(e * current))),
        settle_cycles=settle_cycles,
        measure_cycles=measure_cycles,
        samples_per_cycle=samples_per_cycle,
    )
