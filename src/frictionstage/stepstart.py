"""Where a :class:`~frictionstage.stepping.Stepper` starts: the initial state and contact
state it is given, checked, or by default all zero (as ``s77.m``) with the contact state
decided from the tip heights, or, with the ``preload`` contact, the stage resting on the
tips (:func:`resting_on_tips`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from frictionstage.engine.layout import MODE_SLIP, MODE_STICK, StateLayout
from frictionstage.engine.model import tip_heights
from frictionstage.friction_base import FrictionLaw
from frictionstage.params import ParameterError
from frictionstage.problem import Problem

__all__ = ["initial_condition", "resting_on_tips"]


def initial_condition(
    problem: Problem,
    layout: StateLayout,
    law: FrictionLaw,
    initial_state: Any,
    initial_mode: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """The full state and contact state a stepper of ``problem`` starts from (the
    ``initial_state`` and ``initial_mode`` of :class:`~frictionstage.stepping.Stepper`,
    checked, or their defaults).

    Raises
    ------
    ParameterError
        For an ``initial_state`` or ``initial_mode`` of the wrong size or values.
    """
    params = problem.parameters
    n_act = layout.n_actuators
    y = np.zeros(layout.n_total)
    default_mode = None
    if initial_state is None and layout.vertical:
        y, default_mode = resting_on_tips(problem, layout, law)
    if initial_state is not None:
        try:
            s = np.asarray(initial_state, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError("initial_state: must be an array of numbers") from None
        want = layout.n_physical + layout.n_extra
        if s.shape != (want,):
            raise ParameterError(f"initial_state: expected {want} values, got shape {s.shape}")
        if not np.all(np.isfinite(s)):
            raise ParameterError("initial_state: must be finite")
        y[: layout.n_physical] = s[: layout.n_physical]
        y[layout.n_core :] = s[layout.n_physical :]
    if initial_mode is None:
        if default_mode is not None:
            mode = default_mode
        else:
            za = tip_heights(y, params, problem.model)
            if layout.vertical:
                za = za - y[layout.zs]
            mode = (za >= params.gap).astype(np.int64) * MODE_SLIP
    else:
        try:
            mode = np.array(initial_mode, dtype=np.int64)
        except (TypeError, ValueError):
            raise ParameterError(
                f"initial_mode: expected {n_act} values in 0-2, got {initial_mode!r}"
            ) from None
        if mode.shape != (n_act,) or not np.all((mode >= 0) & (mode <= MODE_STICK)):
            raise ParameterError(
                f"initial_mode: expected {n_act} values in 0-2, got {initial_mode!r}"
            )
        if not law.has_stick:
            mode = np.minimum(mode, MODE_SLIP)
    return y, np.ascontiguousarray(mode, dtype=np.int64)


def resting_on_tips(
    problem: Problem, layout: StateLayout, law: FrictionLaw
) -> tuple[np.ndarray, np.ndarray]:
    """Initial state with ``preload``: at rest on the tips under ``Ms g + fp``."""
    params = problem.parameters
    n = layout.n_actuators
    y = np.zeros(layout.n_total)
    load = params.stage_mass * params.gravity + params.preload
    fz = load / n
    # Each element carries J3_i fz = fz / 3: z_i = -Cm fz / 3 and Fcm_i = -fz / 3.
    for j in range(n):
        y[layout.fcz + j] = fz
        y[layout.element_slice("fcm", j)] = -fz / 3.0
        y[layout.element_slice("z", j)] = -params.element_compliance * fz / 3.0
    za = -params.element_compliance * fz / 3.0
    y[layout.zs] = za - params.gap - fz / params.contact_stiffness
    mode = np.full(n, MODE_STICK if law.has_stick else MODE_SLIP, dtype=np.int64)
    return y, mode
