"""Batch runs: many problems at once, summarised in one labelled dataset.

:func:`grid` builds the Cartesian product of values of any problem fields (dotted paths
such as ``"model.friction"``, ``"drive.amplitude"``, ``"parameters.contact_stiffness"``, or
the short names of stage parameters and drive fields); :func:`simulate_batch` runs a list of
problems and returns one :class:`xarray.Dataset` with a ``run`` dimension.  It is a thin
layer over the study engine (:mod:`frictionstage.study`): every run is a study case
(:func:`~frictionstage.study.results.run_case`), with the study's outputs
(:data:`~frictionstage.study.results.OUTPUTS` and the registered ones), run on the study's
schedulers (this process, its local process pool or a dask cluster, with the same retries
of a case whose worker died).  Each run keeps only its outputs, never its trajectory.  For
studies that outgrow this (resumable, into a Zarr store, with a report), see ``frictionstage
study``.

Examples
--------
>>> from frictionstage import Problem
>>> from frictionstage.sweep import grid, simulate_batch
>>> base = Problem.from_preset("thesis").with_values({"drive.directions_deg": [60, 60, 60]})
>>> cases = grid(base, {"parameters.contact_stiffness": [5e6, 1e7], "drive.amplitude": [100.0,
...                     150.0]})
>>> cases.shape
(2, 2)
>>> ds = simulate_batch(cases, 2e-3, processes=1)
>>> ds.sizes["run"]
4
>>> float(ds.sel({"parameters.contact_stiffness": 1e7}).sel({"drive.amplitude": 150.0}).x_m) > 0
True
"""

from __future__ import annotations

import itertools
import math
import os
import pickle
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from frictionstage.drive import DriveSignal
from frictionstage.modeloptions import ModelOptions
from frictionstage.params import ParameterError, StageParameters
from frictionstage.problem import SECTIONS, Problem, SolverOptions
from frictionstage.simulate import _as_problem, simulate, summary

__all__ = [
    "Case",
    "Grid",
    "grid",
    "simulate_batch",
    "run_summary",
    "as_grid",
    "BACKENDS",
    "DRIVE_UNITS",
    "axis_path",
]

#: Where :func:`simulate_batch` can run the cases.
BACKENDS = ("local", "dask")


#: What the older forms of :class:`Case` and :func:`grid` say.
_CASE_PARAMS_DEPRECATED = (
    "frictionstage.sweep.Case(params, drive, ...) is deprecated: use "
    "Case(Problem(parameters=params, drive=drive), values)"
)
_CASE_DRIVE_DEPRECATED = (
    "frictionstage.sweep.Case(problem, drive, ...) is deprecated: use "
    "Case(problem.replace(drive=drive), values)"
)
_GRID_PARAMS_DEPRECATED = (
    "frictionstage.sweep.grid(params, drive, ...) is deprecated: use "
    "grid(Problem(parameters=params, drive=drive), axes)"
)
_GRID_DRIVE_DEPRECATED = (
    "frictionstage.sweep.grid(problem, drive, ...) is deprecated: use "
    "grid(problem.replace(drive=drive), axes)"
)
_PAIRS_DEPRECATED = (
    "frictionstage.sweep.simulate_batch with (StageParameters, DriveSignal) pairs is "
    "deprecated: pass Problem(parameters=params, drive=drive) for each case"
)


@dataclass(frozen=True)
class Case:
    """One run of a batch: a problem and the values that label it, ``Case(problem,
    values)``.

    The older ``Case(params, drive, values)`` (a StageParameters and a DriveSignal) and
    ``Case(problem, drive, values)`` (a drive replacing the problem's) still give the same
    case but are deprecated: they warn.

    Attributes
    ----------
    problem : Problem
        What to run.
    values : mapping
        Varied path -> value for this run (the ``run`` coordinates of the result).
    """

    problem: Problem
    values: Mapping[str, Any] = field(default_factory=dict)

    def __init__(self, problem: Any, drive: Any = None, values: Mapping[str, Any] | None = None):
        if isinstance(drive, Mapping) and values is None:
            drive, values = None, drive
        if isinstance(problem, Problem) and drive is not None:
            warnings.warn(_CASE_DRIVE_DEPRECATED, DeprecationWarning, stacklevel=2)
        if not isinstance(problem, Problem) or drive is not None:
            legacy = _CASE_PARAMS_DEPRECATED  # the frames: _as_problem, this method, the caller
            problem = _as_problem(problem, drive, None, None, legacy=legacy, stacklevel=3)
        object.__setattr__(self, "problem", problem)
        object.__setattr__(self, "values", dict(values or {}))

    @property
    def params(self) -> StageParameters:
        return self.problem.parameters

    @property
    def drive(self) -> DriveSignal:
        return self.problem.drive  # type: ignore[return-value]


