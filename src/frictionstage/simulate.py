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
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from frictionstage.drive import DriveSignal
from frictionstage.engine.integrate import LI_NEXT_SAMPLE
from frictionstage.engine.layout import STATS, EventKind, StateLayout, Status
from frictionstage.modeloptions import ModelOptions
from frictionstage.params import ParameterError, StageParameters
from frictionstage.problem import DEFAULT_RTOL, Problem, SolverOptions
from frictionstage.progress import ProgressMeter
from frictionstage.stepping import Sampler, SimulationError, Stepper, estimate_cost

if TYPE_CHECKING:
    import xarray as xr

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


def _tip_lateral(y_start, final_y, params, model, lay) -> dict:
    """Lateral tip positions at the end and their change over the run, per actuator [m]."""
    end = tip_lateral_positions(final_y, params, model)
    return {"lateral_position_m": end, "lateral_change_m": end - tip_lateral_positions(
        y_start, params, model)}  # fmt: skip


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """What one run computed, as plain arrays and typed values.

    Attributes
    ----------
    problem : Problem
        The problem that was run.
    layout : StateLayout
        Its state layout.
    time : ndarray (n,)
        Sample times [s].
    states : ndarray (n, n_states)
        The full states at the samples (with the energy quadratures).
    modes : ndarray (n, N)
        Contact state per sample and actuator (:class:`~frictionstage.engine.layout.Mode`).
    events : tuple of three ndarrays
        Event times [s], actuators (0-based) and kinds (empty unless kept).
    statistics : SolverStatistics
    energy : EnergyBalance
    contact_periods : ndarray (N,)
        Contact periods per actuator.
    peak_contact_force : ndarray (N,)
        Largest normal contact force per actuator over the samples [N].
    final_state, final_mode : ndarray
        The full state and the contact state at the end.
    duration : float
        Simulated time [s].
    initial_state : ndarray
        The full state at the start.
    """

    problem: Problem
    layout: StateLayout
    time: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    events: tuple[np.ndarray, np.ndarray, np.ndarray]
    statistics: SolverStatistics
    energy: EnergyBalance
    contact_periods: np.ndarray
    peak_contact_force: np.ndarray
    final_state: np.ndarray
    final_mode: np.ndarray
    duration: float
    initial_state: np.ndarray

    @property
    def direction_deg(self) -> float:
        """Direction of the stage's displacement [deg] (NaN if it did not move)."""
        lay = self.layout
        x_end, y_end = float(self.final_state[lay.x]), float(self.final_state[lay.y])
        moved = math.hypot(x_end, y_end) > 0.0 and int(np.sum(self.contact_periods)) > 0
        return math.degrees(math.atan2(y_end, x_end)) if moved else math.nan

    def final_pose(self) -> dict[str, float]:
        """The final pose [m, m, rad] and velocities [m/s, m/s, rad/s]."""
        lay, y = self.layout, self.final_state
        return {
            "x_m": float(y[lay.x]),
            "y_m": float(y[lay.y]),
            "theta_rad": float(y[lay.theta]),
            "vx_m_s": float(y[lay.vx]),
            "vy_m_s": float(y[lay.vy]),
            "omega_rad_s": float(y[lay.omega]),
        }

    def tips(self) -> dict[str, np.ndarray]:
        """Lateral tip positions at the end and their change over the run [m], (N, 2)."""
        pb = self.problem
        return _tip_lateral(self.initial_state, self.final_state, pb.parameters, pb.model,
                            self.layout)  # fmt: skip

    def summary(self) -> dict:
        """The run's key numbers as a JSON-ready dict (what ``summary.json`` holds)."""
        tips = self.tips()
        return _summary_dict(
            final=self.final_pose(),
            tips={k: np.asarray(v).tolist() for k, v in tips.items()},
            direction=self.direction_deg,
            periods=[int(v) for v in self.contact_periods],
            peak_force=[float(v) for v in self.peak_contact_force],
            energy=self.energy,
            statistics=self.statistics,
            status=Status.DONE.message,
            duration=self.duration,
            problem=self.problem,
        )

    def to_dataset(self) -> xr.Dataset:
        """The labelled Dataset that :func:`simulate` returns."""
        import xarray as xr

        pb, lay = self.problem, self.layout
        params, model = pb.parameters, pb.model
        n = lay.n_actuators
        t, y, mode = self.time, self.states, self.modes
        phys = lay.physical_indices()
        names = lay.names(model.friction_class.state_names)
        units = lay.units(model.friction_class.state_units)
        # (a run through a schedule gets each segment's voltages from label_segments)
        data_vars: dict[str, Any] = sample_variables(t, y, mode, params, model, pb.drive)
        mixed = {"units": "see state_unit", "long_name": "raw model states"}
        data_vars["states"] = (("time", "state"), y[:, phys], mixed)
        modes = {"units": "1", "flag_values": [0, 1, 2],
                 "flag_meanings": "free in_contact_slipping in_contact_sticking"}  # fmt: skip
        data_vars["contact"] = (
            ("time", "actuator"),
            mode.astype(np.int8),
            {"long_name": "0 free, 1 in contact (slipping), 2 in contact and sticking", **modes},
        )
        data_vars.update(self._event_variables())
        data_vars.update(self._end_variables(phys, modes))
        data_vars.update(self._solver_variables())
        data_vars.update(self._tip_variables())
        ds = xr.Dataset(
            data_vars,
            coords={
                "time": ("time", t, {"units": "s"}),
                "state": [names[i] for i in phys],
                "state_unit": ("state", [units[i] for i in phys]),
                "actuator": np.arange(1, n + 1),
                "element": ("element", [1, 2, 3], {"long_name": "element of a tripod"}),
                "energy_term": list(ENERGY_TERMS),
                "statistic": list(STATS),
                "xy": ["x", "y"],
            },
        )
        drive, stats = pb.drive, self.statistics
        ds.attrs.update(
            {
                "title": "frictionstage simulation",
                "status": Status.DONE.message,
                "duration_s": self.duration,
                "drive": repr(drive),
                "drive_kind": drive.kind,  # type: ignore[union-attr]
                "drive_period_s": drive.period,  # type: ignore[union-attr]
                "rtol": stats.rtol,
                "method": stats.method,
                "model_friction": model.friction_name,
                "model_kinematics": model.kinematics,
                "model_tripod": model.tripod,
                "model_normal_contact": model.normal_contact,
                "n_actuators": n,
                "problem": pb.to_toml_string(),
            }
        )
        return ds

    def _event_variables(self) -> dict[str, tuple]:
        """The contact events' variables: their times [s], actuators (1-based) and kinds."""
        ev_t, ev_j, ev_k = self.events
        return {
            "event_time": ("event", np.asarray(ev_t, dtype=float), {"units": "s"}),
            "event_actuator": (
                "event",
                np.asarray(ev_j, dtype=np.int64) + 1,
                {"long_name": f"actuator 1-{self.layout.n_actuators}", "units": "1"},
            ),
            "event_kind": (
                "event",
                np.asarray(ev_k, dtype=np.int8),
                {
                    "long_name": ", ".join(f"{int(k)} {k.description}" for k in EventKind),
                    "units": "1",
                    "flag_values": [int(k) for k in EventKind],
                    "flag_meanings": " ".join(k.description.replace(" ", "_") for k in EventKind),
                },
            ),
        }

    def _end_variables(self, phys: Any, modes: dict) -> dict[str, tuple]:
        """What the run ends with: the states (``phys``: the physical ones) and contact
        states (``modes``: their flag attributes), the contact periods and peak forces per
        actuator [N] and the direction of the displacement [deg]."""
        return {
            "final_state": (
                "state",
                self.final_state[phys],
                {"long_name": "state at the end", "units": "see state_unit"},
            ),
            "final_contact": (
                "actuator",
                self.final_mode.astype(np.int8),
                {"long_name": "contact state at the end", **modes},
            ),
            "contact_periods": (
                "actuator",
                self.contact_periods,
                {"long_name": "contact periods per actuator", "units": "1"},
            ),
            "peak_contact_force_N": ("actuator", self.peak_contact_force, {"units": "N"}),
            "direction_deg": (
                (),
                self.direction_deg,
                {"units": "deg", "long_name": "direction of the stage's displacement (NaN: none)"},
            ),
        }

    def _solver_variables(self) -> dict[str, tuple]:
        """The energy balance's terms [J] and the solver's counts and times [s]."""
        e = self.energy.as_dict()
        stats = self.statistics
        s = stats.as_dict()
        return {
            "energy": ("energy_term", [e[k] for k in ENERGY_TERMS], {"units": "J"}),
            "solver_statistics": (
                "statistic",
                [int(s[k]) for k in STATS],
                {"long_name": "solver counts", "units": "1"},
            ),
            "solver_wall_time_s": ((), stats.wall_time_s, {"units": "s"}),
            "solver_setup_cpu_s": (
                (),
                stats.setup_cpu_s,
                {"units": "s", "long_name": "CPU time loading or compiling the core"},
            ),
        }

    def _tip_variables(self) -> dict[str, tuple]:
        """The lateral tip positions at the end and their change over the run [m]."""
        tips = self.tips()
        return {
            "tip_lateral_position_m": (
                ("actuator", "xy"),
                tips["lateral_position_m"],
                {"units": "m", "long_name": "lateral tip position at the end"},
            ),
            "tip_lateral_change_m": (
                ("actuator", "xy"),
                tips["lateral_change_m"],
                {"units": "m", "long_name": "lateral tip displacement over the run"},
            ),
        }


