"""Force allocation: which tangential force each actuator must apply for a desired wrench.

The planar wrench ``w = (Fx [N], Fy [N], Tz [N m])`` on the stage is ``E u`` (thesis equation
75) with ``u = [fx1 ... fxN, fy1 ... fyN]`` [N], for any number ``N`` of actuators.  Two
allocations are offered:

* :func:`allocate_pseudoinverse`: ``u = G w`` with ``G = E^T (E E^T)^-1`` (equation 77), the
  minimum-norm solution, blind to friction.
* :func:`allocate_friction_limited`: the minimum-norm solution among those each actuator can
  transmit by friction, ``|F_j| <= mu Fz_j`` (a second-order cone per actuator), solved as a
  conic programme (Clarabel); when no such solution exists, the closest achievable wrench,
  flagged infeasible.

Every path checks its answer: a result is called feasible only if ``E u`` reproduces the
requested wrench to the tolerance, counting the rounding of evaluating ``E u`` itself, so an
ill-conditioned layout or pose is reported, never returned as a wrong wrench.

Forces are returned as an array of shape (N, 2): row ``j`` is ``(fx_j, fy_j)`` of actuator
``j + 1``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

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
from frictionstage.params import ParameterError, StageParameters

__all__ = [
    "ALLOCATION_METHODS",
    "AllocationResult",
    "IllConditionedLayoutError",
    "allocate_friction_limited",
    "allocate_pseudoinverse",
    "stack_forces",
    "unstack_forces",
]

#: Solvers of :func:`allocate_friction_limited`: ``auto`` is Clarabel, falling back on SLSQP
#: if Clarabel is missing or stops without an answer.
ALLOCATION_METHODS = ("auto", "clarabel", "slsqp")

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


@njit(cache=True, inline="always")
def _two_sum(a, b):  # pragma: no cover - compiled
    """``a + b = s + e`` exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True, inline="always")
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


@njit(cache=True)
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
        :func:`allocate_friction_limited`).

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


@dataclass(frozen=True, eq=False)
class AllocationResult:
    """Outcome of :func:`allocate_friction_limited`.

    Attributes
    ----------
    forces : ndarray, shape (N, 2)
        ``(fx_j, fy_j)`` [N] of actuators 1-N, inside their friction cones.
    feasible : bool
        Whether the requested wrench is reproduced (``E u = w``, checked to ``tol``) within the
        cones.
    achieved_wrench : ndarray, shape (3,)
        ``E u = (Fx [N], Fy [N], Tz [N m])`` of ``forces``; the closest achievable wrench when
        infeasible.
    residual : ndarray, shape (3,)
        Requested minus achieved wrench ``(N, N, N m)``.
    message : str
        What was solved and what came out.
    iterations : int
        Solver iterations (0 when the minimum-norm solution already fits the cones).
    active_cones : tuple of int
        Actuators (numbered from 1) whose force is at its friction limit ``mu Fz_j``.
    cone_radii : ndarray, shape (N,)
        Friction limits ``mu Fz_j`` [N].
    solver : str
        ``"pseudo-inverse"`` (``G w`` fitted the cones), ``"clarabel"`` or ``"slsqp"``.
    """

    forces: np.ndarray
    feasible: bool
    achieved_wrench: np.ndarray
    residual: np.ndarray
    message: str
    iterations: int
    active_cones: tuple[int, ...]
    cone_radii: np.ndarray
    solver: str = ""


def _frozen(array: np.ndarray) -> np.ndarray:
    out = np.array(array, dtype=float, copy=True)
    out.setflags(write=False)
    return out


