"""Dormand-Prince 8(5,3): the step, its error norm, the dense output and roots on it.

Templates for numba (compiled into the one loop by :mod:`frictionstage.engine.core`, like every
module of the engine's loop).  :func:`dop853_step` takes one step and returns its error norm
(:func:`error_norm`, the RMS over the physical states and the model options' own states of
``err / (atol + rtol |y|)``; the energy quadratures ride along without error control),
:func:`dense_coefficients` the coefficients of the accepted step's 7th-order dense output
(:func:`dense_eval`, :func:`dense_scalar`).  Their sums over the stages are written out
in :mod:`frictionstage.engine.dop853sums` (generated from SciPy's tableau, the one here, by
:mod:`frictionstage.engine.dop853gen`).  :func:`first_root` finds the first crossing of
a scalar combination of the states on the dense output, :func:`hermite_extremum` an interior
extremum of a cubic Hermite estimate (a grazing contact's test before the dense output).

A step is the tuple :data:`~frictionstage.engine.integrate.Step` ``(t, h, y, mode)``: its
start, size, start state and contact mode.
"""

from __future__ import annotations

import math

import numpy as np

from frictionstage.engine.dop853sums import dense_rows, new_solution, stage_sum
from frictionstage.engine.kernels import rhs_call
from frictionstage.engine.layout import SS_DENSE, SS_RHS

__all__ = ["dense_eval", "dense_scalar", "dop853_step", "dense_coefficients", "first_root"]


def _load_dop853_coefficients():
    """SciPy's DOP853 coefficient module, loaded on its own.

    Importing it the usual way imports all of ``scipy.integrate`` (a third of a second at
    start-up); the file itself only needs NumPy.
    """
    import importlib.util
    from pathlib import Path

    spec = importlib.util.find_spec("scipy")
    if spec is None or not spec.submodule_search_locations:
        from scipy.integrate._ivp import dop853_coefficients

        return dop853_coefficients
    path = (
        Path(spec.submodule_search_locations[0]) / "integrate" / "_ivp" / "dop853_coefficients.py"
    )
    loader_spec = importlib.util.spec_from_file_location("_frictionstage_dop853", path)
    if loader_spec is None or loader_spec.loader is None or not path.exists():
        from scipy.integrate._ivp import dop853_coefficients

        return dop853_coefficients
    module = importlib.util.module_from_spec(loader_spec)
    loader_spec.loader.exec_module(module)
    return module


_dop = _load_dop853_coefficients()

# Butcher tableau of DOP853 (Hairer, Norsett, Wanner), as SciPy ships it.
_NS = _dop.N_STAGES  # 12
_A = np.ascontiguousarray(_dop.A[:, :], dtype=np.float64)  # (16, 16) incl. dense stages
_B = np.ascontiguousarray(_dop.B, dtype=np.float64)
_C = np.ascontiguousarray(_dop.C, dtype=np.float64)
_E3 = np.ascontiguousarray(_dop.E3, dtype=np.float64)
_E5 = np.ascontiguousarray(_dop.E5, dtype=np.float64)
_D = np.ascontiguousarray(_dop.D, dtype=np.float64)  # (4, 16)
_NEXT = _dop.N_STAGES_EXTENDED  # 16
_IPOW = _dop.INTERPOLATOR_POWER  # 7


# ---------------------------------------------------------------------------- dense output
def dense_eval(x, y_old, F, out):  # pragma: no cover - compiled
    """DOP853 dense output at the fraction x of the step (as SciPy's Dop853DenseOutput)."""
    n = y_old.shape[0]
    for k in range(n):
        acc = 0.0
        for i in range(_IPOW):
            acc += F[_IPOW - 1 - i, k]
            if i % 2 == 0:
                acc *= x
            else:
                acc *= 1.0 - x
        out[k] = acc + y_old[k]


def dense_scalar(x, g_old, Fg):  # pragma: no cover - compiled
    """The dense output of one scalar combination of the states (coefficients ``Fg``)."""
    acc = 0.0
    for i in range(_IPOW):
        acc += Fg[_IPOW - 1 - i]
        if i % 2 == 0:
            acc *= x
        else:
            acc *= 1.0 - x
    return acc + g_old


