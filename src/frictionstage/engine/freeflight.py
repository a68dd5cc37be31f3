"""Exact solution of the model while no tip is in contact (compiled templates).

With every tip off the stage, equations 25-51 fall apart into linear, constant-coefficient
pieces: each element is a damped oscillator driven by its voltage, ``Ma u'' + ba u' + u /
Cm = N e(t)`` with ``u = Cm Fcm`` (``z - Cm Fcm`` is a constant of the motion), and the
stage coasts, ``Ms v' = -bs v + F_load``.  For a harmonic drive (a Fourier series per
element, :class:`~frictionstage.drive.HarmonicCoefficients`) the closed-form solution
replaces numerical integration in these phases; the next contact start is the first upward
crossing of the closed-form tip height ``za_j(t) - gap``, located by a scan that also
catches an interior maximum (grazing contact), then refined to rounding.

The energy quadratures follow in closed form too: the element damping work is ``ba int
v^2`` (exact integrals of exponential products), the input work is that plus the change of
the elements' stored energy, and the bearing work is the external load's work minus the
stage's gain of kinetic energy.

These are templates compiled by :mod:`frictionstage.engine.core`; the drive's harmonic form and
the per-phase coefficients live in a :data:`FreeFlightWork` (made by
:func:`make_free_flight_work`).
"""

from __future__ import annotations

import cmath
import math
from collections import namedtuple

import numpy as np

from frictionstage.engine.layout import (
    I_FCZ,
    I_OMEGA,
    I_VX,
    I_VY,
    N_QUADRATURES,
    P_BA,
    P_BS,
    P_BTH,
    P_CM,
    P_GAP,
    P_INERTIA,
    P_J31,
    P_LOAD_X,
    P_MA,
    P_MS,
    P_NMOD,
    QO_BEARING_DAMPING,
    QO_COULOMB_FRICTION,
    QO_ELEMENT_DAMPING,
    QO_INPUT_WORK,
    QO_LEVER_ARM_MISMATCH,
    QO_VISCOUS_FRICTION,
)

__all__ = [
    "free_prepare",
    "free_state",
    "free_scan",
    "tip_gap_free",
    "FreeFlightWork",
    "make_free_flight_work",
]

FreeFlightWork = namedtuple(
    "FreeFlightWork",
    [
        # the drive's harmonic form: S, C (N, 3, H), D (N, 3), w (N)
        "h_sin", "h_cos", "h_off", "h_w",
        # the phase's solution: eigenvalues; per element the particular phasors (3N, H) and
        # homogeneous weights (3N, 2); per actuator the same combined for the tip height
        "lam", "bt", "a", "gb", "ga",
        # per element z = zc + ..., the constant of the motion q; per actuator the tip
        # height's constant part minus the gap
        "zc", "q", "gc",
        # scratch: exponents, factors and coefficients of v (H + 2), their integrals
        "mu", "ex", "c", "isame", "iconj",
        # the contact scan: per actuator
        "gprev", "dprev", "gnow", "dnow", "lo", "hi", "ew", "mw",
        # the state at the phase's start (a phase cut by the end of a call goes on from it
        # in the next call)
        "y0",
        # the scan's contact start: per actuator its time from the phase's start, or -1 (it
        # is kept while it lies beyond the end of a call: the next call needs no scan)
        "scan_roots",
    ],
)  # fmt: skip


