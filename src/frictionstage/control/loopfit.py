"""Identification inside the closed loop: the controller's model fitted to the run's own
record when its predictions and the sensor disagree beyond the sensor's noise.

The record of a run is what the loop knows: the drive it gave each cycle (directions and
amplitudes) and the sensor's reading at the start of each cycle.  The controller's model
(its full hybrid :class:`~frictionstage.problem.Problem`, the *cycle model*), replaying the
same drive from rest, predicts the readings; the disagreement, cycle by cycle and axis by
axis in units of the sensor's RMS error, is the residual.  Its mean square per reading
(``chi2`` per reading) is about 1 when the model describes the plant.

At a few cycles of the run (:data:`CHECK_CYCLES`, and whenever the controller stops on a
fault) :class:`LoopIdentifier` computes it.  Beyond :data:`CHI2_LIMIT` it fits the
candidate parameters (:data:`CANDIDATES`: the bearing and rotational damping, the contact
stiffness, the gap, the friction coefficient, the transformer modulus, the elements'
damping, the stage's mass; each on a log scale within its bounds) with
:func:`scipy.optimize.least_squares` on the replay
(:func:`fit_record`): every candidate alone (from the best point of a coarse grid), then
the best one with a second one when that explains much more.  The smallest set that
explains the record wins; the other candidates that explain it about as well are named
(``equally_good``: a gain error alone cannot tell the contact stiffness from the gap or the
friction coefficient), and the next check then searches all of them again on the longer
record instead of refining the first choice.  A fit always changes the model as given, so
a choice a short record made wrongly does not stay.  A fit that explains the record (its
residual a quarter of the model's or less) is taken: the reduced model is identified again
on the fitted model, and the loop goes on with a controller on it, warm-started from the
run so far.  Every check and fit is recorded (the cycle, the fields with their values
before and after, their bounds and standard errors, the residual norms before and after,
the replays and the wall time).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.control.controller import PoseController
from frictionstage.control.loopsetup import LoopSettings, PositionSensor
from frictionstage.control.reduced import identify, threshold_of
from frictionstage.params import ParameterError
from frictionstage.problem import Problem

__all__ = [
    "CANDIDATES",
    "CHECK_CYCLES",
    "CHI2_LIMIT",
    "Candidate",
    "LoopIdentifier",
    "RecordFit",
    "fit_record",
    "replay",
]


@dataclass(frozen=True)
class Candidate:
    """A parameter the loop may fit: the problem field and its bounds as factors of the
    model's value (fitted on a log scale)."""

    field: str
    low: float
    high: float


#: The parameters an online fit may change, with their bounds (factors of the model's own
#: value).  The gap and the transformer modulus are further bounded so that the drive
#: still reaches the gap (the contact threshold below 95 % of the amplitude).
CANDIDATES = (
    Candidate("parameters.bearing_damping", 1e-4, 1e4),
    Candidate("parameters.rotational_damping", 1e-4, 1e4),
    Candidate("parameters.contact_stiffness", 0.1, 10.0),
    Candidate("parameters.gap", 0.05, 20.0),
    Candidate("parameters.friction_coefficient", 0.2, 5.0),
    Candidate("parameters.transformer_modulus", 0.3, 3.0),
    Candidate("parameters.element_damping", 0.2, 5.0),
    Candidate("parameters.stage_mass", 0.2, 5.0),
)
#: Cycles of a run at which the record is checked against the model (and at every fault
#: of the controller): early, while the run is short and a fit cheap, and then at doubling
#: lengths.
CHECK_CYCLES = (1, 2, 4, 8, 16, 32, 64, 128)
#: Longest record a fit replays [cycles] (a fault later than this is not fitted).
MAX_FIT_CYCLES = PoseController.HISTORY_CYCLES
#: Mean square residual per reading (in units of the sensor's RMS error) beyond which the
#: model and the sensor disagree: three times the sensor's noise in RMS.
CHI2_LIMIT = 9.0
#: A fit is taken when it brings the mean square residual to this fraction of the model's
#: or less; a second parameter is added when it does so again.
EXPLAINS = 0.25
#: Fits (taken or not) at most in one run.
MAX_FITS = 4
#: A record shorter than this [cycles] is fitted with one parameter at most.
SHORT_RECORD = 2
#: Bounds of the model's error floor per reading: the integrator's tolerance on a replay
#: [relative to the motion so far].
MODEL_FLOOR = 1e-7


