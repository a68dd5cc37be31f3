"""The contract of a friction law and the registry of laws.

A friction law maps the relative tangential velocity ``dv = v_tip - v_stage`` [m/s] of one
point contact and its normal force ``Fz >= 0`` [N] to the tangential force on the stage
``f`` [N] (see :mod:`frictionstage.friction` for the package's laws).  This module holds
what every law shares: the contract (:class:`FrictionLaw`, :class:`LawKernels`), the
registry :data:`FRICTION_LAWS` that :func:`register_friction_law` fills and checks, and the
look-ups by name (:func:`friction_law`, :func:`friction_law_from_stage`,
:func:`friction_law_from_mapping`, :func:`laws_table`).  :mod:`frictionstage.friction`
re-exports all of it: that is the module users import.
"""

from __future__ import annotations

import dataclasses
import importlib
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import field
from typing import Any, ClassVar, NamedTuple

import numpy as np

from frictionstage.params import ParameterError, Rule, StageParameters, as_rule, check_number

__all__ = [
    "BUILTIN_MODULE",
    "FRICTION_LAWS",
    "FrictionLaw",
    "LawKernels",
    "friction_law",
    "friction_law_from_mapping",
    "friction_law_from_stage",
    "laws_table",
    "register_friction_law",
]

#: The module that defines the package's own laws (the others are a user's).
BUILTIN_MODULE = "frictionstage.friction"


def _p(default: Any, unit: str, doc: str, rule: Rule | str | None = "nonnegative") -> Any:
    """A law parameter: a dataclass field with its unit, description and validation rule
    (a :class:`~frictionstage.params.Rule` or its name, an unknown name failing here; None:
    the law's :meth:`FrictionLaw.validate` checks it)."""
    checked = as_rule(rule) if rule else None
    return field(default=default, metadata={"unit": unit, "doc": doc, "rule": checked})


class LawKernels(NamedTuple):
    """The compiled functions of a friction law (numba ``@njit`` functions).

    ``force(fp, dvx, dvy, fz, fz_rate, y, iz, out) -> (fx, fy, stored_power, viscous_power)``
        The tangential force on the stage [N] for the relative velocity ``dv`` [m/s] and the
        normal force ``fz`` [N] (the caller keeps it >= 0; ``fz_rate`` is its rate [N/s]).
        ``fp`` is :meth:`FrictionLaw.packed`.  A law with states reads this contact's states
        at ``y[iz : iz + n_states]`` and writes their rates into ``out[iz : iz + n_states]``
        (``iz`` is -1 for laws without states).  ``stored_power`` is the rate of the energy
        stored in the law's states [W]; ``viscous_power`` is the part of the dissipation
        that is viscous [W] (the rest of ``f . dv - stored_power`` is booked as Coulomb).
        At zero slip the law must return finite values (``dv / |dv|`` is 0/0 there).
    ``cone(fp, fx, fy, fz) -> margin``
        Laws with a stick phase only: ``mu_s Fz - |f|`` [N], >= 0 while the force ``f``
        that holds the slip at zero lies in the friction cone.
    ``slip(fp, dvx, dvy) -> margin``
        Laws with a stick phase only: ``|dv| - v_stick`` [m/s]; a slipping contact becomes
        a stick candidate when it falls through zero.
    """

    force: Any
    cone: Any = None
    slip: Any = None


