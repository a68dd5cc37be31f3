"""Hybrid integrator: Dormand-Prince 8(5,3) with dense output and contact-event location.

The stepping loop, the error control, the dense output and the location of every contact
start and end run in compiled code (numba, built per model by :mod:`frictionstage.engine.core`);
Python only hands over buffers.  The contract:

* each contact mode is integrated smoothly: the mode is constant inside a step, and a step
  in which any tip height ``za_j - gap`` changes sign in the direction that ends the current
  mode is cut at the first such root, found on the 7th-order dense output to rounding (the
  state at the switch is the dense output's, so the ``Fcz`` states, whose relation to the
  tip height is a linear invariant of the method, end every contact at zero force);
* a contact shorter than one step (a grazing contact, ``za - gap > 0`` only around an
  interior maximum) is found by checking each step for an interior extremum of
  ``za - gap`` (on a cubic Hermite estimate first, then on the dense output);
* every actuator whose root lies within ``simultaneity`` seconds of the first one switches
  at the same instant (in the thesis's cases the three tips touch and leave together);
* after a switch the integrator restarts at the root with a fresh right-hand side
  evaluation;
* while no tip is in contact and the drive is harmonic, the phase is solved in closed form
  (:mod:`frictionstage.engine.freeflight`);
* a call ends at ``t_end`` without shortening the step that crosses it: the state at
  ``t_end`` is taken from that step's dense output and the integrator's own state runs on,
  so splitting a run into several calls (a controller's cycles, bounded output buffers)
  gives the same steps, and the same result to rounding, as one call;
* samples at a fixed interval are taken from the dense output, never interpolated
  linearly, into a buffer that is handed back to Python whenever it fills; the rest of a
  step's samples follow at the next call.

The loop is written as named phases: :func:`free_flight_phase`, :func:`dop853_step`,
:func:`contact_candidates`, :func:`dense_coefficients`, :func:`locate_switches`,
:func:`take_samples` and :func:`switch_modes`, with the root finders
(:func:`first_root`, :func:`hermite_extremum`) and :func:`error_norm` as their parts.

The error norm is the RMS over the physical states (and the model options' own states) of
``err / (atol + rtol |y|)``; the energy quadratures ride along without error control.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from frictionstage.engine.freeflight import (
    free_prepare,
    free_scan,
    free_state,
    make_free_flight_work,
)
from frictionstage.engine.layout import (
    EF_CONTACT,
    EF_STICK_SLIP,
    EV_CONTACT_END,
    EV_CONTACT_START,
    EV_SLIP_START,
    EV_STICK_START,
    I_LAW,
    I_V,
    I_X,
    I_Y,
    I_Z,
    MODE_FREE,
    MODE_SLIP,
    MODE_STICK,
    N_ACT,
    N_CORE,
    N_LAW,
    N_PHYS,
    ST_BUFFER_FULL,
    ST_DONE,
    ST_EVENTS_FULL,
    ST_NONFINITE,
    ST_STEP_BUDGET,
    ST_STEP_TOO_SMALL,
)
from frictionstage.engine.model import contact_gap_fast, contact_gap_general, rhs_fast

__all__ = [
    "LoopConfig",
    "Workspace",
    "make_workspace",
    "STATS",
    "LOOP_FLOATS",
    "LOOP_INTS",
]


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


def _sparsity(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the column indices of the non-zero entries below the diagonal."""
    rows = matrix.shape[0]
    idx = np.zeros((rows, rows), dtype=np.int64)
    cnt = np.zeros(rows, dtype=np.int64)
    for s in range(rows):
        nz = [m for m in range(min(s, matrix.shape[1])) if matrix[s, m] != 0.0]
        idx[s, : len(nz)] = nz
        cnt[s] = len(nz)
    return idx, cnt


_AIDX, _ACNT = _sparsity(_A)
_BIDX = np.array([s for s in range(_NS) if _B[s] != 0.0], dtype=np.int64)
_E5IDX = np.array([s for s in range(_E5.shape[0]) if _E5[s] != 0.0], dtype=np.int64)
_E3IDX = np.array([s for s in range(_E3.shape[0]) if _E3[s] != 0.0], dtype=np.int64)

# Solver statistics (an int64 array carried by a run).
SS_STEPS, SS_REJECTED, SS_RHS, SS_EVENTS, SS_DENSE, SS_FREE = range(6)
STATS = ("steps", "rejected_steps", "rhs_evaluations", "events", "dense_outputs",
         "free_flight_phases")  # fmt: skip

# The loop's own scalars, kept in the workspace between calls (so a run split into calls
# takes the same steps as one call).
LS_T, LS_H, LS_H_START, LS_T_PREV, LS_H_PREV, LS_FREE_T0 = range(6)
LOOP_FLOATS = ("t", "h", "h_contact_start", "t_previous_step", "h_previous_step",
               "free_phase_start")  # fmt: skip
LI_NEXT_SAMPLE, LI_REJECTED, LI_AFTER_START, LI_DENSE_VALID, LI_FREE_VALID, LI_RHS_STALE = range(6)
LOOP_INTS = ("next_sample", "step_rejected", "after_contact_start", "dense_valid",
             "free_phase_open", "rhs_stale")  # fmt: skip

