"""The study's store: a Zarr (format 3) group that ``xarray.open_zarr`` opens, written as
cases finish.

Layout of ``STORE/``::

    zarr.json             the group, its consolidated metadata and attributes
    case/, actuator/      the dimensions' coordinates
    drive.amplitude/ ...  one coordinate per axis, on ``case``, named exactly as the axis
    x_m/ ... error/       the outputs (frictionstage.study.results.OUTPUTS, then derived)
    study.json            the study, its fingerprint, the counts and the history of runs
    study.toml            the study file as given
    report.html           the report (frictionstage.study.report)
    .frictionstage.json   the manifest of an output folder (frictionstage.outputs)

The store is created complete (every coordinate written, every output at its fill value, the
metadata consolidated) through :func:`frictionstage.outputs.output_folder`, so it appears
only once it can be opened.  Then results are written in batches: the outputs first and
``status`` last, each chunk file replaced atomically (Zarr writes a temporary file and renames
it), so a case counts as finished exactly when its status is written.  A store is opened
again only for the same study (the same :attr:`~frictionstage.study.spec.Study.fingerprint`),
and only by one writer at a time (the output folder's lock).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.outputs import (
    folder_lock,
    output_folder,
    read_manifest,
    record_files,
)
from frictionstage.params import ParameterError
from frictionstage.quantities import RENAMED
from frictionstage.study.results import (
    OUTPUTS,
    CaseStatus,
    Output,
    failure_reasons,
    resolve_derived,
)
from frictionstage.study.spec import Study

__all__ = [
    "StudyStore",
    "Damage",
    "describe_damage",
    "STUDY_JSON",
    "STUDY_FILE",
    "REPORT_FILE",
    "COMMAND",
    "read_study_json",
    "store_outputs",
]

STUDY_JSON = "study.json"
STUDY_FILE = "study.toml"
REPORT_FILE = "report.html"
#: The command recorded in the manifest and the lock.
COMMAND = "study"
#: Cases per chunk along ``case`` (at most).
CHUNK_CASES = 16384
#: Text outputs (``error``) are stored as variable-length UTF-8 bytes marked with
#: ``_Encoding = "utf-8"``: a message is kept in full, however long, an empty one costs
#: nothing, and xarray decodes them to Python strings (object arrays, which every xarray
#: operation takes; Zarr's own string type reads back as NumPy's StringDType, which
#: ``Dataset.where`` cannot fill with NaN).
TEXT_ENCODING = "utf-8"
#: Cases per chunk of the ``error`` variable.
ERROR_CHUNK_CASES = 2048
#: The history of runs kept in study.json.
MAX_RUNS_KEPT = 50
_TMP_PREFIX = ".frictionstage-tmp-"


def _version() -> str:
    from frictionstage import __version__

    return __version__


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _zarr():
    try:
        import zarr
    except ImportError:  # pragma: no cover - a dependency of the package
        raise ParameterError("the study store needs zarr: pip install 'zarr>=3'") from None
    return zarr


@contextlib.contextmanager
def _quiet_zarr() -> Iterator[None]:
    # Consolidated metadata is not (yet) part of the Zarr 3 specification; zarr says so on
    # every write.  xarray reads it, and it is what makes open_zarr fast and warning-free.
    # Variable-length bytes (the error text) have no Zarr 3 specification yet either (zarr warns
    # when it writes them; reading them is silent).
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Cc]onsolidated metadata.*")
        warnings.filterwarnings("ignore", message=".*does not have a Zarr V3 specification.*")
        yield


def read_study_json(store: str | Path) -> dict[str, Any] | None:
    """The store's ``study.json``, or None if it has none (or a broken one)."""
    try:
        with open(Path(store) / STUDY_JSON, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("tool") == "frictionstage" else None


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.parent / f"{_TMP_PREFIX}{os.getpid()}-{path.name}"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, default=_json_default)
        fh.write("\n")
    os.replace(tmp, path)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, set)):
        return list(value)
    raise TypeError(f"not JSON: {type(value).__name__}")


