"""The thesis model's right-hand side in plain NumPy: a transcription of ``d77.m``.

:func:`rhs_reference` is independent of the compiled engine (:mod:`frictionstage.engine.model`):
what the compiled right-hand sides are checked against, the naive baseline of the benchmarks,
and the right-hand side of the thesis's own ``ode45`` run (with the contact switch decided
inside it, :mod:`frictionstage.scenarios`) and of the linearisations
(:mod:`frictionstage.control.linearisation`).
"""

from __future__ import annotations

import math

import numpy as np

from frictionstage.drive import DriveSignal
from frictionstage.engine.layout import StateLayout
from frictionstage.kinematics import thesis_jacobian
from frictionstage.params import StageParameters

__all__ = ["rhs_reference"]


def rhs_reference(
    t: float,
    x: np.ndarray,
    params: StageParameters,
    drive,
    mode: np.ndarray | None = None,
) -> np.ndarray:
    """A plain transcription of ``d77.m`` (generalised to N actuators), for checking the
    compiled core.

    ``x`` holds the ``6 + 10 N`` states (36 for three actuators).  ``drive`` is anything
    with ``voltages(t) -> (N, 3)`` (a :class:`~frictionstage.drive.HarmonicCoefficients`)
    or a :class:`~frictionstage.drive.DriveSignal`.  With ``mode=None`` the contact switch
    is decided inside the right-hand side, as the thesis's own ``ode45`` run did (``za_j >=
    delta``); otherwise ``mode`` gives it.  Returns the derivatives of the ``6 + 10 N``
    states.
    """
    n = params.n_actuators
    lay = StateLayout(n)
    ms, inertia, ma = params.stage_mass, params.stage_inertia, params.element_mass
    cm, nmod, kz0 = params.element_compliance, params.transformer_modulus, params.contact_stiffness
    bs, bi, ba = params.bearing_damping, params.rotational_damping, params.element_damping
    bx = by = params.viscous_friction
    myu, delta = params.friction_coefficient, params.gap
    jac = thesis_jacobian(params.element_positions(), params.tip_length)
    pos = params.actuator_positions()
    e = drive.voltages(params, t) if isinstance(drive, DriveSignal) else drive.voltages(t)
    xdot = np.zeros(lay.n_physical)
    fx = np.zeros(n)
    fy = np.zeros(n)
    for j in range(n):
        a, b = pos[j]
        v = x[lay.element_slice("v", j)]
        z = x[lay.element_slice("z", j)]
        va = jac @ v
        za = jac[2] @ z
        contact = (za >= delta) if mode is None else bool(mode[j])
        if contact:
            fz = x[lay.fcz + j]
            del_vx = va[0] - (x[lay.vx] - b * x[lay.omega])
            del_vy = va[1] - (x[lay.vy] + a * x[lay.omega])
            vabs = math.hypot(del_vx, del_vy)
            coul = myu * fz / vabs if vabs > 0 else 0.0
            fx[j] = coul * del_vx + bx * del_vx
            fy[j] = coul * del_vy + by * del_vy
            F = jac.T @ np.array([fx[j], fy[j], fz])
            kz = kz0
        else:
            F = np.zeros(3)
            kz = 0.0
        xdot[lay.fcz + j] = kz * va[2]
        xdot[lay.element_slice("v", j)] = (
            -x[lay.element_slice("fcm", j)] - ba * v - F + nmod * e[j]
        ) / ma  # noqa: E501
        xdot[lay.element_slice("fcm", j)] = v / cm
        xdot[lay.element_slice("z", j)] = v
    xdot[lay.vx] = -(bs / ms * x[lay.vx]) + fx.sum() / ms
    xdot[lay.vy] = -(bs / ms * x[lay.vy]) + fy.sum() / ms
    torque = -x[lay.x] * fy.sum() + x[lay.y] * fx.sum() + pos[:, 0] @ fy - pos[:, 1] @ fx
    xdot[lay.omega] = -(bi / inertia * x[lay.omega]) + torque / inertia
    xdot[lay.pose_slice()] = x[lay.velocity_slice()]
    return xdot