LoopConfig = namedtuple(
    "LoopConfig",
    [
        "P",  # packed stage parameters (frictionstage.engine.layout P_*)
        "FP",  # the friction law's packed parameters
        "DP",  # the drive's packed data
        "atol",  # absolute tolerance per state
        "rtol",  # relative tolerance
        "h_max",  # largest step [s]
        "simultaneity",  # switches closer than this [s] are one instant
        "free_grid",  # scan spacing of the free-flight contact search [s]
        "t0_samples",  # sample k is at t0_samples + k dt_samples [s]
        "dt_samples",
        "sampling",  # whether to take samples at all
        "step_budget",  # steps per call before handing back to Python
        "free_exact",  # free-flight phases in closed form (harmonic drive, linear model)
    ],
)

RkWork = namedtuple("RkWork", ["K", "tmp", "ynew", "F", "ydense", "e5", "e3"])
"""The Runge-Kutta step: the stages ``K``, a stage input, the new solution, the dense
output's coefficients ``F``, a dense value, the error estimates' scratch."""

EventWork = namedtuple(
    "EventWork",
    ["cand", "roots", "froots", "Fg", "Fgd", "mode_trial", "jac_tmp", "scratch", "starts"],
)
"""Event location: candidates, contact and stick-slip roots (step fractions), the dense
coefficients of the tip heights and their rates, a trial mode, scratch, and the count of
contact starts per actuator (every start the loop records, also one past the end of a
call)."""

LastStep = namedtuple("LastStep", ["y_prev", "mode_prev"])
"""The start of the last accepted step, for samples and end states that fall inside it."""

RhsWork = namedtuple(
    "RhsWork",
    [
        "volts",  # (N, 3) element voltages
        "jac",  # (N, 3, 3) tripod Jacobian per actuator
        "lever",  # (N, 2) the point whose stage velocity the contact sees
        "arm",  # (N, 2) lever arm of the torque
        "fx", "fy", "fz",  # tangential and normal force per contact [N]
        "dvx", "dvy",  # slip per contact [m/s]
        "stored", "viscous",  # the law's stored and viscous power per contact [W]
        "base_acc",  # (3N) element accelerations without the sticking forces
        "stick_index",  # (N) int: the sticking contacts
        "stick_matrix", "stick_rhs",  # (2N, 2N), (2N): the sticking forces' linear system
    ],
)  # fmt: skip
"""The general right-hand side's per-contact quantities."""

Workspace = namedtuple("Workspace", ["rk", "ev", "rw", "ff", "last", "ls_f", "ls_i"])
"""All buffers of a run: :data:`RkWork`, :data:`EventWork`, the right-hand side's workspace
(a one-element placeholder for the thesis model, whose right-hand side needs none, or a
:data:`RhsWork`), the free flight's :data:`~frictionstage.engine.freeflight.FreeFlightWork`,
:data:`LastStep` and the loop's scalars (``LS_*``, ``LI_*``).  The phases take only the
groups they use: every array a compiled function receives costs reference counting."""


def make_workspace(n_states: int, n_actuators: int, harmonic=None, fast: bool = True) -> Workspace:
    """Buffers of one run (reused across the calls of the compiled loop).

    ``harmonic`` is the drive's :class:`~frictionstage.drive.HarmonicCoefficients` (or
    None: the free-flight buffers then hold one dummy harmonic); ``fast`` selects the
    thesis model's right-hand side workspace.
    """
    n, na = n_states, n_actuators
    rk = RkWork(
        K=np.zeros((_NEXT, n)),
        tmp=np.zeros(n),
        ynew=np.zeros(n),
        F=np.zeros((_IPOW, n)),
        ydense=np.zeros(n),
        e5=np.zeros(n),
        e3=np.zeros(n),
    )
    ev = EventWork(
        cand=np.zeros(na, dtype=np.bool_),
        roots=np.full(na, -1.0),
        froots=np.full(na, -1.0),
        Fg=np.zeros((na, _IPOW)),
        Fgd=np.zeros((na, _IPOW)),
        mode_trial=np.zeros(na, dtype=np.int64),
        jac_tmp=np.zeros((3, 3)),
        scratch=np.zeros(n),
        starts=np.zeros(na, dtype=np.int64),
    )
    rw = np.zeros(1) if fast else RhsWork(
        volts=np.zeros((na, 3)),
        jac=np.zeros((na, 3, 3)),
        lever=np.zeros((na, 2)),
        arm=np.zeros((na, 2)),
        fx=np.zeros(na),
        fy=np.zeros(na),
        fz=np.zeros(na),
        dvx=np.zeros(na),
        dvy=np.zeros(na),
        stored=np.zeros(na),
        viscous=np.zeros(na),
        base_acc=np.zeros(3 * na),
        stick_index=np.zeros(na, dtype=np.int64),
        stick_matrix=np.zeros((2 * na, 2 * na)),
        stick_rhs=np.zeros(2 * na),
    )  # fmt: skip
    return Workspace(
        rk=rk,
        ev=ev,
        rw=rw,
        ff=make_free_flight_work(na, harmonic, n),
        last=LastStep(np.zeros(n), np.zeros(na, dtype=np.int64)),
        ls_f=np.zeros(len(LOOP_FLOATS)),
        ls_i=np.zeros(len(LOOP_INTS), dtype=np.int64),
    )


# Compile-time switches and bindings of the templates (frictionstage.engine.core binds them per
# model; these values, the thesis model, keep the templates readable and linted).
RHS = rhs_fast
STAGE_FAST = True  # the right-hand side reads only the states below I_Z and x, y
GENERAL = False  # the general model's event functions (any option, stick events)
STICK = False  # the friction law has a stick phase (stick/slip events)