def replay(model: Problem, dirs: np.ndarray, amps: np.ndarray, period: float) -> np.ndarray:
    """The model's poses at the starts of cycles ``0 .. k`` (``k + 1`` rows) under the
    recorded drive (``k`` rows of directions [deg] and amplitudes [V]), from rest at the
    origin."""
    from frictionstage.stepping import Stepper

    st = Stepper(model)
    t0 = st.time
    k = len(dirs)
    out = np.empty((k + 1, 3))
    out[0] = st.pose
    last = None
    for j in range(k):
        cmd = (tuple(dirs[j]), tuple(amps[j]))
        if cmd != last:
            st.set_elliptical(*cmd)
            last = cmd
        st.advance_to(t0 + (j + 1) * period)
        out[j + 1] = st.pose
    return out


def _sigma(sensor: PositionSensor, readings: np.ndarray) -> np.ndarray:
    """Per reading and axis, the disagreement expected of a model that describes the
    plant: the sensor's RMS error and the replay's tolerance."""
    noise = np.asarray(sensor.rms_error)[None, :]
    scale = np.maximum.accumulate(np.abs(readings), axis=0)
    return np.hypot(noise, MODEL_FLOOR * scale)


def _bounds(model: Problem, cand: Candidate, amplitude: float, frequency: float):
    """The candidate's value in the model and its bounds [its unit], or None if it cannot
    be fitted (zero in the model)."""
    v0 = float(model.get(cand.field))
    if not v0 > 0.0:
        return None
    lo, hi = v0 * cand.low, v0 * cand.high
    threshold = threshold_of(model, frequency)
    if threshold is not None and threshold > 0.0:
        # the contact threshold grows with the gap and falls with the transformer
        # modulus: keep it below 95 % of the amplitude, or the drive never touches
        room = 0.95 * amplitude / threshold
        if cand.field == "parameters.gap":
            hi = min(hi, v0 * room)
        elif cand.field == "parameters.transformer_modulus":
            lo = max(lo, v0 / room)
    if not hi > lo:
        return None
    return v0, lo, hi


@dataclass
class RecordFit:
    """The outcome of :func:`fit_record`.

    Attributes
    ----------
    problem : Problem
        The fitted model (the model itself if nothing explains the record better).
    fields : dict
        Field: ``{"from", "to", "low", "high", "relative_sigma"}`` for each parameter
        changed (``relative_sigma``: the standard error of its logarithm, from the
        Jacobian at the optimum and the residual's own scale).
    chi2_before, chi2_after : float
        Mean square residual per reading, in units of the sensor's RMS error.
    rms_before, rms_after : list of float
        RMS residual per axis [m, m, rad].
    alternatives : dict
        Field: the mean square residual each candidate reaches alone.
    equally_good : list of str
        Other single candidates that explain the record about as well (within 50 %).
    evaluations : int
        Replays of the record.
    """

    problem: Problem
    fields: dict
    chi2_before: float
    chi2_after: float
    rms_before: list
    rms_after: list
    alternatives: dict
    equally_good: list
    evaluations: int

    @property
    def explains(self) -> bool:
        """Whether the fit explains the record (its residual a quarter of the model's or
        less, and the model changed)."""
        return bool(self.fields) and self.chi2_after <= EXPLAINS * self.chi2_before


