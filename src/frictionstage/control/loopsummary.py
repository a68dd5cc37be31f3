"""Summaries of a closed-loop run: whether and when the true error settled in the window,
the phases, the worst error while holding, and the identification inside the loop, from
the run's typed result (:class:`~frictionstage.control.looprun.LoopRun`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from frictionstage.control.controller import PHASES
from frictionstage.control.loopsetup import Window

if TYPE_CHECKING:
    from frictionstage.control.looprun import LoopRun

__all__ = ["loop_summary"]


def _settled_from(errors: np.ndarray, window: Window) -> int | None:
    inside = np.all(np.abs(errors) <= window.as_array()[None, :], axis=1)
    if not inside[-1]:
        return None
    outside = np.nonzero(~inside)[0]
    return int(outside[-1] + 1) if len(outside) else 0


def loop_summary(run: LoopRun, hold_cycles: int = 0) -> dict:
    """Final true error [m, m, rad], whether and when it settled in the run's window and
    stayed there for ``hold_cycles`` cycles, the phases, the worst error while holding, the
    controller's fault, the identification inside the loop and the wall time [s]."""
    errors = run.records.error.values
    window = run.window
    start = _settled_from(errors, window)
    settled = start is not None and len(errors) - 1 - start >= hold_cycles
    hold = errors[start:] if start is not None else errors[-1:]
    final = errors[-1]
    phase = run.records.phase.values[:-1]
    return {
        "settled": bool(settled),
        "settle_cycles": int(start) if start is not None else None,
        "hold_cycles": int(len(errors) - 1 - start) if start is not None else 0,
        "cycles_run": int(len(errors) - 1),  # rows: the poses before each cycle and after the last
        "final_error": {
            "x_m": float(final[0]),
            "y_m": float(final[1]),
            "theta_rad": float(final[2]),
        },
        "max_error_while_holding": {
            "x_m": float(np.abs(hold[:, 0]).max()),
            "y_m": float(np.abs(hold[:, 1]).max()),
            "theta_rad": float(np.abs(hold[:, 2]).max()),
        },
        "window": {"x_m": window.x, "y_m": window.y, "theta_rad": window.theta},
        "phases": {name: int(np.count_nonzero(phase == i)) for i, name in enumerate(PHASES)},
        "fault": run.fault,
        "model_refit": run.refit_summary(),
        **run.fit_record(),
        "wall_time_s": float(run.wall_time_s),
    }
