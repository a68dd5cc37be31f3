"""Friction laws of a point contact in the tangential plane, with a time-varying normal force.

A friction law maps the relative tangential velocity ``dv = v_tip - v_stage`` [m/s] (thesis
sections 3.4-3.5: the velocity of the driving tip minus the velocity of the stage at the
contact) and the normal contact force ``Fz >= 0`` [N] (the thesis's ``Fcz``) to the
tangential force on the stage ``f`` [N].  The thesis's law (equations 17-18 and 52-57) is::

    f = mu Fz dv / |dv| + Rv dv                                              (52-57)

A law is one unit: one class (:class:`FrictionLaw`) that owns its parameters (with units and
checks), its compiled force kernel, its extra states and their names, their stored energy
and, for laws with a true stick phase, its stick/slip event functions.  The registry
:data:`FRICTION_LAWS` (filled by :func:`register_friction_law`) feeds the model options, the
command line's choices and help, and the documentation table (:func:`laws_table`).  Adding a
law is writing one such class; nothing else in the package changes:

``"thesis"``       :class:`ThesisFriction`, equations 52-57 with the 0/0 guard at ``dv = 0``.
``"regularized"``  :class:`RegularizedFriction`, ``|dv|`` replaced by
                   ``sqrt(|dv|^2 + v_reg^2)``; smooth, but it creeps (:func:`creep_velocity`).
``"stick-slip"``   :class:`StickSlipFriction`, kinetic and static coefficients; the stick phase
                   is a constraint the integrator handles (events on :func:`cone_margin` and
                   :func:`slip_margin`).
``"lugre"``        :class:`LuGreFriction`, the LuGre model (Canudas de Wit et al. 1995, see
                   :data:`LUGRE_CITATION`) with a 2-D bristle state per contact and the
                   velocity-dependent damping of Olsson et al. 1998 (:data:`OLSSON_CITATION`).

:func:`friction_force_reference` is an independent plain-numpy implementation of the built-in
laws that the tests compare the kernels with.  Two 1-DOF test benches (no stage model)
exercise a law alone: :func:`mass_spring_bench` (the 1995 paper's stick-slip example) and
:func:`presliding_bench` / :func:`applied_force_bench` (a mass under a prescribed force); they
evaluate the law through its compiled kernel, so they validate the very code the stage calls.

Examples
--------
>>> law = friction_law("regularized", mu=0.2, Rv=0.0, v_reg=1e-6)
>>> law.packed()
array([2.e-01, 0.e+00, 1.e-06])
>>> round(creep_velocity(law, load=0.6, fz=5.0), 15)  # 1e-6 * 0.6 / sqrt(1.0 - 0.36)
7.5e-07
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numba import njit

from frictionstage.params import ParameterError, Rule, StageParameters, as_rule, check_number

__all__ = [
    "LUGRE_CITATION",
    "LUGRE_1995_EXAMPLE",
    "OLSSON_CITATION",
    "MINDLIN_CITATION",
    "FrictionLaw",
    "LawKernels",
    "ThesisFriction",
    "RegularizedFriction",
    "StickSlipFriction",
    "LuGreFriction",
    "FRICTION_LAWS",
    "register_friction_law",
    "friction_law",
    "friction_law_from_stage",
    "friction_law_from_mapping",
    "laws_table",
    "creep_velocity",
    "in_cone",
    "cone_margin",
    "slip_margin",
    "friction_force_reference",
    "BenchResult",
    "applied_force_bench",
    "mass_spring_bench",
    "presliding_bench",
]

LUGRE_CITATION = (
    "C. Canudas de Wit, H. Olsson, K. J. Astrom, P. Lischinsky, 'A new model for control of "
    "systems with friction', IEEE Transactions on Automatic Control 40(3), 419-425, 1995"
)
OLSSON_CITATION = (
    "H. Olsson, K. J. Astrom, C. Canudas de Wit, M. Gafvert, P. Lischinsky, 'Friction models "
    "and friction compensation', European Journal of Control 4(3), 176-195, 1998 (section 3.6: "
    "a velocity-dependent damping sigma1(v) = sigma1 exp(-(v/v_d)^2) keeps the model "
    "dissipative and the force near the Stribeck curve in sliding)"
)
MINDLIN_CITATION = (
    "R. D. Mindlin, 'Compliance of elastic bodies in contact', J. Appl. Mech. 16, 259-268, "
    "1949; K. L. Johnson, Contact Mechanics (Cambridge, 1985), eq. 7.39: the tangential "
    "stiffness of an elastic contact is 2(1 - nu)/(2 - nu) times its normal stiffness"
)

LUGRE_1995_EXAMPLE: dict[str, float] = {
    "sigma0": 1e5,  # bristle stiffness [N/m]
    "sigma1": math.sqrt(1e5),  # bristle damping [N s/m]
    "sigma2": 0.4,  # viscous coefficient [N s/m]
    "Fc": 1.0,  # Coulomb force [N]
    "Fs": 1.5,  # static (stiction) force [N]
    "vs": 1e-3,  # Stribeck velocity [m/s]
}
"""The parameters of the 1995 paper's simulations (:data:`LUGRE_CITATION`), in its units."""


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


# ---------------------------------------------------------------------------- kernels
# The packed parameters of each law (its packed() and its kernels read these slots).
TH_MU, TH_RV = 0, 1  # thesis
RG_MU, RG_RV, RG_VREG = 0, 1, 2  # regularized
SS_MU_K, SS_MU_S, SS_RV, SS_V_STICK = 0, 1, 2, 3  # stick-slip
LG_MU_C, LG_MU_S, LG_V_S, LG_SIGMA0, LG_SIGMA1, LG_SIGMA2, LG_INV_VD = range(7)  # LuGre
LG_ZX, LG_ZY = 0, 1  # LuGre's states per contact: the bristle deflection