@dataclass(frozen=True)
class Grid(Sequence):
    """The Cartesian product built by :func:`grid`: a sequence of :class:`Case`.

    The last axis varies fastest (C order), so per-run results reshape to :attr:`shape`.

    Attributes
    ----------
    cases : tuple of Case
        The runs, in product order.
    axes : dict
        Axis name (as given; a thesis symbol as its field name) -> tuple of its values.
    paths : dict
        Axis name -> the problem field's dotted path.
    """

    cases: tuple[Case, ...]
    axes: dict[str, tuple[Any, ...]]
    paths: dict[str, str] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, ...]:
        """Number of values of each axis."""
        return tuple(len(v) for v in self.axes.values())

    def __len__(self) -> int:
        return len(self.cases)

    def __getitem__(self, index):  # type: ignore[override]
        return self.cases[index]


def axis_path(name: str, problem: Problem) -> str:
    """The dotted path of an axis name: a path as it is, a stage parameter's name or thesis
    symbol as ``parameters.NAME``, a field of the problem's drive as ``drive.FIELD``, a model
    option as ``model.OPTION``."""
    if not isinstance(name, str) or not name:
        raise ParameterError(f"{name!r}: an axis must be named by a string")
    if "." in name:
        section = name.split(".", 1)[0]
        if section not in SECTIONS:
            raise ParameterError(
                f"{name}: unknown axis; paths start with one of {', '.join(SECTIONS)}"
            )
        return name
    drive_fields = tuple(problem.drive.to_dict())  # type: ignore[union-attr]
    if name in drive_fields and name != "kind":
        return f"drive.{name}"
    if name in ModelOptions().to_dict():
        return f"model.{name}"
    try:
        return f"parameters.{StageParameters.resolve_name(name)}"
    except ParameterError:
        valid = ", ".join((*StageParameters.field_names(), *drive_fields))
        raise ParameterError(
            f"{name}: unknown sweep axis; valid names are dotted paths (parameters.NAME, "
            f"model.OPTION, drive.FIELD, solver.OPTION) or the short names {valid}"
        ) from None


def _axis_values(name: str, values: Any) -> tuple[Any, ...]:
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, Iterable):
        raise ParameterError(f"{name}: sweep values must be a list of values, got {values!r}")
    items = tuple(tuple(v) if isinstance(v, (list, np.ndarray)) else v for v in values)
    if not items:
        raise ParameterError(f"{name}: sweep axis has no values")
    return items


def grid(
    base: Problem | StageParameters,
    axes_or_drive: Mapping[str, Any] | DriveSignal | None = None,
    **named_axes: Any,
) -> Grid:
    """All combinations of the given values, on top of a base problem.

    Call it as ``grid(problem, {path: [values]}, **named_axes)``.  The older
    ``grid(params, drive, **named_axes)`` (a StageParameters and the base drive) and
    ``grid(problem, drive, ...)`` (a drive replacing the problem's) still give the same grid
    but are deprecated: they warn.

    Parameters
    ----------
    base : Problem
        The values of everything not varied (a StageParameters, with the drive as the
        second argument, is the deprecated older form).
    axes_or_drive : mapping, optional
        ``{path: [values]}`` (dotted paths, see :meth:`Problem.with_values`); a DriveSignal
        here is the deprecated older form's base drive.
    **named_axes : list
        More axes by short name: a stage parameter (field name or thesis symbol), a field of
        the drive (``directions_deg``, ``amplitude``, ...) or a model option
        (``friction``, ...).  Per-actuator values are tuples, e.g.
        ``directions_deg=[(60, 60, 60), (75, 135, 15)]``.

    Raises
    ------
    ParameterError
        For an unknown axis (the message names it and lists the valid ones), an empty axis,
        or a value the problem rejects (the message names the path).
    """
    axes: dict[str, Any] = {}
    if isinstance(base, StageParameters):
        if not isinstance(axes_or_drive, DriveSignal):
            raise ParameterError(
                "base: expected a Problem (a StageParameters only in the deprecated "
                "grid(params, drive, ...), with the drive as the second argument)"
            )
        warnings.warn(_GRID_PARAMS_DEPRECATED, DeprecationWarning, stacklevel=2)
        base = Problem(parameters=base, drive=axes_or_drive)
    elif not isinstance(base, Problem):
        raise ParameterError(f"base: expected a Problem, got {type(base).__name__}")
    elif isinstance(axes_or_drive, DriveSignal):
        warnings.warn(_GRID_DRIVE_DEPRECATED, DeprecationWarning, stacklevel=2)
        base = base.replace(drive=axes_or_drive)
    elif axes_or_drive is not None:
        if not isinstance(axes_or_drive, Mapping):
            raise ParameterError(
                f"axes: expected a mapping of paths to values, got {axes_or_drive!r}"
            )
        axes.update(axes_or_drive)
    axes.update(named_axes)
    named: dict[str, tuple[Any, ...]] = {}
    paths: dict[str, str] = {}
    for given, values in axes.items():
        path = axis_path(given, base)
        if path in paths.values():
            raise ParameterError(f"{given}: {path} is varied twice")
        items = _axis_values(given, values)
        for v in items:  # each value on its own first: the message names its axis
            try:
                base.with_values({path: list(v) if isinstance(v, tuple) else v})
            except ParameterError as exc:
                raise ParameterError(f"{given}: {exc}") from None
        label = _short_label(given, path)
        named[label] = items
        paths[label] = path
    cases = []
    for combo in itertools.product(*named.values()):
        values = dict(zip(named, combo, strict=True))
        changes = {paths[k]: (list(v) if isinstance(v, tuple) else v) for k, v in values.items()}
        cases.append(Case(base.with_values(changes) if changes else base, values))
    return Grid(tuple(cases), named, paths)


