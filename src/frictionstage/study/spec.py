"""The study file: a base problem, the axes and the sampling; the cases, generated lazily.

A study file is TOML::

    title = "amplitude and friction"      # optional, shown in the report
    plugins = ["my_laws.py"]               # optional: modules of the user's laws, drives,
                                           # outputs (frictionstage.plugins)

    [problem]                              # a problem table (see frictionstage.problem)
    preset = "thesis"
    [problem.drive]
    kind = "elliptical"
    directions_deg = [60, 60, 60]

    [study]
    duration = 0.02                        # [s]; or give "duration" as an axis
    sampling = "grid"                      # or "random" / "latin-hypercube" (n = ..., seed = ...)
    derived = ["module:function"]          # optional extra outputs (frictionstage.study.results)

    [axes]                                 # dotted paths (Problem.with_values) or "duration"
    "drive.amplitude" = [100.0, 125.0, 150.0]
    "model.friction" = ["thesis", "lugre"]

    [[zip]]                                # fields varied together: one design dimension
    "drive.frequency" = [1000.0, 2000.0]
    "parameters.contact_stiffness" = [1e7, 2e7]

An axis value is, for ``sampling = "grid"``, a list of values or a table ``{values = [...]}``
or ``{start = A, stop = B, num = K, scale = "linear" | "log"}``.  For ``"random"`` and
``"latin-hypercube"`` it is a range: ``[low, high]``, ``{low = A, high = B, scale = ...}``,
``{relative = r}`` (the base value times ``1 - r`` to ``1 + r``), or a discrete choice: a list of
names (``["thesis", "lugre"]``) or ``{values = [...]}``.  The fields of a ``[[zip]]`` group
share one position on the grid, or one random variate.

The cases are never built in memory: :meth:`Study.case_values` computes the values of case
``i`` from ``i`` (grid: the mixed-radix digits of ``i``, last axis fastest; random: blocks of
variates drawn from ``(seed, block)``; latin hypercube: one permutation of the strata per
group, drawn from ``seed``, plus the block variates as the position within each stratum).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from frictionstage.params import ParameterError
from frictionstage.problem import Problem

__all__ = [
    "SAMPLINGS",
    "DURATION_AXIS",
    "Axis",
    "Group",
    "Study",
]

#: How the cases are placed in the space of the axes.
SAMPLINGS = ("grid", "random", "latin-hypercube")
#: The axis name that varies the simulated time of each case.
DURATION_AXIS = "duration"
#: Random variates are drawn in blocks of this many cases, each block from ``(seed, block)``,
#: so that any case's values are found without drawing those of the cases before it.
VARIATE_BLOCK = 4096
#: Format of the canonical description (its fingerprint identifies a store's study).
SPEC_FORMAT = 2

_STUDY_KEYS = ("duration", "schedule", "sampling", "n", "seed", "derived")

#: The prefix of an axis over a field of the study's drive schedule.
SCHEDULE_AXIS = "schedule["
_TOP_KEYS = ("title", "plugins", "problem", "study", "axes", "zip")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _plain(value: Any) -> Any:
    """A TOML/JSON-ready value: tuples and arrays as lists, NumPy scalars as Python ones."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, list, np.ndarray)):
        return [_plain(v) for v in value]
    return value


def label(value: Any) -> str:
    """The text label of a value that is not a plain number (``"75,135,15"``, ``"lugre"``)."""
    if isinstance(value, (tuple, list)):
        return ",".join(f"{float(v):g}" if _is_number(v) else str(v) for v in value)
    return str(value)


# ---------------------------------------------------------------------------- axes
#: A ``{start, stop, num}`` grid axis of more points than this is kept as its rule, not its
#: values: its values are computed where they are used, so a million-point axis costs
#: nothing up front (smaller ones are listed, as the store's fingerprint has them).
LAZY_AXIS_POINTS = 10_000
#: At most this many cases in one study (a store's arrays are indexed by case).
MAX_CASES = 2**31 - 1