def _independent_rows(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """An equivalent system ``Q x = c`` with orthonormal rows, and the part of ``b`` lost.

    Conic and SLSQP solvers both dislike dependent equations, which occur when fewer actuators
    push than the wrench has components.  The third value is ``|b - A A^+ b|``: nonzero when
    ``A x = b`` has no solution at all.
    """
    Q, U, s = _row_basis(A.tobytes(), A.shape)
    coeff = U.T @ b
    lost = float(np.linalg.norm(b - U @ coeff))
    return Q, coeff / s, lost


@functools.lru_cache(maxsize=256)
def _row_basis(data: bytes, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SVD pieces of ``A`` for :func:`_independent_rows`, cached: ``A`` depends on the layout
    and on which actuators push, not on the pose or the wrench."""
    A = np.frombuffer(data, dtype=float).reshape(shape)
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    keep = s > 1e-12 * max(float(s[0]) if s.size else 0.0, 1e-300)
    return Vt[keep], U[:, keep], s[keep]


# ---------------------------------------------------------------------------- Clarabel
class _ConeSolution:
    """A solver's answer in scaled units: status word, point, iterations."""

    def __init__(
        self,
        status: str,
        z: np.ndarray | None,
        iterations: int,
        multiplier: np.ndarray | None = None,
    ) -> None:
        self.status = status
        self.z = z
        self.iterations = iterations
        self.multiplier = multiplier  # of the wrench equations, in the polish's convention

    @property
    def solved(self) -> bool:
        return self.status in ("Solved", "AlmostSolved") and self.z is not None

    @property
    def usable(self) -> bool:
        """A point worth polishing and checking: solved, or stopped short with a finite point."""
        return (
            not self.infeasible
            and self.z is not None
            and bool(np.all(np.isfinite(self.z)))
            and self.status not in ("DualInfeasible", "AlmostDualInfeasible")
        )

    @property
    def infeasible(self) -> bool:
        return self.status in ("PrimalInfeasible", "AlmostPrimalInfeasible")


def _csc(D: np.ndarray):
    """A small dense matrix as scipy CSC, built directly (the generic path costs ~0.1 ms)."""
    from scipy import sparse

    cols, rows = np.nonzero(D.T)  # column-major order, rows sorted within each column
    indptr = np.searchsorted(cols, np.arange(D.shape[1] + 1))
    return sparse.csc_matrix((D.T[cols, rows], rows, indptr), shape=D.shape)


def _clarabel_solve(
    P: np.ndarray,
    q: np.ndarray,
    A_eq: np.ndarray,
    b_eq: np.ndarray,
    radii: np.ndarray,
    n_extra: int,
    tol: float,
    max_iterations: int,
) -> _ConeSolution:
    """``min 1/2 x^T P x + q^T x`` s.t. ``A_eq x = b_eq`` and ``|(z_j, z_(m+j))| <= r_j``.

    The variables are ``x = [zx (m), zy (m), extra (n_extra)]``.
    """
    import clarabel

    m = radii.size
    n_var = 2 * m + n_extra
    # Each cone (r_j, zx_j, zy_j) = b - A x with b = (r_j, 0, 0).
    cone_rows = np.zeros((3 * m, n_var))
    cone_b = np.zeros(3 * m)
    for j in range(m):
        cone_rows[3 * j + 1, j] = -1.0
        cone_rows[3 * j + 2, m + j] = -1.0
        cone_b[3 * j] = radii[j]
    A = _csc(np.vstack([A_eq, cone_rows]))
    b = np.concatenate([b_eq, cone_b])
    cones = [clarabel.ZeroConeT(A_eq.shape[0])] + [clarabel.SecondOrderConeT(3)] * m
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = max_iterations
    # Scaled units: the wrench and the cones are of order one, so absolute tolerances work.
    accuracy = min(1e-10, tol / 10)
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = accuracy
    solver = clarabel.DefaultSolver(_csc(np.triu(P)), q, A, b, cones, settings)
    solution = solver.solve()
    status = str(solution.status).split(".")[-1]
    # Clarabel's KKT condition is P x + q + A^T y = 0, so for an actuator off its cone
    # z_j = -(A_eq^T y_eq)_j / 2: the polish's eta is -y_eq / 2.
    y_eq = -0.5 * np.array(solution.z, dtype=float)[: A_eq.shape[0]]
    return _ConeSolution(status, np.array(solution.x, dtype=float), int(solution.iterations), y_eq)


def _clarabel_min_norm(
    Q: np.ndarray, c: np.ndarray, radii: np.ndarray, tol: float, max_iterations: int
) -> _ConeSolution:
    n_var = 2 * radii.size
    return _clarabel_solve(
        2.0 * np.eye(n_var), np.zeros(n_var), Q, c, radii, 0, tol, max_iterations
    )


def _clarabel_closest(
    M: np.ndarray,
    target: np.ndarray,
    L_inv: np.ndarray,
    radii: np.ndarray,
    tol: float,
    max_iterations: int,
) -> _ConeSolution:
    """``min |r|^2`` with ``r = L (M z - target)``, i.e. ``M z - L^-1 r = target``."""
    n_z = 2 * radii.size
    P = np.zeros((n_z + 3, n_z + 3))
    P[n_z:, n_z:] = 2.0 * np.eye(3)
    A_eq = np.hstack([M, -L_inv])
    sol = _clarabel_solve(P, np.zeros(n_z + 3), A_eq, target, radii, 3, tol, max_iterations)
    if sol.z is not None:
        sol.z = sol.z[:n_z]
    return sol


# ---------------------------------------------------------------------------- polish
# An interior-point answer is accurate in the objective, but the point itself only to about
# the square root of that (the objective is strongly convex): some 1e-6.  Both problems have a
# three-dimensional dual that Newton's method solves to rounding in a few steps from the
# solver's answer; the primal forces follow from the dual in closed form.


def _dual_hessian(
    Kx: np.ndarray, Ky: np.ndarray, vx: np.ndarray, vy: np.ndarray, weight: np.ndarray
) -> np.ndarray:
    """``sum_j weight_j K_j (I - v_j v_j^T / |v_j|^2) K_j^T`` with ``K_j = [Kx_j, Ky_j]``."""
    mag = np.maximum(np.hypot(vx, vy), 1e-300)
    along = Kx * (vx / mag) + Ky * (vy / mag)
    return (Kx * weight) @ Kx.T + (Ky * weight) @ Ky.T - (along * weight) @ along.T


@njit(cache=True)
def _dual_phi(Qx, Qy, c, radii, eta, zx, zy):  # pragma: no cover - compiled
    """Dual value at ``eta``; writes the primal forces (projections onto the discs) to zx, zy."""
    k, m = Qx.shape
    value = 0.0
    for j in range(m):
        vx = 0.0
        vy = 0.0
        for i in range(k):
            vx += Qx[i, j] * eta[i]
            vy += Qy[i, j] * eta[i]
        mag = math.hypot(vx, vy)
        if mag > radii[j]:
            zx[j] = vx * radii[j] / mag
            zy[j] = vy * radii[j] / mag
            value += radii[j] * (mag - 0.5 * radii[j])
        else:
            zx[j] = vx
            zy[j] = vy
            value += 0.5 * mag * mag
    for i in range(k):
        value -= eta[i] * c[i]
    return value


@njit(cache=True)
def _dual_gradient(Qx, Qy, c, zx, zy, g):  # pragma: no cover - compiled
    k, m = Qx.shape
    total = 0.0
    for i in range(k):
        acc = -c[i]
        for j in range(m):
            acc += Qx[i, j] * zx[j] + Qy[i, j] * zy[j]
        g[i] = acc
        total += acc * acc
    return math.sqrt(total)


@njit(cache=True)
def _dual_newton(Qx, Qy, c, radii, eta, max_iterations):  # pragma: no cover - compiled
    """Newton with backtracking on the dual of the minimum-norm programme (see
    :func:`_polish_min_norm`).  Returns ``(zx, zy, converged, iterations)``; ``eta`` is
    updated in place."""
    k, m = Qx.shape
    zx = np.empty(m)
    zy = np.empty(m)
    tzx = np.empty(m)
    tzy = np.empty(m)
    g = np.empty(k)
    tg = np.empty(k)
    trial = np.empty(k)
    size = 0.0
    for i in range(k):
        size += c[i] * c[i]
    size = max(math.sqrt(size), 1e-300)
    value = _dual_phi(Qx, Qy, c, radii, eta, zx, zy)
    g_norm = _dual_gradient(Qx, Qy, c, zx, zy, g)
    previous = np.inf
    slow = 0
    for it in range(1, max_iterations + 1):
        if g_norm <= 8 * _EPS * size:
            return zx, zy, True, it - 1
        # Newton converges fast on a feasible programme; an infeasible one leaves a gap that
        # stops shrinking while eta runs away.  Two slow steps in a row: give up.
        slow = slow + 1 if g_norm > 0.5 * previous else 0
        if slow >= 2:
            return zx, zy, False, it - 1
        previous = g_norm
        # Hessian: K K^T inside a disc, (r/|v|) K (I - v v^T/|v|^2) K^T outside.
        H = np.zeros((k, k))
        for j in range(m):
            vx = 0.0
            vy = 0.0
            for i in range(k):
                vx += Qx[i, j] * eta[i]
                vy += Qy[i, j] * eta[i]
            mag = math.hypot(vx, vy)
            outside = mag > radii[j]
            w = radii[j] / mag if outside else 1.0
            ux = vx / mag if outside else 0.0
            uy = vy / mag if outside else 0.0
            for a in range(k):
                pa = Qx[a, j] * ux + Qy[a, j] * uy
                for b in range(k):
                    pb = Qx[b, j] * ux + Qy[b, j] * uy
                    H[a, b] += w * (Qx[a, j] * Qx[b, j] + Qy[a, j] * Qy[b, j] - pa * pb)
        trace = 0.0
        for a in range(k):
            trace += H[a, a]
        for a in range(k):
            H[a, a] += 1e-14 * max(trace, 1e-300)
        step = -np.linalg.solve(H, g)
        slope = 0.0
        for i in range(k):
            slope += g[i] * step[i]
        t = 1.0
        accepted = False
        while t > 1e-6:
            for i in range(k):
                trial[i] = eta[i] + t * step[i]
            trial_value = _dual_phi(Qx, Qy, c, radii, trial, tzx, tzy)
            trial_norm = _dual_gradient(Qx, Qy, c, tzx, tzy, tg)
            # Armijo on phi; near the answer phi changes below its rounding, so a step that
            # halves the gradient is taken as well.
            if trial_value <= value + 1e-4 * t * slope or trial_norm <= 0.5 * g_norm:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            return zx, zy, False, it
        for i in range(k):
            eta[i] = trial[i]
            g[i] = tg[i]
        for j in range(m):
            zx[j] = tzx[j]
            zy[j] = tzy[j]
        value = trial_value
        g_norm = trial_norm
    return zx, zy, g_norm <= 8 * _EPS * size, max_iterations


def _polish_min_norm(
    Q: np.ndarray, c: np.ndarray, radii: np.ndarray, eta: np.ndarray, max_iterations: int = 40
) -> tuple[np.ndarray | None, bool, int]:
    """Minimum-norm forces in the cones with ``Q z = c``, by Newton on the dual.

    The dual function ``phi(eta) = sum_j h_j(Q_j^T eta) - eta . c`` (``h_j`` quadratic inside
    the disc of radius ``r_j``, linear outside) is convex and once differentiable; its
    minimiser gives ``z_j = proj_j(Q_j^T eta)``, the projection onto actuator j's disc.  If
    the programme is infeasible, ``phi`` is unbounded below and the iteration does not
    converge.  The loop is compiled (a few microseconds).

    Returns
    -------
    z : ndarray or None
        The forces (scaled units), inside the discs by construction.
    converged : bool
        Whether ``|Q z - c|`` reached rounding level.
    iterations : int
        Newton steps taken.
    """
    m = radii.size
    Qx = np.ascontiguousarray(Q[:, :m])
    Qy = np.ascontiguousarray(Q[:, m:])
    eta = np.array(eta, dtype=float)
    zx, zy, converged, iterations = _dual_newton(
        Qx, Qy, np.ascontiguousarray(c, dtype=float), radii, eta, max_iterations
    )
    z = np.concatenate([zx, zy])
    return (z if np.all(np.isfinite(z)) else None), bool(converged), int(iterations)


def _polish_closest(
    K: np.ndarray, k: np.ndarray, radii: np.ndarray, z0: np.ndarray
) -> np.ndarray | None:
    """The closest wrench, ``min |K z - k|`` over the cones, by Newton on the dual.

    With ``zeta = k - K z`` the (negated) residual, optimality puts every actuator that is
    used at its limit along ``K_j^T zeta``; ``zeta`` minimises the strongly convex
    ``psi(zeta) = |zeta|^2 / 2 + sum_j r_j |K_j^T zeta| - k . zeta``.  Returns None where an
    actuator's direction is undefined (an unused actuator), leaving the solver's answer.
    """
    m = radii.size
    Kx, Ky = K[:, :m], K[:, m:]

    def primal(zeta: np.ndarray):
        vx, vy = zeta @ Kx, zeta @ Ky
        mag = np.hypot(vx, vy)
        unit = radii / np.maximum(mag, 1e-300)
        return vx * unit, vy * unit, vx, vy, mag

    zeta = k - K @ z0
    size = max(float(np.linalg.norm(k)), 1e-300)
    zx, zy, vx, vy, mag = primal(zeta)
    value = float(0.5 * zeta @ zeta + radii @ mag - k @ zeta)
    for _ in range(40):
        if np.any(mag <= 1e-9 * max(float(np.max(mag)), 1e-300)):
            return None
        g = zeta + Kx @ zx + Ky @ zy - k
        g_norm = float(np.linalg.norm(g))
        if g_norm <= 8 * _EPS * size:
            break
        H = np.eye(3) + _dual_hessian(Kx, Ky, vx, vy, radii / mag)
        step = -np.linalg.solve(H, g)
        t = 1.0
        while t > 1e-6:
            trial = zeta + t * step
            tzx, tzy, tvx, tvy, tmag = primal(trial)
            trial_value = float(0.5 * trial @ trial + radii @ tmag - k @ trial)
            if trial_value <= value + 1e-4 * t * float(g @ step) or (
                np.linalg.norm(trial + Kx @ tzx + Ky @ tzy - k) <= 0.5 * g_norm
            ):
                break
            t *= 0.5
        else:
            break
        zeta, value = trial, trial_value
        zx, zy, vx, vy, mag = tzx, tzy, tvx, tvy, tmag
    z = np.concatenate([zx, zy])
    return z if np.all(np.isfinite(z)) else None


# ---------------------------------------------------------------------------- SLSQP
def _cone_constraint(radii: np.ndarray, n_extra: int) -> dict[str, Any]:
    """``r_j^2 - fx_j^2 - fy_j^2 >= 0`` for variables ``[fx (m), fy (m), extra...]``."""
    m = radii.size

    def fun(x: np.ndarray) -> np.ndarray:
        fx, fy = x[:m], x[m : 2 * m]
        return radii**2 - fx**2 - fy**2

    def jac(x: np.ndarray) -> np.ndarray:
        fx, fy = x[:m], x[m : 2 * m]
        J = np.zeros((m, 2 * m + n_extra))
        idx = np.arange(m)
        J[idx, idx] = -2.0 * fx
        J[idx, m + idx] = -2.0 * fy
        return J

    return {"type": "ineq", "fun": fun, "jac": jac}


def _linear_eq(Q: np.ndarray, c: np.ndarray) -> dict[str, Any]:
    return {"type": "eq", "fun": lambda x: Q @ x - c, "jac": lambda x: Q}


def _slsqp(
    fun: Callable[[np.ndarray], float],
    jac: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    constraints: list[dict[str, Any]],
    bounds: list[tuple[float, float]],
    max_iterations: int,
):
    from scipy.optimize import minimize

    return minimize(
        fun,
        x0,
        jac=jac,
        method="SLSQP",
        constraints=constraints,
        bounds=bounds,
        options={"ftol": 1e-15, "maxiter": max_iterations},
    )


def _slsqp_min_norm(
    M: np.ndarray, target: np.ndarray, radii: np.ndarray, max_iterations: int
) -> _ConeSolution:
    """Largest ``t <= 1`` with ``t target`` achievable (feasibility), then the minimum norm."""
    m = radii.size
    Q, c, _ = _independent_rows(M, target)
    box = [(-r, r) for r in np.concatenate([radii, radii])]
    z_pinv = Q.T @ c
    mags = np.hypot(z_pinv[:m], z_pinv[m:])
    shrink = min(1.0, float(np.min(np.where(mags > 0, radii / np.maximum(mags, 1e-300), 1))))
    x0 = np.concatenate([shrink * z_pinv, [shrink]])
    Q1, c1, _ = _independent_rows(np.hstack([M, -target[:, None]]), np.zeros(M.shape[0]))
    grad_t = np.zeros(2 * m + 1)
    grad_t[-1] = -1.0
    phase1 = _slsqp(
        lambda x: -x[-1],
        lambda x: grad_t,
        x0,
        [_linear_eq(Q1, c1), _cone_constraint(radii, 1)],
        box + [(0.0, 1.0)],
        max_iterations,
    )
    iterations = int(phase1.nit)
    t_max = float(phase1.x[-1])
    # SLSQP's feasibility phase can stop (a "positive directional derivative" in its line
    # search, seen with scipy 1.17) at or just short of t = 1 on a feasible request: then the
    # minimum-norm solve runs and the caller's checks decide.  Only a clear shortfall of a
    # converged phase is taken as infeasible.
    if not phase1.success and t_max < 1.0 - 1e-6:
        return _ConeSolution(f"SLSQP: {phase1.message}", None, iterations)
    if t_max < 1.0 - 1e-6:
        return _ConeSolution("PrimalInfeasible", phase1.x[:-1], iterations)
    res = _slsqp(
        lambda z: float(z @ z),
        lambda z: 2.0 * z,
        phase1.x[:-1] / max(t_max, 1e-300),
        [_linear_eq(Q, c), _cone_constraint(radii, 0)],
        box,
        max_iterations,
    )
    iterations += int(res.nit)
    # A point SLSQP stopped at ("positive directional derivative" at rounding level) is kept:
    # the polish and the checks decide whether it is usable.
    status = "Solved" if res.success else f"stopped ({res.message})"
    return _ConeSolution(status, res.x, iterations)


def _slsqp_closest(
    M: np.ndarray, target: np.ndarray, L: np.ndarray, radii: np.ndarray, max_iterations: int
) -> _ConeSolution:
    K = L @ M
    k = L @ target

    def gap(z: np.ndarray) -> float:
        r = K @ z - k
        return float(r @ r)

    res = _slsqp(
        gap,
        lambda z: 2.0 * K.T @ (K @ z - k),
        np.zeros(2 * radii.size),
        [_cone_constraint(radii, 0)],
        [(-r, r) for r in np.concatenate([radii, radii])],
        max_iterations,
    )
    status = "Solved" if res.success else f"stopped ({res.message})"
    return _ConeSolution(status, res.x, int(res.nit))


def _clarabel_available() -> bool:
    try:
        import clarabel  # noqa: F401
    except ImportError:  # pragma: no cover - clarabel is a dependency
        return False
    return True


# ---------------------------------------------------------------------------- friction cones
def allocate_friction_limited(
    wrench: Any,
    normal_forces: Any,
    params: StageParameters,
    pose: Sequence[float] = (0.0, 0.0, 0.0),
    positions: Any = None,
    mu: float | None = None,
    *,
    tol: float = 1e-9,
    max_iterations: int = 500,
    method: str = "auto",
) -> AllocationResult:
    """Minimum-norm actuator forces for a wrench within the friction cones.

    Solves the second-order cone programme::

        minimise   sum_j |F_j|^2
        subject to E u = w,   |F_j| <= mu Fz_j  (j = 1 ... N)

    If ``G w`` (equation 77) already lies inside every cone it is the answer.  Otherwise the
    conic solver Clarabel solves the programme, posed in the actuators' centroid frame and in
    scaled units (forces / the problem's force scale, torque / rho), so that it is well
    conditioned; its answer is projected back onto ``E u = w``.  If the programme is infeasible
    the wrench cannot be produced by friction: the result is then the closest achievable
    wrench, minimising ``|W (E u - w)|^2`` over the cones with ``W = diag(1, 1, 1/rho)``,
    ``rho = sqrt(I/Ms)`` (torque compared as an equivalent force, i.e. the acceleration error
    measured at the radius of gyration), flagged infeasible.  ``method="slsqp"`` solves the same
    problems with scipy's SLSQP (slower, and kept as the fallback).

    Whatever the path, the result is called feasible only if ``E u`` reproduces ``w`` to
    ``tol`` (relative to the weighted wrench, the rounding of ``E u`` included) and every force
    lies in its cone to ``tol``.

    Parameters
    ----------
    wrench : array_like, shape (3,)
        Desired planar wrench ``(Fx [N], Fy [N], Tz [N m])``.
    normal_forces : array_like, shape (N,)
        Normal contact forces ``Fz_j`` of actuators 1-N [N], not negative (0: no contact).
    params : StageParameters
        Stage parameters (layout, ``Ms``, ``I``, ``friction_coefficient``).
    pose : sequence of float
        Stage pose ``(x_s [m], y_s [m], theta [rad])``.
    positions : array_like, shape (N, 2), optional
        Actuator positions ``(a_j, b_j)`` [m]; default ``params.actuator_positions()``.
    mu : float, optional
        Friction coefficient [-]; default ``params.friction_coefficient``.
    tol : float
        Relative tolerance on the wrench (relative to its weighted norm) and on the cones
        (relative to the largest of the weighted wrench norm and the cone radii).
    max_iterations : int
        Iteration limit of each solve.
    method : str
        One of :data:`ALLOCATION_METHODS`.

    Returns
    -------
    AllocationResult
        Forces, feasibility, achieved and residual wrench, message, iterations, solver.

    Raises
    ------
    ParameterError
        If an argument is not finite, has the wrong shape, or a normal force or ``mu`` is
        negative; the message names the argument.
    SingularLayoutError
        If all actuators stand at one point.
    """
    problem = _Problem(wrench, params, pose, positions, tol)
    n = problem.n
    fz = _check_array("normal_forces", normal_forces, (None,))
    if fz.size != n:
        raise ParameterError(
            f"normal_forces: expected one per actuator ({n}), got {fz.size} values"
        )
    if np.any(fz < 0.0):
        raise ParameterError(f"normal_forces: must not be negative, got {fz.tolist()} N")
    if mu is None:
        mu_value = problem.params.friction_coefficient
    else:
        mu_value = float(_check_array("mu", mu, ()))
        if mu_value < 0.0:
            raise ParameterError(f"mu: must not be negative, got {mu_value}")
    if int(max_iterations) < 1:
        raise ParameterError(f"max_iterations: must be at least 1, got {max_iterations}")
    max_iterations = int(max_iterations)
    if method not in ALLOCATION_METHODS:
        raise ParameterError(
            f"method: expected one of {', '.join(ALLOCATION_METHODS)}, got {method!r}"
        )

    w, weight, tol = problem.w, problem.weight, problem.tol
    radii = mu_value * fz
    scale = max(float(np.linalg.norm(weight * w)), float(radii.max()), 1e-300)
    cone_slack = tol * scale

    def inside_cones(u: np.ndarray) -> bool:
        f = unstack_forces(u)
        return bool(np.all(np.hypot(f[:, 0], f[:, 1]) <= radii + cone_slack))

    def result(
        u: np.ndarray, feasible: bool, message: str, iterations: int, solver: str
    ) -> AllocationResult:
        forces = unstack_forces(u)
        achieved = problem.achieved(u)
        magnitude = np.hypot(forces[:, 0], forces[:, 1])
        active = tuple(
            int(j + 1)
            for j in range(n)
            if radii[j] > 0.0 and magnitude[j] >= radii[j] - 1e-6 * scale
        )
        return AllocationResult(
            forces=_frozen(forces),
            feasible=feasible,
            achieved_wrench=_frozen(achieved),
            residual=_frozen(w - achieved),
            message=message,
            iterations=iterations,
            active_cones=active,
            cone_radii=_frozen(radii),
            solver=solver,
        )

    def feasible_result(
        u: np.ndarray, how: str, iterations: int, solver: str = "dual-newton"
    ) -> AllocationResult:
        forces = unstack_forces(u)
        at_limit = np.hypot(forces[:, 0], forces[:, 1]) >= radii - 1e-6 * scale
        active_list = [int(j + 1) for j in range(n) if at_limit[j] and radii[j] > 0]
        return result(
            u,
            True,
            f"friction-limited allocation: {describe} reproduced with the cones of actuators "
            f"{active_list} at their limit ({how})",
            iterations,
            solver,
        )

    describe = (
        f"wrench (Fx, Fy, Tz) = ({w[0]:.6g} N, {w[1]:.6g} N, {w[2]:.6g} N m) with friction "
        f"limits mu Fz = [{', '.join(f'{r:.6g}' for r in radii)}] N (mu = {mu_value:.6g})"
    )
    u_min_norm = problem.G @ w
    if not np.any(w):
        return result(np.zeros(2 * n), True, "zero wrench: zero forces", 0, "pseudo-inverse")
    if not problem.reproduces(u_min_norm):
        # The best-conditioned formula already misses: no solver can do better in floats.
        return result(
            u_min_norm,
            False,
            f"not reproduced: {describe}: {problem.accuracy_message(u_min_norm)}",
            0,
            "pseudo-inverse",
        )
    if inside_cones(u_min_norm):
        return result(
            u_min_norm,
            True,
            "minimum-norm allocation G w lies inside every friction cone",
            0,
            "pseudo-inverse",
        )

    pushing = np.flatnonzero(radii > 1e-14 * scale)
    m = pushing.size
    if m == 0:
        return result(
            np.zeros(2 * n),
            False,
            f"infeasible: {describe}: no actuator can transmit a tangential force",
            0,
            "none",
        )
    columns = np.concatenate([pushing, n + pushing])
    # Centroid frame and scaled units (see the docstring): E u = w  <=>  E_c u = T^-1 w.
    M = weight[:, None] * problem.E_c[:, columns]
    target = weight * problem.w_c / scale
    r_hat = radii[pushing] / scale
    # The pose-frame weighted residual is L (M z - target), L = W T(d) W^-1.
    rho = problem.rho
    L = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [problem.d[1] / rho, -problem.d[0] / rho, 1.0]])
    L_inv = np.array(
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-problem.d[1] / rho, problem.d[0] / rho, 1.0]]
    )

    def expand(z: np.ndarray) -> np.ndarray:
        u = np.zeros(2 * n)
        u[columns] = z * scale
        return u

    Q, c, lost = _independent_rows(M, target)
    consistent = lost <= tol * max(float(np.linalg.norm(target)), 1e-300)
    use_clarabel = method in ("auto", "clarabel") and _clarabel_available()
    solvers = (["clarabel"] if use_clarabel else []) + (
        ["slsqp"] if method == "slsqp" or (method == "auto") else []
    )
    iterations = 0
    notes: list[str] = []
    K, k_target = L @ M, L @ target
    if consistent and method == "auto":
        # Newton on the three-dimensional dual from the cone-free answer: a few steps when
        # the request is feasible; no convergence (infeasible, or a hard case) hands over to
        # the conic solver, which also certifies infeasibility.
        z, converged, nit = _polish_min_norm(Q, c, r_hat, c.copy(), max_iterations=15)
        iterations += nit
        if converged and z is not None:
            u = expand(z)
            if problem.reproduces(u) and inside_cones(u):
                return feasible_result(u, "dual Newton", iterations)

    def min_norm_attempt(name: str) -> tuple[AllocationResult | None, bool]:
        """The minimum-norm solve with solver ``name``: (feasible result or None, infeasible)."""
        nonlocal iterations
        if name == "clarabel":
            sol = _clarabel_min_norm(Q, c, r_hat, tol, max_iterations)
        else:
            sol = _slsqp_min_norm(M, target, r_hat, max_iterations)
        iterations += sol.iterations
        if sol.usable:
            eta = sol.multiplier if sol.multiplier is not None else c.copy()
            polished, _, _ = _polish_min_norm(Q, c, r_hat, eta)
            for z in (polished, sol.z + Q.T @ (c - Q @ sol.z)):
                if z is None:
                    continue
                u = expand(z)
                if problem.reproduces(u) and inside_cones(u):
                    note = "" if sol.solved else f"; {name} {sol.status}, answer checked"
                    return feasible_result(u, name + note, iterations, name), False
            notes.append(f"{name}'s answer ({sol.status}) failed the check")
        elif not sol.infeasible:
            # Undecided (e.g. SLSQP's feasibility phase stopped): the closest-wrench solve
            # decides, since a zero gap means feasible.
            notes.append(f"{name} stopped: {sol.status}")
        return None, sol.infeasible

    for name in solvers:
        # After the dual Newton did not converge the request is most likely infeasible, so
        # Clarabel goes straight to the closest wrench (one conic solve, not two).
        tried = False
        if consistent and not (name == "clarabel" and method == "auto"):
            tried = True
            found, _ = min_norm_attempt(name)
            if found is not None:
                return found
        # Infeasible (or no exact solution at all): the closest achievable wrench.
        if name == "clarabel":
            sol = _clarabel_closest(M, target, L_inv, r_hat, tol, max_iterations)
        else:
            sol = _slsqp_closest(M, target, L, r_hat, max_iterations)
        iterations += sol.iterations
        if not sol.usable:
            notes.append(f"{name} stopped: {sol.status}")
            continue
        z = sol.z
        polished = _polish_closest(K, k_target, r_hat, z)
        if polished is not None and np.linalg.norm(K @ polished - k_target) <= np.linalg.norm(
            K @ z - k_target
        ) * (1 + 1e-12):
            z = polished
        u = expand(z)
        if not inside_cones(u):
            notes.append(f"{name}'s closest wrench left the cones")
            continue
        if problem.reproduces(u):  # achievable after all: find the minimum-norm answer
            if consistent and not tried:
                found, _ = min_norm_attempt(name)
                if found is not None:
                    return found
            return feasible_result(
                u, f"{name}'s closest wrench; minimum norm not confirmed", iterations, name
            )
        achieved = problem.achieved(u)
        return result(
            u,
            False,
            f"infeasible: {describe} cannot be produced within the friction cones |F_j| <= "
            f"mu Fz_j; returning the closest achievable wrench ({achieved[0]:.6g} N, "
            f"{achieved[1]:.6g} N, {achieved[2]:.6g} N m)",
            iterations,
            name,
        )
    # Every solver failed: report the cone-clipped minimum-norm forces, honestly infeasible.
    f = unstack_forces(u_min_norm)
    mags = np.hypot(f[:, 0], f[:, 1])
    clip = np.where(mags > radii, radii / np.maximum(mags, 1e-300), 1.0)
    u = stack_forces(f * clip[:, None])
    return result(
        u,
        False,
        f"not solved: {describe}: {'; '.join(notes) or 'no solver available'}; returning the "
        f"minimum-norm forces clipped to the cones",
        iterations,
        "none",
    )