def fit_record(
    model: Problem,
    dirs: np.ndarray,
    amps: np.ndarray,
    readings: np.ndarray,
    period: float,
    sensor: PositionSensor,
    *,
    amplitude: float,
    candidates: tuple[Candidate, ...] = CANDIDATES,
    max_fields: int = 2,
    prefer: tuple[str, ...] = (),
    start: Problem | None = None,
) -> RecordFit:
    """Fit the candidate parameters of ``model`` that explain a closed-loop record.

    Parameters
    ----------
    model : Problem
        The controller's model (with the loop's drive).
    dirs, amps : array (k, n_actuators)
        The drive of cycles ``0 .. k - 1`` [deg, V].
    readings : array (k + 1, 3)
        The sensor's readings at the starts of cycles ``0 .. k`` [m, m, rad]; the run
        starts at rest at the origin.
    period : float
        The drive period [s].
    sensor : PositionSensor
        The sensor (its RMS error weighs the residual).
    amplitude : float
        The loop's drive amplitude [V] (the gap's bound: the drive must reach it).
    candidates : tuple of Candidate
        The parameters that may be fitted (:data:`CANDIDATES`).
    max_fields : int
        Most parameters fitted together.
    prefer : tuple of str
        Fields fitted before (a re-fit): refined first, from the model's values, and kept
        if that alone brings the record within the sensor's noise.
    start : Problem, optional
        The model fitted before (a re-fit): its residual is the one to beat, and the
        ``prefer`` fields start from its values.  The fit itself changes ``model``, so a
        field an earlier, shorter record chose wrongly does not stay.

    Returns
    -------
    RecordFit
    """
    readings = np.asarray(readings, dtype=float)
    sigma = _sigma(sensor, readings)[1:]
    ranges = _fit_ranges(model, candidates, amplitude, 1.0 / period)
    replays = _Replays(model, dirs, amps, readings, period, sigma, ranges)
    current = start if start is not None else model
    r0 = replays.residual(current)
    base = _chi2(r0)
    prefer = tuple(f for f in prefer if f in ranges)
    refined = _refined(replays, current, prefer) if prefer else None
    singles = _single_fits(replays) if refined is None else {}
    if refined is not None:
        fields, score, sol = list(prefer), _chi2(refined.fun), refined
        best = fields[0]
        singles[best] = (score, refined)
    elif not singles:
        return RecordFit(
            model, {}, base, base, _rms(r0, sigma), _rms(r0, sigma), {}, [], replays.evaluations
        )
    else:
        best = min(singles, key=lambda f: singles[f][0])
        fields = [best]
        score, sol = singles[best]
    fields, sol = _more_fields(replays, fields, score, sol, max_fields)
    changes = _changes(current, ranges, fields, sol)
    fitted = model.with_values({f: c["to"] for f, c in changes.items()})
    r1 = replays.residual(fitted)
    alternatives = {f: singles[f][0] for f in singles}
    single_best = singles[best][0]
    equally_good = [
        f for f, (c, _) in singles.items() if f != best and c <= 1.5 * max(single_best, 1.0)
    ]
    return RecordFit(
        fitted,
        changes,
        base,
        _chi2(r1),
        _rms(r0, sigma),
        _rms(r1, sigma),
        alternatives,
        equally_good,
        replays.evaluations,
    )


def _chi2(r: np.ndarray) -> float:
    """Mean square of a weighted residual (per reading, in units of the sensor's RMS error)."""
    return float(np.mean(r * r))


def _fit_ranges(
    model: Problem, candidates: tuple[Candidate, ...], amplitude: float, frequency: float
) -> dict[str, tuple[float, float, float]]:
    """Field: its value in ``model`` and its bounds, for each candidate that can be fitted
    (:func:`_bounds`; ``amplitude`` [V], ``frequency`` [Hz])."""
    ranges = {}
    for cand in candidates:
        b = _bounds(model, cand, amplitude, frequency)
        if b is not None:
            ranges[cand.field] = b
    return ranges


class _Replays:
    """The record's weighted residual under a model's replay, counted, and the least-squares
    fit of some fields of ``model`` on a log scale within their ``ranges`` (field: value,
    low, high)."""

    def __init__(
        self,
        model: Problem,
        dirs: np.ndarray,
        amps: np.ndarray,
        readings: np.ndarray,
        period: float,
        sigma: np.ndarray,
        ranges: dict[str, tuple[float, float, float]],
    ) -> None:
        self.model = model
        self.dirs, self.amps, self.readings = dirs, amps, readings
        self.period = period
        self.sigma = sigma
        self.ranges = ranges
        self.evaluations = 0

    def residual(self, problem: Problem) -> np.ndarray:
        """The readings' disagreement with ``problem``'s replay, in units of ``sigma``."""
        self.evaluations += 1
        try:
            poses = replay(problem, self.dirs, self.amps, self.period)
        except Exception:  # a parameter set the model cannot run: far off
            return np.full(self.sigma.size, 1e6)
        return ((poses[1:] - self.readings[1:]) / self.sigma).ravel()

    def with_logs(self, fields: list[str], logs: np.ndarray) -> Problem:
        """The model with ``fields`` set to the exponentials of ``logs``."""
        return self.model.with_values(
            {f: float(math.exp(x)) for f, x in zip(fields, logs, strict=True)}
        )

    def solve(self, fields: list[str], start: np.ndarray) -> Any:
        """The least-squares fit of ``fields`` (their logarithms, from ``start``)."""
        from scipy.optimize import least_squares

        ranges = self.ranges
        lo = np.array([math.log(ranges[f][1]) for f in fields])
        hi = np.array([math.log(ranges[f][2]) for f in fields])
        x0 = np.clip(start, lo + 1e-9, hi - 1e-9)

        def fun(x: np.ndarray) -> np.ndarray:
            return self.residual(self.with_logs(fields, x))

        sol = least_squares(
            fun, x0, bounds=(lo, hi), method="trf", diff_step=1e-4, xtol=1e-6, max_nfev=40
        )
        return sol


