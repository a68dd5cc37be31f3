"""Hybrid integrator: Dormand-Prince 8(5,3) with dense output and contact-event location.

The stepping loop, the error control, the dense output and the location of every contact
start and end run in compiled code (numba: one loop for every model, which calls the
model's kernels by address, see :mod:`frictionstage.engine.kernels` and
:mod:`frictionstage.engine.core`); Python only hands over buffers.  The contract:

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
The loop (:func:`advance`) is written as named phases: :func:`free_flight_phase`, the step
(:func:`~frictionstage.engine.dop853.dop853_step`), the contact candidates
(:func:`~frictionstage.engine.events.contact_candidates`), the dense output
(:func:`~frictionstage.engine.dop853.dense_coefficients`), the switch location
(:func:`~frictionstage.engine.events.locate_switches`), :func:`take_samples` and the
switch (:func:`~frictionstage.engine.events.switch_modes`); :mod:`frictionstage.engine.dop853`
holds the method and its root finders, :mod:`frictionstage.engine.events` the events.

What a call works on is grouped in named tuples (numba passes them like their members, and
their attributes compile to nothing): the integrator's :data:`State`, the :data:`End` state
it writes, the :data:`LoopConfig`, the :data:`Workspace` and the :data:`Output` buffers; in
the loop, a :data:`Step` ``(t, h, y, mode)`` and the :data:`Progress` of a call.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from frictionstage.engine.dop853 import (
    _IPOW,
    _NEXT,
    _NS,
    dense_coefficients,
    dense_eval,
    dop853_step,
)
from frictionstage.engine.events import (
    CALL_CANDIDATES,
    CALL_RELEASE,
    State,
    contact_candidates,
    locate_switches,
    model_context,
    reset_law_states,
    switch_modes,
)
from frictionstage.engine.freeflight import (
    FreeFlightWork,
    free_prepare,
    free_scan,
    free_state,
    make_free_flight_work,
)
from frictionstage.engine.kernels import (
    AT_B1,
    AT_C1,
    AT_C2,
    AT_F1,
    AT_F2,
    AT_F3,
    AT_I1,
    AT_I2,
    CALL_ADVANCE,
    TABLE_COLUMNS,
    Shape,
    make_rhs_work,
    rhs_call,
    table_row,
)
from frictionstage.engine.layout import (
    EV_CONTACT_START,
    MODE_FREE,
    MODE_SLIP,
    SS_EVENTS,
    SS_FREE,
    SS_REJECTED,
    SS_RHS,
    SS_STEPS,
    ST_BUFFER_FULL,
    ST_DONE,
    ST_EVENTS_FULL,
    ST_NONFINITE,
    ST_STEP_BUDGET,
    ST_STEP_TOO_SMALL,
)
from frictionstage.engine.model import RHS

__all__ = [
    "LoopConfig",
    "Workspace",
    "State",
    "End",
    "Output",
    "make_workspace",
    "flat_table",
    "flat_config",
    "backup_table",
    "call_table",
    "CallTable",
    "HEAD",
    "FLAT_QUIET",
    "FLAT_LOW_BUDGET",
    "LOOP_FLOATS",
    "LOOP_INTS",
]


# The loop's own scalars, kept in the workspace between calls (so a run split into calls
# takes the same steps as one call).
LS_T, LS_H, LS_H_START, LS_T_PREV, LS_H_PREV, LS_FREE_T0, LS_FREE_SCANNED, LS_FREE_NEXT = range(8)
LOOP_FLOATS = ("t", "h", "h_contact_start", "t_previous_step", "h_previous_step",
               "free_phase_start", "free_scanned_to", "free_next_start")  # fmt: skip
(LI_NEXT_SAMPLE, LI_REJECTED, LI_AFTER_START, LI_DENSE_VALID, LI_FREE_VALID, LI_RHS_STALE,
 LI_SCAN_AHEAD) = range(7)  # fmt: skip
LOOP_INTS = ("next_sample", "step_rejected", "after_contact_start", "dense_valid",
             "free_phase_open", "rhs_stale", "scan_ahead")  # fmt: skip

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
        "scan_ahead",  # how far that search looks past the end of a call [s]
        "t0_samples",  # sample k is at t0_samples + k dt_samples [s]
        "dt_samples",
        "sampling",  # whether to take samples at all
        "step_budget",  # steps per call before handing back to Python
        "free_exact",  # free-flight phases in closed form (harmonic drive, linear model)
        "shape",  # the model's shape and kernels (frictionstage.engine.kernels.Shape)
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

Workspace = namedtuple("Workspace", ["rk", "ev", "rw", "ff", "last", "ls_f", "ls_i"])
"""All buffers of a run: :data:`RkWork`, :data:`EventWork`, the right-hand side's workspace
(:data:`~frictionstage.engine.kernels.RhsWork`; the thesis model's right-hand side reads
none of it), the free flight's :data:`~frictionstage.engine.freeflight.FreeFlightWork`,
:data:`LastStep` and the loop's scalars (``LS_*``, ``LI_*``).  The phases take only the
groups they use: every array a compiled function receives costs reference counting."""


End = namedtuple("End", ["y", "mode"])
"""The state and contact modes at the end time of a call (written by the loop)."""

Output = namedtuple("Output", ["t", "y", "mode", "ev_t", "ev_j", "ev_kind", "stats"])
"""What a call hands back: the sample buffers (times, states, modes; one-row dummies when
nothing is sampled), the event log (times, actuators, kinds) and the solver statistics
(``SS_*`` of :mod:`frictionstage.engine.layout`, counted over the run)."""

Step = namedtuple("Step", ["t", "h", "y", "mode"])
"""A step of size ``h`` from ``(t, y)`` in ``mode`` (built in the loop; compiled, it is its
members)."""

Progress = namedtuple("Progress", ["t", "n_out", "n_ev"])
"""Where a call stands: the time, and the samples and events written so far."""


def make_workspace(n_states: int, n_actuators: int, harmonic=None) -> Workspace:
    """Buffers of one run (reused across the calls of the compiled loop).

    ``harmonic`` is the drive's :class:`~frictionstage.drive.HarmonicCoefficients` (or
    None: the free-flight buffers then hold one dummy harmonic).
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
    rw = make_rhs_work(na)
    return Workspace(
        rk=rk,
        ev=ev,
        rw=rw,
        ff=make_free_flight_work(na, harmonic, n),
        last=LastStep(np.zeros(n), np.zeros(na, dtype=np.int64)),
        ls_f=np.zeros(len(LOOP_FLOATS)),
        ls_i=np.zeros(len(LOOP_INTS), dtype=np.int64),
    )