@njit
def _thesis_force(fp, dvx, dvy, fz, fz_rate, y, iz, out):  # pragma: no cover - compiled
    """Equations 52-57: ``mu Fz dv/|dv| + Rv dv``, the Coulomb part 0 at zero slip."""
    mu = fp[TH_MU]
    rv = fp[TH_RV]
    speed = math.sqrt(dvx * dvx + dvy * dvy)
    fx = rv * dvx
    fy = rv * dvy
    if speed > 0.0:  # dv/|dv| is 0/0 at zero slip: the Coulomb part is taken as 0 there
        # Divide dv first: mu Fz / |dv| overflows for denormal slip (long idle phases).
        coulomb = mu * fz
        fx += coulomb * (dvx / speed)
        fy += coulomb * (dvy / speed)
    return fx, fy, 0.0, rv * (dvx * dvx + dvy * dvy)


@njit
def _regularized_force(fp, dvx, dvy, fz, fz_rate, y, iz, out):  # pragma: no cover
    """``mu Fz dv / sqrt(|dv|^2 + v_reg^2) + Rv dv``."""
    mu = fp[RG_MU]
    rv = fp[RG_RV]
    scale = math.hypot(math.hypot(dvx, dvy), fp[RG_VREG])
    fx = rv * dvx
    fy = rv * dvy
    if scale > 0.0:
        coulomb = mu * fz
        fx += coulomb * (dvx / scale)
        fy += coulomb * (dvy / scale)
    return fx, fy, 0.0, rv * (dvx * dvx + dvy * dvy)


@njit
def _stick_slip_force(fp, dvx, dvy, fz, fz_rate, y, iz, out):  # pragma: no cover
    """The slip-phase force ``mu_k Fz dv/|dv| + Rv dv`` (the stick phase is a constraint)."""
    mu = fp[SS_MU_K]
    rv = fp[SS_RV]
    speed = math.sqrt(dvx * dvx + dvy * dvy)
    fx = rv * dvx
    fy = rv * dvy
    if speed > 0.0:
        coulomb = mu * fz
        fx += coulomb * (dvx / speed)
        fy += coulomb * (dvy / speed)
    return fx, fy, 0.0, rv * (dvx * dvx + dvy * dvy)


@njit
def _stick_slip_cone(fp, fx, fy, fz):  # pragma: no cover - compiled
    """``mu_s Fz - |f|`` [N]."""
    return fp[SS_MU_S] * fz - math.hypot(fx, fy)


@njit
def _stick_slip_slip(fp, dvx, dvy):  # pragma: no cover - compiled
    """``|dv| - v_stick`` [m/s]."""
    return math.hypot(dvx, dvy) - fp[SS_V_STICK]


@njit
def _lugre_force(fp, dvx, dvy, fz, fz_rate, y, iz, out):  # pragma: no cover - compiled
    """LuGre scaled by the normal force, with velocity-dependent bristle damping."""
    mu_c = fp[LG_MU_C]
    mu_s = fp[LG_MU_S]
    v_s = fp[LG_V_S]
    sigma0 = fp[LG_SIGMA0]
    sigma1 = fp[LG_SIGMA1]
    sigma2 = fp[LG_SIGMA2]
    inv_vd = fp[LG_INV_VD]
    zx = y[iz + LG_ZX]
    zy = y[iz + LG_ZY]
    speed = math.hypot(dvx, dvy)
    ratio = speed / v_s
    mu_v = mu_c + (mu_s - mu_c) * math.exp(-ratio * ratio)
    rate = sigma0 * speed / mu_v  # mu_v >= min(mu_c, mu_s) > 0: no 0/0
    dzx = dvx - rate * zx
    dzy = dvy - rate * zy
    damping = sigma1
    if inv_vd > 0.0:
        q = speed * inv_vd
        damping = sigma1 * math.exp(-q * q)
    fx = fz * (sigma0 * zx + damping * dzx) + sigma2 * dvx
    fy = fz * (sigma0 * zy + damping * dzy) + sigma2 * dvy
    out[iz + LG_ZX] = dzx
    out[iz + LG_ZY] = dzy
    zz = zx * zx + zy * zy
    # Bristle energy Fz sigma0 |z|^2 / 2; its rate includes the normal force's own change.
    stored = 0.5 * fz_rate * sigma0 * zz + fz * sigma0 * (zx * dzx + zy * dzy)
    return fx, fy, stored, sigma2 * (dvx * dvx + dvy * dvy)


# ---------------------------------------------------------------------------- the laws
@register_friction_law
@dataclass(frozen=True)
class ThesisFriction(FrictionLaw):
    """The thesis's Coulomb plus viscous law (equations 17-18, 52-57).

    .. math:: f = \\mu F_z \\, dv / |dv| + R_v \\, dv, \\qquad f = R_v \\, dv \\ \\text{at}\\ dv = 0

    At zero slip the Coulomb direction ``dv/|dv|`` is 0/0; the law takes it as 0 (the thesis
    code's ``NaN``-free reading), so ``f = Rv dv = 0`` there.  For 1-D benches the set-valued
    (Filippov) closure at ``dv = 0`` is used: the contact sticks while
    ``|f_required| <= mu Fz`` (:attr:`stick_coefficient` is ``mu``).

    Attributes
    ----------
    mu : float
        Coulomb friction coefficient ``mu`` [-] (default 0.2, the thesis's value).
    Rv : float
        Viscous friction resistance ``Rv = bx = by`` [kg/s] (default 10, the thesis's value).
    """

    name: ClassVar[str] = "thesis"
    summary: ClassVar[str] = "Coulomb plus viscous, mu Fz dv/|dv| + Rv dv (eqs 52-57)"
    holds_at_zero_slip: ClassVar[bool] = False  # the sign jumps, with no stick phase

    mu: float = _p(0.2, "1", "Coulomb friction coefficient")
    Rv: float = _p(10.0, "kg/s", "viscous friction resistance")

    @classmethod
    def kernels(cls) -> LawKernels:
        return LawKernels(_thesis_force)

    def packed(self) -> np.ndarray:
        """``[mu, Rv]``."""
        return np.array([self.mu, self.Rv])

    @property
    def stick_coefficient(self) -> float:
        """``mu``: the cone of the law's set-valued closure at ``dv = 0``."""
        return self.mu

    @classmethod
    def stage_defaults(cls, stage: StageParameters) -> dict[str, float]:
        return {"mu": stage.friction_coefficient, "Rv": stage.viscous_friction}


