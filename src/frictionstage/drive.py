"""Drive signals: the voltages on the piezoelectric elements, one drive as one unit.

A drive (:class:`DriveSignal`) gives the voltage ``e[j, i](t)`` of element ``i`` (0-2) of
actuator ``j`` (0 to N-1).  Each kind of drive owns its compiled evaluation (a numba kernel that
gives the three voltages of one actuator at a time, see :class:`CompiledDrive`) and its
packed ``data`` vector (:meth:`DriveSignal.compiled`), its checks, its TOML form
(:meth:`DriveSignal.to_dict`, :func:`drive_from_mapping`) and its period.  The kinds, by
their registry name (:data:`DRIVES`):

``elliptical``  :class:`EllipticalDrive`: the directional elliptical drive of thesis
                equations 80-82 per actuator (direction, amplitude, ellipse ratio,
                frequency, phase).
``dc``          :class:`DCDrive`: the fine mode, tips pressed into contact by a DC voltage
                and moved slowly sideways.
``harmonic``    :class:`HarmonicDrive`: a Fourier series per element, any number of
                harmonics of each actuator's fundamental, plus an offset.
``samples``     :class:`SampledDrive`: a sampled periodic waveform (a CSV file with columns
                ``time_s`` and ``e_<element>_<actuator>``), interpolated by a periodic
                spline (quintic by default, C4; cubic on request, C2).

The first three are harmonic: their voltages are ``D + sum_k S_k sin(k w t) + C_k cos(k w
t)`` (:class:`HarmonicCoefficients`), for which the phases with no tip in contact have a
closed-form solution (:mod:`frictionstage.engine.freeflight`).  A sampled waveform is integrated
numerically throughout.

The contract, the kernels, the harmonic form and the registry are in
:mod:`frictionstage.drivebase`; this module re-exports them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from frictionstage.drivebase import (  # the contract and the registry, re-exported
    CAPABILITIES,
    DRIVES,
    QUASISTATIC,
    STEERABLE,
    CompiledDrive,
    DriveCoefficients,
    DriveSignal,
    HarmonicCoefficients,
    _angles,
    _array,
    _check_count,
    _check_fields,
    _is_number,
    _per_actuator,
    drive_from_mapping,
    evaluate_kernel,
    harmonic_voltages,
    register_drive,
    sampled_voltages,
    single_harmonic_voltages,
)
from frictionstage.driveflags import setting
from frictionstage.engine.jitcache import cached_njit
from frictionstage.kinematics import thesis_jacobian
from frictionstage.params import ParameterError, StageParameters, check_number

__all__ = [
    "DriveSignal",
    "CompiledDrive",
    "HarmonicCoefficients",
    "DriveCoefficients",
    "EllipticalDrive",
    "DCDrive",
    "HarmonicDrive",
    "SampledDrive",
    "DRIVES",
    "CAPABILITIES",
    "STEERABLE",
    "QUASISTATIC",
    "register_drive",
    "drive_from_mapping",
    "directions_for_twist",
    "harmonic_voltages",
    "single_harmonic_voltages",
    "sampled_voltages",
    "evaluate_kernel",
]


@cached_njit
def update_elliptical(th, amp, last, basis, ratio, cph, sph, dp, off, h_sin, h_cos):
    """Write an elliptical drive's coefficients for new directions and amplitudes in place
    (the fast path of :meth:`~frictionstage.stepping.Stepper.set_elliptical`).

    ``th`` are the directions [deg] (N) and ``amp`` the amplitudes [V] (N, or one for all);
    ``last`` (2, N) holds the directions and amplitudes of the previous call (NaN: none)
    and is updated; ``basis`` (3, 3) is :func:`_lateral_basis` stacked; ``ratio``,
    ``cph``, ``sph`` (N) are the ellipse ratios and the cosines and sines of the phases.
    The harmonic coefficients go into the packed data ``dp`` (from ``off``, as
    :func:`_hd_offset`) and into ``h_sin``, ``h_cos`` (N, 3, 1).  Returns -1 if a value is
    not finite or an amplitude is negative (nothing written), 0 if the values are the
    previous ones, else 1.  The arithmetic is that of :meth:`EllipticalDrive.compiled`,
    operation for operation.
    """  # pragma: no cover - compiled
    n = th.shape[0]
    one = amp.shape[0] == 1
    same = True
    for j in range(n):
        a = amp[0] if one else amp[j]
        if not (math.isfinite(th[j]) and math.isfinite(a)) or not a >= 0.0:
            return -1
        if th[j] != last[0, j] or a != last[1, j]:
            same = False
    if same:
        return 0
    for j in range(n):
        a = amp[0] if one else amp[j]
        rad = math.radians(th[j])
        cos_d = math.cos(rad)
        sin_d = math.sin(rad)
        for i in range(3):
            lateral = -ratio[j] * (cos_d * basis[0, i] + sin_d * basis[1, i])
            sa = a * (basis[2, i] * cph[j] - lateral * sph[j])
            ca = a * (basis[2, i] * sph[j] + lateral * cph[j])
            dp[off + 3 * n + 3 * j + i] = sa
            dp[off + 6 * n + 3 * j + i] = ca
            h_sin[j, i, 0] = sa
            h_cos[j, i, 0] = ca
        last[0, j] = th[j]
        last[1, j] = a
    return 1


def _lateral_basis(params: StageParameters) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``J0^-1`` applied to the unit tip motions x, y and z (element voltages per unit)."""
    jinv = np.linalg.inv(thesis_jacobian(params.element_positions(), params.tip_length))
    return jinv[:, 0], jinv[:, 1], jinv[:, 2]


