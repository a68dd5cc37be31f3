"""The contract of a drive and what every drive shares: the compiled voltage kernels and
their packed data, the harmonic form (:class:`HarmonicCoefficients`), the capabilities a
drive declares, the registry (:data:`DRIVES`, :func:`register_drive`) and the TOML form
(:func:`drive_from_mapping`).  The package's drives are in :mod:`frictionstage.drive`, which
re-exports every name here.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numba import njit

from frictionstage.driveflags import flags_by_name
from frictionstage.engine.jitcache import cached_njit
from frictionstage.engine.layout import MAX_ACTUATORS, MIN_ACTUATORS
from frictionstage.params import ParameterError, StageParameters, check_number

__all__ = [
    "DriveSignal",
    "CompiledDrive",
    "HarmonicCoefficients",
    "DriveCoefficients",
    "DRIVES",
    "CAPABILITIES",
    "STEERABLE",
    "QUASISTATIC",
    "register_drive",
    "drive_from_mapping",
    "harmonic_voltages",
    "single_harmonic_voltages",
    "sampled_voltages",
    "evaluate_kernel",
    "sin_cos",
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


# ------------------------------------------------------------------ sin and cos of one angle
# fdlibm's medium-range reduction by pi/2 (the first 33 bits of pi/2, then the rest) and its
# minimax polynomials on [-pi/4, pi/4] (Sun Microsystems' __kernel_sin and __kernel_cos).
_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_HI = 1.57079632673412561417e00
_PIO2_LO = 6.07710050650619224932e-11
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
#: Below this abs(x) [rad], :func:`sin_cos` reduces by itself (the multiple of pi/2 then has at
#: most 20 bits, so its product with the 33-bit part of pi/2 is exact); above, it is libm's.
SIN_COS_FAST_LIMIT = 8.0e5


@njit
def sin_cos(x):  # pragma: no cover - compiled
    """``(sin x, cos x)`` for a drive's phase ``x`` [rad], within 2 units of 1e-16 of libm's
    for ``abs(x)`` below :data:`SIN_COS_FAST_LIMIT` and libm's above it (and for NaN and
    infinity).

    About half the time of libm's ``sincos`` for the phases of a drive (``w t``, up to
    about 1e5 rad in a 10 s run at 1 kHz), which every right-hand side evaluation takes
    (``benchmarks/bench_sincos.py``).  The error is absolute, of the order of the rounding
    of ``w t`` itself: near a zero of sin or cos the result may differ from libm's in its
    last 2 bits, relative to its own size.
    """
    if not abs(x) < SIN_COS_FAST_LIMIT:
        return math.sin(x), math.cos(x)
    if abs(x) < 7.450580596923828e-09:  # 2**-27: sin x = x and cos x = 1 to the last bit
        return x, 1.0
    q = math.floor(x * _INV_PIO2 + 0.5)
    r = (x - q * _PIO2_HI) - q * _PIO2_LO
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    tail = z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    c = w + (((1.0 - w) - hz) + tail)
    quadrant = int(q) & 3
    if quadrant == 0:
        return s, c
    if quadrant == 1:
        return c, -s
    if quadrant == 2:
        return -s, -c
    return -c, s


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
        s1, co = sin_cos(w * t)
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
        s1, co = sin_cos(w * t)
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


def _check_count(drive: DriveSignal, params: StageParameters) -> None:
    if drive.n_actuators != params.n_actuators:
        raise ParameterError(
            f"directions: the drive is for {drive.n_actuators} actuators, the stage has "
            f"{params.n_actuators} (actuator_angles_deg)"
        )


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
