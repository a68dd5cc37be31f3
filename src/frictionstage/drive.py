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
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
import os
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numba import njit

from frictionstage.driveflags import DriveFlag, flags_by_name, setting
from frictionstage.engine.jitcache import cached_njit
from frictionstage.engine.layout import MAX_ACTUATORS, MIN_ACTUATORS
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

# ------------------------------------------------------------------ packed data of a harmonic
# drive: [N, H, w (N), D (3N), S (3NH), C (3NH)], element i of actuator j at 3 j + i, its
# harmonic k (0-based: frequency (k + 1) w_j) at (3 j + i) H + k.
HD_N = 0
HD_H = 1
HD_W = 2


def _hd_offset(n: int) -> int:
    """Offset of the offsets D in a harmonic drive's data (after N, H and the w_j)."""
    return HD_W + n


# ------------------------------------------------------------------ packed data of a sampled
# drive: [N, M, period, ncoef, uniform, breakpoints (M + 1), coefficients (3N x M x ncoef)],
# channel (j, i) at 3 j + i, segment m, the local power basis in (t - t_m) with the highest
# power first (scipy's PPoly layout).
SD_N = 0
SD_M = 1
SD_PERIOD = 2
SD_NCOEF = 3
SD_UNIFORM = 4
SD_BREAKS = 5


@cached_njit
def harmonic_voltages(t, dp, j, c0, c1, c2):  # pragma: no cover - compiled
    """Voltages ``(e_1j, e_2j, e_3j)`` of actuator ``j`` of a harmonic drive at time ``t``
    [s] (data as :data:`HD_N`).

    The carry ``(c0, c1, c2)`` is ``(w, sin(w t), cos(w t))`` of the previous actuator of
    the same evaluation (NaN first), so that actuators on one frequency share the sine.
    """
    n = int(dp[HD_N])
    nh = int(dp[HD_H])
    w = dp[HD_W + j]
    if w == c0:
        s1 = c1
        co = c2
    else:
        s1 = math.sin(w * t)
        co = math.cos(w * t)
    off_d = HD_W + n
    off_s = off_d + 3 * n
    off_c = off_s + 3 * n * nh
    ch = 3 * j
    e1 = dp[off_d + ch]
    e2 = dp[off_d + ch + 1]
    e3 = dp[off_d + ch + 2]
    sk = s1
    ck = co
    for k in range(nh):
        e1 += dp[off_s + ch * nh + k] * sk + dp[off_c + ch * nh + k] * ck
        e2 += dp[off_s + (ch + 1) * nh + k] * sk + dp[off_c + (ch + 1) * nh + k] * ck
        e3 += dp[off_s + (ch + 2) * nh + k] * sk + dp[off_c + (ch + 2) * nh + k] * ck
        # sin and cos of the next harmonic by the angle-addition recurrence
        sk, ck = sk * co + ck * s1, ck * co - sk * s1
    return e1, e2, e3, w, s1, co


@njit
def single_harmonic_voltages(t, dp, j, c0, c1, c2):  # pragma: no cover - compiled
    """:func:`harmonic_voltages` for drives with one harmonic (elliptical, DC): the same
    data, no loop over harmonics."""
    n = int(dp[HD_N])
    w = dp[HD_W + j]
    if w == c0:
        s1 = c1
        co = c2
    else:
        s1 = math.sin(w * t)
        co = math.cos(w * t)
    off_d = HD_W + n + 3 * j
    off_s = off_d + 3 * n
    off_c = off_s + 3 * n
    e1 = dp[off_d] + dp[off_s] * s1 + dp[off_c] * co
    e2 = dp[off_d + 1] + dp[off_s + 1] * s1 + dp[off_c + 1] * co
    e3 = dp[off_d + 2] + dp[off_s + 2] * s1 + dp[off_c + 2] * co
    return e1, e2, e3, w, s1, co