def make_free_flight_work(n_actuators: int, harmonic=None, n_states: int = 1) -> FreeFlightWork:
    """The free-flight buffers for a drive's harmonic form (or one dummy harmonic), for a
    model of ``n_states`` states."""
    na = n_actuators
    if harmonic is not None:
        # writable C-ordered copies: a stepper changes them with the drive, and the loop is
        # compiled for C-ordered arrays (a DC drive's offsets come transposed: in their own
        # order they made numba compile the whole loop once more)
        h_sin = np.array(harmonic.sin_amplitude, dtype=np.float64, order="C")
        h_cos = np.array(harmonic.cos_amplitude, dtype=np.float64, order="C")
        h_off = np.array(harmonic.offset, dtype=np.float64, order="C")
        h_w = np.array(harmonic.angular_frequency, dtype=np.float64, order="C")
    else:
        h_sin = np.zeros((na, 3, 1))
        h_cos = np.zeros((na, 3, 1))
        h_off = np.zeros((na, 3))
        h_w = np.ones(na)
    nh = h_sin.shape[2]
    c = np.complex128
    return FreeFlightWork(
        h_sin=h_sin,
        h_cos=h_cos,
        h_off=h_off,
        h_w=h_w,
        lam=np.zeros(2, c),
        bt=np.zeros((3 * na, nh), c),
        a=np.zeros((3 * na, 2), c),
        gb=np.zeros((na, nh), c),
        ga=np.zeros((na, 2), c),
        zc=np.zeros(3 * na),
        q=np.zeros(3 * na),
        gc=np.zeros(na),
        mu=np.zeros(nh + 2, c),
        ex=np.zeros(nh + 2, c),
        c=np.zeros(nh + 2, c),
        isame=np.zeros((nh + 2, nh + 2), c),
        iconj=np.zeros((nh + 2, nh + 2), c),
        gprev=np.zeros(na),
        dprev=np.zeros(na),
        gnow=np.zeros(na),
        dnow=np.zeros(na),
        lo=np.zeros(na),
        hi=np.zeros(na),
        ew=np.zeros(na, c),
        mw=np.zeros(na, c),
        y0=np.zeros(n_states),
        scan_roots=np.full(na, -1.0),
    )


def free_offsets(n_act):  # pragma: no cover - compiled
    """The state offsets of a model of ``n_act`` actuators (as
    :class:`~frictionstage.engine.layout.StateLayout`): element velocities, compliance forces
    and elongations, the stage pose, the quadratures and the first state after them.

    The free-flight templates take the number of actuators from their arrays and these
    offsets from it, so that one compiled free flight serves every number of actuators.
    """
    i_v = I_FCZ + n_act
    i_fcm = i_v + 3 * n_act
    i_z = i_fcm + 3 * n_act
    i_x = i_z + 3 * n_act
    q0 = i_x + 3
    return i_v, i_fcm, i_z, i_x, q0, q0 + N_QUADRATURES


def free_prepare(t0, y0, P, ff):  # pragma: no cover - compiled
    """Set up the closed-form solution from state ``y0`` at ``t0`` (into ``ff.*``).

    The drive's harmonic form is in ``ff.h_sin``, ``ff.h_cos`` (N, 3, H), ``ff.h_off`` (N,
    3) and ``ff.h_w`` (N,).  Returns False when the element oscillator is critically damped
    (repeated eigenvalue), where the caller must integrate numerically instead.
    """
    ma = P[P_MA]
    cm = P[P_CM]
    nmod = P[P_NMOD]
    ba = P[P_BA]
    k = 1.0 / cm
    disc = ba * ba - 4.0 * ma * k
    if abs(disc) <= 1e-9 * (ba * ba + 4.0 * ma * k):
        return False
    if disc < 0.0:
        lam1 = complex(-ba / (2.0 * ma), math.sqrt(-disc) / (2.0 * ma))
        lam2 = lam1.conjugate()
    else:
        sq = math.sqrt(disc)
        lam1 = complex((-ba + sq) / (2.0 * ma), 0.0)
        lam2 = complex((-ba - sq) / (2.0 * ma), 0.0)
    ff.lam[0] = lam1
    ff.lam[1] = lam2
    nh = ff.h_sin.shape[2]
    n_act = ff.h_w.shape[0]
    i_v, i_fcm, i_z, _, _, _ = free_offsets(n_act)
    for j in range(n_act):
        w = ff.h_w[j]
        ga1 = 0j
        ga2 = 0j
        gconst = 0.0
        for kk in range(nh):
            ff.gb[j, kk] = 0j
        for i in range(3):
            e = 3 * j + i
            v0 = y0[i_v + e]
            fcm0 = y0[i_fcm + e]
            z0 = y0[i_z + e]
            q = z0 - cm * fcm0  # constant of the motion
            u_d = nmod * cm * ff.h_off[j, i]
            up0 = u_d
            upd0 = 0.0
            jw = P[P_J31 + i]
            for kk in range(nh):
                kw = (kk + 1) * w
                rot = cmath.exp(complex(0.0, kw * t0))
                den = complex(k - ma * kw * kw, ba * kw)
                bt = nmod * complex(ff.h_cos[j, i, kk], -ff.h_sin[j, i, kk]) / den * rot
                ff.bt[e, kk] = bt
                up0 += bt.real
                upd0 += (complex(0.0, kw) * bt).real
                ff.gb[j, kk] += jw * bt
            uh0 = cm * fcm0 - up0
            uhd0 = v0 - upd0
            a1 = (uhd0 - lam2 * uh0) / (lam1 - lam2)
            a2 = uh0 - a1
            ff.a[e, 0] = a1
            ff.a[e, 1] = a2
            # z = zc + sum_k Re(bt_k e^{i k w tau}) + Re(a1 e^{l1 tau} + a2 e^{l2 tau})
            ff.zc[e] = q + u_d
            ff.q[e] = q
            ga1 += jw * a1
            ga2 += jw * a2
            gconst += jw * (q + u_d)
        ff.ga[j, 0] = ga1
        ff.ga[j, 1] = ga2
        ff.gc[j] = gconst - P[P_GAP]
    return True


