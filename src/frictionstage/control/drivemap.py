"""The drive map: per-cycle step of the stage against drive amplitude, from the full model.

Below the threshold amplitude the tip never reaches the gap (no contact, no motion); just
above it the contact is brief and the step arbitrarily small.  The threshold is exact: in
free flight the tip height is a linear response, ``za = N A / |km - Ma w^2 + i ba w|`` in
steady state (the lateral part of the elliptical drive does not move the tip height).

The map is identified by simulating the thesis model in steady state at a grid of
amplitudes (all three actuators pushing the same direction: a pure translation), plus the
ratio ``rotation_factor`` of the rotational step (at the actuator radius) to the
translational one.  It is cached in memory and on disk.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.params import ParameterError, StageParameters

__all__ = ["DriveMap", "threshold_amplitude"]

_VERSION = 3


def threshold_amplitude(params: StageParameters, frequency: float) -> float:
    """Smallest amplitude [V] at which the steady tip oscillation reaches the gap."""
    w = 2 * math.pi * frequency
    den = complex(
        params.element_stiffness - params.element_mass * w * w, params.element_damping * w
    )
    return params.gap * abs(den) / params.transformer_modulus


@dataclass(frozen=True)
class DriveMap:
    """Per-cycle step [m] at the actuators against amplitude [V] (monotone).

    Attributes
    ----------
    amplitudes : tuple of float
        Calibration amplitudes [V], the first the threshold.
    steps : tuple of float
        Per-cycle translation of the stage at those amplitudes [m].
    rotation_factor : float
        Rotational step at the actuator radius over the translational step [-].
    frequency : float
        Drive frequency [Hz].
    """

    amplitudes: tuple[float, ...]
    steps: tuple[float, ...]
    rotation_factor: float
    frequency: float
    ellipse_ratio: float

    @property
    def threshold(self) -> float:
        """Threshold amplitude [V]."""
        return self.amplitudes[0]

    @property
    def max_step(self) -> float:
        """Largest per-cycle step [m]."""
        return self.steps[-1]

    @property
    def period(self) -> float:
        """Drive period [s]."""
        return 1.0 / self.frequency

    @property
    def max_amplitude(self) -> float:
        return self.amplitudes[-1]

    def step(self, amplitude: float) -> float:
        """Per-cycle step [m] at an amplitude [V]."""
        if amplitude <= self.threshold:
            return 0.0
        return float(np.interp(amplitude, self.amplitudes, self.steps))

    def amplitude_for_step(self, step: float) -> float:
        """The amplitude [V] that gives a per-cycle step [m] (the inverse map)."""
        if step <= 0:
            return 0.0
        a = np.asarray(self.amplitudes)
        s = np.asarray(self.steps)
        if step >= s[-1]:
            return float(a[-1])
        if step < s[1]:
            # Near the threshold the step grows as a power of (A - A_th).
            p = math.log(s[2] / s[1]) / math.log((a[2] - a[0]) / (a[1] - a[0]))
            return float(a[0] + (a[1] - a[0]) * (step / s[1]) ** (1.0 / p))
        return float(np.interp(step, s, a))

    def describe(self) -> dict:
        return {
            "threshold_V": self.threshold,
            "max_step_m": self.max_step,
            "rotation_factor": self.rotation_factor,
            "frequency_Hz": self.frequency,
            "points": len(self.amplitudes),
        }

    @classmethod
    def calibrate(
        cls,
        params: StageParameters | Any,
        *,
        frequency: float | None = None,
        ellipse_ratio: float | None = None,
        max_amplitude: float = 150.0,
        points: int = 24,
        cache: bool = True,
    ) -> DriveMap:
        """Identify the map from the full model (cached in memory and on disk).

        Parameters
        ----------
        params : Problem or StageParameters
            The model to calibrate on (a problem carries its model options; its drive's
            frequency and ellipse ratio are the defaults of the next two).
        frequency : float, optional
            Drive frequency [Hz] (default: the problem's drive, else 1 kHz).
        ellipse_ratio : float, optional
            Ellipse ratio [-] (default: the problem's drive, else 2).
        max_amplitude : float
            Largest amplitude [V].
        points : int
            Calibration amplitudes above the threshold.
        """
        from frictionstage.drive import STEERABLE
        from frictionstage.problem import Problem

        if isinstance(params, Problem):
            problem = params
        elif isinstance(params, StageParameters):
            problem = Problem(parameters=params)
        else:
            raise ParameterError(
                f"params: expected a Problem or StageParameters, got {type(params).__name__}"
            )
        drive = problem.drive
        steerable = drive.supports(STEERABLE)
        if frequency is None:
            frequency = min(drive.frequencies) if steerable else 1e3
        if ellipse_ratio is None:
            ellipse_ratio = drive.ellipse_ratios[0] if steerable else 2.0
        if not (math.isfinite(max_amplitude) and max_amplitude > 0):
            raise ParameterError(f"max_amplitude: must be positive, got {max_amplitude}")
        if not (math.isfinite(frequency) and frequency > 0):
            raise ParameterError(f"frequency: must be positive, got {frequency}")
        p = problem.parameters
        if problem.model.normal_contact == "preload":
            raise ParameterError(
                "model: the drive map needs a contact threshold, and the tips of a preloaded "
                "stage (normal_contact = 'preload') always touch; the closed loop identifies "
                "a reduced model instead (frictionstage.control.reduced.identify)"
            )
        if threshold_amplitude(p, frequency) >= max_amplitude:
            raise ParameterError(
                f"max_amplitude: {max_amplitude} V does not reach the gap; the threshold is "
                f"{threshold_amplitude(p, frequency):.4g} V"
            )
        if not cache:
            return _identify(problem, frequency, ellipse_ratio, max_amplitude, points)
        return _cached(
            problem, float(frequency), float(ellipse_ratio), float(max_amplitude), int(points)
        )


def _cache_file(key: str) -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "frictionstage"
    return base / f"drivemap-{key}.json"


@functools.lru_cache(maxsize=32)
def _cached(problem, frequency, ellipse_ratio, max_amplitude, points) -> DriveMap:
    blob = json.dumps(
        [
            _VERSION,
            problem.parameters.to_dict(),
            problem.model.to_dict(),
            problem.solver.to_dict(),
            frequency,
            ellipse_ratio,
            max_amplitude,
            points,
        ],
        sort_keys=True,
        default=str,
    )
    key = hashlib.sha256(blob.encode()).hexdigest()[:20]
    path = _cache_file(key)
    try:
        data = json.loads(path.read_text())
        return DriveMap(
            tuple(data["amplitudes"]),
            tuple(data["steps"]),
            data["rotation_factor"],
            frequency,
            ellipse_ratio,
        )
    except (OSError, ValueError, KeyError):
        pass
    dmap = _identify(problem, frequency, ellipse_ratio, max_amplitude, points)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(
            json.dumps(
                {
                    "amplitudes": dmap.amplitudes,
                    "steps": dmap.steps,
                    "rotation_factor": dmap.rotation_factor,
                }
            )
        )
        tmp.replace(path)
    except OSError:
        pass  # a read-only home only costs a recalibration
    return dmap


def _steady_step(problem, directions, amplitude, frequency, ellipse_ratio, cycles=6):
    """The pose change over the last of ``cycles`` drive cycles from rest."""
    from frictionstage.drive import EllipticalDrive
    from frictionstage.stepping import Stepper

    drive = EllipticalDrive(
        tuple(directions), amplitude=amplitude, frequency=frequency, ellipse_ratio=ellipse_ratio
    )
    plant = Stepper(problem.replace(drive=drive))
    plant.advance_cycles(cycles - 1)
    before = plant.pose
    plant.advance_cycles(1)
    return plant.pose - before


def _identify(problem, frequency, ellipse_ratio, max_amplitude, points) -> DriveMap:
    params = problem.parameters
    n = params.n_actuators
    a_th = threshold_amplitude(params, frequency)
    u = np.linspace(0.0, 1.0, points + 1)[1:]
    amps = a_th + (max_amplitude - a_th) * u**2
    steps = [0.0]
    for a in amps:
        d = _steady_step(problem, (0.0,) * n, float(a), frequency, ellipse_ratio)
        steps.append(float(d[0]))
    steps = np.maximum.accumulate(np.asarray(steps))
    # tangential at each actuator: its angle on the circle plus 90 deg
    tangential = tuple((a + 90.0) % 360.0 for a in params.actuator_angles_deg)
    rot = _steady_step(problem, tangential, float(max_amplitude), frequency, ellipse_ratio)
    radius = float(np.mean(params.radii))
    kappa = float(rot[2] * radius / steps[-1])
    return DriveMap(
        tuple([a_th, *amps.tolist()]), tuple(steps.tolist()), kappa, frequency, ellipse_ratio
    )
