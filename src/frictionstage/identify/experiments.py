"""Measurements as data: the experiment file, its channels, and the model's prediction of them.

An experiment file (TOML) holds one or more experiments::

    preset = "thesis"                      # optional: the base of every experiment
    params = "stage.toml"                  # optional: a problem file (relative to this file)
    set = { gap = 1e-6 }                   # optional: changes for every experiment

    [[experiment]]
    name = "linear"                        # optional (default experiment-1, ...)
    set = { "drive.directions_deg" = [60, 60, 60] }   # the --set names: gap, kz,
                                           # drive.amplitude, model.friction.mu_s ...
    duration = 3e-3                        # [s]; default: the last time a channel needs
    validate = false                       # true: held back, predicted with the fit

    # or, for a drive that changes during the experiment, a drive schedule (its segments
    # as in docs/drive_schedules.md; it sets the duration):
    # [[experiment.schedule]]
    # cycles = 10
    # drive = { directions_deg = [60, 60, 60] }

    [[experiment.channel]]
    kind = "pose"                          # pose | steps | velocity
    file = "linear.csv"                    # CSV or NetCDF (.nc), or the columns inline
    sigma = { x_m = 2e-9, y_m = 2e-9, theta_rad = 2e-8 }   # noise std [unit of the column]

A channel's columns carry their SI unit in their name, as ``frictionstage simulate``'s
``trajectory.csv`` does (so a simulated trajectory is a valid pose channel):

=========  ===============================  ========================================
kind       index columns                    value columns (at least one)
=========  ===============================  ========================================
pose       ``time_s``                       ``x_m``, ``y_m``, ``theta_rad``
steps      ``cycle`` (1, 2, ...)            ``dx_m``, ``dy_m``, ``dtheta_rad``
velocity   ``t_start_s``, ``t_end_s``       ``vx_m_s``, ``vy_m_s``, ``omega_rad_s``
=========  ===============================  ========================================

A pose is the stage's displacement from its pose at ``t = 0``, when the drive starts from
rest; a step is the displacement over drive cycle ``k`` (from ``(k - 1) T`` to ``k T``); a
velocity is the mean over its window, ``(pose(t_end) - pose(t_start)) / (t_end - t_start)``.
Other columns of a file are ignored; a column whose name carries another unit (``x_um``,
``theta_deg``) is refused, naming the SI name to use.  A NetCDF variable's ``units``
attribute, when present, must be the SI unit.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.params import ParameterError, read_toml
from frictionstage.problem import Problem, load_problem

__all__ = [
    "CHANNEL_KINDS",
    "ACCEPTED_UNITS",
    "ChannelKind",
    "Channel",
    "Experiment",
    "ExperimentSet",
    "load_experiments",
    "parse_experiments",
    "problem_with",
]


@dataclass(frozen=True)
class ChannelKind:
    """What a kind of channel measures: its index columns and value columns with units."""

    name: str
    index: tuple[str, ...]
    values: dict[str, str]  # column -> SI unit
    doc: str

    def unit(self, column: str) -> str:
        return self.values.get(column) or _INDEX_UNITS[column]


_INDEX_UNITS = {"time_s": "s", "cycle": "1", "t_start_s": "s", "t_end_s": "s"}

#: The kinds of channel, by name.
CHANNEL_KINDS: dict[str, ChannelKind] = {
    k.name: k
    for k in (
        ChannelKind(
            "pose",
            ("time_s",),
            {"x_m": "m", "y_m": "m", "theta_rad": "rad"},
            "stage pose samples, relative to the pose at t = 0",
        ),
        ChannelKind(
            "steps",
            ("cycle",),
            {"dx_m": "m", "dy_m": "m", "dtheta_rad": "rad"},
            "displacement over drive cycle k, from (k - 1) T to k T",
        ),
        ChannelKind(
            "velocity",
            ("t_start_s", "t_end_s"),
            {"vx_m_s": "m/s", "vy_m_s": "m/s", "omega_rad_s": "rad/s"},
            "mean velocity over a window [t_start, t_end]",
        ),
    )
}

#: The units a channel's columns may be in: the SI units the project uses.
ACCEPTED_UNITS = ("s", "m", "rad", "m/s", "rad/s", "1")

#: Unit suffixes of other systems that are refused with the SI name to use.
_FOREIGN_SUFFIXES = {
    "nm": "m", "um": "m", "µm": "m", "mm": "m", "cm": "m", "urad": "rad", "µrad": "rad",
    "mrad": "rad", "deg": "rad", "ms": "s", "us": "s", "µs": "s", "mm_s": "m/s",
    "um_s": "m/s", "urad_s": "rad/s", "mrad_s": "rad/s", "deg_s": "rad/s",
}  # fmt: skip

#: Keys of an experiment table, of a channel table and of the file's top level.
_EXPERIMENT_KEYS = (
    "name", "params", "preset", "set", "duration", "validate", "schedule", "channel",
)  # fmt: skip
_CHANNEL_KEYS = ("kind", "name", "file", "sigma")
_TOP_KEYS = ("params", "preset", "set", "plugins", "experiment")


# ---------------------------------------------------------------------------- channels
@dataclass(frozen=True, eq=False)
class Channel:
    """One measured channel of an experiment: index columns, value columns and their noise.

    Attributes
    ----------
    name : str
        Its name within the experiment (default: the kind, numbered if repeated).
    kind : ChannelKind
        What it measures (:data:`CHANNEL_KINDS`).
    index : dict of str to array
        The index columns (``time_s`` [s]; ``cycle``; ``t_start_s``, ``t_end_s`` [s]).
    values : dict of str to array
        The measured value columns, SI units (see :data:`CHANNEL_KINDS`).
    sigma : dict of str to float
        The noise standard deviation of each value column [its unit].
    source : str
        Where the data came from (a file, or ``"inline"``).
    """

    name: str
    kind: ChannelKind
    index: Mapping[str, np.ndarray]
    values: Mapping[str, np.ndarray]
    sigma: Mapping[str, float]
    source: str = "inline"

    @property
    def n_rows(self) -> int:
        return len(next(iter(self.index.values())))

    @property
    def n_data(self) -> int:
        return self.n_rows * len(self.values)

    def x(self) -> tuple[np.ndarray, str, str]:
        """The abscissa of its plots: values, label, unit."""
        if self.kind.name == "pose":
            return self.index["time_s"], "time", "s"
        if self.kind.name == "steps":
            return self.index["cycle"].astype(float), "cycle", ""
        mid = 0.5 * (self.index["t_start_s"] + self.index["t_end_s"])
        return mid, "window centre", "s"

    def times(self, period: float) -> np.ndarray:
        """The times [s] at which the model's pose is needed."""
        if self.kind.name == "pose":
            return self.index["time_s"]
        if self.kind.name == "steps":
            k = self.index["cycle"].astype(float)
            return np.concatenate(((k - 1.0) * period, k * period))
        return np.concatenate((self.index["t_start_s"], self.index["t_end_s"]))

    def last_time(self, period: float) -> float:
        return float(np.max(self.times(period)))

    def model_values(self, pose_at: Any, period: float) -> dict[str, np.ndarray]:
        """The model's value columns from ``pose_at(times) -> (n, 3)`` poses."""
        out: dict[str, np.ndarray] = {}
        names = list(self.kind.values)
        if self.kind.name == "pose":
            pose = pose_at(self.index["time_s"])
            for k, col in enumerate(names):
                if col in self.values:
                    out[col] = pose[:, k]
        elif self.kind.name == "steps":
            k = self.index["cycle"].astype(float)
            step = pose_at(k * period) - pose_at((k - 1.0) * period)
            for i, col in enumerate(names):
                if col in self.values:
                    out[col] = step[:, i]
        else:
            t0, t1 = self.index["t_start_s"], self.index["t_end_s"]
            v = (pose_at(t1) - pose_at(t0)) / (t1 - t0)[:, None]
            for i, col in enumerate(names):
                if col in self.values:
                    out[col] = v[:, i]
        return out

    def measured(self) -> np.ndarray:
        """The measured values, column after column (the order of the residuals)."""
        return np.concatenate([self.values[c] for c in self.values])

    def sigmas(self) -> np.ndarray:
        return np.concatenate([np.full(self.n_rows, self.sigma[c]) for c in self.values])


