"""Closed-loop positioning on the full hybrid plant (the full model with contact events).

The loop runs once per drive cycle: a position sensor samples the *true* pose, the
controller turns the readings into one (direction, amplitude) per actuator for the next
cycle, and the plant (a :class:`~frictionstage.stepping.Stepper` on the plant's problem)
advances over that cycle.  The controller sees only the sensor.

Plant and controller are kept apart: the plant is one :class:`~frictionstage.problem.Problem`,
the controller's model another (by default the same), and the controller is calibrated on
its own model only (:func:`frictionstage.control.reduced.identify`).  So a plant whose
friction law, parameters or kinematics differ from what the controller believes is one
argument away: ``move(plant, to, model=model)``.

The controller is :class:`~frictionstage.control.controller.PoseController` (see its module
for the method).  While it saturates the drive (the coarse phase) it may hold one drive for
many cycles; the loop then advances the plant in one call and takes the pose at every cycle
boundary from the integrator's dense output, so the records stay per cycle while the
per-cycle Python work vanishes.  Every record is kept in preallocated arrays and turned
into one :class:`xarray.Dataset` at the end, the ``records`` of the run's typed result
(:class:`~frictionstage.control.looprun.LoopRun`).

The controller's model is identified inside the loop (:mod:`~frictionstage.control.loopfit`):
at a few cycles of the run and on a controller's fault, the model replays the run's drive;
where it disagrees with the sensor beyond the sensor's noise, the candidate parameters that
explain the record (damping, contact stiffness, gap, friction coefficient, transformer
modulus) are fitted, the reduced model is identified again on the fitted model, and the loop
goes on with a controller warm-started from the run so far (``refit=False``: the model stays,
and a fault switches the drive off).

The loop's parts, one job each: :mod:`~frictionstage.control.loopsetup` (the sensor, the
window, the drive settings, the problems and the controller),
:mod:`~frictionstage.control.runloop` (:func:`run_closed_loop`, the cycles and their
records), :mod:`~frictionstage.control.loopfit` (the model identified from the run),
:mod:`~frictionstage.control.looplimits` (the drive's limit and the expected wall time) and
:mod:`~frictionstage.control.loopsummary` (the summary of a run), and
:mod:`~frictionstage.control.looprun` (the result).  This module holds the two
tasks, :func:`move` and :func:`track_circle`, and names the loop's public parts where they
were always imported from.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from frictionstage.control.looplimits import (
    ANNOUNCE_SECONDS,
    default_max_cycles,
    drive_limit,
    expected_seconds,
)
from frictionstage.control.looprun import LoopRun
from frictionstage.control.loopsetup import (
    LoopSettings,
    PositionSensor,
    Window,
    _checked_sensor_window,
    _pose,
    _whole,
    loop_problems,
    make_controller,
)
from frictionstage.control.loopsummary import (
    loop_summary,
)
from frictionstage.control.refit import refit_damping
from frictionstage.control.runloop import MAX_LOOP_CYCLES, run_closed_loop
from frictionstage.params import ParameterError, StageParameters, check_number
from frictionstage.problem import Problem
from frictionstage.stepcost import _duration_text as _duration

__all__ = [
    "PositionSensor",
    "Window",
    "LoopSettings",
    "run_closed_loop",
    "move",
    "track_circle",
    "loop_summary",
    "drive_limit",
    "default_max_cycles",
    "expected_seconds",
    "make_controller",
    "refit_damping",
    "loop_problems",
    "MAX_LOOP_CYCLES",
    "ANNOUNCE_SECONDS",
    "TRACK_MAX_ERROR",
    "TRACK_MAX_ANGLE_ERROR",
]

#: Default acceptance of a tracking run: peak x-y error [m] and theta error [rad].
TRACK_MAX_ERROR = 1e-7
TRACK_MAX_ANGLE_ERROR = 1e-6


# ---------------------------------------------------------------------- move
def move(
    plant: Problem | StageParameters,
    to: Any,
    *,
    model: Problem | StageParameters | None = None,
    hold_cycles: int = 20,
    max_cycles: int | None = None,
    window: Window | None = None,
    sensor: PositionSensor | None = None,
    frequency: float | None = None,
    max_amplitude: float | None = None,
    ellipse_ratio: float | None = None,
    progress: bool | None | Callable[[int, int], None] = False,
    announce: Callable[[str], None] | None = None,
    refit: bool = True,
) -> LoopRun:
    """Move the stage to the pose ``to`` and hold it there for ``hold_cycles`` cycles.

    Parameters
    ----------
    plant : Problem or StageParameters
        The plant.
    to : three numbers
        Target pose ``(x [m], y [m], theta [rad])``; the stage starts at rest at the origin.
    model : Problem or StageParameters, optional
        The controller's model (default: the plant).
    hold_cycles : int
        Cycles the true error must stay inside the window.
    max_cycles : int, optional
        Give up after this many cycles (default: :func:`default_max_cycles`).
    window, sensor, frequency, max_amplitude, ellipse_ratio, progress, refit
        As :func:`run_closed_loop`.
    announce : callable, optional
        ``announce(text)`` is called before a run expected to last more than
        :data:`ANNOUNCE_SECONDS`, with its expected cycles and wall time.

    Returns
    -------
    LoopRun
        The result of :func:`run_closed_loop`; its outcome is :func:`loop_summary` with
        the target, the drive's limit and the most cycles allowed.

    Raises
    ------
    ParameterError
        One line naming the argument: a target that is not three finite numbers, a count
        that is not a whole number, or a travel beyond :data:`MAX_LOOP_CYCLES`.
    """
    goal = _pose("to", to)
    hold_cycles = _whole("hold_cycles", hold_cycles, 0)
    if max_cycles is not None:
        max_cycles = _whole("max_cycles", max_cycles, 1)
    sensor, window = _checked_sensor_window(sensor, window)
    plant_p, model_p, settings = loop_problems(
        plant, model, frequency=frequency, max_amplitude=max_amplitude, ellipse_ratio=ellipse_ratio
    )
    controller = make_controller(model_p, settings, window=window, sensor=sensor)
    if announce is not None:
        _announce_weak_model(announce, controller.model)
    start = np.zeros(3)
    limit = drive_limit(controller.model, start, goal)
    if max_cycles is None:
        max_cycles = default_max_cycles(controller.model, start, goal)
        if max_cycles > MAX_LOOP_CYCLES:
            seconds = expected_seconds(plant_p, settings, limit)
            raise ParameterError(
                f"to: a move of {np.linalg.norm(goal[:2]):.3g} m needs about {limit:.3g} cycles "
                f"at full drive (~{_duration(seconds)}), beyond the limit of {MAX_LOOP_CYCLES} "
                "cycles of a closed-loop run"
            )
    if announce is not None:
        _announce_move(announce, plant_p, settings, limit, max_cycles)
    run = run_closed_loop(
        plant_p,
        goal,
        max_cycles,
        model=model_p,
        controller=controller,
        sensor=sensor,
        window=window,
        hold_cycles=hold_cycles,
        progress=progress,
        refit=refit,
    )
    outcome = dict(run.outcome)  # loop_summary(run, hold_cycles): run_closed_loop's own
    outcome["target"] = {"x_m": float(goal[0]), "y_m": float(goal[1]), "theta_rad": float(goal[2])}
    outcome["drive_limit_cycles"] = limit
    outcome["max_cycles"] = max_cycles
    if outcome["settle_cycles"] is not None and limit > 0:
        outcome["settle_over_drive_limit"] = outcome["settle_cycles"] / limit
    return run.with_outcome(**outcome)


def _announce_move(
    announce: Callable[[str], None],
    plant: Problem,
    settings: LoopSettings,
    limit: float,
    max_cycles: int,
) -> None:
    """Tell ``announce`` that a move cannot settle within ``max_cycles`` (its drive limit,
    ``limit`` [cycles], is beyond them) and, for one expected to last more than
    :data:`ANNOUNCE_SECONDS`, its cycles and wall time."""
    if limit > max_cycles:
        announce(
            f"the travel needs about {limit:.3g} cycles at full drive, more than the "
            f"{max_cycles} allowed (max_cycles): the move cannot settle"
        )
    seconds = expected_seconds(plant, settings, min(limit, max_cycles))
    if seconds > ANNOUNCE_SECONDS:
        announce(f"about {limit:.3g} cycles at full drive for this travel, ~{_duration(seconds)}")


#: The reduced model's relative prediction error (RMS over its validation sequence) above
#: which ``move`` and ``track`` say so: the controller then corrects from the sensor
#: rather than from its model, and tracking errors grow about in proportion.
WEAK_MODEL_ERROR = 0.005


def _announce_weak_model(announce: Callable[[str], None], reduced: Any) -> None:
    """Tell ``announce`` when the controller's reduced model predicts the plant's fine
    motion poorly (:data:`WEAK_MODEL_ERROR`), and what that limits."""
    v = getattr(reduced, "validation", None) or {}
    errors = {a: v.get(f"relative_rms_{a}") for a in ("x", "y", "theta")}
    worst = max((e for e in errors.values() if e is not None), default=0.0)
    if worst <= WEAK_MODEL_ERROR:
        return
    parts = ", ".join(f"{a} {100 * e:.2g} %" for a, e in errors.items() if e is not None)
    announce(
        f"the controller's reduced model predicts the fine motion with {parts} RMS error "
        f"over {v.get('cycles', '?')} validation cycles (well-modelled stages: under "
        f"{100 * WEAK_MODEL_ERROR:g} %); feedback has to make up the difference, so tracking "
        "errors and settling times grow with it (at a 1 um gap the tips' contact time varies "
        "strongly with the amplitude; a larger gap or the thesis's 10 um models better)"
    )


# ---------------------------------------------------------------------- tracking
def track_circle(
    plant: Problem | StageParameters,
    radius: float,
    period: float,
    *,
    n_periods: float = 1.0,
    model: Problem | StageParameters | None = None,
    sensor: PositionSensor | None = None,
    frequency: float | None = None,
    max_amplitude: float | None = None,
    ellipse_ratio: float | None = None,
    max_error: float = TRACK_MAX_ERROR,
    max_angle_error: float = TRACK_MAX_ANGLE_ERROR,
    progress: bool | None | Callable[[int, int], None] = False,
    announce: Callable[[str], None] | None = None,
    refit: bool = True,
) -> LoopRun:
    """Track a circle of ``radius`` [m] traversed in ``period`` [s], starting at the origin.

    The reference is ``x = R (1 - cos(2 pi t / P))``, ``y = R sin(2 pi t / P)``,
    ``theta = 0``; the controller sees it ahead over its horizon.

    Parameters
    ----------
    plant : Problem or StageParameters
        The plant.
    radius : float
        Circle radius [m].
    period : float
        Time for one turn [s] (at least one drive cycle in all).
    n_periods : float
        Turns to track.
    model : Problem or StageParameters, optional
        The controller's model (default: the plant).
    sensor, frequency, max_amplitude, ellipse_ratio, progress
        As :func:`run_closed_loop`.
    max_error : float
        Largest acceptable x-y tracking error [m] (:data:`TRACK_MAX_ERROR`).
    max_angle_error : float
        Largest acceptable theta tracking error [rad] (:data:`TRACK_MAX_ANGLE_ERROR`).
    announce : callable, optional
        As for :func:`move`.
    refit : bool
        As for :func:`run_closed_loop`.

    Returns
    -------
    LoopRun
        The result of :func:`run_closed_loop` (``error`` against the reference, also as
        ``tracking_error`` in its records); its outcome: the RMS and peak errors, whether
        the peaks stayed within the limits (``"within_max_error"``) and, in words, why
        (``"verdict"``).

    Raises
    ------
    ParameterError
        One line naming the argument: a radius, period or count that is not a positive
        finite number, a run shorter than one drive cycle or longer than
        :data:`MAX_LOOP_CYCLES`.
    """
    radius = check_number("radius", radius, "positive")
    period = check_number("period", period, "positive")
    n_periods = check_number("n_periods", n_periods, "positive")
    max_error = check_number("max_error", max_error, "positive")
    max_angle_error = check_number("max_angle_error", max_angle_error, "positive")
    sensor, _ = _checked_sensor_window(sensor, None)
    plant_p, model_p, settings = loop_problems(
        plant, model, frequency=frequency, max_amplitude=max_amplitude, ellipse_ratio=ellipse_ratio
    )
    T = settings.period
    n_cycles = _tracking_cycles(plant_p, settings, period, n_periods, announce)
    if announce is not None:  # the reduced model is identified once and cached
        _announce_weak_model(announce, make_controller(model_p, settings, sensor=sensor).model)
    k = np.arange(n_cycles + 1)
    ph = 2 * math.pi * k * T / period
    table = np.column_stack([radius * (1 - np.cos(ph)), radius * np.sin(ph), np.zeros_like(ph)])
    run = run_closed_loop(
        plant_p,
        table,
        n_cycles,
        model=model_p,
        sensor=sensor,
        tracking=True,
        progress=progress,
        refit=refit,
    )
    records = run.records.assign(tracking_error=run.records["error"])
    run = replace(run, records=records, outcome={})
    outcome = _tracking_summary(run, radius, period, n_periods, T, max_error, max_angle_error)
    return run.with_outcome(**outcome)


def _tracking_cycles(
    plant: Problem,
    settings: LoopSettings,
    period: float,
    n_periods: float,
    announce: Callable[[str], None] | None,
) -> int:
    """The drive cycles of ``n_periods`` turns of ``period`` [s] (1 to
    :data:`MAX_LOOP_CYCLES`, else a :class:`ParameterError`), announced if long."""
    T = settings.period
    cycles = n_periods * period / T
    if cycles > MAX_LOOP_CYCLES:
        seconds = expected_seconds(plant, settings, cycles, held=False)
        raise ParameterError(
            f"n_periods: {n_periods:g} periods of {period:g} s are {cycles:.3g} drive cycles "
            f"(~{_duration(seconds)} of computing), beyond the limit of {MAX_LOOP_CYCLES} "
            "cycles of a closed-loop run"
        )
    n_cycles = int(round(cycles))
    if n_cycles < 1:
        raise ParameterError(
            f"period: {n_periods:g} period(s) of {period:g} s last {cycles:.3g} drive cycles at "
            f"{settings.frequency:g} Hz; tracking needs at least one cycle"
        )
    if announce is not None:
        seconds = expected_seconds(plant, settings, n_cycles, held=False)
        if seconds > ANNOUNCE_SECONDS:
            announce(f"{n_cycles} cycles, ~{_duration(seconds)}")
    return n_cycles


def _tracking_summary(
    run: LoopRun,
    radius: float,
    period: float,
    n_periods: float,
    T: float,
    max_error: float,
    max_angle_error: float,
) -> dict:
    """The RMS and peak errors of a tracking run [m, rad], whether the peaks stayed within
    ``max_error`` [m] and ``max_angle_error`` [rad], and why in words (``T``: the drive
    period [s])."""
    err = run.records.error.values
    radial = np.hypot(err[:, 0], err[:, 1])
    peak = float(radial.max())
    peak_theta = float(np.abs(err[:, 2]).max())
    within = peak <= max_error and peak_theta <= max_angle_error
    if within:
        verdict = (
            f"tracked: peak error {peak:.3g} m within --max-error {max_error:.3g} m, theta "
            f"{peak_theta:.3g} rad within {max_angle_error:.3g} rad"
        )
    else:
        verdict = _tracking_failure(
            run, radius, period, T, peak, peak_theta, max_error, max_angle_error
        )
    return {
        "radius_m": radius,
        "period_s": period,
        "periods": n_periods,
        "cycles": int(len(err) - 1),
        "rms_error_m": float(np.sqrt(np.mean(radial**2))),
        "peak_error_m": peak,
        "rms_error_after_first_5_cycles_m": float(np.sqrt(np.mean(radial[5:] ** 2)))
        if len(radial) > 5
        else float("nan"),
        "rms_theta_error_rad": float(np.sqrt(np.mean(err[:, 2] ** 2))),
        "peak_theta_error_rad": peak_theta,
        "max_error_m": max_error,
        "max_angle_error_rad": max_angle_error,
        "within_max_error": bool(within),
        "verdict": verdict,
        "reference_speed_m_s": 2 * math.pi * radius / period,
        "model_refit": run.refit_summary(),
        **run.fit_record(),
        "wall_time_s": float(run.wall_time_s),
    }


def _tracking_failure(
    run: LoopRun,
    radius: float,
    period: float,
    T: float,
    peak: float,
    peak_theta: float,
    max_error: float,
    max_angle_error: float,
) -> str:
    """Why a tracking run failed: the peak errors [m, rad] beyond their limits, and the
    reference's step a cycle against the drive's largest step [m]."""
    worst = []
    if peak > max_error:
        worst.append(f"peak error {peak:.3g} m exceeds --max-error {max_error:.3g} m")
    if peak_theta > max_angle_error:
        worst.append(
            f"theta error {peak_theta:.3g} rad exceeds --max-angle-error {max_angle_error:.3g} rad"
        )
    speed = 2 * math.pi * radius / period
    verdict = "tracking failed: " + "; ".join(worst)
    reach = run.step_max_m
    if reach:
        verdict += (
            f" (the reference moves {speed * T:.3g} m a cycle; the drive's largest step "
            f"is {float(reach):.3g} m)"
        )
    return verdict
