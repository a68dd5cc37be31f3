"""Closed-loop positioning on the full hybrid plant (the full model with contact events).

The loop runs once per drive cycle: a position sensor samples the *true* pose, the
controller turns the pose error into one (direction, amplitude) per actuator for the next
cycle, and the plant (a :class:`~frictionstage.stepping.Stepper` on the plant's problem)
advances over that cycle.  The controller sees only the sensor.

Controller (an outer loop on the pose through the kinematic allocation, then a fine
approach):

1. the desired per-cycle twist is the (predicted) pose error times a gain, scaled down as a
   whole when one actuator would need more than the largest step;
2. each actuator is steered along the displacement its contact point must make,
   ``d_j = dxy + (dtheta / kappa) z x (r_j - r_s)`` (equations 58-59 about the current
   centre; ``kappa`` is the calibrated ratio of the rotational to the translational step);
3. its amplitude comes from the inverse of the calibrated drive map (per-cycle step versus
   amplitude).  Near the threshold amplitude the tip barely reaches the gap and the step
   becomes arbitrarily small: that is the fine-approach lever;
4. inside the target window the drive is switched off (the thesis's friction has no force
   without contact, and the bearings stop the stage), and it re-engages if the pose drifts
   out.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from frictionstage.control.drivemap import DriveMap
from frictionstage.drive import EllipticalDrive
from frictionstage.params import ParameterError, StageParameters
from frictionstage.problem import Problem

__all__ = [
    "PositionSensor",
    "CycleController",
    "Window",
    "run_closed_loop",
    "move",
    "track_circle",
    "loop_summary",
]


@dataclass(frozen=True)
class Window:
    """Target window on the true pose: |error| within these bounds [m, m, rad]."""

    x: float = 1e-9
    y: float = 1e-9
    theta: float = 1e-7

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
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"{name}: must be positive and finite, got {v}")
        for name in ("noise_rms", "angle_noise_rms"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"{name}: must be finite and not negative, got {v}")

    def measure(self, pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The sensor reading of the true pose ``(x, y, theta)``."""
        noisy = np.array(pose, dtype=float)
        if self.noise_rms > 0:
            noisy[:2] += rng.normal(0.0, self.noise_rms, 2)
        if self.angle_noise_rms > 0:
            noisy[2] += rng.normal(0.0, self.angle_noise_rms)
        steps = np.array([self.resolution, self.resolution, self.angle_resolution])
        return np.round(noisy / steps) * steps


