"""What a study keeps of each case: the outputs, the status codes and the derived-output hook.

Each case is one run of :class:`~frictionstage.stepping.Stepper` from rest to the case's
duration, the same integration as :func:`frictionstage.simulate` of the case's problem with
``solver.sample_interval = duration`` (bit for bit: tests/study/test_results.py), without
building a trajectory dataset.  A case keeps the outputs of :data:`OUTPUTS` (final pose and
velocities, direction, contact periods per actuator, energy balance, solver statistics, wall
time), a :class:`CaseStatus` and an error message.

Derived outputs
---------------
A derived output is a number computed from a finished case, in the worker, and stored beside
the others.  Register one by name::

    from frictionstage.study import register_derived

    @register_derived("x_speed_m_s", units="m/s", long_name="mean x speed over the run")
    def x_speed(case):          # case: CaseResult (problem, duration, outputs)
        return case.outputs["x_m"] / case.duration

and name it in the study file: ``[study] derived = ["x_speed_m_s"]``.  A function in any
importable module is named ``"package.module:function"`` (its name is the output's name; give
it ``units`` and ``long_name`` attributes, or decorate it with :func:`derived_output`).  The
workers import the module, so on a cluster it must be installed there too.

The physics an engineer reads first is built in (:data:`OUTPUTS`): the resultant
displacement, the step and rotation per drive cycle, the mean speed, the peak contact force
of each actuator and the peak element voltage.
"""

from __future__ import annotations

import importlib
import math
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from frictionstage.params import ParameterError
from frictionstage.problem import Problem
from frictionstage.quantities import POSE_QUANTITIES, RenamedKeys

__all__ = [
    "CaseStatus",
    "Output",
    "OUTPUTS",
    "CaseResult",
    "DerivedOutput",
    "DERIVED",
    "register_derived",
    "register_output",
    "registered_outputs",
    "derived_output",
    "resolve_derived",
    "run_case",
    "failure_reasons",
]


class CaseStatus(IntEnum):
    """The status code of a case in the store (``status``); :attr:`message` says it."""

    PENDING = -1
    OK = 0
    INVALID = 1
    SIMULATION_FAILED = 2
    ERROR = 3
    WORKER_LOST = 4

    @property
    def message(self) -> str:
        return _STATUS_TEXT[self]

    @property
    def finished(self) -> bool:
        """Whether the case has its final answer (success or failure)."""
        return self is not CaseStatus.PENDING


_STATUS_TEXT = {
    CaseStatus.PENDING: "not computed yet",
    CaseStatus.OK: "finished",
    CaseStatus.INVALID: "the case's values make an invalid problem (see error)",
    CaseStatus.SIMULATION_FAILED: "the simulation could not finish (see error)",
    CaseStatus.ERROR: "the run raised an unexpected error (see error)",
    CaseStatus.WORKER_LOST: "the worker process died every time it ran this case",
}


@dataclass(frozen=True)
class Output:
    """One stored output variable.

    Attributes
    ----------
    name : str
        Variable name in the store.
    kind : {"float", "int", "str"}
        float64 (missing: NaN), int64 (missing: -1) or text (missing: "").
    units : str
        Unit ("" for counts and text).
    long_name : str
        What it is.
    per_actuator : bool
        On ``(case, actuator)`` instead of ``case``.
    """

    name: str
    kind: str
    units: str
    long_name: str
    per_actuator: bool = False

    @property
    def fill(self) -> Any:
        return {"float": math.nan, "int": -1, "str": ""}[self.kind]


