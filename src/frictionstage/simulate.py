"""One entry point for a run: :func:`simulate` returns a labelled :class:`xarray.Dataset`.

:func:`simulate_result` runs the same and returns a :class:`SimulationResult` (plain arrays,
the problem as an object, the energy balance and the statistics as typed values) with
``.to_dataset()`` and ``.summary()``: a caller that needs only the summary or streams the
trajectory (the command line) builds no Dataset and does not import xarray.

The run is a :class:`~frictionstage.stepping.Stepper` advanced once to the end, with samples
taken from the dense output.  The result carries everything as data: per-sample variables
on ``time``, the events on ``event``, and as data variables the final state, the contact
periods, the energy balance (on ``energy_term``) and the solver statistics (on
``statistic``); :func:`energy_balance_of`, :func:`solver_statistics_of` and
:func:`summary` read them back as typed values.  :func:`to_netcdf`, :func:`to_mat` and the
trajectory columns (:func:`trajectory_columns`) export it.

Examples
--------
>>> from frictionstage import Problem, simulate
>>> ds = simulate(Problem.from_preset("thesis").with_values({"drive.directions_deg": [60] * 3}),
...               3e-3)
>>> float(ds.x_m[-1]) > 0
True
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from frictionstage.drive import DriveSignal
from frictionstage.engine.integrate import LI_NEXT_SAMPLE
from frictionstage.modeloptions import ModelOptions
from frictionstage.params import ParameterError, StageParameters
from frictionstage.problem import DEFAULT_RTOL, Problem, SolverOptions
from frictionstage.progress import ProgressMeter
from frictionstage.stepping import Sampler, SimulationError, Stepper, estimate_cost

if TYPE_CHECKING:
    import xarray as xr

from frictionstage.runresult import SimulationResult, summary  # the result, re-exported
from frictionstage.trajectory import (  # the trajectory and what is read off it, re-exported
    ENERGY_TERMS,
    TRAJECTORY_COLUMNS,
    Chunk,
    EnergyBalance,
    SolverStatistics,
    contact_slip,
    contact_slips,
    element_voltages,
    energy_balance,
    energy_balance_of,
    final_pose,
    friction_forces,
    problem_of,
    sample_variables,
    solver_statistics_of,
    tangential_forces,
    tip_lateral_positions,
    to_mat,
    to_netcdf,
    trajectory_columns,
    trajectory_units,
)

__all__ = [
    "SolverOptions",
    "SimulationError",
    "simulate",
    "simulate_result",
    "SimulationResult",
    "summary",
    "DEFAULT_RTOL",
    "Chunk",
    "EnergyBalance",
    "SolverStatistics",
    "energy_balance",
    "energy_balance_of",
    "solver_statistics_of",
    "trajectory_columns",
    "trajectory_units",
    "to_netcdf",
    "to_mat",
    "as_problem",
    "problem_of",
    "contact_slip",
    "tangential_forces",
    "TRAJECTORY_COLUMNS",
    "ENERGY_TERMS",
    "contact_slips",
    "element_voltages",
    "final_pose",
    "friction_forces",
    "sample_variables",
    "tip_lateral_positions",
]


#: What reading ``SimulationOptions`` (the name used before the problem description) says.
_SIMULATION_OPTIONS_DEPRECATED = (
    "frictionstage.SimulationOptions is deprecated: use frictionstage.SolverOptions"
)


def __getattr__(name: str) -> Any:
    # SimulationOptions: the name used before the problem description (SolverOptions)
    if name == "SimulationOptions":
        warnings.warn(_SIMULATION_OPTIONS_DEPRECATED, DeprecationWarning, stacklevel=2)
        return SolverOptions
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def as_problem(
    params_or_problem: Any,
    drive: Any = None,
    *,
    options: SolverOptions | None = None,
    model: ModelOptions | None = None,
) -> Problem:
    """A :class:`Problem` from a problem, with ``drive``, ``options`` (its solver) and
    ``model`` replacing the problem's when given.

    The older ``(params, drive, options, model)`` arguments, a :class:`StageParameters`
    first, are deprecated: they warn (use ``Problem(parameters=params, drive=drive,
    model=model, solver=options)``)."""
    return _as_problem(
        params_or_problem,
        drive,
        options,
        model,
        legacy="frictionstage.simulate.as_problem(params, drive, ...) is deprecated: use "
        "Problem(parameters=params, drive=drive, model=..., solver=...)",
        stacklevel=3,
    )


def _as_problem(
    params_or_problem: Any,
    drive: Any,
    options: SolverOptions | None,
    model: ModelOptions | None,
    *,
    legacy: str | None,
    stacklevel: int,
) -> Problem:
    """:func:`as_problem`, saying ``legacy`` (unless None) in a DeprecationWarning when the
    first argument is a StageParameters; ``stacklevel`` counts from this function, so that
    the warning names the line of the caller's code."""
    if isinstance(params_or_problem, Problem):
        if drive is not None or options is not None or model is not None:
            changes: dict[str, Any] = {}
            if drive is not None:
                changes["drive"] = drive
            if options is not None:
                changes["solver"] = options
            if model is not None:
                changes["model"] = model
            return params_or_problem.replace(**changes)
        return params_or_problem
    if not isinstance(params_or_problem, StageParameters):
        raise ParameterError(
            f"params: expected a Problem or StageParameters, got {type(params_or_problem).__name__}"
        )
    if legacy is not None:
        warnings.warn(legacy, DeprecationWarning, stacklevel=stacklevel)
    if not isinstance(drive, DriveSignal):
        raise ParameterError(f"drive: expected a DriveSignal, got {type(drive).__name__}")
    if options is not None and not isinstance(options, SolverOptions):
        raise ParameterError(f"options: expected SolverOptions, got {type(options).__name__}")
    if model is not None and not isinstance(model, ModelOptions):
        raise ParameterError(f"model: expected ModelOptions, got {type(model).__name__}")
    return Problem(
        parameters=params_or_problem,
        drive=drive,
        model=model or ModelOptions(),
        solver=options or SolverOptions(),
    )