def _short_label(given: str, path: str) -> str:
    """The coordinate name of an axis: a dotted path as given, a thesis symbol resolved to
    the parameter's field name, other short names as given."""
    if "." in given:
        return given
    if path.startswith("parameters."):
        return path.split(".", 1)[1]
    return given


# ---------------------------------------------------------------------- the runs
def run_summary(problem: Problem, duration: float) -> dict[str, Any]:
    """Run one problem and return its summary's numbers (never raises: an error becomes
    the ``error`` entry).

    Deprecated: a batch's runs are study cases; use
    :func:`frictionstage.study.run_case` (the outputs of a batch's run) or
    ``simulate_result(problem, duration).summary()``.
    """
    warnings.warn(
        "frictionstage.sweep.run_summary is deprecated: use "
        "frictionstage.study.run_case(problem, {}, duration) "
        "or simulate_result(problem, duration).summary()",
        DeprecationWarning,
        stacklevel=2,
    )
    wall0 = time.perf_counter()
    try:
        run_problem = problem.with_values({"solver.sample_interval": float(duration)})
        s = summary(simulate(run_problem, duration, keep_samples=False))
    except Exception as exc:  # noqa: BLE001 - any failure is reported per run
        return {"error": f"{type(exc).__name__}: {exc}", "wall_time_s": time.perf_counter() - wall0}
    return {
        "error": "",
        "final": s["final"],
        "direction_deg": s["direction_deg"],
        "contact_periods": s["contact_periods"],
        "peak_contact_force_N": s["peak_contact_force_N"],
        "balance_residual_J": s["energy"]["balance_residual_J"],
        "unexplained_residual_J": s["energy"]["unexplained_residual_J"],
        "input_work_J": s["energy"]["input_work_J"],
        "steps": s["solver"]["steps"],
        "rhs_evaluations": s["solver"]["rhs_evaluations"],
        "events": s["solver"]["events"],
        "wall_time_s": time.perf_counter() - wall0,
    }


def _scheduler(backend: str, processes: int | None, address: str | None, n_cases: int):
    """The study scheduler of a backend and its worker count (None: the cluster's own)."""
    if backend == "dask":
        if address is not None:
            return address, None
        return "dask-local", processes or os.cpu_count() or 1
    n = min(processes if processes is not None else (os.cpu_count() or 1), n_cases)
    return ("inline", 1) if n <= 1 else ("local", n)


