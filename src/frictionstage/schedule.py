"""Drive schedules: a run made of segments, each with its own drive.

"Drive at 60 deg for 10 cycles, rest 5 ms, then at 120 deg for 10 cycles" is a schedule of
three segments.  Each segment lasts a time or a number of its drive's periods, and drives
the stage with the problem's drive changed by some of its fields (``directions_deg``,
``amplitude``, ``frequency``, ...: the names of ``drive.FIELD`` paths), or not at all
(``rest``: every element voltage zero).  Each segment starts from the problem's drive, not
from the segment before.  The stage state carries over from segment to segment; the
integrator restarts at each boundary, which is exact (a boundary is a time the solution is
continuous at, and the drive may jump there).

In TOML, a schedule is an array of ``schedule`` tables: in a file of its own
(``frictionstage simulate --schedule FILE``) or in a problem file's ``[run]`` table, where
``frictionstage simulate`` writes it back so that a run repeats from its ``problem.toml``::

    [[run.schedule]]
    cycles = 10
    drive = { directions_deg = [60.0, 60.0, 60.0] }

    [[run.schedule]]
    duration = 5e-3
    rest = true

    [[run.schedule]]
    cycles = 10
    drive = { directions_deg = [120.0, 120.0, 120.0] }

:func:`simulate_schedule` runs one and returns the labelled Dataset of
:func:`frictionstage.simulate.simulate`, with a ``segment`` variable (the segment of every
sample, from 1) and the segments' start times, durations and drives.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from frictionstage.frozen import FrozenDict, freeze
from frictionstage.params import ParameterError, read_toml

if TYPE_CHECKING:
    import xarray as xr

    from frictionstage.drive import DriveSignal
    from frictionstage.problem import Problem

__all__ = ["Segment", "DriveSchedule", "label_segments", "load_schedule", "simulate_schedule"]

_SEGMENT_KEYS = ("duration", "cycles", "drive", "rest", "ramp")

#: A path into a schedule: ``schedule[k].duration``, ``.cycles``, ``.rest``, ``.drive.FIELD``.
_SCHEDULE_PATH = re.compile(
    r"^schedule\[(?P<index>\d+)\]\."
    r"(?P<key>duration|cycles|rest|drive\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])?)$"
)


@dataclass(frozen=True)
class Segment:
    """One segment of a :class:`DriveSchedule`.

    Attributes
    ----------
    duration : float or None
        How long it lasts [s] (give this or ``cycles``).
    cycles : int or None
        How many periods of its drive it lasts.
    drive : mapping
        Fields of the problem's drive that this segment changes (``drive.FIELD`` paths
        without the ``drive.`` prefix: ``{"directions_deg": [60, 60, 60]}``).
    rest : bool
        No drive at all in this segment: every element voltage is zero (the stage coasts on
        its own and its bearings' dynamics).
    ramp : mapping
        Drive fields ramped across the segment, each ``[from, to]`` (numbers, or lists of
        one number per actuator): a stair a cycle, the field at ``from + (to - from) k / n``
        in cycle ``k = 1..n`` of the ``n = cycles`` (a drive is set per cycle, so a ramp is
        its per-cycle stairs, each boundary exact; it needs ``cycles``).
    """

    duration: float | None = None
    cycles: int | None = None
    drive: Mapping[str, Any] = FrozenDict()
    rest: bool = False
    ramp: Mapping[str, Any] = FrozenDict()

    def __post_init__(self) -> None:
        if (self.duration is None) == (self.cycles is None):
            raise ParameterError("give either duration [s] or cycles, not both or neither")
        if self.duration is not None:
            d = self.duration
            if isinstance(d, bool) or not isinstance(d, (int, float)):
                raise ParameterError(f"duration: must be a number of seconds, got {d!r}")
            if not (math.isfinite(d) and d > 0):
                raise ParameterError(f"duration: must be positive and finite, got {d!r}")
            object.__setattr__(self, "duration", float(d))
        if self.cycles is not None:
            c = self.cycles
            if isinstance(c, bool) or not isinstance(c, int) or c < 1:
                raise ParameterError(f"cycles: must be a positive whole number, got {c!r}")
        if not isinstance(self.rest, bool):
            raise ParameterError(f"rest: must be true or false, got {self.rest!r}")
        if not isinstance(self.drive, Mapping):
            raise ParameterError("drive: must be a table of drive fields")
        for key in self.drive:
            if not isinstance(key, str) or not key or key.startswith("drive."):
                raise ParameterError(f"drive: {key!r}: give the drive's field name (no prefix)")
        if self.rest and self.drive:
            raise ParameterError("rest: a segment at rest changes no drive field")
        if not isinstance(self.ramp, Mapping):
            raise ParameterError("ramp: must be a table of drive fields, each [from, to]")
        if self.ramp:
            if self.rest:
                raise ParameterError("ramp: a segment at rest ramps nothing")
            if self.cycles is None:
                raise ParameterError("ramp: a ramp goes in stairs of whole cycles; give cycles")
            for key, ends in self.ramp.items():
                if not isinstance(key, str) or not key or key.startswith("drive."):
                    raise ParameterError(f"ramp: {key!r}: give the drive's field name (no prefix)")
                if key in self.drive:
                    raise ParameterError(f"ramp: {key} is also set in drive; give it once")
                _ramp_ends(key, ends)
        object.__setattr__(self, "drive", freeze(dict(self.drive)))
        object.__setattr__(self, "ramp", freeze(dict(self.ramp)))

    def to_dict(self) -> dict[str, Any]:
        """The segment as a TOML table."""
        out: dict[str, Any] = {}
        if self.duration is not None:
            out["duration"] = self.duration
        else:
            out["cycles"] = self.cycles
        if self.rest:
            out["rest"] = True
        if self.drive:
            out["drive"] = _thaw(self.drive)
        if self.ramp:
            out["ramp"] = _thaw(self.ramp)
        return out

    def describe(self) -> str:
        """The segment in words."""
        span = f"{self.duration:g} s" if self.duration is not None else f"{self.cycles} cycles"
        if self.rest:
            return f"{span} at rest"
        ramps = ", ".join(f"{k} from {_thaw(v)[0]} to {_thaw(v)[1]}" for k, v in self.ramp.items())
        if not self.drive:
            return f"{span} ramping {ramps}" if ramps else f"{span} with the problem's drive"
        changes = ", ".join(f"{k} = {_thaw(v)}" for k, v in self.drive.items())
        return f"{span} with {changes}" + (f", ramping {ramps}" if ramps else "")


@dataclass(frozen=True)
class DriveSchedule:
    """Segments run one after the other (:class:`Segment`); see the module docstring."""

    segments: tuple[Segment, ...]

    def __post_init__(self) -> None:
        segs = tuple(self.segments)
        if not segs:
            raise ParameterError("schedule: give at least one segment")
        for k, s in enumerate(segs):
            if not isinstance(s, Segment):
                raise ParameterError(f"schedule[{k}]: expected a Segment, got {type(s).__name__}")
        object.__setattr__(self, "segments", segs)

    @classmethod
    def from_list(cls, items: Any, source: str = "schedule") -> DriveSchedule:
        """A schedule from a list of tables (as TOML gives it); errors name
        ``source[k].key``."""
        if not isinstance(items, Sequence) or isinstance(items, (str, bytes)):
            raise ParameterError(f"{source}: must be an array of tables ([[schedule]])")
        segments = []
        for k, item in enumerate(items):
            where = f"{source}[{k}]"
            if not isinstance(item, Mapping):
                raise ParameterError(f"{where}: must be a table")
            unknown = [key for key in item if key not in _SEGMENT_KEYS]
            if unknown:
                raise ParameterError(
                    f"{where}: unknown key {unknown[0]!r}; valid: {', '.join(_SEGMENT_KEYS)}"
                )
            try:
                segments.append(Segment(**dict(item)))
            except ParameterError as exc:
                raise ParameterError(f"{where}: {exc}") from None
        if not segments:
            raise ParameterError(f"{source}: give at least one segment")
        return cls(tuple(segments))

    def with_values(self, changes: Mapping[str, Any]) -> DriveSchedule:
        """The schedule with segment fields changed, by paths ``schedule[k].duration``,
        ``schedule[k].cycles``, ``schedule[k].rest`` or ``schedule[k].drive.FIELD`` (a study's
        axes over a schedule).  A segment given ``duration`` loses its ``cycles`` and the
        other way round.

        Raises
        ------
        ParameterError
            Naming the path: an unknown path, a segment that does not exist, a bad value.
        """
        items = [s.to_dict() for s in self.segments]
        for path, value in changes.items():
            m = _SCHEDULE_PATH.match(path) if isinstance(path, str) else None
            if m is None:
                raise ParameterError(
                    f"{path}: not a schedule path (schedule[k].duration, schedule[k].cycles, "
                    "schedule[k].rest or schedule[k].drive.FIELD)"
                )
            k, key = int(m.group("index")), m.group("key")
            if k >= len(items):
                raise ParameterError(f"{path}: the schedule has segments 0..{len(items) - 1}")
            item = items[k]
            if key in ("duration", "cycles"):
                item.pop("duration", None)
                item.pop("cycles", None)
                item[key] = value
            elif key == "rest":
                item["rest"] = value
            else:
                item.setdefault("drive", {})[key.removeprefix("drive.")] = value
        return DriveSchedule.from_list(items)  # a bad value: "schedule[k]: key: why"

    def to_list(self) -> list[dict[str, Any]]:
        """The schedule as a list of TOML tables (``[[schedule]]``)."""
        return [s.to_dict() for s in self.segments]

    def plan(self, problem: Problem) -> list[tuple[float, DriveSignal]]:
        """The drives the run goes through and how long each lasts [s], for ``problem``: one
        per segment, and one per cycle of a ramp (validated: an unknown field or a bad
        value names ``schedule[k].drive.FIELD``)."""
        return [step for steps in self._steps(problem) for step in steps]

    def spans(self, problem: Problem) -> list[float]:
        """Each segment's duration [s] for ``problem`` (a ramp's stairs together)."""
        return [float(sum(d for d, _ in steps)) for steps in self._steps(problem)]

    def _steps(self, problem: Problem) -> list[list[tuple[float, DriveSignal]]]:
        out = []
        for k, seg in enumerate(self.segments):
            where = f"schedule[{k}]"
            try:
                if seg.rest:
                    drives = [problem.drive.at_rest()]  # type: ignore[union-attr]
                else:
                    changes = {f"drive.{key}": _thaw(v) for key, v in seg.drive.items()}
                    if seg.ramp:
                        drives = []
                        for i in range(1, seg.cycles + 1):  # type: ignore[operator]
                            stair = dict(changes)
                            for key, ends in seg.ramp.items():
                                a, b = _ramp_ends(key, _thaw(ends))
                                stair[f"drive.{key}"] = _between(a, b, i / seg.cycles)
                            drives.append(problem.with_values(stair).drive)
                    else:
                        drives = [problem.with_values(changes).drive if changes else problem.drive]
            except ParameterError as exc:
                raise ParameterError(f"{where}: {exc}") from None
            if seg.ramp:
                out.append([(float(d.period), d) for d in drives])  # type: ignore[union-attr]
            elif seg.duration is not None:
                out.append([(float(seg.duration), drives[0])])
            else:
                period = drives[0].period  # type: ignore[union-attr]
                out.append([(float(seg.cycles * period), drives[0])])  # type: ignore[operator]
        return out

    def duration(self, problem: Problem) -> float:
        """The whole schedule's duration for ``problem`` [s]."""
        return float(sum(d for d, _ in self.plan(problem)))