def _suggest(column: str) -> str | None:
    """The SI column for a column whose name carries another unit (``x_um`` -> ``x_m``)."""
    for suffix, si in sorted(_FOREIGN_SUFFIXES.items(), key=lambda kv: -len(kv[0])):
        if column.endswith("_" + suffix):
            stem = column[: -len(suffix) - 1]
            return f"{stem}_{si.replace('/', '_')}"
    return None


def _column_array(where: str, name: str, values: Any, integer: bool = False) -> np.ndarray:
    if isinstance(values, np.ndarray):
        arr = values
    else:
        if not isinstance(values, (list, tuple)):
            raise ParameterError(f"{where}: {name}: expected a list of numbers, got {values!r}")
        for k, v in enumerate(values):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ParameterError(f"{where}: {name}[{k}]: expected a number, got {v!r}")
        arr = np.asarray(values, dtype=float)
    arr = np.asarray(arr, dtype=float).reshape(-1)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ParameterError(
            f"{where}: {name}: row {int(bad[0]) + 1} is not a finite number ({arr[bad[0]]})"
        )
    if integer:
        if np.any(arr != np.round(arr)) or np.any(arr < 1):
            k = int(np.flatnonzero((arr != np.round(arr)) | (arr < 1))[0])
            raise ParameterError(
                f"{where}: {name}: row {k + 1} must be a whole cycle number 1, 2, ..., got "
                f"{arr[k]:g}"
            )
    return arr