@cached_njit
def sampled_voltages(t, dp, j, c0, c1, c2):  # pragma: no cover - compiled
    """Voltages ``(e_1j, e_2j, e_3j)`` of actuator ``j`` of a sampled periodic waveform at
    time ``t`` [s].  The carry is ``(t, segment, offset in it)`` of the previous actuator
    (NaN first), so the segment is found once per evaluation."""
    m = int(dp[SD_M])
    ncoef = int(dp[SD_NCOEF])
    off_c = SD_BREAKS + m + 1
    if c0 == t:
        seg = int(c1)
        x = c2
    else:
        period = dp[SD_PERIOD]
        tau = t - period * math.floor(t / period)
        t0 = dp[SD_BREAKS]
        if dp[SD_UNIFORM] != 0.0:
            seg = int((tau - t0) / (dp[SD_BREAKS + m] - t0) * m)
        else:
            lo = 0
            hi = m
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if dp[SD_BREAKS + mid] <= tau:
                    lo = mid
                else:
                    hi = mid
            seg = lo
        if seg < 0:
            seg = 0
        if seg > m - 1:
            seg = m - 1
        x = tau - dp[SD_BREAKS + seg]
    base = off_c + ((3 * j) * m + seg) * ncoef
    stride = m * ncoef
    e1 = 0.0
    e2 = 0.0
    e3 = 0.0
    for q in range(ncoef):
        e1 = e1 * x + dp[base + q]
        e2 = e2 * x + dp[base + stride + q]
        e3 = e3 * x + dp[base + 2 * stride + q]
    return e1, e2, e3, t, float(seg), x


def evaluate_kernel(kernel: Any, data: np.ndarray, t: float, n_actuators: int) -> np.ndarray:
    """A drive kernel's ``(N, 3)`` voltages at time ``t``, from Python."""
    out = np.empty((n_actuators, 3))
    c0, c1, c2 = math.nan, 0.0, 0.0
    for j in range(n_actuators):
        e1, e2, e3, c0, c1, c2 = kernel(float(t), data, j, c0, c1, c2)
        out[j] = (e1, e2, e3)
    return out


class CompiledDrive(NamedTuple):
    """What the compiled core needs of a drive.

    Attributes
    ----------
    kernel : numba function
        ``kernel(t, data, j, c0, c1, c2) -> (e1, e2, e3, c0, c1, c2)``: the voltages of the
        three elements of actuator ``j`` at time ``t``.  The three floats ``c`` are a carry
        between the actuators of one evaluation (NaN, 0, 0 for the first; then what the
        previous call returned), so that a kernel can share work between them.
    data : ndarray
        The drive's packed float64 data.
    harmonic : HarmonicCoefficients or None
        The harmonic form, where the drive has one (the free-flight phases are then solved
        in closed form).
    """

    kernel: Any
    data: np.ndarray
    harmonic: HarmonicCoefficients | None


@dataclass(frozen=True, eq=False)
class HarmonicCoefficients:
    """A harmonic drive's voltages, ``e[j, i](t) = D + sum_k S_k sin(k w_j t) + C_k cos(k w_j
    t)``, arrays indexed ``[actuator, element(, harmonic)]``.

    Attributes
    ----------
    offset : ndarray, shape (N, 3)
        ``D`` [V].
    sin_amplitude : ndarray, shape (N, 3, H)
        ``S_k`` [V] of harmonics ``k = 1..H``.
    cos_amplitude : ndarray, shape (N, 3, H)
        ``C_k`` [V].
    angular_frequency : ndarray, shape (N,)
        Fundamental ``w_j = 2 pi f_j`` [rad/s].
    """

    offset: np.ndarray
    sin_amplitude: np.ndarray
    cos_amplitude: np.ndarray
    angular_frequency: np.ndarray

    def __post_init__(self) -> None:
        off = np.array(self.offset, dtype=float)
        sa = np.array(self.sin_amplitude, dtype=float)
        ca = np.array(self.cos_amplitude, dtype=float)
        w = np.array(self.angular_frequency, dtype=float)
        if sa.ndim == 2:
            sa = sa[..., None]
        if ca.ndim == 2:
            ca = ca[..., None]
        n = w.shape[0] if w.ndim == 1 else -1
        if off.shape != (n, 3) or sa.shape[:2] != (n, 3) or ca.shape != sa.shape:
            raise ParameterError(
                f"drive: inconsistent harmonic coefficients (offset {off.shape}, sin "
                f"{sa.shape}, cos {ca.shape}, frequencies {w.shape})"
            )
        for name, arr in (("offset", off), ("sin_amplitude", sa), ("cos_amplitude", ca)):
            if not np.all(np.isfinite(arr)):
                raise ParameterError(f"{name}: must be finite")
            arr.setflags(write=False)
        if not (np.all(np.isfinite(w)) and np.all(w > 0)):
            raise ParameterError(f"frequency: must be positive and finite, got {w.tolist()}")
        w.setflags(write=False)
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "sin_amplitude", sa)
        object.__setattr__(self, "cos_amplitude", ca)
        object.__setattr__(self, "angular_frequency", w)

    @property
    def n_actuators(self) -> int:
        return int(self.angular_frequency.shape[0])

    @property
    def n_harmonics(self) -> int:
        return int(self.sin_amplitude.shape[2])

    def voltages(self, t: np.ndarray | float) -> np.ndarray:
        """Element voltages at times ``t`` [s]: shape ``t.shape + (N, 3)`` [V]."""
        t = np.asarray(t, dtype=float)[..., None, None, None]
        k = np.arange(1, self.n_harmonics + 1)
        phase = self.angular_frequency[:, None, None] * k * t  # (..., N, 1, H)
        out = self.offset + np.sum(
            self.sin_amplitude * np.sin(phase) + self.cos_amplitude * np.cos(phase), axis=-1
        )
        return out

    def packed(self) -> np.ndarray:
        """The packed data read by :func:`harmonic_voltages`."""
        n, nh = self.n_actuators, self.n_harmonics
        return np.concatenate(
            [
                [float(n), float(nh)],
                self.angular_frequency,
                self.offset.ravel(),
                self.sin_amplitude.reshape(3 * n, nh).ravel(),
                self.cos_amplitude.reshape(3 * n, nh).ravel(),
            ]
        )

    def compiled(self) -> CompiledDrive:
        kernel = single_harmonic_voltages if self.n_harmonics == 1 else harmonic_voltages
        return CompiledDrive(kernel, self.packed(), self)


