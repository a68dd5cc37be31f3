"""An independent plain-numpy implementation of the package's friction laws, vectorised:
the oracle that the compiled kernels are compared with.  It shares no code with the kernels
beyond the laws' parameters (and LuGre's Stribeck and damping curves, which are plain
numpy methods of the law)."""

from __future__ import annotations

import numpy as np

from frictionstage.friction import (
    FrictionLaw,
    LuGreFriction,
    RegularizedFriction,
    StickSlipFriction,
    ThesisFriction,
)
from frictionstage.params import ParameterError


def friction_force_reference(
    law: FrictionLaw,
    dv: np.ndarray,
    fz: np.ndarray | float,
    z: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Plain-numpy friction force and state rate of the built-in laws, vectorised (the
    kernels' reference).

    Parameters
    ----------
    law : FrictionLaw
        A built-in law.
    dv : array_like, shape (..., 2)
        Relative velocity ``v_tip - v_stage`` [m/s].
    fz : array_like, broadcastable to ``dv.shape[:-1]``
        Normal force [N].
    z : array_like, shape (..., 2), optional
        LuGre bristle deflection [m] (zero if omitted; ignored by the other laws).

    Returns
    -------
    force : ndarray, shape (..., 2)
        Force on the stage [N].
    bristle_rate : ndarray, shape (..., 2)
        ``dz/dt`` [m/s] (zeros except for LuGre).
    """
    dv = np.asarray(dv, dtype=float)
    fz = np.broadcast_to(np.asarray(fz, dtype=float), dv.shape[:-1])[..., None]
    z = np.zeros_like(dv) if z is None else np.broadcast_to(np.asarray(z, float), dv.shape)
    speed = np.linalg.norm(dv, axis=-1, keepdims=True)

    if isinstance(law, LuGreFriction):
        mu_v = law.stribeck_coefficient(speed)
        bristle_rate = dv - law.sigma0 * speed * z / mu_v
        force = fz * (law.sigma0 * z + law.damping(speed) * bristle_rate) + law.sigma2 * dv
        return force, bristle_rate

    if isinstance(law, RegularizedFriction):
        mu, rv = law.mu, law.Rv
        denominator = np.sqrt(speed**2 + law.v_reg**2)
    elif isinstance(law, ThesisFriction):
        mu, rv, denominator = law.mu, law.Rv, speed
    elif isinstance(law, StickSlipFriction):
        mu, rv, denominator = law.mu_k, law.Rv, speed
    else:
        raise ParameterError(f"law: no reference implementation for {type(law).__name__}")
    direction = np.divide(dv, denominator, out=np.zeros_like(dv), where=denominator > 0)
    return mu * fz * direction + rv * dv, np.zeros_like(dv)
