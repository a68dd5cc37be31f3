"""Per-cycle controllers of the stage: the contract and the robust pose controller.

A controller sees only the sensor.  Once per drive cycle it gets the measured pose and the
reference and answers with one (direction, amplitude) per actuator for the next cycle (a
:class:`Command`); it may ask for the same drive to be held for several cycles (the loop
then advances the plant in one call and tells the controller how many cycles passed).

:class:`PoseController` is the project's controller.  Its method:

1. **Lever**: every tip is driven at one amplitude (the largest), far above the contact
   threshold, and only the push directions are steered
   (:mod:`frictionstage.control.directions`).  The balanced null directions give exactly
   zero wrench for any friction coefficient, transformer modulus, stiffness or gap; a small
   wrench is a small, linear rotation of the directions.  Mismatch between the plant and
   the model is then a gain error only (it was a threshold error, of volts, when the fine
   approach used the amplitude near the threshold).
2. **Reduced model**: per axis, the response of the pose to one cycle of wrench, identified
   from the controller's own model (:mod:`frictionstage.control.reduced`): taps and a
   geometric tail.  It covers a stage that stops within the cycle, one that coasts on
   light bearings and one whose elements ring for tens of cycles.
3. **Observer**: Kalman filters on the position of each axis, with the sensor's noise and a
   process noise proportional to the commanded motion: at rest they average the noisy
   readings, while moving they follow the sensor.  For a coasting stage they also carry
   the tail (the stage's velocity beyond the elements' ringing), estimated from the sensor
   rather than remembered from the inputs.  For a stage that stops within the cycle they
   estimate the plant's gain relative to the model (one gain for x and y, whose response
   is isotropic, one for theta; trusted to 30 % at the start), from every cycle's motion
   and from each held drive, and the MPC divides by it: an adaptive deadbeat.
4. **MPC**: per axis, the wrench sequence that minimises the predicted tracking error over
   a horizon, the predicted rest position and the effort, from the observer's state and the
   wrenches still acting (a fixed linear gain, computed once).  The three axes' wrench is
   allocated to directions about the stage's current centre (the lever arms change with
   the travel); beyond reach it is scaled down along its own direction, so the pose moves
   on a straight line and the axes arrive together.
5. **Coarse and fine**: while the wanted wrench is beyond reach the drive saturates
   (coarse); for a stage that stops within the cycle the controller then holds the drive for
   up to half of the saturated cycles still needed (re-planning after each hold).  Near the
   target the wrench is within reach (fine).  Inside a dead band of the window, with the
   observer confident and nothing left moving, the drive is switched off (hold), where the
   model allows it; it comes back on when the estimate leaves a wider band.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from frictionstage.control.observer import _Axis, _GainFilter
from frictionstage.control.reduced import ReducedModel
from frictionstage.params import ParameterError, check_number

__all__ = ["Controller", "Command", "PoseController", "PHASES"]

#: The phases of a cycle, as recorded by the loop.
PHASES = ("coarse", "fine", "hold")
COARSE, FINE, HOLD = 0, 1, 2


@dataclass(frozen=True)
class Command:
    """The drive for the next cycle(s).

    Attributes
    ----------
    directions_deg : tuple of float
        Ellipse direction of each actuator [deg].
    amplitudes : tuple of float
        Amplitude of each actuator [V] (0: off).
    hold : int
        Cycles to keep this drive (1: decide again next cycle).
    phase : int
        :data:`PHASES` index: coarse (drive saturated), fine, hold (drive off or balanced).
    """

    directions_deg: tuple[float, ...]
    amplitudes: tuple[float, ...]
    hold: int = 1
    phase: int = FINE


class Controller(ABC):
    """A per-cycle controller (the contract).

    A controller must implement:

    - ``reset(measured)``: start from the first sensor reading (called once per run);
    - ``command(k, measured, reference)``: the :class:`Command` for cycle ``k`` from the
      sensor reading at its start; ``reference`` is either one pose (a fixed target) or
      an array whose row ``j`` is the pose wanted at the start of cycle ``k + j`` (rows 0
      to ``horizon``).  Cycles passed since the last call: ``k`` minus the last call's
      ``k`` (more than one after a held command).

    and may set ``horizon`` (cycles of reference ahead it wants, default 2) and
    ``describe()`` (a JSON-ready dict for the run's summary).
    """

    horizon: int = 2

    @abstractmethod
    def reset(self, measured: np.ndarray) -> None: ...

    @abstractmethod
    def command(self, k: int, measured: np.ndarray, reference: np.ndarray) -> Command: ...

    def describe(self) -> dict:
        return {"controller": type(self).__name__}


def _trapezoid(t: np.ndarray, accel: float, speed: float) -> np.ndarray:
    """Progress 0 -> 1 at times ``t`` [cycles] of a rest-to-rest move with the given
    acceleration and speed limits [per cycle^2, per cycle]."""
    if not math.isfinite(accel):
        return np.ones_like(t)
    t_acc = speed / accel
    if accel * t_acc * t_acc >= 1.0:  # triangular: never reaches the speed limit
        t_acc = math.sqrt(1.0 / accel)
        t_flat = 0.0
    else:
        t_flat = (1.0 - accel * t_acc * t_acc) / (accel * t_acc)
    total = 2 * t_acc + t_flat
    s = np.empty_like(t)
    up = t < t_acc
    s[up] = 0.5 * accel * t[up] ** 2
    flat = (~up) & (t < t_acc + t_flat)
    s[flat] = 0.5 * accel * t_acc**2 + accel * t_acc * (t[flat] - t_acc)
    down = (~up) & (~flat)
    left = np.clip(total - t[down], 0.0, None)
    s[down] = 1.0 - 0.5 * accel * left**2
    return np.clip(s, 0.0, 1.0)


def _mpc_settings(reduced: ReducedModel, tracking: bool) -> dict:
    """The MPC's horizon and moves [cycles] and its terminal and effort weights [-] for the
    reduced model, for a move to rest or for ``tracking`` a moving reference."""
    if reduced.coasts():
        settle = max(reduced.translation.cycles(1e-2), reduced.rotation.cycles(1e-2))
        hp = int(min(max(settle, 10), 160))
        if tracking:
            # a move at every step of the horizon; no rest position to aim at
            return dict(horizon=hp, moves=hp, terminal=0.0, effort=1e-3)
        return dict(horizon=hp, moves=min(12, hp), terminal=4.0, effort=1e-3)
    # the stage stops within the cycle: deadbeat on the next cycle's pose (a move keeps a
    # little effort weight, which damps a gain error, and aims at the rest position too;
    # tracking follows the reference's own motion at full gain, and has no rest position
    # to aim at: with a second tap, the push's carry-over into the next cycle, one would
    # pull the stage back by that tap, a lag of the reference's step times its share)
    if tracking:
        return dict(horizon=1, moves=1, terminal=0.0, effort=1e-4)
    return dict(horizon=1, moves=1, terminal=1.0, effort=0.05)


# ---------------------------------------------------------------------- the controller
class PoseController(Controller):
    """The robust pose controller (see the module docstring).

    Parameters
    ----------
    reduced : ReducedModel
        The reduced model identified from the controller's model
        (:func:`frictionstage.control.reduced.identify`).
    window : (float, float, float)
        The target window ``(x [m], y [m], theta [rad])``.
    noise : (float, float, float)
        The sensor's RMS error per axis (noise and quantisation) [m, m, rad].
    deadband : float
        Fraction of the window inside which the drive is switched off (0: never; tracking).
    release : float
        Fraction of the window beyond which the estimate brings the drive back on.
    uncertainty : float
        Relative error of the model's gain the observer allows for [-].
    max_hold_travel : float
        Longest travel of one held (coarse) drive [m].
    governor : float
        For a stage that coasts: the fraction of the drive's reach a move's reference profile
        asks for (a trapezoid in acceleration and speed from the reduced model), leaving the
        rest to the feedback (0: none, the MPC sees the target itself).
    tracking : bool
        Tune the MPC for a moving reference (a move at every step of the horizon, no rest
        position) rather than for a move to rest.
    """

    #: A held drive that moves the plant this many times more (or less) than the model
    #: predicts stops the controller (a fault: the model does not describe the plant).
    FAULT_RATIO = 10.0
    #: Longest held drive before a held drive has told the plant's gain [cycles].
    FIRST_HOLD = 8
    #: Cycles at the start of a run whose commands are kept in :attr:`history`.
    HISTORY_CYCLES = 2000

    def __init__(
        self,
        reduced: ReducedModel,
        *,
        window: tuple[float, float, float] = (1e-9, 1e-9, 1e-7),
        noise: tuple[float, float, float] = (3e-11, 3e-11, 3e-10),
        deadband: float = 0.3,
        release: float = 0.6,
        uncertainty: float = 0.3,
        max_hold_travel: float = 5e-3,
        governor: float = 0.5,
        tracking: bool = False,
    ) -> None:
        if not isinstance(reduced, ReducedModel):
            raise ParameterError(f"reduced: expected a ReducedModel, got {type(reduced).__name__}")
        self.model = reduced
        self.window = tuple(check_number("window", v, "positive") for v in window)
        self.noise = tuple(check_number("noise", v, "positive") for v in noise)
        self.deadband = check_number("deadband", deadband, "nonnegative")
        self.release = check_number("release", release, "nonnegative")
        self.uncertainty = check_number("uncertainty", uncertainty, "nonnegative")
        self.max_hold_travel = check_number("max_hold_travel", max_hold_travel, "positive")
        self._options = dict(
            window=self.window,
            noise=self.noise,
            deadband=self.deadband,
            release=self.release,
            uncertainty=self.uncertainty,
            max_hold_travel=self.max_hold_travel,
            governor=governor,
            tracking=bool(tracking),
        )
        self.alloc = reduced.allocator()
        self.n = reduced.n_actuators
        self.coasting = reduced.coasts()
        self.tracking = bool(tracking)
        self._settings = _mpc_settings(reduced, self.tracking)
        self.horizon = self._settings["horizon"]
        self.axes = [
            _Axis(
                reduced.axis(i),
                noise=self.noise[i],
                uncertainty=self.uncertainty,
                **self._settings,
            )
            for i in range(3)
        ]
        self.full = tuple(float(reduced.amplitude) for _ in range(self.n))
        self.off = (0.0,) * self.n
        self.null_deg = tuple(reduced.null_deg)
        self.can_switch_off = reduced.drive_off != "forbidden"
        self.min_strength = reduced.min_ratio
        self.governor = governor if self.coasting else 0.0
        # per-axis acceleration per tip impulse held [m or rad per cycle^2] over the first
        # cycles of a push (the elements' ringing included), and the steady speed per tip
        # impulse held [per cycle]
        self._accel = [reduced.acceleration(i) for i in range(3)]
        self._speed = [ax.eventual for ax in self.axes]
        self._profile: tuple | None = None
        self._held_from = [0.0, 0.0, 0.0]
        self.fault: str | None = None
        #: The held drive that tripped the fault: its start cycle, length, directions,
        #: amplitudes, the readings at its start and end, and the motion over the model's
        #: prediction per group ("translation", "rotation"); None without a fault.
        self.fault_hold: dict | None = None
        self._confirmed = False
        # (cycle, cycles held, wrench) of the commands of the first HISTORY_CYCLES cycles (a
        # rebuilt controller replays them: see warm_start)
        self._history: list[tuple[int, int, tuple[float, float, float]]] = []
        self._last_amps: tuple[float, ...] = (0.0,) * self.n
        self._held_reading = np.zeros(3)
        self._filters = self._gain_filters()
        self._phi: tuple[float, ...] | None = None
        self._k = -1
        self._first = True
        self._allocated: tuple | None = None
        self._context: tuple = ((0.0, 0.0), None)
        self._holding = False
        self._last_u = (0.0, 0.0, 0.0)
        self._prev_u = (0.0, 0.0, 0.0)
        self._last_dirs = self.null_deg

    def _gain_filters(self) -> dict[str, _GainFilter]:
        """The gain filters of the groups of axes that stop within the cycle (x and y
        together, theta), by group name; a group that coasts has none (its own observer
        carries the tail, and the gain error with it)."""
        filters: dict[str, _GainFilter] = {}
        # the drift's prior: half a window a cycle (a load that moves the stage out of
        # the window within two cycles; a larger one is learnt as well, it only takes a
        # few cycles more, and a smaller prior keeps the noise out of the estimates)
        # the gain is learnt from motions of a hundred windows and more
        if self.axes[0].adaptive:
            filters["translation"] = _GainFilter(
                self.axes[:2], self.uncertainty, 0.5 * self.window[0], 100.0 * self.window[0]
            )
        if self.axes[2].adaptive:
            filters["rotation"] = _GainFilter(
                self.axes[2:], self.uncertainty, 0.5 * self.window[2], 100.0 * self.window[2]
            )
        return filters

    # ------------------------------------------------------------------ contract
    def reset(self, measured: np.ndarray) -> None:
        for i, ax in enumerate(self.axes):
            ax.reset(float(measured[i]))
        self._phi = None
        self._k = -1
        self._holding = False
        self._last_u = (0.0, 0.0, 0.0)
        self._prev_u = (0.0, 0.0, 0.0)
        self._last_dirs = self.null_deg
        self._profile = None
        self.fault = None
        self.fault_hold = None
        self._confirmed = False
        self._history = []
        self._first = True
        self._held_reading = np.asarray(measured, dtype=float).copy()
        for f in self._filters.values():
            f.reset()

    def with_model(self, reduced: ReducedModel) -> PoseController:
        """A controller with these settings on another reduced model (not yet started)."""
        return PoseController(reduced, **self._options)

    def warm_start(self, readings: np.ndarray, history: list) -> None:
        """Start from a run's past instead of at rest: the readings at the starts of
        cycles ``0 .. k`` (``k + 1`` rows) and the wrenches given, as
        :attr:`history` holds them (``(cycle, cycles held, wrench)``).  The observer runs
        through every cycle; the next :meth:`command` is for cycle ``k``."""
        readings = np.asarray(readings, dtype=float)
        k = len(readings) - 1
        self.reset(readings[0])
        for k0, held, wrench in history:
            if k0 == 0 and held == 1:
                # the first cycle from rest, in this model's units
                wrench = tuple(self.model.start_gain * w for w in wrench)
            for j in range(k0, min(k0 + held, k)):
                for i, ax in enumerate(self.axes):
                    ax.applied(float(wrench[i]))
                self._prev_u = self._last_u
                self._last_u = tuple(float(v) for v in wrench)
                self._observe(readings[j + 1])
        self._history = [h for h in history if h[0] < k]
        self._k = k
        self._first = k == 0

    @property
    def history(self) -> list:
        """``(cycle, cycles held, wrench)`` of the commands given in the first
        :data:`HISTORY_CYCLES` cycles."""
        return list(self._history)

    def _observe(self, measured: np.ndarray) -> None:
        """The observers' update with the reading at the start of a cycle that follows a
        one-cycle command."""
        axes = self.axes
        # the translation's cross-talk into the rotation (per radius of the stage)
        cross = 0.02 * math.hypot(axes[0].d_fir, axes[1].d_fir) / self.model.rho
        # a change of the drive leaves the elements ringing into the next contact: a few
        # percent of the change, once (not a drift, not a gain)
        pairs = zip(axes, self._last_u, self._prev_u, strict=True)
        jump = [0.03 * ax.eventual * abs(a - b) for ax, a, b in pairs]
        trans = self._filters.get("translation")
        rot = self._filters.get("rotation")
        if trans is not None:
            jt = jump[0] * jump[0] + jump[1] * jump[1]
            trans.observe(measured[:2], (jt, jt))
        else:
            for i in range(2):
                axes[i].observe(float(measured[i]))
        if rot is not None:
            rot.observe(measured[2:], (cross * cross + jump[2] * jump[2],))
        else:
            axes[2].observe(float(measured[2]), cross * cross)

    def describe(self) -> dict:
        return {
            "controller": type(self).__name__,
            "method": "direction steering at fixed amplitude about the balanced null; "
            "per-axis Kalman observer and MPC on the identified per-cycle reduced model; "
            "coarse (saturated, held) and fine phases; drive off inside the dead band",
            "reduced_model": self.model.describe(),
            "coasting_model": self.coasting,
            "mpc_horizon_cycles": self._settings["horizon"],
            "deadband_fraction": self.deadband,
            "gain_uncertainty": self.uncertainty,
            "gain_estimate": {
                "translation": float(self.axes[0].m),
                "rotation": float(self.axes[2].m),
            },
            "fault": self.fault,
        }

    def command(self, k: int, measured: np.ndarray, reference: np.ndarray) -> Command:
        axes = self.axes
        passed = k - self._k if self._k >= 0 else 0
        self._k = k
        if passed > 1:
            self._after_hold(k, measured, passed)
        self._held_reading = np.asarray(measured, dtype=float).copy()
        if self.fault is not None:
            return self._give((0.0, 0.0, 0.0), self.null_deg, None, HOLD, 1)
        elif passed == 1:
            self._observe(measured)
        ref = np.asarray(reference, dtype=float)
        fixed = ref.ndim == 1
        final = ref if fixed else ref[-1]
        # hold: drive off (or balanced) while the estimate sits inside the dead band
        if self.deadband > 0 and self._inside_deadband(final):
            return self._give((0.0, 0.0, 0.0), self.null_deg, None, HOLD, 1)
        u = self._mpc(k, ref, fixed, final)
        centre = (axes[0].x, axes[1].x)
        # the run's first cycle from rest pushes start_gain times the warm model's tap
        start = self.model.start_gain if self._first else 1.0
        self._first = False
        self._context = (centre, self._phi)
        a = self.alloc.allocate(
            [v / start for v in u], centre, self._phi, min_strength=self.min_strength
        )
        dirs = tuple(math.degrees(p) for p in a.directions_rad)
        phase = COARSE if a.saturated else FINE
        hold = 1
        if a.saturated and not self.coasting and a.scale > 0:
            # cycles of saturated drive still needed; hold for half of them
            needed = 1.0 / a.scale
            step = self.model.step_max
            cap_travel = max(1, int(self.max_hold_travel / step)) if step > 0 else 1
            hold = int(max(1, min(needed * 0.5, cap_travel)))
            if not self._confirmed:
                # the first held drive is short: it tells the plant's gain (or a fault)
                # before a long one is trusted to the model
                hold = min(hold, self.FIRST_HOLD)
        amps = None
        if any(s < 1.0 for s in a.strengths):
            amps = tuple(self.model.amplitude_for_ratio(s) for s in a.strengths)
        self._phi = a.directions_rad
        # what the wrench does in the warm model's units (a held drive: its cycles after
        # the first are warm); the history keeps the wrench given (see warm_start)
        wrench = tuple(start * w for w in a.wrench) if hold == 1 else a.wrench
        self._allocated = a.wrench
        return self._give(wrench, dirs, amps, phase, hold, given=a.wrench)

    #: Trials of :meth:`refine` a cycle, and the residual (a fraction of the window) that
    #: ends them.
    REFINE_TRIALS = 3
    REFINE_TOLERANCE = 0.1

    def refine(self, cmd: Command, predict: Callable[[tuple, tuple], np.ndarray]) -> Command:
        """The command's directions corrected on a full model of the stage, so that it moves
        the stage as far this cycle as the reduced model planned (a stage that stops within
        the cycle, a fine command of one cycle; otherwise ``cmd`` itself).

        The reduced model is linear in the wrench about the warm null; a large wrench, a
        change of direction that rings into the next contact, the first cycle from rest or
        a small gap make the true step differ by a few percent.  ``predict(directions,
        amplitudes)`` gives the pose change a full model (in the plant's state, as far as
        it knows) makes this cycle; Newton's method on the wrench, with the reduced model's
        first tap as the derivative, brings it to the planned one.  The controller's
        records stay those of the plan, which the stage then follows.
        """
        if cmd.hold != 1 or cmd.phase != FINE or self.coasting or self._allocated is None:
            return cmd
        axes = self.axes
        want = np.array([ax.d_fir for ax in axes])
        slope = np.array([ax.h[0] for ax in axes])
        if not np.all(slope != 0.0):
            return cmd
        window = np.asarray(self.window)
        centre, phi0 = self._context
        u = np.array(self._allocated, dtype=float)
        dirs, amps = cmd.directions_deg, cmd.amplitudes
        best, best_miss = (dirs, amps), math.inf
        for trial in range(self.REFINE_TRIALS):
            miss = want - np.asarray(predict(dirs, amps), dtype=float)
            score = float(np.max(np.abs(miss) / window))
            if score < best_miss:
                best, best_miss = (dirs, amps), score
            if score <= self.REFINE_TOLERANCE or trial == self.REFINE_TRIALS - 1:
                break
            u = u + miss / slope
            a = self.alloc.allocate(u, centre, phi0, min_strength=self.min_strength)
            if a.saturated:
                break
            dirs = tuple(math.degrees(p) for p in a.directions_rad)
            amps = self.full
            if any(s < 1.0 for s in a.strengths):
                amps = tuple(self.model.amplitude_for_ratio(s) for s in a.strengths)
        dirs, amps = best
        self._phi = tuple(math.radians(d) for d in dirs)
        self._last_dirs = dirs
        self._last_amps = tuple(float(v) for v in amps)
        return Command(tuple(dirs), tuple(amps), 1, cmd.phase)

    def _after_hold(self, k: int, measured: np.ndarray, passed: int) -> None:
        """After a drive held for ``passed`` cycles: the observers restarted at the reading
        with the memory of the input held all along, the gain told by the motion, and a
        fault (with the hold that tripped it) if the plant moved far more or less than the
        model predicts."""
        axes = self.axes
        predicted = []
        for i, ax in enumerate(axes):
            u = self._last_u[i]
            predicted.append(ax.m * ax.eventual * u * passed)
            ax.reset(float(measured[i]), u, moved=predicted[i])
        start = self._held_from
        ratios = {}
        for name, sl in (("translation", slice(0, 2)), ("rotation", slice(2, 3))):
            f = self._filters.get(name)
            if f is None:
                continue
            raw = f.held(measured[sl], start[sl], predicted[sl])
            ratios[name] = raw
            if raw is not None:
                self._confirmed = True
            if raw is not None and not 1.0 / self.FAULT_RATIO < raw < self.FAULT_RATIO:
                self.fault = (
                    f"the plant's {name} moved {raw:.3g} times what the controller's "
                    f"model predicts for a held drive: the model does not describe "
                    f"this plant (beyond {self.FAULT_RATIO:g} times); the drive was "
                    f"switched off at cycle {k}"
                )
        if ratios:
            if self.fault is not None:
                self.fault_hold = {
                    "start_cycle": k - passed,
                    "cycles": passed,
                    "directions_deg": tuple(self._last_dirs),
                    "amplitudes_V": tuple(self._last_amps),
                    "start_reading": self._held_reading.copy(),
                    "end_reading": np.asarray(measured, dtype=float).copy(),
                    "ratios": ratios,
                }

    def _inside_deadband(self, final: np.ndarray) -> bool:
        """Whether the drive stays off (or balanced) this cycle: the estimate inside the
        dead band about ``final`` with nothing left moving, or still holding and not yet
        beyond the release band."""
        axes = self.axes
        inside = True
        leave = False
        for i, ax in enumerate(axes):
            err = abs(ax.x - float(final[i]))
            band = self.deadband * self.window[i]
            if err > band or abs(ax.pending()) > 0.5 * band or ax.cov[0][0] > band * band:
                inside = False
            if ax.adaptive and ax.drift_used:
                # a load drifts the stage with the drive off: keep correcting
                inside = False
                leave = True
            if err > self.release * self.window[i]:
                leave = True
        if self._holding and not leave:
            inside = True
        self._holding = inside
        return inside

    def _mpc(self, k: int, ref: np.ndarray, fixed: bool, final: np.ndarray) -> list[float]:
        """The MPC's wrench per axis for cycle ``k`` (before allocation): to the fixed target
        ``final``, along a coasting stage's profile to it, or along the reference rows."""
        axes = self.axes
        if fixed and self.governor > 0:
            rows = self._profiled(k, final)
            return [ax.control(rows[:, i]) for i, ax in enumerate(axes)]
        elif fixed:
            return [ax.control(float(final[i])) for i, ax in enumerate(axes)]
        else:
            hp = self._settings["horizon"]
            rows = ref[1 : hp + 1]
            if len(rows) < hp:
                rows = np.concatenate([rows, np.repeat(ref[-1:], hp - len(rows), axis=0)])
            return [ax.control(rows[:, i]) for i, ax in enumerate(axes)]

    def _profiled(self, k: int, goal: np.ndarray) -> np.ndarray:
        """The reference of a move for a coasting stage: rows ``k + 1 .. k + Hp`` of a
        trapezoidal profile from where the move started to ``goal`` on a straight line.

        Its acceleration and speed are ``governor`` times what the reduced model says a full
        drive along the line gives; the profile is planned once per target.
        """
        key = tuple(float(v) for v in goal)
        if self._profile is None or self._profile[0] != key:
            start = np.array([ax.x for ax in self.axes])
            delta = np.asarray(goal, dtype=float) - start
            dist = float(np.max(np.abs(delta) / np.asarray(self.window)))
            if dist <= 1.0:
                a_s = v_s = np.inf
            else:
                centre = (float(start[0]), float(start[1]))
                # wrench per unit of progress s: for acceleration, and at speed
                per_a = [delta[i] / self._accel[i] for i in range(3)]
                per_v = [delta[i] / self._speed[i] for i in range(3)]
                cap_a, _ = self.alloc.capacity(per_a, centre)
                cap_v, _ = self.alloc.capacity(per_v, centre)
                a_s = self.governor * cap_a / math.sqrt(sum(v * v for v in per_a))
                v_s = self.governor * cap_v / math.sqrt(sum(v * v for v in per_v))
            self._profile = (key, k, start, delta, a_s, v_s)
        _, k0, start, delta, a_s, v_s = self._profile
        hp = self._settings["horizon"]
        j = np.arange(k + 1 - k0, k + 1 - k0 + hp, dtype=float)
        s_of = _trapezoid(j, a_s, v_s)
        return start[None, :] + s_of[:, None] * delta[None, :]

    def _give(self, wrench, dirs, amps, phase: int, hold: int, given=None) -> Command:
        self._held_from = [ax.x for ax in self.axes]
        for i, ax in enumerate(self.axes):
            ax.applied(float(wrench[i]))
        self._prev_u = self._last_u
        self._last_u = tuple(float(v) for v in wrench)
        if self._k < self.HISTORY_CYCLES and self.fault is None:
            kept = self._last_u if given is None else tuple(float(v) for v in given)
            self._history.append((self._k, int(hold), kept))
        if phase == HOLD:
            amplitudes = self.off if self.can_switch_off else self.full
            self._phi = None
        else:
            amplitudes = self.full if amps is None else amps
        self._last_dirs = dirs
        self._last_amps = tuple(float(a) for a in amplitudes)
        return Command(tuple(dirs), tuple(amplitudes), hold, phase)