def DriveCoefficients(  # noqa: N802 - the name of the older class it stands for
    sin_amplitude: Any, cos_amplitude: Any, offset: Any, angular_frequency: Any
) -> HarmonicCoefficients:
    """The sinusoid-plus-constant form of a drive in the older argument order: ``S``, ``C``
    (N, 3), ``D`` (N, 3), ``w`` (N,); a :class:`HarmonicCoefficients` with one harmonic.

    Deprecated: use ``HarmonicCoefficients(offset, sin_amplitude, cos_amplitude, w)``."""
    import warnings

    warnings.warn(
        "DriveCoefficients is deprecated: use HarmonicCoefficients(offset, sin_amplitude, "
        "cos_amplitude, angular_frequency)",
        DeprecationWarning,
        stacklevel=2,
    )
    return HarmonicCoefficients(offset, sin_amplitude, cos_amplitude, angular_frequency)


class DriveSignal(ABC):
    """Contract of a drive: the voltages of the ``3 N`` elements of ``N`` actuators.

    A drive is an immutable, validated value.  To add a kind of drive, subclass this (a
    frozen dataclass), set :attr:`kind`, implement :attr:`n_actuators`, :attr:`period`,
    :meth:`compiled` (a numba kernel and its packed data, and the harmonic form if there is
    one), :meth:`to_dict` and :meth:`from_dict`, and decorate it with
    :func:`register_drive`.

    What a drive can do besides giving voltages it declares in :attr:`capabilities` (see
    :data:`CAPABILITIES`); a tool that needs one asks :meth:`supports` or
    :meth:`require`, never the drive's class.
    """

    kind: ClassVar[str]
    summary: ClassVar[str] = ""
    #: The drive's capabilities (names in :data:`CAPABILITIES`).
    capabilities: ClassVar[frozenset[str]] = frozenset()

    def supports(self, capability: str) -> bool:
        """Whether the drive declares ``capability`` (a name in :data:`CAPABILITIES`)."""
        return capability in self.capabilities

    def require(self, capability: str, user: str) -> None:
        """Refuse, naming ``user`` (what needs it) and the drive, unless it supports
        ``capability``.

        Raises
        ------
        ParameterError
            If the drive does not declare ``capability``.
        """
        if capability not in self.capabilities:
            raise ParameterError(
                f"drive: {user} needs a drive that is {capability} ({CAPABILITIES[capability]}); "
                f"the problem's drive is {self.kind!r}"
            )

    def at_rest(self) -> DriveSignal:
        """The same drive with every element voltage zero (a schedule's rest segment).

        Raises
        ------
        ParameterError
            For a kind of drive that does not say how (the package's drives all do).
        """
        raise ParameterError(f"drive: the {self.kind!r} drive has no rest (at_rest)")

    @property
    @abstractmethod
    def n_actuators(self) -> int:
        """Number of actuators the drive is for."""

    @property
    @abstractmethod
    def period(self) -> float:
        """The drive period [s] (of the lowest actuator frequency)."""

    @abstractmethod
    def compiled(self, params: StageParameters) -> CompiledDrive:
        """The kernel, its data and the harmonic form for a stage with these parameters."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """The drive as a TOML-ready mapping with ``kind``."""

    @classmethod
    @abstractmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: Path | None = None) -> DriveSignal:
        """The drive from :meth:`to_dict`'s mapping (files relative to ``base_dir``)."""

    def coefficients(self, params: StageParameters) -> HarmonicCoefficients:
        """The harmonic form of the drive.

        Raises
        ------
        ParameterError
            If the drive has none (a sampled waveform).
        """
        harmonic = self.compiled(params).harmonic
        if harmonic is None:
            raise ParameterError(f"drive: a {self.kind!r} drive has no harmonic form")
        return harmonic

    def voltages(self, params: StageParameters, t: np.ndarray | float) -> np.ndarray:
        """Element voltages ``e[..., j, i]`` at times ``t`` [V]."""
        comp = self.compiled(params)
        if comp.harmonic is not None:
            return comp.harmonic.voltages(t)
        t = np.asarray(t, dtype=float)
        out = np.empty(t.shape + (self.n_actuators, 3))
        for idx in np.ndindex(t.shape):
            out[idx] = evaluate_kernel(comp.kernel, comp.data, float(t[idx]), self.n_actuators)
        return out

    def fastest_angular_frequency(self, params: StageParameters) -> float:
        """The highest angular frequency in the drive [rad/s] (sets the sampling of
        free-flight scans and the cost estimate)."""
        comp = self.compiled(params)
        if comp.harmonic is not None:
            h = comp.harmonic
            return float(np.max(h.angular_frequency) * h.n_harmonics)
        return 2.0 * math.pi / self.period


