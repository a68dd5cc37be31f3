"""Rank, conditioning, allocation and controllability of an actuator layout (thesis section
3.6), and its report.

:func:`analyze_layout` gathers the matrices of :mod:`~frictionstage.control.wrenchmap` at one
pose, the conditioning of the wrench map and the Kalman and PBH tests
(:mod:`~frictionstage.control.ranktests`) of the full and the decoupled models;
:func:`format_analysis` writes it out.  A correction to the thesis, checked by the tests:

* **Velocity output does not make the stage observable.**  The thesis says each decoupled
  subsystem is observable "if the system output is position or velocity".  With
  ``C = [0 1]`` the observability matrix of ``[[0, 1], [0, e]]`` is ``[[0, 1], [0, e]]``,
  of rank 1: the mode ``lambda = 0`` (a constant position offset) never reaches a velocity
  sensor.  Only the position output gives rank 2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.control.ranktests import RankTest, _controllability, _observability
from frictionstage.control.wrenchmap import (
    NEAR_SINGULAR_CONDITION,
    _check_params,
    _check_pose,
    _check_positions,
    _condition,
    _Frame,
    _frame,
    _frozen,
    _input_rows,
    _is_singular,
    _offset,
    _singular_values,
    _singularity_reason,
    gyration_radius,
    state_matrices,
)
from frictionstage.params import ParameterError, StageParameters

__all__ = ["LayoutAnalysis", "SubsystemAnalysis", "analyze_layout", "format_analysis"]


@dataclass(frozen=True, eq=False)
class SubsystemAnalysis:
    """One decoupled subsystem (x, y or theta) after the feedback ``u = G v`` (equation 79).

    Attributes
    ----------
    name : str
        ``"x"``, ``"y"`` or ``"theta"``.
    A : ndarray, shape (2, 2)
        ``[[0, 1], [0, e]]`` with ``e = -bs/Ms`` or ``-b_theta/I`` [1/s].
    B : ndarray, shape (2, 1)
        ``[0, 1/Ms]`` [1/kg] or ``[0, 1/I]`` [1/(kg m^2)]: the input column of ``B(X) G``.
    controllability : RankTest
        Kalman and PBH tests of ``(A, B)``.
    observability_position : RankTest
        Tests of ``(A, C)`` with ``C = [1 0]`` (position measured).
    observability_velocity : RankTest
        Tests of ``(A, C)`` with ``C = [0 1]`` (velocity measured): rank 1, the mode
        ``lambda = 0`` (a constant offset of position) is unobservable.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    controllability: RankTest
    observability_position: RankTest
    observability_velocity: RankTest