@dataclass
class CycleController:
    """Per-cycle pose controller (see the module docstring).

    Parameters
    ----------
    params : StageParameters
        The stage (actuator positions).
    drive_map : DriveMap
        Calibrated per-cycle step versus amplitude.
    window : Window
        The pose window in which the drive is switched off.
    gain : float
        Fraction of the error commanded per cycle far from the target.
    fine_gain : float
        Fraction commanded once the needed step is below ``fine_band`` times the largest.
    fine_band : float
        Where the fine approach starts, as a fraction of the largest step.
    deadband : float
        Fraction of the window inside which the drive is off.
    """

    params: StageParameters
    drive_map: DriveMap
    window: Window = field(default_factory=Window)
    gain: float = 1.0
    fine_gain: float = 0.6
    fine_band: float = 0.05
    deadband: float = 0.3
    _directions: np.ndarray | None = field(default=None, init=False, repr=False)
    _previous: np.ndarray | None = field(default=None, init=False, repr=False)

    def _coast_times(self) -> np.ndarray:
        """Bearing time constants [s], counted only where they outlast half a cycle."""
        p = self.params
        tau = np.array(
            [
                p.stage_mass / p.bearing_damping if p.bearing_damping > 0 else np.inf,
                p.stage_mass / p.bearing_damping if p.bearing_damping > 0 else np.inf,
                p.stage_inertia / p.rotational_damping if p.rotational_damping > 0 else np.inf,
            ]
        )
        tau = np.minimum(tau, 1e3 * self.drive_map.period)
        return np.where(tau > 0.5 * self.drive_map.period, tau, 0.0)

    def command(
        self, measured: np.ndarray, target: np.ndarray, feedforward: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Directions [deg] and amplitudes [V] for the next cycle."""
        measured = np.asarray(measured, dtype=float)
        n = self.params.n_actuators
        if self._directions is None:
            self._directions = np.zeros(n)
        ff = np.zeros(3) if feedforward is None else np.asarray(feedforward, dtype=float)
        # Where the stage will come to rest on its own: with light bearing damping it keeps
        # coasting for several cycles (velocity estimated from the last two readings); with
        # the thesis's heavy damping it is at rest at every cycle boundary.
        rest = measured.copy()
        if self._previous is not None:
            velocity = (measured - self._previous) / self.drive_map.period
            rest += velocity * self._coast_times()
        self._previous = measured
        # The reference's own motion over the cycle is fed forward; the feedback acts on
        # the rest of the error.
        error = np.asarray(target, dtype=float) - ff - rest
        if self.window.contains(error / self.deadband) and not np.any(ff):
            return self._directions.copy(), np.zeros(n)
        pos = self.params.actuator_positions() - measured[None, :2]
        dmap = self.drive_map

        def contact_steps(twist: np.ndarray) -> np.ndarray:
            dth = twist[2] / dmap.rotation_factor
            return np.column_stack([twist[0] - pos[:, 1] * dth, twist[1] + pos[:, 0] * dth])

        full = contact_steps(error + ff)
        need = np.hypot(full[:, 0], full[:, 1]).max()
        gain = self.gain if need > self.fine_band * dmap.max_step else self.fine_gain
        twist = ff + gain * error
        d = contact_steps(twist)
        mag = np.hypot(d[:, 0], d[:, 1])
        if mag.max() > dmap.max_step:
            d *= dmap.max_step / mag.max()
            mag = np.hypot(d[:, 0], d[:, 1])
        directions = self._directions.copy()
        moving = mag > 0
        directions[moving] = np.degrees(np.arctan2(d[moving, 1], d[moving, 0]))
        amplitudes = np.array([dmap.amplitude_for_step(m) if m > 0 else 0.0 for m in mag])
        self._directions = directions
        return directions, amplitudes


def _plant_problem(plant: Problem | StageParameters, frequency: float, ellipse_ratio: float,
                   max_amplitude: float) -> Problem:  # fmt: skip
    """The plant's problem with an elliptical drive at this frequency (drive off)."""
    if isinstance(plant, StageParameters):
        plant = Problem(parameters=plant)
    if not isinstance(plant, Problem):
        raise ParameterError(f"plant: expected a Problem, got {type(plant).__name__}")
    n = plant.n_actuators
    drive = EllipticalDrive(
        (0.0,) * n, amplitude=0.0, ellipse_ratio=ellipse_ratio, frequency=frequency
    )
    return plant.replace(drive=drive)


def run_closed_loop(
    plant: Problem | StageParameters,
    target: Callable[[int], np.ndarray],
    n_cycles: int,
    *,
    controller: CycleController | None = None,
    sensor: PositionSensor | None = None,
    frequency: float = 1e3,
    ellipse_ratio: float = 2.0,
    max_amplitude: float = 150.0,
    feedforward: Callable[[int], np.ndarray] | None = None,
    stop: Callable[[int, np.ndarray], bool] | None = None,
    model: Problem | StageParameters | None = None,
) -> xr.Dataset:
    """Run the loop for up to ``n_cycles`` drive cycles on the full model.

    Parameters
    ----------
    plant : Problem or StageParameters
        The plant (its drive is replaced by the controller's elliptical drive).
    target : callable
        ``target(k)`` is the pose ``(x [m], y [m], theta [rad])`` wanted at the end of cycle k.
    controller : CycleController, optional
        Default: one calibrated on ``model``.
    model : Problem or StageParameters, optional
        The controller's model of the plant (default: the plant itself).
    feedforward : callable, optional
        ``feedforward(k)``: the reference's own motion over cycle k (tracking).
    stop : callable, optional
        ``stop(k, true_errors_so_far)`` ends the run early when it returns True.

    Returns
    -------
    xarray.Dataset
        On dimension ``cycle``: true pose, measured pose, target, true error, the commanded
        directions and amplitudes per actuator, and the contact periods per cycle.
    """
    from frictionstage.stepping import Stepper

    if isinstance(n_cycles, bool) or not isinstance(n_cycles, (int, np.integer)) or n_cycles < 1:
        raise ParameterError(f"n_cycles: must be a positive whole number, got {n_cycles!r}")
    sensor = sensor or PositionSensor()
    plant_problem = _plant_problem(plant, frequency, ellipse_ratio, max_amplitude)
    model_problem = plant_problem if model is None else _plant_problem(
        model, frequency, ellipse_ratio, max_amplitude
    )  # fmt: skip
    dmap = (
        controller.drive_map
        if controller is not None
        else DriveMap.calibrate(
            model_problem,
            frequency=frequency,
            ellipse_ratio=ellipse_ratio,
            max_amplitude=max_amplitude,
        )
    )
    controller = controller or CycleController(model_problem.parameters, dmap)
    period = 1.0 / frequency
    rng = np.random.default_rng(sensor.seed)
    stepper = Stepper(plant_problem)
    n_act = plant_problem.n_actuators
    cap = int(n_cycles) + 1
    true = np.empty((cap, 3))
    meas = np.empty((cap, 3))
    goal_rows = np.empty((cap, 3))
    dirs = np.empty((cap, n_act))
    amps = np.empty((cap, n_act))
    contacts = np.zeros((cap, n_act), dtype=np.int64)
    rows = 0
    errors = np.empty((cap, 3))
    starts = stepper.contact_starts
    for k in range(int(n_cycles)):
        pose = stepper.pose
        measured = sensor.measure(pose, rng)
        goal = np.asarray(target(k), dtype=float)
        ff = feedforward(k) if feedforward is not None else None
        directions, amplitudes = controller.command(measured, goal, ff)
        true[rows] = pose
        meas[rows] = measured
        goal_rows[rows] = goal
        dirs[rows] = directions
        amps[rows] = amplitudes
        errors[rows] = pose - goal
        rows += 1
        if stop is not None and stop(k, errors[:rows]):
            break
        stepper.set_elliptical(directions, amplitudes)
        stepper.advance(period)
        now = stepper.contact_starts
        contacts[rows - 1] = now - starts
        starts = now
    else:
        # The run used every cycle: record the pose the last cycle ended at (drive off).
        pose = stepper.pose
        goal = np.asarray(target(int(n_cycles)), dtype=float)
        true[rows] = pose
        meas[rows] = sensor.measure(pose, rng)
        goal_rows[rows] = goal
        dirs[rows] = dirs[rows - 1]
        amps[rows] = 0.0
        errors[rows] = pose - goal
        rows += 1
    n = rows
    data = xr.Dataset(
        {
            "true_pose": (("cycle", "axis"), true[:n]),
            "measured_pose": (("cycle", "axis"), meas[:n]),
            "target_pose": (("cycle", "axis"), goal_rows[:n]),
            "error": (
                ("cycle", "axis"),
                true[:n] - goal_rows[:n],
                {"long_name": "true pose minus target"},
            ),
            "direction_deg": (("cycle", "actuator"), dirs[:n], {"units": "deg"}),
            "amplitude_V": (("cycle", "actuator"), amps[:n], {"units": "V"}),
            "contact_periods": (("cycle", "actuator"), contacts[:n]),
        },
        coords={
            "cycle": np.arange(n),
            "time": ("cycle", np.arange(n) * period, {"units": "s"}),
            "axis": ["x", "y", "theta"],
            "axis_units": ("axis", ["m", "m", "rad"]),
            "actuator": np.arange(1, n_act + 1),
        },
    )
    data.attrs.update(
        {
            "drive_period_s": period,
            "window": json.dumps(controller.window.__dict__),
            "drive_map": json.dumps(dmap.describe()),
            "sensor": json.dumps(sensor.__dict__),
            "plant": plant_problem.to_toml_string(),
            "model": model_problem.to_toml_string(),
        }
    )
    return data


def _settled_from(errors: np.ndarray, window: Window) -> int | None:
    inside = np.all(np.abs(errors) <= window.as_array()[None, :], axis=1)
    if not inside[-1]:
        return None
    k = len(inside) - 1
    while k > 0 and inside[k - 1]:
        k -= 1
    return k


def move(
    params: Problem | StageParameters,
    to: tuple[float, float, float],
    *,
    hold_cycles: int = 20,
    max_cycles: int = 400,
    window: Window | None = None,
    sensor: PositionSensor | None = None,
    frequency: float = 1e3,
    max_amplitude: float = 150.0,
) -> xr.Dataset:
    """Move the stage to the pose ``to`` and hold it there for ``hold_cycles`` cycles.

    The run ends ``hold_cycles`` cycles after the true pose first enters the window for
    good (or after ``max_cycles``).  The result is that of :func:`run_closed_loop` with
    :func:`loop_summary` in ``attrs["summary"]``.
    """
    goal = np.asarray(to, dtype=float)
    if goal.shape != (3,) or not np.all(np.isfinite(goal)):
        raise ParameterError(f"to: expected three finite numbers X Y THETA, got {to!r}")
    if hold_cycles < 0:
        raise ParameterError(f"hold-cycles: must not be negative, got {hold_cycles}")
    window = window or Window()
    model = _plant_problem(params, frequency, 2.0, max_amplitude)
    dmap = DriveMap.calibrate(model, frequency=frequency, max_amplitude=max_amplitude)
    controller = CycleController(model.parameters, dmap, window=window)

    def stop(k: int, errors: np.ndarray) -> bool:
        start = _settled_from(errors, window)
        return start is not None and k - start >= hold_cycles

    ds = run_closed_loop(
        params,
        lambda k: goal,
        max_cycles,
        controller=controller,
        sensor=sensor,
        frequency=frequency,
        max_amplitude=max_amplitude,
        stop=stop,
    )
    ds.attrs["summary"] = json.dumps(loop_summary(ds, window, hold_cycles))
    return ds


def loop_summary(ds: xr.Dataset, window: Window, hold_cycles: int) -> dict:
    """Final true error, whether and when it settled, and the worst error while holding."""
    errors = ds.error.values
    start = _settled_from(errors, window)
    settled = start is not None and len(errors) - 1 - start >= hold_cycles
    hold = errors[start:] if start is not None else errors[-1:]
    final = errors[-1]
    return {
        "final_error": {
            "x_m": float(final[0]),
            "y_m": float(final[1]),
            "theta_rad": float(final[2]),
        },
        "settled": bool(settled),
        "settle_cycles": int(start) if start is not None else None,
        "hold_cycles": int(len(errors) - 1 - start) if start is not None else 0,
        "max_error_while_holding": {
            "x_m": float(np.abs(hold[:, 0]).max()),
            "y_m": float(np.abs(hold[:, 1]).max()),
            "theta_rad": float(np.abs(hold[:, 2]).max()),
        },
        "window": {"x_m": window.x, "y_m": window.y, "theta_rad": window.theta},
        "cycles_run": int(
            len(errors) - 1
        ),  # rows are the poses before each cycle and after the last
    }


def track_circle(
    params: Problem | StageParameters,
    radius: float,
    period: float,
    *,
    n_periods: float = 1.0,
    sensor: PositionSensor | None = None,
    frequency: float = 1e3,
    max_amplitude: float = 150.0,
) -> xr.Dataset:
    """Track a circle of ``radius`` [m] traversed in ``period`` [s], starting at the origin.

    The reference is ``x = R (1 - cos(2 pi t / P))``, ``y = R sin(2 pi t / P)``,
    ``theta = 0``; the controller gets the reference's per-cycle motion as feedforward.
    ``attrs["summary"]`` holds the RMS and peak tracking errors.
    """
    for name, v in (("radius", radius), ("period", period), ("n_periods", n_periods)):
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"{name}: must be positive and finite, got {v}")
    T = 1.0 / frequency
    n_cycles = int(round(n_periods * period / T))

    def ref(k: int) -> np.ndarray:
        ph = 2 * math.pi * k * T / period
        return np.array([radius * (1 - math.cos(ph)), radius * math.sin(ph), 0.0])

    model = _plant_problem(params, frequency, 2.0, max_amplitude)
    dmap = DriveMap.calibrate(model, frequency=frequency, max_amplitude=max_amplitude)
    controller = CycleController(model.parameters, dmap, deadband=1e-9)
    # The pose measured at the start of cycle k should reach ref(k + 1) by its end.
    ds = run_closed_loop(
        params,
        lambda k: ref(k + 1),
        n_cycles,
        controller=controller,
        sensor=sensor,
        frequency=frequency,
        max_amplitude=max_amplitude,
        feedforward=lambda k: ref(k + 1) - ref(k),
    )
    # Tracking error: the pose at the start of cycle k against the reference there (the
    # loop's own `error` is against the goal of the cycle, one step ahead).
    true = ds.true_pose.values
    refs = np.array([ref(k) for k in range(len(true))])
    err = true - refs
    radial = np.hypot(err[:, 0], err[:, 1])
    ds["target_pose"] = (("cycle", "axis"), refs)
    ds["error"] = (("cycle", "axis"), err, {"long_name": "true pose minus reference"})
    ds["tracking_error"] = ds["error"]
    ds.attrs["summary"] = json.dumps(
        {
            "radius_m": radius,
            "period_s": period,
            "cycles": int(len(true) - 1),
            "rms_error_m": float(np.sqrt(np.mean(radial**2))),
            "peak_error_m": float(radial.max()),
            "rms_error_after_first_5_cycles_m": float(np.sqrt(np.mean(radial[5:] ** 2)))
            if len(radial) > 5
            else float("nan"),
            "peak_theta_error_rad": float(np.abs(err[:, 2]).max()),
        }
    )
    return ds
