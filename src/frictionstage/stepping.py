"""The stepping interface: advance the plant call by call, in the co-simulation style.

A :class:`Stepper` is made from a :class:`~frictionstage.problem.Problem` and advanced by a
time (:meth:`Stepper.advance`) or by drive cycles (:meth:`Stepper.advance_cycles`), like an
FMU's ``doStep``.  Between calls you read the pose, the velocities, the contact state, the
contact forces and the full state, change the drive (:meth:`Stepper.set_drive`, or the fast
:meth:`Stepper.set_elliptical` for a per-cycle controller), and take and restore snapshots.
This is the way to put your own controller around the plant::

    from frictionstage import Problem, Stepper

    plant = Stepper(Problem.from_preset("thesis"))
    for k in range(100):
        x, y, theta = plant.pose                  # or a sensor model of it
        directions, amplitudes = my_controller(x, y, theta)
        plant.set_elliptical(directions, amplitudes)
        plant.advance_cycles(1)

The integrator's own state runs on past the end of a call (the step that crosses it is not
shortened; the state at the end comes from its dense output), so ten calls of 1 ms give the
same result as one call of 10 ms, to rounding, while the drive is unchanged.  Changing the
drive restarts the integrator at the end of the last call, with the new drive.
:func:`frictionstage.simulate` runs on a stepper too.

A call without samples, from its second on, enters the compiled loop through one table of
the stepper's array addresses (:func:`frictionstage.engine.integrate.advance_flat`), which
also backs up what a failed call gives back, checks the step budget and says whether Python
has anything to book: one ``advance_cycles(1)`` per cycle costs about 1.1 times a batched
cycle, 1.2 with ``set_elliptical`` before it (``benchmarks/bench_per_call.py``).  A call
that ends in free flight leaves the phase's closed form and the contact start its scan found
past the end to the next call, so per-cycle calls take the steps and right-hand sides of
one long call.

The stepper's read-only state is :class:`~frictionstage.stepreadout.StepperReadout`, its drive
changes :class:`~frictionstage.stepdrive.StepperDrive` (both inherited), and its initial state
:mod:`frictionstage.stepstart`.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import namedtuple
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.drive import DriveSignal
from frictionstage.engine.core import (
    Core,
    build,
    config_for,
    drive_data,
    free_flight_exact,
    law_parameters,
)
from frictionstage.engine.integrate import (
    FLAT_LOW_BUDGET,
    FLAT_QUIET,
    LI_NEXT_SAMPLE,
    LI_RHS_STALE,
    LS_H,
    LS_T,
    End,
    LoopConfig,
    Output,
    State,
    call_table,
    make_workspace,
)
from frictionstage.engine.layout import (
    EV_CONTACT_START,
    SS_REJECTED,
    SS_STEPS,
    STATS,
    Status,
)
from frictionstage.engine.model import pack_parameters
from frictionstage.params import ParameterError, check_number
from frictionstage.problem import Problem
from frictionstage.recorder import Recorder, Sampler
from frictionstage.stepcost import (
    WARN_STEPS,
    CostEstimate,
    estimate_cost,
    state_scales,
    time_scales,
)
from frictionstage.stepdrive import StepperDrive
from frictionstage.stepreadout import _NO_EVENTS, StepperReadout
from frictionstage.stepstart import initial_condition

__all__ = [
    "Stepper",
    "Snapshot",
    "SimulationError",
    "state_scales",
    "time_scales",
    "estimate_cost",
    "CostEstimate",
    "stepper_fingerprint",
    "Recorder",
    "Sampler",
]

#: Steps the compiled loop takes before it hands control back to Python (so that Ctrl-C,
#: SIGTERM and progress act within a fraction of a second).
STEP_BUDGET = 20_000
#: A call whose mean step falls below this fraction of the model's fastest time scale has
#: stalled (the steps collapse at a discontinuity the integrator cannot pass).
STALL_FRACTION = 1e-4
_EVENT_CAPACITY = 4096


class SimulationError(RuntimeError):
    """The integration could not finish; the message says where and why."""


#: Calls longer than this many drive periods have their cost estimated first (shorter
#: ones cannot be absurd, and a per-cycle caller pays nothing for the check).
_COST_CHECK_PERIODS = 1000
_DONE = int(Status.DONE)
#: A call is refused when its estimate exceeds this many times the steps left: the
#: estimate is pessimistic (contact all the time, 1.5 steps per fastest time scale: 130
#: steps per cycle of the thesis stage, which takes 13), so only a wide margin is sure.
_MAX_STEPS_MARGIN = 100.0


#: The free-flight work's arrays that hold an open phase's closed-form solution (and the
#: tips of the contact start its scan found).
_FREE_PHASE_FIELDS = ("lam", "bt", "a", "gb", "ga", "zc", "q", "gc", "y0", "scan_roots")
_FlatCall = namedtuple("_FlatCall", ["ws", "cfg", "fn", "table", "result", "pairs", "keep"])
"""A stepper's per-cycle entry (:meth:`Stepper._flat_call`): the workspace and configuration
it was made for, ``advance_flat`` compiled, the one table of the call
(:func:`~frictionstage.engine.integrate.call_table`), its result (status, samples, events),
the backup pairs, and what the table points into (kept alive with it)."""


@dataclass(frozen=True)
class Snapshot:
    """A stepper's complete state at one instant (see :meth:`Stepper.snapshot`).

    ``fingerprint`` identifies the stepper it belongs to (:func:`stepper_fingerprint`: its
    stage, model and solver options, state layout and kind of drive; the drive itself may
    change between snapshots, see :meth:`Stepper.set_drive`).
    """

    time: float
    arrays: dict[str, np.ndarray]
    drive: DriveSignal
    drive_data: np.ndarray
    contact_starts: np.ndarray
    pending: tuple  # (times, actuators, kinds) of events past the snapshot's time
    recorded: int = 0  # events recorded up to the snapshot
    fingerprint: tuple[tuple[str, str], ...] = ()


def stepper_fingerprint(problem: Problem, layout) -> tuple[tuple[str, str], ...]:
    """What a stepper's snapshots depend on, part by part: SHA-256 digests of the stage
    (``parameters``), the ``model`` and ``solver`` options, the state ``layout`` and the kind
    of ``drive`` (its kernel and whether it has a harmonic form; not its settings, which
    :meth:`Stepper.set_drive` may change)."""
    content = problem.content()
    comp = problem.drive.compiled(problem.parameters)  # type: ignore[union-attr]
    kernel = getattr(comp.kernel, "__qualname__", type(comp.kernel).__name__)
    parts = {
        "parameters": content["parameters"],
        "model": content["model"],
        "solver": content["solver"],
        "layout": [int(layout.n_total), *(str(name) for name in layout.names(()))],
        "drive": [kernel, comp.harmonic is None],
    }
    return tuple(
        (name, hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest())
        for name, value in parts.items()
    )


class Stepper(StepperReadout, StepperDrive):
    """The plant, advanced call by call (see the module docstring).

    Parameters
    ----------
    problem : Problem
        The stage, drive, model and solver.
    initial_state : array, optional
        The model's states at ``t0`` (``6 + 10 N`` physical states and the model options'
        own, as :attr:`state`); default: all zero, as ``s77.m`` (with the ``preload``
        contact, the stage resting on the tips).
    initial_mode : N ints, optional
        Contact state at ``t0`` (0 free, 1 slipping, 2 sticking; default: decided from the
        initial tip heights).
    t0 : float
        Start time [s] (the drive phase is taken at absolute time).
    record_events : bool
        Keep every contact event (time, actuator, kind) in :attr:`events`; otherwise only
        their counts (bounded memory for long runs).
    """

    def __init__(
        self,
        problem: Problem,
        *,
        initial_state: Any = None,
        initial_mode: Any = None,
        t0: float = 0.0,
        record_events: bool = False,
    ) -> None:
        if not isinstance(problem, Problem):
            raise ParameterError(f"problem: expected a Problem, got {type(problem).__name__}")
        t0 = check_number("t0", t0, "finite")
        self._problem = problem
        params = problem.parameters
        model = problem.model
        solver = problem.solver
        self._law = model.law(params)
        self._comp = problem.drive.compiled(params)  # type: ignore[union-attr]
        self._config = config_for(params, model, self._comp, solver)
        self._core: Core = build(self._config)
        self.layout = self._config.layout_for(self._law)
        self._fingerprint = stepper_fingerprint(problem, self.layout)
        lay = self.layout
        n = lay.n_total
        self._P = pack_parameters(params, model)
        if self._config.graph is not None:
            self._FP = self._config.graph.parameters(params)
        else:
            self._FP = law_parameters(self._config, self._law)
        self._DP = drive_data(self._comp)
        self._free_exact = free_flight_exact(model, self._comp, solver)
        self._ws = make_workspace(n, lay.n_actuators, self._comp.harmonic)
        period = problem.period
        self._period = period
        self._atol = solver.rtol * state_scales(problem, lay)
        self._h_max = solver.max_step_fraction * period
        self._free_grid = self._scan_grid()
        y, mode = initial_condition(problem, lay, self._law, initial_state, initial_mode)
        self._y = y
        self._mode = mode
        self._f = np.zeros(n)
        self._y_end = y.copy()
        self._mode_end = mode.copy()
        self._t = t0
        self._t0 = t0
        self._start = (y.copy(), mode.copy())
        self._stats = np.zeros(len(STATS), dtype=np.int64)
        self._ws.ls_f[LS_T] = t0
        self._ws.ls_f[LS_H] = min(1e-3 * period, self._h_max)
        spent_before = self._core.compile_s + self._core.load_s
        self._ws.ls_i[LI_RHS_STALE] = 1  # the loop evaluates the derivative at the start
        self._ev_t = np.empty(_EVENT_CAPACITY)
        self._ev_j = np.empty(_EVENT_CAPACITY, dtype=np.int64)
        self._ev_kind = np.empty(_EVENT_CAPACITY, dtype=np.int64)
        self._dummy_t = np.empty(1)
        self._dummy_y = np.empty((1, n))
        self._dummy_mode = np.empty((1, lay.n_actuators), dtype=np.int64)
        # events found by the loop past the current call's end: (times, actuators, kinds)
        self._pending = _NO_EVENTS
        self._record = bool(record_events)
        self._recorded: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._n_recorded = 0
        self._shape = self._core.shape_for(self.layout, self._law)
        self._cfg = self._loop_config(False, 0.0, 1.0)
        self._basis: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        # the directions and amplitudes set_elliptical set last (2, N), until the drive
        # object is made to match them
        self._elliptical: np.ndarray | None = None
        self._last_elliptical: np.ndarray | None = None
        self._steer: tuple | None = None
        self._one_amplitude = np.zeros(1)
        self._directions = np.zeros(lay.n_actuators)
        self._amplitudes = np.zeros(lay.n_actuators)
        # Load (or compile) the loop now, with a call that ends where it starts, so that no
        # run's timing includes it.
        # the integrator's state, the end state and the outputs as the loop takes them (the
        # same arrays on every call)
        self._state = State(y, self._f, mode)
        self._end = End(self._y_end, self._mode_end)
        self._out = Output(self._dummy_t, self._dummy_y, self._dummy_mode, self._ev_t,
                           self._ev_j, self._ev_kind, self._stats)  # fmt: skip
        self._core.advance(self._state, self._end, t0, self._cfg, self._ws, self._out)
        self._setup_cpu_s = self._core.compile_s + self._core.load_s - spent_before
        # the loop called without numba's dispatch, per kind of call (with samples or not);
        # every argument is an array or tuple this stepper made, so the types are fixed
        self._typed: dict[bool, Any] = {}
        # the loop on one table of this stepper's arrays (for the workspace it was made of)
        self._flat: _FlatCall | None = None
        self._backed_up = False
        self._tau_min: float | None = None

    # ------------------------------------------------------------------ set-up
    def _scan_grid(self) -> float:
        """Scan spacing for contact starts in free flight: 1/8 of the fastest oscillation.

        Two extrema of the tip height are then at least four grid intervals apart, so each
        interval holds at most one and a grazing maximum shows as a sign change of the slope.
        """
        p = self._problem.parameters
        ma, cm, ba = p.element_mass, p.element_compliance, p.element_damping
        fastest = self._problem.drive.fastest_angular_frequency(p)  # type: ignore[union-attr]
        disc = 4.0 * ma / cm - ba * ba
        if disc > 0:
            fastest = max(fastest, math.sqrt(disc) / (2.0 * ma))
        return 2.0 * math.pi / fastest / 8.0

    def _loop_config(self, sampling: bool, t0_samples: float, dt_samples: float) -> LoopConfig:
        s = self._problem.solver
        return LoopConfig(
            self._P,
            self._FP,
            self._DP,
            self._atol,
            s.rtol,
            self._h_max,
            s.simultaneity,
            self._free_grid,
            self._period,  # the contact scan looks a cycle past a call's end
            float(t0_samples),
            float(dt_samples),
            bool(sampling),
            STEP_BUDGET,
            self._free_exact,
            self._shape,
        )

    # ------------------------------------------------------------------ advancing
    def advance(self, duration: float) -> None:
        """Advance by ``duration`` seconds (> 0)."""
        d = check_number("duration", duration, "positive")
        self.advance_to(self._t + d)

    def advance_cycles(self, cycles: int = 1, *, sampler: Sampler | None = None) -> None:
        """Advance by a whole number of drive periods (samples into ``sampler``, a
        :class:`Recorder` say, as :meth:`advance_to`)."""
        if type(cycles) is not int and (
            isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer))
        ):
            raise ParameterError(f"cycles: must be a positive whole number, got {cycles!r}")
        if cycles < 1:
            raise ParameterError(f"cycles: must be a positive whole number, got {cycles!r}")
        t_end = self._t + int(cycles) * self._period
        # a controller's one cycle: _advance_checked's path without its checks' arithmetic
        # (one cycle is never a call to check the cost of, unless the steps are capped so)
        if (
            cycles == 1
            and sampler is None
            and self._period <= WARN_STEPS * self._h_max
            and self._advance_flat_once(t_end)
        ):
            return
        self._advance_checked(t_end, sampler, None)

    def recorder(self, interval: float, *, capacity: int = 4096) -> Recorder:
        """A :class:`Recorder` of this stepper's trajectory from :attr:`time` on, every
        ``interval`` [s]: pass it as ``sampler=`` to the calls to record, then
        ``to_dataset()``."""
        return Recorder(self, interval, capacity=capacity)

    def advance_to(
        self,
        t_end: float,
        *,
        sampler: Sampler | None = None,
        progress: Any = None,
    ) -> None:
        """Advance to the time ``t_end`` [s] (after :attr:`time`), optionally taking samples
        into ``sampler``.

        ``progress`` follows :mod:`frictionstage.progress` (default None: nothing), in
        simulated seconds from the current time; a :class:`~frictionstage.progress.
        ProgressMeter` passed in is updated but not closed.

        Raises
        ------
        ParameterError
            For a ``t_end`` not after :attr:`time`, or a call whose expected cost is absurd
            (the message gives the estimate and what sets it), before anything runs.
        SimulationError
            When the integration cannot finish; the stepper is then back at its state
            before the call (samples already handed to ``sampler`` stay there).
        """
        t_end = check_number("t_end", t_end, "finite")
        if not t_end > self._t:
            raise ParameterError(f"t_end: must lie after the current time {self._t}, got {t_end}")
        self._advance_checked(t_end, sampler, progress)

    def _advance_checked(self, t_end: float, sampler: Sampler | None, progress: Any) -> None:
        """:meth:`advance_to` for a finite ``t_end`` after :attr:`time`."""
        span = t_end - self._t
        if span > _COST_CHECK_PERIODS * self._period or span > WARN_STEPS * self._h_max:
            self._check_cost(span)
        elif sampler is None and progress is None and self._advance_flat_once(t_end):
            return
        # Without samples and events left from the last call (the common per-cycle call),
        # the compiled call itself backs up the arrays first.
        flat = self._flat
        if sampler is not None or self._pending[0].size:
            flat = None
        elif flat is None or flat.ws is not self._ws or flat.cfg is not self._cfg:
            flat = self._flat_call()
        if flat is None:
            saved = self._loop_state()
        else:  # what _loop_state returns, without its look-ups (a per-cycle caller's path)
            saved = (flat.pairs, self._t, self._pending, self._n_recorded, len(self._recorded))
        self._backed_up = flat is None
        try:
            self._advance_to(t_end, sampler, progress, flat)
        except BaseException:
            # a call that fails leaves the stepper where it was
            self._put_loop_state(saved, arrays=self._backed_up)
            raise

    def _advance_flat_once(self, t_end: float) -> bool:
        """The per-cycle caller's path of :meth:`_advance_to`: one call of the per-cycle
        entry, when it is loaded for this stepper's arrays, no events wait from the last
        call and the step budget has room.  Returns False, having done nothing, when it does
        not apply; when the call stops short of ``t_end`` (a buffer, the event list or the
        step budget), :meth:`_advance_to` goes on from there."""
        flat = self._flat
        if flat is None or flat.ws is not self._ws or flat.cfg is not self._cfg:
            return False
        if self._pending[0].size:
            return False
        # The compiled call checks the step budget, backs up the arrays, runs the loop and
        # says whether anything is left to do here.
        try:
            code = flat.fn(flat.table, t_end, True)
        except BaseException:
            # an interrupt (Ctrl-C during the call) is raised as the compiled call returns:
            # undo the call, which backed the arrays up first unless it did not start
            if flat.result.item(0) != FLAT_LOW_BUDGET:
                self._put_loop_state(self._loop_state(copy=False))
            raise
        if code == FLAT_QUIET:
            self._t = t_end
            return True
        if code == FLAT_LOW_BUDGET:
            return False
        # the compiled call changed only the arrays it backed up
        saved = (flat.pairs, self._t, self._pending, self._n_recorded, len(self._recorded))
        self._backed_up = True
        try:
            status, n_ev = flat.result.item(0), flat.result.item(2)
            if n_ev and (self._record or self._ev_t.item(n_ev - 1) > t_end):
                self._take_events(n_ev, t_end)
            if status != _DONE:
                if status < 0:
                    raise SimulationError(self._failure(Status(status)))
                self._advance_to(t_end, None, None, flat)
        except BaseException:
            self._put_loop_state(saved)
            raise
        self._t = t_end
        return True

    def _flat_call(self) -> _FlatCall | None:
        """The per-cycle entry (:data:`_FlatCall`) once the loop is loaded for this
        stepper's arrays, else None (the first call goes through numba's dispatch, which
        loads the loop).  The table holds the arrays' addresses: the entry keeps every one
        of them alive, and it is made again when the workspace or the configuration is (the
        state, end and output arrays are the stepper's for its whole life)."""
        if self._typed.get(False) is None:
            return None
        cfg = self._cfg
        args = (self._state, self._end, self._t, cfg, self._ws, self._out)
        address = self._core.loop_address(args)
        if address is None:
            return None
        pairs = self._loop_state(copy=False)[0]
        head = {"address": address, "step_limit": self._problem.solver.max_steps - STEP_BUDGET,
                "record": self._record}  # fmt: skip
        try:
            call = call_table(self._state, self._end, self._ws, self._out, cfg, head, pairs)
        except ValueError:
            return None  # not the arrays the table reads: numba's dispatch types them
        fn = self._core.flat_entry((call.table, self._t, True))
        keep = (self._state, self._end, self._out, call)
        self._flat = _FlatCall(self._ws, cfg, fn, call.table, call.result, pairs, keep)
        return self._flat

    def _advance_to(
        self,
        t_end: float,
        sampler: Sampler | None,
        progress: Any,
        flat: _FlatCall | None = None,
    ) -> None:
        meter = None
        if progress is not None and progress is not False:
            from frictionstage.progress import ProgressMeter, progress_meter

            owned = not isinstance(progress, ProgressMeter)
            meter = progress_meter(progress, total=t_end - self._t, unit="s", desc="advance")
            t_from = self._t
        core = self._core
        if sampler is None:
            cfg = self._cfg
            out = self._out
        else:
            cfg = self._loop_config(True, sampler.t0, sampler.interval)
            if isinstance(sampler, Recorder):
                sampler.resume(self)
                self._ws.ls_i[LI_NEXT_SAMPLE] = sampler.next_index
            out_t, out_y, out_mode = sampler.buffers(self.layout)
            out = self._out._replace(t=out_t, y=out_y, mode=out_mode)
        if self._pending[0].size:
            self._settle_events(t_end)
        max_steps = self._problem.solver.max_steps
        stats = self._stats
        ls_f = self._ws.ls_f
        ev_t = self._ev_t
        sampling = sampler is not None
        advance = self._typed.get(sampling)
        backup = not self._backed_up
        while True:
            # .item(): Python numbers, cheaper than numpy's scalars for a per-cycle caller
            t_before = ls_f.item(LS_T)
            steps_before = stats.item(SS_STEPS) + stats.item(SS_REJECTED)
            if max_steps - steps_before < STEP_BUDGET:
                cfg = cfg._replace(step_budget=max(max_steps - steps_before + 1, 1))
                if flat is not None and not self._backed_up:
                    self._loop_state()  # the call below does not back up
                    self._backed_up = True
                flat = None  # its configuration has the whole budget
            if flat is not None:
                self._backed_up = True  # the compiled call copies first
                flat.fn(flat.table, t_end, backup)  # the budget has room (above)
                status, n_out, n_ev = flat.result.tolist()
                backup = False
            elif advance is None:
                args = (self._state, self._end, t_end, cfg, self._ws, out)
                status, n_out, n_ev = core.advance(*args)
                advance = core.typed_entry("advance", args)
                if advance is not None:
                    self._typed[sampling] = advance
            else:
                status, n_out, n_ev = advance(self._state, self._end, t_end, cfg, self._ws, out)
            if n_ev and (self._record or ev_t.item(n_ev - 1) > t_end):
                self._take_events(n_ev, t_end)  # counted now: memory stays bounded
            if n_out and sampler is not None:
                sampler.take(n_out)
            if status == _DONE:
                break
            if status < 0:
                raise SimulationError(self._failure(Status(status)))
            steps_now = int(self._stats[SS_STEPS] + self._stats[SS_REJECTED])
            if steps_now > max_steps:
                raise SimulationError(self._failure(Status.MAX_STEPS))
            if status == Status.STEP_BUDGET:
                mean_step = (float(ls_f[LS_T]) - t_before) / max(steps_now - steps_before, 1)
                tau_min = self._fastest_time_scale()
                if mean_step < STALL_FRACTION * tau_min:
                    raise SimulationError(self._stall(mean_step, tau_min))
            if meter is not None:
                meter.update(min(float(ls_f[LS_T]), t_end) - t_from)
        self._t = t_end
        if meter is not None:
            meter.update(t_end - t_from)
            if owned:
                meter.close()

    def _loop_state(self, copy: bool = True) -> tuple:
        """Copies of everything :meth:`advance_to` changes (for :meth:`_put_loop_state`),
        into buffers kept with the workspace (without ``copy``: the buffers, which the
        compiled call of :meth:`_flat_call` fills)."""
        backup = self.__dict__.get("_backup")
        if backup is None or backup[0] is not self._ws:
            ws = self._ws
            free = [getattr(ws.ff, name) for name in _FREE_PHASE_FIELDS]
            arrays = [self._y, self._f, self._mode, self._y_end, self._mode_end, self._stats,
                      ws.ls_f, ws.ls_i, ws.last.y_prev, ws.last.mode_prev, ws.rk.F,
                      ws.ev.starts, *free]  # fmt: skip
            backup = (ws, [(a, np.empty_like(a)) for a in arrays])
            self._backup = backup
        if copy:
            for target, kept in backup[1]:
                kept[...] = target
        return backup[1], self._t, self._pending, self._n_recorded, len(self._recorded)

    def _put_loop_state(self, saved: tuple, arrays: bool = True) -> None:
        pairs, self._t, self._pending, self._n_recorded, n_blocks = saved
        if arrays:
            for target, kept in pairs:
                target[...] = kept
        del self._recorded[n_blocks:]

    def _check_cost(self, duration: float) -> None:
        """Refuse, before it starts, a call whose expected cost is absurd (as the command
        line does) or far beyond the steps the solver options allow."""
        cost = estimate_cost(self._problem, duration)
        left = self._problem.solver.max_steps - int(
            self._stats[SS_STEPS] + self._stats[SS_REJECTED]
        )
        if cost.refuse:
            raise ParameterError(f"duration: {duration:.6g} s: {cost.message}")
        least = duration / self._h_max  # no step is longer than the cap: a sure bound
        if least > left:
            raise ParameterError(
                f"solver.max_step_fraction: {self._problem.solver.max_step_fraction:.3g} of "
                f"the drive period caps the steps at {self._h_max:.3g} s, so {duration:.6g} s "
                f"needs at least {least:.3g} steps, more than the {left} that solver.max_steps "
                "leaves; raise max_step_fraction"
            )
        if cost.steps > _MAX_STEPS_MARGIN * left:
            raise ParameterError(
                f"duration: {duration:.6g} s needs {cost.message.split(';')[0]}, far beyond "
                f"the {left} steps that solver.max_steps leaves; advance in shorter calls "
                "with a larger max_steps, or less"
            )

    def _take_events(self, n_ev: int, t_end: float) -> None:
        """Book the ``n_ev`` events the loop just wrote.  The loop counts every contact
        start itself; events past ``t_end`` (inside the step that crossed it) belong to the
        call that reaches them, so they wait in :attr:`_pending`, uncounted until then."""
        t, j, k = self._ev_t[:n_ev], self._ev_j[:n_ev], self._ev_kind[:n_ev]
        if t[n_ev - 1] <= t_end:  # the common case (events come in time order)
            if self._record:
                self._recorded.append((t.copy(), j.copy(), k.copy()))
                self._n_recorded += n_ev
            return
        later = t > t_end
        now = ~later
        if self._record and now.any():
            self._recorded.append((t[now], j[now], k[now]))
            self._n_recorded += int(now.sum())
        np.subtract.at(self._ws.ev.starts, j[later & (k == EV_CONTACT_START)], 1)
        pt, pj, pk = self._pending
        self._pending = (np.concatenate((pt, t[later])), np.concatenate((pj, j[later])),
                         np.concatenate((pk, k[later])))  # fmt: skip

    def _settle_events(self, t_end: float) -> None:
        """Waiting events up to ``t_end`` belong to the call that reaches ``t_end``."""
        t, j, k = self._pending
        if t.size == 0:
            return
        now = t <= t_end
        starts = j[now & (k == EV_CONTACT_START)]
        np.add.at(self._ws.ev.starts, starts, 1)
        if self._record and now.any():
            self._recorded.append((t[now], j[now], k[now]))
            self._n_recorded += int(now.sum())
        later = ~now
        self._pending = (t[later], j[later], k[later])

    def _fastest_time_scale(self) -> float:
        if self._tau_min is None:
            self._tau_min = min(v[0] for v in time_scales(self._problem).values())
        return self._tau_min

    def _stall(self, mean_step: float, tau_min: float) -> str:
        """Why the step size collapsed, in words."""
        t = float(self._ws.ls_f[LS_T])
        scales = time_scales(self._problem)
        name, (value, which) = min(scales.items(), key=lambda kv: kv[1][0])
        text = (
            f"integration stalled at t = {t:.9g} s: the steps shrank to {mean_step:.2g} s, "
            f"{mean_step / value:.1g} of the model's fastest time scale (the {name}, "
            f"{value:.3g} s, set by {which})"
        )
        if mean_step >= 0.5 * self._h_max:
            fraction = self._problem.solver.max_step_fraction
            return (
                f"integration too slow at t = {t:.9g} s: the steps are held at the cap "
                f"solver.max_step_fraction = {fraction:.3g} of the drive period "
                f"({self._h_max:.3g} s), {self._h_max / value:.1g} of the model's fastest "
                f"time scale (the {name}, {value:.3g} s); raise max_step_fraction"
            )
        in_contact = [j + 1 for j in range(self.layout.n_actuators) if self._mode[j] != 0]
        if in_contact and not self._law.has_stick:
            text += (
                f"; actuator(s) {', '.join(map(str, in_contact))} in contact: at zero slip the "
                f"{self._law.name!r} friction law's Coulomb force flips sign with the slip "
                "(mu Fz dv/|dv|), a sliding mode an integrator cannot follow; a law with a "
                "stick phase (friction = 'stick-slip' or 'lugre') can"
            )
        return text

    def _failure(self, status: Status) -> str:
        t = float(self._ws.ls_f[LS_T])
        text = f"integration stopped at t = {t:.9g} s: {status.message}"
        if status in (Status.MAX_STEPS, Status.STEP_TOO_SMALL):
            scales = time_scales(self._problem)
            name, (value, which) = min(scales.items(), key=lambda kv: kv[1][0])
            text += (
                f" The shortest time scale of the model is the {name}, {value:.3g} s "
                f"(set by {which}); the drive period is {self._period:.3g} s."
            )
            if self._h_max < 0.1 * value:
                text += (
                    f" The steps are capped at {self._h_max:.3g} s by solver."
                    f"max_step_fraction = {self._problem.solver.max_step_fraction:.3g}; "
                    "raise it."
                )
        return text

    # ------------------------------------------------------------------ snapshots
    def snapshot(self) -> Snapshot:
        """The complete state now (integrator included), for :meth:`restore`."""
        self._sync_drive()
        arrays = {name: a.copy() for name, a in self._state_arrays().items()}
        return Snapshot(
            self._t,
            arrays,
            self.drive,
            self._DP.copy(),
            self._ws.ev.starts.copy(),
            tuple(a.copy() for a in self._pending),
            self._n_recorded,
            self._fingerprint,
        )

    def restore(self, snap: Snapshot) -> None:
        """Return to a :meth:`snapshot` of this stepper (or of one built from an equal
        problem: the same stage, model and solver options and kind of drive).

        Raises
        ------
        ParameterError
            For anything else, before the stepper changes (the message names what
            differs).
        """
        if not isinstance(snap, Snapshot):
            raise ParameterError(f"snapshot: expected a Snapshot, got {type(snap).__name__}")
        if snap.fingerprint != self._fingerprint:
            theirs = dict(snap.fingerprint)
            differ = [k for k, v in self._fingerprint if theirs.get(k) != v]
            raise ParameterError(
                f"snapshot: taken from a stepper of another problem (its {', '.join(differ)} "
                "differ); restore it into the stepper that took it"
            )
        shapes = {k: v.shape for k, v in self._state_arrays().items()}
        wrong = [k for k, shape in shapes.items() if snap.arrays.get(k, np.empty(0)).shape != shape]
        if snap.drive_data.shape == self._DP.shape and wrong:
            raise ParameterError(f"snapshot: its {wrong[0]} does not fit this stepper")
        saved = self.snapshot()
        try:
            self._restore(snap)
        except BaseException:
            self._restore(saved)  # a restore that fails leaves the stepper as it was
            raise

    def _state_arrays(self) -> dict[str, np.ndarray]:
        """The arrays a snapshot holds, by name (the stepper's own, not copies)."""
        ws = self._ws
        out = {
            "y": self._y,
            "f": self._f,
            "mode": self._mode,
            "y_end": self._y_end,
            "mode_end": self._mode_end,
            "stats": self._stats,
            "ls_f": ws.ls_f,
            "ls_i": ws.ls_i,
            "y_prev": ws.last.y_prev,
            "mode_prev": ws.last.mode_prev,
            "F": ws.rk.F,
        }
        for name in _FREE_PHASE_FIELDS:
            out["ff_" + name] = getattr(ws.ff, name)
        return out

    def _restore(self, snap: Snapshot) -> None:
        self._elliptical = None
        if snap.drive_data.shape != self._DP.shape:
            self.set_drive(snap.drive)
        a = snap.arrays
        self._y[...] = a["y"]
        self._f[...] = a["f"]
        self._mode[...] = a["mode"]
        self._y_end[...] = a["y_end"]
        self._mode_end[...] = a["mode_end"]
        self._stats[...] = a["stats"]
        ws = self._ws
        ws.ls_f[...] = a["ls_f"]
        ws.ls_i[...] = a["ls_i"]
        ws.last.y_prev[...] = a["y_prev"]
        ws.last.mode_prev[...] = a["mode_prev"]
        ws.rk.F[...] = a["F"]
        for name in _FREE_PHASE_FIELDS:
            getattr(ws.ff, name)[...] = a["ff_" + name]
        self._DP[...] = snap.drive_data
        comp = snap.drive.compiled(self._problem.parameters)
        if comp.harmonic is not None:
            ws.ff.h_sin[...] = comp.harmonic.sin_amplitude
            ws.ff.h_cos[...] = comp.harmonic.cos_amplitude
            ws.ff.h_off[...] = comp.harmonic.offset
            ws.ff.h_w[...] = comp.harmonic.angular_frequency
        self._problem = self._problem.replace(drive=snap.drive)
        self._period = snap.drive.period
        self._tau_min = None
        self._t = snap.time
        self._ws.ev.starts[...] = snap.contact_starts
        self._pending = tuple(a.copy() for a in snap.pending)  # type: ignore[assignment]
        if self._n_recorded > snap.recorded:  # forget the events after the snapshot
            t, j, k = self.event_arrays()
            n = snap.recorded
            self._recorded = [(t[:n], j[:n], k[:n])] if n else []
            self._n_recorded = n
        self._basis = None
        self._last_elliptical = None
        self._h_max = self._problem.solver.max_step_fraction * self._period
        self._free_grid = self._scan_grid()
        self._cfg = self._loop_config(False, 0.0, 1.0)
