"""Model options beyond the thesis: friction law, kinematics, tripod, normal contact, load.

``ModelOptions()`` is the thesis model exactly as ``d77.m`` computes it (and takes the
compiled fast path).  Every option combines with every preset and any number of actuators.

==================  ==========================================================================
option              values
==================  ==========================================================================
``friction``        a registered law (:data:`frictionstage.friction.FRICTION_LAWS`: ``thesis``
                    (eqs 52-57), ``regularized``, ``stick-slip``, ``lugre``, and any law
                    registered by the user), by name (its parameters from the stage) or as a
                    configured :class:`~frictionstage.friction.FrictionLaw`
``kinematics``      ``thesis``: stage velocity at the fixed actuator position (eqs 58-59),
                    torque about the moving centre (eq 66); ``exact``: both use the true lever
                    arm ``r_j - r_s`` (the contact point moves on the stage's underside), so
                    the power of the contact forces is consistent and the energy balance
                    closes; valid for any travel and rotation
``tripod``          ``linear``: the constant Jacobian of ``s77.m``; ``nonlinear``: the
                    configuration-dependent Jacobian and exact tip height of equations 1-3
``normal_contact``  ``state``: the thesis's ``Fcz`` states (``dFcz/dt = kz v_az`` in contact);
                    ``algebraic``: ``Fz = kz (za - gap)`` in contact (identical with located
                    events); ``preload``: the stage gets a vertical degree of freedom loaded by
                    its weight ``Ms g`` and the preload ``fp``, ``Fz = kz (za - z_s - gap)``,
                    with vertical damping ``vertical_damping``
``external_load``   a constant load ``(Fx, Fy, Tz)`` on the stage (all models)
==================  ==========================================================================
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

import numpy as np

from frictionstage.engine.layout import StateLayout, state_layout
from frictionstage.friction import (
    FRICTION_LAWS,
    FrictionLaw,
    friction_law_from_mapping,
    friction_law_from_stage,
)
from frictionstage.frozen import freeze, thaw
from frictionstage.params import ParameterError, StageParameters
from frictionstage.plugins import lookup

__all__ = [
    "ModelOptions",
    "OptionFlag",
    "option_flags",
    "KINEMATICS",
    "TRIPODS",
    "NORMAL_CONTACTS",
    "EQUATIONS",
]

KINEMATICS = ("thesis", "exact")
#: Where the equations come from: the hand derivation of frictionstage.engine.model, or the
#: stage's bond graph (frictionstage.bondgraph), derived and compiled as a model of its own.
EQUATIONS = ("hand", "bondgraph")
TRIPODS = ("linear", "nonlinear")
NORMAL_CONTACTS = ("state", "algebraic", "preload")

_OPTION_NAMES = (
    "friction",
    "kinematics",
    "tripod",
    "normal_contact",
    "vertical_damping",
    "external_load",
    "equations",
)


def _option(
    default: Any,
    *,
    doc: str,
    flag: str | None = None,
    choices: Any = None,
    metavar: tuple[str, ...] | None = None,
) -> Any:
    """A model option's field with what the command line says of it: its flag (``--flag``,
    or ``--plant-flag`` where it changes the closed loop's plant), its choices (a word from
    a list) or its numbers' names (``metavar``: that many numbers), and its help
    (:func:`option_flags`)."""
    return field(
        default=default,
        metadata={"doc": doc, "flag": flag, "choices": choices, "metavar": metavar},
    )


class OptionFlag(NamedTuple):
    """A model option's command-line flag (from :class:`ModelOptions`' field metadata)."""

    dest: str  #: the field
    flag: str  #: the flag without its dashes
    choices: tuple[str, ...] | None  #: the words it takes (None: numbers)
    doc: str  #: its help
    metavar: tuple[str, ...] | None  #: the names of its numbers (None: a word)


def option_flags() -> tuple[OptionFlag, ...]:
    """The model options set by a flag, each a word from a list or a fixed count of
    numbers, from :class:`ModelOptions`' field metadata."""
    out = []
    for f in fields(ModelOptions):
        md = f.metadata
        if not md.get("flag"):
            continue
        choices = tuple(md["choices"]) if md.get("choices") else None
        metavar = tuple(md["metavar"]) if md.get("metavar") else None
        out.append(OptionFlag(f.name, md["flag"], choices, md["doc"], metavar))
    return tuple(out)