# ---------------------------------------------------------------------------- phases
def take_samples(step, t_upto, cfg, ws, out, n_out):  # pragma: no cover - compiled
    """Samples in ``(step.t, t_upto]`` from the dense output ``ws.rk.F`` of ``step``, after
    the ``n_out`` already in ``out``, while the buffer has room; returns the new sample
    count."""
    t = step.t
    h = step.h
    y = step.y
    mode = step.mode
    t0_samples = cfg.t0_samples
    dt_samples = cfg.dt_samples
    F = ws.rk.F
    ydense = ws.rk.ydense
    ls_i = ws.ls_i
    out_t = out.t
    out_y = out.y
    out_mode = out.mode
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
        for j in range(mode.shape[0]):
            out_mode[n_out, j] = mode[j]
        n_out += 1
        ls_i[LI_NEXT_SAMPLE] += 1
    return n_out


def _finish(y, mode, end):  # pragma: no cover - compiled
    y_end = end.y
    mode_end = end.mode
    for k in range(y.shape[0]):
        y_end[k] = y[k]
    for j in range(mode.shape[0]):
        mode_end[j] = mode[j]


def _end_from_step(t_end, end, ws):  # pragma: no cover - compiled
    """The state at ``t_end`` from the dense output of the last step (which spans it)."""
    ls_f = ws.ls_f
    last = ws.last
    t_prev = ls_f[LS_T_PREV]
    h_prev = ls_f[LS_H_PREV]
    dense_eval((t_end - t_prev) / h_prev, last.y_prev, ws.rk.F, end.y)
    mode_end = end.mode
    for j in range(mode_end.shape[0]):
        mode_end[j] = last.mode_prev[j]


