"""Re-fitting the controller's model to the plant during a closed-loop run.

When a held drive shows that the model does not describe the plant at all (the controller's
fault: ten times more or less motion than predicted, a plant on far lighter bearings, say),
the loop fits the model's damping to that held drive (:func:`refit_damping`), re-identifies
the reduced model and goes on with a controller warm-started from the run so far
(:class:`_RefitOnFault`, what :func:`~frictionstage.control.runloop.run_closed_loop` calls).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from frictionstage.control.controller import PoseController
from frictionstage.control.loopsetup import LoopSettings
from frictionstage.control.reduced import identify
from frictionstage.problem import Problem

__all__ = ["REFIT_FIELDS", "REFIT_MAX_CYCLES", "REFIT_RATIO", "refit_damping"]


#: The damping a re-fit of the controller's model may change, per group of axes: the field
#: and the axes whose held-drive motion it is fitted to.
REFIT_FIELDS = (
    ("translation", "parameters.bearing_damping", slice(0, 2)),
    ("rotation", "parameters.rotational_damping", slice(2, 3)),
)
#: Most cycles a re-fit replays on the model (a fault later in a run is not re-fitted): as
#: far as the controller keeps its history.
REFIT_MAX_CYCLES = PoseController.HISTORY_CYCLES
#: A group is re-fitted when its held-drive motion is off the model's by more than this
#: factor (within it, the controller's gain estimate takes it up).
REFIT_RATIO = 2.0


def _replay(model: Problem, dirs: np.ndarray, amps: np.ndarray, period: float, start: int):
    """The model's pose at the start of cycle ``start`` and after the last of the recorded
    commands (one row per cycle), from rest at the origin."""
    from frictionstage.stepping import Stepper

    st = Stepper(model)
    t0 = st.time
    at_start = st.pose
    for j in range(len(dirs)):
        if j == start:
            at_start = st.pose
        st.set_elliptical(tuple(dirs[j]), tuple(amps[j]))
        st.advance_to(t0 + (j + 1) * period)
    return at_start, st.pose


def refit_damping(
    model: Problem, hold: dict, dirs: np.ndarray, amps: np.ndarray, period: float
) -> tuple[Problem, dict] | None:
    """The controller's model with its bearing and rotational damping fitted to a held drive
    that tripped the controller's fault.

    The model's lightest assumption about a stage is how it stops: a model with heavy
    bearings stops within the cycle, a plant on light bearings coasts for tens of cycles and
    moves tens of times farther under a held drive.  Each group of axes (translation,
    rotation) whose motion is off by more than :data:`REFIT_RATIO` gets the damping (on a log
    scale, within four decades of the model's) with which the model, replaying the same
    commands from rest, moves as far over the hold as the plant's readings did.

    Parameters
    ----------
    model : Problem
        The controller's model (with the loop's drive).
    hold : dict
        :attr:`~frictionstage.control.controller.PoseController.fault_hold`.
    dirs, amps : array (k, n_actuators)
        The commands of cycles ``0 .. k - 1`` [deg, V]; the hold ends at cycle ``k``.
    period : float
        The drive period [s].

    Returns
    -------
    (Problem, dict) or None
        The fitted model and what changed (field: ``{"from", "to", "ratio_before",
        "ratio_after"}``), or None when no damping in range explains the motion.
    """
    from scipy.optimize import brentq

    k = len(dirs)
    k0 = int(hold["start_cycle"])
    if k > REFIT_MAX_CYCLES or hold["start_cycle"] + hold["cycles"] != k:
        return None
    moved = np.asarray(hold["end_reading"]) - np.asarray(hold["start_reading"])

    def ratio(problem: Problem, axes: slice) -> float:
        a, b = _replay(problem, dirs, amps, period, k0)
        d = moved[axes]
        return float(np.dot((b - a)[axes], d) / np.dot(d, d))

    fitted = model
    changes: dict[str, dict] = {}
    for name, field, axes in REFIT_FIELDS:
        raw = hold["ratios"].get(name)
        if raw is None or 1.0 / REFIT_RATIO < raw < REFIT_RATIO:
            continue
        if float(np.dot(moved[axes], moved[axes])) == 0.0:
            return None
        b0 = float(fitted.get(field))
        if b0 <= 0.0:
            return None
        base = fitted

        def gap(log_b: float, base: Problem = base, field: str = field, axes=axes) -> float:
            r = ratio(base.with_values({field: math.exp(log_b)}), axes)
            return math.log(r) if r > 0 else -50.0

        lo, hi = math.log(b0) - 4 * math.log(10.0), math.log(b0) + 4 * math.log(10.0)
        before = gap(math.log(b0))
        g_lo, g_hi = gap(lo), gap(hi)
        if not (g_lo > 0.0 > g_hi):
            return None
        log_b = brentq(gap, lo, hi, xtol=1e-4, rtol=1e-6, maxiter=60)
        value = float(f"{math.exp(log_b):.4g}")
        fitted = base.with_values({field: value})
        changes[field] = {"from": b0, "to": value, "ratio_before": math.exp(before)}
    if not changes:
        return None
    for _name, field, axes in REFIT_FIELDS:
        if field in changes:
            after = ratio(fitted, axes)
            changes[field]["ratio_after"] = after
            if not 0.8 < after < 1.25:
                return None
    return fitted, changes


class _RefitOnFault:
    """The loop's answer to a :class:`~frictionstage.control.controller.PoseController` that
    stopped on a fault: a controller on the model re-fitted to the held drive that tripped it
    (:func:`refit_damping`), warm-started from the run so far, or None.

    One re-fit a run, and only while the controller's history covers the run; the re-fit
    made is kept in :attr:`refits` (its cycle, the fault, the fields changed, the fitted
    model as TOML and its wall time [s]).

    Parameters
    ----------
    model : Problem
        The controller's model (with the loop's drive).
    settings : LoopSettings
        The loop's drive.
    records : Any
        The run's per-cycle records (``dirs``, ``amps`` and ``meas`` rows), read when a fault
        comes.
    """

    def __init__(self, model: Problem, settings: LoopSettings, records: Any) -> None:
        self.model = model
        self.settings = settings
        self.records = records
        self.refits: list[dict] = []

    def __call__(self, ctrl: PoseController, k: int) -> PoseController | None:
        rec = self.records
        settings = self.settings
        hold = ctrl.fault_hold
        history = ctrl.history
        covered = sum(min(n, k - k0) for k0, n, _ in history if k0 < k)
        if self.refits or hold is None or covered != k:
            return None  # a fault past the controller's history is not re-fitted
        t_fit = time.perf_counter()
        fit = refit_damping(self.model, hold, rec.dirs[:k], rec.amps[:k], settings.period)
        if fit is None:
            return None
        fitted, changes = fit
        reduced = identify(
            fitted,
            amplitude=settings.max_amplitude,
            frequency=settings.frequency,
            ellipse_ratio=settings.ellipse_ratio,
        )
        new = ctrl.with_model(reduced)
        new.warm_start(rec.meas[: k + 1], history)
        self.refits.append(
            {
                "cycle": k,
                "fault": ctrl.fault,
                "changed": changes,
                "model": fitted.to_toml_string(),
                "seconds": time.perf_counter() - t_fit,
            }
        )
        return new
