"""What a fit says: the estimates, the combinations the data cannot separate, the residuals
of every channel, validation and profiles, as typed values (``FitResult.to_dict()`` is
``fit.json``, ``FitResult.to_dataset()`` the residuals as labelled data)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from frictionstage.identify.parameters import FreeParameter, canonical_path
from frictionstage.problem import Problem

__all__ = [
    "ParameterEstimate",
    "Direction",
    "Combination",
    "ChannelFit",
    "ValidationResult",
    "Profile",
    "FitResult",
]


@dataclass(frozen=True)
class ParameterEstimate:
    """What the fit says about one free parameter.

    Attributes
    ----------
    parameter : FreeParameter
    value : float
        The fitted value [unit] (for a parameter that is not identifiable, not an estimate:
        the value written into ``fitted.toml``, the nearest to the start along the
        combinations the data cannot see).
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
    #: The linearised error holds: every direction it takes part in passed the check of
    #: :attr:`Direction.linear` (else read a profile).
    reliable: bool = True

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
            "linearised_error_reliable": self.reliable,
            "note": self.note,
        }


#: The linearity check looks this many standard errors either side of the optimum ...
LINEAR_REACH = 2.0
#: ... where chi2 - chi2_min, over LINEAR_REACH^2, must lie in this band for the linearised
#: errors to count as reliable (1 for a model linear over its errors).
LINEAR_BAND = (2.0 / 3.0, 1.5)


@dataclass(frozen=True)
class Direction:
    """A direction of the weighted Jacobian's SVD: ``v`` (in u) and its standard error."""

    singular_value: float
    vector: tuple[float, ...]
    stderr: float
    kind: str  # "determined", "practical" (error above max_error) or "structural"
    #: chi2 - chi2_min LINEAR_REACH standard errors either side along it, the other
    #: directions refitted (LINEAR_REACH^2 if the model is linear there; None where not
    #: checked: structural or practical directions)
    delta_chi2: tuple[float, float] | None = None

    @property
    def linear(self) -> bool:
        """Two standard errors along it (the others refitted) change chi2 by 2/3 to 3/2
        of 4 either side (by 4 if the model is linear over its errors)."""
        return self.delta_chi2 is None or all(
            LINEAR_BAND[0] <= d / LINEAR_REACH**2 <= LINEAR_BAND[1] for d in self.delta_chi2
        )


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
    #: Its linearised error holds (see :attr:`ParameterEstimate.reliable`).
    reliable: bool = True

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
    #: What the profile shows beyond one interval (another low region, a lower minimum).
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "values": self.values.tolist(),
            "chi2": self.chi2.tolist(),
            "delta_chi2": (self.chi2 - self.chi2_min).tolist(),
            "interval_delta_chi2_1": list(self.interval),
            "note": self.note,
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
    #: The optimiser converged (else it stopped at its evaluation limit).
    converged: bool = True
    #: The drive schedules of the experiments that have one (by name).
    schedules: Mapping[str, Any] = field(default_factory=dict)

    @property
    def chi2_per_dof(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    @property
    def identifiable(self) -> bool:
        return all(e.identifiable for e in self.estimates)

    @property
    def linear(self) -> bool:
        """The linearised errors hold along every determined direction."""
        return all(d.linear for d in self.directions)

    def linearity_note(self) -> str:
        """Which directions fail the linearity check, or ``""``."""
        bad = [d for d in self.directions if not d.linear]
        if not bad:
            return ""
        names = [e.parameter.name for e in self.estimates]
        parts = []
        for d in bad:
            lead = sorted(range(len(names)), key=lambda k: -abs(d.vector[k]))
            terms = " ".join(
                f"{'+' if d.vector[k] >= 0 else '-'} {abs(d.vector[k]):.2f} {names[k]}"
                for k in lead
                if abs(d.vector[k]) > 0.1
            )
            lo, hi = d.delta_chi2  # type: ignore[misc]
            parts.append(f"({terms.lstrip('+ ')}) change chi2 by {lo:.3g} and {hi:.3g}")
        return (
            f"the linearised errors are not reliable: {LINEAR_REACH:g} standard errors either "
            "side along "
            + "; along ".join(parts)
            + f" instead of {LINEAR_REACH**2:g}; the model is nonlinear over its errors there "
            "(read a profile, --profile NAME, or add data)"
        )

    @property
    def noise_consistent(self) -> bool:
        """``chi2/dof`` within 3 standard deviations of 1 (``sqrt(2/dof)``)."""
        if self.dof <= 0:
            return False
        return abs(self.chi2_per_dof - 1.0) <= 3.0 * math.sqrt(2.0 / self.dof)

    def estimate(self, name: str) -> ParameterEstimate:
        """The estimate of a parameter by path or short name."""
        path = canonical_path(name)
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
            if not self.linear:
                return (
                    "every free parameter is identifiable from these data to first order, "
                    "but the linearised errors are not reliable"
                )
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
                    "delta_chi2_at_check": list(d.delta_chi2) if d.delta_chi2 else None,
                    "linear": d.linear,
                }
                for d in self.directions
            ],  # fmt: skip
            "chi2": self.chi2,
            "dof": self.dof,
            "n_data": self.n_data,
            "chi2_per_dof": self.chi2_per_dof,
            "noise_consistent": self.noise_consistent,
            "linearised_errors_reliable": self.linear,
            "linearity_check": {
                "reach_stderr": LINEAR_REACH,
                "expected_delta_chi2": LINEAR_REACH**2,
                "band": list(LINEAR_BAND),
            },
            "linearity_note": self.linearity_note(),
            "noise_note": self.noise_note(),
            "errors_from": "the stated noise (sigma of each channel), not scaled by chi2/dof",
            "residuals": by_channel,
            "validation": [v.to_dict() for v in self.validation],
            "profiles": [p.to_dict() for p in self.profiles],
            "evaluations": self.evaluations,
            "wall_time_s": self.wall_time_s,
            "optimizer": self.optimizer,
            "converged": self.converged,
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
                if not e.reliable:
                    bound += " [linearised error unreliable: see a profile]"
                lines.append(f"{p.name} = {e.value:.6g} +- {e.stderr:.2g}{unit}{rel}{bound}")
            else:
                lines.append(f"{p.name}: not identifiable ({e.note})")
        for c in self.combinations:
            if c.value is not None and c.stderr is not None:
                flag = "" if c.reliable else " [linearised error unreliable: see a profile]"
                lines.append(f"{c.determined} = {c.value:.6g} +- {c.stderr:.2g}{flag}")
        for a, b, r in self.strong_correlations():
            lines.append(
                f"{a} and {b} are correlated {r:+.4f}: the data determine mostly a "
                "combination of the two"
            )
        if not self.linear:
            lines.append(self.linearity_note())
        if not self.converged:
            lines.append(
                f"the optimiser stopped before converging ({self.optimizer}); raise "
                "--max-evaluations or start nearer"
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
            lines.append(
                f"profile {pr.path}: delta chi2 <= 1 on [{show(lo)}, {show(hi)}]"
                + (f"; {pr.note}" if pr.note else "")
            )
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