def _choice(name: str, value: Any, valid: tuple[str, ...]) -> str:
    if value not in valid:
        raise ParameterError(f"{name}: unknown option {value!r}; valid: {', '.join(valid)}")
    return value


@dataclass(frozen=True)
class ModelOptions:
    """Which model to simulate (the defaults are the thesis's).

    Parameters
    ----------
    friction : str, mapping or FrictionLaw
        A law name (its parameters from the stage: ``mu = friction_coefficient``,
        ``Rv = viscous_friction``, LuGre's bristles derived from the stage), a mapping
        ``{"law": name, parameter: value, ...}`` (the others from the stage) or a configured
        :class:`~frictionstage.friction.FrictionLaw`.
    kinematics : {"thesis", "exact"}
    tripod : {"linear", "nonlinear"}
    normal_contact : {"state", "algebraic", "preload"}
    vertical_damping : float
        Damping of the stage's vertical motion with ``preload`` [kg/s].
    external_load : three floats
        A constant load on the stage ``(Fx [N], Fy [N], Tz [N m])`` (for example a spring
        or a process force), zero in the thesis.
    equations : {"hand", "bondgraph"}
        ``hand``: the equations of :mod:`frictionstage.engine.model`; ``bondgraph``: derived from
        the stage's bond graph (:mod:`frictionstage.bondgraph`, the thesis's model with
        either kinematics, three actuators) and compiled as a model of its own.
    """

    friction: Any = "thesis"
    kinematics: str = _option(
        "thesis", doc="thesis (eqs 58-59, 66) or exact (true lever arms)", flag="kinematics",
        choices=KINEMATICS,
    )  # fmt: skip
    tripod: str = _option(
        "linear", doc="linear (the constant Jacobian) or nonlinear (equations 1-3)",
        flag="tripod", choices=TRIPODS,
    )  # fmt: skip
    normal_contact: str = _option(
        "state", doc="state (Fcz states), algebraic or preload", flag="normal-contact",
        choices=NORMAL_CONTACTS,
    )  # fmt: skip
    vertical_damping: float = 1e4
    external_load: tuple[float, float, float] = _option(
        (0.0, 0.0, 0.0), doc="constant load on the stage [N, N, N m]", flag="external-load",
        metavar=("FX", "FY", "TZ"),
    )  # fmt: skip
    equations: str = _option(
        "hand", doc="the equations: hand (the derivation of frictionstage.engine.model, "
        "default) or bondgraph (derived from the stage's bond graph)", flag="model",
        choices=EQUATIONS,
    )  # fmt: skip
    _law: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    # The law's class travels with the options when they are pickled (to a worker process),
    # so that a law registered by the user's own module is imported and registered there.
    _law_class: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fr = self.friction
        if isinstance(fr, str):
            if lookup(FRICTION_LAWS, fr) is None:
                raise ParameterError(
                    f"friction: unknown law {fr!r}; valid: {', '.join(FRICTION_LAWS)}"
                )
        elif isinstance(fr, Mapping):
            if "law" not in fr or lookup(FRICTION_LAWS, fr["law"]) is None:
                raise ParameterError(
                    f"friction: expected a table with law = one of {', '.join(FRICTION_LAWS)}, "
                    f"got {dict(fr)!r}"
                )
            # the parameters are checked against the law now (with the thesis stage), so
            # that a bad name or value is refused here, naming it
            friction_law_from_mapping(thaw(fr), StageParameters())
            object.__setattr__(self, "friction", freeze(fr))  # no change behind the check
        elif not isinstance(fr, FrictionLaw):
            raise ParameterError(
                f"friction: expected a law name, a table or a FrictionLaw, got {fr!r}"
            )
        object.__setattr__(self, "_law_class", self.friction_class)
        _choice("kinematics", self.kinematics, KINEMATICS)
        _choice("tripod", self.tripod, TRIPODS)
        _choice("normal_contact", self.normal_contact, NORMAL_CONTACTS)
        _choice("equations", self.equations, EQUATIONS)
        v = self.vertical_damping
        if isinstance(v, bool) or not (
            isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v >= 0
        ):
            raise ParameterError(f"vertical_damping: must be finite and >= 0, got {v!r}")
        object.__setattr__(self, "vertical_damping", float(v))
        load = self.external_load
        if isinstance(load, (str, bytes, Mapping)) or not hasattr(load, "__len__"):
            raise ParameterError(f"external_load: expected (Fx, Fy, Tz), got {load!r}")
        items = tuple(load)
        if len(items) != 3 or any(
            isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer))
            for x in items
        ):
            raise ParameterError(
                f"external_load: expected three numbers (Fx, Fy, Tz), got {load!r}"
            )
        values = tuple(float(x) for x in items)
        if not all(np.isfinite(values)):
            raise ParameterError(f"external_load: must be finite, got {values}")
        object.__setattr__(self, "external_load", values)

    # ------------------------------------------------------------------ mappings
    @classmethod
    def from_mapping(
        cls, data: Mapping[str, Any], source: str = "model", base: ModelOptions | None = None
    ) -> ModelOptions:
        """Options from a mapping of option names to values (a TOML ``[model]`` table)."""
        if not isinstance(data, Mapping):
            raise ParameterError(f"{source}: must be a table, got {data!r}")
        unknown = [k for k in data if k not in _OPTION_NAMES]
        if unknown:
            raise ParameterError(
                f"{source}: unknown option {unknown[0]!r}; valid: {', '.join(_OPTION_NAMES)}"
            )
        kwargs = dict(data)
        if "external_load" in kwargs and not isinstance(kwargs["external_load"], (list, tuple)):
            raise ParameterError(
                f"{source}: external_load: expected [Fx, Fy, Tz], got {kwargs['external_load']!r}"
            )
        try:
            return cls(**kwargs) if base is None else base.replace(**kwargs)
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """The options as a TOML-ready mapping (a configured law as a table)."""
        fr = self.friction
        if isinstance(fr, FrictionLaw):
            fr = fr.to_dict()
        elif isinstance(fr, Mapping):
            fr = thaw(fr)
        return {
            "friction": fr,
            "kinematics": self.kinematics,
            "tripod": self.tripod,
            "normal_contact": self.normal_contact,
            "vertical_damping": self.vertical_damping,
            "external_load": list(self.external_load),
            "equations": self.equations,
        }

    def replace(self, **changes: Any) -> ModelOptions:
        """A copy with some options changed (validated again)."""
        unknown = [k for k in changes if k not in _OPTION_NAMES]
        if unknown:
            raise ParameterError(
                f"model: unknown option {unknown[0]!r}; valid: {', '.join(_OPTION_NAMES)}"
            )
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ derived
    def law(self, params: StageParameters) -> FrictionLaw:
        """The friction law, configured from the stage where given by name or table."""
        fr = self.friction
        if isinstance(fr, FrictionLaw):
            return fr
        key = (repr(fr), params)
        if key not in self._law:
            if isinstance(fr, str):
                self._law[key] = friction_law_from_stage(fr, params)
            else:
                self._law[key] = friction_law_from_mapping(thaw(fr), params)
        return self._law[key]

    @property
    def friction_name(self) -> str:
        fr = self.friction
        if isinstance(fr, str):
            return fr
        if isinstance(fr, Mapping):
            return str(fr["law"])
        return fr.name

    @property
    def friction_class(self) -> type[FrictionLaw]:
        fr = self.friction
        if isinstance(fr, FrictionLaw):
            return type(fr)
        cls = FRICTION_LAWS.get(self.friction_name)
        if cls is None and self._law_class is not None:  # unpickled in a worker process
            cls = self._law_class
            FRICTION_LAWS.setdefault(cls.name, cls)
        if cls is None:
            raise ParameterError(f"friction: unknown law {self.friction_name!r}")
        return cls

    @property
    def has_vertical(self) -> bool:
        return self.normal_contact == "preload"

    def layout(self, params: StageParameters) -> StateLayout:
        """The state layout of this model on this stage."""
        return state_layout(params.n_actuators, self.has_vertical, self.law(params).n_states)

    def n_extra_states(self, params: StageParameters) -> int:
        """States after the physical ones and the quadratures."""
        return self.layout(params).n_extra

    def extra_state_names(self, params: StageParameters) -> list[str]:
        lay = self.layout(params)
        return list(lay.names(self.friction_class.state_names)[lay.n_core :])

    @property
    def is_thesis(self) -> bool:
        """True for the thesis model itself (any external load aside)."""
        return (
            self.friction_name == "thesis"
            and isinstance(self.friction, str)
            and self.kinematics == "thesis"
            and self.tripod == "linear"
            and self.normal_contact == "state"
        )

    def external_equations(self) -> Any:
        """The equations that replace the hand ones in the compiled core, or None: for
        ``equations = "bondgraph"`` the stage's graph for the kinematics
        (:class:`~frictionstage.bondgraph.plug.GraphEquations`)."""
        if self.equations != "bondgraph":
            return None
        from frictionstage.bondgraph.plug import GraphEquations, graph_for

        return GraphEquations(graph_for(self.kinematics))

    def closed_form_free_flight(self) -> bool:
        """Whether free-flight phases have the closed-form solution (a rigidly held stage
        and the thesis's linear tip height; the drive must be harmonic too)."""
        return not self.has_vertical and self.tripod == "linear"

    def describe(self, params: StageParameters | None = None) -> dict[str, Any]:
        """What ``summary.json`` reports under ``"model"``: the options, the law's
        parameters (with ``params``, as the law runs on that stage: its defaults taken from
        it) and the external load [N, N, N m]."""
        out: dict[str, Any] = {
            "friction": self.friction_name,
            "kinematics": self.kinematics,
            "tripod": self.tripod,
            "normal_contact": self.normal_contact,
            "equations": self.equations,
        }
        if params is not None:
            law = self.law(params).to_dict()
            law.pop("law", None)
            out["friction_parameters"] = law
        elif not isinstance(self.friction, str):
            law_obj = self.friction if isinstance(self.friction, FrictionLaw) else None
            out["friction_parameters"] = (
                law_obj.to_dict() if law_obj is not None else thaw(self.friction)
            )
        out["external_load"] = list(self.external_load)
        if self.has_vertical:
            out["vertical_damping"] = self.vertical_damping
        return out

    def unused_parameters(self) -> dict[str, str]:
        """Stage parameters and options that do not enter this model, with the reason (an
        explicit change of one is refused by the command line: it would have no effect)."""
        out: dict[str, str] = {}
        if not self.has_vertical:
            why = "does not enter the model unless normal_contact = 'preload'"
            out["gravity"] = why
            out["preload"] = why
            out["vertical_damping"] = why
        return out

    def check(self, params: StageParameters, drive=None) -> None:
        """Refuse combinations that have no meaning, naming the option and the reason."""
        from frictionstage.drive import QUASISTATIC

        law = self.friction_class
        if drive is not None and drive.supports(QUASISTATIC) and not law.holds_at_zero_slip:
            holding = [n for n, c in FRICTION_LAWS.items() if c.holds_at_zero_slip]
            raise ParameterError(
                f"friction: the {law.name} law has no stick state and its force jumps at zero "
                f"slip; with the {drive.kind} drive the tips sit at zero slip, where it chatters "
                f"and cannot be integrated; use {', '.join(holding)}"
            )
        if self.has_vertical and params.stage_mass * params.gravity + params.preload <= 0:
            raise ParameterError(
                "normal_contact: 'preload' needs a load pressing the stage onto the tips "
                "(gravity or preload must be positive)"
            )
        self.law(params)  # the law's parameters from this stage must be valid
        if self.equations == "bondgraph":
            if params.n_actuators != 3:
                raise ParameterError(
                    "equations: the stage's bond graph has three actuators, the stage "
                    f"{params.n_actuators}"
                )
            others = {
                "friction": (self.friction, "thesis"),
                "tripod": (self.tripod, "linear"),
                "normal_contact": (self.normal_contact, "state"),
            }
            for name, (value, needed) in others.items():
                if value != needed:
                    raise ParameterError(
                        f"equations: the stage's bond graph is the thesis's model; {name} "
                        f"must be {needed!r} with it, got {value!r}"
                    )
            if any(self.external_load):
                raise ParameterError("equations: the stage's bond graph has no external load")