def tip_gap_free(tau, j, ff):  # pragma: no cover - compiled
    """(za_j - gap, d/dt za_j) at tau after the phase start."""
    lam1 = ff.lam[0]
    lam2 = ff.lam[1]
    w = ff.h_w[j]
    ew = cmath.exp(complex(0.0, w * tau))
    e1 = cmath.exp(lam1 * tau)
    e2 = e1.conjugate() if lam2 == lam1.conjugate() else cmath.exp(lam2 * tau)
    ga1 = ff.ga[j, 0] * e1
    ga2 = ff.ga[j, 1] * e2
    g = ff.gc[j] + ga1.real + ga2.real
    gd = (lam1 * ga1).real + (lam2 * ga2).real
    ek = ew
    for kk in range(ff.h_sin.shape[2]):
        gb = ff.gb[j, kk] * ek
        g += gb.real
        gd += (complex(0.0, (kk + 1) * w) * gb).real
        ek *= ew
    return g, gd


def _int_exp(nu, tau, e_nu):  # pragma: no cover - compiled
    """Integral of exp(nu s) for s in [0, tau], given e_nu = exp(nu tau)."""
    x = nu * tau
    if abs(x) < 1e-3:
        return tau * (1.0 + x / 2.0 + x * x / 6.0 + x * x * x / 24.0 + x * x * x * x / 120.0)
    return (e_nu - 1.0) / nu