def free_flight_phase(at, t_end, state, cfg, ws, out):  # pragma: no cover - compiled
    """A phase with no tip in contact, solved in closed form from ``at`` (time, samples and
    events written) up to the next contact start, ``t_end`` or the last sample that fits in
    the buffer; takes its samples and records the contact starts.  Returns (the
    :data:`Progress` at its end, contact_started).

    The phase's solution is the closed form from its start (``ls_f[LS_FREE_T0]``, state
    ``ff.y0``): a phase cut at ``t_end`` goes on in the next call from there, without
    setting it up again.  While such phases go on in the next call (``ls_i[LI_SCAN_AHEAD]``,
    set by the loop; a restart that throws such a phase away clears it), its scan for the
    contact start looks ``cfg.scan_ahead`` past ``t_end``, to a grid point (so that its
    brackets are those of one scan over the whole phase): a contact start found there is
    kept (``ls_f[LS_FREE_NEXT]``, the tips in ``ff.scan_roots``), as is how far the scan has
    found none (``ls_f[LS_FREE_SCANNED]``), so that a caller who calls once per cycle, its
    calls ending in free flight, scans each phase once, as one long call does.  A phase
    cut short of its contact start leaves ``state.f`` as it was: nothing reads it before
    the phase ends in a contact start, which evaluates it (a restart marks it stale)."""
    t = at.t
    n_out = at.n_out
    n_ev = at.n_ev
    y = state.y
    mode = state.mode
    out_t = out.t
    out_y = out.y
    out_mode = out.mode
    ev_t = out.ev_t
    ev_j = out.ev_j
    ev_kind = out.ev_kind
    stats = out.stats
    P = cfg.P
    ff = ws.ff
    ls_i = ws.ls_i
    t_phase = ws.ls_f[LS_FREE_T0]
    y_phase = ff.y0
    ydense = ws.rk.ydense
    ynew = ws.rk.ynew
    ls_f = ws.ls_f
    roots = ff.scan_roots
    n = y.shape[0]
    cap_out = out_t.shape[0]
    t_lim = t_end
    if cfg.sampling:
        last_fit = cfg.t0_samples + (ls_i[LI_NEXT_SAMPLE] + (cap_out - n_out) - 1) * (
            cfg.dt_samples
        )
        if t < last_fit < t_lim:
            t_lim = last_fit
    tau_lim = t_lim - t_phase
    first = ls_f[LS_FREE_NEXT]  # a contact start that an earlier call's scan found
    scanned = ls_f[LS_FREE_SCANNED]  # none before it, or up to here
    if first < 0.0 and scanned < tau_lim:
        tau_from = t - t_phase
        if scanned > tau_from:
            tau_from = scanned
        tau_ahead = tau_lim
        if ls_i[LI_SCAN_AHEAD] != 0:
            grid = cfg.free_grid
            tau_ahead = math.ceil((tau_lim + cfg.scan_ahead) / grid) * grid
        first = free_scan(tau_from, tau_ahead, cfg.free_grid, ff, cfg.simultaneity, roots)
        if first >= 0.0:
            ls_f[LS_FREE_NEXT] = first
        ls_f[LS_FREE_SCANNED] = np.inf if first == -np.inf else tau_ahead
    started = first >= 0.0 and first <= tau_lim
    t_stop = t_phase + first if started else t_lim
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
            for j in range(mode.shape[0]):
                out_mode[n_out, j] = MODE_FREE
            n_out += 1
            ls_i[LI_NEXT_SAMPLE] += 1
    free_state(t_stop - t_phase, t_phase, y_phase, P, ff, ynew)
    for k in range(n):
        y[k] = ynew[k]
    stats[SS_FREE] += 1
    if not started:
        return Progress(t_stop, n_out, n_ev), False
    for j in range(mode.shape[0]):
        if roots[j] >= 0.0:
            ev_t[n_ev] = t_stop
            ev_j[n_ev] = j
            ev_kind[n_ev] = EV_CONTACT_START
            ws.ev.starts[j] += 1
            n_ev += 1
            mode[j] = MODE_SLIP
            reset_law_states(y, j, cfg.shape)
            stats[SS_EVENTS] += 1
    rhs_call(t_stop, y, mode, cfg, state.f, ws.rw)
    stats[SS_RHS] += 1
    return Progress(t_stop, n_out, n_ev), True