@dataclass(frozen=True, eq=False)
class LayoutAnalysis:
    """Rank, conditioning, allocation and controllability of one layout at one pose.

    Attributes
    ----------
    pose : tuple of float
        ``(x_s [m], y_s [m], theta [rad])``.
    positions : ndarray, shape (N, 2)
        Actuator positions ``(a_j, b_j)`` [m].
    gyration_radius : float
        ``rho = sqrt(I/Ms)`` [m], the length that makes the wrench map dimensionless.
    state_matrix : ndarray, shape (6, 6)
        ``A`` (equation 73) [1/s].
    input_matrix : ndarray, shape (6, 2N)
        Physical ``B(X)`` (equation 74 with ``1/Ms`` and ``1/I``).
    wrench_map : ndarray, shape (3, 2N)
        ``E`` (equation 75).
    allocation : ndarray, shape (2N, 3)
        ``G``: ``E^T (E E^T)^-1`` (equation 77), or the least-squares pseudo-inverse of ``E``
        if the layout is singular.
    allocation_check : ndarray, shape (3, 3)
        ``E G`` as evaluated in floating point: the identity to about ``1e-16`` times the
        condition number for a regular layout (equation 76), a projector of rank 2 for a
        singular one.
    rank : int
        Rank of ``E``: 3, or 2 when the actuators' spread about their centroid is below
        :data:`SINGULAR_RTOL` (dimensionless); it does not depend on the pose.
    singular_values : ndarray, shape (3,)
        Singular values of the dimensionless wrench map ``diag(1, 1, 1/rho) E`` at this pose
        [-] (closed form, see the module notes).
    condition_number : float
        Their ratio (``inf`` when singular) [-]; the basis of the near-singular flag.
    condition_number_si : float
        Condition number of ``E`` as written, in SI units (depends on the choice of metre).
    layout_condition_number : float
        Condition number of the dimensionless wrench map about the actuators' centroid [-]:
        the layout's own conditioning, without the pose.
    centroid : ndarray, shape (2,)
        Centroid of the actuator positions [m].
    pose_distance : float
        Distance of the centre of mass ``(x_s, y_s)`` from the centroid [m].
    actuator_spread : float
        RMS distance of the actuators from their centroid [m].
    singular : bool
        ``rank < 3``: all actuators at one point; no ``G`` with ``E G = I`` exists.
    near_singular : bool
        Regular, but ``condition_number > near_singular_threshold``.
    near_singular_threshold : float
        The threshold used (default :data:`NEAR_SINGULAR_CONDITION`).
    message : str
        A sentence on the layout's status and why.
    decoupled : bool
        Whether ``B(X) G`` has the block structure of equation 79 (each subsystem driven by its
        own ``v_i`` only): exactly when ``E G = I``, i.e. when ``E`` has rank 3.
    subsystems : tuple of SubsystemAnalysis
        The x, y and theta subsystems, from the diagonal blocks of ``(A, B(X) G)``.
    full_controllability : RankTest
        Tests of the 6-state pair ``(A, B(X))`` frozen at this pose.
    linearised_controllability : RankTest
        Tests of the 6-state pair ``(A, B(X) G)`` (equation 79).
    """

    pose: tuple[float, float, float]
    positions: np.ndarray
    gyration_radius: float
    state_matrix: np.ndarray
    input_matrix: np.ndarray
    wrench_map: np.ndarray
    allocation: np.ndarray
    allocation_check: np.ndarray
    rank: int
    singular_values: np.ndarray
    condition_number: float
    condition_number_si: float
    singular: bool
    near_singular: bool
    near_singular_threshold: float
    message: str
    decoupled: bool
    subsystems: tuple[SubsystemAnalysis, SubsystemAnalysis, SubsystemAnalysis]
    full_controllability: RankTest
    linearised_controllability: RankTest
    layout_condition_number: float = float("nan")
    centroid: np.ndarray | None = None
    pose_distance: float = float("nan")
    actuator_spread: float = float("nan")

    @property
    def regular(self) -> bool:
        """Neither singular nor near-singular."""
        return not (self.singular or self.near_singular)

    @property
    def n_actuators(self) -> int:
        """Number of actuators ``N``."""
        return int(self.positions.shape[0])


def _input_space(singular: bool, d: np.ndarray) -> np.ndarray:
    """Orthonormal basis (3 x rank) of the wrenches ``E`` can make at offset ``d``.

    Regular: every wrench.  Singular: the forces through the common point, ``T(d) span(e1,
    e2)``, i.e. ``(1, 0, d_y)`` and ``(0, 1, -d_x)``, scaled before the QR so a far pose
    cannot overflow.
    """
    if not singular:
        return np.eye(3)
    size = max(1.0, float(np.max(np.abs(d))))
    basis = np.array([[1.0, 0.0], [0.0, 1.0], [d[1], -d[0]]]) / size
    return np.linalg.qr(basis)[0]


def _layout_message(
    singular: bool,
    cond: float,
    layout_cond: float,
    threshold: float,
    pts: np.ndarray,
    frame: _Frame,
    distance: float,
    rho: float,
) -> tuple[bool, str]:
    n = pts.shape[0]
    rms = frame.spread / math.sqrt(n)
    if singular:
        return False, _singularity_reason(pts)
    if not cond > threshold:
        return False, (
            f"regular layout: E has rank 3, condition number {cond:.3g} (dimensionless, torque "
            f"row divided by rho = {rho:.3g} m)"
        )
    if layout_cond > threshold:
        return True, (
            f"near-singular layout: condition number {cond:.3g} of the dimensionless wrench map "
            f"exceeds {threshold:.3g}; the actuators lie within {rms:.3g} m (RMS) of one point "
            f"against a radius of gyration of {rho:.3g} m, so torque demands need huge forces"
        )
    return True, (
        f"ill-conditioned at this pose, not a layout fault: the actuators are spread "
        f"{rms:.3g} m (RMS) about their centroid (condition number {layout_cond:.3g} there), "
        f"but the centre of mass stands {distance:.3g} m from it ({distance / rho:.3g} radii "
        f"of gyration), so a force with a prescribed torque about so distant a point needs "
        f"torques about the actuators of the force times that distance: condition number "
        f"{cond:.3g} exceeds {threshold:.3g}"
    )


def _check_threshold(value: Any) -> float:
    try:
        threshold = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"near_singular_threshold: expected a number, got {value!r}") from None
    if not threshold > 1.0:
        raise ParameterError(f"near_singular_threshold: must be above 1, got {threshold}")
    return threshold