def store_outputs(study: Study) -> tuple[Output, ...]:
    """The outputs a store of ``study`` holds: :data:`OUTPUTS` and the derived ones."""
    derived = tuple(resolve_derived(ref).output() for ref in study.derived)
    return (*OUTPUTS[:-3], *derived, *OUTPUTS[-3:])


def _differences(old: dict[str, Any], new: dict[str, Any]) -> str:
    names = {
        "problem": "the base problem",
        "sampling": "the sampling",
        "n": "the number of cases",
        "seed": "the seed",
        "duration": "the duration",
        "groups": "the axes",
        "derived": "the derived outputs",
        "sample_interval_explicit": "the sampling of the runs",
        "format": "the store format",
    }
    diff = []
    for k in names:
        if old.get(k) == new.get(k):
            continue
        if k == "problem" and isinstance(old.get(k), dict) and isinstance(new.get(k), dict):
            paths = _changed_paths(old[k], new[k])
            shown = ", ".join(paths[:4]) + (", ..." if len(paths) > 4 else "")
            diff.append(f"the base problem ({shown})" if paths else names[k])
        else:
            diff.append(names.get(k, k))
    return ", ".join(diff) or "its fingerprint"


def _content_changes(old: dict, new: dict) -> list[str]:
    """The files whose samples changed, when that is all that differs between two
    canonical studies (a waveform edited in place): the paths of their content hashes.
    Empty when they are the same study, or differ in anything else."""
    if old == new:
        return []
    paths = _changed_paths(old, new)
    if not paths or not all(p.endswith("(its samples)") for p in paths):
        return []
    return [re.sub(r"^problem\.", "the base problem's ", p) for p in paths]


def _changed_paths(old: Any, new: Any, prefix: str = "") -> list[str]:
    """The dotted paths at which two nested mappings differ (``drive.sha256``: a sampled
    drive's waveform holds other samples)."""
    if not (isinstance(old, dict) and isinstance(new, dict)):
        return [prefix or "(all)"] if old != new else []
    out: list[str] = []
    for key in sorted(set(old) | set(new), key=str):
        path = f"{prefix}.{key}" if prefix else str(key)
        if key not in old or key not in new:
            out.append(path)
        else:
            out.extend(_changed_paths(old[key], new[key], path))
    return [(p[: -len("sha256")] + "waveform (its samples)" if p.endswith("drive.sha256") else p)
            for p in out]  # fmt: skip