# ---------------------------------------------------------------------------- the loop
# One function of some 230 lines on purpose: numba inlines the step, the events and the
# free-flight phases into it, and a call between them would cost a cycle's worth of
# argument passing per step (the phases compiled apart were merged back by LLVM anyway).
def advance(state, end, t_end, cfg, ws, out):  # pragma: no cover - compiled
    """Integrate towards ``t_end``; returns ``(status, samples written, events written)``.

    ``state`` (:data:`State`: ``y``, ``f = RHS(t, y)`` but in a cut free-flight phase,
    ``mode``) is the integrator's own
    state at ``ws.ls_f[LS_T]`` (updated in place; it may run past ``t_end``, see the module
    docstring); on ``ST_DONE``, ``end`` (:data:`End`) holds the state at ``t_end``.  Samples,
    events and statistics go to ``out`` (:data:`Output`).  A positive status
    other than ``ST_DONE`` hands control back to Python with the run consistent (a buffer
    is full or the step budget is spent): call again with the same ``t_end`` to go on.
    Events may lie beyond ``t_end`` (a switch inside the step that crosses it); their
    times say so.
    """
    # One long function on purpose: the loop's scalars (t, h, the sample and event counts,
    # the controller's flags) stay in registers through its iterations; the phases it calls
    # are functions of their own, inlined into it (frictionstage.engine.core.INLINED).
    # The tuples' members are bound once, before the loop.
    y = state.y
    f = state.f
    mode = state.mode
    out_t = out.t
    ev_t = out.ev_t
    stats = out.stats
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
    y_prev = last.y_prev
    mode_prev = last.mode_prev
    t0_samples = cfg.t0_samples
    dt_samples = cfg.dt_samples
    t = ls_f[LS_T]
    h = ls_f[LS_H]
    h_contact_start = ls_f[LS_H_START]
    step_rejected = ls_i[LI_REJECTED] != 0
    after_start = ls_i[LI_AFTER_START] != 0
    n = y.shape[0]
    na = mode.shape[0]
    # counts typed as int64 from the start (a literal 0 would compile the phases it is
    # passed to once more, for that literal)
    n_out = np.int64(0)
    n_ev = np.int64(0)
    cap_out = out_t.shape[0]
    cap_ev = ev_t.shape[0]
    # The last sample time t0 + N dt may round just above t_end: it still belongs to the run.
    t_end_samples = t_end + 1e-9 * dt_samples
    sample_limit = t_end_samples if cfg.sampling else -np.inf
    safety = 0.9
    min_factor = 0.2
    max_factor = 10.0
    if ls_i[LI_FREE_VALID] != 0:
        # a free-flight phase that the last call cut goes on: its scans look past the end
        ls_i[LI_SCAN_AHEAD] = 1
    if ls_i[LI_RHS_STALE] != 0:
        # the state was set from outside (a start or a restart): its derivative first
        rhs_call(t, y, mode, cfg, f, rw)
        ls_i[LI_RHS_STALE] = 0
        # a given mode may stick where the cone cannot hold
        if cfg.shape.stick:
            km = model_context(cfg, ws)
            n_ev = CALL_RELEASE(cfg.shape.release, t, n_ev, state, km, out)
    # ---- what falls inside the last step of an earlier call: its samples, the end state
    if ls_i[LI_DENSE_VALID] != 0:
        upto = t if t < sample_limit else sample_limit
        previous = Step(ls_f[LS_T_PREV], ls_f[LS_H_PREV], y_prev, mode_prev)
        n_out = take_samples(previous, upto, cfg, ws, out, n_out)
        if cfg.sampling and n_out == cap_out:
            ts = t0_samples + ls_i[LI_NEXT_SAMPLE] * dt_samples
            if ts <= upto:
                return ST_BUFFER_FULL, n_out, n_ev
        if t_end <= t:
            _end_from_step(t_end, end, ws)
            return ST_DONE, n_out, n_ev
    steps_here = 0
    status = ST_DONE
    while True:
        if t >= t_end:
            _finish(y, mode, end)
            status = ST_DONE
            break
        if cap_ev - n_ev < 2 * na + 1:  # a switch, and the releases it causes
            status = ST_EVENTS_FULL
            break
        if cfg.sampling and n_out >= cap_out:
            status = ST_BUFFER_FULL
            break
        if steps_here >= cfg.step_budget:
            status = ST_STEP_BUDGET
            break
        all_free = True
        for j in range(na):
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
                ls_f[LS_FREE_SCANNED] = -1.0  # not scanned yet
                ls_f[LS_FREE_NEXT] = -1.0
                for k in range(n):
                    ws.ff.y0[k] = y[k]
            done, started = free_flight_phase(Progress(t, n_out, n_ev), t_end, state, cfg, ws,
                                              out)  # fmt: skip
            t = done.t
            n_out = done.n_out
            n_ev = done.n_ev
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
        step = Step(t, h, y, mode)
        err, finite = dop853_step(step, f, cfg, rk, rw, stats)
        steps_here += 1
        if err > 1.0:
            if not finite and h <= h_min:
                status = ST_NONFINITE
                break
            # err ** (-1/8), DOP853's step factor, as three square roots (a pow costs more)
            factor = safety / math.sqrt(math.sqrt(math.sqrt(err))) if finite else min_factor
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
        any_cand = contact_candidates(step, ynew, cfg, ev)
        fcand = False
        if cfg.shape.stick:
            km = model_context(cfg, ws)
            fcand = CALL_CANDIDATES(cfg.shape.fcand, step, ynew, km, ev.froots)
        need_samples = cfg.sampling and (
            t0_samples + ls_i[LI_NEXT_SAMPLE] * dt_samples
            <= (t_new if t_new < sample_limit else sample_limit)
        )
        crosses_end = t_new > t_end
        dense_ready = any_cand or fcand or need_samples or crosses_end
        if dense_ready:
            dense_coefficients(step, cfg, rk, rw, stats)
        # ---- switch location
        s_first = 2.0
        n_switch = 0
        if any_cand or fcand:
            s_first, n_switch = locate_switches(step, cfg, ws)
        t_stop = t_new
        if s_first <= 1.0:
            t_stop = t + s_first * h
            if t_stop > t_new:
                t_stop = t_new
        # ---- this step serves samples and end states up to t_stop (now and later calls)
        if dense_ready:
            for k in range(n):
                y_prev[k] = y[k]
            for j in range(na):
                mode_prev[j] = mode[j]
            ls_f[LS_T_PREV] = t
            ls_f[LS_H_PREV] = h
        ls_i[LI_DENSE_VALID] = 1 if dense_ready else 0
        if dense_ready and cfg.sampling:
            upto = t_stop if t_stop < sample_limit else sample_limit
            n_out = take_samples(step, upto, cfg, ws, out, n_out)
        reached_end = t_stop >= t_end
        if reached_end:
            if t_stop == t_end and n_switch == 0:
                _finish(ynew, mode, end)
            else:
                dense_eval((t_end - t) / h, y, F, end.y)
                mode_end = end.mode
                for j in range(na):
                    mode_end[j] = mode[j]
        # ---- mode switch, or the whole step
        if n_switch > 0:
            n_ev = switch_modes(step, Progress(t_stop, n_out, n_ev), f, cfg, ws, out)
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
                factor = safety / math.sqrt(math.sqrt(math.sqrt(err)))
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