def hermite_extremum(g0, g1, d0, d1, h):  # pragma: no cover - compiled
    """Interior extrema of the cubic Hermite through (g0, d0), (g1, d1) on a step of h.

    Returns (has_max, max_value, has_min, min_value).
    """
    # H(s) = c0 + c1 s + c2 s^2 + c3 s^3 on s in [0, 1], derivatives scaled by h.
    m0 = h * d0
    m1 = h * d1
    c1 = m0
    c2 = 3.0 * (g1 - g0) - 2.0 * m0 - m1
    c3 = 2.0 * (g0 - g1) + m0 + m1
    has_max = False
    has_min = False
    vmax = -1e300
    vmin = 1e300
    # H'(s) = c1 + 2 c2 s + 3 c3 s^2
    qa = 3.0 * c3
    qb = 2.0 * c2
    qc = c1
    r0 = -1.0
    r1 = -1.0
    if abs(qa) < 1e-300:
        if abs(qb) > 0.0:
            r0 = -qc / qb
    else:
        disc = qb * qb - 4.0 * qa * qc
        if disc >= 0.0:
            sq = math.sqrt(disc)
            r0 = (-qb - sq) / (2.0 * qa)
            r1 = (-qb + sq) / (2.0 * qa)
    for r in range(2):
        s = r0 if r == 0 else r1
        if 0.0 < s < 1.0:
            val = g0 + c1 * s + c2 * s * s + c3 * s * s * s
            curv = qb + 2.0 * qa * s
            if curv < 0.0:
                has_max = True
                if val > vmax:
                    vmax = val
            else:
                has_min = True
                if val < vmin:
                    vmin = val
    return has_max, vmax, has_min, vmin


def _crosses(g_lo, g_hi, upward):  # pragma: no cover - compiled
    """Whether g crosses between the end values ``g_lo`` and ``g_hi`` of a bracket in the
    given direction (upward: from < 0 to >= 0)."""
    return (g_lo < 0.0 and g_hi >= 0.0) if upward else (g_lo >= 0.0 and g_hi < 0.0)


def _crossing(lo, hi, upward, g_old, Fg):  # pragma: no cover - compiled
    """The crossing of the dense g in the bracket [lo, hi] (one that :func:`_crosses`) in
    the given direction, bisected to rounding: the right end of the final bracket."""
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        gm = dense_scalar(mid, g_old, Fg)
        new_side = (gm >= 0.0) if upward else (gm < 0.0)
        if new_side:
            hi = mid
        else:
            lo = mid
    return hi


def first_root(g_old, Fg, gd_old, Fgd, upward, nsub):  # pragma: no cover - compiled
    """First crossing of the dense g on (0, 1] in the given direction, as a step fraction.

    ``upward``: a crossing from < 0 to >= 0 (contact start); otherwise from >= 0 to < 0.
    Each of the ``nsub`` sub-intervals is split first at an interior extremum (a sign
    change of the dense derivative, bisected) so that a crossing pair inside one
    sub-interval is not missed.  Returns -1 if none; otherwise the right end of the final
    bracket (on the new mode's side).
    """
    prev_s = 0.0
    prev_d = dense_scalar(0.0, gd_old, Fgd)
    g_prev = dense_scalar(0.0, g_old, Fg)
    for k in range(1, nsub + 1):
        s = k / nsub
        d = dense_scalar(s, gd_old, Fgd)
        start = prev_s
        if (prev_d > 0.0 and d < 0.0) or (prev_d < 0.0 and d > 0.0):
            lo = prev_s
            hi = s
            dlo = prev_d
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                dm = dense_scalar(mid, gd_old, Fgd)
                if (dm > 0.0) == (dlo > 0.0):
                    lo = mid
                    dlo = dm
                else:
                    hi = mid
                if hi - lo < 1e-15:
                    break
            m = 0.5 * (lo + hi)
            gm = dense_scalar(m, g_old, Fg)
            if _crosses(g_prev, gm, upward):
                return _crossing(prev_s, m, upward, g_old, Fg)
            start = m
            g_prev = gm
        gv = dense_scalar(s, g_old, Fg)
        if _crosses(g_prev, gv, upward):
            return _crossing(start, s, upward, g_old, Fg)
        g_prev = gv
        prev_s = s
        prev_d = d
    return -1.0


