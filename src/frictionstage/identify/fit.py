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
- a parameter is *not identifiable* when a structurally undetermined direction involves it
  (|v_ik| > 0.1) or its own standard error exceeds ``max_error``; its value is then not
  reported as an estimate, and the combinations that are determined are named.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from frictionstage.identify.evaluate import Evaluator
from frictionstage.identify.experiments import (
    Experiment,
    ExperimentSet,
    load_experiments,
)
from frictionstage.params import ParameterError, StageParameters
from frictionstage.problem import Problem

__all__ = [
    "FreeParameter",
    "ParameterEstimate",
    "Combination",
    "Direction",
    "ChannelFit",
    "ValidationResult",
    "Profile",
    "FitResult",
    "FitError",
    "parse_free",
    "free_parameter",
    "fit",
]

#: Singular values below this fraction of the largest are structurally zero.
RANK_RTOL = 1e-6
#: A direction (or parameter) with a standard error above this, in u, is not determined.
MAX_ERROR = 1.0
#: A component of a direction above this makes the parameter part of it.
INVOLVED = 0.1
#: Finite-difference step in u.
FD_STEP = 1e-3

_DRIVE_UNITS = {
    "amplitude": "V", "frequency": "Hz", "ellipse_ratio": "1", "phase_deg": "deg",
    "directions_deg": "deg", "press_voltage": "V", "lateral_amplitude": "V",
}  # fmt: skip
_MODEL_UNITS = {"vertical_damping": "kg/s", "external_load": "N, N, N m"}


class FitError(RuntimeError):
    """The fit cannot be done (the model cannot be evaluated at the start, say)."""


# ---------------------------------------------------------------------------- free parameters
@dataclass(frozen=True)
class FreeParameter:
    """A problem field the fit varies.

    Attributes
    ----------
    path : str
        Dotted path (:meth:`Problem.with_values`); stage parameters by readable name.
    start : float
        The starting value [unit].
    lower, upper : float or None
        Bounds [unit] (None: unbounded; a log-scaled parameter stays positive anyway).
    scale : {"log", "linear"}
        The fit's coordinate for it.
    unit : str
        Its unit.
    given : str
        The name as given (``kz``).
    """

    path: str
    start: float
    lower: float | None = None
    upper: float | None = None
    scale: str = "log"
    unit: str = ""
    given: str = ""

    def __post_init__(self) -> None:
        if self.scale not in ("log", "linear"):
            raise ParameterError(f"--free {self.given}: scale must be log or linear")
        if not math.isfinite(self.start):
            raise ParameterError(f"--free {self.given}: the start {self.start} is not finite")
        if self.scale == "log":
            if not self.start > 0:
                raise ParameterError(
                    f"--free {self.given}: log scaling needs a positive start, got "
                    f"{self.start:g} (give :linear)"
                )
            for b in (self.lower, self.upper):
                if b is not None and not b > 0:
                    raise ParameterError(
                        f"--free {self.given}: log scaling needs positive bounds, got {b:g}"
                    )
        if self.lower is not None and self.upper is not None and not self.upper > self.lower:
            raise ParameterError(
                f"--free {self.given}: the upper bound {self.upper:g} must exceed the lower "
                f"{self.lower:g}"
            )
        if (self.lower is not None and self.start < self.lower) or (
            self.upper is not None and self.start > self.upper
        ):
            raise ParameterError(
                f"--free {self.given}: the start {self.start:g} lies outside the bounds "
                f"{self.lower:g}:{self.upper:g}"
            )

    @property
    def name(self) -> str:
        """The short name: the field (``contact_stiffness``, ``mu_s``, ``amplitude``)."""
        return self.path.split(".", 1)[1] if self.path.startswith("parameters.") else self.path

    @property
    def typical(self) -> float:
        if self.start != 0:
            return abs(self.start)
        if self.lower is not None and self.upper is not None:
            return self.upper - self.lower
        return 1.0

    def to_u(self, value: float) -> float:
        if self.scale == "log":
            return math.log(value / self.start)
        return (value - self.start) / self.typical

    def from_u(self, u: float) -> float:
        if self.scale == "log":
            return self.start * math.exp(u)
        return self.start + self.typical * u

    def u_bounds(self) -> tuple[float, float]:
        lo = -np.inf if self.lower is None else self.to_u(self.lower)
        hi = np.inf if self.upper is None else self.to_u(self.upper)
        return lo, hi

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path, "start": self.start, "lower": self.lower, "upper": self.upper,
            "scale": self.scale, "unit": self.unit,
        }  # fmt: skip


