"""Closed-loop positioning on the full hybrid plant (the full model with contact events).

The loop runs once per drive cycle: a position sensor samples the *true* pose, the
controller turns the readings into one (direction, amplitude) per actuator for the next
cycle, and the plant (a :class:`~frictionstage.stepping.Stepper` on the plant's problem)
advances over that cycle.  The controller sees only the sensor.

Plant and controller are kept apart: the plant is one :class:`~frictionstage.problem.Problem`,
the controller's model another (by default the same), and the controller is calibrated on
its own model only (:func:`frictionstage.control.reduced.identify`).  So a plant whose
friction law, parameters or kinematics differ from what the controller believes is one
argument away: ``move(plant, to, model=model)``.

The controller is :class:`~frictionstage.control.controller.PoseController` (see its module
for the method).  While it saturates the drive (the coarse phase) it may hold one drive for
many cycles; the loop then advances the plant in one call and takes the pose at every cycle
boundary from the integrator's dense output, so the records stay per cycle while the
per-cycle Python work vanishes.  Every record is kept in preallocated arrays and turned
into one :class:`xarray.Dataset` at the end.

When a held drive shows that the model does not describe the plant at all (the controller's
fault: ten times more or less motion than predicted, a plant on far lighter bearings, say),
the loop fits the model's damping to that held drive (:func:`refit_damping`), re-identifies
the reduced model and goes on with a controller warm-started from the run so far
(``refit=False``: the drive stays off instead).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import xarray as xr

from frictionstage.control.controller import PHASES, Command, Controller, PoseController
from frictionstage.control.reduced import ReducedModel, identify
from frictionstage.drive import STEERABLE, EllipticalDrive
from frictionstage.engine.integrate import LI_NEXT_SAMPLE
from frictionstage.params import PRESET_DRIVES, ParameterError, StageParameters, check_number
from frictionstage.problem import Problem

__all__ = [
    "PositionSensor",
    "Window",
    "LoopSettings",
    "run_closed_loop",
    "move",
    "track_circle",
    "loop_summary",
    "drive_limit",
    "default_max_cycles",
    "expected_seconds",
    "make_controller",
    "refit_damping",
    "loop_problems",
    "MAX_LOOP_CYCLES",
    "ANNOUNCE_SECONDS",
    "TRACK_MAX_ERROR",
    "TRACK_MAX_ANGLE_ERROR",
]

#: Longest closed-loop run [cycles]: its per-cycle records take about 150 bytes per cycle
#: (0.75 GB here) and a CSV row each.
MAX_LOOP_CYCLES = 5_000_000
#: Default acceptance of a tracking run: peak x-y error [m] and theta error [rad].
TRACK_MAX_ERROR = 1e-7
TRACK_MAX_ANGLE_ERROR = 1e-6


# ---------------------------------------------------------------------- checked arguments
def _whole(name: str, value: Any, least: int = 0) -> int:
    """A whole number (Python or NumPy integer; a float only if whole), at least ``least``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float, np.floating)):
        raise ParameterError(f"{name}: must be a whole number, got {value!r}")
    if isinstance(value, (float, np.floating)):
        if not (math.isfinite(value) and float(value).is_integer()):
            raise ParameterError(f"{name}: must be a whole number, got {value!r}")
    v = int(value)
    if v < least:
        raise ParameterError(f"{name}: must be at least {least}, got {v}")
    return v


def _pose(name: str, value: Any) -> np.ndarray:
    """Three finite numbers ``(x [m], y [m], theta [rad])``."""
    if isinstance(value, (str, bytes)) or value is None:
        raise ParameterError(f"{name}: expected three numbers X Y THETA, got {value!r}")
    try:
        items = list(value)
    except TypeError:
        raise ParameterError(f"{name}: expected three numbers X Y THETA, got {value!r}") from None
    if len(items) != 3:
        raise ParameterError(f"{name}: expected three numbers X Y THETA, got {len(items)} values")
    return np.array([check_number(name, v, "finite") for v in items])


@dataclass(frozen=True)
class Window:
    """Target window on the true pose: |error| within these bounds [m, m, rad]."""

    x: float = 1e-9
    y: float = 1e-9
    theta: float = 1e-7

    def __post_init__(self) -> None:
        for name in ("x", "y", "theta"):
            object.__setattr__(
                self, name, check_number(f"window.{name}", getattr(self, name), "positive")
            )

    def contains(self, error: np.ndarray) -> bool:
        return bool(
            abs(error[0]) <= self.x and abs(error[1]) <= self.y and abs(error[2]) <= self.theta
        )

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta])


