"""A friction law alone, away from the stage: its contact margins and 1-DOF benches.

Closed forms of one contact: the stick cone and slip margins that the integrator's
stick/slip events are made of (:func:`cone_margin`, :func:`in_cone`, :func:`slip_margin`)
and the creep of the regularized law under a steady load (:func:`creep_velocity`).

Two 1-DOF benches (no stage model) integrate a mass on a fixed surface through the law:
:func:`mass_spring_bench` (the stick-slip example of the 1995 LuGre paper,
:data:`~frictionstage.friction.LUGRE_CITATION`) and :func:`presliding_bench` /
:func:`applied_force_bench` (a mass under a prescribed force).  They evaluate the law through
its compiled kernel, so they validate the very code the stage calls.

Examples
--------
>>> from frictionstage.friction import friction_law
>>> law = friction_law("regularized", mu=0.2, Rv=0.0, v_reg=1e-6)
>>> round(creep_velocity(law, load=0.6, fz=5.0), 15)  # 1e-6 * 0.6 / sqrt(1.0 - 0.36)
7.5e-07
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from frictionstage.friction import FrictionLaw, RegularizedFriction, StickSlipFriction
from frictionstage.params import ParameterError, check_number

__all__ = [
    "BenchResult",
    "applied_force_bench",
    "cone_margin",
    "creep_velocity",
    "in_cone",
    "mass_spring_bench",
    "presliding_bench",
    "slip_margin",
]


# ---------------------------------------------------------------------------- one contact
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


class _Bench:
    """One bench run: the law evaluated along x, the load, the tolerances and the pieces
    of the response gathered phase by phase (``(t, x, v, z, stuck)`` arrays each, ``stuck``
    marking samples where the cone holds the load)."""

    def __init__(self, law, load, mass, normal_force, rtol, atol, max_step, method) -> None:
        self.load = load
        self.mass = check_number("mass", mass, "positive")
        self.normal_force = check_number("normal_force", normal_force, "nonnegative")
        self.solver = {"method": method, "rtol": rtol, "atol": atol, "max_step": max_step}
        self.fp = law.packed()
        self.force_kernel = law.kernels().force
        self.n_states = law.n_states
        self.iz = 0 if self.n_states else -1
        self.zbuf = np.zeros(max(self.n_states, 1))
        self.dzbuf = np.zeros(max(self.n_states, 1))
        self.pieces: list[tuple[np.ndarray, ...]] = []

    def friction(self, v: float, z: float) -> tuple[float, float]:
        """The law along x only (``dv = -v``, the bristle, if any, along x): force [N] and
        bristle rate [m/s]."""
        self.zbuf[0] = z
        fx = self.force_kernel(self.fp, -v, 0.0, self.normal_force, 0.0, self.zbuf, self.iz,
                               self.dzbuf)[0]  # fmt: skip
        return fx, (self.dzbuf[0] if self.n_states else 0.0)

    def slip_rhs(self, t: float, y: np.ndarray) -> list[float]:
        fx, dzx = self.friction(y[B_V], y[B_Z])
        return [y[B_V], (self.load(t, y[B_X]) + fx) / self.mass, dzx]

    def result(self) -> BenchResult:
        t, x, v, z, stuck = (np.concatenate([p[k] for p in self.pieces]) for k in range(5))
        applied = np.array([self.load(ti, xi) for ti, xi in zip(t, x, strict=True)])
        friction = np.array([self.friction(vi, zi)[0] for vi, zi in zip(v, z, strict=True)])
        friction[stuck] = -applied[stuck]
        return BenchResult(t, x, v, friction, applied, z)


def _solve(*args, **kwargs):
    from scipy.integrate import solve_ivp  # imported here: slow to import

    sol = solve_ivp(*args, **kwargs)
    if not sol.success:
        raise RuntimeError(f"bench integration failed: {sol.message}")
    return sol


def _smooth_run(bench: _Bench, duration: float) -> None:
    """A law without a stick cone: one ODE from rest (with the bristle for LuGre)."""
    sol = _solve(bench.slip_rhs, (0.0, duration), [0.0, 0.0, 0.0], **bench.solver)
    bench.pieces.append((sol.t, sol.y[B_X], sol.y[B_V], sol.y[B_Z], np.zeros(sol.t.size, bool)))


def _stick_phase(bench: _Bench, t0: float, x0: float, duration: float, limit: float) -> bool:
    """Hold the mass at ``x0`` from ``t0`` until the load leaves the cone ``|F| <= limit``
    [N] or the run ends; True if it left the cone."""

    def leaves_cone(t: float, y: np.ndarray) -> float:
        return limit - abs(bench.load(t, x0))

    leaves_cone.terminal, leaves_cone.direction = True, -1  # type: ignore[attr-defined]
    sol = _solve(lambda t, y: [0.0], (t0, duration), [x0], method="RK45",
                 max_step=bench.solver["max_step"], events=leaves_cone)  # fmt: skip
    left = sol.t_events[0].size > 0
    times = np.r_[sol.t[:-1], sol.t_events[0]] if left else sol.t
    n = times.size
    bench.pieces.append((times, np.full(n, x0), np.zeros(n), np.zeros(n), np.ones(n, bool)))
    return left


def _slip_phase(
    bench: _Bench, t0: float, x0: float, v0: float, duration: float, limit: float
) -> tuple[float, float, float] | None:
    """Slide from ``(t0, x0, v0)`` until the velocity crosses zero; then ``(t, x, v)`` to
    go on from (``v = 0``: stuck, the cone holds the load; a tiny ``v`` along the load: it
    reverses), or None when the run ends sliding."""
    direction = math.copysign(1.0, v0 if v0 != 0.0 else bench.load(t0, x0))

    def stops(t: float, y: np.ndarray) -> float:
        return direction * y[B_V]

    stops.terminal, stops.direction = True, -1  # type: ignore[attr-defined]
    sol = _solve(bench.slip_rhs, (t0, duration), [x0, v0, 0.0], events=stops, **bench.solver)
    if not sol.t_events[0].size:
        keep = sol.t > t0  # t0 is the previous phase's last sample
        n = int(keep.sum())
        bench.pieces.append((sol.t[keep], sol.y[B_X][keep], sol.y[B_V][keep], np.zeros(n),
                             np.zeros(n, bool)))  # fmt: skip
        return None
    te, ye = float(sol.t_events[0][0]), sol.y_events[0][0]
    keep = (sol.t < te) & (sol.t > t0)
    times = np.r_[sol.t[keep], te]
    pos = np.r_[sol.y[B_X][keep], ye[B_X]]
    vel = np.r_[sol.y[B_V][keep], 0.0]
    x_stop = float(ye[B_X])
    v_next = 0.0
    if abs(bench.load(te, x_stop)) > limit:  # the cone cannot hold it: moves off along the load
        v_next = math.copysign(1e-300, bench.load(te, x_stop))
    stuck = np.zeros(times.size, bool)
    stuck[-1] = v_next == 0.0
    bench.pieces.append((times, pos, vel, np.zeros(times.size), stuck))
    return te, x_stop, v_next


def _stick_slip_run(bench: _Bench, duration: float, limit: float) -> None:
    """A law with a stick cone: slip phases (an ODE until ``v`` crosses zero) alternate with
    stick phases (``x`` fixed, ``v = 0``, until ``|load| > limit``); in 1-D the slip-to-stick
    event is the exact zero crossing of ``v``."""
    t0, x0, v0 = 0.0, 0.0, 0.0
    phases = 0
    while t0 < duration * (1 - 1e-12):
        phases += 1
        if phases > _MAX_PHASES:
            raise RuntimeError(f"bench: more than {_MAX_PHASES} stick/slip phases by t={t0}")
        if v0 == 0.0 and abs(bench.load(t0, x0)) <= limit:
            if not _stick_phase(bench, t0, x0, duration, limit):
                return
            t0 = float(bench.pieces[-1][0][-1])  # leaves the cone: slips from rest
        nxt = _slip_phase(bench, t0, x0, v0, duration, limit)
        if nxt is None:
            return
        t0, x0, v0 = nxt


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
    """Integrate ``m dv/dt = load(t, x) + f(-v)`` from rest at ``x = 0`` over ``duration``."""
    bench = _Bench(law, load, mass, normal_force, rtol, atol, max_step, method)
    duration = check_number("duration", duration, "positive")
    cone = law.stick_coefficient
    if cone is None:
        _smooth_run(bench, duration)
    else:
        _stick_slip_run(bench, duration, cone * bench.normal_force)
    return bench.result()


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