# ---------------------------------------------------------------------------- small parts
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


def _crossing(lo, hi, g_lo, g_hi, upward, g_old, Fg):  # pragma: no cover - compiled
    """The crossing of the dense g on [lo, hi] (g_lo, g_hi its end values) in the given
    direction, bisected to rounding: the right end of the final bracket, or -1 if none."""
    crossed = (g_lo < 0.0 and g_hi >= 0.0) if upward else (g_lo >= 0.0 and g_hi < 0.0)
    if not crossed:
        return -1.0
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
            root = _crossing(prev_s, m, g_prev, gm, upward, g_old, Fg)
            if root >= 0.0:
                return root
            start = m
            g_prev = gm
        gv = dense_scalar(s, g_old, Fg)
        root = _crossing(start, s, g_prev, gv, upward, g_old, Fg)
        if root >= 0.0:
            return root
        g_prev = gv
        prev_s = s
        prev_d = d
    return -1.0


def stage_input_fast(s, y, K, h, tmp):  # pragma: no cover - compiled
    """tmp = y + h sum_m A[s, m] K[m] over the non-zero A[s, m], for the states the thesis
    right-hand side reads (velocities, contact and element forces, the stage position; not
    the elongations, the angle or the quadratures, whose entries of ``tmp`` are left as
    they are)."""
    for k in range(I_Z):
        tmp[k] = y[k]
    tmp[I_X] = y[I_X]
    tmp[I_Y] = y[I_Y]
    for q in range(_ACNT[s]):
        m = _AIDX[s, q]
        c = h * _A[s, m]
        for k in range(I_Z):
            tmp[k] += c * K[m, k]
        tmp[I_X] += c * K[m, I_X]
        tmp[I_Y] += c * K[m, I_Y]


def stage_input_full(s, y, K, h, tmp):  # pragma: no cover - compiled
    """tmp = y + h sum_m A[s, m] K[m] over all states (the general model reads them all)."""
    n = y.shape[0]
    for k in range(n):
        tmp[k] = y[k]
    for q in range(_ACNT[s]):
        m = _AIDX[s, q]
        c = h * _A[s, m]
        for k in range(n):
            tmp[k] += c * K[m, k]


def stage_input(s, y, K, h, tmp):  # pragma: no cover - compiled
    """The stage inputs of the bound right-hand side."""
    if STAGE_FAST:
        stage_input_fast(s, y, K, h, tmp)
    else:
        stage_input_full(s, y, K, h, tmp)


def error_norm(K, h, y, ynew, atol, rtol, e5, e3):  # pragma: no cover - compiled
    """DOP853's combined 5th/3rd-order error estimate (as SciPy's), RMS over the physical
    states and the model options' states (the quadratures are not controlled); ``e5`` and
    ``e3`` are scratch vectors of the state's length."""
    n = y.shape[0]
    for k in range(n):
        e5[k] = 0.0
        e3[k] = 0.0
    # stage by stage over contiguous rows (vectorised), then one pass over the states
    for q in range(_E5IDX.shape[0]):
        s = _E5IDX[q]
        c = _E5[s]
        for k in range(n):
            e5[k] += c * K[s, k]
    for q in range(_E3IDX.shape[0]):
        s = _E3IDX[q]
        c = _E3[s]
        for k in range(n):
            e3[k] += c * K[s, k]
    err5 = 0.0
    err3 = 0.0
    for k in range(N_PHYS):
        sc = atol[k] + rtol * max(abs(y[k]), abs(ynew[k]))
        a = e5[k] / sc
        b = e3[k] / sc
        err5 += a * a
        err3 += b * b
    for k in range(N_CORE, n):
        sc = atol[k] + rtol * max(abs(y[k]), abs(ynew[k]))
        a = e5[k] / sc
        b = e3[k] / sc
        err5 += a * a
        err3 += b * b
    if err5 == 0.0 and err3 == 0.0:
        return 0.0
    denom = err5 + 0.01 * err3
    return abs(h) * err5 / math.sqrt(denom * (N_PHYS + n - N_CORE))


def reset_law_states(y, j):  # pragma: no cover - compiled
    """A new contact starts with the friction law's states at zero (relaxed bristles)."""
    if N_LAW > 0:
        for k in range(N_LAW):
            y[I_LAW + N_LAW * j + k] = 0.0


def contact_gap(y, j, P, jac_tmp):  # pragma: no cover - compiled
    """(tip height - gap, its rate) of actuator j for the bound model (``jac_tmp``: a 3x3
    scratch for the nonlinear tripod)."""
    if GENERAL:
        return contact_gap_general(y, j, P, jac_tmp)
    return contact_gap_fast(y, j, P)


def friction_gap(tt, yv, j, mode, cfg, ev, rw):  # pragma: no cover - compiled
    """Stick-slip switching function of actuator j's contact (laws with a stick phase).

    Slipping: ``LAW_SLIP`` (``|dv| - v_stick``, falls through zero as the slip stops);
    sticking: ``LAW_CONE`` (``mu_s Fz - |f|``, falls through zero as the force leaves the
    cone).
    """
    RHS(tt, yv, mode, cfg.P, cfg.FP, cfg.DP, ev.scratch, rw)
    if mode[j] == MODE_STICK:
        return LAW_CONE(cfg.FP, rw.fx[j], rw.fy[j], rw.fz[j])
    return LAW_SLIP(cfg.FP, rw.dvx[j], rw.dvy[j])