# ---------------------------------------------------------------------------- one table
def flat_table(state, end, ws, out, cfg) -> np.ndarray:
    """The address table (:func:`~frictionstage.engine.kernels.array_at` rows) of every
    array of a call's :data:`State`, :data:`End`, :data:`Workspace` and :data:`Output`, in
    the order of their fields, which :func:`_unflatten` reads, then of the arrays of its
    :data:`LoopConfig` (``P``, ``FP``, ``DP``, ``atol``): the first rows of the
    :func:`call_table` that :func:`advance_flat` takes instead of the tuples.  The arrays
    must stay alive and in place while the table is used."""
    leaves: list[np.ndarray] = []

    def walk(x) -> None:
        if isinstance(x, tuple):
            for v in x:
                walk(v)
        else:
            leaves.append(x)

    walk((state, end, ws, out, (cfg.P, cfg.FP, cfg.DP, cfg.atol)))
    kinds = [f"{a.dtype.kind}{a.dtype.itemsize}/{a.ndim}" for a in leaves]
    if kinds != FLAT_ROWS:
        raise ValueError(f"the arrays are not those _unflatten reads: {kinds}")
    return np.array([table_row(a) for a in leaves], dtype=np.int64).reshape(-1)


#: What :func:`_unflatten` reads from each row: numpy's kind of number, its size in bytes
#: and the dimensions (``f8/1``: a vector of float64).
FLAT_ROWS = (
    "f8/1 f8/1 i8/1 f8/1 i8/1 "  # State, End
    "f8/2 f8/1 f8/1 f8/2 f8/1 f8/1 f8/1 "  # RkWork
    "b1/1 f8/1 f8/1 f8/2 f8/2 i8/1 f8/2 f8/1 i8/1 "  # EventWork
    "f8/1 "  # the right-hand side's buffer
    "f8/3 f8/3 f8/2 f8/1 c16/1 c16/2 c16/2 c16/2 c16/2 f8/1 f8/1 f8/1 "  # free flight
    "c16/1 c16/1 c16/1 c16/2 c16/2 f8/1 f8/1 f8/1 f8/1 f8/1 f8/1 c16/1 c16/1 f8/1 f8/1 "
    "f8/1 i8/1 f8/1 i8/1 "  # LastStep, the loop's scalars
    "f8/1 f8/2 i8/2 f8/1 i8/1 i8/1 i8/1 "  # Output
    "f8/1 f8/1 f8/1 f8/1"  # the configuration's P, FP, DP, atol (from CONFIG_ROW on)
).split()
CONFIG_ROW = len(FLAT_ROWS) - 4  # the four arrays of the configuration come last