class StudyStore:
    """A study's store, open for writing (see the module docstring).

    Use :meth:`open` (creates the store or reopens the same study's), then hold
    :meth:`locked` while writing.
    """

    def __init__(self, path: Path, study: Study, *, created: bool) -> None:
        self.path = path
        self.study = study
        self.created = created
        #: The files whose content changed since the store was written (see
        #: :meth:`restart_for_content`).
        self.content_changed: list[str] = []
        self.outputs = store_outputs(study)
        zarr = _zarr()
        try:
            with _quiet_zarr():
                self._group = zarr.open_group(str(path), mode="r+", zarr_format=3)
                self._arrays = _output_arrays(self._group, [o.name for o in self.outputs], path)
                names = ("case", "actuator", *study.axis_names)
                self._coords = {name: self._group[name] for name in names}
        except Exception as exc:  # unreadable or missing metadata: named, never a traceback
            raise ParameterError(
                f"--out {str(path)!r}: the study store is damaged (its Zarr metadata cannot be "
                f"read: {_one_line(exc)}); delete it to start again"
            ) from None
        self._info = read_study_json(path) or {}
        self._chunk = int(self._arrays["status"].chunks[0])

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, out: str | Path, study: Study, *, flag: str = "--out") -> StudyStore:
        """The store at ``out`` for ``study``: created if ``out`` is missing or an empty
        folder, reopened if it holds the same study.

        Raises
        ------
        ParameterError
            One line naming ``flag``: ``out`` holds another study, is not a study store, is
            damaged, or cannot be written.
        """
        path = Path(out)
        label = f"{flag} {str(out)!r}"
        if path.is_dir() and any(path.iterdir()):
            changed = cls._check_existing(path, study, label)
            store = cls(Path(os.path.realpath(path)), study, created=False)
            store.content_changed = changed
            return store
        if path.exists() and not path.is_dir():
            raise ParameterError(f"{label}: exists and is not a folder")
        with output_folder(out, command=COMMAND, flag=flag) as tmp:
            _initialise(tmp, study)
        return cls(Path(os.path.realpath(path)), study, created=True)

    @staticmethod
    def _check_existing(path: Path, study: Study, label: str) -> list[str]:
        """Refuse a folder that is not this study's store; returns the files whose content
        changed since the store was written (empty: the same study)."""
        manifest = read_manifest(path)
        info = read_study_json(path)
        if manifest is None or manifest.get("command") != COMMAND or info is None:
            raise ParameterError(
                f"{label}: is not empty and not a frictionstage study store (no "
                f"{STUDY_JSON}); give a new or empty folder"
            )
        changed = _content_changes(info.get("study", {}), study.canonical())
        if changed:
            return changed
        if info.get("fingerprint") != study.fingerprint:
            made = info.get("study_file") or "another study file"
            raise ParameterError(
                f"{label}: holds a different study (it differs in "
                f"{_differences(info.get('study', {}), study.canonical())}; the store was made "
                f"from {made!r}); give another --out, or delete the store to start again"
            )
        if not (path / "zarr.json").is_file() or not (path / "status").is_dir():
            raise ParameterError(
                f"{label}: the study store is damaged (its Zarr metadata is missing); delete "
                "it to start again"
            )
        return []

    def restart_for_content(self) -> int:
        """After the content of a file the study names changed (:attr:`content_changed`):
        every case is pending again and ``study.json`` describes the study as it is now, so
        the run computes them all again.  Returns the cases set back to pending."""
        status = self._arrays["status"]
        n = 0
        with _quiet_zarr():
            for start, stop in self.iter_chunks():
                n += int(np.count_nonzero(self.statuses(start, stop) >= 0))
                status[start:stop] = np.full(stop - start, CaseStatus.PENDING, np.int8)
            self._group.attrs["fingerprint"] = self.study.fingerprint
        self.write_info(fingerprint=self.study.fingerprint, study=self.study.canonical())
        return n

    @contextlib.contextmanager
    def locked(self) -> Iterator[StudyStore]:
        """Hold the store's lock (a second writer fails at once) and clean our debris."""
        with folder_lock(self.path, command=COMMAND):
            self._remove_debris()
            yield self

    def _remove_debris(self) -> None:
        """Temporary files of writes that an interrupt or a kill cut short."""
        for root, _dirs, names in os.walk(self.path):
            for name in names:
                if name.endswith(".partial") or name.startswith(_TMP_PREFIX):
                    with contextlib.suppress(OSError):
                        os.unlink(os.path.join(root, name))

    # ------------------------------------------------------------------ reading
    @property
    def n_cases(self) -> int:
        return self.study.n_cases

    def statuses(self, start: int, stop: int) -> np.ndarray:
        return np.asarray(self._arrays["status"][start:stop])

    def iter_chunks(self) -> Iterator[tuple[int, int]]:
        n = self.n_cases
        for start in range(0, n, self._chunk):
            yield start, min(n, start + self._chunk)

    def counts(self) -> dict[str, int]:
        """Cases by state: ``ok``, ``failed`` and ``pending`` (one pass over ``status``)."""
        ok = failed = 0
        for start, stop in self.iter_chunks():
            s = self.statuses(start, stop)
            ok += int(np.count_nonzero(s == CaseStatus.OK))
            failed += int(np.count_nonzero(s > 0))
        return {"ok": ok, "failed": failed, "pending": self.n_cases - ok - failed}

    def failure_reasons(self) -> list[tuple[str, int]]:
        """Why cases failed: the distinct first lines of the failed cases' messages with
        their counts, the most frequent first (:func:`~frictionstage.study.results.
        failure_reasons`)."""
        errors: list[str] = []
        arr = self._arrays["error"]
        for start, stop in self.iter_chunks():
            bad = np.flatnonzero(self.statuses(start, stop) > 0)
            if bad.size:
                with _quiet_zarr():
                    values = arr.oindex[start + bad]
                errors.extend(_text(v) for v in values)
        return failure_reasons(errors)

    def iter_todo(self, *, retry_failed: bool = False) -> Iterator[int]:
        """The cases still to compute, in order, read chunk by chunk (pending ones, and the
        failed ones with ``retry_failed``)."""
        for start, stop in self.iter_chunks():
            s = self.statuses(start, stop)
            todo = (s == CaseStatus.PENDING) | ((s > 0) if retry_failed else False)
            for i in np.flatnonzero(todo):
                yield start + int(i)

    # ------------------------------------------------------------------ checking
    def check(self) -> list[Damage]:
        """Read back every chunk a finished case depends on: every chunk of ``status`` and
        of the coordinates, and every output chunk that holds a finished case.  A chunk
        file the output folder's manifest lists but that is gone is damage too (Zarr leaves
        out chunks that hold only fill values, so an absent file alone is not).

        Returns
        -------
        list of Damage
            What cannot be read, array by array (empty for a sound store).
        """
        damage: list[Damage] = []
        manifest = read_manifest(self.path) or {}
        self._listed = set(manifest.get("files") or ())
        status = self._arrays["status"]
        finished = np.zeros(self.n_cases, dtype=bool)
        with _quiet_zarr():
            for start, stop in _chunk_ranges(status, self.n_cases):
                problem = self._read_chunk("status", status, start, stop, needed=False)
                if problem is not None:
                    damage.append(Damage("status", start, stop, problem))
                    finished[start:stop] = True  # unknown: as if finished, to be recomputed
                else:
                    finished[start:stop] = np.asarray(status[start:stop]) >= 0
            for name, arr in (*self._arrays.items(), *self._coords.items()):
                if name == "status":
                    continue
                coordinate = name in self._coords
                if name == "actuator":
                    ranges: list[tuple[int, int]] = [(0, int(arr.shape[0]))]
                else:
                    ranges = _chunk_ranges(arr, self.n_cases)
                for start, stop in ranges:
                    needed = coordinate or bool(finished[start:stop].any())
                    if not needed:
                        continue
                    problem = self._read_chunk(name, arr, start, stop, needed=True)
                    if problem is not None:
                        damage.append(Damage(name, start, stop, problem))
        return damage

    def _read_chunk(self, name: str, arr: Any, start: int, stop: int, *, needed: bool) -> Any:
        """Why the chunk of ``arr`` holding cases ``start..stop-1`` cannot be read, or None."""
        size = int(arr.chunks[0])
        index = (start // size,) + (0,) * (len(arr.shape) - 1)
        rel = f"{name}/{arr.metadata.encode_chunk_key(index)}"
        if needed and rel in self._listed and not (self.path / rel).is_file():
            return "its chunk file is missing"
        try:
            np.asarray(arr[start:stop])
        except Exception as exc:  # a codec's or a reader's error: the chunk is damaged
            return _one_line(exc)
        return None

    def repair(self, damage: list[Damage]) -> int:
        """Make every damaged chunk readable again and its finished cases pending, so that
        the run computes them again (coordinates are written again from the study).

        Returns
        -------
        int
            The cases set back to pending.
        """
        pending = np.zeros(self.n_cases, dtype=bool)
        status = self._arrays["status"]
        with _quiet_zarr():
            for d in damage:  # status first: the others' cases are marked in it
                if d.array == "status":
                    status[d.start : d.stop] = np.full(
                        d.stop - d.start, CaseStatus.PENDING, np.int8
                    )
                    pending[d.start : d.stop] = True
            for d in damage:
                if d.array == "status":
                    continue
                if d.array in self._coords:
                    self._write_coordinates(d.array, d.start, d.stop)
                    continue
                arr = self._arrays[d.array]
                out = next(o for o in self.outputs if o.name == d.array)
                shape = (d.stop - d.start, *arr.shape[1:])
                fill = _store_fill(out)
                arr[d.start : d.stop] = np.full(
                    shape, fill, dtype=object if out.kind == "str" else arr.dtype
                )
                was = np.asarray(status[d.start : d.stop]) >= 0
                pending[d.start : d.stop] |= was
                status[d.start : d.stop] = np.full(d.stop - d.start, CaseStatus.PENDING, np.int8)
        return int(np.count_nonzero(pending))

    def _write_coordinates(self, name: str, start: int, stop: int) -> None:
        arr = self._coords[name]
        if name == "actuator":
            arr[:] = np.arange(1, int(arr.shape[0]) + 1)
        elif name == "case":
            arr[start:stop] = np.arange(start, stop)
        else:
            values = self.study.coordinates(start, stop)[name]
            arr[start:stop] = np.asarray(values, dtype=arr.dtype)

    # ------------------------------------------------------------------ writing
    def write(self, results: list[dict[str, Any]]) -> None:
        """Write finished cases (dicts with ``index`` and outputs); ``status`` goes last, so a
        case is finished in the store only once everything else of it is written."""
        if not results:
            return
        results = sorted(results, key=lambda r: r["index"])
        idx = np.fromiter((r["index"] for r in results), dtype=np.int64, count=len(results))
        if len(np.unique(idx)) != len(idx):
            last = {r["index"]: r for r in results}
            results = [last[i] for i in sorted(last)]
            idx = np.asarray(sorted(last), dtype=np.int64)
        n_act = self.study.n_actuators
        contiguous = bool(idx[-1] - idx[0] == len(idx) - 1)
        where = slice(int(idx[0]), int(idx[-1]) + 1) if contiguous else idx
        with _quiet_zarr():
            for out in self.outputs:
                if out.name == "status":
                    continue
                self._set(out.name, where, _column(out, results, n_act), contiguous)
            self._set(
                "status",
                where,
                np.asarray([r["status"] for r in results], dtype=np.int8),
                contiguous,
            )

    def _set(self, name: str, where: Any, values: np.ndarray, contiguous: bool) -> None:
        arr = self._arrays[name]
        if contiguous:
            arr[where] = values
        elif values.ndim == 2:
            arr.oindex[where, :] = values
        else:
            arr.oindex[where] = values

    def write_info(self, **fields: Any) -> dict[str, Any]:
        """Update ``study.json`` (atomically) with ``fields``; returns its content."""
        self._info.update(fields)
        runs = self._info.get("runs")
        if isinstance(runs, list) and len(runs) > MAX_RUNS_KEPT:
            self._info["runs"] = runs[-MAX_RUNS_KEPT:]
        _write_json(self.path / STUDY_JSON, self._info)
        return dict(self._info)

    @property
    def info(self) -> dict[str, Any]:
        return dict(self._info)

    def record_files(self) -> None:
        """Bring the output folder's manifest up to date with the store's files."""
        record_files(self.path, COMMAND)


@dataclass(frozen=True)
class Damage:
    """A chunk of a store that cannot be read back (see :meth:`StudyStore.check`).

    Attributes
    ----------
    array : str
        The array (an output, ``status`` or a coordinate).
    start, stop : int
        The cases the chunk holds, ``start..stop-1``.
    reason : str
        Why it cannot be read.
    """

    array: str
    start: int
    stop: int
    reason: str

    def __str__(self) -> str:
        return f"{self.array} (cases {self.start}-{self.stop - 1}: {self.reason})"


def _output_arrays(group: Any, names: list[str], path: Path) -> dict[str, Any]:
    """The arrays of the outputs ``names`` in ``group``, by name; in a store of an earlier
    version, an output's array under its old name (:data:`~frictionstage.quantities.
    RENAMED`), with one deprecation warning naming them.  A missing array raises (the
    caller says the store is damaged)."""
    old_of = {new: old for old, new in RENAMED.items()}
    found = {}
    for n in names:
        old = old_of.get(n)
        found[n] = old if old is not None and n not in group and old in group else n
    old = [f"{k!r} as {v!r}" for k, v in found.items() if k != v]
    if old:
        warnings.warn(
            f"frictionstage.study: the store {str(path)!r} (written by an earlier version) "
            f"names outputs by their deprecated names ({', '.join(old)}); they are still read "
            "and written under those names",
            DeprecationWarning,
            stacklevel=4,
        )
    return {n: group[k] for n, k in found.items()}


def describe_damage(damage: list[Damage], most: int = 3) -> str:
    """The damaged chunks in one line (the first ``most``, then how many more)."""
    text = "; ".join(str(d) for d in damage[:most])
    if len(damage) > most:
        text += f"; and {len(damage) - most} more"
    return text


def _chunk_ranges(arr: Any, n: int) -> list[tuple[int, int]]:
    size = int(arr.chunks[0])
    return [(start, min(n, start + size)) for start in range(0, n, size)]


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."


def _column(out: Output, results: list[dict[str, Any]], n_act: int) -> np.ndarray:
    fill = out.fill
    if out.per_actuator:
        rows = []
        for r in results:
            v = list(r.get(out.name) or [])
            rows.append((v + [fill] * n_act)[:n_act] if v else [fill] * n_act)
        return np.asarray(rows, dtype=np.int64 if out.kind == "int" else float)
    vals = [r.get(out.name, fill) for r in results]
    if out.kind == "float":
        return np.asarray([fill if v is None else v for v in vals], dtype=float)
    if out.kind == "int":
        dtype = np.int8 if out.name in ("status", "attempts") else np.int64
        return np.asarray(vals, dtype=dtype)
    return np.asarray([str(v).encode(TEXT_ENCODING) for v in vals], dtype=object)


def _text_dtype() -> Any:
    from zarr.dtype import VariableLengthBytes

    return VariableLengthBytes()


def _store_fill(out: Output) -> Any:
    """An output's fill value as its array holds it (text: empty bytes)."""
    return b"" if out.kind == "str" else out.fill


# ---------------------------------------------------------------------------- creation
def _text(value: Any) -> str:
    return value.decode(TEXT_ENCODING) if isinstance(value, bytes) else str(value)


def _chunk_size(n: int) -> int:
    return max(1, min(n, CHUNK_CASES))


def _status_attrs() -> dict[str, Any]:
    codes = list(CaseStatus)
    return {
        "long_name": "status of the case",
        "flag_values": [int(c) for c in codes],
        "flag_meanings": " ".join(c.name.lower() for c in codes),
        "description": "; ".join(f"{int(c)} {c.name.lower()}: {c.message}" for c in codes),
    }


def _initialise(folder: Path, study: Study) -> None:
    """Write the complete empty store of ``study`` into ``folder``."""
    zarr = _zarr()
    n = study.n_cases
    n_act = study.n_actuators
    chunk = _chunk_size(n)
    axis_names = list(study.axis_names)
    coord_attr = " ".join(axis_names)
    with _quiet_zarr():
        group = zarr.open_group(str(folder), mode="w", zarr_format=3)
        group.attrs.update(
            {
                "title": study.title or "frictionstage study",
                "tool": f"frictionstage {_version()}",
                "fingerprint": study.fingerprint,
                "sampling": study.sampling,
                "axes": axis_names,
                "created": _now(),
            }
        )
        case = group.create_array(
            "case", shape=(n,), chunks=(chunk,), dtype="int64", dimension_names=("case",),
            attributes={"long_name": "case number"},
        )  # fmt: skip
        act = group.create_array(
            "actuator", shape=(n_act,), chunks=(n_act,), dtype="int64",
            dimension_names=("actuator",), attributes={"long_name": "actuator number"},
        )  # fmt: skip
        act[:] = np.arange(1, n_act + 1)
        units = _axis_units(study)
        coords = {}
        for axis in study.axes:
            attrs = {"long_name": f"varied {axis.path}"}
            if units.get(axis.name):
                attrs["units"] = units[axis.name]
            dtype = "float64"
            if not axis.numeric:
                dtype = f"<U{max(1, max(len(str(v)) for v in axis.coordinates_at(slice(None))))}"
            coords[axis.name] = group.create_array(
                axis.name, shape=(n,), chunks=(chunk,), dtype=dtype, dimension_names=("case",),
                attributes=attrs,
            )  # fmt: skip
        for out in store_outputs(study):
            attrs: dict[str, Any] = {"long_name": out.long_name}
            if out.units:
                attrs["units"] = out.units
            if out.name == "status":
                attrs.update(_status_attrs())
            if coord_attr:
                attrs["coordinates"] = coord_attr
            dtype = {"float": "float64", "int": "int64"}.get(out.kind) or _text_dtype()
            if out.name in ("status", "attempts"):
                dtype = "int8"
            shape, chunks, dims = (n,), (chunk,), ("case",)
            if out.kind == "str":
                chunks = (max(1, min(n, ERROR_CHUNK_CASES)),)
                attrs["_Encoding"] = TEXT_ENCODING
            if out.per_actuator:
                shape, chunks, dims = (n, n_act), (chunk, n_act), ("case", "actuator")
            group.create_array(
                out.name, shape=shape, chunks=chunks, dtype=dtype, fill_value=_store_fill(out),
                dimension_names=dims, attributes=attrs,
            )  # fmt: skip
        for start in range(0, n, chunk):
            stop = min(n, start + chunk)
            case[start:stop] = np.arange(start, stop)
            for name, values in study.coordinates(start, stop).items():
                coords[name][start:stop] = np.asarray(values, dtype=coords[name].dtype)
        zarr.consolidate_metadata(str(folder))
    (folder / STUDY_FILE).write_text(study.source_text or "", encoding="utf-8")
    info = {
        "tool": "frictionstage",
        "version": _version(),
        "format": 1,
        "title": study.title,
        "fingerprint": study.fingerprint,
        "study_file": study.source_path,
        "study": study.canonical(),
        "axes": list(study.axis_names),
        "sampling": study.sampling,
        "cases_total": n,
        "cases_ok": 0,
        "cases_failed": 0,
        "cases_pending": n,
        "cases_computed_this_run": 0,
        "cases_reused": 0,
        "cases_failed_this_run": 0,
        "state": "created",
        "created": _now(),
        "outputs": {
            o.name: {"units": o.units, "long_name": o.long_name} for o in store_outputs(study)
        },
        "status_codes": {int(c): c.message for c in CaseStatus},
        "runs": [],
    }
    _write_json(folder / STUDY_JSON, info)


def _axis_units(study: Study) -> dict[str, str]:
    from frictionstage.params import StageParameters

    units = {f"parameters.{k}": d["unit"] for k, d in StageParameters.describe().items()}
    units["duration"] = "s"
    units.update({"drive.amplitude": "V", "drive.frequency": "Hz", "drive.directions_deg": "deg"})

    def unit(path: str) -> str:
        # a schedule's segment: its duration in s, its cycles in 1, its drive's fields as
        # the drive's own
        m = re.match(r"^schedule\[\d+\]\.(.+)$", path)
        if m is None:
            return units.get(path, "")
        key = m.group(1)
        if key == "duration":
            return "s"
        if key == "cycles":
            return "1"
        return units.get(re.sub(r"\[\d+\]$", "", key), "")

    return {a.name: unit(a.path) for a in study.axes}
