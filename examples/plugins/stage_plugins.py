"""A plugin: a friction law and a drive defined outside the package, named in data.

A problem file names this module (``plugins = ["stage_plugins.py"]``, relative to the
file), and then ``friction = "stribeck"`` and ``[drive] kind = "ramped"`` work everywhere a
built-in law or drive does: ``frictionstage simulate --params``, the ``problem.toml`` that
run writes, studies on any scheduler, ``move`` (the law as the plant) and the stepping
interface.  It also registers a study output, ``peak_speed_m_s``.

- ``stribeck``: Coulomb friction that falls from a static to a kinetic level with slip
  (Stribeck), smoothed at zero slip like the ``regularized`` law::

      f = Fz (mu_k + (mu_s - mu_k) exp(-(|dv| / v_s)^2)) dv / sqrt(|dv|^2 + v_reg^2) + Rv dv

  With ``mu_s = mu_k`` it is the ``regularized`` law.
- ``ramped``: the thesis's elliptical drive (equations 80-82) with its amplitude ramped up
  linearly over ``ramp_time`` from t = 0: a soft start.  After the ramp it is the elliptical
  drive; it has no harmonic form, so free flight is integrated.

Run ``frictionstage simulate --params examples/plugins/problem.toml --out OUT``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numba import njit

from frictionstage import FrictionLaw, LawKernels, register_friction_law
from frictionstage.drive import (
    CompiledDrive,
    DriveSignal,
    EllipticalDrive,
    register_drive,
    single_harmonic_voltages,
)
from frictionstage.driveflags import setting
from frictionstage.params import ParameterError, StageParameters, check_number
from frictionstage.study import register_output

ST_MU_K, ST_MU_S, ST_V_S, ST_RV, ST_VREG = range(5)  # the law's packed parameters


def _p(default: float, unit: str, doc: str, rule: str = "nonnegative") -> Any:
    return field(default=default, metadata={"unit": unit, "doc": doc, "rule": rule})


@njit
def stribeck_force(fp, dvx, dvy, fz, fz_rate, y, iz, out):  # pragma: no cover - compiled
    speed = math.hypot(dvx, dvy)
    rv = fp[ST_RV]
    fx = rv * dvx
    fy = rv * dvy
    scale = math.hypot(speed, fp[ST_VREG])
    if scale > 0.0:
        ratio = speed / fp[ST_V_S]
        mu = fp[ST_MU_K] + (fp[ST_MU_S] - fp[ST_MU_K]) * math.exp(-ratio * ratio)
        fx += mu * fz * dvx / scale
        fy += mu * fz * dvy / scale
    return fx, fy, 0.0, rv * speed * speed


@register_friction_law
@dataclass(frozen=True)
class StribeckFriction(FrictionLaw):
    """Stribeck friction, smoothed at zero slip (a plugin law).

    Parameters
    ----------
    mu_k : float
        Kinetic (sliding) coefficient [-].
    mu_s : float
        Static coefficient [-] (the level at zero slip).
    v_s : float
        Stribeck velocity [m/s].
    Rv : float
        Viscous resistance [kg/s].
    v_reg : float
        Regularization velocity [m/s].
    """

    name: ClassVar[str] = "stribeck"
    summary: ClassVar[str] = "Stribeck: mu falls from mu_s to mu_k with slip, smoothed by v_reg"

    mu_k: float = _p(0.2, "1", "kinetic friction coefficient")
    mu_s: float = _p(0.25, "1", "static friction coefficient")
    v_s: float = _p(0.05, "m/s", "Stribeck velocity", "positive")
    Rv: float = _p(10.0, "kg/s", "viscous friction resistance")
    v_reg: float = _p(1e-6, "m/s", "regularization velocity", "positive")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mu_s < self.mu_k:
            raise ParameterError(f"mu_s: must be >= mu_k ({self.mu_k}), got {self.mu_s}")

    @classmethod
    def kernels(cls) -> LawKernels:
        return LawKernels(stribeck_force)

    def packed(self) -> np.ndarray:
        return np.array([self.mu_k, self.mu_s, self.v_s, self.Rv, self.v_reg])

    @classmethod
    def stage_defaults(cls, stage: StageParameters) -> dict[str, float]:
        return {"mu_k": stage.friction_coefficient, "Rv": stage.viscous_friction}


@njit
def ramped_voltages(t, dp, j, c0, c1, c2):  # pragma: no cover - compiled
    """``min(t / ramp_time, 1)`` times the elliptical drive's voltages; ``dp[0]`` is the
    ramp time, the rest the elliptical drive's data."""
    e1, e2, e3, c0, c1, c2 = single_harmonic_voltages(t, dp[1:], j, c0, c1, c2)
    ramp = dp[0]
    scale = 1.0 if t >= ramp else max(t, 0.0) / ramp
    return scale * e1, scale * e2, scale * e3, c0, c1, c2


