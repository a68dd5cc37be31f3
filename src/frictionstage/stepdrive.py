"""Changing a :class:`~frictionstage.stepping.Stepper`'s drive between calls: a new drive of
the same kind (:meth:`~frictionstage.stepping.Stepper.set_drive`), or the fast path of a
per-cycle controller that sets an elliptical drive's directions and amplitudes without
building a drive object (:meth:`~frictionstage.stepping.Stepper.set_elliptical`); either
restarts the integrator at the end of the last call, unless the voltages are unchanged.
``Stepper`` inherits :class:`StepperDrive`; the manual documents its methods with the
stepper's.
"""

from __future__ import annotations

import inspect
import sys
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np

from frictionstage.drive import STEERABLE, DriveSignal, _lateral_basis, update_elliptical
from frictionstage.drivebase import _hd_offset
from frictionstage.engine import integrate, kernels
from frictionstage.engine.cachekeys import named_copy, prune_stale, sources_hash
from frictionstage.engine.core import drive_data
from frictionstage.engine.integrate import (
    LI_DENSE_VALID,
    LI_FREE_VALID,
    LI_NEXT_SAMPLE,
    LI_RHS_STALE,
    LI_SCAN_AHEAD,
    LS_H,
    LS_T,
    make_workspace,
)
from frictionstage.engine.jitcache import cached_njit
from frictionstage.engine.kernels import AT_F1, AT_F2, AT_F3, AT_I1, TABLE_COLUMNS, table_row
from frictionstage.params import ParameterError
from frictionstage.stepreadout import _NO_EVENTS

__all__ = ["StepperDrive"]

#: The rows of :func:`_steer`'s table: the arrays of :func:`update_elliptical` after the
#: values (``last`` to ``dp``, then ``h_sin``, ``h_cos``), the stepper's state, end and loop
#: scalars, then a row holding the drive data's offset.
_STEER_ROWS = 14


def _vector(values, n: int, kept: np.ndarray) -> np.ndarray:
    """``values`` as a C-contiguous vector of floats: a controller's tuple of ``n`` numbers
    copied into the vector ``kept`` (no array made), anything else converted (raises
    TypeError or ValueError for what is not numbers)."""
    if type(values) is tuple and len(values) == n:
        try:
            kept[:] = values
            return kept
        except (TypeError, ValueError):
            pass  # nested, say: converted as any other value
    v = np.ascontiguousarray(values, dtype=np.float64)
    return v if v.ndim == 1 else v.reshape(-1)


def _steer(th, amp, t, table):  # pragma: no cover - compiled (by _steer_compiled)
    """:func:`update_elliptical` on the arrays of ``table`` and, when the values change,
    the restart of :meth:`StepperDrive._restart` at the time ``t``: a per-cycle controller's
    ``set_elliptical`` in one compiled call of four arguments (its fourteen arrays would
    cost some 80 ns each to pass).  Returns :func:`update_elliptical`'s result."""
    changed = update_elliptical(
        th, amp, AT_F2(table, 0), AT_F2(table, 1), AT_F1(table, 2), AT_F1(table, 3),
        AT_F1(table, 4), AT_F1(table, 5), table[_STEER_ROWS * TABLE_COLUMNS],
        AT_F3(table, 6), AT_F3(table, 7),
    )  # fmt: skip
    if changed <= 0:
        return changed
    y = AT_F1(table, 8)
    y_end = AT_F1(table, 9)
    mode = AT_I1(table, 10)
    mode_end = AT_I1(table, 11)
    ls_f = AT_F1(table, 12)
    ls_i = AT_I1(table, 13)
    for k in range(y.shape[0]):
        y[k] = y_end[k]
    for j in range(mode.shape[0]):
        mode[j] = mode_end[j]
    ls_f[LS_T] = t
    ls_i[LI_DENSE_VALID] = 0
    if ls_i[LI_FREE_VALID] != 0:
        ls_i[LI_SCAN_AHEAD] = 0
        ls_i[LI_FREE_VALID] = 0
    ls_i[LI_RHS_STALE] = 1
    return changed


def _steer_name() -> str | None:
    """The name :func:`_steer` is compiled and cached under: with a hash of every file
    compiled into it (this module, :func:`update_elliptical`'s, the table's intrinsics' and
    the loop's slots'), as the engine names its functions, since numba keys a cache entry by
    the time stamp of the function's own file only (None: a file is not on disk)."""
    files = [inspect.getsourcefile(m) for m in (sys.modules[__name__], integrate, kernels)]
    files.append(inspect.getsourcefile(update_elliptical.py_func))
    digest = sources_hash(files)
    return None if digest is None else f"_steer__steer__{digest}"


