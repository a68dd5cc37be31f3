"""The damping-only re-fit of the controller's model to one held drive (retired).

The closed loop now identifies its model from the run's whole record, over any of a set of
candidate parameters (:mod:`frictionstage.control.loopfit`); :func:`refit_damping`, the
bearing and rotational damping fitted to the held drive that tripped a fault, stays for
callers of the API and warns that it is retired.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from frictionstage.control.controller import PoseController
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
    that tripped the controller's fault (retired: see
    :func:`~frictionstage.control.loopfit.fit_record`).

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

    warnings.warn(
        "frictionstage.control.refit_damping is deprecated (retired): the closed loop fits "
        "its model to the run's record; use frictionstage.control.loopfit.fit_record",
        DeprecationWarning,
        stacklevel=2,
    )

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