@register_drive
@dataclass(frozen=True)
class RampedDrive(DriveSignal):
    """The elliptical drive with its amplitude ramped up over ``ramp_time`` (a plugin drive).

    Parameters
    ----------
    directions_deg : N floats
        Ellipse-plane direction of each actuator [deg].
    amplitude : float
        Amplitude after the ramp [V].
    frequency : float
        Drive frequency [Hz].
    ramp_time : float
        Duration of the linear ramp from 0 [s].
    """

    kind: ClassVar[str] = "ramped"
    summary: ClassVar[str] = "the elliptical drive, its amplitude ramped up from t = 0"

    # each setting with its unit and meaning; a flag makes it a command-line flag of
    # ``simulate --drive ramped`` (the help is made from these)
    directions_deg: tuple[float, ...] = setting(
        unit="deg", doc="ellipse-plane direction of each actuator", flag="directions",
        per_actuator=True,
    )  # fmt: skip
    amplitude: float = setting(150.0, unit="V", doc="amplitude after the ramp", flag="amplitude")
    frequency: float = setting(1e3, unit="Hz", doc="frequency", flag="frequency")
    ramp_time: float = setting(1e-3, unit="s", doc="duration of the ramp", flag="ramp-time")

    def __post_init__(self) -> None:
        object.__setattr__(self, "directions_deg", tuple(self.directions_deg))
        check_number("ramp_time", self.ramp_time, "positive")
        self.elliptical()  # checks the rest, naming the field

    def elliptical(self) -> EllipticalDrive:
        """The drive after the ramp."""
        return EllipticalDrive(
            self.directions_deg, amplitude=self.amplitude, frequency=self.frequency
        )

    @property
    def n_actuators(self) -> int:
        return len(self.directions_deg)

    @property
    def period(self) -> float:
        return 1.0 / self.frequency

    def compiled(self, params: StageParameters) -> CompiledDrive:
        inner = self.elliptical().compiled(params)
        data = np.concatenate(([self.ramp_time], inner.data))
        return CompiledDrive(ramped_voltages, data, None)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "directions_deg": list(self.directions_deg),
            "amplitude": self.amplitude,
            "frequency": self.frequency,
            "ramp_time": self.ramp_time,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: Path | None = None) -> RampedDrive:
        fields = ("directions_deg", "amplitude", "frequency", "ramp_time")
        unknown = [k for k in data if k not in (*fields, "kind")]
        if unknown:
            raise ParameterError(f"{unknown[0]}: not a field of a 'ramped' drive")
        return cls(**{k: data[k] for k in fields if k in data})


@register_output("peak_speed_m_s", units="m/s", long_name="final stage speed |(vx, vy)|")
def peak_speed(case) -> float:
    """The stage's final speed [m/s] (a plugin output)."""
    return math.hypot(case.outputs["vx_m_s"], case.outputs["vy_m_s"])