def friction_switch(tt, y, j, mode, cfg, ev, rw):  # pragma: no cover - compiled
    """The contact state after a stick-slip event: stick if the force that holds the slip
    at zero lies inside the cone, slip otherwise."""
    if mode[j] == MODE_STICK:
        return MODE_SLIP
    trial = ev.mode_trial
    for k in range(N_ACT):
        trial[k] = mode[k]
    trial[j] = MODE_STICK
    RHS(tt, y, trial, cfg.P, cfg.FP, cfg.DP, ev.scratch, rw)
    if LAW_CONE(cfg.FP, rw.fx[j], rw.fy[j], rw.fz[j]) >= 0.0:
        return MODE_STICK
    return MODE_SLIP


def general_value(kind, j, x, t, h, y, mode, cfg, rk, ev, rw):  # pragma: no cover - compiled
    """Event function ``kind`` (:class:`~frictionstage.engine.layout.EventFunction`) of actuator j
    at step fraction x, on the dense output; returns (value, rate) (rate only for
    contacts)."""
    dense_eval(x, y, rk.F, rk.ydense)
    if kind == EF_CONTACT:
        return contact_gap_general(rk.ydense, j, cfg.P, ev.jac_tmp)
    return friction_gap(t + x * h, rk.ydense, j, mode, cfg, ev, rw), 0.0


def general_root(kind, j, upward, t, h, y, mode, cfg, rk, ev, rw, nsub):  # pragma: no cover
    """First crossing (fraction of the step, -1 if none) of an event function on the dense
    output: sampled, with interior extrema of the contact height located on its rate."""
    g_prev, d_prev = general_value(kind, j, 0.0, t, h, y, mode, cfg, rk, ev, rw)
    s_prev = 0.0
    for k in range(1, nsub + 1):
        s = k / nsub
        g, d = general_value(kind, j, s, t, h, y, mode, cfg, rk, ev, rw)
        lo = -1.0
        hi = -1.0
        crossed = (g_prev < 0.0 and g >= 0.0) if upward else (g_prev >= 0.0 and g < 0.0)
        if crossed:
            lo = s_prev
            hi = s
        elif kind == EF_CONTACT and (
            (upward and d_prev > 0.0 and d < 0.0) or (not upward and d_prev < 0.0 and d > 0.0)
        ):
            a = s_prev
            b = s
            for _ in range(60):
                mid = 0.5 * (a + b)
                _, dm = general_value(kind, j, mid, t, h, y, mode, cfg, rk, ev, rw)
                if (dm > 0.0) == upward:
                    a = mid
                else:
                    b = mid
            ge, _ = general_value(kind, j, b, t, h, y, mode, cfg, rk, ev, rw)
            if (ge >= 0.0) if upward else (ge < 0.0):
                lo = s_prev
                hi = b
        if hi >= 0.0:
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid <= lo or mid >= hi:
                    break
                gm, _ = general_value(kind, j, mid, t, h, y, mode, cfg, rk, ev, rw)
                if (gm >= 0.0) if upward else (gm < 0.0):
                    hi = mid
                else:
                    lo = mid
            return hi
        g_prev = g
        d_prev = d
        s_prev = s
    return -1.0


# ---------------------------------------------------------------------------- phases
def free_flight_phase(t, t_end, y, f, mode, cfg, ws, out_t, out_y, out_mode, n_out, ev_t, ev_j,
                      ev_kind, n_ev, stats):  # fmt: skip  # pragma: no cover - compiled
    """A phase with no tip in contact, solved in closed form up to the next contact start,
    ``t_end`` or the last sample that fits in the buffer; takes its samples and records the
    contact starts.  Returns (t, n_out, n_ev, contact_started).

    The phase's solution is the closed form from its start (``ls_f[LS_FREE_T0]``, state
    ``ff.y0``): a phase cut at ``t_end`` goes on in the next call from there, without
    setting it up again."""
    P = cfg.P
    ff = ws.ff
    ls_i = ws.ls_i
    t_phase = ws.ls_f[LS_FREE_T0]
    y_phase = ff.y0
    ydense = ws.rk.ydense
    ynew = ws.rk.ynew
    roots = ws.ev.roots
    n = y.shape[0]
    cap_out = out_t.shape[0]
    t_lim = t_end
    if cfg.sampling:
        last_fit = cfg.t0_samples + (ls_i[LI_NEXT_SAMPLE] + (cap_out - n_out) - 1) * (
            cfg.dt_samples
        )
        if t < last_fit < t_lim:
            t_lim = last_fit
    first = free_scan(t - t_phase, t_lim - t_phase, cfg.free_grid, ff, cfg.simultaneity, roots)
    t_stop = t_lim if first < 0.0 else t_phase + first
    if t_stop <= t:
        t_stop = np.nextafter(t, np.inf)
    if cfg.sampling:
        t_end_samples = t_end + 1e-9 * cfg.dt_samples
        limit = t_stop if t_stop < t_end else t_end_samples
        while n_out < cap_out:
            ts = cfg.t0_samples + ls_i[LI_NEXT_SAMPLE] * cfg.dt_samples
            if ts > limit:
                break
            free_state(ts - t_phase, t_phase, y_phase, P, ff, ydense)
            out_t[n_out] = ts
            for k in range(n):
                out_y[n_out, k] = ydense[k]
            for j in range(N_ACT):
                out_mode[n_out, j] = MODE_FREE
            n_out += 1
            ls_i[LI_NEXT_SAMPLE] += 1
    free_state(t_stop - t_phase, t_phase, y_phase, P, ff, ynew)
    for k in range(n):
        y[k] = ynew[k]
    started = False
    if first >= 0.0:
        for j in range(N_ACT):
            if roots[j] >= 0.0:
                ev_t[n_ev] = t_stop
                ev_j[n_ev] = j
                ev_kind[n_ev] = EV_CONTACT_START
                ws.ev.starts[j] += 1
                n_ev += 1
                mode[j] = MODE_SLIP
                reset_law_states(y, j)
                stats[SS_EVENTS] += 1
                started = True
    RHS(t_stop, y, mode, P, cfg.FP, cfg.DP, f, ws.rw)
    stats[SS_RHS] += 1
    stats[SS_FREE] += 1
    return t_stop, n_out, n_ev, started