#: Steerable: an elliptical drive per actuator (thesis equations 80-82) whose ellipse
#: directions and amplitudes a controller sets.  Such a drive has ``directions_deg``,
#: ``amplitudes``, ``frequencies``, ``ellipse_ratios`` and ``phases_deg`` (one value per
#: actuator each) and ``steered(directions_deg, amplitudes)``, the same drive with those
#: directions and amplitudes; its voltages are those of an :class:`EllipticalDrive` with
#: these values.  The closed loop, the FMU's inputs, the voltage analysis and
#: ``Stepper.set_elliptical`` need it.
STEERABLE = "steerable"

#: Quasi-static: the tips stay pressed on the stage and move slowly, so that they sit at
#: (nearly) zero slip; it needs a friction law that holds there
#: (:attr:`frictionstage.friction.FrictionLaw.holds_at_zero_slip`).
QUASISTATIC = "quasistatic"

#: The capabilities a drive can declare, with what each means.
CAPABILITIES: dict[str, str] = {
    STEERABLE: "an elliptical drive per actuator whose directions and amplitudes can be set",
    QUASISTATIC: "the tips stay in contact and move slowly, at nearly zero slip",
}

_STEERABLE_MEMBERS = (
    "directions_deg", "amplitudes", "frequencies", "ellipse_ratios", "phases_deg", "steered"
)  # fmt: skip

DRIVES: dict[str, type[DriveSignal]] = {}
"""The registered drive kinds by name."""


def register_drive(cls: type[DriveSignal]) -> type[DriveSignal]:
    """Class decorator: add a :class:`DriveSignal` kind to :data:`DRIVES`.

    Raises
    ------
    ParameterError
        If the class does not implement the contract (a concrete, frozen dataclass
        subclass of :class:`DriveSignal` with a ``kind``) or its kind is taken by another
        class.
    """
    import inspect

    if not (isinstance(cls, type) and issubclass(cls, DriveSignal)):
        raise ParameterError(f"drive: {cls!r} is not a DriveSignal subclass")
    kind = getattr(cls, "kind", None)
    if not isinstance(kind, str) or not kind.isidentifier():
        raise ParameterError(f"drive: {cls.__name__} needs a kind (an identifier), got {kind!r}")
    params = getattr(cls, "__dataclass_params__", None)
    if not dataclasses.is_dataclass(cls) or params is None or not params.frozen:
        raise ParameterError(f"drive: {cls.__name__} must be a frozen dataclass")
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(cls.__abstractmethods__))
        raise ParameterError(f"drive: {cls.__name__} does not implement {missing}")
    unknown = sorted(set(cls.capabilities) - set(CAPABILITIES))
    if unknown:
        raise ParameterError(
            f"drive: {cls.__name__} declares unknown capabilities {unknown}; valid: "
            f"{', '.join(CAPABILITIES)}"
        )
    if STEERABLE in cls.capabilities:
        names = {f.name for f in dataclasses.fields(cls)}
        missing = [m for m in _STEERABLE_MEMBERS if m not in names and not hasattr(cls, m)]
        if missing:
            raise ParameterError(
                f"drive: {cls.__name__} is declared steerable but has no {', '.join(missing)}"
            )
    known = DRIVES.get(kind)
    if known is not None and known.__qualname__ != cls.__qualname__:
        raise ParameterError(f"drive: the kind {kind!r} is taken by {known.__name__}")
    try:  # its command-line flags agree with the other drives' of the same name
        flags_by_name({**DRIVES, kind: cls})
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    DRIVES[kind] = cls
    return cls