def _refined(replays: _Replays, current: Problem, prefer: tuple[str, ...]) -> Any:
    """A re-fit: the fields fitted before, refined locally from ``current``'s values (a few
    replays); None if that leaves the record unexplained."""
    x0 = np.array([math.log(float(current.get(f))) for f in prefer])
    refined = replays.solve(list(prefer), x0)
    if _chi2(refined.fun) > CHI2_LIMIT:
        return None
    return refined


def _single_fits(replays: _Replays) -> dict[str, tuple[float, Any]]:
    """Field: the mean square residual and the fit of each candidate alone (the best start
    on a coarse grid, then least squares)."""
    singles: dict[str, tuple[float, Any]] = {}
    for field, (v0, lo, hi) in replays.ranges.items():
        grid = np.linspace(math.log(lo), math.log(hi), 7)
        grid = np.append(grid, math.log(v0))
        scores = [_chi2(replays.residual(replays.with_logs([field], np.array([g])))) for g in grid]
        start = grid[int(np.argmin(scores))]
        sol = replays.solve([field], np.array([start]))
        singles[field] = (_chi2(sol.fun), sol)
    return singles


def _more_fields(
    replays: _Replays, fields: list[str], score: float, sol: Any, max_fields: int
) -> tuple[list[str], Any]:
    """The fields and fit after adding parameters (up to ``max_fields``), one at a time,
    while the record stays unexplained and the next one explains much more of it."""
    ranges = replays.ranges
    while len(fields) < max_fields and score > CHI2_LIMIT:
        trials = {}
        for field in ranges:
            if field in fields:
                continue
            start = np.append(sol.x, math.log(ranges[field][0]))
            s2 = replays.solve([*fields, field], start)
            trials[field] = (_chi2(s2.fun), s2)
        if not trials:
            break
        nxt = min(trials, key=lambda f: trials[f][0])
        if trials[nxt][0] > EXPLAINS * score:
            break
        fields.append(nxt)
        score, sol = trials[nxt]
    return fields, sol


def _log_sigmas(sol: Any, n_fields: int) -> list[float]:
    """Standard errors of the fitted logarithms, from the Jacobian at the optimum and the
    residual's own scale (NaN if they cannot be computed)."""
    rel_sigma = [float("nan")] * n_fields
    try:
        J = np.asarray(sol.jac)
        dof = max(1, len(sol.fun) - n_fields)
        s2 = float(np.sum(sol.fun**2)) / dof
        cov = np.linalg.pinv(J.T @ J) * max(s2, 1.0)
        rel_sigma = [float(math.sqrt(max(cov[i, i], 0.0))) for i in range(n_fields)]
    except (ValueError, np.linalg.LinAlgError):
        pass
    return rel_sigma


def _changes(current: Problem, ranges: dict, fields: list[str], sol: Any) -> dict[str, dict]:
    """:attr:`RecordFit.fields`: each fitted field from ``current``'s value to the fit's
    (6 significant digits), with its bounds and standard error."""
    rel_sigma = _log_sigmas(sol, len(fields))
    changes = {}
    for i, f in enumerate(fields):
        v0, lo, hi = ranges[f]
        changes[f] = {
            "from": float(current.get(f)),
            "to": float(f"{math.exp(sol.x[i]):.6g}"),
            "low": lo,
            "high": hi,
            "relative_sigma": rel_sigma[i],
        }
    return changes


def _rms(r: np.ndarray, sigma: np.ndarray) -> list[float]:
    """RMS residual per axis in the units of the axis, from the weighted residual."""
    d = r.reshape(-1, 3) * sigma
    return [float(v) for v in np.sqrt(np.mean(d * d, axis=0))]