def _read_csv(path: Path, where: str) -> dict[str, np.ndarray]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ParameterError(f"{where}: file {str(path)!r}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{where}: file {str(path)!r}: cannot read ({exc})") from None
    rows = [r for r in csv.reader(line for line in text.splitlines() if line.strip()) if r]
    rows = [r for r in rows if not r[0].lstrip().startswith("#")]
    if len(rows) < 2:
        raise ParameterError(f"{where}: file {str(path)!r}: needs a header row and data rows")
    header = [h.strip() for h in rows[0]]
    columns: dict[str, list[float]] = {h: [] for h in header}
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ParameterError(
                f"{where}: file {str(path)!r}: row {line} has {len(row)} fields, the header "
                f"{len(header)}"
            )
        for h, cell in zip(header, row, strict=True):
            try:
                columns[h].append(float(cell))
            except ValueError:
                columns[h].append(math.nan)  # checked when the column is used
    return {h: np.asarray(v, dtype=float) for h, v in columns.items()}


def _read_netcdf(path: Path, where: str) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    import xarray as xr

    if not path.is_file():
        raise ParameterError(f"{where}: file {str(path)!r}: no such file")
    try:
        with xr.open_dataset(path) as ds:
            columns: dict[str, np.ndarray] = {}
            units: dict[str, str] = {}
            for name in list(ds.data_vars) + list(ds.coords):
                var = ds[name]
                if var.ndim != 1:
                    continue
                key = "time_s" if name == "time" else str(name)
                columns[key] = np.asarray(var.values, dtype=float)
                if "units" in var.attrs:
                    units[key] = str(var.attrs["units"])
    except (OSError, ValueError) as exc:
        raise ParameterError(f"{where}: file {str(path)!r}: cannot read NetCDF ({exc})") from None
    return columns, units


def parse_channel(
    data: Mapping[str, Any], where: str, base_dir: Path | None, default_name: str
) -> Channel:
    """A :class:`Channel` from its table (see the module docstring).

    Raises
    ------
    ParameterError
        Naming the field: an unknown kind or key, a missing or foreign-unit column, a
        column that is not finite, a sigma that is missing or not positive.
    """
    kind = _channel_kind(data, where)
    name = data.get("name", default_name)
    _check_name(name, where)
    columns, units, source = _channel_columns(data, kind, where, base_dir)
    _check_units(kind, columns, units, where)
    index, values = _channel_arrays(kind, columns, where)
    sigma = _channel_sigma(kind, data.get("sigma"), values, where)
    for arr in (*index.values(), *values.values()):
        arr.flags.writeable = False  # a measurement is what it is: frozen all the way down
    return Channel(name, kind, index, values, sigma, source)


