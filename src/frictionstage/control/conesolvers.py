"""The conic programmes of the friction-limited allocation, solved by Clarabel or SLSQP.

:func:`frictionstage.control.frictionlimited.allocate_friction_limited` poses two problems in
scaled units over the forces ``z = [zx (m), zy (m)]`` of the ``m`` actuators that push, each
inside its disc ``|(zx_j, zy_j)| <= r_j``: the minimum-norm forces with ``Q z = c`` and the
closest achievable wrench, ``min |L (M z - target)|``.  Each is solved here by the conic solver
Clarabel (``_clarabel_*``) or by scipy's SLSQP (``_slsqp_*``, the fallback); the answer is a
:class:`_ConeSolution`, which the dual Newton polish
(:mod:`~frictionstage.control.dualnewton`) and the caller's checks then decide on.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np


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