def _loadable(outputs: Iterable[Any]) -> tuple[Any, ...]:
    """The registered outputs a worker process can load (their functions are pickled by
    name): not one defined in ``__main__`` or inside a function, nor one that does not
    pickle; each left out is said in a warning."""
    out = []
    for d in outputs:
        fn = d.function
        module = getattr(fn, "__module__", None)
        where = f"{module}.{getattr(fn, '__qualname__', fn)!s}"
        if module == "__main__" or "<locals>" in getattr(fn, "__qualname__", ""):
            reason = f"its function {where} is not importable by a worker"
        else:
            try:
                pickle.dumps(d)
            except Exception as exc:  # noqa: BLE001 - any reason it cannot travel
                reason = f"it does not pickle ({type(exc).__name__}: {exc})"
            else:
                out.append(d)
                continue
        warnings.warn(
            f"registered output {d.name!r} is left out of this batch: {reason}; define it "
            "in a module (a plugin the problems name), or run with processes=1",
            UserWarning,
            stacklevel=3,
        )
    return tuple(out)


def _case_outputs(problems: list[Problem], outputs: tuple[Any, ...]) -> list[tuple[Any, ...]]:
    """The registered outputs a worker computes for each problem: all but those of plugin
    files that the problem does not name (a worker imports a problem's plugins before its
    outputs, and a file is imported by nothing else)."""
    from frictionstage.plugins import _is_path, loaded

    plugins = loaded()
    files = {module for spec, module in plugins.items() if _is_path(spec)}
    per_case = []
    for problem in problems:
        unloaded = files - {plugins.get(spec) for spec in problem.plugins}
        per_case.append(
            tuple(d for d in outputs if getattr(d.function, "__module__", None) not in unloaded)
        )
    return per_case


def _run_cases(
    problems: list[Problem],
    duration: float,
    derived: list[tuple[Any, ...]],
    scheduler: str,
    workers: int | None,
) -> tuple[list[dict[str, Any]], str, int]:
    """Every problem's study outputs (``derived``: each case's registered outputs) or its
    failure, in order, with the scheduler's description and the workers used."""
    from frictionstage.study.batch import OK, Batch
    from frictionstage.study.results import CaseStatus, run_case

    calls = [
        (run_case, {"base": p, "changes": {}, "duration": duration, "derived": d})
        for p, d in zip(problems, derived, strict=True)
    ]
    with Batch(scheduler, workers) as batch:
        done = batch.run(calls)
        described = batch.describe()
        used = batch.n_workers()
    rows = []
    for r in done:
        if r["status"] == OK:
            rows.append(r["value"])
        else:  # the call itself failed (its worker died every time, or it could not run)
            status = CaseStatus.WORKER_LOST if r["status"] != 2 else CaseStatus.ERROR
            rows.append({"status": int(status), "error": r["error"]})
    return rows, described, used


# ---------------------------------------------------------------------- the API
def _check_cases(cases: Any) -> tuple[list[Case], dict[str, tuple[Any, ...]] | None]:
    """The cases of :func:`simulate_batch` (which calls this: a deprecated pair's warning
    names the line that called it) and a grid's axes."""
    if isinstance(cases, Grid):
        return list(cases.cases), cases.axes
    if isinstance(cases, (str, bytes)) or not isinstance(cases, Iterable):
        raise ParameterError(
            f"cases: expected a list of problems or a grid(), got {type(cases).__name__}"
        )
    out = []
    warned = False
    for i, item in enumerate(cases):
        if isinstance(item, Case):
            out.append(item)
        elif isinstance(item, Problem):
            out.append(Case(item))
        elif isinstance(item, (tuple, list)) and len(item) == 2:
            if not warned:  # the frames: this function, simulate_batch, the caller
                warnings.warn(_PAIRS_DEPRECATED, DeprecationWarning, stacklevel=3)
                warned = True
            try:
                pair = _as_problem(item[0], item[1], None, None, legacy=None, stacklevel=1)
            except ParameterError as exc:
                raise ParameterError(f"cases[{i}]: {exc}") from None
            out.append(Case(pair))
        else:
            raise ParameterError(f"cases[{i}]: expected a Problem, got {item!r}")
    if not out:
        raise ParameterError("cases: no cases to run")
    return out, None


def _inferred_values(cases: list[Case]) -> dict[str, list[Any]]:
    """Labels for a plain list of cases: their own ``values``, else the fields that differ."""
    labelled = [c for c in cases if c.values]
    if labelled:
        names = list(dict.fromkeys(k for c in cases for k in c.values))
        return {n: [c.values.get(n, "") for c in cases] for n in names}
    flat = [_flatten(c.problem.to_dict()) for c in cases]
    keys = list(dict.fromkeys(k for f in flat for k in f))
    out: dict[str, list[Any]] = {}
    for key in keys:
        vals = [f.get(key, "") for f in flat]
        if any(v != vals[0] for v in vals):
            out[key] = vals
    return out


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = tuple(v) if isinstance(v, list) else v
    return out


