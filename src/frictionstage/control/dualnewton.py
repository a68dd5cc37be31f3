"""Newton's method on the three-dimensional duals of the friction-limited allocation.

An interior-point answer is accurate in the objective, but the point itself only to about the
square root of that (the objective is strongly convex): some 1e-6.  Both problems of
:mod:`~frictionstage.control.conesolvers` (the minimum-norm forces, the closest wrench) have a
dual of the wrench's three dimensions that Newton's method solves to rounding in a few steps
from the solver's answer; the primal forces follow from the dual in closed form.  From the
cone-free answer it is also the allocation's first try, a few microseconds for a feasible
request (the minimum-norm loop is compiled).
"""

from __future__ import annotations

import math

import numpy as np

from frictionstage.engine.jitcache import cached_njit

_EPS = float(np.finfo(float).eps)


def _dual_hessian(
    Kx: np.ndarray, Ky: np.ndarray, vx: np.ndarray, vy: np.ndarray, weight: np.ndarray
) -> np.ndarray:
    """``sum_j weight_j K_j (I - v_j v_j^T / |v_j|^2) K_j^T`` with ``K_j = [Kx_j, Ky_j]``."""
    mag = np.maximum(np.hypot(vx, vy), 1e-300)
    along = Kx * (vx / mag) + Ky * (vy / mag)
    return (Kx * weight) @ Kx.T + (Ky * weight) @ Ky.T - (along * weight) @ along.T


@cached_njit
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


@cached_njit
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


@cached_njit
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