@register_drive
@dataclass(frozen=True)
class EllipticalDrive(DriveSignal):
    """Directional elliptical drive of thesis equations 80-82, per actuator.

    The tip of actuator ``j`` is driven (quasi-statically) along the ellipse::

        p_tip(t) = N Cm A_j [ -a_r cos(theta_j) cos(phi), -a_r sin(theta_j) cos(phi), sin(phi) ]

    with ``phi = 2 pi f_j t + phase_j``, so that at the top of the ellipse the tip moves in
    the direction ``theta_j``.  The element voltages are ``A_j J0^-1 [...]`` with ``J0`` the
    tripod Jacobian at zero elongation; for the thesis's element layout (0, 120, 240 deg)
    they are exactly equations 80-82.

    Parameters
    ----------
    directions_deg : N floats
        Direction of each actuator's ellipse plane ``theta_j`` [deg] (one per actuator).
    amplitude : float or N floats
        Common-mode voltage amplitude ``A_j`` [V] (150 V in the thesis).
    ellipse_ratio : float or N floats
        Ratio of horizontal to vertical tip amplitude ``a_r`` [-] (2 in the thesis).
    frequency : float or N floats
        Drive frequency ``f_j`` [Hz] (1 kHz in the thesis).
    phase_deg : float or N floats
        Phase of each actuator's drive [deg] (0 in the thesis).
    """

    kind: ClassVar[str] = "elliptical"
    summary: ClassVar[str] = "directional elliptical drive, equations 80-82"
    capabilities: ClassVar[frozenset[str]] = frozenset({STEERABLE})

    directions_deg: tuple[float, ...] = setting(
        unit="deg", doc="ellipse-plane direction of each actuator", flag="directions",
        per_actuator=True,
    )  # fmt: skip
    amplitude: float | tuple[float, ...] = setting(
        150.0, unit="V", doc="voltage amplitude", flag="amplitude"
    )
    ellipse_ratio: float | tuple[float, ...] = setting(
        2.0, unit="", doc="horizontal/vertical tip amplitude ratio", flag="ellipse-ratio",
        metavar="R",
    )  # fmt: skip
    frequency: float | tuple[float, ...] = setting(
        1e3, unit="Hz", doc="frequency", flag="frequency"
    )
    phase_deg: float | tuple[float, ...] = setting(
        0.0, unit="deg", doc="phase of every actuator", flag="phase"
    )
    _checked: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        directions = _angles("directions", self.directions_deg)
        object.__setattr__(self, "directions_deg", directions)
        n = len(directions)
        self._checked["amplitude"] = _per_actuator(
            "amplitude", self.amplitude, n, rule="nonnegative"
        )
        self._checked["ellipse_ratio"] = _per_actuator(
            "ellipse_ratio", self.ellipse_ratio, n, rule="nonnegative"
        )
        self._checked["frequency"] = _per_actuator("frequency", self.frequency, n, rule="positive")
        self._checked["phase_deg"] = _per_actuator("phase_deg", self.phase_deg, n, rule="finite")

    @property
    def n_actuators(self) -> int:
        return len(self.directions_deg)

    @property
    def amplitudes(self) -> tuple[float, ...]:
        """Per-actuator amplitude [V]."""
        return self._checked["amplitude"]

    @property
    def ellipse_ratios(self) -> tuple[float, ...]:
        """Per-actuator ellipse ratio [-]."""
        return self._checked["ellipse_ratio"]

    @property
    def frequencies(self) -> tuple[float, ...]:
        """Per-actuator frequency [Hz]."""
        return self._checked["frequency"]

    @property
    def phases_deg(self) -> tuple[float, ...]:
        """Per-actuator phase [deg]."""
        return self._checked["phase_deg"]

    @property
    def period(self) -> float:
        return 1.0 / min(self.frequencies)

    def at_rest(self) -> EllipticalDrive:
        """The drive at zero amplitude (every element voltage zero)."""
        return dataclasses.replace(self, amplitude=0.0)

    def steered(
        self, directions_deg: Sequence[float], amplitudes: float | Sequence[float]
    ) -> EllipticalDrive:
        """The same drive with these ellipse directions [deg] and amplitudes [V]."""
        return dataclasses.replace(self, directions_deg=tuple(directions_deg), amplitude=amplitudes)

    def compiled(self, params: StageParameters) -> CompiledDrive:
        _check_count(self, params)
        ex, ey, ez = _lateral_basis(params)
        n = self.n_actuators
        amp = np.asarray(self.amplitudes)[:, None]
        ratio = np.asarray(self.ellipse_ratios)[:, None]
        th = np.radians(np.asarray(self.directions_deg))[:, None]
        ph = np.radians(np.asarray(self.phases_deg))[:, None]
        common = np.broadcast_to(ez, (n, 3))  # multiplies sin(phi)
        lateral = -ratio * (np.cos(th) * ex + np.sin(th) * ey)  # multiplies cos(phi)
        sin_a = amp * (common * np.cos(ph) - lateral * np.sin(ph))
        cos_a = amp * (common * np.sin(ph) + lateral * np.cos(ph))
        w = 2.0 * math.pi * np.asarray(self.frequencies)
        return HarmonicCoefficients(np.zeros((n, 3)), sin_a, cos_a, w).compiled()

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "directions_deg": list(self.directions_deg),
            "amplitude": _compact(self.amplitudes),
            "ellipse_ratio": _compact(self.ellipse_ratios),
            "frequency": _compact(self.frequencies),
            "phase_deg": _compact(self.phases_deg),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: Path | None = None) -> EllipticalDrive:
        kw = _check_fields(
            cls, data, ("directions_deg", "amplitude", "ellipse_ratio", "frequency", "phase_deg")
        )
        if "directions_deg" not in kw:
            raise ParameterError("directions_deg: missing (one angle per actuator)")
        return cls(**kw)