def _canonical_path(name: str) -> str:
    if "." not in name and "[" not in name:
        return f"parameters.{StageParameters.resolve_name(name)}"
    section, _, rest = name.partition(".")
    if section == "parameters" and "." not in rest and "[" not in rest:
        return f"parameters.{StageParameters.resolve_name(rest)}"
    return name


def current_value(problem: Problem, path: str) -> float:
    """The number at ``path`` in ``problem`` (a law parameter also when the law is given by
    name only: its value from the stage).

    Raises
    ------
    ParameterError
        For an unknown path or a field that is not one number.
    """
    try:
        value = problem.get(path)
    except ParameterError:
        if not path.startswith("model.friction."):
            raise
        law = problem.model.law(problem.parameters).to_dict()
        key = path.split(".", 2)[2]
        if key not in law:
            raise ParameterError(
                f"{path}: not a parameter of the {law['law']} law; its parameters: "
                f"{', '.join(k for k in law if k != 'law')}"
            ) from None
        value = law[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{path}: a free parameter must be one number, it is {value!r}")
    return float(value)


def _unit_of(problem: Problem, path: str) -> str:
    section, _, rest = path.partition(".")
    field_name = rest.split("[", 1)[0].split(".", 1)[0]
    if section == "parameters":
        return StageParameters.describe().get(field_name, {}).get("unit", "")
    if section == "drive":
        return _DRIVE_UNITS.get(field_name, "")
    if section == "model" and rest.startswith("friction."):
        cls = problem.model.friction_class
        return cls.parameters().get(rest.split(".", 1)[1], {}).get("unit", "")
    if section == "model":
        unit = _MODEL_UNITS.get(field_name, "")
        return unit.split(", ")[min(2, int(rest[-2]))] if "[" in rest and ", " in unit else unit
    return ""


def free_parameter(
    problem: Problem,
    name: str,
    lower: float | None = None,
    upper: float | None = None,
    *,
    scale: str | None = None,
    start: float | None = None,
) -> FreeParameter:
    """A :class:`FreeParameter` for the field ``name`` of ``problem`` (its start: the
    problem's value unless given; log scaling if it is positive unless ``scale``).

    Raises
    ------
    ParameterError
        Naming the field: unknown, not one number, bounds that do not fit.
    """
    path = _canonical_path(name)
    value = current_value(problem, path) if start is None else float(start)
    if scale is None:
        scale = "log" if value > 0 and (lower is None or lower > 0) else "linear"
    fp = FreeParameter(path, value, lower, upper, scale, _unit_of(problem, path), name)
    try:
        problem.with_values({path: fp.start})
    except ParameterError as exc:
        raise ParameterError(f"--free {name}: {exc}") from None
    return fp


def parse_free(
    problem: Problem, text: str, starts: Mapping[str, float] | None = None
) -> FreeParameter:
    """``NAME``, ``NAME=LO:HI`` or ``NAME=LO:HI:log|linear`` (the CLI's ``--free``).

    Raises
    ------
    ParameterError
        Naming the flag: bad syntax, an unknown field, bounds that do not fit.
    """
    name, eq, spec = text.partition("=")
    name = name.strip()
    if not name:
        raise ParameterError(f"--free {text!r}: expected NAME or NAME=LO:HI")
    lower = upper = None
    scale = None
    if eq:
        parts = [p.strip() for p in spec.split(":")]
        if len(parts) not in (2, 3):
            raise ParameterError(f"--free {text}: expected NAME=LO:HI (or NAME=LO:HI:log|linear)")
        if len(parts) == 3:
            if parts[2] not in ("log", "linear"):
                raise ParameterError(
                    f"--free {text}: the scale must be log or linear, got {parts[2]!r}"
                )
            scale = parts[2]
        try:
            lower = float(parts[0]) if parts[0] else None
            upper = float(parts[1]) if parts[1] else None
        except ValueError:
            raise ParameterError(f"--free {text}: the bounds must be numbers") from None
    start = None
    if starts:
        for key, value in starts.items():
            if _canonical_path(key) == _canonical_path(name):
                start = float(value)
    try:
        return free_parameter(problem, name, lower, upper, scale=scale, start=start)
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith("--free") else f"--free {name}: {msg}") from None