#: The :data:`LoopConfig` members that :func:`flat_config` puts into a float array and
#: into an int array (its arrays are in the address table, :func:`flat_table`; the
#: :data:`~frictionstage.engine.kernels.Shape` follows the ints).
CONFIG_FLOATS = ("rtol", "h_max", "simultaneity", "free_grid", "scan_ahead", "t0_samples",
                 "dt_samples")  # fmt: skip
CONFIG_INTS = ("sampling", "step_budget", "free_exact")


def flat_config(cfg) -> tuple[np.ndarray, np.ndarray]:
    """The numbers of a :data:`LoopConfig` as :func:`advance_flat` takes them: its floats
    and its whole numbers (flags as 0 or 1, then the shape's fields)."""
    import numba

    from frictionstage.engine.jitcache import signature_of

    arrays = (cfg.P, cfg.FP, cfg.DP, cfg.atol)
    floats = np.array([getattr(cfg, k) for k in CONFIG_FLOATS], dtype=np.float64)
    ints = np.array([int(getattr(cfg, k)) for k in CONFIG_INTS] + [int(v) for v in cfg.shape],
                    dtype=np.int64)  # fmt: skip
    # what _config_from makes of them, in Python: the loop must be compiled for its types
    i = ints.tolist()
    shape = Shape(*i[3:11], *(bool(v) for v in i[11:14]), *i[14:])
    same = LoopConfig(*arrays, *floats.tolist(), bool(i[0]), i[1], bool(i[2]), shape)
    if signature_of((same,)) != signature_of((cfg,)):
        raise ValueError(f"not the types _config_from makes: {numba.typeof(cfg)}")
    return floats, ints


