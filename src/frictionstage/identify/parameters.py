"""Free parameters: problem fields by dotted path, with bounds and the fit's coordinate.

A positive quantity is fitted in log coordinates ``u = ln(p / p0)`` by default, any other in
``u = (p - p0) / s`` (``s``: the start's magnitude, else the bounds' width, else 1), so that
one unit of ``u`` is about 100 % of the value either way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.params import ParameterError, StageParameters
from frictionstage.problem import Problem

__all__ = ["FreeParameter", "free_parameter", "parse_free", "current_value", "canonical_path"]

_DRIVE_UNITS = {
    "amplitude": "V", "frequency": "Hz", "ellipse_ratio": "1", "phase_deg": "deg",
    "directions_deg": "deg", "press_voltage": "V", "lateral_amplitude": "V",
}  # fmt: skip
_MODEL_UNITS = {"vertical_damping": "kg/s", "external_load": "N, N, N m"}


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


def canonical_path(name: str) -> str:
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
    path = canonical_path(name)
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
            if canonical_path(key) == canonical_path(name):
                start = float(value)
    try:
        return free_parameter(problem, name, lower, upper, scale=scale, start=start)
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith("--free") else f"--free {name}: {msg}") from None