def _subsystems(
    A: np.ndarray, BG: np.ndarray
) -> tuple[SubsystemAnalysis, SubsystemAnalysis, SubsystemAnalysis]:
    """The x, y and theta subsystems: the diagonal blocks of ``(A, B(X) G)``."""
    out = []
    for k, name in enumerate(("x", "y", "theta")):
        block = slice(2 * k, 2 * k + 2)
        A_k = A[block, block]
        B_k = BG[block, k : k + 1]
        out.append(
            SubsystemAnalysis(
                name=name,
                A=_frozen(A_k),
                B=_frozen(B_k),
                controllability=_controllability(A_k, B_k),
                observability_position=_observability(A_k, np.array([[1.0, 0.0]])),
                observability_velocity=_observability(A_k, np.array([[0.0, 1.0]])),
            )
        )
    return out[0], out[1], out[2]


def analyze_layout(
    params: StageParameters,
    pose: Sequence[float] = (0.0, 0.0, 0.0),
    positions: Any = None,
    *,
    near_singular_threshold: float = NEAR_SINGULAR_CONDITION,
) -> LayoutAnalysis:
    """Analyse an actuator layout at a pose (thesis section 3.6); never raises for singularity.

    Parameters
    ----------
    params : StageParameters
        Stage parameters (``Ms``, ``I``, ``bs``, ``b_theta``, actuator layout).
    pose : sequence of float
        Stage pose ``(x_s [m], y_s [m], theta [rad])``.
    positions : array_like, shape (N, 2), optional
        Actuator positions ``(a_j, b_j)`` [m], any ``N >= 1``; default
        ``params.actuator_positions()``.  See :func:`layout_from_angles` for a layout given as
        angles on a circle.
    near_singular_threshold : float
        Condition number of the dimensionless wrench map above which a regular layout is
        flagged as near-singular [-].

    Returns
    -------
    LayoutAnalysis
        Everything the report of :func:`format_analysis` shows.

    Raises
    ------
    ParameterError
        If ``pose``, ``positions`` or ``near_singular_threshold`` is invalid.
    """
    params = _check_params(params)
    pose3 = _check_pose(pose)
    pts = _check_positions(positions, params)
    threshold = _check_threshold(near_singular_threshold)

    n = pts.shape[0]
    A, B, E, G = state_matrices(params, pose3, pts)
    rho = gyration_radius(params)
    frame = _frame(pts)
    d = _offset(pose3, frame)
    distance = float(np.hypot(d[0], d[1]))
    singular = _is_singular(frame, n, rho)
    rank = 2 if singular else 3
    spread = 0.0 if frame.coincident else frame.spread
    sv = _singular_values(n, spread, distance, rho)
    cond = _condition(sv, singular)
    cond_si = _condition(_singular_values(n, spread, distance, 1.0), singular)
    layout_cond = _condition(_singular_values(n, spread, 0.0, rho), singular)
    near_singular, message = _layout_message(
        singular, cond, layout_cond, threshold, pts, frame, distance, rho
    )

    R = _input_rows(params)
    BG = R if not singular else B @ G  # E G = I exactly when E has rank 3
    decoupled = not singular

    # Controllability depends only on the column space of B(X) = R E, which is R times the
    # wrenches E can make: pass that basis for the rank, so a far pose cannot swamp it.
    B_space = R @ _input_space(singular, d)
    return LayoutAnalysis(
        pose=pose3,
        positions=_frozen(pts),
        gyration_radius=rho,
        state_matrix=_frozen(A),
        input_matrix=_frozen(B),
        wrench_map=_frozen(E),
        allocation=_frozen(G),
        allocation_check=_frozen(E @ G),
        rank=rank,
        singular_values=_frozen(sv),
        condition_number=cond,
        condition_number_si=cond_si,
        singular=singular,
        near_singular=near_singular,
        near_singular_threshold=threshold,
        message=message,
        decoupled=decoupled,
        subsystems=_subsystems(A, BG),
        full_controllability=_controllability(A, B, B_space),
        linearised_controllability=_controllability(A, B @ G, BG),
        layout_condition_number=layout_cond,
        centroid=_frozen(frame.centroid),
        pose_distance=distance,
        actuator_spread=spread / math.sqrt(n),
    )


# ---------------------------------------------------------------------------- report
def _fmt_matrix(M: np.ndarray, indent: str) -> list[str]:
    return [indent + "[" + " ".join(f"{v: .4g}".rjust(11) for v in row) + " ]" for row in M]


def _fmt_eig(lam: complex) -> str:
    if abs(lam.imag) <= 1e-12 * max(1.0, abs(lam.real)):
        return f"{lam.real:.6g}"
    return f"{lam.real:.6g}{lam.imag:+.6g}j"


