"""Force allocation within the friction cones: the minimum-norm actuator forces for a wrench
that each actuator can transmit by friction, or the closest achievable wrench.

Each actuator ``j`` can transmit ``|F_j| <= mu Fz_j`` (a second-order cone per actuator).
:func:`allocate_friction_limited` tries, in turn: the minimum-norm forces ``G w`` of
:func:`~frictionstage.control.allocation.allocate_pseudoinverse` when they fit the cones; Newton
on the programme's dual (:mod:`~frictionstage.control.dualnewton`); the conic solver Clarabel,
or SLSQP (:mod:`~frictionstage.control.conesolvers`), for the minimum norm and, when no
forces in the cones produce the wrench, for the closest achievable wrench, flagged infeasible.
Every answer is checked as :mod:`~frictionstage.control.allocation` checks its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.control.allocation import _check_array, _Problem, stack_forces, unstack_forces
from frictionstage.control.conesolvers import (
    _clarabel_available,
    _clarabel_closest,
    _clarabel_min_norm,
    _independent_rows,
    _slsqp_closest,
    _slsqp_min_norm,
)
from frictionstage.control.dualnewton import _polish_closest, _polish_min_norm
from frictionstage.params import ParameterError, StageParameters

__all__ = ["ALLOCATION_METHODS", "AllocationResult", "allocate_friction_limited"]

#: Solvers of :func:`allocate_friction_limited`: ``auto`` is Clarabel, falling back on SLSQP
#: if Clarabel is missing or stops without an answer.
ALLOCATION_METHODS = ("auto", "clarabel", "slsqp")


@dataclass(frozen=True, eq=False)
class AllocationResult:
    """Outcome of :func:`allocate_friction_limited`.

    Attributes
    ----------
    forces : ndarray, shape (N, 2)
        ``(fx_j, fy_j)`` [N] of actuators 1-N, inside their friction cones.
    feasible : bool
        Whether the requested wrench is reproduced (``E u = w``, checked to ``tol``) within the
        cones.
    achieved_wrench : ndarray, shape (3,)
        ``E u = (Fx [N], Fy [N], Tz [N m])`` of ``forces``; the closest achievable wrench when
        infeasible.
    residual : ndarray, shape (3,)
        Requested minus achieved wrench ``(N, N, N m)``.
    message : str
        What was solved and what came out.
    iterations : int
        Solver iterations (0 when the minimum-norm solution already fits the cones).
    active_cones : tuple of int
        Actuators (numbered from 1) whose force is at its friction limit ``mu Fz_j``.
    cone_radii : ndarray, shape (N,)
        Friction limits ``mu Fz_j`` [N].
    solver : str
        ``"pseudo-inverse"`` (``G w`` fitted the cones), ``"clarabel"`` or ``"slsqp"``.
    """

    forces: np.ndarray
    feasible: bool
    achieved_wrench: np.ndarray
    residual: np.ndarray
    message: str
    iterations: int
    active_cones: tuple[int, ...]
    cone_radii: np.ndarray
    solver: str = ""


def _frozen(array: np.ndarray) -> np.ndarray:
    out = np.array(array, dtype=float, copy=True)
    out.setflags(write=False)
    return out


def allocate_friction_limited(
    wrench: Any,
    normal_forces: Any,
    params: StageParameters,
    pose: Sequence[float] = (0.0, 0.0, 0.0),
    positions: Any = None,
    mu: float | None = None,
    *,
    tol: float = 1e-9,
    max_iterations: int = 500,
    method: str = "auto",
) -> AllocationResult:
    """Minimum-norm actuator forces for a wrench within the friction cones.

    Solves the second-order cone programme::

        minimise   sum_j |F_j|^2
        subject to E u = w,   |F_j| <= mu Fz_j  (j = 1 ... N)

    If ``G w`` (equation 77) already lies inside every cone it is the answer.  Otherwise the
    conic solver Clarabel solves the programme, posed in the actuators' centroid frame and in
    scaled units (forces / the problem's force scale, torque / rho), so that it is well
    conditioned; its answer is projected back onto ``E u = w``.  If the programme is infeasible
    the wrench cannot be produced by friction: the result is then the closest achievable
    wrench, minimising ``|W (E u - w)|^2`` over the cones with ``W = diag(1, 1, 1/rho)``,
    ``rho = sqrt(I/Ms)`` (torque compared as an equivalent force, i.e. the acceleration error
    measured at the radius of gyration), flagged infeasible.  ``method="slsqp"`` solves the same
    problems with scipy's SLSQP (slower, and kept as the fallback).

    Whatever the path, the result is called feasible only if ``E u`` reproduces ``w`` to
    ``tol`` (relative to the weighted wrench, the rounding of ``E u`` included) and every force
    lies in its cone to ``tol``.

    Parameters
    ----------
    wrench : array_like, shape (3,)
        Desired planar wrench ``(Fx [N], Fy [N], Tz [N m])``.
    normal_forces : array_like, shape (N,)
        Normal contact forces ``Fz_j`` of actuators 1-N [N], not negative (0: no contact).
    params : StageParameters
        Stage parameters (layout, ``Ms``, ``I``, ``friction_coefficient``).
    pose : sequence of float
        Stage pose ``(x_s [m], y_s [m], theta [rad])``.
    positions : array_like, shape (N, 2), optional
        Actuator positions ``(a_j, b_j)`` [m]; default ``params.actuator_positions()``.
    mu : float, optional
        Friction coefficient [-]; default ``params.friction_coefficient``.
    tol : float
        Relative tolerance on the wrench (relative to its weighted norm) and on the cones
        (relative to the largest of the weighted wrench norm and the cone radii).
    max_iterations : int
        Iteration limit of each solve.
    method : str
        One of :data:`ALLOCATION_METHODS`.

    Returns
    -------
    AllocationResult
        Forces, feasibility, achieved and residual wrench, message, iterations, solver.

    Raises
    ------
    ParameterError
        If an argument is not finite, has the wrong shape, or a normal force or ``mu`` is
        negative; the message names the argument.
    SingularLayoutError
        If all actuators stand at one point.
    """
    problem = _Problem(wrench, params, pose, positions, tol)
    fz, mu_value, max_iterations = _checked_cone_arguments(
        problem, normal_forces, mu, max_iterations, method
    )
    job = _ConeAllocation(problem, mu_value * fz, mu_value, max_iterations)
    u_min_norm = problem.G @ problem.w
    answer = job.without_solver(u_min_norm)
    if answer is not None:
        return answer
    pushing = np.flatnonzero(job.radii > 1e-14 * job.scale)
    if pushing.size == 0:
        return job.result(
            np.zeros(2 * problem.n),
            False,
            f"infeasible: {job.describe}: no actuator can transmit a tangential force",
            0,
            "none",
        )
    job.pose_programme(pushing)
    return job.solve(method, u_min_norm)


def _checked_cone_arguments(
    problem: _Problem, normal_forces: Any, mu: Any, max_iterations: Any, method: Any
) -> tuple[np.ndarray, float, int]:
    """The normal forces [N], the friction coefficient [-] and the iteration limit, checked
    (one-line errors naming the argument), and ``method`` checked against
    :data:`ALLOCATION_METHODS`."""
    n = problem.n
    fz = _check_array("normal_forces", normal_forces, (None,))
    if fz.size != n:
        raise ParameterError(
            f"normal_forces: expected one per actuator ({n}), got {fz.size} values"
        )
    if np.any(fz < 0.0):
        raise ParameterError(f"normal_forces: must not be negative, got {fz.tolist()} N")
    if mu is None:
        mu_value = problem.params.friction_coefficient
    else:
        mu_value = float(_check_array("mu", mu, ()))
        if mu_value < 0.0:
            raise ParameterError(f"mu: must not be negative, got {mu_value}")
    if int(max_iterations) < 1:
        raise ParameterError(f"max_iterations: must be at least 1, got {max_iterations}")
    if method not in ALLOCATION_METHODS:
        raise ParameterError(
            f"method: expected one of {', '.join(ALLOCATION_METHODS)}, got {method!r}"
        )
    return fz, mu_value, int(max_iterations)


def _frozen(array: np.ndarray) -> np.ndarray:
    out = np.array(array, dtype=float, copy=True)
    out.setflags(write=False)
    return out


class _ConeAllocation:
    """One friction-limited allocation under way.

    It holds the request (:class:`~frictionstage.control.allocation._Problem`), the cone
    radii ``mu Fz_j`` [N], the problem's force scale [N] and, once :meth:`pose_programme` has
    run, the programme over the actuators that push in the centroid frame and scaled units
    (forces / the force scale, torque / rho); the solver iterations and the notes of failed
    solves add up as the attempts run.
    """

    def __init__(
        self, problem: _Problem, radii: np.ndarray, mu: float, max_iterations: int
    ) -> None:
        self.problem = problem
        self.radii = radii
        self.max_iterations = max_iterations
        w, weight = problem.w, problem.weight
        self.scale = max(float(np.linalg.norm(weight * w)), float(radii.max()), 1e-300)
        self.cone_slack = problem.tol * self.scale
        self.describe = (
            f"wrench (Fx, Fy, Tz) = ({w[0]:.6g} N, {w[1]:.6g} N, {w[2]:.6g} N m) with friction "
            f"limits mu Fz = [{', '.join(f'{r:.6g}' for r in radii)}] N (mu = {mu:.6g})"
        )
        self.iterations = 0
        self.notes: list[str] = []

    # ------------------------------------------------------------------ answers
    def inside_cones(self, u: np.ndarray) -> bool:
        """Whether every force of ``u`` [N] lies in its cone, to the tolerance."""
        f = unstack_forces(u)
        return bool(np.all(np.hypot(f[:, 0], f[:, 1]) <= self.radii + self.cone_slack))

    def result(
        self, u: np.ndarray, feasible: bool, message: str, iterations: int, solver: str
    ) -> AllocationResult:
        """The :class:`AllocationResult` of the forces ``u`` [N]."""
        n, radii, scale = self.problem.n, self.radii, self.scale
        forces = unstack_forces(u)
        achieved = self.problem.achieved(u)
        magnitude = np.hypot(forces[:, 0], forces[:, 1])
        active = tuple(
            int(j + 1)
            for j in range(n)
            if radii[j] > 0.0 and magnitude[j] >= radii[j] - 1e-6 * scale
        )
        return AllocationResult(
            forces=_frozen(forces),
            feasible=feasible,
            achieved_wrench=_frozen(achieved),
            residual=_frozen(self.problem.w - achieved),
            message=message,
            iterations=iterations,
            active_cones=active,
            cone_radii=_frozen(radii),
            solver=solver,
        )

    def feasible_result(
        self, u: np.ndarray, how: str, iterations: int, solver: str = "dual-newton"
    ) -> AllocationResult:
        """A feasible result of the forces ``u`` [N], naming the cones at their limit."""
        n, radii = self.problem.n, self.radii
        forces = unstack_forces(u)
        at_limit = np.hypot(forces[:, 0], forces[:, 1]) >= radii - 1e-6 * self.scale
        active_list = [int(j + 1) for j in range(n) if at_limit[j] and radii[j] > 0]
        return self.result(
            u,
            True,
            f"friction-limited allocation: {self.describe} reproduced with the cones of "
            f"actuators {active_list} at their limit ({how})",
            iterations,
            solver,
        )

    def without_solver(self, u_min_norm: np.ndarray) -> AllocationResult | None:
        """The answer when no solver is needed: a zero wrench, a wrench that the minimum-norm
        forces ``G w`` [N] already miss (no solver can do better in floats), or ``G w``
        inside every cone; None otherwise."""
        n, problem = self.problem.n, self.problem
        if not np.any(problem.w):
            return self.result(
                np.zeros(2 * n), True, "zero wrench: zero forces", 0, "pseudo-inverse"
            )
        if not problem.reproduces(u_min_norm):
            return self.result(
                u_min_norm,
                False,
                f"not reproduced: {self.describe}: {problem.accuracy_message(u_min_norm)}",
                0,
                "pseudo-inverse",
            )
        if self.inside_cones(u_min_norm):
            return self.result(
                u_min_norm,
                True,
                "minimum-norm allocation G w lies inside every friction cone",
                0,
                "pseudo-inverse",
            )
        return None

    # ------------------------------------------------------------------ the programme
    def pose_programme(self, pushing: np.ndarray) -> None:
        """The programme over the actuators that push (indices ``pushing``), in the centroid
        frame and scaled units: ``E u = w``  <=>  ``E_c u = T^-1 w``."""
        problem, n = self.problem, self.problem.n
        weight = problem.weight
        self.columns = np.concatenate([pushing, n + pushing])
        self.M = weight[:, None] * problem.E_c[:, self.columns]
        self.target = weight * problem.w_c / self.scale
        self.r_hat = self.radii[pushing] / self.scale
        # The pose-frame weighted residual is L (M z - target), L = W T(d) W^-1.
        rho, d = problem.rho, problem.d
        self.L = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [d[1] / rho, -d[0] / rho, 1.0]])
        self.L_inv = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-d[1] / rho, d[0] / rho, 1.0]])
        self.Q, self.c, lost = _independent_rows(self.M, self.target)
        self.consistent = lost <= problem.tol * max(float(np.linalg.norm(self.target)), 1e-300)
        self.K, self.k_target = self.L @ self.M, self.L @ self.target

    def expand(self, z: np.ndarray) -> np.ndarray:
        """The forces ``u`` [N] of all actuators from the scaled forces ``z`` of those that
        push."""
        u = np.zeros(2 * self.problem.n)
        u[self.columns] = z * self.scale
        return u

    def solve(self, method: str, u_min_norm: np.ndarray) -> AllocationResult:
        """The programme solved by ``method`` (see :func:`allocate_friction_limited`)."""
        use_clarabel = method in ("auto", "clarabel") and _clarabel_available()
        solvers = (["clarabel"] if use_clarabel else []) + (
            ["slsqp"] if method == "slsqp" or (method == "auto") else []
        )
        if self.consistent and method == "auto":
            found = self.dual_newton_attempt()
            if found is not None:
                return found
        for name in solvers:
            # After the dual Newton did not converge the request is most likely infeasible,
            # so Clarabel goes straight to the closest wrench (one conic solve, not two).
            tried = False
            if self.consistent and not (name == "clarabel" and method == "auto"):
                tried = True
                found = self.min_norm_attempt(name)
                if found is not None:
                    return found
            # Infeasible (or no exact solution at all): the closest achievable wrench.
            found = self.closest_attempt(name, tried)
            if found is not None:
                return found
        return self.clipped(u_min_norm)

    def dual_newton_attempt(self) -> AllocationResult | None:
        """Newton on the three-dimensional dual from the cone-free answer: a few steps when
        the request is feasible; no convergence (infeasible, or a hard case) hands over to
        the conic solver, which also certifies infeasibility."""
        z, converged, nit = _polish_min_norm(
            self.Q, self.c, self.r_hat, self.c.copy(), max_iterations=15
        )
        self.iterations += nit
        if converged and z is not None:
            u = self.expand(z)
            if self.problem.reproduces(u) and self.inside_cones(u):
                return self.feasible_result(u, "dual Newton", self.iterations)
        return None

    def min_norm_attempt(self, name: str) -> AllocationResult | None:
        """The minimum-norm solve with solver ``name``: a feasible result, or None."""
        Q, c, r_hat = self.Q, self.c, self.r_hat
        if name == "clarabel":
            sol = _clarabel_min_norm(Q, c, r_hat, self.problem.tol, self.max_iterations)
        else:
            sol = _slsqp_min_norm(self.M, self.target, r_hat, self.max_iterations)
        self.iterations += sol.iterations
        if sol.usable:
            eta = sol.multiplier if sol.multiplier is not None else c.copy()
            polished, _, _ = _polish_min_norm(Q, c, r_hat, eta)
            for z in (polished, sol.z + Q.T @ (c - Q @ sol.z)):
                if z is None:
                    continue
                u = self.expand(z)
                if self.problem.reproduces(u) and self.inside_cones(u):
                    note = "" if sol.solved else f"; {name} {sol.status}, answer checked"
                    return self.feasible_result(u, name + note, self.iterations, name)
            self.notes.append(f"{name}'s answer ({sol.status}) failed the check")
        elif not sol.infeasible:
            # Undecided (e.g. SLSQP's feasibility phase stopped): the closest-wrench solve
            # decides, since a zero gap means feasible.
            self.notes.append(f"{name} stopped: {sol.status}")
        return None

    def closest_attempt(self, name: str, tried: bool) -> AllocationResult | None:
        """The closest achievable wrench with solver ``name``: an infeasible result, a
        feasible one if the wrench is achievable after all (then the minimum-norm solve runs
        unless ``tried`` already), or None if the solver gave no usable answer."""
        if name == "clarabel":
            sol = _clarabel_closest(
                self.M, self.target, self.L_inv, self.r_hat, self.problem.tol, self.max_iterations
            )
        else:
            sol = _slsqp_closest(self.M, self.target, self.L, self.r_hat, self.max_iterations)
        self.iterations += sol.iterations
        if not sol.usable:
            self.notes.append(f"{name} stopped: {sol.status}")
            return None
        K, k_target = self.K, self.k_target
        z = sol.z
        polished = _polish_closest(K, k_target, self.r_hat, z)
        if polished is not None and np.linalg.norm(K @ polished - k_target) <= np.linalg.norm(
            K @ z - k_target
        ) * (1 + 1e-12):
            z = polished
        u = self.expand(z)
        if not self.inside_cones(u):
            self.notes.append(f"{name}'s closest wrench left the cones")
            return None
        if self.problem.reproduces(u):  # achievable after all: find the minimum-norm answer
            if self.consistent and not tried:
                found = self.min_norm_attempt(name)
                if found is not None:
                    return found
            return self.feasible_result(
                u, f"{name}'s closest wrench; minimum norm not confirmed", self.iterations, name
            )
        achieved = self.problem.achieved(u)
        return self.result(
            u,
            False,
            f"infeasible: {self.describe} cannot be produced within the friction cones "
            f"|F_j| <= mu Fz_j; returning the closest achievable wrench ({achieved[0]:.6g} N, "
            f"{achieved[1]:.6g} N, {achieved[2]:.6g} N m)",
            self.iterations,
            name,
        )

    def clipped(self, u_min_norm: np.ndarray) -> AllocationResult:
        """Every solver failed: the minimum-norm forces clipped to the cones, honestly
        infeasible."""
        radii = self.radii
        f = unstack_forces(u_min_norm)
        mags = np.hypot(f[:, 0], f[:, 1])
        clip = np.where(mags > radii, radii / np.maximum(mags, 1e-300), 1.0)
        u = stack_forces(f * clip[:, None])
        return self.result(
            u,
            False,
            f"not solved: {self.describe}: {'; '.join(self.notes) or 'no solver available'}; "
            f"returning the minimum-norm forces clipped to the cones",
            self.iterations,
            "none",
        )