@dataclass(frozen=True)
class PositionSensor:
    """A pose sensor sampled once per drive cycle.

    Parameters
    ----------
    resolution : float
        Quantisation step of x and y [m] (0.1 nm by default).
    angle_resolution : float
        Quantisation step of theta [rad].
    noise_rms : float
        RMS of white noise added to x and y before quantisation [m].
    angle_noise_rms : float
        RMS of white noise added to theta [rad].
    seed : int
        Seed of the noise generator.
    """

    resolution: float = 1e-10
    angle_resolution: float = 1e-9
    noise_rms: float = 0.0
    angle_noise_rms: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("resolution", "angle_resolution"):
            object.__setattr__(self, name, check_number(name, getattr(self, name), "positive"))
        for name in ("noise_rms", "angle_noise_rms"):
            object.__setattr__(self, name, check_number(name, getattr(self, name), "nonnegative"))
        object.__setattr__(self, "seed", _whole("seed", self.seed))

    @property
    def rms_error(self) -> tuple[float, float, float]:
        """RMS error per axis, noise and quantisation together [m, m, rad]."""
        q = self.resolution / math.sqrt(12.0)
        qa = self.angle_resolution / math.sqrt(12.0)
        xy = math.hypot(self.noise_rms, q)
        return (xy, xy, math.hypot(self.angle_noise_rms, qa))

    def measure(self, pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The sensor reading of the true pose ``(x, y, theta)``."""
        return self.measure_many(np.asarray(pose, dtype=float)[None, :], rng)[0]

    def measure_many(self, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Readings of consecutive poses (rows), drawing the noise in the same order as
        that many calls of :meth:`measure`."""
        noisy = np.array(poses, dtype=float)
        if self.noise_rms > 0 or self.angle_noise_rms > 0:
            z = rng.standard_normal((len(noisy), 3))
            noisy[:, 0:2] += self.noise_rms * z[:, 0:2]
            noisy[:, 2] += self.angle_noise_rms * z[:, 2]
        steps = np.array([self.resolution, self.resolution, self.angle_resolution])
        return np.round(noisy / steps) * steps


def _checked_sensor_window(
    sensor: PositionSensor | None, window: Window | None
) -> tuple[PositionSensor, Window]:
    """The sensor and the window, defaulted and type-checked (one-line errors)."""
    sensor = sensor if sensor is not None else PositionSensor()
    if not isinstance(sensor, PositionSensor):
        raise ParameterError(f"sensor: expected a PositionSensor, got {type(sensor).__name__}")
    window = window if window is not None else Window()
    if not isinstance(window, Window):
        raise ParameterError(f"window: expected a Window, got {type(window).__name__}")
    return sensor, window


@dataclass(frozen=True)
class LoopSettings:
    """The drive the controller uses: frequency [Hz], largest amplitude [V], ellipse ratio."""

    frequency: float
    max_amplitude: float
    ellipse_ratio: float

    @property
    def period(self) -> float:
        return 1.0 / self.frequency


def _as_problem(name: str, value: Any) -> Problem:
    if isinstance(value, StageParameters):
        return Problem(parameters=value)
    if not isinstance(value, Problem):
        raise ParameterError(
            f"{name}: expected a Problem or StageParameters, got {type(value).__name__}"
        )
    return value


def loop_problems(
    plant: Problem | StageParameters,
    model: Problem | StageParameters | None = None,
    *,
    frequency: float | None = None,
    max_amplitude: float | None = None,
    ellipse_ratio: float | None = None,
) -> tuple[Problem, Problem, LoopSettings]:
    """The plant's and the model's problems with the loop's elliptical drive (at its full
    amplitude), and the drive settings (defaults: the model's elliptical drive, else its
    preset's)."""
    plant_p = _as_problem("plant", plant)
    model_p = plant_p if model is None else _as_problem("model", model)
    if model_p.n_actuators != plant_p.n_actuators:
        raise ParameterError(
            f"model: has {model_p.n_actuators} actuators, the plant {plant_p.n_actuators}"
        )
    base = PRESET_DRIVES.get(model_p.preset or "thesis", PRESET_DRIVES["thesis"])
    drive = model_p.drive
    ell = drive if drive.supports(STEERABLE) else None
    if frequency is None:
        frequency = min(ell.frequencies) if ell else base["frequency"]
    if max_amplitude is None:
        max_amplitude = (
            max(ell.amplitudes) if ell and max(ell.amplitudes) > 0 else base["amplitude"]
        )
    if ellipse_ratio is None:
        ellipse_ratio = ell.ellipse_ratios[0] if ell else base["ellipse_ratio"]
    settings = LoopSettings(
        check_number("frequency", frequency, "positive"),
        check_number("max_amplitude", max_amplitude, "positive"),
        check_number("ellipse_ratio", ellipse_ratio, "positive"),
    )
    n = plant_p.n_actuators

    def with_drive(p: Problem) -> Problem:
        # at the amplitude the loop runs at: a stepper scales its absolute tolerances by
        # the drive it is built with (the elongation it makes)
        d = EllipticalDrive(
            (0.0,) * n,
            amplitude=settings.max_amplitude,
            ellipse_ratio=settings.ellipse_ratio,
            frequency=settings.frequency,
        )
        return p.replace(drive=d)

    return with_drive(plant_p), with_drive(model_p), settings


def make_controller(
    model: Problem,
    settings: LoopSettings,
    *,
    window: Window | None = None,
    sensor: PositionSensor | None = None,
    tracking: bool = False,
) -> PoseController:
    """The project's controller, calibrated on ``model`` (its own reduced model)."""
    window = window or Window()
    sensor = sensor or PositionSensor()
    reduced = identify(
        model,
        amplitude=settings.max_amplitude,
        frequency=settings.frequency,
        ellipse_ratio=settings.ellipse_ratio,
    )
    return PoseController(
        reduced,
        window=(window.x, window.y, window.theta),
        noise=sensor.rms_error,
        deadband=0.0 if tracking else 0.3,
        tracking=tracking,
    )


def drive_limit(reduced: ReducedModel, start: np.ndarray, goal: np.ndarray) -> float:
    """Fewest cycles of full drive from ``start`` to ``goal`` on a straight line [cycles].

    For a stage that stops within the cycle: the wrench a cycle can give along the line's
    direction is the boundary of the reachable set about the centre of the stage there
    (:meth:`DirectionAllocator.capacity`), summed over 16 pieces of the path, with the
    model's steady full-drive translation and rotation per tip impulse: the drive's own
    limit.  For a stage that coasts: the rest-to-rest trapezoid with the reduced model's
    acceleration and steady speed at full drive along the line (a lower bound).
    """
    alloc = reduced.allocator()
    delta = np.asarray(goal, dtype=float) - np.asarray(start, dtype=float)
    if not np.any(delta):
        return 0.0
    if reduced.coasts():
        centre = (float(start[0]), float(start[1]))
        per_a = [delta[i] / reduced.acceleration(i) for i in range(3)]
        per_v = [delta[i] / reduced.axis(i).eventual for i in range(3)]
        cap_a, _ = alloc.capacity(per_a, centre)
        cap_v, _ = alloc.capacity(per_v, centre)
        accel = cap_a / float(np.linalg.norm(per_a))  # progress per cycle^2
        speed = cap_v / float(np.linalg.norm(per_v))  # progress per cycle
        if speed * speed / accel < 1.0:
            return 1.0 / speed + speed / accel
        return 2.0 / math.sqrt(accel)
    n = reduced.n_actuators
    per_t = reduced.step_max / n if reduced.step_max > 0 else reduced.translation.eventual
    per_r = reduced.rotation.eventual * (per_t / reduced.translation.eventual)
    w = np.array([delta[0] / per_t, delta[1] / per_t, delta[2] / per_r])
    total = float(np.linalg.norm(w))
    pieces = 16
    cycles = 0.0
    for i in range(pieces):
        at = np.asarray(start, dtype=float) + (i + 0.5) / pieces * delta
        cap, _ = alloc.capacity(w, (float(at[0]), float(at[1])))
        cycles += total / pieces / cap
    return cycles


# ---------------------------------------------------------------------- model re-fit
#: The damping a re-fit of the controller's model may change, per group of axes: the field
#: and the axes whose held-drive motion it is fitted to.
REFIT_FIELDS = (
    ("translation", "parameters.bearing_damping", slice(0, 2)),
    ("rotation", "parameters.rotational_damping", slice(2, 3)),
)
#: Most cycles a re-fit replays on the model (a fault later in a run is not re-fitted): as
#: far as the controller keeps its history.
REFIT_MAX_CYCLES = PoseController.HISTORY_CYCLES
#: A group is re-fitted when its held-drive motion is off the model's by more than this
#: factor (within it, the controller's gain estimate takes it up).
REFIT_RATIO = 2.0


def _replay(model: Problem, dirs: np.ndarray, amps: np.ndarray, period: float, start: int):
    """The model's pose at the start of cycle ``start`` and after the last of the recorded
    commands (one row per cycle), from rest at the origin."""
    from frictionstage.stepping import Stepper

    st = Stepper(model)
    t0 = st.time
    at_start = st.pose
    for j in range(len(dirs)):
        if j == start:
            at_start = st.pose
        st.set_elliptical(tuple(dirs[j]), tuple(amps[j]))
        st.advance_to(t0 + (j + 1) * period)
    return at_start, st.pose


def refit_damping(
    model: Problem, hold: dict, dirs: np.ndarray, amps: np.ndarray, period: float
) -> tuple[Problem, dict] | None:
    """The controller's model with its bearing and rotational damping fitted to a held drive
    that tripped the controller's fault.

    The model's lightest assumption about a stage is how it stops: a model with heavy
    bearings stops within the cycle, a plant on light bearings coasts for tens of cycles and
    moves tens of times farther under a held drive.  Each group of axes (translation,
    rotation) whose motion is off by more than :data:`REFIT_RATIO` gets the damping (on a log
    scale, within four decades of the model's) with which the model, replaying the same
    commands from rest, moves as far over the hold as the plant's readings did.

    Parameters
    ----------
    model : Problem
        The controller's model (with the loop's drive).
    hold : dict
        :attr:`~frictionstage.control.controller.PoseController.fault_hold`.
    dirs, amps : array (k, n_actuators)
        The commands of cycles ``0 .. k - 1`` [deg, V]; the hold ends at cycle ``k``.
    period : float
        The drive period [s].

    Returns
    -------
    (Problem, dict) or None
        The fitted model and what changed (field: ``{"from", "to", "ratio_before",
        "ratio_after"}``), or None when no damping in range explains the motion.
    """
    from scipy.optimize import brentq

    k = len(dirs)
    k0 = int(hold["start_cycle"])
    if k > REFIT_MAX_CYCLES or hold["start_cycle"] + hold["cycles"] != k:
        return None
    moved = np.asarray(hold["end_reading"]) - np.asarray(hold["start_reading"])

    def ratio(problem: Problem, axes: slice) -> float:
        a, b = _replay(problem, dirs, amps, period, k0)
        d = moved[axes]
        return float(np.dot((b - a)[axes], d) / np.dot(d, d))

    fitted = model
    changes: dict[str, dict] = {}
    for name, field, axes in REFIT_FIELDS:
        raw = hold["ratios"].get(name)
        if raw is None or 1.0 / REFIT_RATIO < raw < REFIT_RATIO:
            continue
        if float(np.dot(moved[axes], moved[axes])) == 0.0:
            return None
        b0 = float(fitted.get(field))
        if b0 <= 0.0:
            return None
        base = fitted

        def gap(log_b: float, base: Problem = base, field: str = field, axes=axes) -> float:
            r = ratio(base.with_values({field: math.exp(log_b)}), axes)
            return math.log(r) if r > 0 else -50.0

        lo, hi = math.log(b0) - 4 * math.log(10.0), math.log(b0) + 4 * math.log(10.0)
        before = gap(math.log(b0))
        g_lo, g_hi = gap(lo), gap(hi)
        if not (g_lo > 0.0 > g_hi):
            return None
        log_b = brentq(gap, lo, hi, xtol=1e-4, rtol=1e-6, maxiter=60)
        value = float(f"{math.exp(log_b):.4g}")
        fitted = base.with_values({field: value})
        changes[field] = {"from": b0, "to": value, "ratio_before": math.exp(before)}
    if not changes:
        return None
    for _name, field, axes in REFIT_FIELDS:
        if field in changes:
            after = ratio(fitted, axes)
            changes[field]["ratio_after"] = after
            if not 0.8 < after < 1.25:
                return None
    return fitted, changes


# ---------------------------------------------------------------------- the loop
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
) -> xr.Dataset:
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
    progress : bool, None or callable
        Show a progress bar (None: when standard error is a terminal and the run is long),
        or call ``progress(cycles_done, n_cycles)`` after each call of the plant.
    initial_state : array, optional
        The plant's states at the start (as :class:`~frictionstage.stepping.Stepper`
        takes them; default: at rest at the origin).
    refit : bool
        When a :class:`~frictionstage.control.controller.PoseController` stops on a fault
        (a held drive moved the plant ten times more or less than its model predicts), fit
        the model's damping to that held drive (:func:`refit_damping`), re-identify, and go
        on with a controller on the fitted model, warm-started from the run so far.  The
        summary records it (``attrs["model_refit"]``).  Off: the drive stays off.

    Returns
    -------
    xarray.Dataset
        On dimension ``cycle`` (row k: the start of cycle k; the last row: after the last
        cycle): true pose, measured pose, target, true error, the commanded directions and
        amplitudes per actuator, contact periods per cycle and the controller's phase
        (coarse, fine, hold).  ``attrs`` hold the plant, the model, the sensor, the window,
        the controller and the wall time.
    """
    from frictionstage.stepping import Stepper

    start_wall = time.perf_counter()
    n_cycles = _whole("n_cycles", n_cycles, 1)
    if n_cycles > MAX_LOOP_CYCLES:
        raise ParameterError(
            f"n_cycles: {n_cycles} cycles exceed the limit of {MAX_LOOP_CYCLES} of a closed-loop "
            "run (its per-cycle records and CSV)"
        )
    if hold_cycles is not None:
        hold_cycles = _whole("hold_cycles", hold_cycles, 0)
    sensor, window = _checked_sensor_window(sensor, window)
    plant_p, model_p, settings = loop_problems(
        plant, model, frequency=frequency, max_amplitude=max_amplitude, ellipse_ratio=ellipse_ratio
    )
    if controller is None:
        controller = make_controller(
            model_p, settings, window=window, sensor=sensor, tracking=tracking
        )
    elif not isinstance(controller, Controller):
        raise ParameterError(f"controller: expected a Controller, got {type(controller).__name__}")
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
    last_dirs = np.zeros(n_act)
    report, close_bar = _progress(progress, n_cycles)
    refits: list[dict] = []
    on_fault = None
    if refit and isinstance(controller, PoseController) and initial_state is None:

        def on_fault(ctrl: PoseController, k: int) -> PoseController | None:
            hold = ctrl.fault_hold
            history = ctrl.history
            covered = sum(min(n, k - k0) for k0, n, _ in history if k0 < k)
            if refits or hold is None or covered != k:
                return None  # a fault past the controller's history is not re-fitted
            t_fit = time.perf_counter()
            fit = refit_damping(model_p, hold, rec.dirs[:k], rec.amps[:k], period)
            if fit is None:
                return None
            fitted, changes = fit
            reduced = identify(
                fitted,
                amplitude=settings.max_amplitude,
                frequency=settings.frequency,
                ellipse_ratio=settings.ellipse_ratio,
            )
            new = ctrl.with_model(reduced)
            new.warm_start(rec.meas[: k + 1], history)
            refits.append(
                {
                    "cycle": k,
                    "fault": ctrl.fault,
                    "changed": changes,
                    "model": fitted.to_toml_string(),
                    "seconds": time.perf_counter() - t_fit,
                }
            )
            return new

    try:
        k, pose, measured, stopped, last_dirs, controller = _loop(
            stepper, controller, sensor, rng, rec, target, table, horizon, win, n_cycles,
            hold_cycles, period, t0, pose, measured, report, on_fault,
        )  # fmt: skip
    finally:
        close_bar()
    n_rows = k + 1
    if not stopped:
        # the last cycle's end: the pose after it (drive off in the record)
        goal = target if target is not None else table[k]
        rec.true[k] = pose
        rec.meas[k] = measured
        rec.goal[k] = goal
    rec.dirs[k] = last_dirs
    rec.amps[k] = 0.0
    rec.phase[k] = 2
    ds = _dataset(rec, n_rows, period, n_act)
    ds.attrs.update(
        {
            "drive_period_s": period,
            "drive_frequency_Hz": settings.frequency,
            "max_amplitude_V": settings.max_amplitude,
            "window": json.dumps({"x": window.x, "y": window.y, "theta": window.theta}),
            "sensor": json.dumps(asdict(sensor)),
            "controller": json.dumps(controller.describe(), default=float),
            "plant": plant_p.to_toml_string(),
            "model": model_p.to_toml_string(),
            "plant_statistics": json.dumps(stepper.statistics),
            "step_max_m": float(getattr(getattr(controller, "model", None), "step_max", 0.0)),
            "wall_time_s": time.perf_counter() - start_wall,
        }
    )
    if refits:
        ds.attrs["model_refit"] = json.dumps(refits[0], default=float)
    return ds


def _progress(progress: Any, total: int):
    """A ``report(done, total)`` callable and a closer, for a bar, a callable or nothing."""
    if callable(progress):
        return progress, lambda: None
    if progress is None:
        import sys

        progress = sys.stderr.isatty() and total >= 20_000
    if not progress:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="cycle", unit_scale=True, desc="closed loop", leave=False)

    def report(done: int, _total: int) -> None:
        bar.update(done - bar.n)

    return report, bar.close


def _loop(stepper, controller, sensor, rng, rec, target, table, horizon, win, n_cycles,
          hold_cycles, period, t0, pose, measured, progress, on_fault=None):  # fmt: skip
    """The cycles of :func:`run_closed_loop`; returns (rows - 1, last pose, last reading,
    stopped by the hold, last directions, the controller at the end).  ``on_fault(ctrl,
    k)``: a controller to go on with after a fault, or None."""
    from frictionstage.stepping import Sampler

    wx, wy, wt = (float(v) for v in win)
    chunk_poses: list[np.ndarray] = []
    pose_slice = stepper.layout.pose_slice()

    def on_chunk(t: np.ndarray, y: np.ndarray, mode: np.ndarray) -> None:
        chunk_poses.append(y[:, pose_slice])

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
        rows = target if target is not None else table[k : k + horizon + 1]
        cmd: Command = controller.command(k, measured, rows)
        if on_fault is not None and getattr(controller, "fault", None) is not None:
            replacement = on_fault(controller, k)
            on_fault = None
            if replacement is not None:
                controller = replacement
                cmd = controller.command(k, measured, rows)
        m = max(1, min(int(cmd.hold), n_cycles - k))
        dirs = cmd.directions_deg
        amps = cmd.amplitudes
        stepper.set_elliptical(dirs, amps)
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
            rec.dirs[k : k + m] = dirs
            rec.amps[k : k + m] = amps
            rec.phase[k : k + m] = cmd.phase
            total = stepper.contact_starts - before
            per = total // m
            rec.contacts[k : k + m] = per
            rec.contacts[k] += total - per * m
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


def _dataset(rec: _Records, n: int, period: float, n_act: int) -> xr.Dataset:
    err = rec.true[:n] - rec.goal[:n]
    return xr.Dataset(
        {
            "true_pose": (("cycle", "axis"), rec.true[:n]),
            "measured_pose": (("cycle", "axis"), rec.meas[:n]),
            "target_pose": (("cycle", "axis"), rec.goal[:n]),
            "error": (("cycle", "axis"), err, {"long_name": "true pose minus target"}),
            "direction_deg": (("cycle", "actuator"), rec.dirs[:n], {"units": "deg"}),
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


def expected_seconds(
    plant: Problem, settings: LoopSettings, cycles: float, *, held: bool = True
) -> float:
    """Expected wall time of ``cycles`` closed-loop cycles on ``plant`` [s].

    For a long run, ten cycles of the plant at full drive are timed on a throwaway stepper
    (a few milliseconds): in one call for a drive held over many cycles (a move's coarse
    phase), one call a cycle with the directions changed each time otherwise (tracking),
    where the controller's own work is counted as half as much again; a short run takes the
    integrator's own estimate (:func:`frictionstage.stepping.estimate_cost`).
    """
    from frictionstage.stepping import Stepper, estimate_cost

    n = plant.n_actuators
    full = plant.replace(
        drive=EllipticalDrive(
            (45.0,) * n,
            amplitude=settings.max_amplitude,
            ellipse_ratio=settings.ellipse_ratio,
            frequency=settings.frequency,
        )
    )
    if cycles < 2_000:
        return estimate_cost(full, max(cycles, 1.0) * settings.period).seconds
    probe = Stepper(full)
    probe.advance_cycles(2)
    t = time.perf_counter()
    if held:
        probe.advance_cycles(10)
        return (time.perf_counter() - t) / 10 * cycles
    for k in range(10):
        probe.set_elliptical([45.0 + (k % 2)] * n, settings.max_amplitude)
        probe.advance_cycles(1)
    return 1.5 * (time.perf_counter() - t) / 10 * cycles


#: A run expected to take longer than this [s] is announced before it starts.
ANNOUNCE_SECONDS = 10.0


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 7200:
        return f"{seconds / 60:.2g} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.2g} h"
    return f"{seconds / 86400:.2g} days"


# ---------------------------------------------------------------------- move
def _settled_from(errors: np.ndarray, window: Window) -> int | None:
    inside = np.all(np.abs(errors) <= window.as_array()[None, :], axis=1)
    if not inside[-1]:
        return None
    outside = np.nonzero(~inside)[0]
    return int(outside[-1] + 1) if len(outside) else 0


def default_max_cycles(reduced: ReducedModel, start: np.ndarray, goal: np.ndarray) -> int:
    """Cycles a move may take by default: 1.25 times the drive's limit plus the fine
    approach (400 cycles, or three settling times of a coasting stage)."""
    limit = drive_limit(reduced, start, goal)
    settle = max(reduced.translation.cycles(1e-2), reduced.rotation.cycles(1e-2))
    return int(math.ceil(1.25 * limit) + max(400, 3 * settle))


def move(
    plant: Problem | StageParameters,
    to: Any,
    *,
    model: Problem | StageParameters | None = None,
    hold_cycles: int = 20,
    max_cycles: int | None = None,
    window: Window | None = None,
    sensor: PositionSensor | None = None,
    frequency: float | None = None,
    max_amplitude: float | None = None,
    ellipse_ratio: float | None = None,
    progress: bool | None | Callable[[int, int], None] = False,
    announce: Callable[[str], None] | None = None,
    refit: bool = True,
) -> xr.Dataset:
    """Move the stage to the pose ``to`` and hold it there for ``hold_cycles`` cycles.

    Parameters
    ----------
    plant : Problem or StageParameters
        The plant.
    to : three numbers
        Target pose ``(x [m], y [m], theta [rad])``; the stage starts at rest at the origin.
    model : Problem or StageParameters, optional
        The controller's model (default: the plant).
    hold_cycles : int
        Cycles the true error must stay inside the window.
    max_cycles : int, optional
        Give up after this many cycles (default: :func:`default_max_cycles`).
    window, sensor, frequency, max_amplitude, ellipse_ratio, progress, refit
        As :func:`run_closed_loop`.
    announce : callable, optional
        ``announce(text)`` is called before a run expected to last more than
        :data:`ANNOUNCE_SECONDS`, with its expected cycles and wall time.

    Returns
    -------
    xarray.Dataset
        The result of :func:`run_closed_loop`, with :func:`loop_summary` (and the drive's
        limit) in ``attrs["summary"]``.

    Raises
    ------
    ParameterError
        One line naming the argument: a target that is not three finite numbers, a count
        that is not a whole number, or a travel beyond :data:`MAX_LOOP_CYCLES`.
    """
    goal = _pose("to", to)
    hold_cycles = _whole("hold_cycles", hold_cycles, 0)
    if max_cycles is not None:
        max_cycles = _whole("max_cycles", max_cycles, 1)
    sensor, window = _checked_sensor_window(sensor, window)
    plant_p, model_p, settings = loop_problems(
        plant, model, frequency=frequency, max_amplitude=max_amplitude, ellipse_ratio=ellipse_ratio
    )
    controller = make_controller(model_p, settings, window=window, sensor=sensor)
    start = np.zeros(3)
    limit = drive_limit(controller.model, start, goal)
    if max_cycles is None:
        max_cycles = default_max_cycles(controller.model, start, goal)
        if max_cycles > MAX_LOOP_CYCLES:
            seconds = expected_seconds(plant_p, settings, limit)
            raise ParameterError(
                f"to: a move of {np.linalg.norm(goal[:2]):.3g} m needs about {limit:.3g} cycles "
                f"at full drive (~{_duration(seconds)}), beyond the limit of {MAX_LOOP_CYCLES} "
                "cycles of a closed-loop run"
            )
    if announce is not None:
        if limit > max_cycles:
            announce(
                f"the travel needs about {limit:.3g} cycles at full drive, more than the "
                f"{max_cycles} allowed (max_cycles): the move cannot settle"
            )
        seconds = expected_seconds(plant_p, settings, min(limit, max_cycles))
        if seconds > ANNOUNCE_SECONDS:
            announce(
                f"about {limit:.3g} cycles at full drive for this travel, ~{_duration(seconds)}"
            )
    ds = run_closed_loop(
        plant_p,
        goal,
        max_cycles,
        model=model_p,
        controller=controller,
        sensor=sensor,
        window=window,
        hold_cycles=hold_cycles,
        progress=progress,
        refit=refit,
    )
    summary = loop_summary(ds, window, hold_cycles)
    summary["target"] = {"x_m": goal[0], "y_m": goal[1], "theta_rad": goal[2]}
    summary["drive_limit_cycles"] = limit
    summary["max_cycles"] = max_cycles
    if summary["settle_cycles"] is not None and limit > 0:
        summary["settle_over_drive_limit"] = summary["settle_cycles"] / limit
    ds.attrs["summary"] = json.dumps(summary)
    return ds


def loop_summary(ds: xr.Dataset, window: Window, hold_cycles: int) -> dict:
    """Final true error, whether and when it settled, the phases, and the worst error while
    holding; the plant, the model, the sensor and the controller."""
    errors = ds.error.values
    start = _settled_from(errors, window)
    settled = start is not None and len(errors) - 1 - start >= hold_cycles
    hold = errors[start:] if start is not None else errors[-1:]
    final = errors[-1]
    phase = ds.phase.values[:-1]
    out = {
        "settled": bool(settled),
        "settle_cycles": int(start) if start is not None else None,
        "hold_cycles": int(len(errors) - 1 - start) if start is not None else 0,
        "cycles_run": int(len(errors) - 1),  # rows: the poses before each cycle and after the last
        "final_error": {
            "x_m": float(final[0]),
            "y_m": float(final[1]),
            "theta_rad": float(final[2]),
        },
        "max_error_while_holding": {
            "x_m": float(np.abs(hold[:, 0]).max()),
            "y_m": float(np.abs(hold[:, 1]).max()),
            "theta_rad": float(np.abs(hold[:, 2]).max()),
        },
        "window": {"x_m": window.x, "y_m": window.y, "theta_rad": window.theta},
        "phases": {name: int(np.count_nonzero(phase == i)) for i, name in enumerate(PHASES)},
        "fault": json.loads(ds.attrs["controller"]).get("fault"),
        "model_refit": _refit_summary(ds),
        "wall_time_s": float(ds.attrs.get("wall_time_s", float("nan"))),
    }
    out.update(_provenance(ds))
    return out


def _refit_summary(ds: xr.Dataset) -> dict | None:
    """The re-fit of the controller's model during the run, if any (without its TOML)."""
    if "model_refit" not in ds.attrs:
        return None
    info = json.loads(ds.attrs["model_refit"])
    info.pop("model", None)
    return info


