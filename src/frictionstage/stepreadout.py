"""What a :class:`~frictionstage.stepping.Stepper` shows between its calls: the time, the
pose, the velocities, the contact state and forces, the full state, the solver's statistics
and the contact events, the read-only part of its interface (:class:`StepperReadout`, which
``Stepper`` inherits; the manual documents its members with the stepper's).
"""

from __future__ import annotations

import numpy as np

from frictionstage.engine.layout import STATS, EventKind
from frictionstage.engine.model import normal_forces, tip_heights
from frictionstage.problem import Problem

__all__ = ["StepperReadout"]

#: No contact events, as :meth:`~frictionstage.stepping.Stepper.event_arrays` gives them.
_NO_EVENTS = (np.empty(0), np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64))


class StepperReadout:
    """The read-only state of a :class:`~frictionstage.stepping.Stepper` (mixed into it; not
    used on its own).  It reads the stepper's end state (``_y_end``, ``_mode_end``), time,
    period, statistics, workspace, recorded events and start, and its drive through
    ``_sync_drive`` (:class:`~frictionstage.stepdrive.StepperDrive`)."""

    @property
    def problem(self) -> Problem:
        """The problem (with the current drive)."""
        self._sync_drive()
        return self._problem

    @property
    def time(self) -> float:
        """The time of the state [s]."""
        return self._t

    @property
    def period(self) -> float:
        """The drive period [s]."""
        return self._period

    @property
    def full_state(self) -> np.ndarray:
        """All states at :attr:`time`, with the energy quadratures (a copy)."""
        return self._y_end.copy()

    @property
    def state(self) -> np.ndarray:
        """The model's states at :attr:`time` (``6 + 10 N`` physical ones, then the model
        options' own; no quadratures), as :class:`Stepper` takes them back (a copy)."""
        return self._y_end[self.layout.physical_indices()]

    @property
    def pose(self) -> np.ndarray:
        """``(x [m], y [m], theta [rad])``."""
        return self._y_end[self.layout.pose_slice()].copy()

    @property
    def velocity(self) -> np.ndarray:
        """``(vx [m/s], vy [m/s], omega [rad/s])``."""
        return self._y_end[self.layout.velocity_slice()].copy()

    @property
    def contact(self) -> np.ndarray:
        """Contact state per actuator: 0 free, 1 slipping, 2 sticking."""
        return self._mode_end.copy()

    @property
    def contact_forces(self) -> np.ndarray:
        """Normal contact force per actuator [N]."""
        return normal_forces(
            self._y_end, self._mode_end, self._problem.parameters, self._problem.model
        )

    @property
    def tip_heights(self) -> np.ndarray:
        """Tip height above rest per actuator [m]."""
        return tip_heights(self._y_end, self._problem.parameters, self._problem.model)

    @property
    def setup_cpu_s(self) -> float:
        """CPU time [s] this stepper spent loading the compiled core from numba's disk
        cache or compiling it (0 when this process had it already)."""
        return self._setup_cpu_s

    @property
    def statistics(self) -> dict[str, int]:
        """Solver statistics so far (steps, rejected steps, right-hand side evaluations,
        events, dense outputs, free-flight phases)."""
        return {name: int(v) for name, v in zip(STATS, self._stats, strict=True)}

    @property
    def contact_starts(self) -> np.ndarray:
        """Contacts started per actuator so far."""
        return self._ws.ev.starts.copy()

    @property
    def events(self) -> list[tuple[float, int, EventKind]]:
        """Contact events so far, ``(time [s], actuator (0-based), kind)``, if recorded."""
        t, j, k = self.event_arrays()
        kinds = {int(e): e for e in EventKind}
        return [
            (ti, ji, kinds[ki])
            for ti, ji, ki in zip(t.tolist(), j.tolist(), k.tolist(), strict=True)
        ]

    def event_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The recorded contact events as arrays: times [s], actuators (0-based) and kinds
        (:class:`EventKind` values)."""
        if not self._recorded:
            return _NO_EVENTS
        if len(self._recorded) > 1:
            self._recorded = [tuple(np.concatenate(c) for c in zip(*self._recorded, strict=True))]
        return tuple(a.copy() for a in self._recorded[0])  # type: ignore[return-value]

    @property
    def start(self) -> tuple[np.ndarray, np.ndarray]:
        """The full state and contact state the stepper started from (copies)."""
        return self._start[0].copy(), self._start[1].copy()