def dop853_step(t, h, y, f, mode, cfg, rk, rw, stats):  # pragma: no cover - compiled
    """One DOP853 step of size h from (t, y) with ``f = RHS(t, y)``: the solution into
    ``rk.ynew``, the stages into ``rk.K`` (``K[_NS]`` the right-hand side at the new point).
    Returns (error norm, finite)."""
    # (the tuples' arrays are bound once: each access in a loop costs a reference count)
    K = rk.K
    tmp = rk.tmp
    ynew = rk.ynew
    P = cfg.P
    FP = cfg.FP
    DP = cfg.DP
    n = y.shape[0]
    for k in range(n):
        K[0, k] = f[k]
    for s in range(1, _NS):
        stage_input(s, y, K, h, tmp)
        RHS(t + _C[s] * h, tmp, mode, P, FP, DP, K[s], rw)
    for k in range(n):
        ynew[k] = y[k]
    for q in range(_BIDX.shape[0]):
        m = _BIDX[q]
        c = h * _B[m]
        for k in range(n):
            ynew[k] += c * K[m, k]
    RHS(t + h, ynew, mode, P, FP, DP, K[_NS], rw)
    stats[SS_RHS] += _NS
    for k in range(n):
        if not math.isfinite(ynew[k]):
            return 1e10, False
    return error_norm(K, h, y, ynew, cfg.atol, cfg.rtol, rk.e5, rk.e3), True


def contact_candidates(h, y, ynew, mode, P, cand, jac_tmp):  # pragma: no cover - compiled
    """Mark (``cand``) the actuators whose contact may switch within the accepted step: a
    sign change of ``za - gap`` against the current mode at the step end, or an interior
    extremum of its cubic Hermite estimate that comes near the gap (grazing contacts).
    Returns whether any may."""
    any_cand = False
    for j in range(N_ACT):
        g0, d0 = contact_gap(y, j, P, jac_tmp)
        g1, d1 = contact_gap(ynew, j, P, jac_tmp)
        has_max, vmax, has_min, vmin = hermite_extremum(g0, g1, d0, d1, h)
        margin = 0.05 * (abs(g0) + abs(g1) + h * (abs(d0) + abs(d1)))
        if mode[j] == MODE_FREE:
            c = g1 >= 0.0 or (has_max and vmax > -margin)
        else:
            c = g1 < 0.0 or (has_min and vmin < margin)
        cand[j] = c
        any_cand = any_cand or c
    return any_cand


def friction_candidates(t, h, y, ynew, mode, cfg, ev, rw):  # pragma: no cover - compiled
    """With a stick law, mark (``ev.froots[j] = 0``) the contacts whose stick-slip function
    falls through zero in the step; returns whether any does."""
    froots = ev.froots
    for j in range(N_ACT):
        froots[j] = -1.0
    found = False
    if STICK:
        for j in range(N_ACT):
            if mode[j] != MODE_FREE:
                fa = friction_gap(t, y, j, mode, cfg, ev, rw)
                fb = friction_gap(t + h, ynew, j, mode, cfg, ev, rw)
                if fb < 0.0 <= fa:
                    froots[j] = 0.0
                    found = True
    return found


def dense_coefficients(t, h, y, mode, cfg, rk, rw, stats):  # pragma: no cover - compiled
    """The extra stages and the coefficients ``rk.F`` of the 7th-order dense output of the
    accepted step (as SciPy's DOP853)."""
    K = rk.K
    F = rk.F
    tmp = rk.tmp
    ynew = rk.ynew
    P = cfg.P
    FP = cfg.FP
    DP = cfg.DP
    n = y.shape[0]
    for s in range(_NS + 1, _NEXT):
        stage_input(s, y, K, h, tmp)
        RHS(t + _C[s] * h, tmp, mode, P, FP, DP, K[s], rw)
    stats[SS_RHS] += _NEXT - _NS - 1
    stats[SS_DENSE] += 1
    for k in range(n):
        dy = ynew[k] - y[k]
        F[0, k] = dy
        F[1, k] = h * K[0, k] - dy
        F[2, k] = 2.0 * dy - h * (K[_NS, k] + K[0, k])
        for r in range(_IPOW - 3):
            acc = 0.0
            for s in range(_NEXT):
                acc += _D[r, s] * K[s, k]
            F[3 + r, k] = h * acc


