"""Force allocation by least squares: which tangential force each actuator must apply for a
desired wrench, blind to friction.

The planar wrench ``w = (Fx [N], Fy [N], Tz [N m])`` on the stage is ``E u`` (thesis equation
75) with ``u = [fx1 ... fxN, fy1 ... fyN]`` [N], for any number ``N`` of actuators.
:func:`allocate_pseudoinverse` gives ``u = G w`` with ``G = E^T (E E^T)^-1`` (equation 77), the
minimum-norm solution.  The allocation within the friction cones, ``|F_j| <= mu Fz_j``, is
:func:`frictionstage.control.frictionlimited.allocate_friction_limited`; both share the
validated request of this module (:class:`_Problem`) and its exact residual.

Every path checks its answer: a result is called feasible only if ``E u`` reproduces the
requested wrench to the tolerance, counting the rounding of evaluating ``E u`` itself, so an
ill-conditioned layout or pose is reported, never returned as a wrong wrench.

Forces are returned as an array of shape (N, 2): row ``j`` is ``(fx_j, fy_j)`` of actuator
``j + 1``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from frictionstage.control.wrenchmap import (
    SingularLayoutError,
    _accurate_allocation,
    _centroid_wrench_map,
    _check_params,
    _check_pose,
    _check_positions,
    _frame,
    _is_singular,
    _offset,
    _singular_values,
    _singularity_reason,
    _unshift,
    gyration_radius,
)
from frictionstage.engine.jitcache import cached_njit
from frictionstage.params import ParameterError, StageParameters

__all__ = [
    "IllConditionedLayoutError",
    "allocate_pseudoinverse",
    "stack_forces",
    "unstack_forces",
]

_EPS = float(np.finfo(float).eps)
_SPLIT = 134217729.0  # 2^27 + 1, Veltkamp's splitting constant for doubles


class IllConditionedLayoutError(SingularLayoutError):
    """``E`` has rank 3, but at this condition number no floating-point forces reproduce the
    wrench to the tolerance."""


def stack_forces(forces: Any) -> np.ndarray:
    """Per-actuator forces, shape (N, 2) [N], as the input vector ``u`` of equation 72.

    Returns
    -------
    ndarray, shape (2N,)
        ``[fx1 ... fxN, fy1 ... fyN]`` [N].
    """
    f = _check_array("forces", forces, (None, 2))
    return np.concatenate([f[:, 0], f[:, 1]])


def unstack_forces(u: Any) -> np.ndarray:
    """The input vector ``u = [fx1 ... fxN, fy1 ... fyN]`` [N] as forces of shape (N, 2)."""
    v = _check_array("u", u, (None,))
    if v.size % 2:
        raise ParameterError(f"u: expected an even length 2N, got {v.size}")
    n = v.size // 2
    return np.column_stack([v[:n], v[n:]])


def _check_array(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (``None``: any length >= 1)."""
    shown = tuple("N" if s is None else s for s in shape)
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected numbers of shape {shown}, got {value!r}") from None
    ok = arr.ndim == len(shape) and all(
        (s is None and k >= 1) or k == s for k, s in zip(arr.shape, shape, strict=False)
    )
    if not ok:
        raise ParameterError(f"{name}: expected shape {shown}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: must be finite (no NaN or inf), got {arr.tolist()}")
    return arr


def _check_wrench(wrench: Any) -> np.ndarray:
    return _check_array("wrench", wrench, (3,))


def _check_tol(tol: Any) -> float:
    try:
        value = float(tol)
    except (TypeError, ValueError):
        raise ParameterError(f"tol: expected a number, got {tol!r}") from None
    if not (np.isfinite(value) and 0.0 < value < 1e-2):
        raise ParameterError(f"tol: must be in (0, 0.01), got {value}")
    return value