def _provenance(ds: xr.Dataset) -> dict:
    """The plant, the model, the sensor and the controller, from the run's attributes."""
    plant = Problem.from_toml_string(ds.attrs["plant"])
    model = Problem.from_toml_string(ds.attrs["model"])
    plant_d = plant.to_dict()
    model_d = model.to_dict()
    differ = {
        f"{sec}.{k}": {"plant": plant_d[sec][k], "model": model_d[sec].get(k)}
        for sec in ("parameters", "model")
        for k in plant_d[sec]
        if plant_d[sec][k] != model_d[sec].get(k)
    }
    return {
        "plant": {"parameters": plant_d["parameters"], "model": plant_d["model"]},
        "model": {"parameters": model_d["parameters"], "model": model_d["model"]},
        "plant_differs_from_model": differ,
        "sensor": json.loads(ds.attrs["sensor"]),
        "controller": json.loads(ds.attrs["controller"]),
        "drive": {
            "frequency_Hz": ds.attrs["drive_frequency_Hz"],
            "max_amplitude_V": ds.attrs["max_amplitude_V"],
        },
    }


# ---------------------------------------------------------------------- tracking
def track_circle(
    plant: Problem | StageParameters,
    radius: float,
    period: float,
    *,
    n_periods: float = 1.0,
    model: Problem | StageParameters | None = None,
    sensor: PositionSensor | None = None,
    frequency: float | None = None,
    max_amplitude: float | None = None,
    ellipse_ratio: float | None = None,
    max_error: float = TRACK_MAX_ERROR,
    max_angle_error: float = TRACK_MAX_ANGLE_ERROR,
    progress: bool | None | Callable[[int, int], None] = False,
    announce: Callable[[str], None] | None = None,
    refit: bool = True,
) -> xr.Dataset:
    """Track a circle of ``radius`` [m] traversed in ``period`` [s], starting at the origin.

    The reference is ``x = R (1 - cos(2 pi t / P))``, ``y = R sin(2 pi t / P)``,
    ``theta = 0``; the controller sees it ahead over its horizon.

    Parameters
    ----------
    plant : Problem or StageParameters
        The plant.
    radius : float
        Circle radius [m].
    period : float
        Time for one turn [s] (at least one drive cycle in all).
    n_periods : float
        Turns to track.
    model : Problem or StageParameters, optional
        The controller's model (default: the plant).
    sensor, frequency, max_amplitude, ellipse_ratio, progress
        As :func:`run_closed_loop`.
    max_error : float
        Largest acceptable x-y tracking error [m] (:data:`TRACK_MAX_ERROR`).
    max_angle_error : float
        Largest acceptable theta tracking error [rad] (:data:`TRACK_MAX_ANGLE_ERROR`).
    announce : callable, optional
        As for :func:`move`.
    refit : bool
        As for :func:`run_closed_loop`.

    Returns
    -------
    xarray.Dataset
        The result of :func:`run_closed_loop` (``error`` against the reference, also as
        ``tracking_error``), with ``attrs["summary"]``: the RMS and peak errors, whether the
        peaks stayed within the limits (``"within_max_error"``) and, in words, why
        (``"verdict"``), the plant, the model and the sensor.

    Raises
    ------
    ParameterError
        One line naming the argument: a radius, period or count that is not a positive
        finite number, a run shorter than one drive cycle or longer than
        :data:`MAX_LOOP_CYCLES`.
    """
    radius = check_number("radius", radius, "positive")
    period = check_number("period", period, "positive")
    n_periods = check_number("n_periods", n_periods, "positive")
    max_error = check_number("max_error", max_error, "positive")
    max_angle_error = check_number("max_angle_error", max_angle_error, "positive")
    sensor, _ = _checked_sensor_window(sensor, None)
    plant_p, model_p, settings = loop_problems(
        plant, model, frequency=frequency, max_amplitude=max_amplitude, ellipse_ratio=ellipse_ratio
    )
    T = settings.period
    cycles = n_periods * period / T
    if cycles > MAX_LOOP_CYCLES:
        seconds = expected_seconds(plant_p, settings, cycles, held=False)
        raise ParameterError(
            f"n_periods: {n_periods:g} periods of {period:g} s are {cycles:.3g} drive cycles "
            f"(~{_duration(seconds)} of computing), beyond the limit of {MAX_LOOP_CYCLES} "
            "cycles of a closed-loop run"
        )
    n_cycles = int(round(cycles))
    if n_cycles < 1:
        raise ParameterError(
            f"period: {n_periods:g} period(s) of {period:g} s last {cycles:.3g} drive cycles at "
            f"{settings.frequency:g} Hz; tracking needs at least one cycle"
        )
    if announce is not None:
        seconds = expected_seconds(plant_p, settings, n_cycles, held=False)
        if seconds > ANNOUNCE_SECONDS:
            announce(f"{n_cycles} cycles, ~{_duration(seconds)}")
    k = np.arange(n_cycles + 1)
    ph = 2 * math.pi * k * T / period
    table = np.column_stack([radius * (1 - np.cos(ph)), radius * np.sin(ph), np.zeros_like(ph)])
    ds = run_closed_loop(
        plant_p,
        table,
        n_cycles,
        model=model_p,
        sensor=sensor,
        tracking=True,
        progress=progress,
        refit=refit,
    )
    err = ds.error.values
    radial = np.hypot(err[:, 0], err[:, 1])
    peak = float(radial.max())
    peak_theta = float(np.abs(err[:, 2]).max())
    ds["tracking_error"] = ds["error"]
    within = peak <= max_error and peak_theta <= max_angle_error
    if within:
        verdict = (
            f"tracked: peak error {peak:.3g} m within --max-error {max_error:.3g} m, theta "
            f"{peak_theta:.3g} rad within {max_angle_error:.3g} rad"
        )
    else:
        worst = []
        if peak > max_error:
            worst.append(f"peak error {peak:.3g} m exceeds --max-error {max_error:.3g} m")
        if peak_theta > max_angle_error:
            worst.append(
                f"theta error {peak_theta:.3g} rad exceeds --max-angle-error "
                f"{max_angle_error:.3g} rad"
            )
        speed = 2 * math.pi * radius / period
        verdict = "tracking failed: " + "; ".join(worst)
        reach = ds.attrs.get("step_max_m")
        if reach:
            verdict += (
                f" (the reference moves {speed * T:.3g} m a cycle; the drive's largest step "
                f"is {float(reach):.3g} m)"
            )
    summary = {
        "radius_m": radius,
        "period_s": period,
        "periods": n_periods,
        "cycles": int(len(err) - 1),
        "rms_error_m": float(np.sqrt(np.mean(radial**2))),
        "peak_error_m": peak,
        "rms_error_after_first_5_cycles_m": float(np.sqrt(np.mean(radial[5:] ** 2)))
        if len(radial) > 5
        else float("nan"),
        "rms_theta_error_rad": float(np.sqrt(np.mean(err[:, 2] ** 2))),
        "peak_theta_error_rad": peak_theta,
        "max_error_m": max_error,
        "max_angle_error_rad": max_angle_error,
        "within_max_error": bool(within),
        "verdict": verdict,
        "reference_speed_m_s": 2 * math.pi * radius / period,
        "model_refit": _refit_summary(ds),
        "wall_time_s": float(ds.attrs["wall_time_s"]),
    }
    summary.update(_provenance(ds))
    ds.attrs["summary"] = json.dumps(summary)
    return ds