_STEER_COMPILED: dict[str, Any] = {}


def _steer_compiled() -> Any:
    """:func:`_steer` as a numba dispatcher, cached on disk under :func:`_steer_name` (the
    entries of older sources removed), made once per process."""
    fn = _STEER_COMPILED.get("fn")
    if fn is not None:
        return fn
    name = _steer_name()
    if name is None:
        fn = numba.njit(_steer)
    else:
        fn = cached_njit(named_copy(_steer, name, sys.modules[__name__]))
        digest = name.rsplit("__", 1)[1]
        folder = getattr(getattr(fn, "_cache", None), "cache_path", None)
        prune_stale("steer", digest, folder, ["_steer"], [sys.modules[__name__]])
    _STEER_COMPILED["fn"] = fn
    return fn


class StepperDrive:
    """The drive of a :class:`~frictionstage.stepping.Stepper`, changed between calls (mixed
    into it; not used on its own).  It changes the stepper's problem, drive data, workspace
    and loop configuration (``_scan_grid`` and ``_loop_config`` are the stepper's), and
    restarts its integrator."""

    @property
    def drive(self) -> DriveSignal:
        """The current drive."""
        self._sync_drive()
        return self._problem.drive  # type: ignore[return-value]

    def set_drive(self, drive: DriveSignal) -> None:
        """Use ``drive`` from :attr:`time` on (the same kind of drive, for the same number
        of actuators; the integrator restarts there unless the voltages are unchanged)."""
        if not isinstance(drive, DriveSignal):
            raise ParameterError(f"drive: expected a DriveSignal, got {type(drive).__name__}")
        self._sync_drive()
        params = self._problem.parameters
        comp = drive.compiled(params)
        if comp.kernel is not self._comp.kernel or (comp.harmonic is None) != (
            self._comp.harmonic is None
        ):
            raise ParameterError(
                f"drive: a stepper built for a {self.drive.kind!r} drive cannot switch to a "
                f"{drive.kind!r} drive; make a new Stepper from the state"
            )
        self._problem.model.check(params, drive)
        self._problem = self._problem.replace(drive=drive)
        self._period = drive.period
        self._tau_min = None
        self._basis = None
        self._last_elliptical = None
        data = drive_data(comp)
        same_shape = data.shape == self._DP.shape
        if same_shape and np.array_equal(data, self._DP):
            self._comp = comp
            return
        self._comp = comp
        if comp.harmonic is not None and (
            comp.harmonic.sin_amplitude.shape != self._ws.ff.h_sin.shape
        ):
            starts = self._ws.ev.starts
            next_sample = int(self._ws.ls_i[LI_NEXT_SAMPLE])  # samples go on on their grid
            self._ws = make_workspace(self.layout.n_total, self.layout.n_actuators, comp.harmonic)
            self._ws.ev.starts[...] = starts
            self._ws.ls_i[LI_NEXT_SAMPLE] = next_sample
            self._restore_loop_scalars()
        elif comp.harmonic is not None:
            self._ws.ff.h_sin[...] = comp.harmonic.sin_amplitude
            self._ws.ff.h_cos[...] = comp.harmonic.cos_amplitude
            self._ws.ff.h_off[...] = comp.harmonic.offset
            self._ws.ff.h_w[...] = comp.harmonic.angular_frequency
        if same_shape:
            self._DP[...] = data
        else:
            self._DP = data
        self._h_max = self._problem.solver.max_step_fraction * self._period
        self._free_grid = self._scan_grid()
        self._cfg = self._loop_config(False, 0.0, 1.0)
        self._restart()

    def set_elliptical(
        self,
        directions_deg: Sequence[float] | np.ndarray,
        amplitudes: Sequence[float] | np.ndarray | float,
    ) -> None:
        """Set the directions [deg] and amplitudes [V] of an elliptical drive (the current
        drive's ellipse ratio, frequency and phase), without building a drive object: the
        fast path for a controller that changes the drive every cycle.  The same values
        again change nothing (no restart)."""
        n = self.layout.n_actuators
        try:
            # C-contiguous vectors: the compiled update is called for exactly those types
            th = _vector(directions_deg, n, self._directions)
            if type(amplitudes) is float:  # one amplitude for all: no array to make
                amp = self._one_amplitude
                amp[0] = amplitudes
            else:
                amp = _vector(amplitudes, n, self._amplitudes)
        except (TypeError, ValueError):
            raise ParameterError("directions, amplitudes: must be numbers") from None
        if th.size != n:
            raise ParameterError(f"directions: expected {n} angles, got {th.size}")
        if amp.size != n and amp.size != 1:
            raise ParameterError(f"amplitudes: expected {n} values, got {amp.size}")
        if self._basis is None:  # the first call for this drive
            drive = self._problem.drive
            drive.require(STEERABLE, "set_elliptical")
            self._basis = np.stack(_lateral_basis(self._problem.parameters))
            self._ratio = np.ascontiguousarray(drive.ellipse_ratios, dtype=np.float64)
            ph = np.radians(np.asarray(drive.phases_deg, dtype=np.float64))
            self._cph = np.cos(ph)
            self._sph = np.sin(ph)
            self._last_elliptical = np.full((2, n), np.nan)
        last = self._last_elliptical
        steer = self._steer
        stale = steer is None or steer[0] is not last or steer[1] is not self._DP
        if stale or steer[2] is not self._ws:
            steer = self._steer_call(th, amp)
        changed = steer[3](th, amp, self._t, steer[4])  # restarts the loop if changed
        if changed < 0:
            raise ParameterError("directions, amplitudes: must be finite, amplitudes >= 0")
        if changed == 0:
            return
        self._elliptical = last  # its values: read (and copied) by _sync_drive
        self._pending = _NO_EVENTS  # the rest of _restart

    def _steer_call(self, th: np.ndarray, amp: np.ndarray) -> tuple:
        """``(last, DP, workspace, _steer compiled, its table)`` for :meth:`set_elliptical`:
        the compiled function called without numba's dispatch, on a table of the arrays it
        changes (:data:`_STEER_ROWS`)."""
        ws = self._ws
        arrays = (self._last_elliptical, self._basis, self._ratio, self._cph, self._sph,
                  self._DP, ws.ff.h_sin, ws.ff.h_cos, self._y, self._y_end, self._mode,
                  self._mode_end, ws.ls_f, ws.ls_i)  # fmt: skip
        rows = [table_row(a) for a in arrays]
        rows.append([_hd_offset(self.layout.n_actuators)] + [0] * (TABLE_COLUMNS - 1))
        table = np.array(rows, dtype=np.int64).reshape(-1)
        sig = tuple(numba.typeof(a) for a in (th, amp, self._t, table))
        steer = _steer_compiled()
        steer.compile(sig)
        # the table holds the arrays' addresses: the tuple keeps them alive
        self._steer = (self._last_elliptical, self._DP, ws, steer.overloads[sig].entry_point,
                       table, arrays)  # fmt: skip
        return self._steer

    def _sync_drive(self) -> None:
        """Make the problem's drive object match what :meth:`set_elliptical` set."""
        if self._elliptical is None:
            return
        th, amp = self._elliptical[0].copy(), self._elliptical[1].copy()
        self._elliptical = None
        drive = self._problem.drive.steered(tuple(th.tolist()), tuple(amp.tolist()))  # type: ignore[union-attr]
        self._problem = self._problem.replace(drive=drive)

    def _restart(self) -> None:
        """Start the integrator afresh at :attr:`time` from the reported state (what
        :func:`_steer` does in compiled code for :meth:`set_elliptical`)."""
        self._y[...] = self._y_end
        self._mode[...] = self._mode_end
        self._ws.ls_f[LS_T] = self._t
        self._ws.ls_i[LI_DENSE_VALID] = 0
        if self._ws.ls_i[LI_FREE_VALID]:
            # a phase cut at the end of the last call ends here, its scan past that end
            # thrown away: scanning so does not pay while calls restart (set_elliptical
            # every cycle); the loop turns it on again when a phase goes on
            self._ws.ls_i[LI_SCAN_AHEAD] = 0
            self._ws.ls_i[LI_FREE_VALID] = 0
        self._pending = _NO_EVENTS
        self._ws.ls_i[LI_RHS_STALE] = 1  # the next call of the loop starts with it

    def _restore_loop_scalars(self) -> None:
        self._ws.ls_f[LS_T] = self._t
        self._ws.ls_f[LS_H] = min(1e-3 * self._period, self._h_max)