def drive_from_mapping(
    data: Mapping[str, Any], base_dir: Path | None = None, source: str = "drive"
) -> DriveSignal:
    """A drive from a mapping with ``kind`` (a TOML ``[drive]`` table).

    Raises
    ------
    ParameterError
        For an unknown kind (the message lists the valid ones), an unknown field or a bad
        value (the message names it).
    """
    if not isinstance(data, Mapping):
        raise ParameterError(f"{source}: expected a table, got {data!r}")
    from frictionstage.plugins import lookup

    kind = data.get("kind", "elliptical")
    cls = lookup(DRIVES, kind)
    if cls is None:
        raise ParameterError(
            f"{source}: unknown drive kind {kind!r}; valid kinds: {', '.join(DRIVES)}"
        )
    try:
        return cls.from_dict(data, base_dir)  # type: ignore[attr-defined]
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None


def _check_fields(cls: type, data: Mapping[str, Any], allowed: Sequence[str]) -> dict:
    unknown = [k for k in data if k not in (*allowed, "kind")]
    if unknown:
        raise ParameterError(
            f"{unknown[0]}: not a field of a {cls.kind!r} drive; valid: {', '.join(allowed)}"
        )
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items() if k != "kind"}


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)


def _angles(name: str, value: Any) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or _is_number(value):
        raise ParameterError(f"{name}: expected one angle in degrees per actuator, got {value!r}")
    try:
        items = tuple(value)
    except TypeError:
        raise ParameterError(
            f"{name}: expected one angle in degrees per actuator, got {value!r}"
        ) from None
    if not MIN_ACTUATORS <= len(items) <= MAX_ACTUATORS:
        raise ParameterError(
            f"{name}: expected one angle in degrees per actuator ({MIN_ACTUATORS} to "
            f"{MAX_ACTUATORS} actuators), got {len(items)}"
        )
    return tuple(check_number(name, v, "finite") for v in items)


def _per_actuator(name: str, value: Any, n: int, *, rule: str) -> tuple[float, ...]:
    """One value per actuator: a number (for all) or ``n`` numbers, each checked."""
    if _is_number(value):
        return (check_number(name, value, rule),) * n
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ParameterError(f"{name}: must be a number or {n} numbers, got {value!r}")
    items = tuple(value)
    if len(items) != n:
        raise ParameterError(f"{name}: needs one value per actuator ({n}), got {len(items)}")
    return tuple(check_number(name, v, rule) for v in items)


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


def _check_count(drive: DriveSignal, params: StageParameters) -> None:
    if drive.n_actuators != params.n_actuators:
        raise ParameterError(
            f"directions: the drive is for {drive.n_actuators} actuators, the stage has "
            f"{params.n_actuators} (actuator_angles_deg)"
        )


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


def _array(name: str, value: Any, ndim: int) -> np.ndarray:
    if isinstance(value, (str, bytes)):
        raise ParameterError(f"{name}: expected nested lists of numbers, got {value!r}")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected nested lists of numbers, got {value!r}") from None
    if arr.ndim != ndim:
        raise ParameterError(f"{name}: expected {ndim} levels of nesting, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: must be finite")
    return arr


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


INTERPOLATIONS = {"cubic": 3, "quintic": 5}


