"""What a closed-loop run is set up from: the position sensor, the target window, the drive
the controller uses, the plant's and the model's problems, and the controller calibrated on
its model (see :mod:`~frictionstage.control.closedloop`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.control.controller import PoseController
from frictionstage.control.reduced import identify
from frictionstage.drive import STEERABLE, EllipticalDrive
from frictionstage.params import PRESET_DRIVES, ParameterError, StageParameters, check_number
from frictionstage.problem import Problem

__all__ = ["LoopSettings", "PositionSensor", "Window", "loop_problems", "make_controller"]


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
    """Target window on the true pose: ``|error|`` within these bounds [m, m, rad]."""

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