# ---------------------------------------------------------------------------- the step
def stage_input(s, y, K, h, tmp, sh):  # pragma: no cover - compiled
    """The stage inputs of the shape's right-hand side (``sh``: the loop's
    :data:`~frictionstage.engine.kernels.Shape`)."""
    if sh.fast:
        stage_sum(s, y, K, h, tmp, (sh.i_z, sh.i_x))
    else:  # every state (the last two are written twice, alike)
        n = y.shape[0]
        stage_sum(s, y, K, h, tmp, (n, n - 2))


def error_norm(h, y, rk, atol, rtol, counts):  # pragma: no cover - compiled
    """DOP853's combined 5th/3rd-order error estimate (as SciPy's) of the step of size h
    from ``y`` to ``rk.ynew``, from the estimates ``rk.e5`` and ``rk.e3`` that
    :func:`~frictionstage.engine.dop853sums.new_solution` wrote: the RMS over the physical
    states (``counts = (n_phys, n_core)``: the first ``n_phys``) and the model options'
    states (from ``n_core``; the quadratures between are not controlled)."""
    n_phys, n_core = counts
    ynew = rk.ynew
    e5 = rk.e5
    e3 = rk.e3
    n = y.shape[0]
    err5 = 0.0
    err3 = 0.0
    for k in range(n_phys):
        sc = atol[k] + rtol * max(abs(y[k]), abs(ynew[k]))
        a = e5[k] / sc
        b = e3[k] / sc
        err5 += a * a
        err3 += b * b
    for k in range(n_core, n):
        sc = atol[k] + rtol * max(abs(y[k]), abs(ynew[k]))
        a = e5[k] / sc
        b = e3[k] / sc
        err5 += a * a
        err3 += b * b
    if err5 == 0.0 and err3 == 0.0:
        return 0.0
    denom = err5 + 0.01 * err3
    return abs(h) * err5 / math.sqrt(denom * (n_phys + n - n_core))


def dop853_step(step, f, cfg, rk, rw, stats):  # pragma: no cover - compiled
    """One DOP853 step (``step``: t, h, y, mode) with ``f = RHS(t, y)``: the solution into
    ``rk.ynew``, the stages into ``rk.K`` (``K[_NS]`` the right-hand side at the new point).
    Returns (error norm, finite)."""
    # (the tuples' members are bound once, before the loops)
    t = step.t
    h = step.h
    y = step.y
    mode = step.mode
    K = rk.K
    tmp = rk.tmp
    ynew = rk.ynew
    sh = cfg.shape
    n = y.shape[0]
    for k in range(n):
        K[0, k] = f[k]
    for s in range(1, _NS):
        stage_input(s, y, K, h, tmp, sh)
        rhs_call(t + _C[s] * h, tmp, mode, cfg, K[s], rw)
    new_solution(y, K, h, ynew, rk.e5, rk.e3)
    rhs_call(t + h, ynew, mode, cfg, K[_NS], rw)
    stats[SS_RHS] += _NS
    for k in range(n):
        if not math.isfinite(ynew[k]):
            return 1e10, False
    return error_norm(h, y, rk, cfg.atol, cfg.rtol, (sh.n_phys, sh.n_core)), True


def dense_coefficients(step, cfg, rk, rw, stats):  # pragma: no cover - compiled
    """The extra stages and the coefficients ``rk.F`` of the 7th-order dense output of the
    accepted ``step`` (as SciPy's DOP853)."""
    t = step.t
    h = step.h
    y = step.y
    mode = step.mode
    K = rk.K
    F = rk.F
    tmp = rk.tmp
    ynew = rk.ynew
    sh = cfg.shape
    for s in range(_NS + 1, _NEXT):
        stage_input(s, y, K, h, tmp, sh)
        rhs_call(t + _C[s] * h, tmp, mode, cfg, K[s], rw)
    stats[SS_RHS] += _NEXT - _NS - 1
    stats[SS_DENSE] += 1
    dense_rows(y, K, h, ynew, F)