def _parse_rows(lines: list[str], start: int, header: list[str], where: str) -> np.ndarray:
    """The numbers of a CSV waveform's rows ``lines[start:]`` (blank lines skipped), shape
    (rows, columns): one pass of numpy's parser; only when it refuses, a row-by-row pass
    that names the row and column at fault (and reads quoted cells)."""
    body = [line for line in lines[start:] if line.strip()]
    width = len(header)
    if not body:
        return np.empty((0, width))
    try:
        data = np.loadtxt(body, delimiter=",", dtype=float, ndmin=2, comments=None)
    except ValueError:
        data = None
    if data is None or data.shape[1] != width:
        data = np.empty((len(body), width))
        rows = csv.reader(lines[start:])
        r = start
        k = 0
        for row in rows:
            r += 1
            if not row or not any(c.strip() for c in row):
                continue
            if len(row) != width:
                raise ParameterError(f"{where}: row {r} has {len(row)} values, the header {width}")
            for c, cell in enumerate(row):
                try:
                    data[k, c] = float(cell)
                except ValueError:
                    raise ParameterError(
                        f"{where}: row {r}, column {header[c]!r}: not a number: {cell!r}"
                    ) from None
            k += 1
    if not np.all(np.isfinite(data)):
        k, c = np.argwhere(~np.isfinite(data))[0]
        raise ParameterError(
            f"{where}: row {_line_of(lines, start, k)}, column {header[c]!r}: not finite"
        )
    return data


def _line_of(lines: list[str], start: int, k: int) -> int:
    """The 1-based line number of non-blank row ``k`` after ``lines[start - 1]``."""
    seen = -1
    for i in range(start, len(lines)):
        if lines[i].strip():
            seen += 1
            if seen == k:
                return i + 1
    return len(lines)