def locate_switches(t, h, y, mode, cfg, rk, ev, rw):  # pragma: no cover - compiled
    """The first switch in the step, on the dense output: its step fraction (2 if none) and
    the number of actuators that switch there (``ev.roots``: contact roots, ``ev.froots``:
    stick-slip roots; those beyond ``simultaneity`` of the first are cleared).  Candidates
    are in ``ev.cand`` and ``ev.froots``."""
    F = rk.F
    P = cfg.P
    cand = ev.cand
    roots = ev.roots
    froots = ev.froots
    s_first = 2.0
    n_switch = 0
    for j in range(N_ACT):
        roots[j] = -1.0
    if GENERAL:
        for j in range(N_ACT):
            if cand[j]:
                upward = mode[j] == MODE_FREE
                roots[j] = general_root(EF_CONTACT, j, upward, t, h, y, mode, cfg, rk, ev, rw,
                                        16)  # fmt: skip
            if STICK and froots[j] >= 0.0:
                froots[j] = general_root(EF_STICK_SLIP, j, False, t, h, y, mode, cfg, rk, ev,
                                         rw, 8)  # fmt: skip
    else:
        known = -1.0
        Fg = ev.Fg
        Fgd = ev.Fgd
        for j in range(N_ACT):
            if not cand[j]:
                continue
            b = I_Z + 3 * j
            bv = I_V + 3 * j
            g0, gd0 = contact_gap_fast(y, j, P)
            for r in range(_IPOW):
                Fg[j, r] = (
                    P[P_J31] * F[r, b] + P[P_J31 + 1] * F[r, b + 1] + (P[P_J31 + 2] * F[r, b + 2])
                )
                Fgd[j, r] = (
                    P[P_J31] * F[r, bv]
                    + P[P_J31 + 1] * F[r, bv + 1]
                    + (P[P_J31 + 2] * F[r, bv + 2])
                )
            upward = mode[j] == MODE_FREE
            if known >= 0.0:
                # Tips switching with the one already found (the thesis's cases switch
                # together to rounding): check its two sides instead of solving again.
                ds_ = cfg.simultaneity / h
                ga = dense_scalar(max(known - ds_, 0.0), g0, Fg[j])
                gb = dense_scalar(min(known + ds_, 1.0), g0, Fg[j])
                before = (ga < 0.0) if upward else (ga >= 0.0)
                after = (gb >= 0.0) if upward else (gb < 0.0)
                if before and after:
                    roots[j] = known
                    continue
            roots[j] = first_root(g0, Fg[j], gd0, Fgd[j], upward, 16)
            if roots[j] >= 0.0 and (known < 0.0 or roots[j] < known):
                known = roots[j]
    for j in range(N_ACT):
        if 0.0 <= roots[j] < s_first:
            s_first = roots[j]
        if 0.0 <= froots[j] < s_first:
            s_first = froots[j]
    if s_first <= 1.0:
        for j in range(N_ACT):
            if roots[j] >= 0.0 and (roots[j] - s_first) * h > cfg.simultaneity:
                roots[j] = -1.0
            if froots[j] >= 0.0 and (froots[j] - s_first) * h > cfg.simultaneity:
                froots[j] = -1.0
            if roots[j] >= 0.0 or froots[j] >= 0.0:
                n_switch += 1
    return s_first, n_switch


def take_samples(t, h, t_upto, y, mode, t0_samples, dt_samples, F, ydense, ls_i, out_t, out_y,
                 out_mode, n_out):  # fmt: skip  # pragma: no cover - compiled
    """Samples in ``(t, t_upto]`` from the dense output ``F`` of the step (t, h) that starts
    at ``y`` in ``mode``, while the buffer has room; returns the new sample count."""
    n = y.shape[0]
    cap_out = out_t.shape[0]
    while n_out < cap_out:
        ts = t0_samples + ls_i[LI_NEXT_SAMPLE] * dt_samples
        if ts > t_upto:
            break
        dense_eval((ts - t) / h, y, F, ydense)
        out_t[n_out] = ts
        for k in range(n):
            out_y[n_out, k] = ydense[k]
        for j in range(N_ACT):
            out_mode[n_out, j] = mode[j]
        n_out += 1
        ls_i[LI_NEXT_SAMPLE] += 1
    return n_out


def switch_modes(t, h, t_stop, y, f, mode, cfg, rk, ev, rw, ev_t, ev_j, ev_kind, n_ev,
                 stats):  # fmt: skip  # pragma: no cover - compiled
    """Move to the switch instant on the dense output, change the mode of every actuator
    that switches there (recording the events) and restart there.  Returns the event
    count."""
    n = y.shape[0]
    ydense = rk.ydense
    roots = ev.roots
    froots = ev.froots
    dense_eval((t_stop - t) / h, y, rk.F, ydense)
    for k in range(n):
        y[k] = ydense[k]
    for j in range(N_ACT):
        if roots[j] >= 0.0:
            ev_t[n_ev] = t_stop
            ev_j[n_ev] = j
            if mode[j] == MODE_FREE:
                ev_kind[n_ev] = EV_CONTACT_START
                ev.starts[j] += 1
                mode[j] = MODE_SLIP
                reset_law_states(y, j)
            else:
                ev_kind[n_ev] = EV_CONTACT_END
                mode[j] = MODE_FREE
            n_ev += 1
            stats[SS_EVENTS] += 1
        elif froots[j] >= 0.0 and STICK:
            new_mode = friction_switch(t_stop, y, j, mode, cfg, ev, rw)
            if new_mode != mode[j]:
                ev_t[n_ev] = t_stop
                ev_j[n_ev] = j
                ev_kind[n_ev] = EV_STICK_START if new_mode == MODE_STICK else EV_SLIP_START
                n_ev += 1
                stats[SS_EVENTS] += 1
                mode[j] = new_mode
    RHS(t_stop, y, mode, cfg.P, cfg.FP, cfg.DP, f, rw)
    stats[SS_RHS] += 1
    return n_ev