@cached_njit(inline="always")
def _two_sum(a, b):  # pragma: no cover - compiled
    """``a + b = s + e`` exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@cached_njit(inline="always")
def _two_product(a, b):  # pragma: no cover - compiled
    """``a * b = p + e`` exactly (Dekker, with Veltkamp's split)."""
    p = a * b
    ca = _SPLIT * a
    a_hi = ca - (ca - a)
    a_lo = a - a_hi
    cb = _SPLIT * b
    b_hi = cb - (cb - b)
    b_lo = b - b_hi
    return p, ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo


@cached_njit
def _residual_kernel(a, b, x_s, y_s, u, w, out):  # pragma: no cover - compiled
    """``E(pose) u - w`` in doubled precision (Ogita, Rump and Oishi's Dot2), into ``out``."""
    n = a.size
    for row in range(2):
        s, c = -w[row], 0.0
        for j in range(n):
            s, e = _two_sum(s, u[row * n + j])
            c += e
        out[row] = s + c
    # Torque row expanded: sum_j (a_j fy_j - b_j fx_j - x_s fy_j + y_s fx_j) - Tz.
    s, c = -w[2], 0.0
    for j in range(n):
        fx, fy = u[j], u[n + j]
        for x, y in ((a[j], fy), (-b[j], fx), (-x_s, fy), (y_s, fx)):
            p, e1 = _two_product(x, y)
            s, e2 = _two_sum(s, p)
            c += e1 + e2
    out[2] = s + c


def _exact_residual(
    pts: np.ndarray, pose: tuple[float, float, float], u: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """``E(pose) u - w`` for floating-point data, as if computed in twice the precision.

    The torque row is expanded, ``sum_j (a_j fy_j - b_j fx_j - x_s fy_j + y_s fx_j) - Tz``,
    each product split exactly into two floats and everything summed with error-free
    transformations (Dot2).  The result carries an error of at most about ``eps |r| +
    (4N eps)^2 sum |terms|``, some 1e-30 of the terms: it is the true residual of the forces
    returned, whatever the condition number of ``E`` below about 1e20.
    """
    out = np.empty(3)
    if not (np.all(np.isfinite(u)) and float(np.max(np.abs(u), initial=0.0)) < 1e290):
        return np.full(3, np.inf)
    _residual_kernel(
        np.ascontiguousarray(pts[:, 0]),
        np.ascontiguousarray(pts[:, 1]),
        float(pose[0]),
        float(pose[1]),
        np.ascontiguousarray(u, dtype=float),
        np.ascontiguousarray(w, dtype=float),
        out,
    )
    return out


class _Problem:
    """Everything one allocation needs, validated and computed once."""

    def __init__(
        self,
        wrench: Any,
        params: StageParameters,
        pose: Sequence[float],
        positions: Any,
        tol: Any,
    ) -> None:
        self.params = _check_params(params)
        self.w = _check_wrench(wrench)
        self.pose = _check_pose(pose)
        self.pts = _check_positions(positions, self.params)
        self.tol = _check_tol(tol)
        self.n = self.pts.shape[0]
        self.rho = gyration_radius(self.params)
        self.frame = _frame(self.pts)
        if _is_singular(self.frame, self.n, self.rho):
            raise SingularLayoutError(_singularity_reason(self.pts))
        self.d = _offset(self.pose, self.frame)
        n = self.n
        self.E = np.empty((3, 2 * n))  # equation 75, as wrenchmap.wrench_map builds it
        self.E[0, :n], self.E[0, n:], self.E[1, :n], self.E[1, n:] = 1.0, 0.0, 0.0, 1.0
        self.E[2, :n] = -(self.pts[:, 1] - self.pose[1])
        self.E[2, n:] = self.pts[:, 0] - self.pose[0]
        self.E_c = _centroid_wrench_map(self.frame)
        self.w_c = _unshift(self.d) @ self.w  # the wrench about the centroid
        self.G = _accurate_allocation(self.frame, self.d)
        self.weight = np.array([1.0, 1.0, 1.0 / self.rho])
        self.size = float(np.linalg.norm(self.weight * self.w))

    @property
    def condition(self) -> float:
        """Condition number of the dimensionless wrench map at this pose (for messages)."""
        sv = _singular_values(self.n, self.frame.spread, float(np.hypot(*self.d)), self.rho)
        return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")

    def residual(self, u: np.ndarray) -> np.ndarray:
        """``E u - w`` [N, N, N m] of the floating-point forces ``u``, exactly, then rounded."""
        return _exact_residual(self.pts, self.pose, u, self.w)

    def achieved(self, u: np.ndarray) -> np.ndarray:
        """``E u`` [N, N, N m], from the exact residual."""
        return self.w + self.residual(u)

    def wrench_error(self, u: np.ndarray) -> float:
        """Weighted ``|W (E u - w)|``, exact to rounding."""
        return float(np.linalg.norm(self.weight * self.residual(u)))

    def reproduces(self, u: np.ndarray) -> bool:
        """Whether ``E u = w`` holds to ``tol`` relative to the weighted wrench, provably."""
        if not np.all(np.isfinite(u)):
            return False
        limit = self.tol * self.size
        # First the floating-point residual with a bound on its rounding, (2N + 2) eps times
        # the magnitudes summed: it decides all but the borderline cases, which get the exact
        # residual.
        r = self.E @ u - self.w
        bound = (2 * self.n + 2) * _EPS * (np.abs(self.E) @ np.abs(u) + np.abs(self.w))
        error = float(np.linalg.norm(self.weight * r))
        slack = float(np.linalg.norm(self.weight * bound))
        if error + slack <= limit:
            return True
        if error - slack > limit:
            return False
        return self.wrench_error(u) <= limit

    def accuracy_message(self, u: np.ndarray) -> str:
        size = float(np.linalg.norm(self.weight * self.w))
        error = self.wrench_error(u) / size if np.all(np.isfinite(u)) else float("inf")
        return (
            f"the layout is too ill-conditioned at this pose (condition number "
            f"{self.condition:.3g} of the dimensionless wrench map): its forces reproduce the "
            f"wrench only to a relative error of {error:.3g}, above tol = {self.tol:.3g}"
        )


def allocate_pseudoinverse(
    wrench: Any,
    params: StageParameters,
    pose: Sequence[float] = (0.0, 0.0, 0.0),
    positions: Any = None,
    *,
    tol: float = 1e-9,
) -> np.ndarray:
    """Minimum-norm actuator forces for a wrench, ``u = G w`` (thesis equation 77).

    Parameters
    ----------
    wrench : array_like, shape (3,)
        Desired planar wrench ``(Fx [N], Fy [N], Tz [N m])`` about the centre of mass.
    params : StageParameters
        Stage parameters (actuator layout).
    pose : sequence of float
        Stage pose ``(x_s [m], y_s [m], theta [rad])``.
    positions : array_like, shape (N, 2), optional
        Actuator positions ``(a_j, b_j)`` [m]; default ``params.actuator_positions()``.
    tol : float
        Relative tolerance on ``E u = w`` (torque weighted by ``1/rho``) [-].

    Returns
    -------
    ndarray, shape (N, 2)
        ``(fx_j, fy_j)`` [N] of actuators 1-N; they minimise ``sum |F_j|^2`` among all forces
        producing the wrench.  Friction limits are ignored (see
        :func:`~frictionstage.control.frictionlimited.allocate_friction_limited`).

    Raises
    ------
    ParameterError
        If the wrench is not three finite numbers or ``tol`` is not in (0, 0.01).
    SingularLayoutError
        If all actuators stand at one point.
    IllConditionedLayoutError
        If the forces do not reproduce the wrench to ``tol`` (condition number beyond about
        ``tol / 1e-16``).
    """
    problem = _Problem(wrench, params, pose, positions, tol)
    u = problem.G @ problem.w
    if not problem.reproduces(u):
        raise IllConditionedLayoutError(f"wrench: {problem.accuracy_message(u)}")
    return unstack_forces(u)