@register_drive
@dataclass(frozen=True, eq=False)
class SampledDrive(DriveSignal):
    """A sampled periodic waveform, interpolated by a periodic spline.

    The samples run from ``t = 0`` to ``t = T``; the last row equals the first and the
    waveform repeats with period ``T``.  Between samples it is a periodic spline through
    them: quintic (C4, error ``O(h^6)``: a sine sampled 100 times a period is reproduced to
    about 1e-9) by default, or cubic (C2).  For clipped amplifier outputs, trapezoids, burst
    drives and sawtooth stick-slip drives: sample corners finely, as any smooth interpolant
    rounds them over about one sample interval.

    Parameters
    ----------
    times : M + 1 floats
        Sample times [s], strictly increasing from 0 to the period ``T``.
    samples : array, shape (M + 1, N, 3)
        Element voltages [V] at the sample times, ``samples[m, j, i]`` for element ``i``
        of actuator ``j``; the last row equals the first.
    interpolation : {"quintic", "cubic"}
        The spline.
    source : str, optional
        The file the samples came from (reported; an absolute path when read from a file).

    Notes
    -----
    The drive is its samples: equality, hashing and :meth:`to_dict` go by their content
    (:attr:`sha256`), never by the file name, so two drives read from different files with
    the same samples are equal, and an edited file makes another drive.
    """

    kind: ClassVar[str] = "samples"
    summary: ClassVar[str] = "a sampled periodic waveform from CSV, spline-interpolated"
    extra_flags: ClassVar[tuple[DriveFlag, ...]] = (
        DriveFlag(
            "waveform", "waveform", "", "columns time_s, e_<element>_<actuator> [V], one "
            "period from t = 0 to T, the last row equal to the first", number=False,
            metavar="FILE.csv",
        ),
    )  # fmt: skip

    times: Any
    samples: Any
    interpolation: str = setting(
        "quintic", unit="", doc="the periodic spline", flag="interpolation", number=False,
        choices=("quintic", "cubic"),
    )  # fmt: skip
    source: str | None = None
    _fit: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = _array("time_s", self.times, 1)
        e = _array("samples", self.samples, 3)
        if e.shape[0] != t.shape[0] or e.shape[2] != 3:
            raise ParameterError(
                f"samples: expected shape ({t.shape[0]}, actuators, 3), got {e.shape}"
            )
        if self.interpolation not in INTERPOLATIONS:
            raise ParameterError(
                f"interpolation: must be one of {', '.join(INTERPOLATIONS)}, "
                f"got {self.interpolation!r}"
            )
        k = INTERPOLATIONS[self.interpolation]
        if t.shape[0] < k + 2:
            raise ParameterError(
                f"time_s: a periodic {self.interpolation} spline needs at least {k + 2} rows, "
                f"got {t.shape[0]}"
            )
        if t[0] != 0.0:
            raise ParameterError(f"time_s: the first sample must be at t = 0, got {t[0]}")
        steps = np.diff(t)
        if not np.all(steps > 0):
            bad = int(np.argmin(steps > 0)) + 3  # the line in a file: a header, then rows
            raise ParameterError(f"time_s: must increase strictly (row {bad})")
        scale = max(float(np.max(np.abs(e))), 1e-300)
        gap = np.abs(e[-1] - e[0])
        if np.any(gap > 1e-9 * scale):
            j, i = np.unravel_index(int(np.argmax(gap)), gap.shape)
            raise ParameterError(
                f"e_{i + 1}_{j + 1}: the last row must equal the first (the waveform is "
                f"periodic), got {e[-1, j, i]} and {e[0, j, i]}"
            )
        e = e.copy()
        e[-1] = e[0]
        t.setflags(write=False)
        e.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "samples", e)

    def at_rest(self) -> SampledDrive:
        """The waveform with every sample zero (held in memory: no source file)."""
        return dataclasses.replace(self, samples=np.zeros_like(self.samples), source=None)

    @classmethod
    def from_csv(cls, path: str | Path, interpolation: str = "quintic") -> SampledDrive:
        """Read a waveform: a header ``time_s, e_1_1, e_2_1, e_3_1, e_1_2, ...`` (element,
        actuator; any column order), then one row per sample, in volts.

        A byte-order mark at the start of the file is skipped.  Reading takes time and
        memory linear in the number of rows (a million rows in seconds).

        Raises
        ------
        ParameterError
            Naming the file and the row or column at fault.
        """
        path = Path(path)
        where = f"waveform {str(path)!r}"
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ParameterError(f"{where}: no such file") from None
        except IsADirectoryError:
            raise ParameterError(f"{where}: is a folder, not a file") from None
        except UnicodeDecodeError as exc:
            raise ParameterError(f"{where}: not UTF-8 text ({exc.reason})") from None
        except OSError as exc:
            raise ParameterError(f"{where}: cannot read ({exc.strerror})") from None
        text = text.removeprefix("\ufeff")  # a byte-order mark, as spreadsheets write
        lines = text.splitlines()
        first = next((i for i, line in enumerate(lines) if line.strip()), None)
        if first is None:
            raise ParameterError(f"{where}: empty")
        header = [h.strip() for h in next(csv.reader([lines[first]]))]
        if "time_s" not in header:
            raise ParameterError(f"{where}: no time_s column (header {header})")
        if header.count("time_s") > 1:
            raise ParameterError(f"{where}: column 'time_s' appears twice")
        channels: dict[tuple[int, int], int] = {}
        for col, name in enumerate(header):
            if name == "time_s":
                continue
            parts = name.split("_")
            if len(parts) != 3 or parts[0] != "e" or not all(p.isdigit() for p in parts[1:]):
                raise ParameterError(
                    f"{where}: column {name!r} is not time_s or e_<element>_<actuator>"
                )
            elem, act = int(parts[1]), int(parts[2])
            if not 1 <= elem <= 3 or act < 1:
                raise ParameterError(f"{where}: column {name!r}: elements are 1-3, actuators 1-N")
            if (act, elem) in channels:
                raise ParameterError(f"{where}: column {name!r} appears twice")
            channels[(act, elem)] = col
        n = max((a for a, _ in channels), default=0)
        missing = [
            f"e_{i}_{j}" for j in range(1, n + 1) for i in (1, 2, 3) if (j, i) not in channels
        ]
        if n == 0 or missing:
            raise ParameterError(f"{where}: missing columns {missing or ['e_1_1']}")
        data = _parse_rows(lines, first + 1, header, where)
        volts = np.empty((data.shape[0], n, 3))
        for (act, elem), col in channels.items():
            volts[:, act - 1, elem - 1] = data[:, col]
        try:
            return cls(data[:, header.index("time_s")], volts, interpolation, os.path.abspath(path))
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None

    def to_csv(self, path: str | Path) -> None:
        """Write the samples in the :meth:`from_csv` format."""
        n = self.n_actuators
        cols = ["time_s"] + [f"e_{i}_{j}" for j in range(1, n + 1) for i in (1, 2, 3)]
        block = np.column_stack([self.times, self.samples.reshape(len(self.times), 3 * n)])
        np.savetxt(path, block, fmt="%.17g", delimiter=",", header=",".join(cols), comments="")

    @property
    def sha256(self) -> str:
        """SHA-256 of the samples (shape, times and voltages as little-endian float64): the
        drive's content, whatever file it came from."""
        if "sha256" not in self._fit:
            digest = hashlib.sha256(repr(tuple(self.samples.shape)).encode())
            digest.update(np.ascontiguousarray(self.times, dtype="<f8").tobytes())
            digest.update(np.ascontiguousarray(self.samples, dtype="<f8").tobytes())
            self._fit["sha256"] = digest.hexdigest()
        return self._fit["sha256"]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SampledDrive):
            return NotImplemented
        return self.interpolation == other.interpolation and self.sha256 == other.sha256

    def __hash__(self) -> int:
        return hash((self.kind, self.interpolation, self.sha256))

    @property
    def n_actuators(self) -> int:
        return int(self.samples.shape[1])

    @property
    def period(self) -> float:
        return float(self.times[-1])

    def _packed(self) -> np.ndarray:
        if "data" not in self._fit:
            from scipy.interpolate import make_interp_spline

            k = INTERPOLATIONS[self.interpolation]
            n = self.n_actuators
            m = len(self.times) - 1
            y = self.samples.reshape(m + 1, 3 * n)
            spline = make_interp_spline(self.times, y, k=k, bc_type="periodic")
            bp = np.asarray(self.times, dtype=float)
            steps = np.diff(bp)
            uniform = bool(np.ptp(steps) <= 1e-12 * steps.mean())
            # [n, m, T, k + 1, uniform], the breakpoints, then the local power basis on each
            # interval, channel by channel, segment by segment, highest power first:
            # c_q = f^(k-q)(t_m) / (k-q)!.  Written in place, one derivative at a time, so
            # the memory is the packed vector and one (M, 3N) block.
            head = 5 + m + 1
            data = np.empty(head + 3 * n * m * (k + 1))
            data[:5] = (float(n), float(m), self.period, float(k + 1), float(uniform))
            data[5:head] = bp
            coefs = data[head:].reshape(3 * n, m, k + 1)
            for q in range(k + 1):
                coefs[:, :, q] = spline(bp[:-1], nu=k - q).T / math.factorial(k - q)
            self._fit["data"] = data
        return self._fit["data"]

    def compiled(self, params: StageParameters) -> CompiledDrive:
        _check_count(self, params)
        return CompiledDrive(sampled_voltages, self._packed(), None)

    def fastest_angular_frequency(self, params: StageParameters) -> float:
        """The sample rate's Nyquist frequency [rad/s]: the finest feature the spline holds."""
        return math.pi / float(np.min(np.diff(self.times)))

    def to_dict(self) -> dict[str, Any]:
        """``kind``, ``waveform`` (the file, ``"waveform.csv"`` for samples given in memory:
        :meth:`frictionstage.problem.Problem.to_toml` writes them there), ``interpolation``
        and ``sha256``, the content the file must have."""
        return {
            "kind": self.kind,
            "waveform": self.source or "waveform.csv",
            "interpolation": self.interpolation,
            "sha256": self.sha256,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: Path | None = None) -> SampledDrive:
        """The drive of :meth:`to_dict`'s mapping: a relative ``waveform`` is read from
        ``base_dir`` (the folder of the file that names it); with ``sha256`` the file must
        hold exactly those samples.

        Raises
        ------
        ParameterError
            For a missing or bad file, or one whose samples are not those recorded.
        """
        kw = _check_fields(cls, data, ("waveform", "interpolation", "sha256"))
        if "waveform" not in kw:
            raise ParameterError("waveform: missing (a CSV file of the samples)")
        if not isinstance(kw["waveform"], (str, os.PathLike)) or not str(kw["waveform"]):
            raise ParameterError(f"waveform: expected a file name, got {kw['waveform']!r}")
        path = Path(kw["waveform"])
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        drive = cls.from_csv(path, kw.get("interpolation", "quintic"))
        expected = kw.get("sha256")
        if expected is not None and expected != drive.sha256:
            raise ParameterError(
                f"waveform {str(path)!r}: holds other samples than the problem recorded "
                f"(sha256 {drive.sha256[:12]}..., recorded {str(expected)[:12]}...); the file "
                "changed since the problem was written"
            )
        return drive

    def __repr__(self) -> str:
        return (
            f"SampledDrive(actuators={self.n_actuators}, samples={len(self.times)}, "
            f"period={self.period!r}, interpolation={self.interpolation!r}, "
            f"source={self.source!r})"
        )