@register_friction_law
@dataclass(frozen=True)
class RegularizedFriction(FrictionLaw):
    """The thesis's law with the Coulomb term smoothed at zero slip.

    .. math:: f = \\mu F_z \\, dv / \\sqrt{|dv|^2 + v_{reg}^2} + R_v \\, dv

    Smooth and equal to the thesis law to within ``mu Fz v_reg^2 / (2 |dv|^2)`` for
    ``|dv| >> v_reg``.  The price is **creep**: under a steady tangential load
    ``F < mu Fz`` with ``Rv = 0`` the contact slides at ``|dv| = v_reg F / sqrt((mu Fz)^2 -
    F^2)`` (:func:`creep_velocity`).

    Attributes
    ----------
    mu : float
        Coulomb friction coefficient ``mu`` [-] (default 0.2).
    Rv : float
        Viscous friction resistance ``Rv`` [kg/s] (default 10).
    v_reg : float
        Regularization velocity ``v_reg`` [m/s] (default 1e-6); 0 gives the thesis law.
    """

    name: ClassVar[str] = "regularized"
    summary: ClassVar[str] = "thesis law smoothed at zero slip by v_reg (creeps under load)"

    mu: float = _p(0.2, "1", "Coulomb friction coefficient")
    Rv: float = _p(10.0, "kg/s", "viscous friction resistance")
    v_reg: float = _p(1e-6, "m/s", "regularization velocity")

    @classmethod
    def kernels(cls) -> LawKernels:
        return LawKernels(_regularized_force)

    def packed(self) -> np.ndarray:
        """``[mu, Rv, v_reg]``."""
        return np.array([self.mu, self.Rv, self.v_reg])

    @classmethod
    def stage_defaults(cls, stage: StageParameters) -> dict[str, float]:
        return {"mu": stage.friction_coefficient, "Rv": stage.viscous_friction}


@register_friction_law
@dataclass(frozen=True)
class StickSlipFriction(FrictionLaw):
    """Coulomb friction with distinct static and kinetic coefficients, plus viscous friction.

    In slip (``|dv| > 0``) ``f = mu_k Fz dv / |dv| + Rv dv``.  In stick (``dv = 0``) the
    tangential force is whatever the rest of the system requires to keep ``dv = 0`` (a
    constraint force), as long as it lies in the friction cone ``|f| <= mu_s Fz``.  The
    integrator switches on two event functions:

    - stick -> slip when :func:`cone_margin` ``= mu_s Fz - |f_required|`` crosses zero
      downward (the required force leaves the cone, which also happens when ``Fz`` drops);
    - slip -> stick when :func:`slip_margin` ``= |dv| - v_stick`` crosses zero downward *and*
      the force required to hold ``dv = 0`` is inside the cone; otherwise the contact keeps
      slipping (in 2-D, ``|dv|`` passes near zero rather than through it, hence the
      threshold).

    Attributes
    ----------
    mu_k : float
        Kinetic coefficient ``mu_k`` [-] (default 0.2, the thesis's ``mu``).
    mu_s : float
        Static coefficient ``mu_s >= mu_k`` [-]; default ``1.2 mu_k`` (a typical
        static-to-kinetic ratio for dry contacts; the thesis gives none).
    Rv : float
        Viscous friction resistance ``Rv`` [kg/s] (default 10).
    v_stick : float
        Slip-to-stick velocity threshold [m/s] (default 1e-7).
    """

    name: ClassVar[str] = "stick-slip"
    summary: ClassVar[str] = "true stick: constraint force inside mu_s Fz, mu_k Fz in slip"
    has_stick: ClassVar[bool] = True

    mu_k: float = _p(0.2, "1", "kinetic friction coefficient")
    mu_s: float | None = _p(None, "1", "static friction coefficient (default 1.2 mu_k)")
    Rv: float = _p(10.0, "kg/s", "viscous friction resistance")
    v_stick: float = _p(1e-7, "m/s", "slip-to-stick velocity threshold")

    STATIC_RATIO: ClassVar[float] = 1.2

    def validate(self) -> None:
        if self.mu_s is None:
            object.__setattr__(self, "mu_s", self.STATIC_RATIO * self.mu_k)
        if self.mu_s < self.mu_k:
            raise ParameterError(f"mu_s: must be >= mu_k ({self.mu_k}), got {self.mu_s}")

    @classmethod
    def kernels(cls) -> LawKernels:
        return LawKernels(_stick_slip_force, _stick_slip_cone, _stick_slip_slip)

    def packed(self) -> np.ndarray:
        """``[mu_k, mu_s, Rv, v_stick]``."""
        return np.array([self.mu_k, self.mu_s, self.Rv, self.v_stick])

    @property
    def stick_coefficient(self) -> float:
        """``mu_s``."""
        return float(self.mu_s)  # type: ignore[arg-type]

    @classmethod
    def stage_defaults(cls, stage: StageParameters) -> dict[str, float]:
        return {"mu_k": stage.friction_coefficient, "Rv": stage.viscous_friction}