def _fmt_test(test: RankTest, what: str) -> str:
    verdict = {"controllability": "controllable", "observability": "observable"}[test.kind]
    text = f"{what}: rank {test.rank}/{test.order}"
    if test.full:
        text += f" -> {verdict}"
    else:
        modes = ", ".join(_fmt_eig(m) for m in test.deficient_modes) or "?"
        text += f" -> NOT {verdict} (PBH fails at lambda = {modes} 1/s)"
    text += "; PBH agrees" if test.agree else "; PBH DISAGREES (numerical trouble)"
    return text


def _input_labels(n: int) -> str:
    if n <= 4:
        names = [f"fx{j + 1}" for j in range(n)] + [f"fy{j + 1}" for j in range(n)]
        return " ".join(names)
    return f"fx1 ... fx{n} fy1 ... fy{n}"


def format_analysis(result: LayoutAnalysis) -> str:
    """A human-readable, multi-line report of a :class:`LayoutAnalysis`.

    Parameters
    ----------
    result : LayoutAnalysis
        The output of :func:`analyze_layout`.

    Returns
    -------
    str
        The report (no trailing newline).
    """
    if not isinstance(result, LayoutAnalysis):
        raise ParameterError(f"result: expected LayoutAnalysis, got {type(result).__name__}")
    x_s, y_s, theta = result.pose
    n = result.n_actuators
    status = "SINGULAR" if result.singular else "NEAR-SINGULAR" if result.near_singular else "ok"
    lines = [
        "Layout analysis (thesis section 3.6, equations 67-79)",
        f"  pose (x_s, y_s, theta) = ({x_s:.6g} m, {y_s:.6g} m, {theta:.6g} rad)",
        f"  {n} actuators (a_j, b_j) [m]: "
        + ", ".join(f"{j + 1}: ({a:.6g}, {b:.6g})" for j, (a, b) in enumerate(result.positions)),
        f"  radius of gyration rho = sqrt(I/Ms) = {result.gyration_radius:.4g} m",
        "",
        f"Wrench map E (eq. 75): (Fx [N], Fy [N], Tz [N m]) = E [{_input_labels(n)}]",
        *_fmt_matrix(result.wrench_map, "    "),
        f"  rank {result.rank}/3; singular values of diag(1, 1, 1/rho) E: "
        + ", ".join(f"{s:.4g}" for s in result.singular_values),
        f"  condition number {result.condition_number:.4g} (dimensionless; "
        f"{result.condition_number_si:.4g} in SI units; {result.layout_condition_number:.4g} "
        f"about the actuators' centroid); near-singular above "
        f"{result.near_singular_threshold:.3g}",
        f"  status: {status}: {result.message}",
        "",
    ]
    err = float(np.max(np.abs(result.allocation_check - np.eye(3))))
    if result.singular:
        lines.append(
            f"Allocation: no G with E G = I3 exists; least-squares G gives max |E G - I3| = "
            f"{err:.3g}"
        )
    else:
        lines.append(
            f"Allocation G = E^T (E E^T)^-1 (eq. 77, formed by QR): max |E G - I3| = {err:.3g} "
            f"in floating point"
        )
    lines.append(
        "  (B(X) G has 1/Ms, 1/Ms, 1/I where the thesis's eq. 79 has ones: its eq. 74 drops Ms "
        "and I; no rank changes)"
    )
    lines.append("")
    if result.decoupled:
        lines.append("Subsystems after u = G v (eq. 79): decoupled")
    else:
        lines.append(
            "Subsystems after u = G v (eq. 79): NOT decoupled (E G != I3); the diagonal blocks "
            "below ignore the coupling, trust the 6-state tests"
        )
    for sub in result.subsystems:
        e = sub.A[1, 1]
        lines.append(f"  {sub.name}: A = [[0, 1], [0, {e:.4g}]], B = [0, {sub.B[1, 0]:.4g}]")
        lines.append("    " + _fmt_test(sub.controllability, "controllability (ctrb)"))
        lines.append("    " + _fmt_test(sub.observability_position, "position output C = [1 0]"))
        lines.append("    " + _fmt_test(sub.observability_velocity, "velocity output C = [0 1]"))
    lines.append("")
    lines.append(
        "  " + _fmt_test(result.full_controllability, "full 6-state (A, B(X)) frozen at this pose")
    )
    lines.append("  " + _fmt_test(result.linearised_controllability, "linearised (A, B(X) G)"))
    lines.append("")
    lines.append(
        "Note: the thesis claims observability with position or velocity output; with velocity "
        "output only, the position (mode lambda = 0) is unobservable: a velocity sensor cannot "
        "see a constant position offset."
    )
    return "\n".join(lines)
