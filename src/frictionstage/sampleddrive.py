"""The sampled drive: a periodic waveform read from samples (a CSV file with columns
``time_s`` and ``e_<element>_<actuator>``), interpolated by a periodic spline (quintic by
default, C4; cubic on request, C2).  Registered as ``samples``; :mod:`frictionstage.drive`
re-exports it.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from frictionstage.drivebase import (  # the contract and the registry, re-exported
    CompiledDrive,
    DriveSignal,
    _array,
    _check_count,
    _check_fields,
    register_drive,
    sampled_voltages,
)
from frictionstage.driveflags import DriveFlag, setting
from frictionstage.params import ParameterError, StageParameters

__all__ = ["SampledDrive", "INTERPOLATIONS"]


INTERPOLATIONS = {"cubic": 3, "quintic": 5}


def _parse_rows(lines: list[str], start: int, header: list[str], where: str) -> np.ndarray:
    """The numbers of a CSV waveform's rows ``lines[start:]`` (blank lines skipped), shape
    (rows, columns): one pass of numpy's parser; only when it refuses, a row-by-row pass
    that names the row and column at fault (and reads quoted cells)."""
    body = [line for line in lines[start:] if line.strip()]
    width = len(header)
    if not body:
        return np.empty((0, width))
    try:
        data = np.loadtxt(body, delimiter=",", dtype=float, ndmin=2, comments=None)
    except ValueError:
        data = None
    if data is None or data.shape[1] != width:
        data = np.empty((len(body), width))
        rows = csv.reader(lines[start:])
        r = start
        k = 0
        for row in rows:
            r += 1
            if not row or not any(c.strip() for c in row):
                continue
            if len(row) != width:
                raise ParameterError(f"{where}: row {r} has {len(row)} values, the header {width}")
            for c, cell in enumerate(row):
                try:
                    data[k, c] = float(cell)
                except ValueError:
                    raise ParameterError(
                        f"{where}: row {r}, column {header[c]!r}: not a number: {cell!r}"
                    ) from None
            k += 1
    if not np.all(np.isfinite(data)):
        k, c = np.argwhere(~np.isfinite(data))[0]
        raise ParameterError(
            f"{where}: row {_line_of(lines, start, k)}, column {header[c]!r}: not finite"
        )
    return data


def _line_of(lines: list[str], start: int, k: int) -> int:
    """The 1-based line number of non-blank row ``k`` after ``lines[start - 1]``."""
    seen = -1
    for i in range(start, len(lines)):
        if lines[i].strip():
            seen += 1
            if seen == k:
                return i + 1
    return len(lines)


@register_drive
@dataclass(frozen=True, eq=False)
class SampledDrive(DriveSignal):
    """A sampled periodic waveform, interpolated by a periodic spline.

    The samples run from ``t = 0`` to ``t = T``; the last row equals the first and the
    waveform repeats with period ``T``.  Between samples it is a periodic spline through
    them: quintic (C4, error ``O(h^6)``: a sine sampled 100 times a period is reproduced to
    about 1e-9) by default, or cubic (C2).  For clipped amplifier outputs, trapezoids, burst
    drives and sawtooth stick-slip drives: sample corners finely, as any smooth interpolant
    rounds them over about one sample interval.

    Parameters
    ----------
    times : M + 1 floats
        Sample times [s], strictly increasing from 0 to the period ``T``.
    samples : array, shape (M + 1, N, 3)
        Element voltages [V] at the sample times, ``samples[m, j, i]`` for element ``i``
        of actuator ``j``; the last row equals the first.
    interpolation : {"quintic", "cubic"}
        The spline.
    source : str, optional
        The file the samples came from (reported; an absolute path when read from a file).

    Notes
    -----
    The drive is its samples: equality, hashing and :meth:`to_dict` go by their content
    (:attr:`sha256`), never by the file name, so two drives read from different files with
    the same samples are equal, and an edited file makes another drive.
    """

    kind: ClassVar[str] = "samples"
    summary: ClassVar[str] = "a sampled periodic waveform from CSV, spline-interpolated"
    extra_flags: ClassVar[tuple[DriveFlag, ...]] = (
        DriveFlag(
            "waveform", "waveform", "", "columns time_s, e_<element>_<actuator> [V], one "
            "period from t = 0 to T, the last row equal to the first", number=False,
            metavar="FILE.csv",
        ),
    )  # fmt: skip

    times: Any
    samples: Any
    interpolation: str = setting(
        "quintic", unit="", doc="the periodic spline", flag="interpolation", number=False,
        choices=("quintic", "cubic"),
    )  # fmt: skip
    source: str | None = None
    _fit: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = _array("time_s", self.times, 1)
        e = _array("samples", self.samples, 3)
        if e.shape[0] != t.shape[0] or e.shape[2] != 3:
            raise ParameterError(
                f"samples: expected shape ({t.shape[0]}, actuators, 3), got {e.shape}"
            )
        if self.interpolation not in INTERPOLATIONS:
            raise ParameterError(
                f"interpolation: must be one of {', '.join(INTERPOLATIONS)}, "
                f"got {self.interpolation!r}"
            )
        k = INTERPOLATIONS[self.interpolation]
        if t.shape[0] < k + 2:
            raise ParameterError(
                f"time_s: a periodic {self.interpolation} spline needs at least {k + 2} rows, "
                f"got {t.shape[0]}"
            )
        if t[0] != 0.0:
            raise ParameterError(f"time_s: the first sample must be at t = 0, got {t[0]}")
        steps = np.diff(t)
        if not np.all(steps > 0):
            bad = int(np.argmin(steps > 0)) + 3  # the line in a file: a header, then rows
            raise ParameterError(f"time_s: must increase strictly (row {bad})")
        scale = max(float(np.max(np.abs(e))), 1e-300)
        gap = np.abs(e[-1] - e[0])
        if np.any(gap > 1e-9 * scale):
            j, i = np.unravel_index(int(np.argmax(gap)), gap.shape)
            raise ParameterError(
                f"e_{i + 1}_{j + 1}: the last row must equal the first (the waveform is "
                f"periodic), got {e[-1, j, i]} and {e[0, j, i]}"
            )
        e = e.copy()
        e[-1] = e[0]
        t.setflags(write=False)
        e.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "samples", e)

    def at_rest(self) -> SampledDrive:
        """The waveform with every sample zero (held in memory: no source file)."""
        return dataclasses.replace(self, samples=np.zeros_like(self.samples), source=None)

    @classmethod
    def from_csv(cls, path: str | Path, interpolation: str = "quintic") -> SampledDrive:
        """Read a waveform: a header ``time_s, e_1_1, e_2_1, e_3_1, e_1_2, ...`` (element,
        actuator; any column order), then one row per sample, in volts.

        A byte-order mark at the start of the file is skipped.  Reading takes time and
        memory linear in the number of rows (a million rows in seconds).

        Raises
        ------
        ParameterError
            Naming the file and the row or column at fault.
        """
        path = Path(path)
        where = f"waveform {str(path)!r}"
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ParameterError(f"{where}: no such file") from None
        except IsADirectoryError:
            raise ParameterError(f"{where}: is a folder, not a file") from None
        except UnicodeDecodeError as exc:
            raise ParameterError(f"{where}: not UTF-8 text ({exc.reason})") from None
        except OSError as exc:
            raise ParameterError(f"{where}: cannot read ({exc.strerror})") from None
        text = text.removeprefix("\ufeff")  # a byte-order mark, as spreadsheets write
        lines = text.splitlines()
        first = next((i for i, line in enumerate(lines) if line.strip()), None)
        if first is None:
            raise ParameterError(f"{where}: empty")
        header = [h.strip() for h in next(csv.reader([lines[first]]))]
        if "time_s" not in header:
            raise ParameterError(f"{where}: no time_s column (header {header})")
        if header.count("time_s") > 1:
            raise ParameterError(f"{where}: column 'time_s' appears twice")
        channels: dict[tuple[int, int], int] = {}
        for col, name in enumerate(header):
            if name == "time_s":
                continue
            parts = name.split("_")
            if len(parts) != 3 or parts[0] != "e" or not all(p.isdigit() for p in parts[1:]):
                raise ParameterError(
                    f"{where}: column {name!r} is not time_s or e_<element>_<actuator>"
                )
            elem, act = int(parts[1]), int(parts[2])
            if not 1 <= elem <= 3 or act < 1:
                raise ParameterError(f"{where}: column {name!r}: elements are 1-3, actuators 1-N")
            if (act, elem) in channels:
                raise ParameterError(f"{where}: column {name!r} appears twice")
            channels[(act, elem)] = col
        n = max((a for a, _ in channels), default=0)
        missing = [
            f"e_{i}_{j}" for j in range(1, n + 1) for i in (1, 2, 3) if (j, i) not in channels
        ]
        if n == 0 or missing:
            raise ParameterError(f"{where}: missing columns {missing or ['e_1_1']}")
        data = _parse_rows(lines, first + 1, header, where)
        volts = np.empty((data.shape[0], n, 3))
        for (act, elem), col in channels.items():
            volts[:, act - 1, elem - 1] = data[:, col]
        try:
            return cls(data[:, header.index("time_s")], volts, interpolation, os.path.abspath(path))
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None

    def to_csv(self, path: str | Path) -> None:
        """Write the samples in the :meth:`from_csv` format."""
        n = self.n_actuators
        cols = ["time_s"] + [f"e_{i}_{j}" for j in range(1, n + 1) for i in (1, 2, 3)]
        block = np.column_stack([self.times, self.samples.reshape(len(self.times), 3 * n)])
        np.savetxt(path, block, fmt="%.17g", delimiter=",", header=",".join(cols), comments="")

    @property
    def sha256(self) -> str:
        """SHA-256 of the samples (shape, times and voltages as little-endian float64): the
        drive's content, whatever file it came from."""
        if "sha256" not in self._fit:
            digest = hashlib.sha256(repr(tuple(self.samples.shape)).encode())
            digest.update(np.ascontiguousarray(self.times, dtype="<f8").tobytes())
            digest.update(np.ascontiguousarray(self.samples, dtype="<f8").tobytes())
            self._fit["sha256"] = digest.hexdigest()
        return self._fit["sha256"]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SampledDrive):
            return NotImplemented
        return self.interpolation == other.interpolation and self.sha256 == other.sha256

    def __hash__(self) -> int:
        return hash((self.kind, self.interpolation, self.sha256))

    @property
    def n_actuators(self) -> int:
        return int(self.samples.shape[1])

    @property
    def period(self) -> float:
        return float(self.times[-1])

    def _packed(self) -> np.ndarray:
        if "data" not in self._fit:
            from scipy.interpolate import make_interp_spline

            k = INTERPOLATIONS[self.interpolation]
            n = self.n_actuators
            m = len(self.times) - 1
            y = self.samples.reshape(m + 1, 3 * n)
            spline = make_interp_spline(self.times, y, k=k, bc_type="periodic")
            bp = np.asarray(self.times, dtype=float)
            steps = np.diff(bp)
            uniform = bool(np.ptp(steps) <= 1e-12 * steps.mean())
            # [n, m, T, k + 1, uniform], the breakpoints, then the local power basis on each
            # interval, channel by channel, segment by segment, highest power first:
            # c_q = f^(k-q)(t_m) / (k-q)!.  Written in place, one derivative at a time, so
            # the memory is the packed vector and one (M, 3N) block.
            head = 5 + m + 1
            data = np.empty(head + 3 * n * m * (k + 1))
            data[:5] = (float(n), float(m), self.period, float(k + 1), float(uniform))
            data[5:head] = bp
            coefs = data[head:].reshape(3 * n, m, k + 1)
            for q in range(k + 1):
                coefs[:, :, q] = spline(bp[:-1], nu=k - q).T / math.factorial(k - q)
            self._fit["data"] = data
        return self._fit["data"]

    def compiled(self, params: StageParameters) -> CompiledDrive:
        _check_count(self, params)
        return CompiledDrive(sampled_voltages, self._packed(), None)

    def fastest_angular_frequency(self, params: StageParameters) -> float:
        """The sample rate's Nyquist frequency [rad/s]: the finest feature the spline holds."""
        return math.pi / float(np.min(np.diff(self.times)))

    def to_dict(self) -> dict[str, Any]:
        """``kind``, ``waveform`` (the file, ``"waveform.csv"`` for samples given in memory:
        :meth:`frictionstage.problem.Problem.to_toml` writes them there), ``interpolation``
        and ``sha256``, the content the file must have."""
        return {
            "kind": self.kind,
            "waveform": self.source or "waveform.csv",
            "interpolation": self.interpolation,
            "sha256": self.sha256,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: Path | None = None) -> SampledDrive:
        """The drive of :meth:`to_dict`'s mapping: a relative ``waveform`` is read from
        ``base_dir`` (the folder of the file that names it); with ``sha256`` the file must
        hold exactly those samples.

        Raises
        ------
        ParameterError
            For a missing or bad file, or one whose samples are not those recorded.
        """
        kw = _check_fields(cls, data, ("waveform", "interpolation", "sha256"))
        if "waveform" not in kw:
            raise ParameterError("waveform: missing (a CSV file of the samples)")
        if not isinstance(kw["waveform"], (str, os.PathLike)) or not str(kw["waveform"]):
            raise ParameterError(f"waveform: expected a file name, got {kw['waveform']!r}")
        path = Path(kw["waveform"])
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        drive = cls.from_csv(path, kw.get("interpolation", "quintic"))
        expected = kw.get("sha256")
        if expected is not None and expected != drive.sha256:
            raise ParameterError(
                f"waveform {str(path)!r}: holds other samples than the problem recorded "
                f"(sha256 {drive.sha256[:12]}..., recorded {str(expected)[:12]}...); the file "
                "changed since the problem was written"
            )
        return drive

    def __repr__(self) -> str:
        return (
            f"SampledDrive(actuators={self.n_actuators}, samples={len(self.times)}, "
            f"period={self.period!r}, interpolation={self.interpolation!r}, "
            f"source={self.source!r})"
        )
