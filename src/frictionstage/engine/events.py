"""Contact and stick-slip events: which actuators may switch in a step, where, and the switch.

Templates for numba (compiled into the one loop by :mod:`frictionstage.engine.core`).  After an
accepted step, :func:`contact_candidates` and :func:`friction_candidates` mark the
actuators whose mode may end within it (a sign change at the step's end, or a grazing
extremum); :func:`locate_switches` finds the first switch on the dense output (the thesis
model's tip heights as polynomials with :func:`~frictionstage.engine.dop853.first_root`,
the general model's event functions sampled and bisected with :func:`general_root`), and
:func:`switch_modes` moves the state there, records the events and changes the modes.

A step is the tuple :data:`~frictionstage.engine.integrate.Step` ``(t, h, y, mode)``; ``ws``
the run's :data:`~frictionstage.engine.integrate.Workspace` and ``out`` its
:data:`~frictionstage.engine.integrate.Output`.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from frictionstage.engine.dop853 import (
    _IPOW,
    dense_eval,
    dense_scalar,
    first_root,
    hermite_extremum,
)
from frictionstage.engine.kernels import (
    caller,
    cone_call,
    contact_force,
    contact_slip,
    gap_call,
    rhs_call,
    slip_call,
)
from frictionstage.engine.layout import (
    EF_CONTACT,
    EF_STICK_SLIP,
    EV_CONTACT_END,
    EV_CONTACT_START,
    EV_SLIP_START,
    EV_STICK_START,
    MODE_FREE,
    MODE_SLIP,
    MODE_STICK,
    P_J31,
    SS_EVENTS,
    SS_RHS,
)

__all__ = ["contact_candidates", "friction_candidates", "locate_switches", "switch_modes"]


ModelContext = namedtuple(
    "ModelContext", ["P", "FP", "DP", "shape", "rw", "scratch", "jac", "trial"]
)
"""What the event functions need of the model: the packed parameters, the
:data:`~frictionstage.engine.kernels.Shape`, the right-hand side's workspace and scratch
(a state-sized vector, a 3x3 Jacobian, a trial mode).  They take it instead of the loop's
configuration and workspace: a compiled function's cost grows with the members of its
tuples (about a second each for the loop's whole workspace)."""

State = namedtuple("State", ["y", "f", "mode"])
"""The integrator's own state at ``ls_f[LS_T]``: the state vector, its derivative
``RHS(t, y)`` (not evaluated where a call's end cuts a free-flight phase: nothing reads it
before that phase ends in a contact start, which evaluates it) and the contact mode per
actuator (updated in place by the loop, which may run past the end of a call)."""


def _event_types() -> tuple:
    """The numba types of a :data:`~frictionstage.engine.integrate.Step`, a
    :data:`ModelContext` and the Runge-Kutta work (when the loop is first compiled)."""
    import numba

    from frictionstage.engine.integrate import Step, make_workspace
    from frictionstage.engine.kernels import Shape

    ws = make_workspace(1, 1)
    vec = np.zeros(1)
    shape = Shape(*([0] * 8 + [False] * 3 + [0] * 7))
    km = ModelContext(vec, vec, vec, shape, ws.rw, ws.ev.scratch, ws.ev.jac_tmp,
                      ws.ev.mode_trial)  # fmt: skip
    step = Step(0.0, 0.0, vec, ws.ev.mode_trial)
    return numba.typeof(step), numba.typeof(km), numba.typeof(ws.rk)


def release_signature():
    """``release_stuck(tt, n_ev, state, km, out) -> event count``."""
    import numba
    from numba import types

    from frictionstage.engine.integrate import Output

    _, km, _ = _event_types()
    vec, ivec = np.zeros(1), np.zeros(1, dtype=np.int64)
    state = State(vec, vec, ivec)
    out = Output(vec, np.zeros((1, 1)), np.zeros((1, 1), dtype=np.int64), vec, ivec, ivec, ivec)
    return types.int64(types.float64, types.int64, numba.typeof(state), km, numba.typeof(out))


def root_signature():
    """``general_root(kind, j, step, km, rk) -> fraction``."""
    from numba import types

    step, km, rk = _event_types()
    return types.float64(types.int64, types.int64, step, km, rk)


def candidates_signature():
    """``friction_candidates(step, ynew, km, froots) -> any``."""
    from numba import types

    step, km, _ = _event_types()
    vec = types.float64[::1]
    return types.boolean(step, vec, km, vec)


def switch_signature():
    """``friction_switch(tt, y, j, mode, km) -> new mode``."""
    from numba import types

    _, km, _ = _event_types()
    return types.int64(types.float64, types.float64[::1], types.int64, types.int64[::1], km)


#: The general events the loop calls by the addresses in its shape (compiled on demand).
CALL_ROOT = caller(root_signature, 5)
CALL_CANDIDATES = caller(candidates_signature, 4)
CALL_SWITCH = caller(switch_signature, 5)
CALL_RELEASE = caller(release_signature, 5)


def reset_law_states(y, j, sh):  # pragma: no cover - compiled
    """A new contact starts with the friction law's states at zero (relaxed bristles)."""
    n_law = sh.n_law
    for k in range(n_law):
        y[sh.i_law + n_law * j + k] = 0.0


def model_context(cfg, ws):  # pragma: no cover - compiled
    """The :data:`ModelContext` of a loop's configuration and workspace."""
    ev = ws.ev
    return ModelContext(cfg.P, cfg.FP, cfg.DP, cfg.shape, ws.rw, ev.scratch, ev.jac_tmp,
                        ev.mode_trial)  # fmt: skip


def friction_gap(tt, yv, j, mode, km):  # pragma: no cover - compiled
    """Stick-slip switching function of actuator j's contact (laws with a stick phase) at
    time ``tt`` and state ``yv``.

    Slipping: the law's slip margin (``|dv| - v_stick``, falls through zero as the slip
    stops); sticking: its cone margin (``mu_s Fz - |f|``, falls through zero as the force
    leaves the cone).
    """
    rw = km.rw
    rhs_call(tt, yv, mode, km, km.scratch, rw)
    if mode[j] == MODE_STICK:
        fx, fy, fz = contact_force(rw, j, mode.shape[0])
        return cone_call(km, fx, fy, fz)
    dvx, dvy = contact_slip(rw, j, mode.shape[0])
    return slip_call(km, dvx, dvy)


def friction_switch(tt, y, j, mode, km):  # pragma: no cover - compiled
    """The contact state after a stick-slip event: stick if the force that holds the slip
    at zero lies inside the cone, slip otherwise."""
    if mode[j] == MODE_STICK:
        return MODE_SLIP
    rw = km.rw
    trial = km.trial
    for k in range(mode.shape[0]):
        trial[k] = mode[k]
    trial[j] = MODE_STICK
    rhs_call(tt, y, trial, km, km.scratch, rw)
    fx, fy, fz = contact_force(rw, j, mode.shape[0])
    if cone_call(km, fx, fy, fz) >= 0.0:
        return MODE_STICK
    return MODE_SLIP


def release_stuck(tt, n_ev, state, km, out):  # pragma: no cover - compiled
    """Let slip every sticking contact whose holding force lies outside its cone, the one
    furthest outside first, the forces found again after each (``state``: a
    :data:`State` at ``tt`` whose ``f`` is the right-hand side there, on entry and on
    return; events recorded after the ``n_ev`` already in ``out``); returns the event
    count.

    A cone margin crosses zero as the state moves, which the event functions locate; but
    it also jumps where the mode of another contact changes (the forces are shared out
    again) and at a start from a given mode.  A contact whose margin jumps below zero
    has no crossing left to find, so it is released here."""
    if not km.shape.stick:
        return n_ev
    y = state.y
    f = state.f
    mode = state.mode
    rw = km.rw
    na = mode.shape[0]
    for _ in range(na):
        worst = -1
        margin = 0.0
        for j in range(na):
            if mode[j] == MODE_STICK:
                fx, fy, fz = contact_force(rw, j, na)
                m = cone_call(km, fx, fy, fz)
                if m < margin:
                    margin = m
                    worst = j
        if worst < 0:
            break
        mode[worst] = MODE_SLIP
        out.ev_t[n_ev] = tt
        out.ev_j[n_ev] = worst
        out.ev_kind[n_ev] = EV_SLIP_START
        n_ev += 1
        out.stats[SS_EVENTS] += 1
        rhs_call(tt, y, mode, km, f, rw)
        out.stats[SS_RHS] += 1
    return n_ev


def general_value(kind, j, x, step, km, rk):  # pragma: no cover - compiled
    """Event function ``kind`` (:class:`~frictionstage.engine.layout.EventFunction`) of
    actuator j at fraction x of ``step``, on the dense output; returns (value, rate) (rate
    only for contacts)."""
    dense_eval(x, step.y, rk.F, rk.ydense)
    if kind == EF_CONTACT:
        return gap_call(rk.ydense, j, km, km.jac)
    return friction_gap(step.t + x * step.h, rk.ydense, j, step.mode, km), 0.0


def general_root(kind, j, step, km, rk):  # pragma: no cover - compiled
    """First crossing (fraction of the step, -1 if none) of actuator j's event function
    ``kind`` on the dense output, in the direction that ends its mode: sampled (16
    sub-intervals for a contact, 8 for stick-slip), with interior extrema of the contact
    height located on its rate."""
    contact = kind == EF_CONTACT
    upward = contact and step.mode[j] == MODE_FREE
    nsub = 16 if contact else 8
    g_prev, d_prev = general_value(kind, j, 0.0, step, km, rk)
    s_prev = 0.0
    for k in range(1, nsub + 1):
        s = k / nsub
        g, d = general_value(kind, j, s, step, km, rk)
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
                _, dm = general_value(kind, j, mid, step, km, rk)
                if (dm > 0.0) == upward:
                    a = mid
                else:
                    b = mid
            ge, _ = general_value(kind, j, b, step, km, rk)
            if (ge >= 0.0) if upward else (ge < 0.0):
                lo = s_prev
                hi = b
        if hi >= 0.0:
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid <= lo or mid >= hi:
                    break
                gm, _ = general_value(kind, j, mid, step, km, rk)
                if (gm >= 0.0) if upward else (gm < 0.0):
                    hi = mid
                else:
                    lo = mid
            return hi
        g_prev = g
        d_prev = d
        s_prev = s
    return -1.0


def contact_candidates(step, ynew, cfg, ev):  # pragma: no cover - compiled
    """Mark (``ev.cand``) the actuators whose contact may switch within the accepted step
    (ending at ``ynew``): a sign change of ``za - gap`` against the current mode at the step
    end, or an interior extremum of its cubic Hermite estimate that comes near the gap
    (grazing contacts).  Returns whether any may."""
    h = step.h
    y = step.y
    mode = step.mode
    cand = ev.cand
    jac_tmp = ev.jac_tmp
    any_cand = False
    for j in range(mode.shape[0]):
        g0, d0 = gap_call(y, j, cfg, jac_tmp)
        g1, d1 = gap_call(ynew, j, cfg, jac_tmp)
        has_max, vmax, has_min, vmin = hermite_extremum(g0, g1, d0, d1, h)
        margin = 0.05 * (abs(g0) + abs(g1) + h * (abs(d0) + abs(d1)))
        if mode[j] == MODE_FREE:
            c = g1 >= 0.0 or (has_max and vmax > -margin)
        else:
            c = g1 < 0.0 or (has_min and vmin < margin)
        cand[j] = c
        any_cand = any_cand or c
    return any_cand


def friction_candidates(step, ynew, km, froots):  # pragma: no cover - compiled
    """With a stick law, mark (``ev.froots[j] = 0``) the contacts whose stick-slip function
    falls through zero in the step (ending at ``ynew``); returns whether any does."""
    t = step.t
    y = step.y
    mode = step.mode
    na = mode.shape[0]
    for j in range(na):
        froots[j] = -1.0
    found = False
    if km.shape.stick:
        for j in range(na):
            if mode[j] != MODE_FREE:
                fa = friction_gap(t, y, j, mode, km)
                fb = friction_gap(t + step.h, ynew, j, mode, km)
                if fb < 0.0 <= fa:
                    froots[j] = 0.0
                    found = True
    return found


def locate_switches(step, cfg, ws):  # pragma: no cover - compiled
    """The first switch in the step, on the dense output: its step fraction (2 if none) and
    the number of actuators that switch there (``ev.roots``: contact roots, ``ev.froots``:
    stick-slip roots; those beyond ``simultaneity`` of the first are cleared).  Candidates
    are in ``ev.cand`` and ``ev.froots``."""
    h = step.h
    y = step.y
    mode = step.mode
    ev = ws.ev
    F = ws.rk.F
    P = cfg.P
    cand = ev.cand
    roots = ev.roots
    froots = ev.froots
    sh = cfg.shape
    na = mode.shape[0]
    s_first = 2.0
    n_switch = 0
    for j in range(na):
        roots[j] = -1.0
    if sh.general:
        km = model_context(cfg, ws)
        # the kinds as int64, not literals: one compiled general_root for both
        ef_contact = np.int64(EF_CONTACT)
        ef_stick = np.int64(EF_STICK_SLIP)
        for j in range(na):
            if cand[j]:
                roots[j] = CALL_ROOT(sh.root, ef_contact, j, step, km, ws.rk)
            if sh.stick and froots[j] >= 0.0:
                froots[j] = CALL_ROOT(sh.root, ef_stick, j, step, km, ws.rk)
    else:
        known = -1.0
        Fg = ev.Fg
        Fgd = ev.Fgd
        for j in range(na):
            if not cand[j]:
                continue
            b = sh.i_z + 3 * j
            bv = sh.i_v + 3 * j
            g0, gd0 = gap_call(y, j, cfg, ev.jac_tmp)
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
    for j in range(na):
        if 0.0 <= roots[j] < s_first:
            s_first = roots[j]
        if 0.0 <= froots[j] < s_first:
            s_first = froots[j]
    if s_first <= 1.0:
        for j in range(na):
            if roots[j] >= 0.0 and (roots[j] - s_first) * h > cfg.simultaneity:
                roots[j] = -1.0
            if froots[j] >= 0.0 and (froots[j] - s_first) * h > cfg.simultaneity:
                froots[j] = -1.0
            if roots[j] >= 0.0 or froots[j] >= 0.0:
                n_switch += 1
    return s_first, n_switch


def switch_modes(step, at, f, cfg, ws, out):  # pragma: no cover - compiled
    """Move to the switch instant ``at.t`` on the dense output of ``step``, change the mode
    of every actuator that switches there (recording the events after the ``at.n_ev``
    already in ``out``) and restart there (``f``: the right-hand side there).  The step's
    state arrays are the integrator's own, updated in place.  Returns the event count."""
    t_stop = at.t
    n_ev = at.n_ev
    y = step.y
    mode = step.mode
    ev = ws.ev
    rw = ws.rw
    ev_t = out.ev_t
    ev_j = out.ev_j
    ev_kind = out.ev_kind
    stats = out.stats
    n = y.shape[0]
    ydense = ws.rk.ydense
    roots = ev.roots
    froots = ev.froots
    dense_eval((t_stop - step.t) / step.h, y, ws.rk.F, ydense)
    for k in range(n):
        y[k] = ydense[k]
    for j in range(mode.shape[0]):
        if roots[j] >= 0.0:
            ev_t[n_ev] = t_stop
            ev_j[n_ev] = j
            if mode[j] == MODE_FREE:
                ev_kind[n_ev] = EV_CONTACT_START
                ev.starts[j] += 1
                mode[j] = MODE_SLIP
                reset_law_states(y, j, cfg.shape)
            else:
                ev_kind[n_ev] = EV_CONTACT_END
                mode[j] = MODE_FREE
            n_ev += 1
            stats[SS_EVENTS] += 1
        elif froots[j] >= 0.0 and cfg.shape.stick:
            km = model_context(cfg, ws)
            new_mode = CALL_SWITCH(cfg.shape.fswitch, t_stop, y, j, mode, km)
            if new_mode != mode[j]:
                ev_t[n_ev] = t_stop
                ev_j[n_ev] = j
                ev_kind[n_ev] = EV_STICK_START if new_mode == MODE_STICK else EV_SLIP_START
                n_ev += 1
                stats[SS_EVENTS] += 1
                mode[j] = new_mode
    rhs_call(t_stop, y, mode, cfg, f, rw)
    stats[SS_RHS] += 1
    if not cfg.shape.stick:
        return n_ev
    km = model_context(cfg, ws)
    return CALL_RELEASE(cfg.shape.release, t_stop, n_ev, State(y, f, mode), km, out)
