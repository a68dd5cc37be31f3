"""Changing a :class:`~frictionstage.stepping.Stepper`'s drive between calls: a new drive of
the same kind (:meth:`~frictionstage.stepping.Stepper.set_drive`), or the fast path of a
per-cycle controller that sets an elliptical drive's directions and amplitudes without
building a drive object (:meth:`~frictionstage.stepping.Stepper.set_elliptical`); either
restarts the integrator at the end of the last call, unless the voltages are unchanged.
``Stepper`` inherits :class:`StepperDrive`; the manual documents its methods with the
stepper's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from frictionstage.drive import STEERABLE, DriveSignal, _lateral_basis, update_elliptical
from frictionstage.drivebase import _hd_offset
from frictionstage.engine.core import drive_data
from frictionstage.engine.integrate import (
    LI_DENSE_VALID,
    LI_FREE_VALID,
    LI_NEXT_SAMPLE,
    LI_RHS_STALE,
    LS_H,
    LS_T,
    make_workspace,
)
from frictionstage.params import ParameterError
from frictionstage.stepreadout import _NO_EVENTS

__all__ = ["StepperDrive"]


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
            th = np.ascontiguousarray(directions_deg, dtype=np.float64)
            if th.ndim != 1:
                th = th.reshape(-1)
            if type(amplitudes) is float:  # one amplitude for all: no array to make
                amp = self._one_amplitude
                amp[0] = amplitudes
            else:
                amp = np.ascontiguousarray(amplitudes, dtype=np.float64)
                if amp.ndim != 1:
                    amp = amp.reshape(-1)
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
        changed = steer[3](th, amp, *steer[4])
        if changed < 0:
            raise ParameterError("directions, amplitudes: must be finite, amplitudes >= 0")
        if changed == 0:
            return
        self._elliptical = last  # its values: read (and copied) by _sync_drive
        self._restart()

    def _steer_call(self, th: np.ndarray, amp: np.ndarray) -> tuple:
        """``(last, DP, workspace, update_elliptical compiled, its other arguments)`` for
        :meth:`set_elliptical`: the compiled function called without numba's dispatch,
        which would type its eleven arguments on every call."""
        ws = self._ws
        n = self.layout.n_actuators
        rest = (self._last_elliptical, self._basis, self._ratio, self._cph, self._sph,
                self._DP, _hd_offset(n), ws.ff.h_sin, ws.ff.h_cos)  # fmt: skip
        sig = tuple(numba.typeof(a) for a in (th, amp, *rest))
        update_elliptical.compile(sig)
        self._steer = (self._last_elliptical, self._DP, ws,
                       update_elliptical.overloads[sig].entry_point, rest)  # fmt: skip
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
        """Start the integrator afresh at :attr:`time` from the reported state."""
        self._y[...] = self._y_end
        self._mode[...] = self._mode_end
        self._ws.ls_f[LS_T] = self._t
        self._ws.ls_i[LI_DENSE_VALID] = 0
        self._ws.ls_i[LI_FREE_VALID] = 0
        self._pending = _NO_EVENTS
        self._ws.ls_i[LI_RHS_STALE] = 1  # the next call of the loop starts with it

    def _restore_loop_scalars(self) -> None:
        self._ws.ls_f[LS_T] = self._t
        self._ws.ls_f[LS_H] = min(1e-3 * self._period, self._h_max)
