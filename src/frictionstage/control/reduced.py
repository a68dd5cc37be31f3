"""The per-cycle reduced model of a stage, identified from its full hybrid model.

The controller (:mod:`frictionstage.control.controller`) drives every tip at one amplitude
and steers only the push directions (:mod:`frictionstage.control.directions`).  Around the
balanced **null** directions the stage then responds linearly to the per-cycle wrench
``w = (Fx, Fy, T / rho)`` (in tip impulses): each component moves its own axis, and the
response of an axis to a wrench given during one cycle is a sequence of per-cycle
displacements, the **taps** ``h_0, h_1, ...``, ending in a geometric tail ``h_i = h_{K-1}
decay^(i-K+1)``:

- the thesis's stage stops within the cycle (heavy bearing damping): ``h_0`` only;
- with light bearings the stage coasts: a geometric tail (the bearing time constant, a
  little shorter while the tips dither against the stage);
- a lightly damped element (the ``realistic`` preset, Q ~ 50) keeps ringing for tens of
  cycles after a change of direction: a longer sequence of taps before the tail.

:func:`identify` measures the taps on the full model (a pulse of wrench from the null state,
then the null), the amplitude map for partial pushes (the impulse of a tip against its
amplitude, relative to the full amplitude), what the stage does with the drive off, and the
reduced model's prediction error on a validation sequence.  It takes a fraction of a second
once the model's core is compiled, and is cached in memory and on disk.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.control.directions import DirectionAllocator
from frictionstage.drive import STEERABLE, EllipticalDrive
from frictionstage.params import ParameterError, check_number
from frictionstage.problem import Problem

__all__ = ["AxisResponse", "ReducedModel", "identify", "threshold_of"]

_VERSION = 7
#: Size of the identification pulse [tip impulses]: small enough to be linear, large
#: enough to stand far above the integrator's tolerance.
PULSE = 0.01
#: Longest response measured [cycles].
MAX_TAPS = 240
#: Relative amplitudes of the partial-push map.
RATIO_POINTS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


@dataclass(frozen=True)
class AxisResponse:
    """Response of one axis to one cycle of unit wrench (see the module docstring).

    Attributes
    ----------
    taps : tuple of float
        Per-cycle displacement [m or rad] per tip impulse in the cycle of the pulse and the
        ``K - 1`` cycles after it (the part that is not geometric: the stage's own push and
        the elements' ringing).
    decay : float
        Per-cycle ratio of the geometric tail (0: none).
    tail_start : float
        The tail's per-cycle displacement ``K`` cycles after the pulse; ``tail_start
        decay^(i - K)`` after ``i >= K`` cycles.
    """

    taps: tuple[float, ...]
    decay: float
    tail_start: float = 0.0

    @property
    def eventual(self) -> float:
        """Total displacement of a unit pulse, tail included [m or rad per tip impulse]."""
        tail = self.tail_start / (1.0 - self.decay) if self.decay > 0 else 0.0
        return float(sum(self.taps) + tail)

    def tap(self, i: int) -> float:
        """The per-cycle displacement ``i`` cycles after the pulse."""
        k = len(self.taps)
        if i < k:
            return self.taps[i]
        if self.decay <= 0.0:
            return 0.0
        return self.tail_start * self.decay ** (i - k)

    def cycles(self, fraction: float = 1e-3) -> int:
        """Cycles until all but ``fraction`` of the eventual displacement has happened."""
        total = self.eventual
        if total == 0.0:
            return 1
        done = 0.0
        for i in range(len(self.taps)):
            done += self.taps[i]
            if abs(total - done) <= fraction * abs(total):
                return i + 1
        rest = total - done
        if self.decay <= 0.0 or rest == 0.0:
            return len(self.taps)
        more = math.log(fraction * abs(total) / abs(rest)) / math.log(self.decay)
        return len(self.taps) + max(1, math.ceil(more))


@dataclass(frozen=True)
class ReducedModel:
    """A stage's per-cycle reduced model at one drive amplitude (see :func:`identify`).

    Attributes
    ----------
    amplitude : float
        The drive amplitude of every tip [V].
    frequency : float
        Drive frequency [Hz].
    ellipse_ratio : float
        Ellipse ratio of the drive [-].
    rho : float
        Reference radius of the torque unit [m].
    positions : tuple of (x, y)
        Actuator contact positions [m].
    null_deg : tuple of float
        The balanced push directions [deg].
    translation, rotation : AxisResponse
        Response of x (and, alike, y) to ``Fx`` [m per tip impulse] and of theta to
        ``T / rho`` [rad per tip impulse].
    ratio_amplitudes, ratios : tuple of float
        Amplitude [V] against the impulse of a tip relative to the full amplitude, for
        partial pushes (increasing).
    step_max : float
        Steady per-cycle translation with every tip pushing the same way [m].
    drive_off : str
        ``"rest"`` (the stage stays where it is with the drive off), ``"coast"`` (it coasts:
        see ``off_decay``) or ``"forbidden"`` (the model cannot be run with the drive off,
        as the thesis's stickless friction on a preloaded stage).
    off_translation, off_rotation : AxisResponse
        Response to a pulse followed by the drive off.
    validation : dict
        Prediction error of the reduced model against the full model (see
        :func:`validate`).
    seconds : float
        Wall time of the identification [s].
    start_gain : float
        The first cycle of a run from rest (the elements still at rest when the drive
        comes on) over the warm model's first tap, for a small wrench [-]: at a 1 um gap
        the tips touch earlier in that cycle and push 8 % farther, at the thesis's 10 um
        3 % less far.
    """

    amplitude: float
    frequency: float
    ellipse_ratio: float
    rho: float
    positions: tuple[tuple[float, float], ...]
    null_deg: tuple[float, ...]
    translation: AxisResponse
    rotation: AxisResponse
    ratio_amplitudes: tuple[float, ...]
    ratios: tuple[float, ...]
    step_max: float
    drive_off: str
    off_translation: AxisResponse
    off_rotation: AxisResponse
    validation: dict = field(default_factory=dict)
    seconds: float = 0.0
    start_gain: float = 1.0

    @property
    def period(self) -> float:
        """Drive period [s]."""
        return 1.0 / self.frequency

    @property
    def n_actuators(self) -> int:
        return len(self.positions)

    def axis(self, i: int) -> AxisResponse:
        """The response of axis ``i`` (0 x, 1 y, 2 theta)."""
        return self.rotation if i == 2 else self.translation

    def coasts(self) -> bool:
        """Whether the stage keeps moving for cycles after a push (light bearings)."""
        return self.translation.cycles(1e-3) > 3 or self.rotation.cycles(1e-3) > 3

    def acceleration(self, i: int) -> float:
        """Axis ``i``'s gain in per-cycle displacement per cycle of a held unit wrench, over
        the first cycles of a push (its ringing included) [m or rad per cycle^2]: the
        acceleration of a stage that coasts."""
        resp = self.axis(i)
        n_ref = int(min(max(2 * len(self.translation.taps), 16), 64))
        return sum(resp.tap(m) for m in range(n_ref + 1)) / (n_ref + 1)

    def amplitude_for_ratio(self, ratio: float) -> float:
        """The amplitude [V] whose tip impulse is ``ratio`` of the full one."""
        if ratio >= 1.0:
            return self.amplitude
        return float(np.interp(ratio, self.ratios, self.ratio_amplitudes))

    @property
    def min_ratio(self) -> float:
        """The smallest partial push the map covers."""
        return float(self.ratios[0])

    def allocator(self) -> DirectionAllocator:
        return DirectionAllocator(self.positions, self.rho)

    def describe(self) -> dict[str, Any]:
        """A JSON-ready summary (for the loop's summary)."""
        return {
            "amplitude_V": self.amplitude,
            "frequency_Hz": self.frequency,
            "null_directions_deg": list(self.null_deg),
            "translation_per_impulse_m": self.translation.eventual,
            "rotation_per_impulse_rad": self.rotation.eventual,
            "translation_taps": len(self.translation.taps),
            "translation_decay_per_cycle": self.translation.decay,
            "rotation_taps": len(self.rotation.taps),
            "rotation_decay_per_cycle": self.rotation.decay,
            "settling_cycles": max(self.translation.cycles(), self.rotation.cycles()),
            "step_max_m": self.step_max,
            "drive_off": self.drive_off,
            "prediction_error": self.validation,
            "identification_s": self.seconds,
            "start_gain": self.start_gain,
        }

    # ------------------------------------------------------------------ (de)serialise
    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ReducedModel:
        d = dict(data)
        for name in ("translation", "rotation", "off_translation", "off_rotation"):
            r = d[name]
            d[name] = AxisResponse(tuple(r["taps"]), float(r["decay"]), float(r["tail_start"]))
        d["positions"] = tuple(tuple(p) for p in d["positions"])
        for name in ("null_deg", "ratio_amplitudes", "ratios"):
            d[name] = tuple(d[name])
        return cls(**d)


# ---------------------------------------------------------------------- identification
def threshold_of(problem: Problem, frequency: float) -> float | None:
    """The steady amplitude [V] at which a tip first reaches the gap (None for a preloaded
    stage, whose tips always touch)."""
    if problem.model.normal_contact == "preload":
        return None
    p = problem.parameters
    w = 2 * math.pi * frequency
    den = complex(p.element_stiffness - p.element_mass * w * w, p.element_damping * w)
    return p.gap * abs(den) / p.transformer_modulus


def _drive_problem(model: Problem, amplitude: float, frequency: float, ratio: float) -> Problem:
    n = model.n_actuators
    drive = EllipticalDrive(
        (0.0,) * n, amplitude=amplitude, ellipse_ratio=ratio, frequency=frequency
    )
    return model.replace(drive=drive)


def _warm_cycles(problem: Problem, period: float) -> int:
    """Cycles for the elements' transient to die out (five time constants ``2 Ma / ba``)."""
    p = problem.parameters
    tau = 2.0 * p.element_mass / p.element_damping if p.element_damping > 0 else 50 * period
    return int(min(400, math.ceil(5.0 * tau / period) + 2))


class _Probe:
    """Pulses and runs on a stepper of the model from one warm, balanced state."""

    def __init__(self, problem: Problem, alloc: DirectionAllocator, amplitude: float):
        from frictionstage.stepping import Stepper

        self.stepper = Stepper(problem)
        self.alloc = alloc
        self.amplitude = amplitude
        self.n = problem.n_actuators
        self.null = [math.degrees(p) for p in alloc.null]
        self.stepper.set_elliptical(self.null, amplitude)
        warm = _warm_cycles(problem, problem.period)
        self.stepper.advance_cycles(warm)
        self.base = self.stepper.snapshot()
        self.origin = self.stepper.pose

    def pulse(self, wrench, after: str, cycles: int, amplitudes=None):
        """Per-cycle pose change: one cycle of ``wrench`` then ``after`` (null or off)."""
        s = self.stepper
        s.restore(self.base)
        a = self.alloc.allocate(wrench, (0.0, 0.0), None)
        s.set_elliptical(
            [math.degrees(p) for p in a.directions_rad],
            self.amplitude if amplitudes is None else amplitudes,
        )
        out = np.empty((cycles, 3))
        before = s.pose
        s.advance_cycles(1)
        out[0] = s.pose - before
        if after == "off":
            s.set_elliptical(self.null, 0.0)
        else:
            s.set_elliptical(self.null, self.amplitude)
        for k in range(1, cycles):
            before = s.pose
            s.advance_cycles(1)
            out[k] = s.pose - before
        return out, a.wrench


def _taps(series: np.ndarray, scale: float) -> AxisResponse:
    """Split a measured pulse response into its taps and a geometric tail.

    The tail ``A decay^i`` is fitted on the last taps; the taps kept are those before the
    first index from which the response stays within 3 % of its peak of the tail (and the
    residual beyond it adds up to under 1 % of the total): the tail is then a state the
    controller's observer estimates from the sensor, not a memory of inputs.
    """
    h = np.asarray(series, dtype=float) / scale
    peak = float(np.max(np.abs(h))) if len(h) else 0.0
    if peak == 0.0:
        return AxisResponse((0.0,), 0.0, 0.0)
    # negligible beyond this point: stop there, no tail
    significant = np.nonzero(np.abs(h) > 1e-7 * peak)[0]
    last = int(significant[-1]) + 1 if len(significant) else 1
    h = h[: max(last, 1)]
    decay = 0.0
    if len(h) >= 12:
        r = h[-8:] / np.where(h[-9:-1] == 0.0, np.inf, h[-9:-1])
        if np.all(np.isfinite(r)) and np.all(r > 0) and np.ptp(r) < 0.02 and np.max(r) < 1.0:
            decay = float(np.exp(np.mean(np.log(r))))
    if decay == 0.0:
        return AxisResponse(tuple(float(v) for v in h), 0.0, 0.0)
    n = len(h)
    i = np.arange(n)
    amp = float(np.mean(h[-8:] / decay ** i[-8:]))
    resid = h - amp * decay**i
    total = float(np.sum(h) + h[-1] * decay / (1.0 - decay))
    # residual beyond each index, and the largest one
    beyond_sum = np.cumsum(resid[::-1])[::-1]
    beyond_max = np.maximum.accumulate(np.abs(resid)[::-1])[::-1]
    ok = (beyond_max <= 0.03 * peak) & (np.abs(beyond_sum) <= 0.01 * abs(total))
    k0 = int(np.argmax(ok)) if ok.any() else n
    k0 = max(1, min(k0, n))
    taps = h[:k0]
    # the tail carries the rest, so that the total stays the measured one
    rest = total - float(np.sum(taps))
    tail_start = rest * (1.0 - decay)
    return AxisResponse(tuple(float(v) for v in taps), decay, float(tail_start))


def _length_for(probe: _Probe, wrench, axis: int, after: str) -> np.ndarray:
    """Measure a pulse long enough for its response to die out or turn geometric."""
    n = 16
    while True:
        out, _ = probe.pulse(wrench, after, n)
        h = out[:, axis]
        peak = np.max(np.abs(h))
        if peak == 0.0 or n >= MAX_TAPS:
            return out
        tail = h[-10:]
        if np.all(np.abs(tail) <= 1e-7 * peak):
            return out
        r = tail[1:] / np.where(tail[:-1] == 0.0, np.inf, tail[:-1])
        if np.all(r > 0) and np.ptp(r) < 0.01 and np.max(r) < 1.0 and n >= 32:
            return out
        n = min(MAX_TAPS, 2 * n)


def identify(
    model: Problem,
    *,
    amplitude: float | None = None,
    frequency: float | None = None,
    ellipse_ratio: float | None = None,
    cache: bool = True,
) -> ReducedModel:
    """Identify the per-cycle reduced model of ``model`` (see the module docstring).

    Parameters
    ----------
    model : Problem
        The controller's model of the stage (parameters, model options, solver).
    amplitude : float, optional
        Drive amplitude of every tip [V] (default: the problem's elliptical drive's largest,
        else the preset's).
    frequency, ellipse_ratio : float, optional
        Drive frequency [Hz] and ellipse ratio [-] (default: the problem's drive).
    cache : bool
        Reuse an identification of the same model and settings (memory and disk).

    Raises
    ------
    ParameterError
        If the amplitude does not reach the gap, or the model is not a Problem.
    """
    if not isinstance(model, Problem):
        raise ParameterError(f"model: expected a Problem, got {type(model).__name__}")
    drive = model.drive
    steerable = drive.supports(STEERABLE)
    if amplitude is None:
        amplitude = max(drive.amplitudes) if steerable else 150.0
    if frequency is None:
        frequency = min(drive.frequencies) if steerable else 1e3
    if ellipse_ratio is None:
        ellipse_ratio = drive.ellipse_ratios[0] if steerable else 2.0
    amplitude = check_number("max_amplitude", amplitude, "positive")
    frequency = check_number("frequency", frequency, "positive")
    ellipse_ratio = check_number("ellipse_ratio", ellipse_ratio, "positive")
    threshold = threshold_of(model, frequency)
    if threshold is not None and threshold >= amplitude:
        raise ParameterError(
            f"max_amplitude: {amplitude:g} V does not reach the gap; the threshold at "
            f"{frequency:g} Hz is {threshold:.4g} V"
        )
    problem = _drive_problem(model, amplitude, frequency, ellipse_ratio)
    if not cache:
        return _identify(problem, amplitude)
    return _cached(problem, amplitude)


def _cache_file(key: str) -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "frictionstage"
    return base / f"reduced-{key}.json"


@functools.lru_cache(maxsize=32)
def _cached(problem: Problem, amplitude: float) -> ReducedModel:
    blob = json.dumps([_VERSION, problem.to_dict(), amplitude], sort_keys=True, default=str)
    key = hashlib.sha256(blob.encode()).hexdigest()[:20]
    path = _cache_file(key)
    try:
        return ReducedModel.from_dict(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError):
        pass
    reduced = _identify(problem, amplitude)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(reduced.to_dict()))
        tmp.replace(path)
    except OSError:
        pass  # a read-only home only costs an identification
    return reduced


def _identify(problem: Problem, amplitude: float) -> ReducedModel:
    from frictionstage.stepping import SimulationError

    start = time.perf_counter()
    params = problem.parameters
    positions = tuple((float(x), float(y)) for x, y in params.actuator_positions())
    rho = float(np.mean(params.radii))
    alloc = DirectionAllocator(positions, rho)
    probe = _Probe(problem, alloc, amplitude)
    n = problem.n_actuators
    # pulses of wrench from the warm null state
    out, w = probe.pulse((PULSE, 0.0, 0.0), "null", 16)
    trans_series = _length_for(probe, (PULSE, 0.0, 0.0), 0, "null")
    translation = _taps(trans_series[:, 0], w[0] if w[0] else PULSE)
    rot_series = _length_for(probe, (0.0, 0.0, PULSE), 2, "null")
    rotation = _taps(rot_series[:, 2], PULSE)
    # the steady step with every tip pushing the same way (drive limit, information)
    s = probe.stepper
    s.restore(probe.base)
    s.set_elliptical([0.0] * n, amplitude)
    s.advance_cycles(3)
    before = s.pose
    s.advance_cycles(1)
    step_max = float(s.pose[0] - before[0])
    # partial pushes: displacement over two cycles of aligned push at a lower amplitude
    ratio_amps = []
    ratios = []
    full = None
    for frac in reversed(RATIO_POINTS):
        amp = amplitude * frac
        s.restore(probe.base)
        s.set_elliptical([0.0] * n, amp)
        before = s.pose
        s.advance_cycles(2)
        moved = float(s.pose[0] - before[0])
        if full is None:
            full = moved
        ratio_amps.append(amp)
        ratios.append(moved / full if full else 0.0)
    order = np.argsort(ratios)
    ratios_sorted = np.maximum.accumulate(np.asarray(ratios)[order])
    amps_sorted = np.asarray(ratio_amps)[order]
    keep = np.concatenate([[True], np.diff(ratios_sorted) > 0])
    ratios_t = tuple(float(v) for v in ratios_sorted[keep])
    amps_t = tuple(float(v) for v in amps_sorted[keep])
    if ratios_t[0] <= 0.0:
        # amplitudes below the threshold give nothing: keep the map above it
        first = next(i for i, r in enumerate(ratios_t) if r > 0)
        ratios_t, amps_t = ratios_t[first:], amps_t[first:]
    # the drive off
    drive_off = "rest"
    off_t = off_r = AxisResponse((0.0,), 0.0, 0.0)
    try:
        off_series = _length_for(probe, (PULSE, 0.0, 0.0), 0, "off")
        off_t = _taps(off_series[:, 0], PULSE)
        off_series = _length_for(probe, (0.0, 0.0, PULSE), 2, "off")
        off_r = _taps(off_series[:, 2], PULSE)
        if off_t.cycles() > 3 or off_r.cycles() > 3:
            drive_off = "coast"
    except SimulationError:
        drive_off = "forbidden"
    reduced = ReducedModel(
        amplitude=float(amplitude),
        frequency=float(1.0 / problem.period),
        ellipse_ratio=float(problem.drive.ellipse_ratios[0]),  # type: ignore[union-attr]
        rho=rho,
        positions=positions,
        null_deg=tuple(math.degrees(p) for p in alloc.null),
        translation=translation,
        rotation=rotation,
        ratio_amplitudes=amps_t,
        ratios=ratios_t,
        step_max=step_max,
        drive_off=drive_off,
        off_translation=off_t,
        off_rotation=off_r,
    )
    validation = validate(reduced, probe)
    start_gain = _start_gain(problem, alloc, amplitude, translation)
    seconds = time.perf_counter() - start
    return ReducedModel(
        **{
            **reduced.__dict__,
            "validation": validation,
            "seconds": seconds,
            "start_gain": start_gain,
        }
    )


def _start_gain(
    problem: Problem, alloc: DirectionAllocator, amplitude: float, translation: AxisResponse
) -> float:
    """The first cycle's translation from rest for a small wrench, over the warm model's
    first tap (1.0 when it cannot be told)."""
    from frictionstage.stepping import Stepper

    st = Stepper(problem)
    a = alloc.allocate((10 * PULSE, 0.0, 0.0), (0.0, 0.0), None)
    st.set_elliptical([math.degrees(p) for p in a.directions_rad], amplitude)
    before = st.pose
    st.advance_cycles(1)
    predicted = translation.taps[0] * a.wrench[0]
    gain = float((st.pose[0] - before[0]) / predicted) if predicted else 1.0
    return gain if math.isfinite(gain) and 0.5 < gain < 2.0 else 1.0


def predict(reduced: ReducedModel, wrenches: np.ndarray) -> np.ndarray:
    """Per-cycle pose change predicted by the reduced model for a sequence of wrenches
    (one row per cycle, from the null state), shape ``(cycles, 3)``."""
    w = np.asarray(wrenches, dtype=float)
    n = len(w)
    out = np.zeros((n, 3))
    for axis in range(3):
        resp = reduced.axis(axis)
        h = np.array([resp.tap(i) for i in range(n)])
        out[:, axis] = np.convolve(w[:, axis], h)[:n]
    return out


def validate(reduced: ReducedModel, probe: _Probe | None = None, cycles: int = 48) -> dict:
    """The reduced model's prediction error against the full model.

    A fixed pseudo-random sequence of small wrenches (up to 0.1 tip impulse per axis, the
    fine range) is run on the full model from the warm null state and predicted by the
    reduced model; the error is the RMS of the difference of the poses over the run,
    relative to the RMS of the motion, per axis.
    """
    rng = np.random.default_rng(12345)
    wrenches = rng.uniform(-0.1, 0.1, size=(cycles, 3))
    s = probe.stepper
    s.restore(probe.base)
    alloc = probe.alloc
    moved = np.empty((cycles, 3))
    given = np.empty((cycles, 3))
    phi = None
    for k in range(cycles):
        a = alloc.allocate(wrenches[k], (0.0, 0.0), phi)
        phi = a.directions_rad
        given[k] = a.wrench
        s.set_elliptical([math.degrees(p) for p in phi], reduced.amplitude)
        before = s.pose
        s.advance_cycles(1)
        moved[k] = s.pose - before
    pred = predict(reduced, given)
    true_path = np.cumsum(moved, axis=0)
    pred_path = np.cumsum(pred, axis=0)
    rms_motion = np.sqrt(np.mean(true_path**2, axis=0))
    rms_err = np.sqrt(np.mean((pred_path - true_path) ** 2, axis=0))
    rel = np.where(rms_motion > 0, rms_err / np.where(rms_motion > 0, rms_motion, 1.0), 0.0)
    return {
        "cycles": cycles,
        "relative_rms_x": float(rel[0]),
        "relative_rms_y": float(rel[1]),
        "relative_rms_theta": float(rel[2]),
        "rms_error_x_m": float(rms_err[0]),
        "rms_error_theta_rad": float(rms_err[2]),
    }
