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

- ``"thesis"``: :class:`ThesisFriction`, equations 52-57 with the 0/0 guard at ``dv = 0``.
- ``"regularized"``: :class:`RegularizedFriction`, ``|dv|`` replaced by
  ``sqrt(|dv|^2 + v_reg^2)``; smooth, but it creeps
  (:func:`~frictionstage.friction_bench.creep_velocity`).
- ``"stick-slip"``: :class:`StickSlipFriction`, kinetic and static coefficients; the stick
  phase is a constraint the integrator handles (events on its cone and slip margins).
- ``"lugre"``: :class:`LuGreFriction`, the LuGre model (Canudas de Wit et al. 1995, see
  :data:`LUGRE_CITATION`) with a 2-D bristle state per contact and the velocity-dependent
  damping of Olsson et al. 1998 (:data:`OLSSON_CITATION`).

The contract and the registry live in :mod:`frictionstage.friction_base` and are
re-exported here.  What a law implies for one contact away from the stage (its cone and
slip margins, the creep of the regularized law) and the 1-DOF benches that exercise a law
alone are in :mod:`frictionstage.friction_bench`.

Examples
--------
>>> law = friction_law("regularized", mu=0.2, Rv=0.0, v_reg=1e-6)
>>> law.packed()
array([2.e-01, 0.e+00, 1.e-06])
>>> law.force([1e-6, 0.0], fz=5.0)[0].round(6)  # 0.2 * 5 / sqrt(2) at |dv| = v_reg
array([0.707107, 0.      ])
"""

from __future__ import annotations

import importlib
import math
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numba import njit

from frictionstage.friction_base import (
    FRICTION_LAWS,
    FrictionLaw,
    LawKernels,
    _p,
    friction_law,
    friction_law_from_mapping,
    friction_law_from_stage,
    laws_table,
    register_friction_law,
)
from frictionstage.params import ParameterError, StageParameters, check_number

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


# ---------------------------------------------------------------------------- kernels
# The packed parameters of each law (its packed() and its kernels read these slots).
TH_MU, TH_RV = 0, 1  # thesis
RG_MU, RG_RV, RG_VREG = 0, 1, 2  # regularized
SS_MU_K, SS_MU_S, SS_RV, SS_V_STICK = 0, 1, 2, 3  # stick-slip
LG_MU_C, LG_MU_S, LG_V_S, LG_SIGMA0, LG_SIGMA1, LG_SIGMA2, LG_INV_VD = range(7)  # LuGre
LG_ZX, LG_ZY = 0, 1  # LuGre's states per contact: the bristle deflection


def _coulomb_viscous(dv: np.ndarray, fz: np.ndarray, mu: float, rv: float, scale) -> np.ndarray:
    """``mu Fz dv / scale + Rv dv``, the Coulomb part 0 where ``scale`` is 0 (the kernels'
    0/0 guard), for arrays of contacts."""
    dv = np.asarray(dv, dtype=float)
    scale = np.asarray(scale, dtype=float)
    safe = np.where(scale > 0.0, scale, 1.0)
    coulomb = np.where(scale > 0.0, mu * np.asarray(fz, dtype=float), 0.0)
    return rv * dv + coulomb[..., None] * (dv / safe[..., None])


@njit
def _thesis_force(fp, dvx, dvy, fz, fz_rate, y, iz, out):  # pragma: no cover - compiled
    """Equations 52-57: ``mu Fz dv/|dv| + Rv dv``, the Coulomb part 0 at zero slip."""
    mu = fp[TH_MU]
    rv = fp[TH_RV]
    speed = math.sqrt(dvx * dvx + dvy * dvy)
    fx = rv * dvx
    fy = rv * dvy
    if speed > 1e-150:
        # one reciprocal for both components (a division costs more than a product)
        coulomb = mu * fz
        inv = 1.0 / speed
        fx += coulomb * (dvx * inv)
        fy += coulomb * (dvy * inv)
    elif speed > 0.0:  # dv/|dv| is 0/0 at zero slip: the Coulomb part is taken as 0 there
        # Divide dv first: 1 / |dv| and mu Fz / |dv| overflow for denormal slip (long idle
        # phases).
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

    def force_samples(self, dv, fz, states=None):
        dv = np.asarray(dv, dtype=float)
        return _coulomb_viscous(dv, fz, self.mu, self.Rv, np.hypot(dv[..., 0], dv[..., 1]))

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
    F^2)`` (:func:`~frictionstage.friction_bench.creep_velocity`).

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

    def force_samples(self, dv, fz, states=None):
        dv = np.asarray(dv, dtype=float)
        scale = np.hypot(np.hypot(dv[..., 0], dv[..., 1]), self.v_reg)
        return _coulomb_viscous(dv, fz, self.mu, self.Rv, scale)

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

    - stick -> slip when the cone margin ``mu_s Fz - |f_required|`` crosses zero downward
      (the required force leaves the cone, which also happens when ``Fz`` drops);
    - slip -> stick when the slip margin ``|dv| - v_stick`` crosses zero downward *and* the
      force required to hold ``dv = 0`` is inside the cone; otherwise the contact keeps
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

    def force_samples(self, dv, fz, states=None):
        """The slip phase's force (while sticking the force is the constraint's)."""
        dv = np.asarray(dv, dtype=float)
        return _coulomb_viscous(dv, fz, self.mu_k, self.Rv, np.hypot(dv[..., 0], dv[..., 1]))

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

    Notes
    -----
    The defaults are the 1995 example (:data:`LUGRE_1995_EXAMPLE`) at ``F_n = 1`` N.
    """

    name: ClassVar[str] = "lugre"
    summary: ClassVar[str] = (
        "LuGre bristle model scaled by Fz (Canudas de Wit 1995), damping fading with slip"
    )
    state_names: ClassVar[tuple[str, ...]] = ("bristle_x", "bristle_y")
    state_units: ClassVar[tuple[str, ...]] = ("m", "m")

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

    def force_samples(self, dv, fz, states=None):
        dv = np.asarray(dv, dtype=float)
        z = np.zeros(dv.shape) if states is None else np.asarray(states, dtype=float)[..., :2]
        fz = np.asarray(fz, dtype=float)[..., None]
        speed = np.hypot(dv[..., 0], dv[..., 1])
        ratio = speed / self.v_s
        mu_v = self.mu_c + (self.mu_s - self.mu_c) * np.exp(-ratio * ratio)
        dz = dv - (self.sigma0 * speed / mu_v)[..., None] * z
        damping = np.full(speed.shape, self.sigma1)
        if math.isfinite(self.damping_velocity):
            q = speed * (1.0 / self.damping_velocity)  # as the kernel: times 1 / v_d
            damping = self.sigma1 * np.exp(-q * q)
        return fz * (self.sigma0 * z + damping[..., None] * dz) + self.sigma2 * dv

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


#: The module that took the 1-DOF benches and cone margins that lived here before.
_MOVED_TO = "frictionstage.friction_bench"


def __getattr__(name: str) -> Any:
    if name.startswith("__"):  # no moved name is a dunder; importing the bench here for one
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    moved = importlib.import_module(_MOVED_TO)
    if name not in moved.__all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"frictionstage.friction.{name} is deprecated: import it from {_MOVED_TO}",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(moved, name)