class Spaced(Sequence):
    """The points of ``np.linspace(start, stop, num)`` (or ``np.geomspace`` for
    ``scale = "log"``), computed on demand; the first and last are ``start`` and ``stop``."""

    def __init__(self, start: float, stop: float, num: int, scale: str = "linear") -> None:
        self.start, self.stop, self.num, self.scale = float(start), float(stop), int(num), scale

    def at(self, positions: Any) -> np.ndarray:
        """The points at integer positions (an array of them, or a slice)."""
        if isinstance(positions, slice):
            positions = np.arange(self.num)[positions]
        i = np.asarray(positions, dtype=np.int64)
        if self.num == 1:
            return np.full(i.shape, self.start)
        lo, hi = self.start, self.stop
        if self.scale == "log":
            lo, hi = math.log(lo), math.log(hi)
        out = lo + i * ((hi - lo) / (self.num - 1))
        if self.scale == "log":
            out = np.exp(out)
        out = np.where(i == 0, self.start, out)
        return np.where(i == self.num - 1, self.stop, out)

    def __len__(self) -> int:
        return self.num

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, slice):
            return tuple(float(v) for v in self.at(index))
        i = int(index)
        if i < 0:
            i += self.num
        if not 0 <= i < self.num:
            raise IndexError(index)
        return float(self.at(np.array([i]))[0])

    def canonical(self) -> dict[str, Any]:
        return {"start": self.start, "stop": self.stop, "num": self.num, "scale": self.scale}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Spaced):
            return NotImplemented
        return self.canonical() == other.canonical()

    def __hash__(self) -> int:
        return hash((self.start, self.stop, self.num, self.scale))

    def __repr__(self) -> str:
        return f"Spaced({self.start!r}, {self.stop!r}, {self.num}, {self.scale!r})"


@dataclass(frozen=True)
class Axis:
    """One varied field.

    Attributes
    ----------
    name : str
        The name as the study file gives it; the store's coordinate carries this name.
    path : str
        The resolved dotted path (``parameters.NAME`` with the field name for a thesis
        symbol), or ``"duration"``.
    values : tuple or None
        The values of a grid axis or the choices of a discrete random axis.
    low, high : float or None
        The range of a continuous random axis.
    scale : {"linear", "log"}
        How a range is filled (``"log"``: uniform in the logarithm).
    """

    name: str
    path: str
    values: Sequence[Any] | None = None
    low: float | None = None
    high: float | None = None
    scale: str = "linear"

    @property
    def is_range(self) -> bool:
        return self.values is None

    @property
    def numeric(self) -> bool:
        """Whether the coordinate is a number (otherwise a text label)."""
        if self.is_range or isinstance(self.values, Spaced):
            return True
        return all(_is_number(v) for v in self.values)  # type: ignore[union-attr]

    @cached_property
    def _coords(self) -> np.ndarray:
        assert self.values is not None
        if isinstance(self.values, Spaced):
            return self.values.at(slice(None))
        if self.numeric:
            return np.asarray([float(v) for v in self.values], dtype=float)
        return np.asarray([label(v) for v in self.values], dtype=object)

    def coordinates_at(self, positions: np.ndarray) -> np.ndarray:
        """Coordinates of the values at the given positions of :attr:`values`."""
        if isinstance(self.values, Spaced):
            return self.values.at(positions)
        return self._coords[positions]

    def coordinates_from_variates(self, u: np.ndarray) -> np.ndarray:
        """Coordinates of random values, from variates ``u`` in [0, 1)."""
        if self.values is not None:
            return self.coordinates_at(self.positions_from_variates(u))
        lo, hi = float(self.low), float(self.high)  # type: ignore[arg-type]
        if self.scale == "log":
            return np.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
        return lo + u * (hi - lo)

    def positions_from_variates(self, u: np.ndarray) -> np.ndarray:
        assert self.values is not None
        k = len(self.values)
        return np.minimum((u * k).astype(np.int64), k - 1)

    def value_at(self, position: int) -> Any:
        """The value (as the problem takes it) at a position of :attr:`values`."""
        return _plain(self.values[position])  # type: ignore[index]

    def canonical(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "path": self.path}
        if isinstance(self.values, Spaced):
            out["spaced"] = self.values.canonical()
        elif self.values is not None:
            out["values"] = _plain(self.values)
        else:
            out.update(low=self.low, high=self.high, scale=self.scale)
        return out


@dataclass(frozen=True)
class Group:
    """One dimension of the design: a single axis, or the axes of a ``[[zip]]`` group."""

    axes: tuple[Axis, ...]
    zipped: bool = False

    @property
    def length(self) -> int:
        """Number of grid positions (the values of each of its axes)."""
        return len(self.axes[0].values or ())