# Long on purpose: the closed-form state, one block per group of states, written out
# so that numba keeps it in registers.
def free_state(tau, t0, y0, P, ff, out):  # pragma: no cover - compiled
    """The full state (with quadratures) at ``t0 + tau`` of a free-flight phase."""
    ms = P[P_MS]
    inertia = P[P_INERTIA]
    ma = P[P_MA]
    cm = P[P_CM]
    bs = P[P_BS]
    bth = P[P_BTH]
    ba = P[P_BA]
    lam1 = ff.lam[0]
    lam2 = ff.lam[1]
    e1 = cmath.exp(lam1 * tau)
    e2 = e1.conjugate() if lam2 == lam1.conjugate() else cmath.exp(lam2 * tau)
    nh = ff.h_sin.shape[2]
    nm = nh + 2
    mus = ff.mu
    ex = ff.ex
    cs = ff.c
    i_same = ff.isame
    i_conj = ff.iconj
    d_el = 0.0
    e_el0 = 0.0
    e_el1 = 0.0
    n_act = ff.h_w.shape[0]
    i_v, i_fcm, i_z, i_x, q0, n_core = free_offsets(n_act)
    for j in range(n_act):
        w = ff.h_w[j]
        if j == 0 or w != ff.h_w[j - 1]:
            # Integrals of exp((mu_m + mu_n) s) and exp((mu_m + conj mu_n) s), shared by the
            # elements of actuators with this frequency.
            ew = cmath.exp(complex(0.0, w * tau))
            ek = ew
            for kk in range(nh):
                mus[kk] = complex(0.0, (kk + 1) * w)
                ex[kk] = ek
                ek *= ew
            mus[nh] = lam1
            mus[nh + 1] = lam2
            ex[nh] = e1
            ex[nh + 1] = e2
            for m in range(nm):
                for n in range(nm):
                    i_same[m, n] = _int_exp(mus[m] + mus[n], tau, ex[m] * ex[n])
                    i_conj[m, n] = _int_exp(
                        mus[m] + mus[n].conjugate(), tau, ex[m] * ex[n].conjugate()
                    )
        for i in range(3):
            e = 3 * j + i
            a1 = ff.a[e, 0]
            a2 = ff.a[e, 1]
            z = ff.zc[e] + (a1 * e1).real + (a2 * e2).real
            v = (lam1 * a1 * e1).real + (lam2 * a2 * e2).real
            for kk in range(nh):
                term = ff.bt[e, kk] * ex[kk]
                z += term.real
                v += (mus[kk] * term).real
                cs[kk] = mus[kk] * ff.bt[e, kk]
            cs[nh] = lam1 * a1
            cs[nh + 1] = lam2 * a2
            u = z - ff.q[e]
            out[i_v + e] = v
            out[i_fcm + e] = u / cm
            out[i_z + e] = z
            # ba * int v^2 with v = sum_m Re(c_m exp(mu_m s)).
            acc = 0.0
            for m in range(nm):
                for n in range(nm):
                    acc += (
                        0.5
                        * (
                            cs[m] * cs[n] * i_same[m, n] + cs[m] * cs[n].conjugate() * i_conj[m, n]
                        ).real
                    )
            d_el += ba * acc
            v0 = y0[i_v + e]
            e_el0 += 0.5 * ma * v0 * v0 + 0.5 * cm * y0[i_fcm + e] * y0[i_fcm + e]
            e_el1 += 0.5 * ma * v * v + 0.5 * u * u / cm
    # the stage coasts under the bearings and the external load
    kin0 = 0.5 * ms * (y0[I_VX] ** 2 + y0[I_VY] ** 2) + 0.5 * inertia * y0[I_OMEGA] ** 2
    load_work = 0.0
    for c in range(3):
        mass = ms if c < 2 else inertia
        damping = bs if c < 2 else bth
        force = P[P_LOAD_X + c]
        v0 = y0[I_VX + c]
        if damping > 0.0:
            rate = damping / mass
            v_inf = force / damping
            decay = math.expm1(-rate * tau)  # exp(-rate tau) - 1
            out[I_VX + c] = v_inf + (v0 - v_inf) * (1.0 + decay)
            dx = v_inf * tau - (v0 - v_inf) * decay / rate
        else:
            out[I_VX + c] = v0 + force * tau / mass
            dx = v0 * tau + 0.5 * force * tau * tau / mass
        out[i_x + c] = y0[i_x + c] + dx
        load_work += force * dx
    kin1 = 0.5 * ms * (out[I_VX] ** 2 + out[I_VY] ** 2) + 0.5 * inertia * out[I_OMEGA] ** 2
    for j in range(n_act):
        out[I_FCZ + j] = y0[I_FCZ + j]
    out[q0 + QO_INPUT_WORK] = y0[q0 + QO_INPUT_WORK] + d_el + (e_el1 - e_el0) + load_work
    out[q0 + QO_ELEMENT_DAMPING] = y0[q0 + QO_ELEMENT_DAMPING] + d_el
    out[q0 + QO_BEARING_DAMPING] = y0[q0 + QO_BEARING_DAMPING] + load_work + (kin0 - kin1)
    out[q0 + QO_COULOMB_FRICTION] = y0[q0 + QO_COULOMB_FRICTION]
    out[q0 + QO_VISCOUS_FRICTION] = y0[q0 + QO_VISCOUS_FRICTION]
    out[q0 + QO_LEVER_ARM_MISMATCH] = y0[q0 + QO_LEVER_ARM_MISMATCH]
    for k in range(n_core, y0.shape[0]):  # the friction law's states are frozen off contact
        out[k] = y0[k]