class LoopIdentifier:
    """What :func:`~frictionstage.control.runloop.run_closed_loop` asks, at the start of a
    cycle, for a controller to go on with: the record checked against the model at
    :data:`CHECK_CYCLES` and on a fault, fitted when they disagree (:func:`fit_record`),
    and a controller on the re-identified model, warm-started from the run; or None.

    Parameters
    ----------
    model : Problem
        The controller's model (with the loop's drive).
    settings : LoopSettings
        The loop's drive.
    sensor : PositionSensor
        The sensor (its RMS error is the noise the record is judged against).
    records : Any
        The run's per-cycle records (``dirs``, ``amps`` and ``meas`` rows).
    """

    def __init__(
        self, model: Problem, settings: LoopSettings, sensor: PositionSensor, records: Any
    ) -> None:
        self.model = model
        self.original = model
        self.settings = settings
        self.sensor = sensor
        self.records = records
        #: Each check of the record: the cycle, the mean square residual per reading and
        #: whether it was beyond :data:`CHI2_LIMIT`.
        self.checks: list[dict] = []
        #: Each fit: the cycle, why, the fields fitted (from, to, bounds, standard error),
        #: the residual before and after, whether it was taken, the wall time and, if
        #: taken, the fitted model as TOML.
        self.fits: list[dict] = []
        self._next = 0

    def due(self, k: int, fault: bool) -> bool:
        """Whether cycle ``k`` checks the record (a fault always does, while fits remain)."""
        if len(self.fits) >= MAX_FITS or k < 1:
            return False
        if fault:
            # a fault at a cycle whose record was just fitted has nothing new to tell
            fresh = not (self.fits and self.fits[-1]["cycle"] == k)
            return k <= MAX_FIT_CYCLES and fresh
        return self._next < len(CHECK_CYCLES) and k >= CHECK_CYCLES[self._next]

    def __call__(self, ctrl: PoseController, k: int, fault: bool = False) -> PoseController | None:
        while self._next < len(CHECK_CYCLES) and k >= CHECK_CYCLES[self._next]:
            self._next += 1
        history = ctrl.history
        covered = sum(min(n, k - k0) for k0, n, _ in history if k0 < k)
        if covered != k:
            return None  # the run outgrew the controller's history: no warm start
        rec = self.records
        settings = self.settings
        t_start = time.perf_counter()
        dirs, amps, readings = rec.dirs[:k], rec.amps[:k], rec.meas[: k + 1]
        sigma = _sigma(self.sensor, readings)[1:]
        try:
            poses = replay(self.model, dirs, amps, settings.period)
        except Exception:
            return None
        r = ((poses[1:] - readings[1:]) / sigma).ravel()
        chi2 = float(np.mean(r * r))
        beyond = chi2 > CHI2_LIMIT
        self.checks.append({"cycle": k, "chi2_per_reading": chi2, "beyond_noise": beyond})
        if not beyond:
            return None
        # a re-fit refines what the last fit found, unless that fit could not tell its
        # fields from others (a short record: a gain error alone is explained as well by
        # the contact stiffness as by the gap); then every candidate is tried again
        taken = [e for e in self.fits if e["taken"]]
        prefer = ()
        if taken and not taken[-1]["equally_good"]:
            prefer = tuple(taken[-1]["changed"])
        fit = fit_record(
            self.original, dirs, amps, readings, settings.period, self.sensor,
            amplitude=settings.max_amplitude, prefer=prefer, start=self.model,
            max_fields=1 if k < SHORT_RECORD else 2,
        )  # fmt: skip
        entry = {
            "cycle": k,
            "reason": ctrl.fault
            if fault and ctrl.fault
            else (
                f"the model's replay of the run's drive disagrees with the sensor: mean "
                f"square residual {chi2:.3g} per reading in units of the sensor's noise "
                f"(beyond {CHI2_LIMIT:g})"
            ),
            "fault": ctrl.fault if fault else None,
            "changed": fit.fields,
            "chi2_before": fit.chi2_before,
            "chi2_after": fit.chi2_after,
            "rms_residual_before": fit.rms_before,
            "rms_residual_after": fit.rms_after,
            "alternatives_chi2": fit.alternatives,
            "equally_good": fit.equally_good,
            "replays": fit.evaluations,
            "taken": False,
        }
        self.fits.append(entry)
        new = None
        if fit.explains:
            try:
                reduced = identify(
                    fit.problem,
                    amplitude=settings.max_amplitude,
                    frequency=settings.frequency,
                    ellipse_ratio=settings.ellipse_ratio,
                )
            except ParameterError as exc:
                entry["refused"] = str(exc)
            else:
                new = ctrl.with_model(reduced)
                new.warm_start(readings, history)
                entry["taken"] = True
                entry["model"] = fit.problem.to_toml_string()
                entry["prediction_error_after"] = reduced.validation
                self.model = fit.problem
        entry["seconds"] = time.perf_counter() - t_start
        return new