#: The outputs of every case, in store order (the derived outputs follow).
OUTPUTS: tuple[Output, ...] = (
    *(Output(q.name, "float", q.unit, f"final {q.long_name}") for q in POSE_QUANTITIES),
    Output("direction_deg", "float", "deg", "direction of the displacement (NaN: no motion)"),
    Output("displacement_m", "float", "m", "resultant stage displacement |(x, y)|"),
    Output("per_cycle_step_m", "float", "m", "stage displacement per drive cycle |(x, y)|/cycles"),
    Output("speed_m_s", "float", "m/s", "mean stage speed: step per cycle / drive period"),
    Output("per_cycle_rotation_rad", "float", "rad", "stage rotation per drive cycle theta/cycles"),
    Output(
        "peak_contact_force_N",
        "float",
        "N",
        "peak normal contact force of each actuator over one drive period after the run",
        per_actuator=True,
    ),
    Output("peak_element_voltage_V", "float", "V", "peak |voltage| of any element over a period"),
    Output("contact_periods", "int", "", "contact periods of each actuator", per_actuator=True),
    Output("balance_residual_J", "float", "J", "input work - dissipated - stored change"),
    Output(
        "unexplained_residual_J",
        "float",
        "J",
        "energy residual less the thesis model's lever-arm mismatch",
    ),
    Output("input_work_J", "float", "J", "work done by the drive"),
    Output("steps", "int", "", "accepted integration steps"),
    Output("rejected_steps", "int", "", "rejected integration steps"),
    Output("rhs_evaluations", "int", "", "right-hand side evaluations"),
    Output("events", "int", "", "located contact switches"),
    Output("free_flight_phases", "int", "", "phases solved in closed form (no tip in contact)"),
    Output("wall_time_s", "float", "s", "wall time of the run in its worker"),
    Output("attempts", "int", "", "times the case was started (more than 1: retried)"),
    Output("status", "int", "", "0 ok; see the flag meanings"),
    Output("error", "str", "", "error message of a failed case (empty if it succeeded)"),
)


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def failure_reasons(errors: Any) -> list[tuple[str, int]]:
    """The distinct first lines of failure messages with their counts, the most frequent
    first (ties in alphabetical order); an empty message counts as ``"(no message)"``.

    Lines that differ only in their numbers (the time a run stopped, a worker's process id)
    are one reason: the numbers that differ are shown as ``…``, the ones they share are kept.
    """
    groups: dict[str, list[str]] = {}
    for err in errors:
        text = str(err).strip()
        first = text.splitlines()[0] if text else "(no message)"
        groups.setdefault(_NUMBER.sub("#", first), []).append(first)
    reasons = []
    for lines in groups.values():
        if len(set(lines)) == 1:
            reasons.append((lines[0], len(lines)))
            continue
        numbers = [_NUMBER.findall(line) for line in lines]
        parts = _NUMBER.split(lines[0])
        text = parts[0]
        for k, rest in enumerate(parts[1:]):
            same = all(n[k] == numbers[0][k] for n in numbers)
            text += (numbers[0][k] if same else "…") + rest
        reasons.append((text, len(lines)))
    return sorted(reasons, key=lambda kv: (-kv[1], kv[0]))


# ---------------------------------------------------------------------------- derived
@dataclass(frozen=True)
class CaseResult:
    """What a derived-output function sees of a finished case.

    Attributes
    ----------
    problem : Problem
        The case's problem.
    duration : float
        Its simulated time [s].
    outputs : mapping
        The outputs of :data:`OUTPUTS` by name (``contact_periods`` as a list); the names
        of earlier versions (:data:`~frictionstage.quantities.RENAMED`) are still answered,
        with a deprecation warning.
    """

    problem: Problem
    duration: float
    outputs: Mapping[str, Any]

    def __post_init__(self) -> None:
        object.__setattr__(self, "outputs", RenamedKeys(self.outputs, "study: case.outputs"))

    @property
    def cycles(self) -> float:
        """Drive cycles in the run (duration / period)."""
        return self.duration / self.problem.period


@dataclass(frozen=True)
class DerivedOutput:
    """A derived output: ``function(case: CaseResult) -> float`` with its unit."""

    name: str
    function: Callable[[CaseResult], float]
    units: str = ""
    long_name: str = ""
    #: Computed for every run (summary.json, every study), not only when a study names it.
    always: bool = False

    def output(self) -> Output:
        return Output(self.name, "float", self.units, self.long_name or self.name)


#: Registered derived outputs, by name.
DERIVED: dict[str, DerivedOutput] = {}


def derived_output(
    name: str | None = None, *, units: str = "", long_name: str = ""
) -> Callable[[Callable[[CaseResult], float]], DerivedOutput]:
    """Decorator: make a function a :class:`DerivedOutput` (without registering it)."""

    def wrap(fn: Callable[[CaseResult], float]) -> DerivedOutput:
        return DerivedOutput(name or fn.__name__, fn, units, long_name or (fn.__doc__ or ""))

    return wrap