def _channel_kind(data: Any, where: str) -> ChannelKind:
    """The kind of a channel's table, its keys checked against the kind's columns."""
    if not isinstance(data, Mapping):
        raise ParameterError(f"{where}: expected a table, got {data!r}")
    kind_name = data.get("kind")
    if kind_name not in CHANNEL_KINDS:
        raise ParameterError(
            f"{where}: kind: expected one of {', '.join(CHANNEL_KINDS)}, got {kind_name!r}"
        )
    kind = CHANNEL_KINDS[kind_name]
    known = set(_CHANNEL_KEYS) | set(kind.index) | set(kind.values)
    for key in data:
        if key in known:
            continue
        hint = _suggest(key)
        if hint is not None:
            raise ParameterError(
                f"{where}: {key}: only SI units are accepted ({', '.join(ACCEPTED_UNITS)}); "
                f"give it as {hint}"
            )
        raise ParameterError(
            f"{where}: {key}: unknown key; valid: {', '.join(_CHANNEL_KEYS)} and the columns "
            f"{', '.join((*kind.index, *kind.values))}"
        )
    return kind


def _check_name(name: Any, where: str) -> None:
    """Refuse the name of an experiment or a channel that is not a short name."""
    if not isinstance(name, str) or not name.replace("-", "_").isidentifier():
        raise ParameterError(
            f"{where}: name: expected a short name (letters, digits, _ -), got {name!r}"
        )


def _channel_columns(
    data: Mapping[str, Any], kind: ChannelKind, where: str, base_dir: Path | None
) -> tuple[dict[str, Any], dict[str, str], str]:
    """A channel's columns, read from its file (CSV or NetCDF, relative to ``base_dir``) or
    given inline; the units a NetCDF file states; and where they came from."""
    units: dict[str, str] = {}
    if "file" not in data:
        columns = {k: v for k, v in data.items() if k in kind.index or k in kind.values}
        return columns, units, "inline"
    file = data["file"]
    if not isinstance(file, str) or not file:
        raise ParameterError(f"{where}: file: expected a file name, got {file!r}")
    inline = [k for k in data if k in kind.index or k in kind.values]
    if inline:
        raise ParameterError(
            f"{where}: {inline[0]}: give the columns in the file or inline, not both"
        )
    path = Path(file)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if path.suffix.lower() in (".nc", ".nc4", ".netcdf"):
        columns, units = _read_netcdf(path, where)
    else:
        columns = _read_csv(path, where)
    return columns, units, str(path)


def _check_units(
    kind: ChannelKind, columns: Mapping[str, Any], units: Mapping[str, str], where: str
) -> None:
    """Refuse a column whose name carries another unit than the SI one its kind takes, and a
    NetCDF ``units`` attribute that is not the SI unit."""
    for col in columns:
        if col in kind.index or col in kind.values:
            continue
        hint = _suggest(col)
        if hint is not None and (hint in kind.values or hint in kind.index):
            raise ParameterError(
                f"{where}: column {col}: only SI units are accepted "
                f"({', '.join(ACCEPTED_UNITS)}); give it as {hint}"
            )
    for col, unit in units.items():
        if col in kind.values or col in kind.index:
            want = kind.unit(col)
            if unit.strip() not in (want, "" if want == "1" else want):
                raise ParameterError(
                    f"{where}: column {col}: units {unit!r}; only SI is accepted, {want!r}"
                )