def _summary_dict(
    *,
    final: dict[str, float],
    tips: dict[str, list],
    direction: float,
    periods: list[int],
    peak_force: list[float],
    energy: EnergyBalance,
    statistics: SolverStatistics,
    status: str,
    duration: float,
    problem: Problem,
) -> dict:
    """``summary.json``'s dict, from a result's values (one builder for both kinds of
    result, so that they cannot disagree)."""
    model = problem.model
    out: dict[str, Any] = {
        "final": final,
        "tips": tips,
        "direction_deg": None if math.isnan(direction) else direction,
        "contact_periods": periods,
        "peak_contact_force_N": peak_force,
        "energy": energy.as_dict(),
        "solver": statistics.as_dict(),
        "status": status,
        "duration_s": float(duration),
        "drive": repr(problem.drive),
        "model": model.describe(problem.parameters),
        "n_actuators": problem.n_actuators,
    }
    notes = []
    if sum(periods) == 0:
        notes.append(
            "no tip reached the stage (no contact): the stage did not move; the drive "
            "amplitude is below the threshold or the gap is too large"
        )
    out["notes"] = notes
    extra = _registered_outputs(problem, duration, final, direction, periods, energy)
    if extra:
        out["outputs"] = extra
    out["parameters"] = problem.parameters.to_dict()
    lay = model.layout(problem.parameters)
    out["state_count"] = lay.n_physical + lay.n_extra
    return out