def register_derived(
    name: str, *, units: str = "", long_name: str = "", always: bool = False
) -> Callable[[Callable[[CaseResult], float]], Callable[[CaseResult], float]]:
    """Decorator: register a derived output under ``name`` (see the module docstring).

    With ``always``, the output is computed for every run: it appears in ``summary.json``
    and in every study's store and report without being named (:func:`register_output`).

    Raises
    ------
    ParameterError
        If the name is not an identifier, is a built-in output's, or is taken by another
        function.
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ParameterError(f"derived output name: must be an identifier, got {name!r}")
    if any(o.name == name for o in OUTPUTS):
        raise ParameterError(f"derived output {name!r}: the name of a built-in output")

    def wrap(fn: Callable[[CaseResult], float]) -> Callable[[CaseResult], float]:
        if not callable(fn):
            raise ParameterError(f"derived output {name!r}: {fn!r} is not a function")
        known = DERIVED.get(name)
        if known is not None and (
            getattr(known.function, "__qualname__", None) != getattr(fn, "__qualname__", None)
        ):
            raise ParameterError(
                f"derived output {name!r}: the name is taken by {known.function.__qualname__}"
            )
        DERIVED[name] = DerivedOutput(name, fn, units, long_name, always)
        return fn

    return wrap


def register_output(
    name: str, *, units: str = "", long_name: str = ""
) -> Callable[[Callable[[CaseResult], float]], Callable[[CaseResult], float]]:
    """Decorator: register an output computed for every run from the finished run's values
    (``function(case: CaseResult) -> float``): it appears in ``summary.json`` (under
    ``outputs``), in every study's store and in its report.  A plugin's way to add an
    output (:mod:`frictionstage.plugins`)."""
    return register_derived(name, units=units, long_name=long_name, always=True)


def registered_outputs() -> dict[str, DerivedOutput]:
    """The outputs registered to be computed for every run, by name."""
    return {n: d for n, d in DERIVED.items() if d.always}


def resolve_derived(ref: str) -> DerivedOutput:
    """The derived output named ``ref``: a registered name or ``"module:attribute"``.

    Raises
    ------
    ParameterError
        For an unknown name, a module that cannot be imported or a missing attribute.
    """
    if ref in DERIVED:
        return DERIVED[ref]
    if ":" not in ref:
        raise ParameterError(
            f"{ref!r}: unknown derived output; registered: {', '.join(DERIVED) or 'none'}, "
            "or name a function as 'module:function'"
        )
    module_name, _, attr = ref.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ParameterError(f"{ref!r}: cannot import {module_name!r} ({exc})") from None
    obj = getattr(module, attr, None)
    if obj is None:
        raise ParameterError(f"{ref!r}: {module_name!r} has no {attr!r}")
    if isinstance(obj, DerivedOutput):
        return obj
    if not callable(obj):
        raise ParameterError(f"{ref!r}: not a function")
    return DerivedOutput(
        attr, obj, getattr(obj, "units", ""), getattr(obj, "long_name", obj.__doc__ or "")
    )


# ---------------------------------------------------------------------------- one case
_WARM: set[Any] = set()


def warm_up(problem: Problem) -> float:
    """Compile (or load from the disk cache) the core of a problem's model configuration
    once per process, with a one-period run; returns the seconds it took (0 when warm)."""
    from frictionstage.engine.core import config_for
    from frictionstage.stepping import Stepper

    config = config_for(
        problem.parameters,
        problem.model,
        problem.drive.compiled(problem.parameters),  # type: ignore[union-attr]
        problem.solver,
    )
    if config in _WARM:
        return 0.0
    t0 = time.perf_counter()
    try:
        Stepper(problem).advance(problem.period)
    except Exception:  # noqa: BLE001 - the case itself reports what is wrong
        pass
    _WARM.add(config)
    return time.perf_counter() - t0


def _final_outputs(problem: Problem, duration: float, plan: Any = None) -> dict[str, Any]:
    """Run from rest for ``duration`` and return the outputs of :data:`OUTPUTS` (``plan``:
    the segments of a schedule, each ``(duration [s], drive)``, the first drive the
    problem's)."""
    from frictionstage.simulate import advance_plan, energy_balance
    from frictionstage.stepping import Sampler, Stepper

    stepper = Stepper(problem)
    y0, mode0 = stepper.start
    wall0 = time.perf_counter()
    sampler = None
    if problem.solver.sample_interval < duration:
        # As simulate samples: the samples split closed-form phases, so the numbers are
        # those of simulate at this interval, to the last bit.
        from frictionstage.engine.integrate import LI_NEXT_SAMPLE

        sampler = Sampler(0.0, problem.solver.sample_interval, 2_000, lambda t, y, m: None)
        stepper._ws.ls_i[LI_NEXT_SAMPLE] = 1  # as simulate.run: sample 0 is the start
    advance_plan(stepper, plan, 0.0, duration, sampler=sampler)
    lay = stepper.layout
    y = stepper.full_state
    mode = stepper.contact
    energy = energy_balance(y0, mode0, y, mode, problem.parameters, problem.model)
    periods = stepper.contact_starts + (mode0 != 0)
    x, yy = float(y[lay.x]), float(y[lay.y])
    moved = math.hypot(x, yy) > 0.0 and int(np.sum(periods)) > 0
    pose = stepper.pose
    vel = stepper.velocity
    stats = stepper.statistics
    displacement = math.hypot(float(pose[0]), float(pose[1]))
    cycles = duration / problem.period
    # After the final values are read: the stepper goes on for one period to find the peaks.
    peak_force = _peak_contact_force(stepper, problem)
    wall = time.perf_counter() - wall0
    return {
        "x_m": float(pose[0]),
        "y_m": float(pose[1]),
        "theta_rad": float(pose[2]),
        "vx_m_s": float(vel[0]),
        "vy_m_s": float(vel[1]),
        "omega_rad_s": float(vel[2]),
        "direction_deg": math.degrees(math.atan2(yy, x)) if moved else math.nan,
        "displacement_m": displacement,
        "per_cycle_step_m": displacement / cycles,
        "speed_m_s": displacement / duration,
        "per_cycle_rotation_rad": float(pose[2]) / cycles,
        "peak_contact_force_N": peak_force,
        "peak_element_voltage_V": (
            peak_element_voltage(problem)
            if plan is None
            else max(peak_element_voltage(problem, d) for _, d in plan)
        ),
        "contact_periods": [int(v) for v in periods],
        "balance_residual_J": energy.balance_residual_J,
        "unexplained_residual_J": energy.unexplained_residual_J,
        "input_work_J": energy.input_work_J,
        "steps": stats["steps"],
        "rejected_steps": stats["rejected_steps"],
        "rhs_evaluations": stats["rhs_evaluations"],
        "events": stats["events"],
        "free_flight_phases": stats["free_flight_phases"],
        "wall_time_s": wall,
    }


#: Samples per drive period for the peak contact force and the peak element voltage.
PEAK_SAMPLES_PER_PERIOD = 256


def _peak_contact_force(stepper: Any, problem: Problem) -> list[float]:
    """The largest normal contact force of each actuator over one drive period run on from
    the stepper's state, sampled :data:`PEAK_SAMPLES_PER_PERIOD` times [N] (NaN if that
    period cannot be integrated; the case's own values are already taken)."""
    from frictionstage.engine.integrate import LI_NEXT_SAMPLE
    from frictionstage.engine.model import normal_forces
    from frictionstage.stepping import Sampler, SimulationError

    peak = np.asarray(stepper.contact_forces, dtype=float)

    def take(t: np.ndarray, y: np.ndarray, mode: np.ndarray) -> None:
        nonlocal peak
        forces = normal_forces(y, mode, problem.parameters, problem.model)
        peak = np.maximum(peak, forces.max(axis=0))

    t0 = stepper.time
    n = PEAK_SAMPLES_PER_PERIOD
    sampler = Sampler(t0, problem.period / n, n + 2, take)
    stepper._ws.ls_i[LI_NEXT_SAMPLE] = 1  # sample 0 is the state already taken
    try:
        stepper.advance_to(t0 + problem.period, sampler=sampler)
    except (SimulationError, ParameterError):
        return [math.nan] * len(peak)
    return [float(v) for v in peak]


_VOLTAGE_PEAKS: dict[Any, float] = {}


def peak_element_voltage(problem: Problem, drive: Any = None) -> float:
    """The largest magnitude of any element's drive voltage over one period of the drive
    (default: the problem's) [V], from :data:`PEAK_SAMPLES_PER_PERIOD` samples (eight times
    as many for a harmonic drive, which is evaluated in one array operation)."""
    drive = problem.drive if drive is None else drive
    params = problem.parameters
    try:
        key = (drive, params)
        hash(key)
    except TypeError:
        key = None
    if key is not None and key in _VOLTAGE_PEAKS:
        return _VOLTAGE_PEAKS[key]
    harmonic = drive.compiled(params).harmonic is not None  # type: ignore[union-attr]
    n = PEAK_SAMPLES_PER_PERIOD * (8 if harmonic else 1)
    t = np.arange(n) * (drive.period / n)
    peak = float(np.max(np.abs(drive.voltages(params, t))))  # type: ignore[union-attr]
    if key is not None:
        if len(_VOLTAGE_PEAKS) > 256:
            _VOLTAGE_PEAKS.clear()
        _VOLTAGE_PEAKS[key] = peak
    return peak


def run_case(
    base: Problem,
    changes: Mapping[str, Any],
    duration: float,
    *,
    sample_interval_explicit: bool = False,
    derived: tuple[DerivedOutput, ...] = (),
    schedule: Any = None,
) -> dict[str, Any]:
    """Run one case and return its outputs, ``status`` and ``error`` (never raises for a
    bad case: the failure is the result).

    Parameters
    ----------
    base : Problem
        The study's base problem.
    changes : mapping
        Dotted path -> value for this case.
    duration : float
        Simulated time [s].
    sample_interval_explicit : bool
        Keep the problem's ``solver.sample_interval`` (else sample only at the end).
    derived : tuple of DerivedOutput
        Derived outputs to compute.
    schedule : DriveSchedule, optional
        Run through these segments from rest (the duration is then the schedule's; the
        ``schedule[k]...`` entries of ``changes`` change it).

    Returns
    -------
    dict
        The outputs of :data:`OUTPUTS` and of ``derived`` by name (missing ones absent),
        ``status`` (a :class:`CaseStatus` value), ``error``, ``setup_s`` (compilation or
        cache loading before the run, not part of ``wall_time_s``) and ``case_s`` (the whole
        case in the worker without ``setup_s``: building its problem and stepper, the run,
        the outputs; what the driver's batching and ETA count on) [s].
    """
    from frictionstage.stepping import SimulationError

    t0 = time.perf_counter()
    setup = 0.0
    try:
        timed = {k: v for k, v in changes.items() if k.startswith("schedule[")}
        changes = {k: v for k, v in changes.items() if k not in timed}
        problem = base.with_values(changes) if changes else base
        plan = None
        if schedule is not None:
            plan = (schedule.with_values(timed) if timed else schedule).plan(problem)
            duration = sum(d for d, _ in plan)
        if not sample_interval_explicit:
            problem = problem.with_values({"solver.sample_interval": float(duration)})
        if plan is not None:
            problem = problem.replace(drive=plan[0][1])
        setup = warm_up(problem)
        out = _final_outputs(problem, float(duration), plan)
        case = CaseResult(problem, float(duration), out)
        for d in derived:
            value = d.function(case)
            out[d.name] = float(value) if value is not None else math.nan
    except ParameterError as exc:
        return _failed(CaseStatus.INVALID, str(exc), t0, setup)
    except SimulationError as exc:
        return _failed(CaseStatus.SIMULATION_FAILED, str(exc), t0, setup)
    except Exception as exc:  # noqa: BLE001 - any failure is this case's result
        return _failed(CaseStatus.ERROR, f"{type(exc).__name__}: {exc}", t0, setup)
    out["status"] = int(CaseStatus.OK)
    out["error"] = ""
    out["setup_s"] = setup
    out["case_s"] = time.perf_counter() - t0 - setup
    return out


def _failed(status: CaseStatus, message: str, t0: float, setup: float) -> dict[str, Any]:
    return {
        "status": int(status),
        "error": message or status.message,
        "wall_time_s": time.perf_counter() - t0 - setup,
        "setup_s": setup,
        "case_s": time.perf_counter() - t0 - setup,
    }