#: What the older call ``simulate(params, drive, duration, ...)`` says (``{name}``: simulate
#: or simulate_result).
_SIMULATE_PARAMS_DEPRECATED = (
    "frictionstage.{name}(params, drive, duration, ...) is deprecated: pass a Problem, "
    "{name}(Problem(parameters=params, drive=drive, model=model, solver=options), duration)"
)
#: What ``simulate(problem, drive, duration)`` (a problem and a drive to replace its own) says.
_SIMULATE_DRIVE_DEPRECATED = (
    "frictionstage.{name}(problem, drive, duration) is deprecated: use "
    "{name}(problem.replace(drive=drive), duration)"
)


def _duration(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(f"duration: must be a number of seconds, got {value!r}")
    d = float(value)
    if not math.isfinite(d) or d <= 0.0:
        raise ParameterError(f"duration: must be positive and finite, got {d}")
    return d


def simulate(
    problem: Problem | StageParameters,
    drive: Any = None,
    duration: Any = None,
    *,
    options: SolverOptions | None = None,
    model: ModelOptions | None = None,
    initial_state: np.ndarray | None = None,
    initial_mode: np.ndarray | None = None,
    t0: float = 0.0,
    on_chunk: Callable[[Chunk], None] | None = None,
    keep_samples: bool = True,
    progress: Any = False,
) -> xr.Dataset:
    """Simulate the stage for ``duration`` seconds.

    Call it as ``simulate(problem, duration)``.  The older
    ``simulate(params, drive, duration, options=..., model=...)`` still runs the same
    problem but is deprecated (it warns), as is ``simulate(problem, drive, duration)``
    (use ``problem.replace(drive=drive)``).

    Parameters
    ----------
    problem : Problem
        The problem (stage, drive, model, solver).  A StageParameters, with the drive as
        the second argument, is the deprecated older form.
    drive : float
        The duration [s], as the second positional argument: ``simulate(problem, 3e-3)``
        (the drive in the deprecated forms).
    duration : float, optional
        Simulated time [s], positive, when it is not the second argument (the deprecated
        forms' third).
    options : SolverOptions, optional
        Tolerances and sampling (replacing the problem's).
    model : ModelOptions, optional
        Friction law, kinematics, tripod, normal contact (replacing the problem's).
    initial_state : ndarray, optional
        The model's states at ``t0`` (default: all zero, as ``s77.m``; with ``preload`` the
        stage resting on the tips), as ``ds.final_state`` holds them.
    initial_mode : ndarray of N ints, optional
        Contact state at ``t0`` (0 free, 1 slipping, 2 sticking; default: decided from
        the initial tip heights).
    t0 : float
        Start time [s] (the drive phase is taken at absolute time).
    on_chunk : callable, optional
        Called with each :class:`Chunk` of samples as the run goes (streaming output).
    keep_samples : bool
        Keep all samples and contact events in the returned dataset (set False for long
        streamed runs: the result then holds only the final sample and the event counts,
        so memory stays bounded however long the run).
    progress : None, bool, str, callable or ProgressMeter
        Progress over the simulated time (:mod:`frictionstage.progress`: ``"bar"``,
        ``"log"``, ``report(done_s, total_s)``, ...; None: a bar when standard error is a
        terminal).

    Returns
    -------
    xarray.Dataset
        Per-sample variables on ``time`` (see :func:`trajectory_units`), the raw
        ``states`` (time, state), ``contact`` (time, actuator), the events on ``event``,
        ``final_state``, ``final_contact``, ``contact_periods``, ``peak_contact_force_N``,
        ``direction_deg``, ``energy`` (energy_term) and ``solver_statistics``
        (statistic); ``attrs`` hold the status, the duration and the problem as TOML.
    """
    return _simulate_result(
        "simulate",
        problem,
        drive,
        duration,
        options=options,
        model=model,
        initial_state=initial_state,
        initial_mode=initial_mode,
        t0=t0,
        on_chunk=on_chunk,
        keep_samples=keep_samples,
        progress=progress,
    ).to_dataset()


def simulate_result(
    problem: Problem | StageParameters,
    drive: Any = None,
    duration: Any = None,
    *,
    options: SolverOptions | None = None,
    model: ModelOptions | None = None,
    initial_state: np.ndarray | None = None,
    initial_mode: np.ndarray | None = None,
    t0: float = 0.0,
    on_chunk: Callable[[Chunk], None] | None = None,
    keep_samples: bool = True,
    progress: Any = False,
    schedule: Any = None,
) -> SimulationResult:
    """:func:`simulate`, returning a :class:`SimulationResult` instead of a Dataset (the
    same arguments; ``result.to_dataset()`` is what :func:`simulate` returns).

    ``schedule`` (a :class:`~frictionstage.schedule.DriveSchedule`) runs the problem
    through its segments, each with its own drive; the duration is then the schedule's
    (see :func:`frictionstage.schedule.simulate_schedule`, which labels the segments)."""
    return _simulate_result(
        "simulate_result",
        problem,
        drive,
        duration,
        options=options,
        model=model,
        initial_state=initial_state,
        initial_mode=initial_mode,
        t0=t0,
        on_chunk=on_chunk,
        keep_samples=keep_samples,
        progress=progress,
        schedule=schedule,
    )


def _simulate_result(
    name: str,
    problem: Problem | StageParameters,
    drive: Any,
    duration: Any,
    *,
    options: SolverOptions | None,
    model: ModelOptions | None,
    initial_state: np.ndarray | None,
    initial_mode: np.ndarray | None,
    t0: float,
    on_chunk: Callable[[Chunk], None] | None,
    keep_samples: bool,
    progress: Any,
    schedule: Any = None,
) -> SimulationResult:
    """The run of :func:`simulate` and :func:`simulate_result` (``name``, the one called: a
    deprecated form's warning names it and the line that called it)."""
    if isinstance(problem, Problem) and duration is None and not isinstance(drive, DriveSignal):
        duration, drive = drive, None
    if isinstance(problem, Problem) and isinstance(drive, DriveSignal):
        # the frames: this function, simulate or simulate_result, the caller
        message = _SIMULATE_DRIVE_DEPRECATED.format(name=name)
        warnings.warn(message, DeprecationWarning, stacklevel=3)
    # the frames: _as_problem, this function, simulate or simulate_result, the caller
    legacy = _SIMULATE_PARAMS_DEPRECATED.format(name=name)
    pb = _as_problem(problem, drive, options, model, legacy=legacy, stacklevel=4)
    plan = None
    if schedule is not None:
        from frictionstage.schedule import DriveSchedule

        if not isinstance(schedule, DriveSchedule):
            raise ParameterError(
                f"schedule: expected a DriveSchedule, got {type(schedule).__name__}"
            )
        if duration is not None:
            raise ParameterError("duration: a schedule sets it; give one or the other")
        plan = schedule.plan(pb)
        duration = sum(d for d, _ in plan)
        pb = pb.replace(drive=plan[0][1])
    duration = _duration(duration)
    # refused before the core is built (which may compile for half a minute)
    _check_samples(duration, pb.solver.sample_interval, pb.model.layout(pb.parameters),
                   keep_samples)  # fmt: skip
    cost = estimate_cost(pb, duration)
    if cost.refuse:
        raise ParameterError(f"duration: {duration:.6g} s: {cost.message}")
    stepper = Stepper(pb, initial_state=initial_state, initial_mode=initial_mode, t0=t0,
                      record_events=keep_samples)  # fmt: skip
    return run(stepper, duration, on_chunk=on_chunk, keep_samples=keep_samples,
               progress=progress, plan=plan)  # fmt: skip


#: Above this many output samples a run is refused (the command line's limit too).
MAX_SAMPLES = 5e8
#: Above this many bytes of kept samples (``keep_samples=True``) a run is refused.
MAX_KEPT_BYTES = 8e9


def _check_samples(duration: float, dt: float, layout, keep_samples: bool) -> None:
    """Refuse, before anything runs, a sample count that could not be handled: beyond
    :data:`MAX_SAMPLES`, or samples kept in memory beyond :data:`MAX_KEPT_BYTES`.

    Raises
    ------
    ParameterError
        Naming ``solver.sample_interval`` and giving the count and the memory.
    """
    n = duration / dt
    per_sample = 8.0 * (1 + layout.n_total + layout.n_actuators)
    if n > MAX_SAMPLES:
        raise ParameterError(
            f"solver.sample_interval: {dt:.3g} s gives {n:.3g} samples over {duration:.6g} s "
            f"(more than {MAX_SAMPLES:.0e}); choose a larger interval"
        )
    if keep_samples and n * per_sample > MAX_KEPT_BYTES:
        raise ParameterError(
            f"solver.sample_interval: {dt:.3g} s gives {n:.3g} samples over {duration:.6g} s, "
            f"about {n * per_sample / 1e9:.3g} GB kept in memory; choose a larger interval, "
            "or keep_samples=False with on_chunk"
        )


def run(
    stepper: Stepper,
    duration: float,
    *,
    on_chunk: Callable[[Chunk], None] | None = None,
    keep_samples: bool = True,
    progress: Any = False,
    plan: list[tuple[float, Any]] | None = None,
) -> SimulationResult:
    """Advance a fresh stepper by ``duration`` with samples and gather the result
    (``plan``: segments of a schedule, each ``(duration [s], drive)``, the first drive the
    stepper's own)."""
    pb = stepper.problem
    params, model, solver = pb.parameters, pb.model, pb.solver
    lay = stepper.layout
    t0 = stepper.time
    y_start, mode_start = stepper.start
    dt = solver.sample_interval
    _check_samples(duration, dt, lay, keep_samples)
    n_samples_total = int(math.floor(duration / dt * (1 + 1e-12))) + 1
    cap = int(min(solver.chunk_samples, n_samples_total + 1))
    kept: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    peak_force = np.zeros(lay.n_actuators)
    last = [(np.array([t0]), y_start[None, :].copy(), mode_start[None, :].copy())]

    def handle(t: np.ndarray, y: np.ndarray, mode: np.ndarray) -> None:
        nonlocal peak_force
        chunk = Chunk(t, y, mode, params, model)
        cols = chunk.columns()  # computed once, shared with on_chunk
        forces = np.column_stack([cols[f"contact_force_{j + 1}_N"] for j in range(lay.n_actuators)])
        peak_force = np.maximum(peak_force, forces.max(axis=0))
        last[0] = (t[-1:], y[-1:], mode[-1:])
        if on_chunk is not None:
            on_chunk(chunk)
        if keep_samples:
            kept.append((t, y, mode))

    # Sample 0 is the initial state itself; the loop takes samples 1, 2, ...
    handle(np.array([t0]), y_start[None, :].copy(), mode_start[None, :].copy())
    sampler = Sampler(t0, dt, cap, handle)
    stepper._ws.ls_i[LI_NEXT_SAMPLE] = 1
    from frictionstage.progress import NoProgress, progress_meter

    meter = progress_meter(progress, total=duration, unit="s", desc="simulate")
    report = None if type(meter) is NoProgress else meter
    wall0 = time.perf_counter()
    try:
        advance_plan(stepper, plan, t0, duration, sampler=sampler, report=report)
    finally:
        meter.close()
    wall = time.perf_counter() - wall0
    if keep_samples:
        t_all = np.concatenate([k[0] for k in kept])
        y_all = np.concatenate([k[1] for k in kept])
        m_all = np.concatenate([k[2] for k in kept])
    else:
        t_all, y_all, m_all = last[0]
    final_y = stepper.full_state
    final_mode = stepper.contact
    energy = energy_balance(y_start, mode_start, final_y, final_mode, params, model)
    stats = SolverStatistics(**stepper.statistics, rtol=solver.rtol, wall_time_s=wall,
                             setup_cpu_s=stepper.setup_cpu_s)  # fmt: skip
    periods = stepper.contact_starts + (mode_start != 0)
    events = stepper.event_arrays()  # (empty unless keep_samples)
    return SimulationResult(
        problem=pb,
        layout=lay,
        time=t_all,
        states=y_all,
        modes=m_all,
        events=events,
        statistics=stats,
        energy=energy,
        contact_periods=np.asarray(periods, dtype=np.int64),
        peak_contact_force=peak_force,
        final_state=final_y,
        final_mode=final_mode,
        duration=duration,
        initial_state=y_start,
    )


def advance_plan(
    stepper: Stepper,
    plan: list[tuple[float, Any]] | None,
    t0: float,
    duration: float,
    *,
    sampler: Sampler | None = None,
    report: Any = None,
) -> None:
    """Advance ``stepper`` from ``t0`` to ``t0 + duration`` [s] through the drives of a
    schedule's ``plan`` (``(duration [s], drive)`` each, the first the stepper's own; None:
    its drive throughout), the drive changed at each boundary; ``report``: a progress
    meter of the whole span."""
    segments = [(duration, None)] if plan is None else plan
    t_start = t0
    for k, (span, seg_drive) in enumerate(segments):
        t_stop = t0 + duration if k == len(segments) - 1 else t_start + span
        if k > 0 and seg_drive is not None:
            stepper.set_drive(seg_drive)  # at the boundary; the samples keep their grid
        seg_report = None if report is None else _Offset(report, t_start - t0)
        stepper.advance_to(t_stop, sampler=sampler, progress=seg_report)
        t_start = t_stop


class _Offset(ProgressMeter):
    """A progress meter seen by one segment of a run: its work counts from ``offset``."""

    def __init__(self, meter: Any, offset: float) -> None:
        self.meter = meter
        self.offset = offset

    def update(self, done: float) -> None:
        self.meter.update(self.offset + done)

    def note(self, message: str) -> None:
        self.meter.note(message)

    def close(self) -> None:
        pass
