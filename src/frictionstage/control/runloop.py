"""The closed loop's run: one drive cycle at a time on the full hybrid plant, the per-cycle
records, and the dataset they make (see :mod:`~frictionstage.control.closedloop` for the loop's
design)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import xarray as xr

from frictionstage.control.controller import PHASES, Command, Controller, PoseController
from frictionstage.control.loopfit import LoopIdentifier
from frictionstage.control.looprun import LoopRun
from frictionstage.control.loopsetup import (
    LoopSettings,
    PositionSensor,
    Window,
    _checked_sensor_window,
    _pose,
    _whole,
    loop_problems,
    make_controller,
)
from frictionstage.control.loopsummary import loop_summary
from frictionstage.engine.integrate import LI_NEXT_SAMPLE
from frictionstage.params import ParameterError, StageParameters
from frictionstage.problem import Problem

__all__ = ["MAX_LOOP_CYCLES", "run_closed_loop"]

#: Longest closed-loop run [cycles]: its per-cycle records take about 150 bytes per cycle
#: (0.75 GB here) and a CSV row each.
MAX_LOOP_CYCLES = 5_000_000


class _Records:
    """Per-cycle records in preallocated arrays (row k: the start of cycle k)."""

    def __init__(self, rows: int, n_act: int) -> None:
        self.true = np.empty((rows, 3))
        self.meas = np.empty((rows, 3))
        self.goal = np.empty((rows, 3))
        self.dirs = np.zeros((rows, n_act))
        self.amps = np.zeros((rows, n_act))
        self.contacts = np.zeros((rows, n_act), dtype=np.int64)
        self.phase = np.zeros(rows, dtype=np.int8)

    def held(self, k: int, m: int, dirs: Any, amps: Any, phase: int, contacts: np.ndarray) -> None:
        """Rows ``k .. k + m - 1``: one drive held for ``m`` cycles (directions [deg],
        amplitudes [V], the controller's phase) and its ``contacts`` (contact periods per
        actuator over the hold) spread evenly, the remainder in the first row."""
        self.dirs[k : k + m] = dirs
        self.amps[k : k + m] = amps
        self.phase[k : k + m] = phase
        per = contacts // m
        self.contacts[k : k + m] = per
        self.contacts[k] += contacts - per * m

    def finish(self, k: int, last_dirs: np.ndarray, end: tuple | None) -> None:
        """Row ``k``, after the last cycle: the drive off at the directions last given [deg],
        and ``end``, the true pose, the reading and the target there, unless the row holds
        them already (a run that stopped on its hold: None)."""
        if end is not None:
            self.true[k], self.meas[k], self.goal[k] = end
        self.dirs[k] = last_dirs
        self.amps[k] = 0.0
        self.phase[k] = 2


class _Shadow:
    """The controller's full model run beside the plant on the same drive, from the same
    start: what a cycle's command does to the stage as far as the model knows
    (:meth:`~frictionstage.control.controller.PoseController.refine`, for tracking)."""

    def __init__(self, model: Problem, period: float, initial_state: Any = None) -> None:
        from frictionstage.stepping import Stepper

        self.stepper = Stepper(model, initial_state=initial_state)
        self.t0 = self.stepper.time
        self.period = period

    def predictor(self, k: int) -> Callable[[tuple, tuple], np.ndarray]:
        """``predict(directions, amplitudes)``: the pose change over cycle ``k``."""
        st = self.stepper
        end = self.t0 + (k + 1) * self.period

        def predict(dirs: tuple, amps: tuple) -> np.ndarray:
            snap = st.snapshot()
            before = st.pose
            st.set_elliptical(dirs, amps)
            st.advance_to(end)
            moved = st.pose - before
            st.restore(snap)
            return moved

        return predict

    def advance(self, k: int, cycles: int, dirs: tuple, amps: tuple) -> None:
        """Cycles ``k .. k + cycles - 1`` under this drive."""
        self.stepper.set_elliptical(dirs, amps)
        self.stepper.advance_to(self.t0 + (k + cycles) * self.period)

    @classmethod
    def replayed(cls, model: Problem, period: float, rec: _Records, k: int) -> _Shadow:
        """A shadow on ``model`` (a fitted one) through the run's first ``k`` cycles."""
        shadow = cls(model, period)
        for j in range(k):
            shadow.advance(j, 1, tuple(rec.dirs[j]), tuple(rec.amps[j]))
        return shadow