def _bracket_root(lo, hi, j, ff):  # pragma: no cover - compiled
    """Upward crossing of za_j - gap in [lo, hi] (g(lo) < 0 <= g(hi)); returns a point on
    the contact side (g >= 0) within a few rounding steps of the root.

    Newton's method on the closed form (the slope is exact), kept inside the bracket, with
    bisection whenever a Newton step would leave it.
    """
    glo, _ = tip_gap_free(lo, j, ff)
    ghi, _ = tip_gap_free(hi, j, ff)
    x = hi - ghi * (hi - lo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
    if not (lo < x < hi):
        x = 0.5 * (lo + hi)
    for _ in range(100):
        g, d = tip_gap_free(x, j, ff)
        if g >= 0.0:
            hi = x
        else:
            lo = x
        ulp = np.nextafter(hi, np.inf) - hi
        if hi - lo <= 4.0 * ulp:
            break
        xn = x - g / d if d > 0.0 else 0.5 * (lo + hi)
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= 2.0 * ulp:
            # Converged: settle on the contact side.
            xs = xn
            for _ in range(16):
                gs, _ = tip_gap_free(xs, j, ff)
                if gs >= 0.0:
                    return xs if xs < hi else hi
                xs = np.nextafter(xs, np.inf)
            return hi
        x = xn
    return hi


def _gaps_from(ew, e1, e2, ff, g, gd):  # pragma: no cover - compiled
    """Tip heights minus gap and their slopes from the phase factors ``ew[j] = e^{i w_j
    tau}``, ``e1 = e^{l1 tau}``, ``e2 = e^{l2 tau}``."""
    lam1 = ff.lam[0]
    lam2 = ff.lam[1]
    nh = ff.h_sin.shape[2]
    for j in range(ff.h_w.shape[0]):
        w = ff.h_w[j]
        ga1 = ff.ga[j, 0] * e1
        ga2 = ff.ga[j, 1] * e2
        gj = ff.gc[j] + ga1.real + ga2.real
        gdj = (lam1 * ga1).real + (lam2 * ga2).real
        ek = ew[j]
        for kk in range(nh):
            gb = ff.gb[j, kk] * ek
            gj += gb.real
            gdj += (complex(0.0, (kk + 1) * w) * gb).real
            ek *= ew[j]
        g[j] = gj
        gd[j] = gdj


# Long on purpose: the scan for the first contact start evaluates every tip's height and
# its rate at every grid point in one loop, with no calls inside it.
def free_scan(tau_start, tau_max, grid, ff, simultaneity, roots):  # pragma: no cover
    """First contact start within (tau_start, tau_max] of a free-flight phase (times from
    the phase's start).

    Scans the grid ``k grid`` of the phase; between grid points a sign change of ``za -
    gap`` or an interior maximum (sign change of its derivative from + to -) that reaches
    the gap brackets a root.  Returns the time of the first root, -1 if there is none, or
    -inf if none can come any more (the transients have died out below the gap, see below);
    ``roots[j]`` receives each actuator's root if it lies within ``simultaneity`` of the
    first (else -1).  The grid's exponentials advance by multiplication (one complex
    product per factor), anchored by direct evaluation at the first and every 64th point.
    A scan that starts past the phase's start (a phase that goes on in a new call of the
    loop) visits the same grid points as one scan from the start would.
    """
    n_act = ff.h_w.shape[0]
    for j in range(n_act):
        roots[j] = -1.0
    g_prev = ff.gprev
    d_prev = ff.dprev
    g_now = ff.gnow
    d_now = ff.dnow
    lo_b = ff.lo
    hi_b = ff.hi
    ew = ff.ew
    mw = ff.mw
    lam1 = ff.lam[0]
    lam2 = ff.lam[1]
    # An oscillating element's second transient is the conjugate of its first: its factors
    # are the conjugates of the first's (the conjugate of a product is the product of the
    # conjugates, to the bit).
    conj = lam2 == lam1.conjugate()
    for j in range(n_act):
        ew[j] = cmath.exp(complex(0.0, ff.h_w[j] * tau_start))
        mw[j] = cmath.exp(complex(0.0, ff.h_w[j] * grid))
    e1 = cmath.exp(lam1 * tau_start)
    e2 = e1.conjugate() if conj else cmath.exp(lam2 * tau_start)
    m1 = cmath.exp(lam1 * grid)
    m2 = m1.conjugate() if conj else cmath.exp(lam2 * grid)
    # A phase can stop early (see below) only if every tip's steady oscillation stays
    # below the gap: its peak is fixed for the phase.
    may_quiet = True
    for j in range(n_act):
        peak = ff.gc[j]
        for kk in range(ff.h_sin.shape[2]):
            peak += abs(ff.gb[j, kk])
        if not peak < 0.0:
            may_quiet = False
    _gaps_from(ew, e1, e2, ff, g_prev, d_prev)
    s_prev = tau_start
    k_first = int(math.floor(tau_start / grid)) + 1
    nsteps = int(math.ceil(tau_max / grid))
    if nsteps < k_first:
        nsteps = k_first
    for kstep in range(k_first, nsteps + 1):
        if kstep == nsteps:
            s = tau_max
            for j in range(n_act):
                ew[j] = cmath.exp(complex(0.0, ff.h_w[j] * s))
            e1 = cmath.exp(lam1 * s)
            e2 = e1.conjugate() if conj else cmath.exp(lam2 * s)
        else:
            s = kstep * grid
            if kstep % 64 == 0 or (kstep == k_first and tau_start > 0.0):
                # re-anchor against drift of the products (and off the grid's start)
                for j in range(n_act):
                    ew[j] = cmath.exp(complex(0.0, ff.h_w[j] * s))
                e1 = cmath.exp(lam1 * s)
                e2 = e1.conjugate() if conj else cmath.exp(lam2 * s)
            else:
                for j in range(n_act):
                    ew[j] *= mw[j]
                e1 *= m1
                e2 = e1.conjugate() if conj else e2 * m2
        _gaps_from(ew, e1, e2, ff, g_now, d_now)
        found = False
        for j in range(n_act):
            g = g_now[j]
            d = d_now[j]
            lo_b[j] = -1.0
            hi_b[j] = -1.0
            if g_prev[j] < 0.0 and g >= 0.0:
                lo_b[j] = s_prev
                hi_b[j] = s
            elif g_prev[j] < 0.0 and d_prev[j] > 0.0 and d < 0.0:
                # interior maximum: locate it on the derivative
                a = s_prev
                b = s
                for _ in range(100):
                    m = 0.5 * (a + b)
                    if m <= a or m >= b:
                        break
                    _, dm = tip_gap_free(m, j, ff)
                    if dm > 0.0:
                        a = m
                    else:
                        b = m
                gmax, _ = tip_gap_free(b, j, ff)
                if gmax >= 0.0:
                    lo_b[j] = s_prev
                    hi_b[j] = b
            if hi_b[j] >= 0.0:
                found = True
            g_prev[j] = g
            d_prev[j] = d
        if found:
            # The first root; tips that cross within `simultaneity` of it switch with it
            # (checked at its two sides instead of solving for each root).
            first = -1.0
            for j in range(n_act):
                if hi_b[j] < 0.0:
                    continue
                if first < 0.0:
                    first = _bracket_root(lo_b[j], hi_b[j], j, ff)
                    roots[j] = first
                    continue
                ga, _ = tip_gap_free(first - simultaneity, j, ff)
                gb, _ = tip_gap_free(first + simultaneity, j, ff)
                if ga < 0.0 <= gb:
                    roots[j] = first
                elif ga >= 0.0:
                    r = _bracket_root(lo_b[j], min(hi_b[j], first), j, ff)
                    roots[j] = r
                    first = r
                else:
                    roots[j] = _bracket_root(lo_b[j], hi_b[j], j, ff)
            for j in range(n_act):
                if roots[j] >= 0.0 and roots[j] - first > simultaneity:
                    roots[j] = -1.0
            return first
        # Nothing can reach the gap any more once the transients have died out and the
        # steady oscillation stays below it: stop scanning.
        if not may_quiet:
            s_prev = s
            continue
        a1 = abs(e1)
        a2 = abs(e2)
        quiet = True
        for j in range(n_act):
            peak = ff.gc[j]
            for kk in range(ff.h_sin.shape[2]):
                peak += abs(ff.gb[j, kk])
            trans = abs(ff.ga[j, 0]) * a1 + abs(ff.ga[j, 1]) * a2
            if not (peak < 0.0 and trans < 1e-3 * (-peak)):
                quiet = False
                break
        if quiet:
            return -np.inf
        s_prev = s
    return -1.0