class FrictionLaw(ABC):
    """Contract of a friction law for one 2-D point contact.

    A law is an immutable, validated set of parameters: a frozen dataclass whose fields are
    made with units and rules (``field(metadata={"unit": ..., "doc": ..., "rule": ...})``,
    rules as :func:`frictionstage.params.check_number`), so that a bad value fails at
    construction with a :class:`~frictionstage.params.ParameterError` naming the field.  To
    add a law, subclass this and implement:

    - :attr:`name`, the registry key, and :attr:`summary`, one line for the help and docs;
    - :meth:`kernels`, the compiled functions (:class:`LawKernels`);
    - :meth:`packed`, the parameters as the float64 vector ``fp`` the kernels read;
    - :attr:`state_names` (per contact; default none) and :meth:`stored_energy` if the law
      has states (they are zero when a contact starts and frozen while it is off);
    - :attr:`has_stick` and the ``cone`` and ``slip`` kernels if the stick phase is a
      constraint (the integrator then switches between slip and stick as located events);
    - optionally :meth:`stage_defaults`, the constructor arguments taken from the stage
      (default: none);
    - :attr:`holds_at_zero_slip`: False for a law whose force jumps at zero slip with no
      stick phase to hold it (it cannot be integrated with tips at rest on the stage).

    then decorate the class with :func:`register_friction_law`.  The compiled core is built
    for the law the first time it is used and cached on disk; editing the law's source
    rebuilds it.
    """

    name: ClassVar[str]
    summary: ClassVar[str] = ""
    state_names: ClassVar[tuple[str, ...]] = ()
    #: The unit of each of :attr:`state_names` (SI; empty: the law's states have none given).
    state_units: ClassVar[tuple[str, ...]] = ()
    has_stick: ClassVar[bool] = False
    holds_at_zero_slip: ClassVar[bool] = True

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            rule = f.metadata.get("rule")
            value = getattr(self, f.name)
            if not rule or (value is None and f.default is None):
                continue  # no rule: validate() checks it
            object.__setattr__(self, f.name, check_number(f.name, value, rule))
        self.validate()

    def validate(self) -> None:  # noqa: B027 - a hook with nothing to check by default
        """Checks that involve several fields (raise ParameterError naming one)."""

    @classmethod
    @abstractmethod
    def kernels(cls) -> LawKernels:
        """The law's compiled functions."""

    @abstractmethod
    def packed(self) -> np.ndarray:
        """The parameter vector ``fp`` (float64) that the kernels read."""

    @property
    def n_states(self) -> int:
        """Internal states per contact."""
        return len(self.state_names)

    @property
    def stick_coefficient(self) -> float | None:
        """Static coefficient of the stick cone ``|f| <= mu_s Fz``, or ``None``."""
        return None

    def stored_energy(self, fz: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Energy stored in the law's states [J]: ``fz`` (...,) and ``states`` (..., n)."""
        return np.zeros(np.shape(fz))

    @classmethod
    def stage_defaults(cls, stage: StageParameters) -> dict[str, float]:
        """Constructor arguments taken from the stage (default: none)."""
        return {}

    @classmethod
    def from_stage(cls, stage: StageParameters, **overrides: Any) -> FrictionLaw:
        """The law with the stage's values as defaults (:meth:`stage_defaults`)."""
        return _construct(cls, {**cls.stage_defaults(stage), **overrides})

    @classmethod
    def parameters(cls) -> dict[str, dict[str, str]]:
        """Unit and description of every parameter, keyed by name."""
        return {
            f.name: {"unit": f.metadata.get("unit", ""), "doc": f.metadata.get("doc", "")}
            for f in dataclasses.fields(cls)  # type: ignore[arg-type]
            if f.init
        }

    def to_dict(self) -> dict[str, Any]:
        """``{"law": name, parameter: value, ...}`` (a TOML ``[model.friction]`` table)."""
        out: dict[str, Any] = {"law": self.name}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            if f.init and getattr(self, f.name) is not None:
                value = getattr(self, f.name)
                out[f.name] = float(value) if isinstance(value, (int, float)) else value
        return out

    def force_samples(
        self, dv: np.ndarray, fz: np.ndarray, states: np.ndarray | None = None
    ) -> np.ndarray | None:
        """The slip-phase force [N] of many contacts at once, ``(..., 2)``, from slips
        ``dv`` ``(..., 2)`` [m/s], normal forces ``fz`` ``(...)`` [N] and the law's states
        ``(..., n_states)``, as the kernel computes it (at a constant normal force); None
        where the law has no array form (then :meth:`force` is the way, one contact at a
        time).  The package's laws have one; a run's Dataset holds the friction forces of
        laws that do."""
        return None

    def force(
        self, dv: Any, fz: float, states: Any = None, fz_rate: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """The kernel evaluated from Python: force [N] and state rates for one contact.

        Parameters
        ----------
        dv : two floats
            Relative velocity [m/s].
        fz : float
            Normal force [N].
        states : n_states floats, optional
            The law's states for this contact (zero if omitted).
        fz_rate : float
            Rate of the normal force [N/s].
        """
        n = self.n_states
        y = np.zeros(max(n, 1))
        if states is not None and n:
            y[:n] = np.asarray(states, dtype=float)
        out = np.zeros(max(n, 1))
        fx, fy, _, _ = self.kernels().force(
            self.packed(), float(dv[0]), float(dv[1]), float(fz), float(fz_rate), y,
            0 if n else -1, out,
        )  # fmt: skip
        return np.array([fx, fy]), out[:n].copy()


FRICTION_LAWS: dict[str, type[FrictionLaw]] = {}
"""The registered friction laws by name (:func:`register_friction_law`)."""


def register_friction_law(cls: type[FrictionLaw]) -> type[FrictionLaw]:
    """Class decorator: add a :class:`FrictionLaw` to :data:`FRICTION_LAWS`.

    Raises
    ------
    ParameterError
        If the class does not implement the contract or its name is taken by another
        class.
    """
    if not (isinstance(cls, type) and issubclass(cls, FrictionLaw)):
        raise ParameterError(f"friction: {cls!r} is not a FrictionLaw subclass")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise ParameterError(f"friction: {cls.__name__} has no name")
    if not dataclasses.is_dataclass(cls):
        raise ParameterError(f"friction: {cls.__name__} must be a frozen dataclass")
    for f in dataclasses.fields(cls):
        rule = f.metadata.get("rule")
        if rule is not None:
            try:
                as_rule(rule)
            except ValueError as exc:
                raise ParameterError(f"friction: {cls.__name__}.{f.name}: {exc}") from None
    kernels = cls.kernels()
    if not isinstance(kernels, LawKernels) or kernels.force is None:
        raise ParameterError(f"friction: {cls.__name__}.kernels() must give a force kernel")
    if cls.has_stick and (kernels.cone is None or kernels.slip is None):
        raise ParameterError(
            f"friction: {cls.__name__} has a stick phase and needs cone and slip kernels"
        )
    known = FRICTION_LAWS.get(name)
    if known is not None and known.__qualname__ != cls.__qualname__:
        raise ParameterError(f"friction: the name {name!r} is taken by {known.__name__}")
    FRICTION_LAWS[name] = cls
    return cls


def _law_class(name: Any) -> type[FrictionLaw]:
    from frictionstage.plugins import lookup

    importlib.import_module(BUILTIN_MODULE)  # registers the package's laws
    found = lookup(FRICTION_LAWS, name)
    if found is not None:
        return found  # type: ignore[return-value]
    valid = ", ".join(FRICTION_LAWS)
    raise ParameterError(f"friction: unknown friction law {name!r}; valid laws: {valid}")


def _construct(cls: type[FrictionLaw], params: Mapping[str, Any]) -> FrictionLaw:
    fields = [f.name for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]
    unknown = [k for k in params if k not in fields]
    if unknown:
        raise ParameterError(
            f"{unknown[0]}: not a parameter of the {cls.name!r} friction law; "
            f"valid parameters: {', '.join(fields)}"
        )
    return cls(**params)


def friction_law(name: str, **params: Any) -> FrictionLaw:
    """The friction law called ``name`` with the given parameters (others at their defaults).

    Raises
    ------
    ParameterError
        If the name is unknown (the message lists the valid names), a parameter is not one
        of the law's, or a value is invalid (the message names the field).
    """
    return _construct(_law_class(name), params)


def friction_law_from_stage(
    name: str, stage_params: StageParameters, **overrides: Any
) -> FrictionLaw:
    """The friction law ``name`` with the stage's values as defaults.

    The stage's ``friction_coefficient`` (``mu``) sets the Coulomb coefficient (``mu``,
    ``mu_k`` or ``mu_c``) and its ``viscous_friction`` (``Rv``) the viscous coefficient;
    LuGre derives its bristle parameters from the stage (:meth:`LuGreFriction.derive`);
    ``overrides`` replace any of them.

    Examples
    --------
    >>> law = friction_law_from_stage("stick-slip", StageParameters.preset("thesis"))
    >>> law.mu_k, law.mu_s, law.Rv
    (0.2, 0.24, 10.0)
    """
    return _law_class(name).from_stage(stage_params, **overrides)


def friction_law_from_mapping(
    data: Mapping[str, Any], stage: StageParameters, source: str = "friction"
) -> FrictionLaw:
    """A law from a ``{"law": name, parameter: value}`` mapping (a ``[model.friction]``
    table), with the stage's values for the parameters not given."""
    if not isinstance(data, Mapping) or "law" not in data:
        raise ParameterError(f"{source}: expected a table with law = NAME, got {data!r}")
    params = {k: v for k, v in data.items() if k != "law"}
    try:
        return friction_law_from_stage(data["law"], stage, **params)
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None


def laws_table(builtin_only: bool = False) -> str:
    """A markdown table of the registered laws, their parameters and units (for the docs:
    ``docs/friction_laws.md`` holds the built-in ones)."""
    lines = ["| law | what it is | parameters |", "|---|---|---|"]
    for name, cls in FRICTION_LAWS.items():
        if builtin_only and cls.__module__ != BUILTIN_MODULE:
            continue
        params = ", ".join(
            f"`{p}` [{meta['unit']}]" if meta["unit"] else f"`{p}`"
            for p, meta in cls.parameters().items()
        )
        states = f" States per contact: {', '.join(cls.state_names)}." if cls.state_names else ""
        summary = cls.summary.replace("|", "\\|")  # a bar would end the table cell
        lines.append(f"| `{name}` | {summary}.{states} | {params} |")
    return "\n".join(lines)