# ---------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ParameterEstimate:
    """What the fit says about one free parameter.

    Attributes
    ----------
    parameter : FreeParameter
    value : float
        The fitted value [unit] (also for a parameter that is not identifiable: the value the
        fit ended at, written into ``fitted.toml``; not an estimate).
    identifiable : bool
    stderr : float or None
        Standard error [unit] under the stated noise (first order; None if not identifiable).
    relative_error : float or None
        ``stderr / |value|``.
    interval : (float, float) or None
        The 1-sigma interval [unit] (``value * exp(+-sigma_u)`` for a log-scaled one).
    stderr_scaled : float or None
        ``stderr * sqrt(chi2/dof)``: the error if the noise were what the residuals show.
    at_bound : bool
        The fit ended on a bound (the error is then a one-sided, rough figure).
    note : str
        Why it is not identifiable, or ``""``.
    """

    parameter: FreeParameter
    value: float
    identifiable: bool
    stderr: float | None
    relative_error: float | None
    interval: tuple[float, float] | None
    stderr_scaled: float | None
    at_bound: bool = False
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.parameter.name,
            **self.parameter.to_dict(),
            "identifiable": self.identifiable,
            "estimate": self.value if self.identifiable else None,
            "value_written": self.value,
            "stderr": self.stderr,
            "relative_error": self.relative_error,
            "interval_1sigma": list(self.interval) if self.interval else None,
            "stderr_scaled": self.stderr_scaled,
            "at_bound": self.at_bound,
            "note": self.note,
        }


@dataclass(frozen=True)
class Direction:
    """A direction of the weighted Jacobian's SVD: ``v`` (in u) and its standard error."""

    singular_value: float
    vector: tuple[float, ...]
    stderr: float
    kind: str  # "determined", "practical" (error above max_error) or "structural"


@dataclass(frozen=True)
class Combination:
    """A combination of parameters the data cannot separate, named.

    Attributes
    ----------
    text : str
        In words (``"transformer_modulus x amplitude: only their product is determined"``).
    kind : {"structural", "practical"}
    parameters : tuple of str
        The paths involved.
    weights : tuple of float
        The direction's components along them (in u).
    determined : str
        The combination the data do determine, as a formula, or ``""``.
    value, stderr : float or None
        Its value and standard error (two log-scaled parameters only).
    """

    text: str
    kind: str
    parameters: tuple[str, ...]
    weights: tuple[float, ...]
    determined: str = ""
    value: float | None = None
    stderr: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True, eq=False)
class ChannelFit:
    """One value column of one channel: the measurements, the model and the residuals."""

    experiment: str
    channel: str
    kind: str
    column: str
    unit: str
    x: np.ndarray
    x_label: str
    x_unit: str
    measured: np.ndarray
    model: np.ndarray
    sigma: float
    held_back: bool

    @property
    def normalized(self) -> np.ndarray:
        return (self.measured - self.model) / self.sigma

    def norms(self) -> dict[str, float]:
        r = self.measured - self.model
        z = r / self.sigma
        return {
            "n": int(r.size),
            "rms": float(np.sqrt(np.mean(r**2))),
            "max_abs": float(np.max(np.abs(r))),
            "rms_over_sigma": float(np.sqrt(np.mean(z**2))),
            "chi2": float(np.sum(z**2)),
            "sigma": self.sigma,
            "unit": self.unit,
        }


@dataclass(frozen=True)
class ValidationResult:
    """A held-back experiment predicted with the fitted problem."""

    experiment: str
    n_data: int
    chi2: float
    rms_over_sigma: float
    ok: bool
    status: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True, eq=False)
class Profile:
    """The profile of ``chi2`` along one parameter (the others refitted at each value)."""

    path: str
    values: np.ndarray
    chi2: np.ndarray
    chi2_min: float
    interval: tuple[float | None, float | None]

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "values": self.values.tolist(),
            "chi2": self.chi2.tolist(),
            "delta_chi2": (self.chi2 - self.chi2_min).tolist(),
            "interval_delta_chi2_1": list(self.interval),
        }