def _config_from(tab, cf, ci):  # pragma: no cover - compiled
    """The :data:`LoopConfig` that :func:`flat_table` and :func:`flat_config` flattened."""
    shape = Shape(ci[3], ci[4], ci[5], ci[6], ci[7], ci[8], ci[9], ci[10], ci[11] != 0,
                  ci[12] != 0, ci[13] != 0, ci[14], ci[15], ci[16], ci[17], ci[18], ci[19],
                  ci[20])  # fmt: skip
    r = CONFIG_ROW
    return LoopConfig(AT_F1(tab, r), AT_F1(tab, r + 1), AT_F1(tab, r + 2), AT_F1(tab, r + 3),
                      cf[0], cf[1], cf[2], cf[3], cf[4], cf[5], cf[6], ci[0] != 0, ci[1],
                      ci[2] != 0, shape)  # fmt: skip


def backup_table(pairs) -> np.ndarray:
    """The rows of ``(array, its copy)`` pairs that :func:`advance_flat` copies before it
    integrates: per pair, a row of each as 8-byte words."""
    rows: list[list[int]] = []
    for a, copy in pairs:
        if a.nbytes % 8 or a.nbytes != copy.nbytes:
            raise ValueError("backup arrays must be whole 8-byte words of one size")
        for x in (a, copy):
            rows.append(table_row(x.reshape(-1).view(np.int64)))
    return np.array(rows, dtype=np.int64).reshape(-1)


def _unflatten(tab):  # pragma: no cover - compiled
    """The tuples :func:`flat_table` listed, as views of the arrays in its rows (one
    numbered row each, in field order)."""
    state = State(AT_F1(tab, 0), AT_F1(tab, 1), AT_I1(tab, 2))
    end = End(AT_F1(tab, 3), AT_I1(tab, 4))
    rk = RkWork(AT_F2(tab, 5), AT_F1(tab, 6), AT_F1(tab, 7), AT_F2(tab, 8), AT_F1(tab, 9),
                AT_F1(tab, 10), AT_F1(tab, 11))  # fmt: skip
    ev = EventWork(AT_B1(tab, 12), AT_F1(tab, 13), AT_F1(tab, 14), AT_F2(tab, 15),
                   AT_F2(tab, 16), AT_I1(tab, 17), AT_F2(tab, 18), AT_F1(tab, 19),
                   AT_I1(tab, 20))  # fmt: skip
    rw = AT_F1(tab, 21)
    ff = FreeFlightWork(
        AT_F3(tab, 22), AT_F3(tab, 23), AT_F2(tab, 24), AT_F1(tab, 25),  # the harmonics
        AT_C1(tab, 26), AT_C2(tab, 27), AT_C2(tab, 28), AT_C2(tab, 29), AT_C2(tab, 30),
        AT_F1(tab, 31), AT_F1(tab, 32), AT_F1(tab, 33),  # zc, q, gc
        AT_C1(tab, 34), AT_C1(tab, 35), AT_C1(tab, 36), AT_C2(tab, 37), AT_C2(tab, 38),
        AT_F1(tab, 39), AT_F1(tab, 40), AT_F1(tab, 41), AT_F1(tab, 42),  # the scan
        AT_F1(tab, 43), AT_F1(tab, 44), AT_C1(tab, 45), AT_C1(tab, 46),
        AT_F1(tab, 47), AT_F1(tab, 48),  # y0, the scan's roots
    )  # fmt: skip
    last = LastStep(AT_F1(tab, 49), AT_I1(tab, 50))
    ws = Workspace(rk, ev, rw, ff, last, AT_F1(tab, 51), AT_I1(tab, 52))
    out = Output(AT_F1(tab, 53), AT_F2(tab, 54), AT_I2(tab, 55), AT_F1(tab, 56),
                 AT_I1(tab, 57), AT_I1(tab, 58), AT_I1(tab, 59))  # fmt: skip
    return state, end, ws, out