@register_friction_law
@dataclass(frozen=True)
class LuGreFriction(FrictionLaw):
    """The LuGre model (:data:`LUGRE_CITATION`) in 2-D, scaled by the normal force.

    Each contact carries a bristle deflection ``z = (zx, zy)`` [m]::

        mu(v)      = mu_c + (mu_s - mu_c) exp(-(v / v_s)^2),      v = |dv|
        dz/dt      = dv - sigma0 v z / mu(v)
        sigma1(v)  = sigma1 exp(-(v / v_d)^2)                       (Olsson et al. 1998)
        f          = Fz (sigma0 z + sigma1(v) dz/dt) + sigma2 dv

    ``sigma0`` [1/m] and ``sigma1`` [s/m] are per unit normal force and ``sigma2`` [N s/m] is
    the viscous coefficient, so nothing is singular at ``Fz = 0``.  For a constant normal
    force ``F_n`` and constant damping (``damping_velocity`` infinite) this is exactly the
    1995 model with ``sigma0_paper = F_n sigma0``, ``sigma1_paper = F_n sigma1``,
    ``F_c = mu_c F_n``, ``F_s = mu_s F_n`` (:meth:`from_paper` converts).

    With constant damping, a contact that starts sliding fast (the stage's tips touch down at
    ~0.1 m/s relative to it) carries the damping force ``Fz sigma1 dv`` until the bristle has
    built up: with the 1995 paper's ``sigma1`` that is many times the friction cone.  The
    velocity-dependent damping of :data:`OLSSON_CITATION` removes it in sliding and keeps it
    near zero slip, where it damps the pre-sliding oscillation; :meth:`for_stage` (the
    default in the stage model) uses it, with ``sigma0`` from the contact's tangential
    stiffness (:data:`MINDLIN_CITATION`) and ``sigma1`` at critical damping of the tip mass
    on that stiffness.

    Attributes
    ----------
    mu_c : float
        Coulomb coefficient ``mu_c = F_c / F_n`` [-], > 0 (default 1.0).
    mu_s : float
        Static coefficient ``mu_s >= mu_c`` [-]; default ``1.5 mu_c``.
    v_s : float
        Stribeck velocity ``v_s`` [m/s], > 0 (default 1e-3).
    sigma0 : float
        Bristle stiffness per unit normal force [1/m], > 0 (default 1e5).
    sigma1 : float
        Bristle damping at zero slip per unit normal force [s/m] (default ``sqrt(1e5)``).
    sigma2 : float
        Viscous coefficient [N s/m] (default 0.4).
    damping_velocity : float
        ``v_d`` of the velocity-dependent damping [m/s] (default infinite: constant damping,
        as in the 1995 paper).

    The defaults are the 1995 example (:data:`LUGRE_1995_EXAMPLE`) at ``F_n = 1`` N.
    """

    name: ClassVar[str] = "lugre"
    summary: ClassVar[str] = (
        "LuGre bristle model scaled by Fz (Canudas de Wit 1995), damping fading with slip"
    )
    state_names: ClassVar[tuple[str, ...]] = ("bristle_x", "bristle_y")

    mu_c: float = _p(1.0, "1", "Coulomb coefficient", "positive")
    mu_s: float | None = _p(None, "1", "static coefficient (default 1.5 mu_c)", "positive")
    v_s: float = _p(1e-3, "m/s", "Stribeck velocity", "positive")
    sigma0: float = _p(1e5, "1/m", "bristle stiffness per unit normal force", "positive")
    sigma1: float = _p(math.sqrt(1e5), "s/m", "bristle damping per unit normal force")
    sigma2: float = _p(0.4, "N s/m", "viscous coefficient")
    damping_velocity: float = _p(math.inf, "m/s", "velocity scale of the bristle damping", None)

    STATIC_RATIO: ClassVar[float] = 1.5
    POISSON_RATIO: ClassVar[float] = 0.3

    def validate(self) -> None:
        if self.mu_s is None:
            object.__setattr__(self, "mu_s", self.STATIC_RATIO * self.mu_c)
        if self.mu_s < self.mu_c:
            raise ParameterError(f"mu_s: must be >= mu_c ({self.mu_c}), got {self.mu_s}")
        vd = self.damping_velocity
        if isinstance(vd, bool) or not isinstance(vd, (int, float, np.floating, np.integer)):
            raise ParameterError(f"damping_velocity: must be a number, got {vd!r}")
        if not float(vd) > 0.0:  # also refuses NaN; infinity means constant damping
            raise ParameterError(f"damping_velocity: must be positive, got {vd}")
        object.__setattr__(self, "damping_velocity", float(vd))

    @classmethod
    def kernels(cls) -> LawKernels:
        return LawKernels(_lugre_force)

    @classmethod
    def from_paper(
        cls,
        sigma0: float,
        sigma1: float,
        sigma2: float,
        Fc: float,
        Fs: float,
        vs: float,
        normal_force: float,
    ) -> LuGreFriction:
        """The law equivalent to the 1995 paper's parameters at normal force ``F_n``.

        Parameters
        ----------
        sigma0 : float
            Bristle stiffness [N/m].
        sigma1 : float
            Bristle damping [N s/m].
        sigma2 : float
            Viscous coefficient [N s/m].
        Fc, Fs : float
            Coulomb and static friction forces [N].
        vs : float
            Stribeck velocity [m/s].
        normal_force : float
            The normal force ``F_n`` > 0 [N] at which the paper's forces hold.

        Examples
        --------
        >>> law = LuGreFriction.from_paper(**LUGRE_1995_EXAMPLE, normal_force=10.0)
        >>> law.mu_c, law.mu_s, law.sigma0
        (0.1, 0.15, 10000.0)
        """
        fn = check_number("normal_force", normal_force, "positive")
        return cls(
            mu_c=Fc / fn,
            mu_s=Fs / fn,
            v_s=vs,
            sigma0=sigma0 / fn,
            sigma1=sigma1 / fn,
            sigma2=sigma2,
        )

    @classmethod
    def stage_defaults(cls, stage: StageParameters) -> dict[str, float]:
        """Parameters derived from the stage (see :meth:`derive`)."""
        return cls.derive(stage)

    @classmethod
    def derive(cls, stage: StageParameters, damping_ratio: float = 1.0) -> dict[str, float]:
        """LuGre's stage parameters from the stage itself.

        - ``mu_c`` is the stage's ``mu``, ``mu_s`` 1.5 times it, ``sigma2`` its ``Rv``;
        - the bristle stiffness is the contact's tangential stiffness, ``k_t = 2 (1 - nu) /
          (2 - nu) kz`` with ``nu = 0.3`` (:data:`MINDLIN_CITATION`), per unit of the
          stage's characteristic contact force ``F_n = kz delta`` (the contact compressed by
          one gap: 100 N on the thesis's stage, whose contacts peak at 134 N): ``sigma0 =
          k_t / F_n``, about the 1995 paper's 1e5 per newton for the thesis's stage;
        - the damping at zero slip is ``damping_ratio`` (default 1, critical) of the
          bristle spring on the tip's lateral mass ``m_t`` (the element masses seen through
          the tripod Jacobian): ``sigma1 = 2 zeta sqrt(k_t m_t) / F_n``;
        - the damping fades with slip at ``v_d = v_s`` (:data:`OLSSON_CITATION`).

        Returns the constructor arguments.
        """
        from frictionstage.kinematics import thesis_jacobian

        zeta = check_number("damping_ratio", damping_ratio, "nonnegative")
        nu = cls.POISSON_RATIO
        k_t = 2.0 * (1.0 - nu) / (2.0 - nu) * stage.contact_stiffness
        f_n = stage.contact_stiffness * stage.gap
        jac = thesis_jacobian(stage.element_positions(), stage.tip_length)[:2]
        # kinetic energy Ma |v_elements|^2 / 2 with the tip moving laterally: the elements'
        # least-norm velocities, m_t = Ma / mean eigenvalue of J_lat J_lat^T
        m_t = stage.element_mass / float(np.mean(np.linalg.eigvalsh(jac @ jac.T)))
        v_s = 1e-3
        return {
            "mu_c": stage.friction_coefficient if stage.friction_coefficient > 0 else 1e-6,
            "sigma2": stage.viscous_friction,
            "v_s": v_s,
            "sigma0": k_t / f_n,
            "sigma1": 2.0 * zeta * math.sqrt(k_t * m_t) / f_n,
            "damping_velocity": v_s,
        }

    def packed(self) -> np.ndarray:
        """``[mu_c, mu_s, v_s, sigma0, sigma1, sigma2, 1/v_d]`` (``1/v_d`` 0: constant)."""
        inv_vd = 0.0 if math.isinf(self.damping_velocity) else 1.0 / self.damping_velocity
        return np.array(
            [self.mu_c, self.mu_s, self.v_s, self.sigma0, self.sigma1, self.sigma2, inv_vd]
        )

    def stored_energy(self, fz: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Bristle energy ``Fz sigma0 |z|^2 / 2`` [J]."""
        z = np.asarray(states, dtype=float)
        return 0.5 * np.asarray(fz) * self.sigma0 * np.sum(z * z, axis=-1)

    def stribeck_coefficient(self, speed: np.ndarray | float) -> np.ndarray:
        """``mu(v) = mu_c + (mu_s - mu_c) exp(-(v/v_s)^2)`` at slip speeds ``v >= 0`` [-]."""
        v = np.asarray(speed, dtype=float)
        return self.mu_c + (self.mu_s - self.mu_c) * np.exp(-((v / self.v_s) ** 2))

    def damping(self, speed: np.ndarray | float) -> np.ndarray:
        """``sigma1(v)`` [s/m] at slip speeds ``v >= 0``."""
        v = np.asarray(speed, dtype=float)
        return self.sigma1 * np.exp(-((v / self.damping_velocity) ** 2))

    def steady_state_force(self, velocity: np.ndarray | float, fz: float) -> np.ndarray:
        """The Stribeck curve ``f_ss(v) = Fz mu(|v|) sign(v) + sigma2 v`` [N] (1-D, signed)."""
        v = np.asarray(velocity, dtype=float)
        return fz * self.stribeck_coefficient(np.abs(v)) * np.sign(v) + self.sigma2 * v

    def paper_parameters(self, normal_force: float) -> dict[str, float]:
        """The 1995 paper's parameters of this law at normal force ``F_n`` [N]."""
        fn = check_number("normal_force", normal_force, "positive")
        return {
            "sigma0": self.sigma0 * fn,
            "sigma1": self.sigma1 * fn,
            "sigma2": self.sigma2,
            "Fc": self.mu_c * fn,
            "Fs": float(self.mu_s) * fn,  # type: ignore[arg-type]
            "vs": self.v_s,
        }


def _law_class(name: Any) -> type[FrictionLaw]:
    from frictionstage.plugins import lookup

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
        if builtin_only and cls.__module__ != __name__:
            continue
        params = ", ".join(
            f"`{p}` [{meta['unit']}]" if meta["unit"] else f"`{p}`"
            for p, meta in cls.parameters().items()
        )
        states = f" States per contact: {', '.join(cls.state_names)}." if cls.state_names else ""
        summary = cls.summary.replace("|", "\\|")  # a bar would end the table cell
        lines.append(f"| `{name}` | {summary}.{states} | {params} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- helpers
def creep_velocity(law: FrictionLaw, load: float, fz: float) -> float:
    """Steady slip speed of a regularized contact under a constant tangential load [m/s].

    Solves ``mu Fz v / sqrt(v^2 + v_reg^2) + Rv v = |F|`` for ``v >= 0``; with ``Rv = 0``
    that is ``v = v_reg |F| / sqrt((mu Fz)^2 - F^2)``, infinite for ``|F| >= mu Fz``.

    Raises
    ------
    ParameterError
        If ``law`` is not a :class:`RegularizedFriction` (the other laws hold a load in the
        cone without creeping).
    """
    if not isinstance(law, RegularizedFriction):
        raise ParameterError(
            f"law: creep_velocity is defined for the regularized law, got {law.name!r}"
        )
    f = abs(float(load))
    cap = law.mu * check_number("fz", fz, "nonnegative")
    if f == 0.0:
        return 0.0
    if law.Rv == 0.0:
        if f >= cap:
            return math.inf
        return law.v_reg * f / math.sqrt(cap * cap - f * f)
    if law.v_reg == 0.0:
        return max(f - cap, 0.0) / law.Rv

    def residual(v: float) -> float:
        return cap * v / math.hypot(v, law.v_reg) + law.Rv * v - f

    from scipy.optimize import brentq  # imported here: SciPy's optimize is slow to import

    return float(brentq(residual, 0.0, f / law.Rv, xtol=1e-300, rtol=4 * np.finfo(float).eps))


def _cone_coefficient(law: FrictionLaw) -> float:
    mu = law.stick_coefficient
    if mu is None:
        raise ParameterError(f"law: the {law.name!r} friction law has no stick cone")
    return mu


def cone_margin(force: np.ndarray, fz: np.ndarray | float, law: FrictionLaw) -> np.ndarray:
    """Stick-to-slip event function ``mu_s Fz - |f|`` [N] (positive inside the cone).

    Parameters
    ----------
    force : array_like, shape (..., 2)
        Tangential force required to keep the contact stuck [N].
    fz : array_like
        Normal force [N].
    law : FrictionLaw
        A law with a stick cone (:attr:`FrictionLaw.stick_coefficient` not ``None``).
    """
    f = np.asarray(force, dtype=float)
    return _cone_coefficient(law) * np.asarray(fz, dtype=float) - np.hypot(f[..., 0], f[..., 1])


def in_cone(force: np.ndarray, fz: np.ndarray | float, law: FrictionLaw) -> np.ndarray | bool:
    """Whether ``|f| <= mu_s Fz`` (the boundary counts as inside)."""
    out = cone_margin(force, fz, law) >= 0.0
    return bool(out) if np.ndim(out) == 0 else out


def slip_margin(dv: np.ndarray, law: StickSlipFriction) -> np.ndarray:
    """Slip-to-stick event function ``|dv| - v_stick`` [m/s] (stick candidate below 0)."""
    d = np.asarray(dv, dtype=float)
    return np.hypot(d[..., 0], d[..., 1]) - law.v_stick


def friction_force_reference(
    law: FrictionLaw,
    dv: np.ndarray,
    fz: np.ndarray | float,
    z: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Plain-numpy friction force and state rate of the built-in laws, vectorised (the
    kernels' reference).

    Parameters
    ----------
    law : FrictionLaw
        A built-in law.
    dv : array_like, shape (..., 2)
        Relative velocity ``v_tip - v_stage`` [m/s].
    fz : array_like, broadcastable to ``dv.shape[:-1]``
        Normal force [N].
    z : array_like, shape (..., 2), optional
        LuGre bristle deflection [m] (zero if omitted; ignored by the other laws).

    Returns
    -------
    force : ndarray, shape (..., 2)
        Force on the stage [N].
    bristle_rate : ndarray, shape (..., 2)
        ``dz/dt`` [m/s] (zeros except for LuGre).
    """
    dv = np.asarray(dv, dtype=float)
    fz = np.broadcast_to(np.asarray(fz, dtype=float), dv.shape[:-1])[..., None]
    z = np.zeros_like(dv) if z is None else np.broadcast_to(np.asarray(z, float), dv.shape)
    speed = np.linalg.norm(dv, axis=-1, keepdims=True)

    if isinstance(law, LuGreFriction):
        mu_v = law.stribeck_coefficient(speed)
        bristle_rate = dv - law.sigma0 * speed * z / mu_v
        force = fz * (law.sigma0 * z + law.damping(speed) * bristle_rate) + law.sigma2 * dv
        return force, bristle_rate

    if isinstance(law, RegularizedFriction):
        mu, rv = law.mu, law.Rv
        denominator = np.sqrt(speed**2 + law.v_reg**2)
    elif isinstance(law, ThesisFriction):
        mu, rv, denominator = law.mu, law.Rv, speed
    elif isinstance(law, StickSlipFriction):
        mu, rv, denominator = law.mu_k, law.Rv, speed
    else:
        raise ParameterError(f"law: no reference implementation for {type(law).__name__}")
    direction = np.divide(dv, denominator, out=np.zeros_like(dv), where=denominator > 0)
    return mu * fz * direction + rv * dv, np.zeros_like(dv)


# ---------------------------------------------------------------------------- 1-DOF benches
@dataclass(frozen=True)
class BenchResult:
    """Time response of a 1-DOF bench (iterates as ``t, position, velocity, friction_force``).

    Sign convention: the surface is fixed and the mass moves along x, so the relative
    velocity of the law is ``dv = 0 - velocity`` and ``friction_force`` is the law's force on
    the mass, ``f(dv)`` (negative while the mass slides towards +x).  In stick (laws with a
    cone) it is the constraint force ``-applied_force``.

    Attributes
    ----------
    t : ndarray
        Time [s].
    position : ndarray
        Mass position ``x`` [m].
    velocity : ndarray
        Mass velocity ``dx/dt`` [m/s].
    friction_force : ndarray
        Friction force on the mass [N].
    applied_force : ndarray
        Force applied to the mass by the spring or the prescribed load [N].
    bristle : ndarray
        LuGre bristle deflection along ``dv`` [m] (zeros for the other laws).
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    friction_force: np.ndarray
    applied_force: np.ndarray
    bristle: np.ndarray

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.t, self.position, self.velocity, self.friction_force))


_MAX_PHASES = 100_000
B_X, B_V, B_Z = 0, 1, 2  # the 1-DOF benches' states: position, velocity, bristle


def _bench(
    law: FrictionLaw,
    load: Callable[[float, float], float],
    duration: float,
    mass: float,
    normal_force: float,
    rtol: float,
    atol: float,
    max_step: float,
    method: str,
) -> BenchResult:
    """Integrate ``m dv/dt = load(t, x) + f(-v)`` from rest at ``x = 0`` over ``duration``.

    Smooth laws are one ODE (with the bristle for LuGre).  Laws with a stick cone alternate
    slip phases (ODE until ``v`` crosses zero) and stick phases (``x`` fixed, ``v = 0``, until
    ``|load| > mu_s Fz``): in 1-D the slip-to-stick event is the exact zero crossing of ``v``.
    """
    from scipy.integrate import solve_ivp  # imported here: slow to import

    mass = check_number("mass", mass, "positive")
    fn = check_number("normal_force", normal_force, "nonnegative")
    duration = check_number("duration", duration, "positive")
    fp = law.packed()
    force_kernel = law.kernels().force
    n_states = law.n_states
    iz = 0 if n_states else -1
    zbuf = np.zeros(max(n_states, 1))
    dzbuf = np.zeros(max(n_states, 1))

    def friction_1d(v: float, z: float) -> tuple[float, float]:
        # the law along x only: dv = -v, bristle (if any) along x
        zbuf[0] = z
        fx = force_kernel(fp, -v, 0.0, fn, 0.0, zbuf, iz, dzbuf)[0]
        return fx, (dzbuf[0] if n_states else 0.0)

    # (t, x, v, z, stuck) per phase; stuck marks samples where the cone holds the load.
    pieces: list[tuple[np.ndarray, ...]] = []

    def slip_rhs(t: float, y: np.ndarray) -> list[float]:
        fx, dzx = friction_1d(y[B_V], y[B_Z])
        return [y[B_V], (load(t, y[B_X]) + fx) / mass, dzx]

    cone = law.stick_coefficient
    if cone is None:
        sol = solve_ivp(
            slip_rhs,
            (0.0, duration),
            [0.0, 0.0, 0.0],
            method=method,
            rtol=rtol,
            atol=atol,
            max_step=max_step,
        )
        if not sol.success:
            raise RuntimeError(f"bench integration failed: {sol.message}")
        pieces.append((sol.t, sol.y[B_X], sol.y[B_V], sol.y[B_Z], np.zeros(sol.t.size, bool)))
    else:
        limit = cone * fn
        t0, x0, v0 = 0.0, 0.0, 0.0
        phases = 0
        while t0 < duration * (1 - 1e-12):
            phases += 1
            if phases > _MAX_PHASES:
                raise RuntimeError(f"bench: more than {_MAX_PHASES} stick/slip phases by t={t0}")
            if v0 == 0.0 and abs(load(t0, x0)) <= limit:
                x_stuck = x0

                def leaves_cone(t: float, y: np.ndarray, x_stuck: float = x_stuck) -> float:
                    return limit - abs(load(t, x_stuck))

                leaves_cone.terminal, leaves_cone.direction = True, -1  # type: ignore[attr-defined]
                sol = solve_ivp(
                    lambda t, y: [0.0],
                    (t0, duration),
                    [x0],
                    method="RK45",
                    max_step=max_step,
                    events=leaves_cone,
                )
                times = sol.t if sol.t_events[0].size == 0 else np.r_[sol.t[:-1], sol.t_events[0]]
                n = times.size
                pieces.append((times, np.full(n, x0), np.zeros(n), np.zeros(n), np.ones(n, bool)))
                t0 = float(times[-1])
                if sol.t_events[0].size == 0:
                    break
                # Leave the cone: start slipping from rest, nudged off the boundary.
                v0 = 0.0
                direction = math.copysign(1.0, load(t0, x0))
            else:
                direction = math.copysign(1.0, v0 if v0 != 0.0 else load(t0, x0))

            def stops(t: float, y: np.ndarray, s: float = direction) -> float:
                return s * y[B_V]

            stops.terminal, stops.direction = True, -1  # type: ignore[attr-defined]
            sol = solve_ivp(
                slip_rhs,
                (t0, duration),
                [x0, v0, 0.0],
                method=method,
                rtol=rtol,
                atol=atol,
                max_step=max_step,
                events=stops,
            )
            if not sol.success:
                raise RuntimeError(f"bench integration failed: {sol.message}")
            if sol.t_events[0].size:
                te, ye = sol.t_events[0][0], sol.y_events[0][0]
                keep = (sol.t < te) & (sol.t > t0)  # t0 is the previous phase's last sample
                times = np.r_[sol.t[keep], te]
                pos = np.r_[sol.y[B_X][keep], ye[B_X]]
                vel = np.r_[sol.y[B_V][keep], 0.0]
                t0, x0 = float(te), float(ye[0])
                # Stick if the cone can hold the load; else reverse through zero.
                v0 = 0.0
                if abs(load(t0, x0)) > limit:  # reverses: moves off along the load
                    v0 = math.copysign(1e-300, load(t0, x0))
                stuck = np.zeros(times.size, bool)
                stuck[-1] = v0 == 0.0
                pieces.append((times, pos, vel, np.zeros(times.size), stuck))
            else:
                keep = sol.t > t0
                n = int(keep.sum())
                pieces.append(
                    (
                        sol.t[keep],
                        sol.y[B_X][keep],
                        sol.y[B_V][keep],
                        np.zeros(n),
                        np.zeros(n, bool),
                    )
                )
                break

    t = np.concatenate([p[0] for p in pieces])
    x = np.concatenate([p[1] for p in pieces])
    v = np.concatenate([p[2] for p in pieces])
    z = np.concatenate([p[3] for p in pieces])
    stuck = np.concatenate([p[4] for p in pieces])
    applied = np.array([load(ti, xi) for ti, xi in zip(t, x, strict=True)])
    friction = np.array([friction_1d(vi, zi)[0] for vi, zi in zip(v, z, strict=True)])
    friction[stuck] = -applied[stuck]
    return BenchResult(t, x, v, friction, applied, z)


def applied_force_bench(
    law: FrictionLaw,
    force: Callable[[float], float],
    duration: float,
    *,
    mass: float = 1.0,
    normal_force: float = 1.0,
    rtol: float = 1e-9,
    atol: float = 1e-13,
    max_step: float | None = None,
    method: str = "LSODA",
) -> BenchResult:
    """A mass on a fixed surface under a prescribed force ``F(t)``: ``m dv/dt = F(t) + f``.

    Parameters
    ----------
    law : FrictionLaw
        The friction law between the mass and the surface.
    force : callable
        Applied force ``F(t)`` [N] at time ``t`` [s].
    duration : float
        Simulated time [s].
    mass : float, optional
        Mass ``m`` [kg].
    normal_force : float, optional
        Constant normal force ``Fz`` [N].
    rtol, atol : float, optional
        Integrator tolerances (``atol`` in SI units of the states x [m], v [m/s], z [m]).
    max_step : float, optional
        Largest step [s] (default ``duration / 200``) so that no force feature is skipped.
    method : str, optional
        :func:`scipy.integrate.solve_ivp` method; LSODA or Radau for the stiff LuGre law.

    Returns
    -------
    BenchResult
        Starting from rest at ``x = 0`` with ``z = 0``.
    """
    step = duration / 200 if max_step is None else max_step
    return _bench(
        law, lambda t, x: force(t), duration, mass, normal_force, rtol, atol, step, method
    )


def mass_spring_bench(
    law: FrictionLaw,
    mass: float = 1.0,
    stiffness: float = 2.0,
    pull_velocity: float = 0.1,
    duration: float = 30.0,
    normal_force: float = 1.0,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-12,
    max_step: float | None = None,
    method: str = "LSODA",
) -> BenchResult:
    """A mass dragged over a fixed surface by a spring pulled at constant velocity.

    .. math:: m \\, dv/dt = k (v_p t - x) + f(dv = -v)

    The defaults (1 kg, 2 N/m, 0.1 m/s) are the stick-slip example of the 1995 LuGre paper
    (:data:`LUGRE_CITATION`); with :meth:`LuGreFriction.from_paper` at ``normal_force`` they
    reproduce its figure: the mass sticks while the spring force rises to about ``F_s``,
    slips, and sticks again.

    Parameters
    ----------
    law : FrictionLaw
        The friction law between the mass and the surface.
    mass : float
        Mass ``m`` [kg].
    stiffness : float
        Spring stiffness ``k`` [N/m].
    pull_velocity : float
        Velocity of the spring's free end ``v_p`` [m/s].
    duration : float
        Simulated time [s].
    normal_force : float
        Constant normal force ``Fz`` [N].
    rtol, atol, max_step, method
        As in :func:`applied_force_bench` (``max_step`` default ``duration / 500``).

    Returns
    -------
    BenchResult
        ``applied_force`` is the spring force ``k (v_p t - x)`` [N].
    """
    k = check_number("stiffness", stiffness, "nonnegative")
    vp = float(pull_velocity)
    if not math.isfinite(vp):
        raise ParameterError(f"pull_velocity: must be finite, got {pull_velocity!r}")
    step = duration / 500 if max_step is None else max_step
    return _bench(
        law,
        lambda t, x: k * (vp * t - x),
        duration,
        mass,
        normal_force,
        rtol,
        atol,
        step,
        method,
    )


def presliding_bench(
    law: FrictionLaw,
    force_amplitude: float,
    *,
    period: float = 1.0,
    cycles: float = 1.0,
    mass: float = 1.0,
    normal_force: float = 1.0,
    rtol: float = 1e-9,
    atol: float = 1e-15,
    method: str = "LSODA",
) -> BenchResult:
    """A slowly varying force below break-away on a mass: displacement versus force.

    The force is a triangle wave ``0 -> +A -> 0 -> -A -> 0`` of the given period, so
    ``result.position`` against ``result.applied_force`` traces the pre-sliding loop; for the
    LuGre law its slope is the bristle stiffness ``Fz sigma0`` and its width the hysteresis.

    Parameters
    ----------
    law : FrictionLaw
        The friction law.
    force_amplitude : float
        Peak force ``A`` > 0 [N]; keep it below break-away (``mu_s Fz`` or ``mu_c Fz``).
    period : float, optional
        Period of the triangle wave [s]; long against the contact's natural period.
    cycles : float, optional
        Number of periods simulated.
    mass : float, optional
        Mass [kg].
    normal_force : float, optional
        Constant normal force ``Fz`` [N].
    rtol, atol, method
        As in :func:`applied_force_bench`.

    Returns
    -------
    BenchResult
        ``position`` [m] and ``applied_force`` [N] give the loop.
    """
    amp = check_number("force_amplitude", force_amplitude, "positive")
    period = check_number("period", period, "positive")

    def triangle(t: float) -> float:
        return amp * _triangle((t / period) % 1.0)

    return applied_force_bench(
        law,
        triangle,
        cycles * period,
        mass=mass,
        normal_force=normal_force,
        rtol=rtol,
        atol=atol,
        max_step=period / 100,
        method=method,
    )


def _triangle(phase: float) -> float:
    """Unit triangle wave ``0 -> 1 -> 0 -> -1 -> 0`` over ``phase`` in [0, 1)."""
    if phase < 0.25:
        return 4.0 * phase
    if phase < 0.75:
        return 2.0 - 4.0 * phase
    return 4.0 * phase - 4.0
