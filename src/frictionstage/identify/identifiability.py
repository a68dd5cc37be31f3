"""What the data say at the fit's optimum: the singular value decomposition of the Jacobian
of the weighted residuals, the directions it determines and those it does not (structurally
or practically), the combinations of parameters the data do not separate (in words), the
estimates with their standard errors, and their correlations.  The rules are
:mod:`frictionstage.identify.fit`'s module docstring; :func:`_analyse` applies them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from frictionstage.identify.parameters import FreeParameter
from frictionstage.identify.results import Combination, Direction, ParameterEstimate

__all__ = ["RANK_RTOL", "MAX_ERROR", "INVOLVED"]


#: Singular values below this fraction of the largest are structurally zero.
RANK_RTOL = 1e-6
#: A direction (or parameter) with a standard error above this, in u, is not determined.
MAX_ERROR = 1.0
#: A component of a direction above this makes the parameter part of it.
INVOLVED = 0.1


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
        what = _factor_text(stderr) if free[k].scale == "log" else f"{stderr:.2g} x its start"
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
    """What the data say at the optimum ``u`` (module docstring), from the Jacobian of the
    weighted residuals there: the estimates, their correlation matrix, the directions, the
    combinations the data do not separate, and the degrees of freedom."""
    n = len(free)
    s, vt, structural, dir_err, kinds = _classify_directions(jac, n, rank_rtol, max_error)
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
    combos = _combinations(vt, kinds, dir_err, null, cov, u, free)
    std_u = np.sqrt(np.clip(np.diag(cov), 0.0, None)) if n else np.zeros(0)
    estimates = _estimates(free, u, lower, upper, null, std_u, combos, unused, max_error, scale)
    corr = _correlation(cov, std_u, [e.identifiable for e in estimates])
    return tuple(estimates), corr, directions, tuple(combos), dof


def _classify_directions(
    jac: np.ndarray, n: int, rank_rtol: float, max_error: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """The Jacobian's singular values and directions (the rows of ``V^T``), which directions
    are structurally undetermined, the standard error along each [u], and each one's kind
    (``structural``, ``practical`` or ``determined``)."""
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
    return s, vt, structural, dir_err, kinds


def _combinations(
    vt: np.ndarray,
    kinds: Sequence[str],
    dir_err: np.ndarray,
    null: np.ndarray,
    cov: np.ndarray,
    u: np.ndarray,
    free: Sequence[FreeParameter],
) -> list[Combination]:
    """A :class:`Combination` for each direction that is not determined; the value and
    standard error of the one that is (two log-scaled parameters' product of powers) when
    the structural null space leaves it alone."""
    n = len(free)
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
    return combos


def _estimates(
    free: Sequence[FreeParameter],
    u: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    null: np.ndarray,
    std_u: np.ndarray,
    combos: Sequence[Combination],
    unused: Mapping[str, str],
    max_error: float,
    scale: float,
) -> list[ParameterEstimate]:
    """Each free parameter's value at ``u``, with its standard error [its unit], relative
    error, 1-sigma interval and the error scaled by ``scale`` (``sqrt(chi2/dof)``) when the
    data determine it, else the reason they do not."""
    estimates = []
    for k, fp in enumerate(free):
        value = fp.from_u(float(u[k]))
        in_null = float(np.linalg.norm(null[:, k])) if null.size else 0.0
        at_bound = bool(
            np.isclose(u[k], lower[k], atol=1e-9) or np.isclose(u[k], upper[k], atol=1e-9)
        )
        note = _why_not_identifiable(fp, in_null, std_u[k], combos, unused, max_error)
        if note is not None:
            estimates.append(
                ParameterEstimate(fp, value, False, None, None, None, None, at_bound, note)
            )
            continue
        su = float(std_u[k])
        if fp.scale == "log":
            stderr = value * su
            # a factor beyond a float's range (a max_error of inf lets one through)
            interval = (
                (value * math.exp(-su), value * math.exp(su)) if su < _LOG_MAX else (0.0, math.inf)
            )
        else:
            stderr = fp.typical * su
            interval = (value - stderr, value + stderr)
        rel = stderr / abs(value) if value != 0 else None
        scaled = stderr * scale if math.isfinite(scale) else None
        estimates.append(
            ParameterEstimate(fp, value, True, stderr, rel, interval, scaled, at_bound)
        )
    return estimates


def _why_not_identifiable(
    fp: FreeParameter,
    in_null: float,
    std_u: float,
    combos: Sequence[Combination],
    unused: Mapping[str, str],
    max_error: float,
) -> str | None:
    """Why the data do not determine ``fp`` (``in_null``: its weight in the structurally
    undetermined directions; ``std_u``: its standard error in u), or None when they do."""
    if in_null > INVOLVED:
        if fp.name in unused:
            return f"{fp.name} {unused[fp.name]}"
        mine = [c for c in combos if c.kind == "structural" and fp.path in c.parameters]
        return mine[0].text if mine else "only a combination with others is determined"
    if std_u > max_error:
        factor = _factor_text(std_u) if fp.scale == "log" else f"{std_u:.2g} x its start"
        return f"the data determine it no better than {factor} (1 sigma)"
    return None


def _correlation(cov: np.ndarray, std_u: np.ndarray, identifiable: Sequence[bool]) -> np.ndarray:
    """The correlation matrix of the estimates from their covariance in u (NaN in the rows
    and columns of a parameter that is not identifiable)."""
    n = len(identifiable)
    corr = np.full((n, n), np.nan)
    for a in range(n):
        for b in range(n):
            if identifiable[a] and identifiable[b] and std_u[a] > 0 and std_u[b] > 0:
                corr[a, b] = cov[a, b] / (std_u[a] * std_u[b])
    return corr


_LOG_1E300 = math.log(1e300)
_LOG_MAX = math.log(1.7e308)


def _factor_text(std_u: float) -> str:
    """A log-scaled parameter's standard error in u as the factor it stands for (``e**u``;
    beyond what a float holds, said so instead of overflowing)."""
    if std_u > _LOG_1E300:
        return "a factor over 1e300"
    return f"a factor {math.exp(std_u):.3g}"