def _label(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(f"{float(v):g}" if _is_number(v) else str(v) for v in value)
    return str(value)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


#: Units of the drive fields that can be varied.
DRIVE_UNITS: dict[str, str] = {
    "directions_deg": "deg",
    "amplitude": "V",
    "ellipse_ratio": "1",
    "frequency": "Hz",
    "phase_deg": "deg",
    "press_voltage": "V",
    "lateral_amplitude": "V",
}


def _units_of(name: str) -> str | None:
    field_name = name.split(".")[-1]
    if name.startswith("drive.") or ("." not in name and field_name in DRIVE_UNITS):
        return DRIVE_UNITS.get(field_name)
    describe = StageParameters.describe()
    if field_name in describe and (name.startswith("parameters.") or "." not in name):
        return describe[field_name]["unit"]
    return None


def _coordinates(values: dict[str, list[Any]], n_act: int) -> dict[str, tuple]:
    """Coordinates on ``run``: numbers as floats, anything else (per-actuator tuples,
    friction laws) as text labels such as ``"75,135,15"``, per-actuator numbers also on
    (run, actuator) as ``NAME_per_actuator``."""
    coords: dict[str, tuple] = {}
    for name, vals in values.items():
        unit = _units_of(name)
        attrs = {"units": unit} if unit else {}
        attrs["long_name"] = f"varied {name.replace('_', ' ')}"
        if all(_is_number(v) for v in vals):
            coords[name] = ("run", np.asarray(vals, dtype=float), attrs)
            continue
        coords[name] = ("run", np.asarray([_label(v) for v in vals], dtype=str), attrs)
        try:
            per = np.asarray(
                [np.broadcast_to(np.asarray(v, dtype=float), (n_act,)) for v in vals], dtype=float
            )
        except (TypeError, ValueError):
            continue
        coords[f"{name}_per_actuator"] = (("run", "actuator"), per, dict(attrs))
    return coords


def as_grid(ds: xr.Dataset) -> xr.Dataset:
    """A batch result reshaped to its grid: one dimension per varied coordinate."""
    names = [str(n) for n in ds.attrs.get("axes", "").split("\n") if n]
    if not names:
        raise ParameterError("ds: not the result of a grid (no axes recorded)")
    return ds.drop_indexes(names).set_xindex(names).unstack("run")


def simulate_batch(
    cases: Grid | Sequence[Case | Problem | tuple[StageParameters, DriveSignal]],
    duration: float,
    *,
    options: SolverOptions | None = None,
    processes: int | None = None,
    backend: str = "local",
    address: str | None = None,
) -> xr.Dataset:
    """Simulate many problems and return their outputs as one dataset on ``run``.

    Every problem runs as one case of the study engine (:func:`frictionstage.study.run_case`,
    on the study's schedulers), so a batch's numbers are a study's.

    Parameters
    ----------
    cases : Grid or list
        The result of :func:`grid`, or a list of problems (or of :class:`Case` objects).
        ``(StageParameters, DriveSignal)`` pairs are the deprecated older form: they warn.
    duration : float
        Simulated time of every run [s].
    options : SolverOptions, optional
        Solver settings replacing every problem's.
    processes : int, optional
        Worker processes (default ``os.cpu_count()``); ``1`` runs serially in this
        process with no pool.
    backend : {"local", "dask"}
        ``"local"``: the study's local process pool; ``"dask"``: ``dask.distributed``
        (``pip install frictionstage[distributed]``), on the scheduler at ``address`` or on
        a new local cluster of ``processes`` workers.
    address : str, optional
        Scheduler address of a running dask cluster (``backend="dask"`` only).

    Returns
    -------
    xarray.Dataset
        On ``run``: the study's outputs (:data:`frictionstage.study.OUTPUTS`: the final
        pose and velocities ``x_m`` ... ``omega_rad_s``, ``direction_deg``, the
        displacement and the step per cycle, the energy balance ``balance_residual_J``,
        ``unexplained_residual_J`` and ``input_work_J``, the solver's counts
        ``steps``, ``rejected_steps``, ``rhs_evaluations``, ``events``,
        ``wall_time_s``, ``status`` and ``error``, empty if the run succeeded), then the
        registered outputs (:func:`frictionstage.study.register_output`); on (run,
        actuator): ``contact_periods`` and ``peak_contact_force_N``.  The varied values
        are coordinates on ``run`` named by their paths, each with its own index
        (``ds.sel({"drive.amplitude": 150.0})``); :func:`as_grid` gives a grid's shape.  A
        failed run has NaN numbers and -1 counts.  Writes to NetCDF as it is.
    """
    case_list, axes = _check_cases(cases)
    if isinstance(duration, bool) or not isinstance(
        duration, (int, float, np.floating, np.integer)
    ):
        raise ParameterError(f"duration: must be a number of seconds, got {duration!r}")
    duration = float(duration)
    if not math.isfinite(duration) or duration <= 0.0:
        raise ParameterError(f"duration: must be positive and finite, got {duration}")
    if options is not None:
        if not isinstance(options, SolverOptions):
            raise ParameterError(f"options: expected SolverOptions, got {type(options).__name__}")
        case_list = [Case(c.problem.replace(solver=options), c.values) for c in case_list]
    if processes is not None and (
        isinstance(processes, bool) or not isinstance(processes, (int, np.integer)) or processes < 1
    ):
        raise ParameterError(f"processes: must be a positive integer or None, got {processes!r}")
    if backend not in BACKENDS:
        raise ParameterError(f"backend: must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if address is not None and backend != "dask":
        raise ParameterError("address: only used with backend='dask'")
    if address is not None and (
        not isinstance(address, str)
        or address.strip() in ("", "local", "inline", "dask-local")
        or address.startswith("-")
    ):
        raise ParameterError(
            f"address: expected a dask scheduler's address (tcp://HOST:PORT or HOST:PORT), "
            f"got {address!r}"
        )
    if backend == "dask":
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise ParameterError(
                "backend='dask': dask.distributed is not installed; "
                "pip install frictionstage[distributed]"
            ) from None
    from frictionstage.study.results import registered_outputs

    problems = [c.problem for c in case_list]
    scheduler, n_workers = _scheduler(backend, processes, address, len(problems))
    derived = tuple(registered_outputs().values())
    if scheduler == "inline":  # this process: every output it has
        per_case = [derived] * len(problems)
    else:
        derived = _loadable(derived)
        per_case = _case_outputs(problems, derived)
    wall0 = time.perf_counter()
    rows, described, workers = _run_cases(problems, duration, per_case, scheduler, n_workers)
    wall = time.perf_counter() - wall0
    if axes is not None:
        values = {name: [c.values[name] for c in case_list] for name in axes}
    else:
        values = _inferred_values(case_list)
    n_act = max(c.problem.n_actuators for c in case_list)
    computed = {d.name: d for outputs in per_case for d in outputs}  # in registry order
    ds = _build_dataset(rows, values, n_act, tuple(computed.values()))
    ds.attrs.update(
        {
            "title": "frictionstage batch",
            "duration_s": duration,
            "backend": backend,
            "scheduler": described,
            "processes": workers,
            "runs": len(rows),
            "failed_runs": int(sum(1 for r in rows if r["error"])),
            "total_wall_time_s": wall,
            "base_problem": case_list[0].problem.to_toml_string(),
            "axes": "\n".join(values),
        }
    )
    return ds


def _build_dataset(
    results: list[dict[str, Any]],
    values: dict[str, list[Any]],
    n_act: int,
    derived: tuple[Any, ...],
) -> xr.Dataset:
    """The runs' outputs as variables on ``run`` (and ``actuator``), in the study's order
    and with its units; what a run lacks (it failed) is the output's fill value."""
    from frictionstage.study.results import OUTPUTS

    outputs = [o for o in OUTPUTS if o.name != "attempts"]
    outputs += [d.output() for d in derived]
    dtypes = {"float": float, "int": np.int64, "str": str}
    data: dict[str, tuple] = {}
    for out in outputs:
        attrs = {"long_name": out.long_name}
        if out.units:
            attrs["units"] = out.units
        if out.per_actuator:
            rows = []
            for r in results:
                got = list(r.get(out.name, ()))
                rows.append(got + [out.fill] * (n_act - len(got)))
            data[out.name] = (("run", "actuator"), np.array(rows, dtype=dtypes[out.kind]), attrs)
        else:
            column = [r.get(out.name, out.fill) for r in results]
            data[out.name] = ("run", np.array(column, dtype=dtypes[out.kind]), attrs)
    coords: dict[str, Any] = {"case": ("run", np.arange(len(results)), {"long_name": "run number"})}
    coords |= _coordinates(values, n_act)
    coords["actuator"] = np.arange(1, n_act + 1)
    ds = xr.Dataset(data, coords=coords)
    for name in values:
        ds = ds.set_xindex(name)
    return ds