# ---------------------------------------------------------------------------- the study
@dataclass(frozen=True, eq=False)
class Study:
    """A validated study: the base problem, the design, the duration and the outputs.

    Build it with :func:`~frictionstage.study.parse.load_study` (a file) or
    :func:`~frictionstage.study.parse.parse_study` (a mapping).

    Attributes
    ----------
    problem : Problem
        The base problem; every case is ``problem.with_values(case values)``.
    groups : tuple of Group
        The design's dimensions, in the file's order (``[axes]``, then ``[[zip]]``).
    sampling : str
        One of :data:`SAMPLINGS`.
    n : int
        Number of random or latin-hypercube cases (grid: the product of the lengths).
    seed : int
        Seed of the random variates.
    duration : float or None
        Simulated time of each case [s] (None when ``duration`` is an axis or a schedule
        sets it).
    derived : tuple of str
        Derived outputs (names in :data:`frictionstage.study.results.DERIVED` or
        ``"module:function"`` references).
    sample_interval_explicit : bool
        Whether the study sets ``solver.sample_interval`` (then each run samples at it, as
        ``simulate`` would; otherwise only the final state is sampled, which is cheaper and
        equal to a run with ``solver.sample_interval = duration``).
    title : str
        Shown in the report.
    schedule : DriveSchedule or None
        Every case runs through these segments from rest (``[[study.schedule]]``; see
        :mod:`frictionstage.schedule`); axes ``schedule[k].FIELD`` vary their fields.
    source_text : str
        The study file as given (empty for a mapping).
    source_path : str
        Where it was read from (empty for a mapping).
    """

    problem: Problem
    groups: tuple[Group, ...]
    sampling: str = "grid"
    n: int = 0
    seed: int = 0
    duration: float | None = None
    derived: tuple[str, ...] = ()
    sample_interval_explicit: bool = False
    schedule: Any = None
    title: str = ""
    source_text: str = field(default="", repr=False)
    source_path: str = ""

    # ------------------------------------------------------------------ shape
    @property
    def axes(self) -> tuple[Axis, ...]:
        """Every axis, flat, in design order."""
        return tuple(a for g in self.groups for a in g.axes)

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        """Grid: the length of each group; random sampling: ``(n,)``."""
        if self.sampling == "grid":
            return tuple(g.length for g in self.groups)
        return (self.n,)

    @property
    def n_cases(self) -> int:
        return int(math.prod(self.shape)) if self.groups else 1

    @property
    def n_actuators(self) -> int:
        """The most actuators of any case (the size of the per-actuator outputs)."""
        n = self.problem.n_actuators
        for a in self.axes:
            if a.path == "parameters.actuator_angles_deg" and a.values is not None:
                n = max([n, *(len(v) for v in a.values)])
        return n

    # ------------------------------------------------------------------ the cases
    def case_values(self, index: int) -> dict[str, Any]:
        """The values of case ``index``, by axis name, as :meth:`Problem.with_values` takes
        them (``"duration"`` included when it is an axis)."""
        if not 0 <= index < self.n_cases:
            raise IndexError(f"case {index} outside 0..{self.n_cases - 1}")
        out: dict[str, Any] = {}
        if self.sampling == "grid":
            digits = np.unravel_index(index, self.shape) if self.groups else ()
            for group, pos in zip(self.groups, digits, strict=True):
                for axis in group.axes:
                    out[axis.name] = axis.value_at(int(pos))
            return out
        u = self._variates(index, index + 1)[0]
        for group, ug in zip(self.groups, u, strict=True):
            for axis in group.axes:
                if axis.values is not None:
                    pos = int(axis.positions_from_variates(np.array([ug]))[0])
                    out[axis.name] = axis.value_at(pos)
                else:
                    out[axis.name] = float(axis.coordinates_from_variates(np.array([ug]))[0])
        return out

    def coordinates(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """The coordinates of cases ``start`` to ``stop - 1``, by axis name (numbers as
        float64, anything else as text labels)."""
        idx = np.arange(start, stop)
        out: dict[str, np.ndarray] = {}
        if self.sampling == "grid":
            digits = np.unravel_index(idx, self.shape) if self.groups else ()
            for group, pos in zip(self.groups, digits, strict=True):
                for axis in group.axes:
                    out[axis.name] = axis.coordinates_at(pos)
            return out
        u = self._variates(start, stop)
        for g, group in enumerate(self.groups):
            for axis in group.axes:
                out[axis.name] = axis.coordinates_from_variates(u[:, g])
        return out

    def split(self, index: int, values: Mapping[str, Any]) -> tuple[dict[str, Any], float]:
        """The problem changes (by resolved path) and the duration of a case."""
        changes: dict[str, Any] = {}
        duration = self.duration
        timed: dict[str, Any] = {}
        for axis in self.axes:
            if axis.path == DURATION_AXIS:
                duration = float(values[axis.name])
                continue
            if axis.path.startswith(SCHEDULE_AXIS):
                timed[axis.path] = values[axis.name]
                changes[axis.path] = values[axis.name]
                continue
            field, element = split_element(axis.path)
            if element is None:
                changes[field] = values[axis.name]
            else:
                if field not in changes:
                    changes[field] = base_sequence(self.problem, field, axis.path)
                changes[field][element] = values[axis.name]
        if self.schedule is not None:
            # the schedule's length for this case (NaN for an invalid case: its worker
            # reports why)
            try:
                problem_changes = {k: v for k, v in changes.items() if k not in timed}
                pb = self.problem.with_values(problem_changes) if problem_changes else self.problem
                duration = self.schedule.with_values(timed).duration(pb)
            except ParameterError:
                duration = math.nan
        assert duration is not None
        return changes, duration

    def case_problem(self, index: int) -> tuple[Problem, float]:
        """The problem and duration of case ``index`` (validated: may raise ParameterError)."""
        changes, duration = self.split(index, self.case_values(index))
        changes = {k: v for k, v in changes.items() if not k.startswith(SCHEDULE_AXIS)}
        return (self.problem.with_values(changes) if changes else self.problem), duration

    def _variates(self, start: int, stop: int) -> np.ndarray:
        """Variates in [0, 1) of cases ``start..stop-1``, one column per group."""
        k = len(self.groups)
        out = np.empty((stop - start, k))
        first, last = start // VARIATE_BLOCK, (stop - 1) // VARIATE_BLOCK
        for block in range(first, last + 1):
            u = self._block(block)
            first_case = block * VARIATE_BLOCK
            lo = max(start, first_case)
            hi = min(stop, first_case + VARIATE_BLOCK)
            out[lo - start : hi - start] = u[lo - first_case : hi - first_case]
        if self.sampling == "latin-hypercube":
            idx = np.arange(start, stop)
            for g in range(k):
                out[:, g] = (self._strata(g)[idx] + out[:, g]) / self.n
        return out

    def _block(self, block: int) -> np.ndarray:
        cache = self.__dict__.setdefault("_block_cache", {})
        if block not in cache:
            if len(cache) > 8:
                cache.clear()
            rng = np.random.default_rng([self.seed, block])
            cache[block] = rng.random((VARIATE_BLOCK, len(self.groups)))
        return cache[block]

    def _strata(self, group: int) -> np.ndarray:
        """The latin hypercube's stratum of every case for one group (a permutation of n;
        4 bytes per case, the only per-case memory a study holds)."""
        cache = self.__dict__.setdefault("_strata_cache", {})
        if group not in cache:
            rng = np.random.default_rng([self.seed, self.n, group, 1])
            cache[group] = rng.permutation(self.n).astype(np.int32)
        return cache[group]

    # ------------------------------------------------------------------ identity
    def canonical(self) -> dict[str, Any]:
        """Everything that decides the results, as plain data (the store keeps it)."""
        return {
            "format": SPEC_FORMAT,
            "problem": self.problem.content(),
            "sampling": self.sampling,
            "n": self.n_cases,
            "seed": self.seed if self.sampling != "grid" else None,
            "duration": self.duration,
            "groups": [
                {"zip": g.zipped, "axes": [a.canonical() for a in g.axes]} for g in self.groups
            ],
            "derived": list(self.derived),
            "sample_interval_explicit": self.sample_interval_explicit,
            **({"schedule": self.schedule.to_list()} if self.schedule is not None else {}),
        }

    @cached_property
    def fingerprint(self) -> str:
        """SHA-256 of :meth:`canonical` (two study files with the same fingerprint give the
        same cases)."""
        text = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def iter_values(self, indices: Sequence[int] | Iterator[int]) -> Iterator[tuple[int, dict]]:
        for i in indices:
            yield int(i), self.case_values(int(i))


# ---------------------------------------------------------------------------- parsing
_ELEMENT = re.compile(r"^(?P<field>.+)\[(?P<index>\d+)\]$")


def split_element(path: str) -> tuple[str, int | None]:
    """``"parameters.actuator_radii[1]"`` -> ``("parameters.actuator_radii", 1)``."""
    m = _ELEMENT.match(path)
    if m is None:
        return path, None
    return m.group("field"), int(m.group("index"))


def base_sequence(problem: Problem, field: str, where: str) -> list[Any]:
    """The base problem's value of a per-actuator field, as a list to change elements of
    (``actuator_radii`` left to default: ``actuator_radius`` for every actuator)."""
    try:
        value = problem.get(field)
    except ParameterError:
        if field != "parameters.actuator_radii":  # the one field a problem file may leave out
            raise ParameterError(f"{where}: {field}: unknown path") from None
        value = None
    if value is None and field == "parameters.actuator_radii":
        value = [problem.parameters.actuator_radius] * problem.n_actuators
    if not isinstance(value, (list, tuple)):
        raise ParameterError(f"{where}: {field} is not a list of values, got {value!r}")
    return list(value)
