"""The fit: weighted least squares of the model to the experiments, and what the data say.

The free parameters are problem fields by dotted path (``parameters.contact_stiffness`` or
``kz``, ``model.friction.mu_s``, ``drive.amplitude``, ``model.external_load[0]``), each with
optional bounds; a positive quantity is fitted in log coordinates ``u = ln(p / p0)`` by
default, any other in ``u = (p - p0) / s`` (``s``: the start's magnitude, else the bounds'
width, else 1), so that one unit of ``u`` is about 100 % of the value either way.

The residuals are ``(measured - model) / sigma`` for every sample of every channel of the
experiments that are not held back.  ``scipy.optimize.least_squares`` (trust-region
reflective, within the bounds) minimises their sum of squares, ``chi2``, with a Jacobian
by central differences (step ``h`` in ``u``, one-sided at a bound) whose perturbed problems
are run together on a scheduler (:class:`~frictionstage.identify.evaluate.Evaluator`).

At the optimum, with ``J`` the Jacobian of the weighted residuals in ``u``:

- the singular value decomposition ``J = U S V^T`` gives the directions in parameter space
  the data determine (``1 / s_i``: the standard error along direction ``v_i``); a direction
  with ``s_i <= rank_rtol * s_max`` is *structurally* undetermined (the data depend on the
  parameters only through a combination: moving along ``v_i`` changes nothing), and a
  direction whose standard error exceeds ``max_error`` (in ``u``: 1 is a factor e for a
  log-scaled parameter) is *practically* undetermined;
- the covariance is ``C = V_r S_r^-2 V_r^T`` over the directions that are not structurally
  undetermined: the standard errors and correlations under the *stated* noise (not scaled
  by ``chi2/dof``; ``stderr_scaled`` in ``fit.json`` is, for when the stated noise is not
  trusted);
- the optimiser minimises ``chi2 + |u / prior_sd|^2``: a weak prior (``prior_sd`` 10 in
  ``u``, a factor 22,000) keeps the combinations the data cannot see near the start instead
  of letting the optimiser wander along them to absurd values; a determined direction
  with singular value ``s`` moves by a fraction ``1 / (1 + s^2 prior_sd^2)`` of its
  distance to the start, nothing for any ``s`` worth reporting.  ``chi2``, the Jacobian
  and the errors are the data's alone;
- the optimiser stops once its steps are small, somewhere along a structurally
  undetermined direction (where only the prior's weak pull acts); the fitted point is then
  moved along those directions to the prior's minimum, the point nearest the start, when
  ``chi2`` is no worse there (:func:`_nearest_the_start`), so the values written do not
  depend on where the optimiser's path stopped;
- a parameter is *not identifiable* when a structurally undetermined direction involves it
  (|v_ik| > 0.1) or its own standard error exceeds ``max_error``; its value is then not
  reported as an estimate, and the combinations that are determined are named.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from frictionstage.identify.evaluate import Evaluator
from frictionstage.identify.experiments import (
    Experiment,
    ExperimentSet,
    load_experiments,
)
from frictionstage.identify.identifiability import INVOLVED, MAX_ERROR, RANK_RTOL, _analyse

# the analysis's helpers lived in this module; they are importable from it still
from frictionstage.identify.identifiability import _exponent_text as _exponent_text
from frictionstage.identify.identifiability import _name_combination as _name_combination
from frictionstage.identify.parameters import FreeParameter, canonical_path, parse_free
from frictionstage.identify.results import (
    LINEAR_REACH,
    ChannelFit,
    Combination,
    Direction,
    FitResult,
    ParameterEstimate,
    Profile,
    ValidationResult,
)
from frictionstage.params import ParameterError

__all__ = ["FitError", "fit", "RANK_RTOL", "MAX_ERROR", "INVOLVED", "FD_STEP", "PRIOR_SD"]


#: Finite-difference step in u.
FD_STEP = 1e-3
#: Standard deviation in u of the weak prior that keeps undetermined combinations near the
#: start (10: a factor 22,000 for a log-scaled parameter).
PRIOR_SD = 10.0


class FitError(RuntimeError):
    """The fit cannot be done (the model cannot be run at the start, say)."""


# ---------------------------------------------------------------------------- the fit
class _Model:
    """Residuals and Jacobians of the fitted experiments at points u, through an Evaluator."""

    def __init__(
        self,
        experiments: Sequence[Experiment],
        free: Sequence[FreeParameter],
        evaluator: Evaluator,
        step: float,
    ) -> None:
        self.experiments = list(experiments)
        self.free = list(free)
        self.evaluator = evaluator
        self.step = step
        self.measured = np.concatenate([e.measured() for e in self.experiments])
        self.sigma = np.concatenate([e.sigmas() for e in self.experiments])
        self._cache: dict[bytes, np.ndarray] = {}
        lo, hi = zip(*(f.u_bounds() for f in free), strict=True) if free else ((), ())
        self.lower = np.asarray(lo, dtype=float)
        self.upper = np.asarray(hi, dtype=float)

    def values(self, u: np.ndarray) -> dict[str, float]:
        return {f.path: f.from_u(float(x)) for f, x in zip(self.free, u, strict=True)}

    def problems(self, u: np.ndarray, experiments: Sequence[Experiment] | None = None) -> list:
        values = self.values(u)
        return [e.problem.with_values(values) for e in (experiments or self.experiments)]

    def residuals_many(self, points: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The weighted residuals at each point (NaN where the model failed)."""
        todo: list[tuple[int, np.ndarray]] = []
        for k, u in enumerate(points):
            if u.tobytes() not in self._cache:
                todo.append((k, u))
        tasks = []
        for _, u in todo:
            for p, e in zip(self.problems(u), self.experiments, strict=True):
                tasks.append((p, e))
        results = self.evaluator.run(tasks) if tasks else []
        n_e = len(self.experiments)
        for j, (_, u) in enumerate(todo):
            parts = []
            for i, e in enumerate(self.experiments):
                r = results[j * n_e + i]
                if r["status"] != 0:
                    self.last_error = f"experiment {e.name!r}: {r['error']}"
                    parts.append(np.full(e.n_data, np.nan))
                else:
                    parts.append(np.asarray(r["values"]))
            model = np.concatenate(parts)
            self._cache[u.tobytes()] = (self.measured - model) / self.sigma
        return [self._cache[u.tobytes()] for u in points]

    def residuals(self, u: np.ndarray) -> np.ndarray:
        r = self.residuals_many([np.asarray(u, dtype=float)])[0]
        if not np.all(np.isfinite(r)):
            # a failed run is a very bad point, not an end of the fit
            return np.where(np.isfinite(r), r, 1e6)
        return r

    def jacobian(self, u: np.ndarray, columns: Sequence[int] | None = None) -> np.ndarray:
        """d residuals / d u by central differences (one-sided at a bound)."""
        u = np.asarray(u, dtype=float)
        cols = list(range(len(u))) if columns is None else list(columns)
        points: list[np.ndarray] = [u]
        plan = []
        for k in cols:
            h = self.step
            up, down = u.copy(), u.copy()
            up[k] += h
            down[k] -= h
            # (column, index of the upper point, index of the lower point, their distance)
            if up[k] > self.upper[k]:
                plan.append((k, 0, len(points), h))  # backward: u and u - h
                points.append(down)
            elif down[k] < self.lower[k]:
                plan.append((k, len(points), 0, h))  # forward: u + h and u
                points.append(up)
            else:
                plan.append((k, len(points), len(points) + 1, 2 * h))
                points.extend((up, down))
        values = self.residuals_many(points)
        jac = np.zeros((self.measured.size, len(cols)))
        for c, (_, i_plus, i_minus, span) in enumerate(plan):
            jac[:, c] = (values[i_plus] - values[i_minus]) / span
        return np.where(np.isfinite(jac), jac, 0.0)