def _compact(values: tuple[float, ...]) -> float | list[float]:
    """One number where all actuators share it, else the list."""
    return values[0] if len(set(values)) == 1 else list(values)


def directions_for_twist(
    params: StageParameters, vx: float, vy: float, omega: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Ellipse directions that push the stage with the twist ``(vx, vy, omega)``.

    Each actuator is steered along the stage velocity at its own position,
    ``(vx - b_j omega, vy + a_j omega)`` (equations 58-59).

    Returns
    -------
    directions_deg : N floats
        Directions in [0, 360) [deg].
    relative_speed : N floats
        Speed demanded at each actuator divided by the largest (0..1): a natural choice of
        relative amplitude.
    """
    values = tuple(
        check_number(name, v)
        for name, v in zip(("vx", "vy", "omega"), (vx, vy, omega), strict=True)
    )
    vx, vy, omega = values
    pos = params.actuator_positions()
    v = np.column_stack([vx - pos[:, 1] * omega, vy + pos[:, 0] * omega])
    speed = np.hypot(v[:, 0], v[:, 1])
    if not speed.max() > 0:
        raise ParameterError("twist: zero twist has no direction")
    ang = np.degrees(np.arctan2(v[:, 1], v[:, 0])) % 360.0
    ang = np.where(np.isclose(ang, 360.0), 0.0, ang)
    return tuple(float(a) for a in ang), tuple(float(s) for s in speed / speed.max())


@register_drive
@dataclass(frozen=True)
class DCDrive(DriveSignal):
    """Fine (DC) drive: tips pressed into contact by a DC elongation, moved laterally, slowly.

    The fine mode of commercial ultrasonic stages.  Every element of actuator ``j`` gets
    the common DC voltage ``press_voltage`` (the tip rises by ``N Cm press_voltage`` and
    presses into the stage once that exceeds the gap) plus a slow lateral sinusoid that
    moves the tip (quasi-statically) by ``N Cm lateral_amplitude sin(2 pi f t)`` along
    ``theta_j``::

        e_j(t) = press_voltage J0^-1 (0, 0, 1) + lateral_amplitude J0^-1 (cos, sin, 0)(theta_j)
                 * sin(2 pi f t)

    With a sticking friction law the stage follows the tips with the piezo's own
    resolution; with the thesis's law it slides.

    Parameters
    ----------
    directions_deg : N floats
        Direction of each tip's lateral motion [deg].
    press_voltage : float
        Common DC voltage [V].
    lateral_amplitude : float or N floats
        Voltage amplitude of the lateral motion [V].
    frequency : float
        Frequency of the lateral motion [Hz] (slow: well below the element resonance).
    """

    kind: ClassVar[str] = "dc"
    summary: ClassVar[str] = "fine mode: tips pressed by a DC voltage, moved slowly sideways"
    capabilities: ClassVar[frozenset[str]] = frozenset({QUASISTATIC})

    directions_deg: tuple[float, ...] = setting(
        unit="deg", doc="direction of each tip's lateral motion", flag="directions",
        per_actuator=True,
    )  # fmt: skip
    press_voltage: float = setting(
        100.0, unit="V", doc="common DC voltage pressing the tips up", flag="press-voltage"
    )
    lateral_amplitude: float | tuple[float, ...] = setting(
        10.0, unit="V", doc="voltage amplitude of the lateral tip motion", flag="lateral-amplitude"
    )
    frequency: float = setting(
        10.0, unit="Hz", doc="frequency of the lateral motion", flag="frequency"
    )
    _checked: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        directions = _angles("directions", self.directions_deg)
        object.__setattr__(self, "directions_deg", directions)
        object.__setattr__(
            self, "press_voltage", check_number("press_voltage", self.press_voltage, "finite")
        )
        object.__setattr__(self, "frequency", check_number("frequency", self.frequency, "positive"))
        self._checked["lateral_amplitude"] = _per_actuator(
            "lateral_amplitude", self.lateral_amplitude, len(directions), rule="nonnegative"
        )

    @property
    def n_actuators(self) -> int:
        return len(self.directions_deg)

    @property
    def period(self) -> float:
        return 1.0 / float(self.frequency)

    def at_rest(self) -> DCDrive:
        """The drive with no press voltage and no lateral motion."""
        return dataclasses.replace(self, press_voltage=0.0, lateral_amplitude=0.0)

    def tip_displacement(self, params: StageParameters, t: np.ndarray | float) -> np.ndarray:
        """Quasi-static lateral tip displacement ``(..., N actuators, 2)`` [m] at times t."""
        amp = np.asarray(self._checked["lateral_amplitude"])
        th = np.radians(np.asarray(self.directions_deg))
        s = np.sin(2 * math.pi * self.frequency * np.asarray(t, dtype=float))[..., None]
        scale = params.transformer_modulus * params.element_compliance * amp
        return np.stack([scale * np.cos(th) * s, scale * np.sin(th) * s], axis=-1)

    def compiled(self, params: StageParameters) -> CompiledDrive:
        _check_count(self, params)
        ex, ey, ez = _lateral_basis(params)
        n = self.n_actuators
        amp = np.asarray(self._checked["lateral_amplitude"])[:, None]
        th = np.radians(np.asarray(self.directions_deg))[:, None]
        sin_a = amp * (np.cos(th) * ex + np.sin(th) * ey)
        offset = np.broadcast_to(self.press_voltage * ez, (n, 3))
        w = np.full(n, 2.0 * math.pi * self.frequency)
        return HarmonicCoefficients(offset, sin_a, np.zeros((n, 3)), w).compiled()

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "directions_deg": list(self.directions_deg),
            "press_voltage": self.press_voltage,
            "lateral_amplitude": _compact(self._checked["lateral_amplitude"]),
            "frequency": self.frequency,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: Path | None = None) -> DCDrive:
        kw = _check_fields(
            cls, data, ("directions_deg", "press_voltage", "lateral_amplitude", "frequency")
        )
        if "directions_deg" not in kw:
            raise ParameterError("directions_deg: missing (one angle per actuator)")
        return cls(**kw)


@register_drive
@dataclass(frozen=True, eq=False)
class HarmonicDrive(DriveSignal):
    """A Fourier series per element: ``e[j, i](t) = offsets[j][i] + sum_k sin_amplitudes[j][i]
    [k] sin((k + 1) w_j t) + cos_amplitudes[j][i][k] cos((k + 1) w_j t)`` [V].

    Any number of harmonics ``H`` of each actuator's fundamental ``f_j``.  The phases with no
    tip in contact are still solved in closed form.

    Parameters
    ----------
    sin_amplitudes : nested lists, shape (N, 3, H)
        Sine amplitudes [V] of harmonics 1..H of each element.
    cos_amplitudes : nested lists, shape (N, 3, H), optional
        Cosine amplitudes [V] (default zero).
    offsets : nested lists, shape (N, 3), optional
        Constant voltages [V] (default zero).
    frequency : float or N floats
        Fundamental frequency ``f_j`` [Hz] of each actuator.
    """

    kind: ClassVar[str] = "harmonic"
    summary: ClassVar[str] = "a Fourier series per element, any number of harmonics"

    sin_amplitudes: Any
    cos_amplitudes: Any = None
    offsets: Any = None
    frequency: float | tuple[float, ...] = setting(
        1e3, unit="Hz", doc="fundamental frequency", flag="frequency"
    )
    _coeffs: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        sa = _array("sin_amplitudes", self.sin_amplitudes, 3)
        n, three, nh = sa.shape
        if three != 3 or nh < 1 or n < 1:
            raise ParameterError(
                f"sin_amplitudes: expected shape (actuators, 3 elements, harmonics), got {sa.shape}"
            )
        ca = (
            np.zeros_like(sa)
            if self.cos_amplitudes is None
            else _array("cos_amplitudes", self.cos_amplitudes, 3)
        )
        if ca.shape != sa.shape:
            raise ParameterError(f"cos_amplitudes: expected shape {sa.shape}, got {ca.shape}")
        off = np.zeros((n, 3)) if self.offsets is None else _array("offsets", self.offsets, 2)
        if off.shape != (n, 3):
            raise ParameterError(f"offsets: expected shape {(n, 3)}, got {off.shape}")
        f = _per_actuator("frequency", self.frequency, n, rule="positive")
        coeffs = HarmonicCoefficients(off, sa, ca, 2 * math.pi * np.asarray(f))
        self._coeffs["value"] = coeffs
        self._coeffs["frequency"] = f
        # the fields as read-only values (the lists given could be changed behind the checks)
        object.__setattr__(self, "sin_amplitudes", coeffs.sin_amplitude)
        object.__setattr__(self, "cos_amplitudes", coeffs.cos_amplitude)
        object.__setattr__(self, "offsets", coeffs.offset)
        if not _is_number(self.frequency):
            object.__setattr__(self, "frequency", f)

    @property
    def n_actuators(self) -> int:
        return self._coeffs["value"].n_actuators

    def at_rest(self) -> HarmonicDrive:
        """The drive with every coefficient zero."""
        zero = np.zeros_like(self.sin_amplitudes)
        return dataclasses.replace(self, sin_amplitudes=zero, cos_amplitudes=zero,
                                   offsets=np.zeros_like(self.offsets))  # fmt: skip

    @property
    def n_harmonics(self) -> int:
        return self._coeffs["value"].n_harmonics

    @property
    def period(self) -> float:
        return 1.0 / min(self._coeffs["frequency"])

    def compiled(self, params: StageParameters) -> CompiledDrive:
        _check_count(self, params)
        return self._coeffs["value"].compiled()

    def to_dict(self) -> dict[str, Any]:
        c = self._coeffs["value"]
        return {
            "kind": self.kind,
            "frequency": _compact(self._coeffs["frequency"]),
            "offsets": c.offset.tolist(),
            "sin_amplitudes": c.sin_amplitude.tolist(),
            "cos_amplitudes": c.cos_amplitude.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: Path | None = None) -> HarmonicDrive:
        kw = _check_fields(cls, data, ("sin_amplitudes", "cos_amplitudes", "offsets", "frequency"))
        if "sin_amplitudes" not in kw:
            raise ParameterError("sin_amplitudes: missing")
        return cls(**kw)

    def __repr__(self) -> str:
        return (
            f"HarmonicDrive(actuators={self.n_actuators}, harmonics={self.n_harmonics}, "
            f"frequency={self.frequency!r})"
        )


# the sampled drive registers itself as "samples" (its module imports only the contract)
from frictionstage.sampleddrive import SampledDrive  # noqa: E402