def _finish(y, mode, y_end, mode_end):  # pragma: no cover - compiled
    for k in range(y.shape[0]):
        y_end[k] = y[k]
    for j in range(N_ACT):
        mode_end[j] = mode[j]


def _end_from_step(t_end, y_end, mode_end, F, last, ls_f):  # pragma: no cover - compiled
    """The state at ``t_end`` from the dense output of the last step (which spans it)."""
    t_prev = ls_f[LS_T_PREV]
    h_prev = ls_f[LS_H_PREV]
    dense_eval((t_end - t_prev) / h_prev, last.y_prev, F, y_end)
    for j in range(N_ACT):
        mode_end[j] = last.mode_prev[j]


# ---------------------------------------------------------------------------- the loop
def advance(y, f, mode, y_end, mode_end, t_end, cfg, ws, out_t, out_y, out_mode, ev_t, ev_j,
            ev_kind, stats):  # fmt: skip  # pragma: no cover - compiled
    """Integrate towards ``t_end``; returns ``(status, samples written, events written)``.

    ``y``, ``f = RHS(t, y)`` and ``mode`` are the integrator's own state at ``ws.ls_f[LS_T]``
    (updated in place; it may run past ``t_end``, see the module docstring); on
    ``ST_DONE``, ``y_end`` and ``mode_end`` hold the state at ``t_end``.  A positive status
    other than ``ST_DONE`` hands control back to Python with the run consistent (a buffer
    is full or the step budget is spent): call again with the same ``t_end`` to go on.
    Events may lie beyond ``t_end`` (a switch inside the step that crosses it); their
    times say so.
    """
    P = cfg.P
    rk = ws.rk
    ev = ws.ev
    rw = ws.rw
    last = ws.last
    ls_f = ws.ls_f
    ls_i = ws.ls_i
    K = rk.K
    F = rk.F
    ynew = rk.ynew
    ydense = rk.ydense
    y_prev = last.y_prev
    mode_prev = last.mode_prev
    cand = ev.cand
    jac_tmp = ev.jac_tmp
    t0_samples = cfg.t0_samples
    dt_samples = cfg.dt_samples
    t = ls_f[LS_T]
    h = ls_f[LS_H]
    h_contact_start = ls_f[LS_H_START]
    step_rejected = ls_i[LI_REJECTED] != 0
    after_start = ls_i[LI_AFTER_START] != 0
    n = y.shape[0]
    n_out = 0
    n_ev = 0
    cap_out = out_t.shape[0]
    cap_ev = ev_t.shape[0]
    # The last sample time t0 + N dt may round just above t_end: it still belongs to the run.
    t_end_samples = t_end + 1e-9 * dt_samples
    sample_limit = t_end_samples if cfg.sampling else -np.inf
    safety = 0.9
    min_factor = 0.2
    max_factor = 10.0
    exponent = -1.0 / 8.0
    if ls_i[LI_RHS_STALE] != 0:
        # the state was set from outside (a start or a restart): its derivative first
        RHS(t, y, mode, P, cfg.FP, cfg.DP, f, rw)
        ls_i[LI_RHS_STALE] = 0
    # ---- what falls inside the last step of an earlier call: its samples, the end state
    if ls_i[LI_DENSE_VALID] != 0:
        upto = t if t < sample_limit else sample_limit
        n_out = take_samples(ls_f[LS_T_PREV], ls_f[LS_H_PREV], upto, y_prev, mode_prev,
                             t0_samples, dt_samples, F, ydense, ls_i, out_t, out_y, out_mode,
                             n_out)  # fmt: skip
        if cfg.sampling and n_out == cap_out:
            ts = t0_samples + ls_i[LI_NEXT_SAMPLE] * dt_samples
            if ts <= upto:
                return ST_BUFFER_FULL, n_out, n_ev
        if t_end <= t:
            _end_from_step(t_end, y_end, mode_end, F, last, ls_f)
            return ST_DONE, n_out, n_ev
    steps_here = 0
    status = ST_DONE
    while True:
        if t >= t_end:
            _finish(y, mode, y_end, mode_end)
            status = ST_DONE
            break
        if cap_ev - n_ev < N_ACT + 1:
            status = ST_EVENTS_FULL
            break
        if cfg.sampling and n_out >= cap_out:
            status = ST_BUFFER_FULL
            break
        if steps_here >= cfg.step_budget:
            status = ST_STEP_BUDGET
            break
        all_free = True
        for j in range(N_ACT):
            if mode[j] != MODE_FREE:
                all_free = False
        if (
            cfg.free_exact
            and all_free
            and (ls_i[LI_FREE_VALID] != 0 or free_prepare(t, y, P, ws.ff))
        ):
            # ---- a free-flight phase, solved in closed form (or one that an earlier call
            # began: its solution is still set up)
            if ls_i[LI_FREE_VALID] == 0:
                ls_i[LI_FREE_VALID] = 1
                ls_f[LS_FREE_T0] = t
                for k in range(n):
                    ws.ff.y0[k] = y[k]
            t, n_out, n_ev, started = free_flight_phase(
                t, t_end, y, f, mode, cfg, ws, out_t, out_y, out_mode, n_out, ev_t, ev_j,
                ev_kind, n_ev, stats,
            )  # fmt: skip
            ls_i[LI_DENSE_VALID] = 0
            steps_here += 1
            step_rejected = False
            if started:
                ls_i[LI_FREE_VALID] = 0
                # Start the contact with the step that worked at the last contact start
                # (the drive is periodic), else a quarter of the last proposal.
                h = h_contact_start if h_contact_start > 0.0 else 0.25 * h
                after_start = True
            continue
        h_min = 10.0 * (np.nextafter(t, np.inf) - t)
        if h > cfg.h_max:
            h = cfg.h_max
        if h < h_min:
            h = h_min
        # ---- one DOP853 step
        err, finite = dop853_step(t, h, y, f, mode, cfg, rk, rw, stats)
        steps_here += 1
        if err > 1.0:
            if not finite and h <= h_min:
                status = ST_NONFINITE
                break
            factor = safety * err**exponent if finite else min_factor
            if factor < min_factor:
                factor = min_factor
            if h <= h_min:
                status = ST_STEP_TOO_SMALL
                break
            h *= factor
            step_rejected = True
            stats[SS_REJECTED] += 1
            continue
        stats[SS_STEPS] += 1
        t_new = t + h
        # ---- contact candidates and the dense output
        any_cand = contact_candidates(h, y, ynew, mode, P, cand, jac_tmp)
        fcand = False
        if STICK:
            fcand = friction_candidates(t, h, y, ynew, mode, cfg, ev, rw)
        need_samples = cfg.sampling and (
            t0_samples + ls_i[LI_NEXT_SAMPLE] * dt_samples
            <= (t_new if t_new < sample_limit else sample_limit)
        )
        crosses_end = t_new > t_end
        dense_ready = any_cand or fcand or need_samples or crosses_end
        if dense_ready:
            dense_coefficients(t, h, y, mode, cfg, rk, rw, stats)
        # ---- switch location
        s_first = 2.0
        n_switch = 0
        if any_cand or fcand:
            s_first, n_switch = locate_switches(t, h, y, mode, cfg, rk, ev, rw)
        t_stop = t_new
        if s_first <= 1.0:
            t_stop = t + s_first * h
            if t_stop > t_new:
                t_stop = t_new
        # ---- this step serves samples and end states up to t_stop (now and later calls)
        if dense_ready:
            for k in range(n):
                y_prev[k] = y[k]
            for j in range(N_ACT):
                mode_prev[j] = mode[j]
            ls_f[LS_T_PREV] = t
            ls_f[LS_H_PREV] = h
        ls_i[LI_DENSE_VALID] = 1 if dense_ready else 0
        if dense_ready and cfg.sampling:
            upto = t_stop if t_stop < sample_limit else sample_limit
            n_out = take_samples(t, h, upto, y, mode, t0_samples, dt_samples, F, ydense, ls_i,
                                 out_t, out_y, out_mode, n_out)  # fmt: skip
        reached_end = t_stop >= t_end
        if reached_end:
            if t_stop == t_end and n_switch == 0:
                _finish(ynew, mode, y_end, mode_end)
            else:
                dense_eval((t_end - t) / h, y, F, y_end)
                for j in range(N_ACT):
                    mode_end[j] = mode[j]
        # ---- mode switch, or the whole step
        if n_switch > 0:
            n_ev = switch_modes(t, h, t_stop, y, f, mode, cfg, rk, ev, rw, ev_t, ev_j, ev_kind,
                                n_ev, stats)  # fmt: skip
            t = t_stop
            step_rejected = False
            if after_start:  # a switch within the first step: that step is the one to reuse
                h_contact_start = h
                after_start = False
            # The new mode starts with a jump in the forces: restart with a short step.
            h = 0.25 * h
        else:
            for k in range(n):
                y[k] = ynew[k]
                f[k] = K[_NS, k]
            t = t_new
            if err == 0.0:
                factor = max_factor
            else:
                factor = safety * err**exponent
                if factor > max_factor:
                    factor = max_factor
            if step_rejected and factor > 1.0:
                factor = 1.0
            h *= factor
            step_rejected = False
            if after_start:
                # The next contact start begins with the step the controller proposes after
                # this one, not with this step itself: the drive is periodic, so a start
                # then needs no ramp of steps (0.25 us, 2.5 us, 25 us) to reach its size.
                h_contact_start = h
                after_start = False
        if reached_end:
            status = ST_DONE
            if cfg.sampling and n_out >= cap_out:
                ts = t0_samples + ls_i[LI_NEXT_SAMPLE] * dt_samples
                if ts <= sample_limit:
                    status = ST_BUFFER_FULL  # the rest of the samples at the next call
            break
    ls_f[LS_T] = t
    ls_f[LS_H] = h
    ls_f[LS_H_START] = h_contact_start
    ls_i[LI_REJECTED] = 1 if step_rejected else 0
    ls_i[LI_AFTER_START] = 1 if after_start else 0
    return status, n_out, n_ev


def evaluate_rhs(t, y, mode, P, FP, DP, out, rw):  # pragma: no cover - compiled
    """The bound right-hand side, as an entry point (initial derivative, tests)."""
    RHS(t, y, mode, P, FP, DP, out, rw)


# names used above that come from other template modules (bound by frictionstage.engine.core)
from frictionstage.engine.layout import P_J31  # noqa: E402
from frictionstage.engine.model import LAW_CONE, LAW_SLIP  # noqa: E402