def _nearest_the_start(
    model: Any, u: np.ndarray, jac: np.ndarray, chi2: float, rank_rtol: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """The fitted point moved along the directions the data cannot see (the Jacobian's
    structural null space, as :func:`_analyse` finds it) to the point nearest the start
    (``u = 0``: the prior's minimum along them), when ``chi2`` is no worse there: the values
    written for parameters of which only a combination is determined are the start's,
    shared out (a product's change split evenly between its factors on the log scale), not
    wherever the optimiser's path along the flat direction stopped.  Returns ``(u,
    jacobian, chi2)`` at the point taken."""
    if u.size == 0:
        return u, jac, chi2
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    s_max = float(s.max()) if s.size else 0.0
    if s_max <= 0.0:
        return u, jac, chi2
    null = vt[s <= rank_rtol * s_max]
    if null.size == 0:
        return u, jac, chi2
    moved = np.clip(u - null.T @ (null @ u), model.lower, model.upper)
    if np.linalg.norm(moved - u) <= 1e-12 * max(1.0, float(np.linalg.norm(u))):
        return u, jac, chi2
    r = model.residuals(moved)
    chi2_moved = float(r @ r) if np.all(np.isfinite(r)) else math.inf
    # no worse than statistically nothing: a chi2 change far below one (and far above the
    # rounding of chi2 itself)
    if chi2_moved > chi2 + 1e-3:
        return u, jac, chi2
    return moved, model.jacobian(moved), chi2_moved


def _channel_fits(
    experiments: Sequence[Experiment],
    results: Sequence[dict],
    held: bool,
) -> list[ChannelFit]:
    out = []
    for e, r in zip(experiments, results, strict=True):
        model = np.asarray(r["values"]) if r["status"] == 0 else np.full(e.n_data, np.nan)
        pos = 0
        for c in e.channels:
            x, xlabel, xunit = c.x()
            for col in c.values:
                n = c.n_rows
                out.append(
                    ChannelFit(
                        e.name, c.name, c.kind.name, col, c.kind.unit(col), x, xlabel, xunit,
                        c.values[col], model[pos : pos + n], c.sigma[col], held,
                    )
                )  # fmt: skip
                pos += n
    return out


def fit(
    experiments: ExperimentSet | str | Any,
    free: Sequence[str | FreeParameter],
    *,
    starts: Mapping[str, float] | None = None,
    validate: ExperimentSet | str | Any | None = None,
    profile: Sequence[str] = (),
    profile_points: int = 9,
    scheduler: str = "local",
    workers: int | None = None,
    step: float = FD_STEP,
    max_iterations: int = 50,
    rank_rtol: float = RANK_RTOL,
    max_error: float = MAX_ERROR,
    prior_sd: float | None = PRIOR_SD,
    progress: Any = None,
) -> FitResult:
    """Fit the free parameters to the experiments (see the module docstring).

    Parameters
    ----------
    experiments : ExperimentSet or path
        The experiment file (:func:`~frictionstage.identify.experiments.load_experiments`)
        or its parsed experiments.  Experiments marked ``validate = true`` are held back.
    free : sequence of str or FreeParameter
        ``NAME``, ``NAME=LO:HI`` or ``NAME=LO:HI:log|linear`` (as ``--free``).
    starts : mapping, optional
        Starting values by name [unit] (default: the experiment file's common problem).
    validate : ExperimentSet or path, optional
        More held-back experiments, predicted with the fitted values.
    profile : sequence of str
        Free parameters whose chi2 profile is computed (``profile_points`` values each, over
        +-3 standard errors, or the bounds for one that is not identifiable).
    scheduler, workers
        Where the model runs (:class:`~frictionstage.identify.evaluate.Evaluator`).
    step : float
        Finite-difference step in the fit's coordinates (1e-3: 0.1 % of a log-scaled value).
    max_iterations : int
        Largest number of residual evaluations of the optimiser (each a run of every
        experiment; a Jacobian costs two per free parameter more).
    rank_rtol, max_error : float
        The identifiability thresholds (module docstring).
    prior_sd : float or None
        The weak prior's standard deviation in u (module docstring; None: no prior).
    progress
        As :mod:`frictionstage.progress`, in model runs.

    Returns
    -------
    FitResult

    Raises
    ------
    ParameterError
        For a bad free parameter, one set by an experiment itself, or no experiment to fit.
    FitError
        When the model cannot be run at the start.
    """
    t_start = time.perf_counter()
    exps, fitted_exps, held = _experiments_to_fit(experiments, validate)
    params = _free_parameters(exps, free, starts, profile, (*fitted_exps, *held))
    meter, on_case = _run_meter(progress, len(params), len(fitted_exps), max_iterations)
    evaluator = Evaluator(scheduler, workers, on_case=on_case)
    try:
        with evaluator:
            model = _Model(fitted_exps, params, evaluator, step)
            weight = np.full(len(params), 0.0 if prior_sd is None else 1.0 / prior_sd)
            sol = _optimise(model, weight, max_iterations, meter)
            u_best = np.asarray(sol.x, dtype=float)
            r_best = model.residuals(u_best)
            jac_best = model.jacobian(u_best)
            chi2 = float(r_best @ r_best)
            u_best, jac_best, chi2 = _nearest_the_start(model, u_best, jac_best, chi2, rank_rtol)
            unused = exps.base.model.unused_parameters()
            estimates, corr, directions, combos, dof = _analyse(
                jac_best, u_best, params, model.lower, model.upper, chi2,
                model.measured.size, rank_rtol, max_error, unused,
            )  # fmt: skip
            directions, estimates, combos = _check_linearity(
                model, u_best, chi2, jac_best, directions, estimates, combos
            )
            problems, results = _run_fitted(evaluator, model.values(u_best), (*fitted_exps, *held))
            n_fitted = len(fitted_exps)
            channels = _channel_fits(fitted_exps, results[:n_fitted], False)
            channels += _channel_fits(held, results[n_fitted:], True)
            validation = _validation(held, results[n_fitted:])
            profiles = []
            for name in profile:
                k = next(i for i, fp in enumerate(params) if fp.path == canonical_path(name))
                profiles.append(
                    _profile(
                        model, u_best, k, estimates[k], chi2, profile_points, max_iterations, weight
                    )
                )
            describe = evaluator.describe()
    finally:
        meter.close()
    base_problem = exps.base.with_values(model.values(u_best))
    return FitResult(
        estimates=estimates,
        correlation=corr,
        directions=directions,
        combinations=combos,
        chi2=chi2,
        dof=dof,
        n_data=int(model.measured.size),
        channels=tuple(channels),
        validation=tuple(validation),
        profiles=tuple(profiles),
        problem=base_problem,
        experiment_problems={
            e.name: p for e, p in zip((*fitted_exps, *held), problems, strict=True)
        },
        durations={e.name: e.duration for e in (*fitted_exps, *held)},
        schedules={e.name: e.schedule for e in (*fitted_exps, *held) if e.schedule is not None},
        evaluations=evaluator.evaluations,
        wall_time_s=time.perf_counter() - t_start,
        optimizer=f"{sol.message} ({sol.nfev} residual and {sol.njev} Jacobian evaluations)",
        scheduler=describe,
        converged=bool(sol.status > 0),
        settings={
            "step_u": step,
            "jacobian": "central differences (one-sided at a bound)",
            "rank_rtol": rank_rtol,
            "max_error_u": max_error,
            "max_iterations": max_iterations,
            "prior_sd_u": prior_sd,
            "experiments_fitted": [e.name for e in fitted_exps],
            "experiments_held_back": [e.name for e in held],
        },  # fmt: skip
    )


def _experiments_to_fit(
    experiments: ExperimentSet | str | Any, validate: ExperimentSet | str | Any | None
) -> tuple[ExperimentSet, list[Experiment], list[Experiment]]:
    """The experiment set, its experiments to fit, and the experiments held back (the set's
    own marked ``validate = true``, then every one of ``validate``)."""
    exps = experiments if isinstance(experiments, ExperimentSet) else load_experiments(experiments)
    held = list(exps.held_back)
    if validate is not None:
        vs = validate if isinstance(validate, ExperimentSet) else load_experiments(validate)
        held += list(vs.experiments)
    fitted_exps = list(exps.fitted)
    if not fitted_exps:
        raise ParameterError(f"{exps.source}: every experiment is held back (validate = true)")
    return exps, fitted_exps, held


def _free_parameters(
    exps: ExperimentSet,
    free: Sequence[str | FreeParameter],
    starts: Mapping[str, float] | None,
    profile: Sequence[str],
    experiments: Sequence[Experiment],
) -> list[FreeParameter]:
    """The free parameters, checked: each named once, every start and profile a free one's,
    and none set by one of the ``experiments`` itself or refused by its problem."""
    params = [f if isinstance(f, FreeParameter) else parse_free(exps.base, f, starts) for f in free]
    if not params:
        raise ParameterError("--free: name at least one free parameter")
    for name in starts or {}:
        if not any(canonical_path(name) == fp.path for fp in params):
            raise ParameterError(f"--start {name}: not a free parameter (give it --free too)")
    seen: set[str] = set()
    for fp in params:
        if fp.path in seen:
            raise ParameterError(f"--free {fp.given or fp.path}: given twice")
        seen.add(fp.path)
        for e in experiments:
            if fp.path in {canonical_path(p) for p in e.set_paths}:
                raise ParameterError(
                    f"--free {fp.given or fp.path}: experiment {e.name!r} sets {fp.path} "
                    "itself; a free parameter takes one value in every experiment"
                )
            try:
                e.problem.with_values({fp.path: fp.start})
            except ParameterError as exc:
                raise ParameterError(f"--free {fp.given}: experiment {e.name!r}: {exc}") from None
    for name in profile:
        if not any(canonical_path(name) == fp.path for fp in params):
            raise ParameterError(f"--profile {name}: not a free parameter")
    return params


def _run_meter(
    progress: Any, n_free: int, n_fitted: int, max_iterations: int
) -> tuple[Any, Callable[[], None]]:
    """The fit's progress meter in model runs, against an estimate of their number that is
    raised when passed, and the callback that counts one run."""
    from frictionstage.progress import progress_meter

    per_jac = 2 * n_free * n_fitted
    estimate_total = (max_iterations // 4 + 2) * (n_fitted + per_jac)
    meter = progress_meter(progress, total=estimate_total, unit="run", desc="fit")
    done = [0]

    def on_case() -> None:
        done[0] += 1
        if done[0] > meter.total:
            meter.total = done[0] * 1.5
        meter.update(done[0])

    return meter, on_case


def _optimise(model: _Model, weight: np.ndarray, max_iterations: int, meter: Any) -> Any:
    """``scipy.optimize.least_squares`` (trust-region reflective, within the bounds) from the
    start ``u = 0`` on the weighted residuals and the weak prior's ``weight * u``; a log
    meter notes each iteration's chi2.  Returns the optimiser's result.

    Raises
    ------
    FitError
        When the model cannot be run at the start.
    """
    from scipy.optimize import least_squares

    from frictionstage.progress import LogProgress

    u0 = np.zeros(len(model.free))
    r0 = model.residuals_many([u0])[0]
    if not np.all(np.isfinite(r0)):
        raise FitError(
            "the model cannot be run at the start values: " + getattr(model, "last_error", "")
        )
    iteration = [0]

    def fun(u: np.ndarray) -> np.ndarray:
        return np.concatenate((model.residuals(u), weight * u))

    def jac(u: np.ndarray) -> np.ndarray:
        iteration[0] += 1
        r = model.residuals(u)
        if isinstance(meter, LogProgress):
            meter.note(
                f"fit: iteration {iteration[0]}, chi2 = {float(r @ r):.6g} "
                f"({model.measured.size} values)"
            )
        return np.vstack((model.jacobian(u), np.diag(weight)))

    return least_squares(
        fun, u0, jac=jac, bounds=(model.lower, model.upper), method="trf",
        x_scale=1.0, xtol=1e-10, ftol=1e-12, gtol=1e-10, max_nfev=max_iterations,
    )  # fmt: skip


def _run_fitted(
    evaluator: Evaluator, values: Mapping[str, float], experiments: Sequence[Experiment]
) -> tuple[list, list[dict]]:
    """The experiments' problems with the fitted values, and their runs."""
    problems = [e.problem.with_values(values) for e in experiments]
    return problems, evaluator.run(list(zip(problems, experiments, strict=True)))


def _validation(held: Sequence[Experiment], results: Sequence[dict]) -> list[ValidationResult]:
    """How the fitted model predicts each held-back experiment: chi2 and the RMS of the
    weighted residuals, and whether chi2 is within the noise."""
    validation = []
    for e, r in zip(held, results, strict=True):
        if r["status"] != 0:
            validation.append(
                ValidationResult(e.name, e.n_data, math.nan, math.nan, False, r["error"])
            )
            continue
        z = (e.measured() - np.asarray(r["values"])) / e.sigmas()
        chi2_v = float(z @ z)
        rms = math.sqrt(chi2_v / z.size)
        # a prediction within its noise: chi2 of n values within 3 sd of n
        ok = chi2_v <= z.size + 3.0 * math.sqrt(2.0 * z.size)
        status = "" if ok else "the prediction misses the data beyond their noise"
        validation.append(ValidationResult(e.name, e.n_data, chi2_v, rms, ok, status))
    return validation


def _check_linearity(
    model: _Model,
    u: np.ndarray,
    chi2: float,
    jac: np.ndarray,
    directions: tuple[Direction, ...],
    estimates: tuple[ParameterEstimate, ...],
    combos: tuple[Combination, ...],
) -> tuple[tuple[Direction, ...], tuple[ParameterEstimate, ...], tuple[Combination, ...]]:
    """chi2 :data:`LINEAR_REACH` standard errors either side of the optimum along each
    determined direction, the other directions refitted by one Gauss-Newton step (with the
    Jacobian at the optimum): the profile along that direction, ``LINEAR_REACH^2`` more
    than the minimum if the model is linear over its errors.  Parameters taking part
    (component above :data:`INVOLVED`) in a direction that fails are marked unreliable, and
    the combinations of them."""
    vt = np.asarray([d.vector for d in directions])
    usable = [j for j, d in enumerate(directions) if d.kind != "structural"]
    points, index, perps = [], [], []
    for i, d in enumerate(directions):
        if d.kind != "determined":
            continue
        step = LINEAR_REACH * d.stderr * vt[i]
        others = vt[[j for j in usable if j != i]]
        for sign in (1.0, -1.0):
            p = u + sign * step
            if np.all(p >= model.lower) and np.all(p <= model.upper):
                points.append(p)
                index.append(i)
                perps.append(others)
    if not points:
        return directions, estimates, combos
    first = model.residuals_many(points)
    refit = []
    for p, r, others in zip(points, first, perps, strict=True):
        if others.size and np.all(np.isfinite(r)):
            delta = np.linalg.lstsq(jac @ others.T, -r, rcond=None)[0]
            refit.append(np.clip(p + others.T @ delta, model.lower, model.upper))
        else:
            refit.append(p)
    second = model.residuals_many(refit)
    found: dict[int, list[float]] = {}
    for i, r0, r1 in zip(index, first, second, strict=True):
        best = min((float(r @ r) for r in (r0, r1) if np.all(np.isfinite(r))), default=math.nan)
        if math.isfinite(best):
            found.setdefault(i, []).append(best - chi2)
    out = list(directions)
    for i, deltas in found.items():
        pair = (deltas[0], deltas[-1])
        out[i] = dataclasses.replace(out[i], delta_chi2=pair)
    bad = [d for d in out if not d.linear]
    marked = []
    for k, e in enumerate(estimates):
        if e.identifiable and any(abs(d.vector[k]) > INVOLVED for d in bad):
            note = "linearised error unreliable: the model is nonlinear over it (see a profile)"
            e = dataclasses.replace(e, reliable=False, note=note)
        marked.append(e)
    paths = [fp.path for fp in model.free]
    checked = []
    for c in combos:
        ks = [paths.index(p) for p in c.parameters]
        if c.value is not None and any(abs(d.vector[k]) > INVOLVED for d in bad for k in ks):
            c = dataclasses.replace(c, reliable=False)
        checked.append(c)
    return tuple(out), tuple(marked), tuple(checked)


def _profile(
    model: _Model,
    u_best: np.ndarray,
    k: int,
    est: ParameterEstimate,
    chi2_min: float,
    points: int,
    max_iterations: int,
    weight: np.ndarray,
) -> Profile:
    """chi2 with parameter ``k`` held at values around the optimum, the others refitted."""
    from scipy.optimize import least_squares

    fp = model.free[k]
    if est.identifiable and est.stderr:
        su = est.stderr / abs(est.value) if fp.scale == "log" else est.stderr / fp.typical
        # an unreliable linearised error says little about the scale: look wider
        span = 3.0 * su if est.reliable else max(3.0 * su, 1.0)
    else:
        span = 2.0
    lo = max(model.lower[k], u_best[k] - span)
    hi = min(model.upper[k], u_best[k] + span)
    grid = np.unique(np.append(np.linspace(lo, hi, max(3, points)), u_best[k]))
    others = [i for i in range(len(u_best)) if i != k]
    centre_index = int(np.argmin(np.abs(grid - u_best[k])))
    found: dict[int, float] = {}
    # outwards from the optimum in both directions, each refit starting from the last one's
    # answer, so that the profile follows a curved valley
    for branch in (range(centre_index, len(grid)), range(centre_index, -1, -1)):
        x0 = u_best[others]
        for g in branch:
            u = u_best.copy()
            u[k] = grid[g]
            if others:

                def fun(x: np.ndarray, u=u) -> np.ndarray:
                    full = u.copy()
                    full[others] = x
                    return np.concatenate((model.residuals(full), weight[others] * x))

                def jac(x: np.ndarray, u=u) -> np.ndarray:
                    full = u.copy()
                    full[others] = x
                    return np.vstack((model.jacobian(full, others), np.diag(weight[others])))

                sol = least_squares(
                    fun, x0, jac=jac,
                    bounds=(model.lower[others], model.upper[others]), method="trf",
                    xtol=1e-10, ftol=1e-12, gtol=1e-10, max_nfev=max_iterations,
                )  # fmt: skip
                x0 = sol.x
                u[others] = sol.x
            r = model.residuals(u)  # the data's chi2, without the prior
            chi2_here = float(r @ r)
            found[int(g)] = min(chi2_here, found.get(int(g), math.inf))
    chi = np.asarray([found[i] for i in range(len(grid))])
    cmin = min(chi2_min, float(chi.min()))
    values = np.asarray([fp.from_u(float(g)) for g in grid])
    delta = chi - cmin
    centre = int(np.argmin(chi))

    def crossing(indices: range) -> float | None:
        prev = centre
        for i in indices:
            if delta[i] > 1.0:
                a, b = delta[prev], delta[i]
                t = (1.0 - a) / (b - a) if b != a else 0.0
                return float(values[prev] + t * (values[i] - values[prev]))
            prev = i
        return None

    lo_x, hi_x = crossing(range(centre - 1, -1, -1)), crossing(range(centre + 1, len(grid)))
    notes = []
    inside = delta <= 1.0
    for side, indices in (
        ("below", range(centre - 1, -1, -1)),
        ("above", range(centre + 1, len(grid))),
    ):
        seen_out = False
        for i in indices:
            if not inside[i]:
                seen_out = True
            elif seen_out:
                notes.append(
                    f"delta chi2 falls below 1 again {side} it (at {values[i]:.6g}): the data "
                    "allow another region, the interval is not one piece"
                )
                if side == "below":
                    lo_x = None
                else:
                    hi_x = None
                break
    if chi2_min - float(chi.min()) > 1e-6 * max(chi2_min, 1.0):
        notes.append(
            f"the profile found a lower chi2 ({float(chi.min()):.6g} < {chi2_min:.6g}): the "
            "fit's optimum is a local one; start nearer the profile's minimum"
        )
    return Profile(fp.path, values, chi, cmin, (lo_x, hi_x), "; ".join(notes))
