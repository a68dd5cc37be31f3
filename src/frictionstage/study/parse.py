"""Reading a study file: :func:`load_study` (a TOML file) and :func:`parse_study` (its
mapping) check every table and key, resolve the axes' fields against the base problem, and
build the :class:`~frictionstage.study.spec.Study` (the file's format is in
:mod:`frictionstage.study.spec`'s docstring).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.params import ParameterError, StageParameters, read_toml
from frictionstage.problem import SECTIONS, Problem
from frictionstage.quantities import current_name
from frictionstage.study.spec import (
    _STUDY_KEYS,
    _TOP_KEYS,
    DURATION_AXIS,
    LAZY_AXIS_POINTS,
    MAX_CASES,
    SAMPLINGS,
    SCHEDULE_AXIS,
    Axis,
    Group,
    Spaced,
    Study,
    _is_number,
    _plain,
    base_sequence,
    split_element,
)

__all__ = ["load_study", "parse_study"]


def _resolve_path(name: Any, problem: Problem, where: str, schedule: Any = None) -> str:
    if not isinstance(name, str) or not name:
        raise ParameterError(f"{where}: an axis must be named by a dotted path, got {name!r}")
    if name == DURATION_AXIS:
        if schedule is not None:
            raise ParameterError(
                f"{where} {name!r}: the schedule sets the duration; vary schedule[k].duration "
                "or schedule[k].cycles"
            )
        return name
    if name.startswith(SCHEDULE_AXIS):
        if schedule is None:
            raise ParameterError(f"{where} {name!r}: the study has no [[study.schedule]]")
        return name
    field, element = split_element(name)
    if element is not None:
        path = _resolve_path(field, problem, where)
        size = len(base_sequence(problem, path, f"{where} {name!r}"))
        if element >= size:
            raise ParameterError(
                f"{where} {name!r}: element {element} of {path}, which has {size} (from 0)"
            )
        return f"{path}[{element}]"
    section, _, rest = name.partition(".")
    if section not in SECTIONS or not rest:
        raise ParameterError(
            f"{where} {name!r}: unknown axis; an axis is a dotted path parameters.NAME, "
            "model.OPTION, drive.FIELD, solver.OPTION, or duration"
        )
    if section == "parameters":
        try:
            return f"parameters.{StageParameters.resolve_name(rest)}"
        except ParameterError as exc:
            raise ParameterError(f"{where} {name!r}: {exc}") from None
    return name


def _check_value(problem: Problem, path: str, value: Any, where: str, schedule: Any = None) -> None:
    """Reject a value the problem (or the duration, or the schedule) does not take, naming
    the axis."""
    if path.startswith(SCHEDULE_AXIS):
        try:
            schedule.with_values({path: _plain(value)}).plan(problem)
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None
        return
    if path == DURATION_AXIS:
        if not _is_number(value) or not math.isfinite(float(value)) or float(value) <= 0:
            raise ParameterError(f"{where}: duration must be positive seconds, got {value!r}")
        return
    field, element = split_element(path)
    value = _plain(value)
    if element is not None:
        seq = base_sequence(problem, field, where)
        seq[element] = value
        value = seq
    try:
        problem.with_values({field: value})
    except ParameterError as exc:
        text = str(exc)
        text = text.removeprefix(f"{field}: ")  # the axis is named already
        raise ParameterError(f"{where}: {text}") from None


def _grid_values(spec: Any, where: str) -> Sequence[Any]:
    if isinstance(spec, Mapping):
        keys = set(spec)
        if keys == {"values"}:
            spec = spec["values"]
        elif keys <= {"start", "stop", "num", "scale"} and {"start", "stop", "num"} <= keys:
            start, stop, num = spec["start"], spec["stop"], spec["num"]
            scale = spec.get("scale", "linear")
            if not (_is_number(start) and _is_number(stop)):
                raise ParameterError(f"{where}: start and stop must be numbers")
            if isinstance(num, bool) or not isinstance(num, int) or num < 1:
                raise ParameterError(f"{where}: num must be a positive whole number, got {num!r}")
            if scale == "log":
                if start <= 0 or stop <= 0:
                    raise ParameterError(f"{where}: a log scale needs positive start and stop")
            elif scale != "linear":
                raise ParameterError(f"{where}: scale must be 'linear' or 'log', got {scale!r}")
            if not (math.isfinite(start) and math.isfinite(stop)):
                raise ParameterError(f"{where}: start and stop must be finite")
            if num > LAZY_AXIS_POINTS:
                return Spaced(start, stop, num, scale)
            if scale == "log":
                return tuple(float(v) for v in np.geomspace(start, stop, num))
            return tuple(float(v) for v in np.linspace(start, stop, num))
        else:
            raise ParameterError(
                f"{where}: a grid axis is a list of values, {{values = [...]}} or "
                f"{{start, stop, num, scale}}; got keys {sorted(keys)}"
            )
    if isinstance(spec, (str, bytes)) or not isinstance(spec, (list, tuple)):
        raise ParameterError(f"{where}: expected a list of values, got {spec!r}")
    if not spec:
        raise ParameterError(f"{where}: the axis has no values")
    return tuple(tuple(v) if isinstance(v, list) else v for v in spec)


def _range(spec: Any, problem: Problem, path: str, where: str) -> dict[str, Any]:
    """A random axis: ``{"low", "high", "scale"}`` or ``{"values"}`` (a discrete choice)."""
    if isinstance(spec, Mapping):
        keys = set(spec)
        if keys == {"values"}:
            return {"values": _grid_values(spec["values"], where)}
        if keys == {"relative"}:
            r = spec["relative"]
            if not _is_number(r) or not 0 < r < 1:
                raise ParameterError(f"{where}: relative must lie in (0, 1), got {r!r}")
            if path == DURATION_AXIS:
                raise ParameterError(f"{where}: give the duration's range as [low, high]")
            field, element = split_element(path)
            base = (
                problem.get(field)
                if element is None
                else base_sequence(problem, field, where)[element]
            )
            if not _is_number(base) or base == 0:
                raise ParameterError(
                    f"{where}: a relative spread needs a nonzero number as the base value, "
                    f"got {base!r}"
                )
            lo, hi = sorted((base * (1 - r), base * (1 + r)))
            return {"low": float(lo), "high": float(hi), "scale": "linear"}
        if keys <= {"low", "high", "scale"} and {"low", "high"} <= keys:
            spec = dict(spec)
            scale = spec.get("scale", "linear")
        else:
            raise ParameterError(
                f"{where}: a random axis is [low, high], {{low, high, scale}}, {{relative = r}}, "
                f"{{values = [...]}} or a list of names; got keys {sorted(keys)}"
            )
        lo, hi = spec["low"], spec["high"]
    elif isinstance(spec, list) and spec and not all(_is_number(v) for v in spec):
        return {"values": _grid_values(spec, where)}
    elif isinstance(spec, list) and len(spec) == 2:
        lo, hi = spec
        scale = "linear"
    else:
        raise ParameterError(
            f"{where}: with random sampling an axis is a range [low, high] (or "
            f"{{values = [...]}} for a choice), got {spec!r}"
        )
    if not (_is_number(lo) and _is_number(hi)) or not (math.isfinite(lo) and math.isfinite(hi)):
        raise ParameterError(f"{where}: low and high must be finite numbers, got {lo!r}, {hi!r}")
    if not lo < hi:
        raise ParameterError(f"{where}: low must be below high, got [{lo}, {hi}]")
    if scale not in ("linear", "log"):
        raise ParameterError(f"{where}: scale must be 'linear' or 'log', got {scale!r}")
    if scale == "log" and lo <= 0:
        raise ParameterError(f"{where}: a log scale needs a positive range, got [{lo}, {hi}]")
    return {"low": float(lo), "high": float(hi), "scale": scale}


def _axis(
    name: str, spec: Any, problem: Problem, sampling: str, where: str, schedule: Any = None
) -> Axis:
    path = _resolve_path(name, problem, where, schedule)
    where = f"{where} {name!r}"
    if sampling == "grid":
        values = _grid_values(spec, where)
        # a spaced axis is monotone: its ends (and middle) stand for every point
        checked = (
            (values[0], values[len(values) // 2], values[-1])
            if isinstance(values, Spaced)
            else values
        )
        for v in checked:
            _check_value(problem, path, v, where, schedule)
        return Axis(name, path, values=values)
    info = _range(spec, problem, path, where)
    if "values" in info:
        for v in info["values"]:
            _check_value(problem, path, v, where, schedule)
        return Axis(name, path, values=info["values"])
    for v in (info["low"], info["high"]):
        _check_value(problem, path, v, where, schedule)
    return Axis(name, path, low=info["low"], high=info["high"], scale=info["scale"])


def parse_study(
    data: Mapping[str, Any],
    *,
    base_dir: str | Path | None = None,
    source: str = "study",
    source_text: str = "",
) -> Study:
    """A :class:`Study` from the mapping of a study file (see the module docstring).

    Raises
    ------
    ParameterError
        One line naming the table and key: an unknown key, a bad axis or value, a missing
        duration, zipped lists of different lengths, a field varied twice.
    """
    if not isinstance(data, Mapping):
        raise ParameterError(f"{source}: expected a table, got {data!r}")
    unknown = [k for k in data if k not in _TOP_KEYS]
    if unknown:
        raise ParameterError(
            f"{source}: unknown key {unknown[0]!r}; valid: {', '.join(_TOP_KEYS)} "
            "([problem], [study], [axes], [[zip]])"
        )
    title = data.get("title", "")
    if not isinstance(title, str):
        raise ParameterError(f"{source}: title must be text, got {title!r}")
    problem, explicit_si = _base_problem(data, base_dir, source)
    st = data.get("study", {})
    if not isinstance(st, Mapping):
        raise ParameterError(f"{source} [study]: must be a table")
    sampling, n, seed = _sampling(st, source)
    schedule = _schedule(st, problem, source)
    groups, seen = _groups(data, problem, sampling, schedule, source)
    study = Study(
        problem=problem,
        groups=tuple(groups),
        sampling=sampling,
        n=int(n),
        seed=int(seed),
        duration=_duration(st, problem, schedule, seen, source),
        derived=_derived(st, seen, source),
        sample_interval_explicit=explicit_si or "solver.sample_interval" in seen,
        schedule=schedule,
        title=title,
        source_text=source_text,
        source_path="",
    )
    if sampling != "grid" and not groups:
        raise ParameterError(f"{source} [axes]: {sampling} sampling needs at least one axis")
    if sampling == "grid" and math.prod(g.length for g in groups) > MAX_CASES:
        sizes = " x ".join(f"{g.axes[0].name} {g.length}" for g in groups)
        raise ParameterError(
            f"{source} [axes]: the grid has {math.prod(g.length for g in groups):.3g} cases "
            f"({sizes}), more than a store holds ({MAX_CASES}); use fewer points, or random "
            "sampling with n"
        )
    return study


def _base_problem(
    data: Mapping[str, Any], base_dir: str | Path | None, source: str
) -> tuple[Problem, bool]:
    """The study's base problem (with the study's own plugins), and whether its
    ``[problem.solver]`` sets the sample interval."""
    table = data.get("problem", {})
    if not isinstance(table, Mapping):
        raise ParameterError(f"{source} [problem]: must be a table")
    if "plugins" in data:  # the study's own, for its problem and its derived outputs
        from frictionstage.plugins import load

        own = load(data["plugins"], base_dir, source=f"{source}: plugins")
        inner = table.get("plugins", [])
        table = {**table, "plugins": [*own, *(inner if isinstance(inner, list) else [inner])]}
    problem = Problem.from_dict(table, base_dir=base_dir, source=f"{source} [problem]")
    solver_table = table.get("solver", {})
    return problem, isinstance(solver_table, Mapping) and "sample_interval" in solver_table


def _sampling(st: Mapping[str, Any], source: str) -> tuple[str, int, int]:
    """The ``[study]`` table's keys checked, and its sampling, case count and seed."""
    bad = [k for k in st if k not in _STUDY_KEYS]
    if bad:
        raise ParameterError(
            f"{source} [study]: unknown key {bad[0]!r}; valid: {', '.join(_STUDY_KEYS)}"
        )
    sampling = st.get("sampling", "grid")
    if sampling not in SAMPLINGS:
        raise ParameterError(
            f"{source} [study] sampling: must be one of {', '.join(SAMPLINGS)}, got {sampling!r}"
        )
    n = st.get("n")
    seed = st.get("seed", 0)
    if sampling == "grid":
        if n is not None:
            raise ParameterError(
                f"{source} [study] n: a grid has as many cases as its axes give; n is for "
                "random and latin-hypercube sampling"
            )
        n = 0
    else:
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ParameterError(
                f"{source} [study] n: {sampling} sampling needs the number of cases, a positive "
                f"whole number, got {n!r}"
            )
        if n > MAX_CASES:
            raise ParameterError(f"{source} [study] n: at most {MAX_CASES} cases, got {n}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"{source} [study] seed: must be a whole number >= 0, got {seed!r}")
    return sampling, n, seed


def _schedule(st: Mapping[str, Any], problem: Problem, source: str) -> Any:
    """The ``[study]`` table's drive schedule, checked against the base problem (or None)."""
    if "schedule" not in st:
        return None
    from frictionstage.schedule import DriveSchedule

    where = f"{source} [study] schedule"
    schedule = DriveSchedule.from_list(st["schedule"], where)
    if st.get("duration") is not None:
        raise ParameterError(f"{where}: a schedule sets the duration; leave duration out")
    try:
        schedule.plan(problem)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None
    return schedule


def _groups(
    data: Mapping[str, Any], problem: Problem, sampling: str, schedule: Any, source: str
) -> tuple[list[Group], dict[str, str]]:
    """The ``[axes]`` (one group each) and ``[[zip]]`` tables (one group each), and what
    each path is varied by (axis name by path); a field varied twice is refused."""
    groups: list[Group] = []
    seen: dict[str, str] = {}

    def add(group: Group) -> None:
        for a in group.axes:
            field, element = split_element(a.path)
            clash = a.path if a.path in seen else None
            if element is not None and field in seen:
                clash = field
            if element is None:
                clash = clash or next((p for p in seen if split_element(p)[0] == field), None)
            if clash is not None:
                raise ParameterError(
                    f"{source}: {a.name!r} varies {a.path}, which {seen[clash]!r} varies already"
                )
            seen[a.path] = a.name
        groups.append(group)

    axes = data.get("axes", {})
    if not isinstance(axes, Mapping):
        raise ParameterError(f"{source} [axes]: must be a table of path = values")
    for name, spec in axes.items():
        add(Group((_axis(name, spec, problem, sampling, f"{source} [axes]", schedule),)))
    zips = data.get("zip", [])
    if isinstance(zips, Mapping):
        zips = [zips]
    if not isinstance(zips, list):
        raise ParameterError(f"{source} [[zip]]: must be tables of path = values")
    for k, z in enumerate(zips):
        where = f"{source} [[zip]] #{k + 1}"
        if not isinstance(z, Mapping) or not z:
            raise ParameterError(f"{where}: must be a table of path = values")
        members = tuple(
            _axis(name, spec, problem, sampling, where, schedule) for name, spec in z.items()
        )
        lengths = {a.name: len(a.values) for a in members if a.values is not None}
        if sampling == "grid" and len(set(lengths.values())) > 1:
            raise ParameterError(
                f"{where}: zipped axes need lists of one length, got "
                + ", ".join(f"{k} {v}" for k, v in lengths.items())
            )
        add(Group(members, zipped=True))
    return groups, seen


def _duration(
    st: Mapping[str, Any], problem: Problem, schedule: Any, seen: dict[str, str], source: str
) -> float | None:
    """Each case's simulated time [s]: the ``[study]`` duration, or None when a schedule or
    an axis named duration sets it."""
    duration = st.get("duration")
    if schedule is not None:
        return None
    if DURATION_AXIS in seen:
        if duration is not None:
            raise ParameterError(
                f"{source} [study] duration: duration is an axis; leave it out of [study]"
            )
        return None
    if duration is None:
        raise ParameterError(
            f"{source} [study] duration: missing (the simulated time of each case [s], or "
            "an axis named duration)"
        )
    _check_value(problem, DURATION_AXIS, duration, f"{source} [study]")
    return float(duration)


def _derived(st: Mapping[str, Any], seen: dict[str, str], source: str) -> tuple[str, ...]:
    """The derived outputs the ``[study]`` table names, then every registered output, each
    resolved (a name that has become a built-in output is computed anyway)."""
    from frictionstage.study.results import OUTPUTS, registered_outputs, resolve_derived

    derived = st.get("derived", [])
    if isinstance(derived, str):
        derived = [derived]
    if not isinstance(derived, list) or not all(isinstance(d, str) for d in derived):
        raise ParameterError(f"{source} [study] derived: must be a list of names")
    builtin = {o.name for o in OUTPUTS}
    derived = [current_name(d, f"study: {source} [study] derived") for d in derived]
    derived = [d for d in derived if d not in builtin]
    derived = [*derived, *(n for n in registered_outputs() if n not in derived)]
    for ref in derived:
        try:
            out = resolve_derived(ref)
        except ParameterError as exc:
            raise ParameterError(f"{source} [study] derived: {exc}") from None
        if out.name in seen.values():
            raise ParameterError(f"{source} [study] derived: {out.name!r} is also an axis name")
    return tuple(derived)


def load_study(path: str | Path) -> Study:
    """The study in a TOML file.

    Raises
    ------
    ParameterError
        Naming the file: missing, unreadable, malformed TOML, or a bad entry (see
        :func:`parse_study`).
    """
    path = Path(path)
    where = f"study file {str(path)!r}"
    data, text = read_toml(path, where)
    study = parse_study(data, base_dir=path.parent, source=where, source_text=text)
    object.__setattr__(study, "source_path", str(path))
    return study