@dataclass(frozen=True, eq=False)
class FitResult:
    """A fit and what the data say (see the module docstring; :meth:`to_dict` is
    ``fit.json``, :meth:`summary` what the command line prints).

    Attributes
    ----------
    estimates : tuple of ParameterEstimate
    correlation : array (n, n)
        Correlations of the free parameters under the covariance (NaN for parameters that
        are not identifiable).
    directions : tuple of Direction
        The SVD of the weighted Jacobian, the best determined first.
    combinations : tuple of Combination
        What the data cannot separate.
    chi2, dof : float, int
        Sum of squared weighted residuals, and its degrees of freedom (data - rank).
    channels : tuple of ChannelFit
        Every value column of every channel, held-back experiments too.
    validation : tuple of ValidationResult
    profiles : tuple of Profile
    problem : Problem
        The experiment file's common problem with the fitted values (``fitted.toml``).
    experiment_problems : dict of str to Problem
        Each experiment's problem with the fitted values.
    durations : dict of str to float
    evaluations : int
        Model runs (one experiment each).
    wall_time_s : float
    optimizer : str
        The optimiser's message.
    scheduler : str
    settings : dict
    """

    estimates: tuple[ParameterEstimate, ...]
    correlation: np.ndarray
    directions: tuple[Direction, ...]
    combinations: tuple[Combination, ...]
    chi2: float
    dof: int
    n_data: int
    channels: tuple[ChannelFit, ...]
    validation: tuple[ValidationResult, ...]
    profiles: tuple[Profile, ...]
    problem: Problem
    experiment_problems: Mapping[str, Problem]
    durations: Mapping[str, float]
    evaluations: int
    wall_time_s: float
    optimizer: str
    scheduler: str
    settings: Mapping[str, Any] = field(default_factory=dict)

    @property
    def chi2_per_dof(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    @property
    def identifiable(self) -> bool:
        return all(e.identifiable for e in self.estimates)

    @property
    def noise_consistent(self) -> bool:
        """``chi2/dof`` within 3 standard deviations of 1 (``sqrt(2/dof)``)."""
        if self.dof <= 0:
            return False
        return abs(self.chi2_per_dof - 1.0) <= 3.0 * math.sqrt(2.0 / self.dof)

    def estimate(self, name: str) -> ParameterEstimate:
        """The estimate of a parameter by path or short name."""
        path = _canonical_path(name)
        for e in self.estimates:
            if e.parameter.path == path or e.parameter.name == name:
                return e
        raise KeyError(name)

    def strong_correlations(self, threshold: float = 0.99) -> list[tuple[str, str, float]]:
        """Pairs of identified parameters correlated beyond ``threshold``: the data determine
        mostly a combination of the two (each still within its stated error)."""
        names = [e.parameter.name for e in self.estimates]
        out = []
        for a in range(len(names)):
            for b in range(a + 1, len(names)):
                r = float(self.correlation[a, b])
                if math.isfinite(r) and abs(r) > threshold:
                    out.append((names[a], names[b], r))
        return out

    def verdict(self) -> str:
        """The identifiability verdict in one sentence."""
        bad = [e.parameter.name for e in self.estimates if not e.identifiable]
        if not bad:
            return "every free parameter is identifiable from these data"
        return f"not identifiable from these data: {', '.join(bad)}" + (
            "; " + "; ".join(c.text for c in self.combinations) if self.combinations else ""
        )

    def noise_note(self) -> str:
        if self.dof <= 0:
            return "no degrees of freedom left: as many free parameters as data"
        band = 3.0 * math.sqrt(2.0 / self.dof)
        if self.noise_consistent:
            return (
                f"chi2/dof = {self.chi2_per_dof:.3g}: the residuals agree with the stated noise "
                f"(1 +- {band:.2g})"
            )
        more = self.chi2_per_dof > 1
        return (
            f"chi2/dof = {self.chi2_per_dof:.3g}, outside 1 +- {band:.2g}: the residuals are "
            + (
                "larger than the stated noise (the noise is understated, or the model misses "
                "something the data show)"
                if more
                else "smaller than the stated noise (the noise is overstated)"
            )
            + "; the standard errors assume the stated noise (stderr_scaled does not)"
        )

    def to_dict(self) -> dict[str, Any]:
        names = [e.parameter.name for e in self.estimates]
        corr = [
            [None if not math.isfinite(v) else float(v) for v in row] for row in self.correlation
        ]
        by_channel: dict[str, Any] = {}
        for c in self.channels:
            by_channel.setdefault(c.experiment, {}).setdefault(c.channel, {})[c.column] = {
                **c.norms(),
                "held_back": c.held_back,
            }
        return {
            "identifiable": self.identifiable,
            "verdict": self.verdict(),
            "parameters": [e.to_dict() for e in self.estimates],
            "correlation": {"names": names, "matrix": corr},
            "strong_correlations": [
                {"parameters": [a, b], "correlation": r} for a, b, r in self.strong_correlations()
            ],
            "combinations": [c.to_dict() for c in self.combinations],
            "directions": [
                {
                    "singular_value": d.singular_value,
                    "vector": list(d.vector),
                    "stderr_u": d.stderr,
                    "kind": d.kind,
                }
                for d in self.directions
            ],  # fmt: skip
            "chi2": self.chi2,
            "dof": self.dof,
            "n_data": self.n_data,
            "chi2_per_dof": self.chi2_per_dof,
            "noise_consistent": self.noise_consistent,
            "noise_note": self.noise_note(),
            "errors_from": "the stated noise (sigma of each channel), not scaled by chi2/dof",
            "residuals": by_channel,
            "validation": [v.to_dict() for v in self.validation],
            "profiles": [p.to_dict() for p in self.profiles],
            "evaluations": self.evaluations,
            "wall_time_s": self.wall_time_s,
            "optimizer": self.optimizer,
            "scheduler": self.scheduler,
            "settings": dict(self.settings),
        }

    def summary(self) -> list[str]:
        """Lines for the command line: each parameter, the verdict, the fit quality."""
        lines = []
        for e in self.estimates:
            p = e.parameter
            unit = f" {p.unit}" if p.unit and p.unit != "1" else ""
            if e.identifiable:
                rel = f" ({100 * e.relative_error:.2g} %)" if e.relative_error is not None else ""
                bound = " [at a bound]" if e.at_bound else ""
                lines.append(f"{p.name} = {e.value:.6g} +- {e.stderr:.2g}{unit}{rel}{bound}")
            else:
                lines.append(f"{p.name}: not identifiable ({e.note})")
        for c in self.combinations:
            if c.value is not None and c.stderr is not None:
                lines.append(f"{c.determined} = {c.value:.6g} +- {c.stderr:.2g}")
        for a, b, r in self.strong_correlations():
            lines.append(
                f"{a} and {b} are correlated {r:+.4f}: the data determine mostly a "
                "combination of the two"
            )
        lines.append(self.noise_note())
        for v in self.validation:
            lines.append(
                f"validation {v.experiment}: rms residual {v.rms_over_sigma:.3g} sigma over "
                f"{v.n_data} values" + ("" if v.ok else f" ({v.status})")
            )
        for pr in self.profiles:
            lo, hi = pr.interval
            show = lambda v: "open" if v is None else f"{v:.6g}"  # noqa: E731
            lines.append(f"profile {pr.path}: delta chi2 <= 1 on [{show(lo)}, {show(hi)}]")
        return lines

    def to_dataset(self):
        """The channels as a labelled Dataset: per column ``measured``, ``model`` and
        ``residual`` on its own index dimension, units in attributes."""
        import xarray as xr

        data = {}
        for c in self.channels:
            dim = f"{c.experiment}.{c.channel}"
            attrs = {"units": c.unit, "sigma": c.sigma, "held_back": int(c.held_back)}
            base = f"{c.experiment}.{c.channel}.{c.column}"
            data[f"{base}.measured"] = (dim, c.measured, attrs)
            data[f"{base}.model"] = (dim, c.model, attrs)
            data[f"{base}.residual"] = (dim, c.measured - c.model, attrs)
            data[dim] = (dim, c.x, {"units": c.x_unit, "long_name": c.x_label})
        return xr.Dataset(data)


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


def _name_combination(
    v: np.ndarray, free: Sequence[FreeParameter], kind: str, stderr: float
) -> tuple[str, tuple[int, ...], str, float | None]:
    """Words for a direction the data do not see: (text, involved indices, the determined
    combination as a formula, its exponent for two log-scaled parameters)."""
    order = np.argsort(-np.abs(v))
    involved = tuple(int(k) for k in order if abs(v[k]) > INVOLVED)
    names = [free[k].name for k in involved]
    how = (
        "change nothing the data see"
        if kind == "structural"
        else (f"are determined no better than {stderr:.2g} in the fit's coordinates")
    )
    if len(involved) == 1:
        k = involved[0]
        if kind == "structural":
            return (f"the data carry no information about {names[0]}", involved, "", None)
        factor = math.exp(stderr) if free[k].scale == "log" else None
        what = f"a factor {factor:.3g}" if factor is not None else f"{stderr:.2g} x its start"
        return (
            f"the data determine {names[0]} no better than {what} (1 sigma)",
            involved,
            "",
            None,
        )
    if len(involved) == 2 and all(free[k].scale == "log" for k in involved):
        a, b = involved
        exponent = -v[a] / v[b]  # the data see a * b^exponent
        shown = _exponent_text(exponent)
        if abs(exponent - 1.0) < 0.05:
            determined, words = f"{names[0]} x {names[1]}", "enter as a product"
        elif abs(exponent + 1.0) < 0.05:
            determined, words = f"{names[0]} / {names[1]}", "enter as a ratio"
        else:
            determined = f"{names[0]} x {names[1]}^{shown}"
            words = "enter only as the combination " + determined
        lead = "only" if kind == "structural" else "mostly"
        text = f"{names[0]} and {names[1]} {words}: {lead} {determined} is determined"
        return (text, involved, determined, float(exponent))
    parts = " ".join(
        f"{'+' if v[k] >= 0 else '-'} {abs(v[k]):.2f} {'log ' if free[k].scale == 'log' else ''}"
        f"{free[k].name}"
        for k in involved
    )
    text = f"{', '.join(names)} cannot be separated: moving along ({parts.lstrip('+ ')}) they {how}"
    return (text, involved, "", None)


def _exponent_text(e: float) -> str:
    for den in (1, 2, 3, 4):
        if abs(e * den - round(e * den)) < 0.03 * den:
            num = round(e * den)
            return f"{num}" if den == 1 else f"({num}/{den})"
    return f"{e:.3g}"


def _analyse(
    jac: np.ndarray,
    u: np.ndarray,
    free: Sequence[FreeParameter],
    lower: np.ndarray,
    upper: np.ndarray,
    chi2: float,
    n_data: int,
    rank_rtol: float,
    max_error: float,
    unused: Mapping[str, str],
) -> tuple[
    tuple[ParameterEstimate, ...], np.ndarray, tuple[Direction, ...], tuple[Combination, ...], int
]:
    n = len(free)
    _, s, vt = (
        np.linalg.svd(jac, full_matrices=False) if n else (None, np.zeros(0), np.zeros((0, 0)))
    )
    s_max = float(s.max()) if s.size else 0.0
    structural = s <= rank_rtol * s_max if s_max > 0 else np.ones(n, dtype=bool)
    with np.errstate(divide="ignore"):
        dir_err = np.where(s > 0, 1.0 / np.where(s > 0, s, 1.0), np.inf)
    kinds = [
        "structural" if structural[i] else ("practical" if dir_err[i] > max_error else "determined")
        for i in range(n)
    ]
    directions = tuple(
        Direction(float(s[i]), tuple(float(x) for x in vt[i]), float(dir_err[i]), kinds[i])
        for i in range(n)
    )
    keep = ~structural
    rank = int(keep.sum())
    cov = (vt[keep].T / s[keep] ** 2) @ vt[keep] if rank else np.zeros((n, n))
    null = vt[structural]
    dof = n_data - rank
    scale = math.sqrt(chi2 / dof) if dof > 0 else math.nan
    combos: list[Combination] = []
    for i in range(n):
        if kinds[i] == "determined":
            continue
        text, involved, determined, exponent = _name_combination(vt[i], free, kinds[i], dir_err[i])
        value = err = None
        if exponent is not None:
            a, b = involved
            w = np.zeros(n)
            w[a], w[b] = 1.0, exponent
            if null.size == 0 or np.all(np.abs(null @ w) < 1e-3 * np.linalg.norm(w)):
                value = free[a].from_u(u[a]) * free[b].from_u(u[b]) ** exponent
                err = abs(value) * math.sqrt(max(float(w @ cov @ w), 0.0))
        combos.append(
            Combination(
                text, kinds[i], tuple(free[k].path for k in involved),
                tuple(float(vt[i][k]) for k in involved), determined, value, err,
            )
        )  # fmt: skip
    estimates = []
    std_u = np.sqrt(np.clip(np.diag(cov), 0.0, None)) if n else np.zeros(0)
    for k, fp in enumerate(free):
        value = fp.from_u(float(u[k]))
        in_null = float(np.linalg.norm(null[:, k])) if null.size else 0.0
        at_bound = bool(
            np.isclose(u[k], lower[k], atol=1e-9) or np.isclose(u[k], upper[k], atol=1e-9)
        )
        note = ""
        ok = True
        if in_null > INVOLVED:
            ok = False
            mine = [c for c in combos if c.kind == "structural" and fp.path in c.parameters]
            note = mine[0].text if mine else "only a combination with others is determined"
            if fp.name in unused:
                note = f"{fp.name} {unused[fp.name]}"
        elif std_u[k] > max_error:
            ok = False
            factor = (
                f"a factor {math.exp(std_u[k]):.3g}"
                if fp.scale == "log"
                else (f"{std_u[k]:.2g} x its start")
            )
            note = f"the data determine it no better than {factor} (1 sigma)"
        if not ok:
            estimates.append(
                ParameterEstimate(fp, value, False, None, None, None, None, at_bound, note)
            )
            continue
        su = float(std_u[k])
        if fp.scale == "log":
            stderr = value * su
            interval = (value * math.exp(-su), value * math.exp(su))
        else:
            stderr = fp.typical * su
            interval = (value - stderr, value + stderr)
        rel = stderr / abs(value) if value != 0 else None
        scaled = stderr * scale if math.isfinite(scale) else None
        estimates.append(
            ParameterEstimate(fp, value, True, stderr, rel, interval, scaled, at_bound)
        )
    corr = np.full((n, n), np.nan)
    ident = [e.identifiable for e in estimates]
    for a in range(n):
        for b in range(n):
            if ident[a] and ident[b] and std_u[a] > 0 and std_u[b] > 0:
                corr[a, b] = cov[a, b] / (std_u[a] * std_u[b])
    return tuple(estimates), corr, directions, tuple(combos), dof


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
    from scipy.optimize import least_squares

    from frictionstage.progress import LogProgress, progress_meter

    t_start = time.perf_counter()
    exps = experiments if isinstance(experiments, ExperimentSet) else load_experiments(experiments)
    held = list(exps.held_back)
    if validate is not None:
        vs = validate if isinstance(validate, ExperimentSet) else load_experiments(validate)
        held += list(vs.experiments)
    fitted_exps = list(exps.fitted)
    if not fitted_exps:
        raise ParameterError(f"{exps.source}: every experiment is held back (validate = true)")
    params = [f if isinstance(f, FreeParameter) else parse_free(exps.base, f, starts) for f in free]
    if not params:
        raise ParameterError("--free: name at least one free parameter")
    seen: set[str] = set()
    for fp in params:
        if fp.path in seen:
            raise ParameterError(f"--free {fp.given or fp.path}: given twice")
        seen.add(fp.path)
        for e in (*fitted_exps, *held):
            if fp.path in {_canonical_path(p) for p in e.set_paths}:
                raise ParameterError(
                    f"--free {fp.given or fp.path}: experiment {e.name!r} sets {fp.path} "
                    "itself; a free parameter takes one value in every experiment"
                )
            try:
                e.problem.with_values({fp.path: fp.start})
            except ParameterError as exc:
                raise ParameterError(f"--free {fp.given}: experiment {e.name!r}: {exc}") from None
    for name in profile:
        if not any(_canonical_path(name) == fp.path for fp in params):
            raise ParameterError(f"--profile {name}: not a free parameter")
    n_free = len(params)
    per_jac = 2 * n_free * len(fitted_exps)
    estimate_total = (max_iterations // 4 + 2) * (len(fitted_exps) + per_jac)
    meter = progress_meter(progress, total=estimate_total, unit="run", desc="fit")
    done = [0]

    def on_case() -> None:
        done[0] += 1
        if done[0] > meter.total:
            meter.total = done[0] * 1.5
        meter.update(done[0])

    evaluator = Evaluator(scheduler, workers, on_case=on_case)
    try:
        with evaluator:
            model = _Model(fitted_exps, params, evaluator, step)
            u0 = np.zeros(n_free)
            r0 = model.residuals_many([u0])[0]
            if not np.all(np.isfinite(r0)):
                raise FitError(
                    "the model cannot be run at the start values: "
                    + getattr(model, "last_error", "")
                )
            iteration = [0]

            def fun(u: np.ndarray) -> np.ndarray:
                return model.residuals(u)

            def jac(u: np.ndarray) -> np.ndarray:
                iteration[0] += 1
                r = model.residuals(u)
                if isinstance(meter, LogProgress):
                    meter.note(
                        f"fit: iteration {iteration[0]}, chi2 = {float(r @ r):.6g} "
                        f"({model.measured.size} values)"
                    )
                return model.jacobian(u)

            sol = least_squares(
                fun, u0, jac=jac, bounds=(model.lower, model.upper), method="trf",
                x_scale=1.0, xtol=1e-10, ftol=1e-12, gtol=1e-10, max_nfev=max_iterations,
            )  # fmt: skip
            u_best = np.asarray(sol.x, dtype=float)
            r_best = model.residuals(u_best)
            jac_best = model.jacobian(u_best)
            chi2 = float(r_best @ r_best)
            unused = exps.base.model.unused_parameters()
            estimates, corr, directions, combos, dof = _analyse(
                jac_best, u_best, params, model.lower, model.upper, chi2,
                model.measured.size, rank_rtol, max_error, unused,
            )  # fmt: skip
            values = model.values(u_best)
            fitted_problems = [e.problem.with_values(values) for e in fitted_exps]
            held_problems = [e.problem.with_values(values) for e in held]
            results = evaluator.run(
                [*zip(fitted_problems, fitted_exps, strict=True),
                 *zip(held_problems, held, strict=True)]
            )  # fmt: skip
            channels = _channel_fits(fitted_exps, results[: len(fitted_exps)], False)
            channels += _channel_fits(held, results[len(fitted_exps) :], True)
            validation = []
            for e, r in zip(held, results[len(fitted_exps) :], strict=True):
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
            profiles = []
            for name in profile:
                k = next(i for i, fp in enumerate(params) if fp.path == _canonical_path(name))
                profiles.append(
                    _profile(model, u_best, k, estimates[k], chi2, profile_points, max_iterations)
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
            e.name: p
            for e, p in zip((*fitted_exps, *held), (*fitted_problems, *held_problems), strict=True)
        },
        durations={e.name: e.duration for e in (*fitted_exps, *held)},
        evaluations=evaluator.evaluations,
        wall_time_s=time.perf_counter() - t_start,
        optimizer=f"{sol.message} ({sol.nfev} residual and {sol.njev} Jacobian evaluations)",
        scheduler=describe,
        settings={
            "step_u": step,
            "jacobian": "central differences (one-sided at a bound)",
            "rank_rtol": rank_rtol,
            "max_error_u": max_error,
            "max_iterations": max_iterations,
            "experiments_fitted": [e.name for e in fitted_exps],
            "experiments_held_back": [e.name for e in held],
        },  # fmt: skip
    )


def _profile(
    model: _Model,
    u_best: np.ndarray,
    k: int,
    est: ParameterEstimate,
    chi2_min: float,
    points: int,
    max_iterations: int,
) -> Profile:
    """chi2 with parameter ``k`` held at values around the optimum, the others refitted."""
    from scipy.optimize import least_squares

    fp = model.free[k]
    if est.identifiable and est.stderr:
        su = est.stderr / abs(est.value) if fp.scale == "log" else est.stderr / fp.typical
        span = 3.0 * su
    else:
        span = 2.0
    lo = max(model.lower[k], u_best[k] - span)
    hi = min(model.upper[k], u_best[k] + span)
    grid = np.linspace(lo, hi, max(3, points))
    others = [i for i in range(len(u_best)) if i != k]
    chi = []
    start = u_best.copy()
    order = np.argsort(np.abs(grid - u_best[k]))
    found: dict[int, float] = {}
    for g in order:
        u = start.copy()
        u[k] = grid[g]
        if others:

            def fun(x: np.ndarray, u=u) -> np.ndarray:
                full = u.copy()
                full[others] = x
                return model.residuals(full)

            def jac(x: np.ndarray, u=u) -> np.ndarray:
                full = u.copy()
                full[others] = x
                return model.jacobian(full, others)

            sol = least_squares(
                fun, u_best[others], jac=jac,
                bounds=(model.lower[others], model.upper[others]), method="trf",
                xtol=1e-10, ftol=1e-12, gtol=1e-10, max_nfev=max_iterations,
            )  # fmt: skip
            r = sol.fun
        else:
            r = model.residuals(u)
        found[int(g)] = float(r @ r)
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

    interval = (crossing(range(centre - 1, -1, -1)), crossing(range(centre + 1, len(grid))))
    return Profile(fp.path, values, chi, cmin, interval)