def _registered_outputs(
    problem: Problem,
    duration: float,
    final: dict[str, float],
    direction: float,
    periods: list[int],
    energy: EnergyBalance,
) -> dict[str, dict[str, Any]]:
    """The outputs registered for every run (plugins', by
    :func:`frictionstage.study.register_output`) with their units."""
    results = sys.modules.get("frictionstage.study.results")
    if results is None:  # nothing can have registered one
        return {}
    outputs = results.registered_outputs()
    if not outputs:
        return {}
    values = {
        **final,
        "direction_deg": direction,
        "contact_periods": list(periods),
        "balance_residual_J": energy.balance_residual_J,
        "unexplained_residual_J": energy.unexplained_residual_J,
    }
    case = results.CaseResult(problem, float(duration), values)
    out: dict[str, dict[str, Any]] = {}
    for name, d in outputs.items():
        value = d.function(case)
        value = float(value) if value is not None else math.nan
        out[name] = {
            "value": value if math.isfinite(value) else None,
            "units": d.units,
            "long_name": d.long_name,
        }
    return out


def summary(ds: xr.Dataset) -> dict:
    """The run's key numbers as a JSON-ready dict (what ``summary.json`` holds)."""
    pb = problem_of(ds)
    out = _summary_dict(
        final=final_pose(ds),
        tips={
            "lateral_position_m": ds["tip_lateral_position_m"].values.tolist(),
            "lateral_change_m": ds["tip_lateral_change_m"].values.tolist(),
        },
        direction=float(ds["direction_deg"]),
        periods=[int(v) for v in ds["contact_periods"].values],
        peak_force=[float(v) for v in ds["peak_contact_force_N"].values],
        energy=energy_balance_of(ds),
        statistics=solver_statistics_of(ds),
        status=ds.attrs["status"],
        duration=float(ds.attrs["duration_s"]),
        problem=pb,
    )
    # a Dataset written by an older version keeps the words it was written with
    out["drive"] = ds.attrs["drive"]
    return out