#: The rows of a :func:`call_table` after the arrays' (:data:`FLAT_ROWS`): the
#: configuration's floats and whole numbers (:func:`flat_config`), the call's result
#: (status, samples and events written), a row of numbers (:data:`HEAD`), then the backup
#: pairs' rows (:func:`backup_table`).
CF_ROW = len(FLAT_ROWS)
CI_ROW = CF_ROW + 1
RESULT_ROW = CF_ROW + 2
HEAD_ROW = CF_ROW + 3
BACKUP_ROW = CF_ROW + 4
#: The numbers of the row ``HEAD_ROW``: the loop's address, the number of backup pairs, the
#: most steps (accepted and rejected) a run may have taken for a call to start, and whether
#: the caller books every event.
HEAD = ("address", "backup_pairs", "step_limit", "record")
_H_ADDRESS, _H_PAIRS, _H_LIMIT, _H_RECORD = (HEAD_ROW * TABLE_COLUMNS + k for k in range(len(HEAD)))

#: What :func:`advance_flat` returns besides the loop's status: the loop reached the end
#: and left nothing for Python to book (the common per-cycle call), or the call did not
#: start (too few steps left: the caller's general path caps the budget).
FLAT_QUIET = 0
FLAT_LOW_BUDGET = 100

CallTable = namedtuple("CallTable", ["table", "floats", "ints", "result"])
"""What :func:`advance_flat` is called with (``table``), and the arrays of its own that the
table points into (kept alive with it): the configuration's numbers and the result."""


def call_table(state, end, ws, out, cfg, head: dict[str, int], pairs) -> CallTable:
    """The one table :func:`advance_flat` takes: the rows of :func:`flat_table`, then
    those of :data:`CF_ROW` on, with the numbers of ``head`` (:data:`HEAD`) and the backup
    ``pairs`` (``(array, its copy)``).  The arrays must stay alive and in place while the
    table is used."""
    floats, ints = flat_config(cfg)
    result = np.zeros(3, dtype=np.int64)
    numbers = [int({**head, "backup_pairs": len(pairs)}[k]) for k in HEAD]
    rows = [flat_table(state, end, ws, out, cfg), table_row(floats), table_row(ints),
            table_row(result), numbers + [0] * (TABLE_COLUMNS - len(HEAD)),
            backup_table(pairs)]  # fmt: skip
    table = np.concatenate([np.asarray(r, dtype=np.int64) for r in rows])
    return CallTable(table, floats, ints, result)


def advance_flat(call, t_end, backup):  # pragma: no cover - compiled
    """:func:`advance` on the arrays of the table ``call`` (:func:`call_table`), after
    copying its backup pairs if ``backup``; writes the loop's status and the samples and
    events written into the table's result, and returns :data:`FLAT_QUIET` if the loop
    reached ``t_end`` leaving no event to book (none recorded, none past ``t_end``), else
    the status.  It does not start (:data:`FLAT_LOW_BUDGET`) when the run has taken more
    steps than the table's step limit.  A caller that calls once per drive cycle unboxes
    one array here instead of some sixty arrays and thirty numbers."""
    result = AT_I1(call, RESULT_ROW)
    state, end, ws, out = _unflatten(call)
    if out.stats[SS_STEPS] + out.stats[SS_REJECTED] > call[_H_LIMIT]:
        result[0] = FLAT_LOW_BUDGET
        result[1] = 0
        result[2] = 0
        return FLAT_LOW_BUDGET
    if backup:
        for k in range(call[_H_PAIRS]):
            src = AT_I1(call, BACKUP_ROW + 2 * k)
            dst = AT_I1(call, BACKUP_ROW + 2 * k + 1)
            for i in range(src.shape[0]):
                dst[i] = src[i]
    cfg = _config_from(call, AT_F1(call, CF_ROW), AT_I1(call, CI_ROW))
    status, n_out, n_ev = CALL_ADVANCE(call[_H_ADDRESS], state, end, t_end, cfg, ws, out)
    result[0] = status
    result[1] = n_out
    result[2] = n_ev
    if status != ST_DONE:
        return status
    if n_ev == 0 or (call[_H_RECORD] == 0 and out.ev_t[n_ev - 1] <= t_end):
        return FLAT_QUIET
    return status


def evaluate_rhs(t, y, mode, P, FP, DP, out, rw):  # pragma: no cover - compiled
    """The bound right-hand side, as an entry point of a shape's kernels (tests, tools)."""
    RHS(t, y, mode, P, FP, DP, out, rw)