def _reference_table(
    reference: Any, n_cycles: int, horizon: int
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """A fixed target (3,) or a table of ``n_cycles + 1 + horizon`` rows."""
    if callable(reference):
        rows = [np.asarray(reference(k), dtype=float) for k in range(n_cycles + 1)]
        table = np.array(rows)
        if table.shape != (n_cycles + 1, 3) or not np.all(np.isfinite(table)):
            raise ParameterError("reference: reference(k) must give three finite numbers")
    else:
        arr = np.asarray(reference, dtype=float) if not isinstance(reference, str) else None
        if arr is not None and arr.shape == (3,):
            return _pose("reference", reference), None
        if arr is None or arr.ndim != 2 or arr.shape[1] != 3 or len(arr) < n_cycles + 1:
            raise ParameterError(
                f"reference: expected a pose X Y THETA, a callable, or {n_cycles + 1} rows of "
                f"three numbers, got {reference!r:.80}"
            )
        if not np.all(np.isfinite(arr)):
            raise ParameterError("reference: must be finite")
        table = arr[: n_cycles + 1]
    pad = np.repeat(table[-1:], horizon + 1, axis=0)
    return None, np.concatenate([table, pad])


def run_closed_loop(
    plant: Problem | StageParameters,
    reference: Any,
    n_cycles: int,
    *,
    model: Problem | StageParameters | None = None,
    controller: Controller | None = None,
    sensor: PositionSensor | None = None,
    window: Window | None = None,
    frequency: float | None = None,
    max_amplitude: float | None = None,
    ellipse_ratio: float | None = None,
    hold_cycles: int | None = None,
    tracking: bool = False,
    progress: bool | None | Callable[[int, int], None] = False,
    initial_state: Any = None,
    refit: bool = True,
) -> LoopRun:
    """Run the loop for up to ``n_cycles`` drive cycles on the full model.

    Parameters
    ----------
    plant : Problem or StageParameters
        The plant (its drive is replaced by the controller's elliptical drive).
    reference : pose, callable or array
        The pose wanted ``(x [m], y [m], theta [rad])``: one pose (a move), ``reference(k)``
        for the start of cycle ``k``, or ``n_cycles + 1`` rows.
    n_cycles : int
        Most cycles to run.
    model : Problem or StageParameters, optional
        The controller's model of the plant (default: the plant itself).
    controller : Controller, optional
        Default: a :class:`~frictionstage.control.controller.PoseController` calibrated on
        ``model``.
    sensor : PositionSensor, optional
        Default: 0.1 nm and 1 nrad quantisation, no noise.
    window : Window, optional
        The target window (1 nm, 1 nm, 0.1 urad).
    frequency, max_amplitude, ellipse_ratio : float, optional
        The drive [Hz, V, -] (default: the model's elliptical drive, else its preset's).
    hold_cycles : int, optional
        End the run once the true error has stayed inside the window for this many cycles
        (a move); default: run all cycles.
    tracking : bool
        A moving reference: the controller never switches the drive off.
    progress : None, bool, str, callable or ProgressMeter
        :mod:`frictionstage.progress` in cycles: ``"bar"``, ``"log"``,
        ``report(cycles_done, n_cycles)`` after each call of the plant, ... (None: a bar
        when standard error is a terminal and the run is long).
    initial_state : array, optional
        The plant's states at the start (as :class:`~frictionstage.stepping.Stepper`
        takes them; default: at rest at the origin).
    refit : bool
        Identification inside the loop (:mod:`~frictionstage.control.loopfit`), for a
        :class:`~frictionstage.control.controller.PoseController` from rest: at a few
        cycles of the run and whenever the controller stops on a fault (a held drive moved
        the plant ten times more or less than its model predicts), the model replays the
        run's drive; where it disagrees with the sensor beyond the sensor's noise, the
        candidate parameters that explain the record are fitted, the reduced model is
        identified again, and the loop goes on with a controller on the fitted model,
        warm-started from the run so far.  The result's ``fits`` records every fit,
        ``checks`` every check, ``refit`` the last fit taken (``fitted_model``: its
        model).  Off: the model stays, and a fault switches the drive off.

    Returns
    -------
    LoopRun
        Its ``records`` on dimension ``cycle`` (row k: the start of cycle k; the last row:
        after the last cycle): true pose, measured pose, target, true error, the commanded
        directions and amplitudes per actuator, contact periods per cycle and the
        controller's phase (coarse, fine, hold).  With them the plant and the model, the
        drive, the window, the sensor, the controller and the wall time; its outcome is
        :func:`~frictionstage.control.loopsummary.loop_summary` (``hold_cycles`` or 0).
    """
    from frictionstage.stepping import Stepper

    start_wall = time.perf_counter()
    n_cycles, hold_cycles = _checked_counts(n_cycles, hold_cycles)
    sensor, window = _checked_sensor_window(sensor, window)
    plant_p, model_p, settings = loop_problems(
        plant, model, frequency=frequency, max_amplitude=max_amplitude, ellipse_ratio=ellipse_ratio
    )
    controller = _loop_controller(controller, model_p, settings, window, sensor, tracking)
    horizon = max(1, int(getattr(controller, "horizon", 2)))
    target, table = _reference_table(reference, n_cycles, horizon)
    period = settings.period
    rng = np.random.default_rng(sensor.seed)
    stepper = Stepper(plant_p, initial_state=initial_state)
    t0 = stepper.time
    n_act = plant_p.n_actuators
    rec = _Records(n_cycles + 1, n_act)
    win = window.as_array()
    pose = stepper.pose
    measured = sensor.measure(pose, rng)
    controller.reset(measured)
    report, close_bar = _progress(progress, n_cycles)
    on_fault = None
    if refit and isinstance(controller, PoseController) and initial_state is None:
        on_fault = LoopIdentifier(model_p, settings, sensor, rec)
    shadow = None
    if tracking and isinstance(controller, PoseController) and not controller.coasting:
        shadow = _Shadow(model_p, period, initial_state)
    try:
        k, pose, measured, stopped, last_dirs, controller = _loop(
            stepper, controller, sensor, rng, rec, target, table, horizon, win, n_cycles,
            hold_cycles, period, t0, pose, measured, report, on_fault, shadow,
        )  # fmt: skip
    finally:
        close_bar()
    # the last cycle's end: the pose after it (drive off in the record)
    end = None if stopped else (pose, measured, target if target is not None else table[k])
    rec.finish(k, last_dirs, end)
    run = LoopRun(
        records=_dataset(rec, k + 1, period, n_act),
        plant=plant_p,
        model=model_p,
        settings=settings,
        window=window,
        sensor=sensor,
        controller=_plain(controller.describe()),
        plant_statistics=_plain(stepper.statistics),
        step_max_m=float(getattr(getattr(controller, "model", None), "step_max", 0.0)),
        wall_time_s=time.perf_counter() - start_wall,
        checks=None if on_fault is None else tuple(_plain(on_fault.checks)),
        fits=None if on_fault is None else tuple(_plain(on_fault.fits)),
    )
    return run.with_outcome(**loop_summary(run, hold_cycles or 0))


def _plain(value: Any) -> Any:
    """``value`` with NumPy numbers as Python floats (JSON-ready)."""
    return json.loads(json.dumps(value, default=float))


def _loop_controller(
    controller: Controller | None,
    model: Problem,
    settings: LoopSettings,
    window: Window,
    sensor: PositionSensor,
    tracking: bool,
) -> Controller:
    """The run's controller: the one given (checked), else the project's calibrated on
    ``model`` (:func:`~frictionstage.control.loopsetup.make_controller`)."""
    if controller is None:
        return make_controller(model, settings, window=window, sensor=sensor, tracking=tracking)
    if not isinstance(controller, Controller):
        raise ParameterError(f"controller: expected a Controller, got {type(controller).__name__}")
    return controller


def _checked_counts(n_cycles: Any, hold_cycles: Any) -> tuple[int, int | None]:
    """The run's most cycles (1 to :data:`MAX_LOOP_CYCLES`) and the cycles a move holds in
    the window (None: run all cycles), as whole numbers."""
    n_cycles = _whole("n_cycles", n_cycles, 1)
    if n_cycles > MAX_LOOP_CYCLES:
        raise ParameterError(
            f"n_cycles: {n_cycles} cycles exceed the limit of {MAX_LOOP_CYCLES} of a closed-loop "
            "run (its per-cycle records and CSV)"
        )
    if hold_cycles is not None:
        hold_cycles = _whole("hold_cycles", hold_cycles, 0)
    return n_cycles, hold_cycles


def _progress(progress: Any, total: int):
    """A ``report(done, total)`` callable (or None) and a closer, for any ``progress=`` of
    :mod:`frictionstage.progress` (None: a bar on a terminal for runs of 20,000 cycles or
    more)."""
    import sys

    from frictionstage.progress import NoProgress, progress_meter

    auto = sys.stderr.isatty() and total >= 20_000
    meter = progress_meter(progress, total=total, unit="cycle", desc="closed loop", auto=auto)
    if type(meter) is NoProgress:
        return None, lambda: None
    return (lambda done, _total: meter.update(done)), meter.close


def _loop(stepper, controller, sensor, rng, rec, target, table, horizon, win, n_cycles,
          hold_cycles, period, t0, pose, measured, progress, on_fault=None,
          shadow=None):  # fmt: skip
    """The cycles of :func:`run_closed_loop`; returns (rows - 1, last pose, last reading,
    stopped by the hold, last directions, the controller at the end).  ``on_fault``: a
    :class:`~frictionstage.control.loopfit.LoopIdentifier` (or None), asked at the start
    of a cycle it is due and after a fault for a controller to go on with.  ``shadow``: a
    :class:`_Shadow` the controller's fine commands are refined on (tracking), or None."""
    from frictionstage.stepping import Sampler

    wx, wy, wt = (float(v) for v in win)
    chunk_poses, on_chunk = _pose_collector(stepper)
    streak = 0  # cycles the true error has stayed inside the window
    k = 0
    stopped = False
    last_dirs = rec.dirs[0] * 0.0
    while k < n_cycles:
        goal = target if target is not None else table[k]
        rec.true[k] = pose
        rec.meas[k] = measured
        rec.goal[k] = goal
        e0, e1, e2 = pose[0] - goal[0], pose[1] - goal[1], pose[2] - goal[2]
        if abs(e0) <= wx and abs(e1) <= wy and abs(e2) <= wt:
            streak += 1
        else:
            streak = 0
        if hold_cycles is not None and streak > hold_cycles:
            stopped = True
            break
        if on_fault is not None and on_fault.due(k, False):
            replacement = on_fault(controller, k)
            if replacement is not None:
                controller, shadow, horizon = _switched(
                    replacement, shadow, on_fault, period, rec, k
                )
        rows = target if target is not None else table[k : k + horizon + 1]
        cmd: Command = controller.command(k, measured, rows)
        if getattr(controller, "fault", None) is not None and on_fault is not None:
            replacement = on_fault(controller, k, True) if on_fault.due(k, True) else None
            identifier, on_fault = on_fault, None  # one answer to a fault: the drive stays off
            if replacement is not None:
                controller, shadow, horizon = _switched(
                    replacement, shadow, identifier, period, rec, k
                )
                if target is None:
                    rows = table[k : k + horizon + 1]
                cmd = controller.command(k, measured, rows)
        if shadow is not None:
            cmd = controller.refine(cmd, shadow.predictor(k))
        m = max(1, min(int(cmd.hold), n_cycles - k))
        dirs = cmd.directions_deg
        amps = cmd.amplitudes
        stepper.set_elliptical(dirs, amps)
        if shadow is not None:
            shadow.advance(k, m, dirs, amps)
        before = stepper.contact_starts
        if m == 1:
            stepper.advance_to(t0 + (k + 1) * period)
            rec.dirs[k] = dirs
            rec.amps[k] = amps
            rec.phase[k] = cmd.phase
            rec.contacts[k] = stepper.contact_starts - before
            k += 1
            pose = stepper.pose
            measured = sensor.measure(pose, rng)
        else:
            chunk_poses.clear()
            sampler = Sampler(t0 + (k + 1) * period, period, m + 1, on_chunk)
            # the stepper counts samples across calls (as simulate() relies on): a new
            # sampler starts at its own sample 0
            stepper._ws.ls_i[LI_NEXT_SAMPLE] = 0
            stepper.advance_to(t0 + (k + m) * period, sampler=sampler)
            poses = np.concatenate(chunk_poses)[:m]
            rec.held(k, m, dirs, amps, cmd.phase, stepper.contact_starts - before)
            # the poses at the starts of cycles k+1 .. k+m-1, then the last one's end
            inner = poses[: m - 1]
            if len(inner):
                goals = target if target is not None else table[k + 1 : k + m]
                inside = np.all(np.abs(inner - goals) <= win, axis=1)
                rec.true[k + 1 : k + m] = inner
                rec.meas[k + 1 : k + m] = sensor.measure_many(inner, rng)
                rec.goal[k + 1 : k + m] = goals
                if inside.all():
                    streak += len(inner)
                else:
                    streak = int(len(inner) - 1 - np.nonzero(~inside)[0][-1])
                if hold_cycles is not None and streak > hold_cycles:
                    # settled inside a held drive (rare): stop where the hold completed
                    stop_at = k + int(len(inner)) - (streak - hold_cycles - 1)
                    k = stop_at
                    pose = rec.true[k]
                    measured = rec.meas[k]
                    stopped = True
                    break
            k += m
            pose = stepper.pose
            measured = sensor.measure(pose, rng)
        last_dirs = np.asarray(dirs, dtype=float)
        if progress is not None:
            progress(k, n_cycles)
    return k, pose, measured, stopped, last_dirs, controller


def _pose_collector(stepper: Any) -> tuple[list[np.ndarray], Callable[..., None]]:
    """A list and an ``on_chunk(t, y, mode)`` for a
    :class:`~frictionstage.stepping.Sampler` that appends each chunk's poses to it."""
    chunk_poses: list[np.ndarray] = []
    pose_slice = stepper.layout.pose_slice()

    def on_chunk(t: np.ndarray, y: np.ndarray, mode: np.ndarray) -> None:
        chunk_poses.append(y[:, pose_slice])

    return chunk_poses, on_chunk


def _switched(
    controller: Controller,
    shadow: _Shadow | None,
    identifier: LoopIdentifier,
    period: float,
    rec: _Records,
    k: int,
) -> tuple[Controller, _Shadow | None, int]:
    """The controller a fit at cycle ``k`` gave, the shadow for it (:func:`_rebuilt`) and
    its horizon [cycles]."""
    shadow = _rebuilt(shadow, identifier, controller, period, rec, k)
    # a controller on a fitted model may look further ahead (one that coasts)
    return controller, shadow, max(1, int(getattr(controller, "horizon", 2)))


def _rebuilt(shadow, identifier, controller, period: float, rec: _Records, k: int):
    """The shadow after a fit taken at cycle ``k``: the fitted model through the run so far
    (none if there was none, or the new controller's model coasts)."""
    if shadow is None or getattr(controller, "coasting", True):
        return None
    return _Shadow.replayed(identifier.model, period, rec, k)


def _dataset(rec: _Records, n: int, period: float, n_act: int) -> xr.Dataset:
    err = rec.true[:n] - rec.goal[:n]
    return xr.Dataset(
        {
            "true_pose": (("cycle", "axis"), rec.true[:n]),
            "measured_pose": (("cycle", "axis"), rec.meas[:n]),
            "target_pose": (("cycle", "axis"), rec.goal[:n]),
            "error": (("cycle", "axis"), err, {"long_name": "true pose minus target"}),
            "directions_deg": (("cycle", "actuator"), rec.dirs[:n], {"units": "deg"}),
            "amplitude_V": (("cycle", "actuator"), rec.amps[:n], {"units": "V"}),
            "contact_periods": (("cycle", "actuator"), rec.contacts[:n]),
            "phase": (
                "cycle",
                rec.phase[:n],
                {"flag_values": [0, 1, 2], "flag_meanings": " ".join(PHASES)},
            ),
        },
        coords={
            "cycle": np.arange(n),
            "time": ("cycle", np.arange(n) * period, {"units": "s"}),
            "axis": ["x", "y", "theta"],
            "axis_units": ("axis", ["m", "m", "rad"]),
            "actuator": np.arange(1, n_act + 1),
        },
    )