def _ramp_ends(key: str, ends: Any) -> tuple[Any, Any]:
    """A ramp's ``[from, to]``: two numbers, or two lists of numbers of one length."""

    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    if isinstance(ends, Sequence) and not isinstance(ends, (str, bytes)) and len(ends) == 2:
        a, b = ends
        if number(a) and number(b):
            return float(a), float(b)
        seqs = all(isinstance(v, Sequence) and not isinstance(v, (str, bytes)) for v in ends)
        if seqs and len(a) == len(b) and all(number(v) for v in (*a, *b)):
            return [float(v) for v in a], [float(v) for v in b]
    raise ParameterError(
        f"ramp: {key}: give [from, to] as two numbers or two lists of one length, got {ends!r}"
    )


def _between(a: Any, b: Any, u: float) -> Any:
    if isinstance(a, list):
        return [x + (y - x) * u for x, y in zip(a, b, strict=True)]
    return a + (b - a) * u


def _thaw(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


def load_schedule(path: str | Path) -> DriveSchedule:
    """The schedule of a TOML file: its ``[[schedule]]`` tables (or ``[[run.schedule]]``).

    Raises
    ------
    ParameterError
        Naming the file, for a missing or malformed file or a bad segment.
    """
    path = Path(path)
    where = f"schedule file {str(path)!r}"
    data, _ = read_toml(path, where)
    items = data.get("schedule", data.get("run", {}).get("schedule"))
    if items is None:
        raise ParameterError(f"{where}: no [[schedule]] tables")
    try:
        return DriveSchedule.from_list(items)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None


def simulate_schedule(
    problem: Problem,
    schedule: DriveSchedule,
    *,
    progress: Any = False,
) -> xr.Dataset:
    """Simulate ``problem`` through the segments of ``schedule``.

    Returns
    -------
    xarray.Dataset
        As :func:`frictionstage.simulate.simulate` (the energy balance, statistics and
        events over the whole schedule), with ``segment`` (per sample: its segment, from 1;
        a sample on a boundary belongs to the segment that starts there),
        ``segment_start_s`` and ``segment_duration_s`` (per segment) and the schedule in
        ``attrs["schedule"]`` (its segments in words in ``attrs["schedule_text"]``).
    """
    from frictionstage.simulate import simulate_result

    result = simulate_result(problem, schedule=schedule, progress=progress)
    return label_segments(result.to_dataset(), schedule, problem)


def label_segments(ds: xr.Dataset, schedule: DriveSchedule, problem: Problem) -> xr.Dataset:
    """``ds`` (a run of ``problem`` through ``schedule``) with its segments labelled (see
    :func:`simulate_schedule`)."""
    import json

    import numpy as np

    durations = np.array(schedule.spans(problem))
    starts = np.concatenate(([0.0], np.cumsum(durations)[:-1]))
    t = ds["time"].values - float(ds["time"].values[0])
    index = np.searchsorted(starts, t * (1 + 1e-12) + 1e-18, side="right")
    ds["segment"] = ("time", index.astype(np.int64), {"units": "1", "long_name": "segment"})
    ds = ds.assign_coords(segment_number=np.arange(1, len(durations) + 1))
    ds["segment_start_s"] = ("segment_number", starts, {"units": "s"})
    ds["segment_duration_s"] = ("segment_number", durations, {"units": "s"})
    ds.attrs["schedule"] = json.dumps(schedule.to_list())
    ds.attrs["schedule_text"] = "; ".join(s.describe() for s in schedule.segments)
    if "element_voltage_V" in ds:
        params = problem.parameters
        if all(drive.compiled(params).harmonic is not None for _, drive in schedule.plan(problem)):
            from frictionstage.simulate import element_voltages

            ds["element_voltage_V"] = element_voltages(ds)
        else:  # as for a sampled drive alone: element_voltages(ds) computes them
            ds = ds.drop_vars("element_voltage_V")
    return ds