def _channel_arrays(
    kind: ChannelKind, columns: Mapping[str, Any], where: str
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """A channel's index columns and value columns as arrays, checked: every index column
    and at least one value column present, all finite, of one length (at least one row),
    and the index as its kind requires (:func:`_check_index`)."""
    for col in kind.index:
        if col not in columns:
            raise ParameterError(
                f"{where}: missing the index column {col} ({kind.name}: {kind.doc})"
            )
    index = {
        col: _column_array(where, col, columns[col], integer=(col == "cycle")) for col in kind.index
    }
    values = {c: _column_array(where, c, columns[c]) for c in kind.values if c in columns}
    if not values:
        raise ParameterError(
            f"{where}: no value column; a {kind.name} channel has one or more of "
            f"{', '.join(kind.values)}"
        )
    n = len(index[kind.index[0]])
    if n == 0:
        raise ParameterError(f"{where}: no rows")
    for col, arr in {**index, **values}.items():
        if len(arr) != n:
            raise ParameterError(f"{where}: {col}: has {len(arr)} rows, {kind.index[0]} has {n}")
    _check_index(kind, index, where)
    return index, values


def _channel_sigma(
    kind: ChannelKind, sigma_table: Any, values: Mapping[str, np.ndarray], where: str
) -> dict[str, float]:
    """The noise standard deviation of each value column [its unit] from the ``sigma``
    table: one for every value column, positive, and none for another column."""
    if not isinstance(sigma_table, Mapping):
        raise ParameterError(
            f"{where}: sigma: expected a table of the noise standard deviation of each value "
            f"column, e.g. sigma = {{ {next(iter(values))} = ... }}, got {sigma_table!r}"
        )
    sigma: dict[str, float] = {}
    for col in values:
        if col not in sigma_table:
            raise ParameterError(
                f"{where}: sigma: missing {col} (the noise standard deviation of column {col} "
                f"[{kind.unit(col)}])"
            )
    for col, s in sigma_table.items():
        if col not in values:
            hint = _suggest(col)
            extra = f"; give it as {hint}" if hint else ""
            raise ParameterError(
                f"{where}: sigma.{col}: not a value column of this channel "
                f"({', '.join(values)}){extra}"
            )
        if (
            isinstance(s, bool)
            or not isinstance(s, (int, float))
            or not (math.isfinite(s) and s > 0)
        ):
            raise ParameterError(
                f"{where}: sigma.{col}: must be a positive number [{kind.unit(col)}], got {s!r}"
            )
        sigma[col] = float(s)
    return sigma


def _check_index(kind: ChannelKind, index: Mapping[str, np.ndarray], where: str) -> None:
    if kind.name == "velocity":
        t0, t1 = index["t_start_s"], index["t_end_s"]
        bad = np.flatnonzero(~(t1 > t0))
        if bad.size:
            k = int(bad[0])
            raise ParameterError(
                f"{where}: t_end_s: row {k + 1} ends at {t1[k]:g} s, not after its start "
                f"{t0[k]:g} s"
            )
        if np.any(t0 < 0):
            k = int(np.flatnonzero(t0 < 0)[0])
            raise ParameterError(f"{where}: t_start_s: row {k + 1} is before 0 ({t0[k]:g} s)")
        return
    col = kind.index[0]
    arr = index[col]
    if np.any(arr < 0):
        k = int(np.flatnonzero(arr < 0)[0])
        raise ParameterError(f"{where}: {col}: row {k + 1} is before 0 ({arr[k]:g})")
    if arr.size > 1:
        bad = np.flatnonzero(~(np.diff(arr) > 0))
        if bad.size:
            k = int(bad[0]) + 1
            raise ParameterError(
                f"{where}: {col}: must increase; row {k + 1} ({arr[k]:g}) follows {arr[k - 1]:g}"
            )


# ---------------------------------------------------------------------------- experiments
@dataclass(frozen=True, eq=False)
class Experiment:
    """One experiment: the problem it ran (the stage, its drive and conditions), its
    duration and its measured channels.

    Attributes
    ----------
    name : str
        Its name.
    problem : Problem
        The problem as the file gives it (before any fitted value).
    duration : float
        Simulated time [s], from rest at ``t = 0``.
    channels : tuple of Channel
        The measurements.
    validate : bool
        Held back from the fit and predicted with the fitted problem.
    set_paths : tuple of str
        The dotted paths the experiment's own ``set`` changes (a free parameter may not be
        one of them: it takes one value in every experiment).
    schedule : DriveSchedule or None
        The drive's segments, when the drive changes during the experiment (each segment's
        drive is the problem's, changed as the segment says: a fitted drive field reaches
        every segment that does not set it itself).
    """

    name: str
    problem: Problem
    duration: float
    channels: tuple[Channel, ...]
    validate: bool = False
    set_paths: tuple[str, ...] = ()
    schedule: Any = None

    @property
    def n_data(self) -> int:
        return sum(c.n_data for c in self.channels)

    def times(self) -> np.ndarray:
        """The sorted distinct times at which the model's pose is needed [s]."""
        period = self.problem.period
        return np.unique(np.concatenate([c.times(period) for c in self.channels]))

    def measured(self) -> np.ndarray:
        return np.concatenate([c.measured() for c in self.channels])

    def sigmas(self) -> np.ndarray:
        return np.concatenate([c.sigmas() for c in self.channels])


@dataclass(frozen=True, eq=False)
class ExperimentSet:
    """The experiments of a file, and the common problem they are built on.

    Attributes
    ----------
    experiments : tuple of Experiment
    base : Problem
        The file's common problem (top-level ``params``/``preset``/``set``): the stage the
        fitted values are written into (``fitted.toml``).
    source : str
        The file.
    """

    experiments: tuple[Experiment, ...]
    base: Problem
    source: str = ""

    @property
    def fitted(self) -> tuple[Experiment, ...]:
        return tuple(e for e in self.experiments if not e.validate)

    @property
    def held_back(self) -> tuple[Experiment, ...]:
        return tuple(e for e in self.experiments if e.validate)


def _set_paths(table: Any, where: str) -> dict[str, Any]:
    """A ``set`` table as dotted paths: a bare name is a stage parameter (as ``--set``)."""
    if table is None:
        return {}
    if not isinstance(table, Mapping):
        raise ParameterError(f"{where}: set: expected a table of NAME = VALUE, got {table!r}")
    out: dict[str, Any] = {}
    for key, value in _flatten(table).items():
        out[key if "." in key or "[" in key else f"parameters.{key}"] = value
    return out


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{drive = {amplitude = 1}}`` (TOML's reading of ``drive.amplitude = 1`` unquoted) as
    ``{"drive.amplitude": 1}``; the friction table ``model.friction = {law = ...}`` is kept
    whole."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, Mapping) and path != "model.friction":
            out.update(_flatten(value, path + "."))
        else:
            out[path] = value
    return out


def problem_with(problem: Problem, values: Mapping[str, Any], where: str) -> Problem:
    """``problem.with_values(values)``, its error prefixed with ``where``."""
    if not values:
        return problem
    try:
        return problem.with_values(dict(values))
    except ParameterError as exc:
        raise ParameterError(f"{where}: set: {exc}") from None


def _base_problem(data: Mapping[str, Any], where: str, base_dir: Path | None) -> Problem:
    preset = data.get("preset")
    if preset is not None and not isinstance(preset, str):
        raise ParameterError(f"{where}: preset: expected a preset name, got {preset!r}")
    if "params" in data:
        file = data["params"]
        if not isinstance(file, str):
            raise ParameterError(f"{where}: params: expected a problem file name, got {file!r}")
        path = Path(file)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        try:
            problem, _ = load_problem(path, preset=preset)
        except ParameterError as exc:
            raise ParameterError(f"{where}: params: {exc}") from None
        return problem
    try:
        return Problem.from_preset(preset or "thesis")
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None


def parse_experiments(
    data: Mapping[str, Any], *, base_dir: str | Path | None = None, source: str = "experiments"
) -> ExperimentSet:
    """The experiments of a parsed experiment file (see the module docstring).

    Raises
    ------
    ParameterError
        One line naming the experiment, the channel and the field.
    """
    base_dir = Path(base_dir) if base_dir is not None else None
    if not isinstance(data, Mapping):
        raise ParameterError(f"{source}: expected a table")
    for key in data:
        if key not in _TOP_KEYS:
            raise ParameterError(
                f"{source}: {key}: unknown key; valid: {', '.join(_TOP_KEYS)} "
                "(each experiment in an [[experiment]] table)"
            )
    plugins: tuple[str, ...] = ()
    if "plugins" in data:
        from frictionstage.plugins import load

        plugins = load(data["plugins"], base_dir, source=f"{source}: plugins")
    base = _with_plugins(_base_problem(data, source, base_dir), plugins)
    base = problem_with(base, _set_paths(data.get("set"), source), source)
    tables = data.get("experiment")
    if not isinstance(tables, list) or not tables:
        raise ParameterError(
            f"{source}: no experiment; give one or more [[experiment]] tables, each with its "
            "[[experiment.channel]] tables"
        )
    experiments: list[Experiment] = []
    names: set[str] = set()
    for i, table in enumerate(tables):
        default = f"experiment-{i + 1}"
        label = table.get("name", default) if isinstance(table, Mapping) else default
        where = f"{source}: experiment {label!r}"
        if not isinstance(table, Mapping):
            raise ParameterError(f"{where}: expected a table")
        for key in table:
            if key not in _EXPERIMENT_KEYS:
                raise ParameterError(
                    f"{where}: {key}: unknown key; valid: {', '.join(_EXPERIMENT_KEYS)}"
                )
        name = table.get("name", default)
        _check_name(name, where)
        if name in names:
            raise ParameterError(f"{where}: name: two experiments are called {name!r}")
        names.add(name)
        if "params" in table or "preset" in table:
            problem = _with_plugins(_base_problem(table, where, base_dir), plugins)
            problem = problem_with(problem, _set_paths(data.get("set"), source), where)
        else:
            problem = base
        own = _set_paths(table.get("set"), where)
        problem = problem_with(problem, own, where)
        validate = table.get("validate", False)
        if not isinstance(validate, bool):
            raise ParameterError(f"{where}: validate: expected true or false, got {validate!r}")
        channels = _experiment_channels(table.get("channel"), where, base_dir)
        duration, schedule = _experiment_duration(table, problem, channels, where)
        experiments.append(
            Experiment(
                name, problem, float(duration), tuple(channels), validate, tuple(own), schedule
            )
        )
    return ExperimentSet(tuple(experiments), base, source)


def _with_plugins(problem: Problem, plugins: tuple[str, ...]) -> Problem:
    """The problem with the file's plugins added to its own (recorded in the problems, so the
    workers and ``fitted.toml`` import them)."""
    if not plugins:
        return problem
    return problem.replace(plugins=tuple(dict.fromkeys((*problem.plugins, *plugins))))


def _experiment_channels(chans: Any, where: str, base_dir: Path | None) -> list[Channel]:
    """An experiment's channels from its ``[[experiment.channel]]`` tables, a repeated kind's
    default names numbered (``pose``, ``pose-2``, ...), no two of one name."""
    if not isinstance(chans, list) or not chans:
        raise ParameterError(
            f"{where}: no channel; give one or more [[experiment.channel]] tables "
            f"(kind = {' | '.join(CHANNEL_KINDS)})"
        )
    channels: list[Channel] = []
    counts: dict[str, int] = {}
    for k, ch in enumerate(chans):
        kind = ch.get("kind") if isinstance(ch, Mapping) else None
        counts[str(kind)] = counts.get(str(kind), 0) + 1
        default_ch = str(kind) if counts[str(kind)] == 1 else f"{kind}-{counts[str(kind)]}"
        ch_label = ch.get("name", default_ch) if isinstance(ch, Mapping) else k + 1
        channel = parse_channel(ch, f"{where} channel {ch_label!r}", base_dir, default_ch)
        if any(c.name == channel.name for c in channels):
            raise ParameterError(
                f"{where} channel {channel.name!r}: name: two channels are called {channel.name!r}"
            )
        channels.append(channel)
    return channels


def _experiment_duration(
    table: Mapping[str, Any], problem: Problem, channels: Sequence[Channel], where: str
) -> tuple[float | int, Any]:
    """An experiment's duration [s] and its drive schedule (or None): the schedule's length,
    else ``duration``, else the last time a channel needs; every channel within it."""
    period = problem.period
    last = max(c.last_time(period) for c in channels)
    schedule = None
    if "schedule" in table:
        from frictionstage.schedule import DriveSchedule

        if "duration" in table:
            raise ParameterError(
                f"{where}: duration: the schedule sets it; give duration or schedule"
            )
        schedule = DriveSchedule.from_list(table["schedule"], f"{where}: schedule")
        table = {**table, "duration": schedule.duration(problem)}
    duration = table.get("duration")
    if duration is None:
        duration = last
    if (
        isinstance(duration, bool)
        or not isinstance(duration, (int, float))
        or not (math.isfinite(duration) and duration > 0)
    ):
        raise ParameterError(
            f"{where}: duration: must be a positive number of seconds, got {duration!r}"
        )
    for c in channels:
        end = c.last_time(period)
        if end > duration * (1 + 1e-12):
            col = {"pose": "time_s", "steps": "cycle", "velocity": "t_end_s"}[c.kind.name]
            raise ParameterError(
                f"{where} channel {c.name!r}: {col}: reaches {end:g} s, after the "
                f"experiment's duration {duration:g} s"
            )
    return duration, schedule


def load_experiments(path: str | Path) -> ExperimentSet:
    """The experiments in a TOML file; relative file names are read from its folder.

    Raises
    ------
    ParameterError
        Naming the file, the experiment, the channel and the field.
    """
    path = Path(path)
    where = f"experiment file {str(path)!r}"
    data, _ = read_toml(path, where)
    return parse_experiments(data, base_dir=path.parent, source=where)
