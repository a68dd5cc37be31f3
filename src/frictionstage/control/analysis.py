"""Controllability, observability and force allocation of the stage (thesis section 3.6).

With the actuators taken as ideal force sources, the stage obeys equations 67-69::

    Ms x_s'' + bs x_s'         = fx1 + ... + fxN
    Ms y_s'' + bs y_s'         = fy1 + ... + fyN
    I  theta'' + b_theta theta' = Tz

with the torque about the centre of mass (equations 70-71)
``Tz = sum_j d_j fx_j + d_(j+N) fy_j``, ``d_j = -(b_j - y_s)``, ``d_(j+N) = a_j - x_s``.  In
state form (equation 72), with ``X = [x_s, x_s', y_s, y_s', theta, theta']`` and
``u = [fx1 ... fxN, fy1 ... fyN]``, ``dX/dt = A X + B(X) u``.  The thesis has ``N = 3``; every
function here takes any number of actuators ``N`` at any positions ``(a_j, b_j)``.

The wrench map ``E`` (equation 75, 3 x 2N) sends ``u`` to the planar wrench ``(Fx, Fy, Tz)``;
the linearising feedback ``u = G v`` with ``G = E^T (E E^T)^-1`` (equations 76-77), the
pseudo-inverse of ``E``, decouples the stage into three damped double integrators (equation 79)
whenever ``E`` has rank 3.

Two corrections to the thesis, both checked by the tests:

* **B drops Ms and I.**  Equation 74 writes ``B`` with ones and ``d_k`` on the velocity rows,
  i.e. it silently assumes ``Ms = 1`` and ``I = 1``.  The physical matrix has ``1/Ms`` on the
  force rows and ``d_k / I`` on the torque row, so ``B G`` (equation 79) has ``1/Ms, 1/Ms, 1/I``
  where the thesis has ones.  Scaling rows by nonzero constants changes no rank, so the
  thesis's rank and controllability conclusions stand.
* **Velocity output does not make the stage observable.**  The thesis says each decoupled
  subsystem is observable "if the system output is position or velocity".  With
  ``C = [0 1]`` the observability matrix of ``[[0, 1], [0, e]]`` is ``[[0, 1], [0, e]]``,
  of rank 1: the mode ``lambda = 0`` (a constant position offset) never reaches a velocity
  sensor.  Only the position output gives rank 2.

Singularity: ``E`` loses rank exactly when all actuators stand at one point (for three, the
thesis's wording "same Y locations ... same X locations" means both at once).  Collinear
actuators are *not* singular.  The rank does not depend on the pose, because moving the
centre of mass changes the torque row by a multiple of the force rows.

Numerics: everything is computed in the frame of the actuators' centroid ``c``, where the rows
of ``E`` are orthogonal (``E_c E_c^T = diag(N, N, S^2)`` with ``S^2 = sum_j |p_j - c|^2``), and
carried to the pose by the exact torque shift ``Tz = Tz_c - d_x Fy + d_y Fx``
(``d = (x_s, y_s) - c``).  So ``G`` is accurate to rounding however clustered the layout or
distant the pose, and the singular values of ``E`` have a closed form: no squared condition
numbers (as ``(E E^T)^-1`` has), no overflow, and a diagnosis that tells a clustered layout
from a far-away centre of mass.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import control
import numpy as np

from frictionstage.engine.layout import StateLayout
from frictionstage.params import ParameterError, StageParameters

__all__ = [
    "CYCLE_PARAMETRISATIONS",
    "VOLTAGE_INPUTS",
    "CycleMapAnalysis",
    "OperatingPointAnalysis",
    "OutputAuthority",
    "VoltageAnalysis",
    "VoltageLinearisation",
    "analyze_operating_point",
    "analyze_voltages",
    "cycle_map",
    "format_voltage_analysis",
    "linearise_voltages",
    "MAX_POSE_DISTANCE",
    "NEAR_SINGULAR_CONDITION",
    "SINGULAR_RTOL",
    "LayoutAnalysis",
    "RankTest",
    "SingularLayoutError",
    "StateMatrices",
    "SubsystemAnalysis",
    "allocation_matrix",
    "analyze_layout",
    "format_analysis",
    "gyration_radius",
    "layout_from_angles",
    "state_matrices",
    "wrench_map",
]

#: Condition number of the dimensionless wrench map above which a layout is flagged as
#: near-singular.  At ``1e6`` the allocation ``G`` amplifies a torque demand a million times
#: more than a force demand; for the thesis's stage this happens when the three actuators lie
#: within about 100 nm (RMS) of one point.
NEAR_SINGULAR_CONDITION = 1e6

#: Relative tolerance on the singular values of the dimensionless wrench map about the
#: actuators' centroid: a spread below ``SINGULAR_RTOL`` times the largest singular value
#: counts as zero (the layout is singular, rank 2).
SINGULAR_RTOL = 1e-12

#: Largest distance [m] of the pose from the actuators accepted.  Beyond it the SI matrices
#: (``B``, ``A^k B``) leave the floating-point range; any real stage is some 100 orders of
#: magnitude inside.
MAX_POSE_DISTANCE = 1e100


class SingularLayoutError(ParameterError):
    """The actuator layout cannot produce an arbitrary planar wrench (``E`` has rank < 3)."""


class StateMatrices(NamedTuple):
    """The matrices of thesis equations 72-77 at one pose (SI units), for ``N`` actuators.

    Attributes
    ----------
    A : ndarray, shape (6, 6)
        State matrix (equation 73) [1/s on the damping entries].
    B : ndarray, shape (6, 2N)
        Physical input matrix ``B(X)`` [1/kg on force rows, m/(kg m^2) on the torque row].
    E : ndarray, shape (3, 2N)
        Wrench map (equation 75): ``(Fx [N], Fy [N], Tz [N m]) = E u``.
    G : ndarray, shape (2N, 3)
        Moore-Penrose pseudo-inverse of ``E``; equals ``E^T (E E^T)^-1`` (equation 77) when
        ``E`` has rank 3.  For a singular layout it is the least-squares inverse and
        ``E G != I``; use :func:`allocation_matrix` for a checked ``G``.
    """

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    G: np.ndarray


# ---------------------------------------------------------------------------- validation
def _check_params(params: Any) -> StageParameters:
    if not isinstance(params, StageParameters):
        raise ParameterError(f"params: expected StageParameters, got {type(params).__name__}")
    return params


def _check_pose(pose: Any) -> tuple[float, float, float]:
    try:
        values = np.asarray(pose, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(f"pose: expected (x_s, y_s, theta) numbers, got {pose!r}") from None
    if values.size not in (2, 3):
        raise ParameterError(
            f"pose: expected (x_s [m], y_s [m], theta [rad]), got {values.size} values"
        )
    if not np.all(np.isfinite(values)):
        raise ParameterError(f"pose: must be finite, got {values.tolist()}")
    if max(abs(values[0]), abs(values[1])) > MAX_POSE_DISTANCE:
        raise ParameterError(
            f"pose: (x_s, y_s) must lie within {MAX_POSE_DISTANCE:g} m of the origin (beyond it "
            f"the SI matrices overflow), got {values[:2].tolist()}"
        )
    theta = float(values[2]) if values.size == 3 else 0.0
    return float(values[0]), float(values[1]), theta


def _check_positions(positions: Any, params: StageParameters) -> np.ndarray:
    if positions is None:
        return params.actuator_positions()
    try:
        pts = np.array(positions, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(
            f"positions: expected an (N, 2) array of (a_j, b_j) in m, got {positions!r}"
        ) from None
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
        raise ParameterError(
            f"positions: expected shape (N, 2) of (a_j, b_j) in m, N >= 1, got shape {pts.shape}"
        )
    if not np.all(np.isfinite(pts)):
        raise ParameterError(f"positions: must be finite, got {pts.tolist()}")
    if np.max(np.abs(pts)) > MAX_POSE_DISTANCE:
        raise ParameterError(
            f"positions: must lie within {MAX_POSE_DISTANCE:g} m of the origin, got {pts.tolist()}"
        )
    return pts


def _frozen(array: np.ndarray) -> np.ndarray:
    out = np.array(array, copy=True)
    out.setflags(write=False)
    return out


# ---------------------------------------------------------------------------- geometry
def layout_from_angles(radius: Any, angles_deg: Sequence[float]) -> np.ndarray:
    """Actuator positions on a circle about the origin, as ``positions`` for this module.

    Parameters
    ----------
    radius : float or sequence of float
        Circle radius ``ra`` [m], finite and not negative (0 puts every actuator at the origin,
        a singular layout); or one radius per actuator [m].
    angles_deg : sequence of float
        Angular positions of actuators 1-N [deg], ``N >= 1``.

    Returns
    -------
    ndarray, shape (N, 2)
        ``(a_j, b_j) = radius_j (cos, sin)(angle_j)`` [m].

    Raises
    ------
    ParameterError
        If a radius or an angle is not finite, a radius is negative, there is no angle, or
        the number of radii differs from the number of angles.
    """
    try:
        ang = np.asarray(angles_deg, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(
            f"angles_deg: expected angles in degrees, one per actuator, got {angles_deg!r}"
        ) from None
    if ang.size < 1:
        raise ParameterError("angles_deg: expected at least one angle in degrees, got none")
    if not np.all(np.isfinite(ang)):
        raise ParameterError(f"angles_deg: must be finite, got {ang.tolist()}")
    try:
        r = np.asarray(radius, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(f"radius: expected a number in m, got {radius!r}") from None
    if r.size == 1:
        r = np.full(ang.size, r[0])
    if r.size != ang.size:
        raise ParameterError(
            f"radius: expected one radius or one per actuator ({ang.size}), got {r.size}"
        )
    if not np.all(np.isfinite(r)) or np.any(r < 0.0):
        raise ParameterError(f"radius: must be finite and not negative, got {r.tolist()}")
    rad = np.deg2rad(ang)
    return r[:, None] * np.column_stack([np.cos(rad), np.sin(rad)])


def gyration_radius(params: StageParameters) -> float:
    """Radius of gyration of the stage, ``rho = sqrt(I / Ms)`` [m].

    It converts a torque into an equivalent force (``Tz / rho``): an error ``(dFx, dFy, dTz)``
    gives the acceleration error ``(dFx, dFy, dTz / rho) / Ms`` when the angular acceleration is
    measured at radius ``rho``.  This module uses it to make the wrench map dimensionless.
    """
    params = _check_params(params)
    return float(np.sqrt(params.stage_inertia / params.stage_mass))


class _Frame(NamedTuple):
    """The layout seen from its centroid (see the module notes on numerics)."""

    centroid: np.ndarray  # (2,) [m]
    deviations: np.ndarray  # (N, 2) p_j - c [m], exact differences of the given floats
    spread: float  # S = sqrt(sum_j |p_j - c|^2) [m]
    coincident: bool  # all actuators at one point (to rounding of the coordinates)


def _frame(pts: np.ndarray) -> _Frame:
    centroid = pts.mean(axis=0)
    dev = pts - centroid
    biggest = float(np.max(np.abs(dev)))
    spread = biggest * float(np.sqrt(np.sum((dev / biggest) ** 2))) if biggest > 0 else 0.0
    # A spread at the rounding level of the coordinates is no spread at all.
    floor = 8.0 * np.finfo(float).eps * pts.shape[0] * float(np.max(np.abs(pts)))
    return _Frame(centroid, dev, spread, spread <= floor)


def _centroid_wrench_map(frame: _Frame) -> np.ndarray:
    """``E`` about the centroid: orthogonal rows of norms ``sqrt(N), sqrt(N), S``."""
    n = frame.deviations.shape[0]
    one, zero = np.ones(n), np.zeros(n)
    return np.array(
        [
            np.concatenate([one, zero]),
            np.concatenate([zero, one]),
            np.concatenate([-frame.deviations[:, 1], frame.deviations[:, 0]]) + 0.0,
        ]
    )


def _offset(pose: tuple[float, float, float], frame: _Frame) -> np.ndarray:
    """``d = (x_s, y_s) - c`` [m]: where the centre of mass stands relative to the centroid."""
    return np.array([pose[0] - frame.centroid[0], pose[1] - frame.centroid[1]])


def _shift(d: np.ndarray) -> np.ndarray:
    """``T(d)``: wrench about the centroid -> wrench about the centre of mass at offset d."""
    return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [d[1], -d[0], 1.0]])


def _unshift(d: np.ndarray) -> np.ndarray:
    """``T(d)^-1``: wrench about the centre of mass -> wrench about the centroid."""
    return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-d[1], d[0], 1.0]])


def _singular_values(n: int, spread: float, distance: float, length: float) -> np.ndarray:
    """Singular values of ``diag(1, 1, 1/length) E`` in closed form, largest first.

    With ``sigma = spread / length`` and ``delta = distance / length``, the Gram matrix is
    ``L diag(N, N, sigma^2) L^T`` with the unimodular shift ``L``; turned so that the offset
    lies along one axis it splits into ``N`` and the 2 x 2 block
    ``[[N, N delta], [N delta, N delta^2 + sigma^2]]`` of trace ``tau`` and determinant
    ``N sigma^2``.  Every term is positive, so nothing cancels; the smaller eigenvalue comes
    from the determinant.  ``length = 1`` gives the SI singular values.
    """
    sigma = spread / length
    delta = distance / length
    tau = n * (1.0 + delta * delta) + sigma * sigma
    root_det = math.sqrt(n) * sigma
    ratio = 2.0 * root_det / tau
    big = math.sqrt(tau * (1.0 + math.sqrt(max(0.0, 1.0 - ratio * ratio))) / 2.0)
    small = root_det / big
    return np.array(sorted([math.sqrt(n), big, small], reverse=True))


def _condition(sv: np.ndarray, singular: bool) -> float:
    if singular or sv[-1] == 0.0:
        return float("inf")
    return float(sv[0] / sv[-1])


def _is_singular(frame: _Frame, n: int, rho: float) -> bool:
    return frame.coincident or frame.spread / rho <= SINGULAR_RTOL * math.sqrt(n)


def wrench_map(
    params: StageParameters,
    pose: Sequence[float] = (0.0, 0.0, 0.0),
    positions: Any = None,
) -> np.ndarray:
    """The wrench map ``E`` of thesis equation 75 (physical version).

    Parameters
    ----------
    params : StageParameters
        Stage parameters (only the actuator layout is used unless ``positions`` is given).
    pose : sequence of float
        Stage pose ``(x_s [m], y_s [m], theta [rad])``; ``theta`` does not enter, because the
        actuators stand at fixed ground positions ``(a_j, b_j)`` (equations 58-59, 66).
    positions : array_like, shape (N, 2), optional
        Actuator positions ``(a_j, b_j)`` [m]; default ``params.actuator_positions()``.

    Returns
    -------
    ndarray, shape (3, 2N)
        Rows ``[1 ... 1 0 ... 0]``, ``[0 ... 0 1 ... 1]``, ``[d1 ... d2N]`` with
        ``d_j = -(b_j - y_s)`` and ``d_(j+N) = a_j - x_s`` [m]:
        ``(Fx [N], Fy [N], Tz [N m]) = E u`` for ``u = [fx1 ... fxN, fy1 ... fyN]`` [N].
    """
    params = _check_params(params)
    x_s, y_s, _ = _check_pose(pose)
    pts = _check_positions(positions, params)
    a, b = pts[:, 0], pts[:, 1]
    n = pts.shape[0]
    return np.array(
        [
            np.concatenate([np.ones(n), np.zeros(n)]),
            np.concatenate([np.zeros(n), np.ones(n)]),
            # "+ 0.0" turns the -0.0 of an actuator on the axis into 0.0 for printing.
            np.concatenate([-(b - y_s), a - x_s]) + 0.0,
        ]
    )


def _input_rows(params: StageParameters) -> np.ndarray:
    """``R`` (6 x 3): ``B(X) = R E``; the wrench enters the velocity rows divided by Ms, I."""
    R = np.zeros((6, 3))
    R[1, 0] = R[3, 1] = 1.0 / params.stage_mass
    R[5, 2] = 1.0 / params.stage_inertia
    return R


def _state_matrix(params: StageParameters) -> np.ndarray:
    ms, inertia = params.stage_mass, params.stage_inertia
    damping = (
        -params.bearing_damping / ms,
        -params.bearing_damping / ms,
        -params.rotational_damping / inertia,
    )
    A = np.zeros((6, 6))
    for k, e_k in enumerate(damping):
        A[2 * k, 2 * k + 1] = 1.0
        A[2 * k + 1, 2 * k + 1] = e_k
    return A


def _accurate_allocation(frame: _Frame, d: np.ndarray) -> np.ndarray:
    """``G = pinv(E)`` of a regular layout, to rounding: QR about the centroid, then shifted.

    Householder QR is backward stable column by column, and the columns of ``E_c^T`` are
    orthogonal, so a clustered layout (a short third column) loses nothing; the shift to the
    pose is exact algebra (``E = T(d) E_c`` so ``pinv(E) = pinv(E_c) T(d)^-1``, both inverses
    having their columns in the row space of ``E``).
    """
    return _centroid_allocation(frame.deviations.tobytes(), frame.deviations.shape[0]) @ _unshift(d)


@functools.lru_cache(maxsize=64)
def _centroid_allocation(deviations: bytes, n: int) -> np.ndarray:
    """``pinv(E_c)`` by QR, cached per layout: a controller allocates at a new pose every
    cycle on the same actuators, and the pose enters only through the exact shift."""
    dev = np.frombuffer(deviations, dtype=float).reshape(n, 2)
    E_c = _centroid_wrench_map(_Frame(np.zeros(2), dev, 0.0, False))
    Q, R = np.linalg.qr(E_c.T)
    G_c = np.linalg.solve(R, Q.T).T  # Q R^-T (R is 3 x 3 upper triangular)
    G_c.setflags(write=False)
    return G_c


def state_matrices(
    params: StageParameters,
    pose: Sequence[float] = (0.0, 0.0, 0.0),
    positions: Any = None,
) -> StateMatrices:
    """The matrices ``A``, ``B(X)``, ``E`` and ``G`` of thesis equations 72-77.

    Parameters
    ----------
    params : StageParameters
        Stage parameters: ``stage_mass`` (``Ms`` [kg]), ``stage_inertia`` (``I`` [kg m^2]),
        ``bearing_damping`` (``bs = b_x = b_y`` [kg/s]), ``rotational_damping``
        (``b_theta`` [N m s]) and the actuator layout.
    pose : sequence of float
        Stage pose ``(x_s [m], y_s [m], theta [rad])`` at which ``B(X)`` is evaluated.
    positions : array_like, shape (N, 2), optional
        Actuator positions ``(a_j, b_j)`` [m]; default ``params.actuator_positions()``.

    Returns
    -------
    StateMatrices
        ``(A, B, E, G)``.  ``A`` (equation 73) has ones above the diagonal of each
        position-velocity pair and ``e1 = e2 = -bs/Ms``, ``e3 = -b_theta/I`` [1/s] on the
        velocity diagonal.  ``B`` (6 x 2N) is the physically correct input matrix: rows 1 and 3
        are the force rows of ``E`` divided by ``Ms``, row 5 is the torque row divided by ``I``;
        the thesis's equation 74 omits both divisions.  ``G`` is the pseudo-inverse of ``E``.

    Notes
    -----
    ``B(X) G`` equals the thesis's ``BG`` (equation 79) with its ones replaced by ``1/Ms``,
    ``1/Ms`` and ``1/I``; ``G diag(Ms, Ms, I)`` would reproduce the thesis's ones exactly (then
    ``v`` is an acceleration).  The diagonal scaling changes no rank.
    """
    params = _check_params(params)
    pose3 = _check_pose(pose)
    pts = _check_positions(positions, params)
    E = wrench_map(params, pose3, pts)
    A = _state_matrix(params)
    B = _input_rows(params) @ E
    frame = _frame(pts)
    if _is_singular(frame, pts.shape[0], gyration_radius(params)):
        G = np.linalg.pinv(E)
    else:
        G = _accurate_allocation(frame, _offset(pose3, frame))
    return StateMatrices(A, B, E, G)


def _singularity_reason(pts: np.ndarray) -> str:
    centre = pts.mean(axis=0)
    layout = ", ".join(f"({a:.6g}, {b:.6g})" for a, b in pts)
    n = pts.shape[0]
    where = (
        f"a single actuator at ({centre[0]:.6g}, {centre[1]:.6g}) m"
        if n == 1
        else f"all {n} actuators stand at one point ({centre[0]:.6g}, {centre[1]:.6g}) m"
    )
    return (
        f"actuator layout (a_j, b_j) = [{layout}] m is singular: {where} (every moment arm "
        f"d_j the same), so every force acts through that point, the torque is fixed by the net "
        f"force, E has rank 2 and no G with E G = I3 exists"
    )


def allocation_matrix(
    params: StageParameters,
    pose: Sequence[float] = (0.0, 0.0, 0.0),
    positions: Any = None,
) -> np.ndarray:
    """The allocation ``G = E^T (E E^T)^-1`` of thesis equations 76-77, checked.

    ``G`` is formed without ``E E^T`` (whose condition number is the square of ``E``'s): by
    QR in the actuators' centroid frame, then shifted exactly to the pose.  It is accurate to
    rounding, relative to each column's size, at any condition number short of singular.

    Parameters
    ----------
    params : StageParameters
        Stage parameters (actuator layout; ``Ms`` and ``I`` set the rank tolerance's scale).
    pose : sequence of float
        Stage pose ``(x_s [m], y_s [m], theta [rad])``.
    positions : array_like, shape (N, 2), optional
        Actuator positions ``(a_j, b_j)`` [m]; default ``params.actuator_positions()``.

    Returns
    -------
    ndarray, shape (2N, 3)
        ``G`` with ``E G = I3``: ``u = G (Fx [N], Fy [N], Tz [N m])`` [N] is the minimum-norm
        actuator force vector producing that wrench.

    Raises
    ------
    SingularLayoutError
        If ``E`` has rank 2 (the actuators' spread about their centroid is below
        :data:`SINGULAR_RTOL` on the dimensionless wrench map), i.e. all actuators stand at one
        point.
    """
    params = _check_params(params)
    pose3 = _check_pose(pose)
    pts = _check_positions(positions, params)
    frame = _frame(pts)
    if _is_singular(frame, pts.shape[0], gyration_radius(params)):
        raise SingularLayoutError(_singularity_reason(pts))
    return _accurate_allocation(frame, _offset(pose3, frame))


# ---------------------------------------------------------------------------- rank tests
@dataclass(frozen=True, eq=False)
class RankTest:
    """A Kalman rank test with its Popov-Belevitch-Hautus (PBH) cross-check.

    Attributes
    ----------
    kind : str
        ``"controllability"`` or ``"observability"``.
    matrix : ndarray
        The controllability matrix ``[B, AB, ...]`` (``control.ctrb``) or observability matrix
        ``[C; CA; ...]`` (``control.obsv``) in SI units.
    rank : int
        Its numerical rank.  It is computed on the time-scaled model (time in units of the
        fastest damping time constant, velocities scaled to match), which has the same rank in
        exact arithmetic: in SI units the entries of the 6-state matrix span ``e^5 ~ 1e21`` and
        a plain SVD rank would be wrong.
    order : int
        Number of states ``n``.
    pbh : tuple of (complex, int)
        For every distinct eigenvalue ``lambda`` of ``A`` [1/s], the rank of
        ``[A - lambda I, B]`` (controllability) or ``[A - lambda I; C]`` (observability).
    """

    kind: str
    matrix: np.ndarray
    rank: int
    order: int
    pbh: tuple[tuple[complex, int], ...]

    @property
    def full(self) -> bool:
        """Whether the Kalman rank test passes (rank equals the number of states)."""
        return self.rank == self.order

    @property
    def pbh_full(self) -> bool:
        """Whether the PBH test passes for every eigenvalue."""
        return all(r == self.order for _, r in self.pbh)

    @property
    def agree(self) -> bool:
        """Whether the Kalman and PBH tests reach the same verdict."""
        return self.full == self.pbh_full

    @property
    def deficient_modes(self) -> tuple[complex, ...]:
        """Eigenvalues [1/s] that fail the PBH test (uncontrollable or unobservable modes)."""
        return tuple(lam for lam, r in self.pbh if r < self.order)


def _pair_scaling(A: np.ndarray) -> tuple[float, np.ndarray]:
    """Time scale ``tau`` [s] and state scaling for position-velocity pairs.

    With ``t' = t / tau`` and velocities multiplied by ``tau``, a pair ``[[0, 1], [0, e]]``
    becomes ``[[0, 1], [0, tau e]]`` with ``|tau e| <= 1``.
    """
    n = A.shape[0]
    fastest = max(1.0, float(np.max(np.abs(np.diag(A)))))
    tau = 1.0 / fastest
    scale = np.ones(n)
    scale[1::2] = tau
    return tau, scale


def _distinct_eigenvalues(A: np.ndarray) -> list[complex]:
    eigs = np.linalg.eigvals(A)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(eigs))))
    distinct: list[complex] = []
    for lam in eigs:
        if all(abs(lam - mu) > tol for mu in distinct):
            distinct.append(complex(lam))
    return distinct


def _normalised(M: np.ndarray) -> np.ndarray:
    """``M / |M|`` without squaring large entries (no overflow), zero stays zero."""
    biggest = float(np.max(np.abs(M))) if M.size else 0.0
    if biggest == 0.0:
        return M
    M = M / biggest
    return M / np.linalg.norm(M)


def _controllability(A: np.ndarray, B: np.ndarray, B_rank: np.ndarray | None = None) -> RankTest:
    """Kalman and PBH tests of ``(A, B)``; ``B_rank`` (same column space) is used for the rank.

    ``B_rank`` lets a caller pass a well-scaled basis of ``B``'s column space, e.g. when
    ``B`` has rows of very different size at a far pose; controllability depends only on the
    column space.
    """
    tau, scale = _pair_scaling(A)
    T = np.diag(scale)
    A_hat = tau * T @ A @ np.linalg.inv(T)
    B_hat = _normalised(tau * T @ (B if B_rank is None else B_rank))
    n = A.shape[0]
    nonzero = bool(np.any(B_hat))
    rank = int(np.linalg.matrix_rank(control.ctrb(A_hat, B_hat))) if nonzero else 0
    pbh = tuple(
        (lam / tau, int(np.linalg.matrix_rank(np.hstack([A_hat - lam * np.eye(n), B_hat]))))
        for lam in _distinct_eigenvalues(A_hat)
    )
    return RankTest("controllability", control.ctrb(A, B), rank, n, pbh)


def _observability(A: np.ndarray, C: np.ndarray) -> RankTest:
    tau, scale = _pair_scaling(A)
    T = np.diag(scale)
    A_hat = tau * T @ A @ np.linalg.inv(T)
    C_hat = _normalised(C @ np.linalg.inv(T))
    n = A.shape[0]
    nonzero = bool(np.any(C_hat))
    rank = int(np.linalg.matrix_rank(control.obsv(A_hat, C_hat))) if nonzero else 0
    pbh = tuple(
        (lam / tau, int(np.linalg.matrix_rank(np.vstack([A_hat - lam * np.eye(n), C_hat]))))
        for lam in _distinct_eigenvalues(A_hat)
    )
    return RankTest("observability", control.obsv(A, C), rank, n, pbh)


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
    try:
        threshold = float(near_singular_threshold)
    except (TypeError, ValueError):
        raise ParameterError(
            f"near_singular_threshold: expected a number, got {near_singular_threshold!r}"
        ) from None
    if not threshold > 1.0:
        raise ParameterError(f"near_singular_threshold: must be above 1, got {threshold}")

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

    subsystems = []
    for k, name in enumerate(("x", "y", "theta")):
        block = slice(2 * k, 2 * k + 2)
        A_k = A[block, block]
        B_k = BG[block, k : k + 1]
        subsystems.append(
            SubsystemAnalysis(
                name=name,
                A=_frozen(A_k),
                B=_frozen(B_k),
                controllability=_controllability(A_k, B_k),
                observability_position=_observability(A_k, np.array([[1.0, 0.0]])),
                observability_velocity=_observability(A_k, np.array([[0.0, 1.0]])),
            )
        )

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
        subsystems=(subsystems[0], subsystems[1], subsystems[2]),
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


# ============================================================================ voltage inputs
# Issue 9.7, the thesis's open question (end of section 3.6): controllability and
# observability of the whole system with the nine element voltages as inputs instead of three
# ideal forces.  Two views:
#
# * the hybrid model (36 states of d77.m) linearised about in-contact operating points taken
#   from a simulated trajectory, mode frozen, the nine voltages as inputs;
# * the per-cycle map from the drive settings of one cycle to the change of the pose over that
#   cycle, from rest, by finite differences of full-model runs.

#: Names of the nine voltage inputs, ``e_ji`` of element ``i`` of actuator ``j``.
VOLTAGE_INPUTS = tuple(f"e{j + 1}{i + 1}" for j in range(3) for i in range(3))

_N36 = StateLayout(3).n_physical
_LAYOUT = StateLayout(3)  # the voltage analysis is of d77.m's three-actuator model
_POSE = slice(33, 36)
_VELOCITY = slice(0, 3)


def _state_groups() -> dict[str, list[int]]:
    return {
        "stage velocity": [0, 1, 2],
        "normal force Fcz": [3, 4, 5],
        "element velocity": list(range(6, 15)),
        "element force Fcm": list(range(15, 24)),
        "element elongation z": list(range(24, 33)),
        "stage pose": [33, 34, 35],
    }


@dataclass(frozen=True, eq=False)
class VoltageLinearisation:
    """The hybrid model linearised about one state, contact mode frozen, voltages as inputs.

    Attributes
    ----------
    time : float
        Time of the operating point [s] (the drive phase).
    mode : tuple of int
        Contact of actuators 1-3 (1 in contact, sliding; 0 free).
    state : ndarray, shape (36,)
        The operating state (layout of :mod:`frictionstage.engine.model`).
    A : ndarray, shape (36, 36)
        ``d f / d x`` [SI units of each state per state per s], central differences.
    B : ndarray, shape (36, 9)
        ``d f / d e`` [per V], central differences; rows of the element velocities only.
    scale : ndarray, shape (36,)
        Characteristic size of each state used to make the model dimensionless.
    finite_difference_discrepancy : float
        ``|A_h - A_(h/10)| / |A_h|`` in scaled units: the agreement of two step sizes.
    input_discrepancy : float
        Relative difference of ``B`` from its exact value (``N / ma`` on the element
        velocity rows, equations 25-27): the voltages enter linearly.
    slip_speed : ndarray, shape (3,)
        ``|tip velocity - stage velocity at the tip|`` of each actuator [m/s].
    params : StageParameters
        The stage.
    """

    time: float
    mode: tuple[int, int, int]
    state: np.ndarray
    A: np.ndarray
    B: np.ndarray
    scale: np.ndarray
    finite_difference_discrepancy: float
    input_discrepancy: float
    slip_speed: np.ndarray
    params: StageParameters


def _coefficients_with_offset(coeffs, delta: np.ndarray):
    from frictionstage.drive import DriveCoefficients

    return DriveCoefficients(
        coeffs.sin_amplitude,
        coeffs.cos_amplitude,
        coeffs.offset + delta,
        coeffs.angular_frequency,
    )


def _slip_speeds(params: StageParameters, x: np.ndarray) -> np.ndarray:
    from frictionstage.kinematics import thesis_jacobian

    jac = thesis_jacobian(params.element_positions(), params.tip_length)
    pos = params.actuator_positions()
    lay = _LAYOUT
    out = np.empty(3)
    for j in range(3):
        a, b = pos[j]
        va = jac @ x[lay.element_slice("v", j)]
        out[j] = math.hypot(
            va[0] - (x[lay.vx] - b * x[lay.omega]), va[1] - (x[lay.vy] + a * x[lay.omega])
        )
    return out


def _physical_scales(params: StageParameters, amplitude: float, frequency: float) -> np.ndarray:
    """Characteristic sizes from the drive (as the integrator's tolerances use them)."""
    z = max(params.transformer_modulus * amplitude * params.element_compliance, params.gap)
    v = 2 * math.pi * frequency * z
    lay = _LAYOUT
    scale = np.empty(_N36)
    scale[lay.vx] = scale[lay.vy] = 1e-3 * v
    scale[lay.omega] = 1e-3 * v / params.actuator_radius
    scale[lay.fcz : lay.fcz + 3] = params.contact_stiffness * z
    scale[lay.element_slice("v")] = v
    scale[lay.element_slice("fcm")] = z / params.element_compliance
    scale[lay.element_slice("z")] = z
    scale[lay.x] = scale[lay.y] = 1e-3 * z
    scale[lay.theta] = 1e-3 * z / params.actuator_radius
    return scale


def linearise_voltages(
    params: StageParameters,
    drive: Any,
    time: float,
    state: Any,
    mode: Sequence[int],
    *,
    scale: Any = None,
    relative_step: float = 1e-6,
) -> VoltageLinearisation:
    """Linearise the 36-state hybrid model about ``state`` with the nine voltages as inputs.

    ``A = d f / d x`` and ``B = d f / d e`` by central differences of
    :func:`frictionstage.engine.model.rhs_reference` with the contact mode frozen; each state is
    stepped by ``relative_step`` times its characteristic size, each voltage by
    ``relative_step`` times the drive amplitude.  ``A`` is computed again with a step ten
    times smaller, and the difference is reported.

    Parameters
    ----------
    params : StageParameters
        The stage.
    drive : DriveSignal
        The drive whose voltages at ``time`` are the operating input.
    time : float
        Time of the operating point [s].
    state : array_like, shape (36,)
        The operating state.
    mode : sequence of 3 int
        Contact of actuators 1-3 (nonzero: in contact).
    scale : array_like, shape (36,), optional
        Characteristic state sizes (default: from the drive amplitude and frequency).
    relative_step : float
        Finite-difference step relative to each characteristic size [-].

    Returns
    -------
    VoltageLinearisation
    """
    from frictionstage.drive import DriveSignal
    from frictionstage.engine.model import rhs_reference

    params = _check_params(params)
    if not isinstance(drive, DriveSignal):
        raise ParameterError(f"drive: expected a DriveSignal, got {type(drive).__name__}")
    x0 = np.asarray(state, dtype=float).reshape(-1)[:_N36]
    if x0.size != _N36 or not np.all(np.isfinite(x0)):
        raise ParameterError("state: expected 36 finite numbers (the states of d77.m)")
    mode_arr = np.array([1 if m else 0 for m in mode], dtype=np.int64)
    if mode_arr.size != 3:
        raise ParameterError(f"mode: expected three contact flags, got {len(mode_arr)}")
    coeffs = drive.coefficients(params)
    amplitude = float(np.max(np.abs(coeffs.sin_amplitude) + np.abs(coeffs.cos_amplitude)))
    amplitude = max(amplitude, 1.0)
    frequency = float(np.max(coeffs.angular_frequency)) / (2 * math.pi)
    if scale is None:
        scale = _physical_scales(params, amplitude, frequency)
    scale = np.asarray(scale, dtype=float)

    def f(x: np.ndarray, c=coeffs) -> np.ndarray:
        return rhs_reference(time, x, params, c, mode_arr)

    def jacobian(step: float) -> np.ndarray:
        A = np.empty((_N36, _N36))
        for k in range(_N36):
            h = step * scale[k]
            dx = np.zeros(_N36)
            dx[k] = h
            A[:, k] = (f(x0 + dx) - f(x0 - dx)) / (2 * h)
        return A

    A = jacobian(relative_step)
    A_fine = jacobian(relative_step / 10)
    Sinv = 1.0 / scale
    A_hat = Sinv[:, None] * A * scale[None, :]
    A_fine_hat = Sinv[:, None] * A_fine * scale[None, :]
    discrepancy = float(np.linalg.norm(A_hat - A_fine_hat) / max(np.linalg.norm(A_hat), 1e-300))

    B = np.empty((_N36, 9))
    h_e = relative_step * amplitude
    for k in range(9):
        delta = np.zeros((3, 3))
        delta[k // 3, k % 3] = h_e
        B[:, k] = (
            f(x0, _coefficients_with_offset(coeffs, delta))
            - f(x0, _coefficients_with_offset(coeffs, -delta))
        ) / (2 * h_e)
    exact = np.zeros((_N36, 9))
    exact[_LAYOUT.element_slice("v"), :] = (
        np.eye(9) * params.transformer_modulus / params.element_mass
    )
    input_discrepancy = float(np.linalg.norm(B - exact) / np.linalg.norm(exact))
    return VoltageLinearisation(
        time=float(time),
        mode=(int(mode_arr[0]), int(mode_arr[1]), int(mode_arr[2])),
        state=_frozen(x0),
        A=_frozen(A),
        B=_frozen(B),
        scale=_frozen(scale),
        finite_difference_discrepancy=discrepancy,
        input_discrepancy=input_discrepancy,
        slip_speed=_frozen(_slip_speeds(params, x0)),
        params=params,
    )


def _orth(M: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    if M.size == 0:
        return M.reshape(M.shape[0], 0), np.zeros(0)
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    keep = s > tol
    return U[:, keep], s


def _krylov_subspace(A: np.ndarray, B: np.ndarray, rtol: float = 1e-9) -> tuple[np.ndarray, list]:
    """Orthonormal basis of the controllable subspace ``span[B, AB, A^2 B, ...]``.

    Block Arnoldi with re-orthogonalisation (the staircase idea): never forms the powers of
    ``A``, so it stays reliable where ``control.ctrb`` of 36 states does not.  Returns the basis
    and, per step, the singular values of the new directions before truncation.
    """
    n = A.shape[0]
    norm_a = max(float(np.linalg.norm(A, 2)), 1e-300)
    B = B / max(float(np.linalg.norm(B, 2)), 1e-300)
    V, s = _orth(B, rtol)
    history = [s]
    block = V
    while V.shape[1] < n and block.shape[1] > 0:
        W = A @ block / norm_a
        for _ in range(2):  # twice is enough (Kahan)
            W = W - V @ (V.T @ W)
        block, s = _orth(W, rtol)
        history.append(s)
        V = np.hstack([V, block])
    return V, history


def _pbh(A: np.ndarray, B: np.ndarray, rtol: float = 1e-9) -> list[tuple[complex, int, float]]:
    """For each distinct eigenvalue: ``(lambda, rank deficiency of [A - lambda I, B], margin)``.

    The margin is the smallest singular value of ``[A - lambda I, B]`` over ``|[A, B]|``: how
    close the mode is to uncontrollable.
    """
    n = A.shape[0]
    B = B / max(float(np.linalg.norm(B, 2)), 1e-300)
    scale = max(float(np.linalg.norm(np.hstack([A, B]), 2)), 1e-300)
    eigs = np.linalg.eigvals(A)
    tol = 1e-7 * max(1.0, float(np.max(np.abs(eigs))))
    groups: list[list[complex]] = []
    for lam in eigs:
        for g in groups:
            if abs(lam - g[0]) <= tol:
                g.append(lam)
                break
        else:
            groups.append([lam])
    out = []
    for g in groups:
        lam = complex(np.mean(g))
        s = np.linalg.svd(np.hstack([A - lam * np.eye(n), B]), compute_uv=False) / scale
        deficiency = int(np.sum(s[:n] <= rtol)) + max(0, n - s.size)
        out.append((lam, deficiency, float(s[min(n, s.size) - 1])))
    return out


@dataclass(frozen=True, eq=False)
class OutputAuthority:
    """How well the voltages reach an output (pose or velocity) at one operating point.

    Attributes
    ----------
    output : str
        ``"pose"`` (x_s, y_s, theta) or ``"velocity"`` (vx, vy, omega).
    rank : int
        Rank of the output controllability matrix ``C [B, AB, ...]`` (0-3): 3 means every
        output direction can be steered.
    singular_values : ndarray
        Its singular values, scaled (x and y by the pose scale, theta times the actuator
        radius), largest first.
    condition_number : float
        Their ratio (``inf`` when rank-deficient).
    relative_degree : int
        Smallest ``k`` with ``C A^k B != 0``: the voltages act on the output through ``k + 1``
        integrations.
    instantaneous_rank : int
        Rank of ``C A^k B`` at that ``k``: the output directions the voltages act on directly.
    instantaneous_singular_values : ndarray
        Its singular values (scaled).
    weakest_direction : ndarray, shape (3,)
        Unit output direction (scaled components) that the voltages reach worst within the
        horizon: the eigenvector of the smallest eigenvalue of ``C W(T) C^T``.
    gramian_singular_values : ndarray, shape (3,)
        Square roots of the eigenvalues of ``C W(T) C^T``, ``W(T)`` the controllability
        Gramian over the horizon (scaled units): the output reached per unit RMS input.
    gramian_condition_number : float
        Their ratio: how much more input the weakest output direction needs than the
        strongest, within the horizon.
    """

    output: str
    rank: int
    singular_values: np.ndarray
    condition_number: float
    relative_degree: int
    instantaneous_rank: int
    instantaneous_singular_values: np.ndarray
    weakest_direction: np.ndarray
    gramian_singular_values: np.ndarray
    gramian_condition_number: float


@dataclass(frozen=True, eq=False)
class OperatingPointAnalysis:
    """Controllability and observability of the linearised hybrid model at one point.

    Attributes
    ----------
    label : str
        What the point is (e.g. ``"all three in contact, sliding"``).
    linearisation : VoltageLinearisation
        The matrices.
    controllable_dimension : int
        Dimension of the controllable subspace (block Arnoldi), of 36.
    pbh_uncontrollable : int
        Uncontrollable directions counted by the PBH test (sum of the rank deficiencies).
    ctrb_rank : int
        ``numpy.linalg.matrix_rank(control.ctrb(A, B))`` of the scaled model, for comparison;
        unreliable at 36 states (powers up to ``A^35``).
    uncontrollable_modes : tuple of complex
        Eigenvalues [1/s] that fail the PBH test.
    weakest_mode : tuple of (complex, float)
        The controllable eigenvalue [1/s] closest to failing PBH and its margin.
    conserved : int
        Directions that no input and no dynamics change (``A`` and ``B`` both annihilated by
        them from the left): redundant states of the model.
    uncontrollable_groups : dict
        For each state group, how much of the uncontrollable subspace lies in it (squared
        projections summed, so the values add up to the uncontrollable dimension).
    pose : OutputAuthority
        Reach of the voltages on the pose.
    velocity : OutputAuthority
        Reach of the voltages on the stage velocity.
    observable_with_pose : int
        Dimension of the observable subspace with the pose measured.
    observable_with_velocity : int
        With the stage velocity measured.
    known_conserved : int
        How many of the model's known invariants hold here (to ``rtol``): ``Fcm - z / Cm``
        for each element (both are integrals of the element velocity in ``d77.m``), and for
        each actuator ``Fcz - kz za`` in contact or ``Fcz`` when free.  Of 12.
    unobservable_groups_pose : dict
        For each state group, how much of the subspace unobservable from the pose lies in
        it.
    extra_invariants : tuple of dict
        Invariants beyond the known 12: for each, the share (squared components, scaled
        states) of each state group in it.
    """

    label: str
    linearisation: VoltageLinearisation
    controllable_dimension: int
    pbh_uncontrollable: int
    ctrb_rank: int
    uncontrollable_modes: tuple[complex, ...]
    weakest_mode: tuple[complex, float]
    conserved: int
    uncontrollable_groups: dict
    pose: OutputAuthority
    velocity: OutputAuthority
    observable_with_pose: int
    observable_with_velocity: int
    known_conserved: int = 0
    unobservable_groups_pose: dict | None = None
    extra_invariants: tuple[dict, ...] = ()

    @property
    def order(self) -> int:
        """Number of states (36)."""
        return _N36


def _gramian(A: np.ndarray, B: np.ndarray, horizon: float) -> np.ndarray:
    """Controllability Gramian ``int_0^T e^(A t) B B^T e^(A^T t) dt`` (Van Loan's method)."""
    from scipy.linalg import expm

    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = B @ B.T
    M[n:, n:] = A.T
    F = expm(M * horizon)
    W = F[n:, n:].T @ F[:n, n:]
    return 0.5 * (W + W.T)


def _output_authority(
    name: str,
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    V: np.ndarray,
    rtol: float,
    W: np.ndarray,
) -> OutputAuthority:
    B = B / max(float(np.linalg.norm(B, 2)), 1e-300)
    norm_a = max(float(np.linalg.norm(A, 2)), 1e-300)
    s_all = np.linalg.svd(C @ V, compute_uv=False) if V.shape[1] else np.zeros(0)
    top = float(s_all[0]) if s_all.size else 0.0
    lam, vec = np.linalg.eigh(C @ W @ C.T)
    lam = np.maximum(lam[::-1], 0.0)
    vec = vec[:, ::-1]
    gram_sv = np.sqrt(lam)
    gram_cond = float(gram_sv[0] / gram_sv[-1]) if gram_sv[-1] > 0 else float("inf")
    rank = int(np.sum(s_all > rtol * max(top, 1e-300))) if top > 0 else 0
    cond = float(s_all[0] / s_all[rank - 1]) if rank == 3 else float("inf")
    # Markov parameters C A^k B (A normalised): the first that does not vanish.
    M = B.copy()
    degree, inst = -1, np.zeros(0)
    for k in range(8):
        CM = C @ M
        sv = np.linalg.svd(CM, compute_uv=False)
        if sv[0] > 1e-9 * max(top, 1e-300) * 1e-3:
            degree, inst = k, sv
            break
        M = A @ M / norm_a
    inst_rank = int(np.sum(inst > rtol * max(float(inst[0]), 1e-300))) if inst.size else 0
    weakest = vec[:, -1]
    return OutputAuthority(
        output=name,
        rank=rank,
        singular_values=_frozen(np.pad(s_all[:3], (0, max(0, 3 - s_all[:3].size)))),
        condition_number=cond,
        relative_degree=degree,
        instantaneous_rank=inst_rank,
        instantaneous_singular_values=_frozen(inst),
        weakest_direction=_frozen(weakest * np.sign(weakest[np.argmax(np.abs(weakest))])),
        gramian_singular_values=_frozen(gram_sv),
        gramian_condition_number=gram_cond,
    )


def analyze_operating_point(
    lin: VoltageLinearisation, label: str = "", *, rtol: float = 1e-9, horizon: float = 0.25
) -> OperatingPointAnalysis:
    """Ranks and conditioning of one :class:`VoltageLinearisation` (dimensionless).

    The model is made dimensionless (states by their characteristic sizes, time by the
    drive's ``1/omega``, voltages by the amplitude) before any rank is taken.

    Parameters
    ----------
    lin : VoltageLinearisation
        From :func:`linearise_voltages`.
    label : str
        What the point is, for the report.
    rtol : float
        Relative tolerance of the rank decisions [-].
    horizon : float
        Horizon of the controllability Gramian, in drive periods [-] (default a quarter,
        about as long as a contact phase lasts).

    Returns
    -------
    OperatingPointAnalysis
    """
    S = lin.scale
    # Time in units of the drive's 1/omega (the element scales are z and omega z).
    tau = lin.scale[_LAYOUT.z] / lin.scale[_LAYOUT.v]
    A = tau * (lin.A * S[None, :]) / S[:, None]
    B = tau * lin.B / S[:, None]
    V, _ = _krylov_subspace(A, B, rtol)
    dim = V.shape[1]
    pbh = _pbh(A, B, rtol)
    unc_modes = tuple(lam / tau for lam, d, _ in pbh if d > 0)
    controllable = [(lam, margin) for lam, d, margin in pbh if d == 0]
    weakest = min(controllable, key=lambda p: p[1]) if controllable else (0j, 0.0)
    weakest = (weakest[0] / tau, weakest[1])
    Bn = B / max(float(np.linalg.norm(B, 2)), 1e-300)
    ctrb_rank = int(np.linalg.matrix_rank(control.ctrb(A, Bn)))
    # Left null space of [A, B]: combinations of states that never change.
    s_left = np.linalg.svd(np.hstack([A, Bn]), compute_uv=False)
    scale_ab = max(float(s_left[0]), 1e-300)
    conserved = _N36 - int(np.sum(s_left > rtol * scale_ab))
    # Where the uncontrollable part lives.
    P_unc = np.eye(_N36) - V @ V.T
    groups = {
        name: float(np.trace(P_unc[np.ix_(idx, idx)])) for name, idx in _state_groups().items()
    }
    C_pose = np.zeros((3, _N36))
    C_pose[:, _POSE] = np.eye(3)
    C_vel = np.zeros((3, _N36))
    C_vel[:, _VELOCITY] = np.eye(3)
    W = _gramian(A, B / max(float(np.linalg.norm(B, 2)), 1e-300), 2 * math.pi * horizon)
    pose = _output_authority("pose", A, B, C_pose, V, rtol, W)
    velocity = _output_authority("velocity", A, B, C_vel, V, rtol, W)
    V_obs = _krylov_subspace(A.T, C_pose.T, rtol)[0]
    obs_pose = V_obs.shape[1]
    obs_vel = _krylov_subspace(A.T, C_vel.T, rtol)[0].shape[1]
    P_unobs = np.eye(_N36) - V_obs @ V_obs.T
    unobs_groups = {
        name: float(np.trace(P_unobs[np.ix_(idx, idx)])) for name, idx in _state_groups().items()
    }
    known = _known_invariants(lin)
    # A functional y of the state is invariant when y^T A = 0 and y^T B = 0; scaled: y S.
    K = known * S[None, :]
    K = K / np.linalg.norm(K, axis=1, keepdims=True)
    defect = np.linalg.norm(K @ np.hstack([A, Bn]), axis=1)
    known_conserved = int(np.sum(defect <= rtol * scale_ab))
    # Invariants beyond the known ones: the left null space of [A, B] less the known rows.
    U_left = np.linalg.svd(np.hstack([A, Bn]))[0]
    null = U_left[:, _N36 - conserved :] if conserved else np.zeros((_N36, 0))
    Kq = np.linalg.qr(K[defect <= rtol * scale_ab].T)[0] if known_conserved else np.zeros((_N36, 0))
    rest = null - Kq @ (Kq.T @ null)
    extra_basis, extra_sv, _ = np.linalg.svd(rest, full_matrices=False)
    extra_basis = extra_basis[:, extra_sv > 1e-6]
    extra_groups = tuple(
        {
            name: float(np.sum(extra_basis[idx, k] ** 2))
            for name, idx in _state_groups().items()
            if np.sum(extra_basis[idx, k] ** 2) > 0.02
        }
        for k in range(extra_basis.shape[1])
    )
    return OperatingPointAnalysis(
        label=label,
        linearisation=lin,
        controllable_dimension=dim,
        pbh_uncontrollable=int(sum(d for _, d, _ in pbh)),
        ctrb_rank=ctrb_rank,
        uncontrollable_modes=unc_modes,
        weakest_mode=weakest,
        conserved=conserved,
        uncontrollable_groups=groups,
        pose=pose,
        velocity=velocity,
        observable_with_pose=obs_pose,
        observable_with_velocity=obs_vel,
        known_conserved=known_conserved,
        unobservable_groups_pose=unobs_groups,
        extra_invariants=extra_groups,
    )


def _known_invariants(lin: VoltageLinearisation) -> np.ndarray:
    """The 12 invariants of ``d77.m`` as rows of functionals on the 36 states (SI)."""
    from frictionstage.kinematics import thesis_jacobian

    params = lin.params
    jac = thesis_jacobian(params.element_positions(), params.tip_length)
    lay = _LAYOUT
    rows = []
    for e in range(9):
        y = np.zeros(_N36)
        y[lay.fcm + e] = 1.0
        y[lay.z + e] = -1.0 / params.element_compliance
        rows.append(y)
    for j in range(3):
        y = np.zeros(_N36)
        y[lay.fcz + j] = 1.0
        if lin.mode[j]:
            y[lay.element_slice("z", j)] = -params.contact_stiffness * jac[2]
        rows.append(y)
    return np.array(rows)


# ---------------------------------------------------------------------------- per-cycle map
#: Parametrisations of one drive cycle for :func:`cycle_map`.
CYCLE_PARAMETRISATIONS = ("directions-amplitudes", "voltage-amplitudes")


def _ScaledElementDrive(base: Any, factors: np.ndarray, params: StageParameters) -> Any:  # noqa: N802
    """A drive whose element voltages are those of ``base`` times ``factors[j, i]``: each
    element keeps its waveform and phase; only its amplitude changes."""
    from frictionstage.drive import HarmonicDrive

    c = base.coefficients(params)
    f = np.asarray(factors, dtype=float)
    return HarmonicDrive(
        sin_amplitudes=c.sin_amplitude * f[..., None],
        cos_amplitudes=c.cos_amplitude * f[..., None],
        offsets=c.offset * f,
        frequency=tuple(c.angular_frequency / (2 * math.pi)),
    )


@dataclass(frozen=True, eq=False)
class CycleMapAnalysis:
    """Jacobian of the per-cycle pose change with respect to the drive settings of a cycle.

    Attributes
    ----------
    parametrisation : str
        ``"directions-amplitudes"`` (``theta_j`` [rad] and ``A_j`` [V] of each actuator) or
        ``"voltage-amplitudes"`` (a factor on each of the nine element voltages [-]).
    inputs : tuple of str
        Names of the inputs.
    nominal_step : ndarray, shape (3,)
        Pose change over the cycle at the nominal drive ``(dx [m], dy [m], dtheta [rad])``.
    jacobian : ndarray, shape (3, p)
        ``d (dx, dy, dtheta) / d input`` in SI per input unit.
    scaled_jacobian : ndarray, shape (3, p)
        Rows ``dx``, ``dy``, ``r_a dtheta`` [m]; columns per radian of direction or per unit
        relative change of an amplitude.
    singular_values : ndarray, shape (3,)
        Of the scaled Jacobian [m].
    rank : int
        Numerical rank (singular values above ``1e-6`` of the largest, well above the
        finite-difference error).
    condition_number : float
        Largest over smallest singular value (``inf`` if rank < 3).
    weakest_direction : ndarray, shape (3,)
        Unit pose change ``(dx, dy, r_a dtheta)`` that the settings move least.
    finite_difference_discrepancy : float
        Relative difference of the Jacobians at two step sizes (ten times apart).
    """

    parametrisation: str
    inputs: tuple[str, ...]
    nominal_step: np.ndarray
    jacobian: np.ndarray
    scaled_jacobian: np.ndarray
    singular_values: np.ndarray
    rank: int
    condition_number: float
    weakest_direction: np.ndarray
    finite_difference_discrepancy: float


def _cycle_step(params: StageParameters, drive: Any, rtol: float) -> np.ndarray:
    """Pose change over one drive period from rest [m, m, rad]."""
    from frictionstage.simulate import SimulationOptions, simulate

    period = drive.period
    ds = simulate(
        params,
        drive,
        period,
        options=SimulationOptions(rtol=rtol, sample_interval=period),
        keep_samples=False,
    )
    return np.array(ds.final_state.values[_POSE], dtype=float)


def cycle_map(
    params: StageParameters,
    drive: Any,
    parametrisation: str = "directions-amplitudes",
    *,
    relative_step: float = 1e-2,
    rtol: float = 1e-11,
) -> CycleMapAnalysis:
    """Rank and conditioning of the per-cycle map from drive settings to pose change.

    The map sends the settings of one drive cycle to the change of the pose over that cycle,
    starting from rest, computed with the full hybrid model
    (:func:`frictionstage.simulate.simulate` over one period).  Its Jacobian is taken by
    central differences, at ``relative_step`` and at a step ten times smaller.

    Parameters
    ----------
    params : StageParameters
        The stage.
    drive : EllipticalDrive
        The nominal drive.
    parametrisation : str
        One of :data:`CYCLE_PARAMETRISATIONS`: per actuator direction and amplitude (6
        inputs), or the nine element-voltage amplitudes as factors on the nominal ones.
    relative_step : float
        Step: a fraction of a radian for directions, a relative change for amplitudes [-].
    rtol : float
        Integrator tolerance of the runs [-].

    Returns
    -------
    CycleMapAnalysis
    """
    import dataclasses

    from frictionstage.drive import EllipticalDrive

    params = _check_params(params)
    if not isinstance(drive, EllipticalDrive):
        raise ParameterError(f"drive: expected an EllipticalDrive, got {type(drive).__name__}")
    if parametrisation not in CYCLE_PARAMETRISATIONS:
        raise ParameterError(
            f"parametrisation: expected one of {', '.join(CYCLE_PARAMETRISATIONS)}, got "
            f"{parametrisation!r}"
        )
    nominal = _cycle_step(params, drive, rtol)
    dirs = np.array(drive.directions_deg, dtype=float)
    amps = np.array(drive.amplitudes, dtype=float)

    if parametrisation == "directions-amplitudes":
        inputs = tuple(f"theta{j + 1}" for j in range(3)) + tuple(f"A{j + 1}" for j in range(3))
        # Columns per radian of direction and per unit relative amplitude change.
        units = np.concatenate([np.ones(3), amps])

        def run(k: int, h: float) -> np.ndarray:
            d, a = dirs.copy(), amps.copy()
            if k < 3:
                d[k] += math.degrees(h)
            else:
                a[k - 3] *= 1.0 + h
            return _cycle_step(
                params,
                dataclasses.replace(drive, directions_deg=tuple(d), amplitude=tuple(a)),
                rtol,
            )

    else:
        inputs = VOLTAGE_INPUTS
        units = np.ones(9)

        def run(k: int, h: float) -> np.ndarray:
            factors = np.ones((3, 3))
            factors[k // 3, k % 3] += h
            return _cycle_step(params, _ScaledElementDrive(drive, factors, params), rtol)

    def jacobian(h: float) -> np.ndarray:
        return np.column_stack([(run(k, h) - run(k, -h)) / (2 * h) for k in range(len(inputs))])

    scaled = jacobian(relative_step)
    scaled_fine = jacobian(relative_step / 10)
    out_scale = np.array([1.0, 1.0, params.actuator_radius])
    scaled = scaled * out_scale[:, None]
    scaled_fine = scaled_fine * out_scale[:, None]
    discrepancy = float(
        np.linalg.norm(scaled - scaled_fine) / max(np.linalg.norm(scaled_fine), 1e-300)
    )
    U, sv, _ = np.linalg.svd(scaled_fine)
    top = float(sv[0]) if sv.size else 0.0
    rank = int(np.sum(sv > 1e-6 * top)) if top > 0 else 0
    cond = float(sv[0] / sv[2]) if rank == 3 else float("inf")
    weakest = U[:, 2]
    weakest = weakest * np.sign(weakest[np.argmax(np.abs(weakest))])
    jac = scaled_fine / out_scale[:, None] / units[None, :]
    return CycleMapAnalysis(
        parametrisation=parametrisation,
        inputs=inputs,
        nominal_step=_frozen(nominal),
        jacobian=_frozen(jac),
        scaled_jacobian=_frozen(scaled_fine),
        singular_values=_frozen(sv),
        rank=rank,
        condition_number=cond,
        weakest_direction=_frozen(weakest),
        finite_difference_discrepancy=discrepancy,
    )


# ---------------------------------------------------------------------------- the whole study
@dataclass(frozen=True, eq=False)
class VoltageAnalysis:
    """Controllability and observability with the nine voltages as inputs (issue 9.7).

    Attributes
    ----------
    drive : EllipticalDrive
        The nominal drive.
    operating_points : tuple of OperatingPointAnalysis
        The linearised hybrid model at points of a simulated trajectory: free flight, all
        tips in contact, and (from a drive with staggered phases) pairs and single tips.
    cycle_maps : tuple of CycleMapAnalysis
        The per-cycle map at the nominal drive, in both parametrisations.
    below_threshold : CycleMapAnalysis or None
        The per-cycle map at half the threshold amplitude (the tips never reach the stage).
    horizon : float
        Horizon of the Gramians [drive periods].
    """

    drive: Any
    operating_points: tuple[OperatingPointAnalysis, ...]
    cycle_maps: tuple[CycleMapAnalysis, ...]
    below_threshold: CycleMapAnalysis | None
    horizon: float


def _pattern_label(pattern: tuple[int, ...]) -> str:
    on = [j + 1 for j, m in enumerate(pattern) if m]
    if not on:
        return "free flight (no tip in contact)"
    if len(on) == 3:
        return "all three tips in contact, sliding"
    if len(on) == 2:
        return f"tips {on[0]} and {on[1]} in contact, sliding"
    return f"tip {on[0]} alone in contact, sliding"


def _pick_points(params: StageParameters, drive: Any, periods: float = 2.0) -> dict:
    """One state per contact pattern from the last simulated period, away from switches and
    from zero slip (where the thesis friction law is not differentiable)."""
    from frictionstage.simulate import SimulationOptions, simulate

    period = drive.period
    ds = simulate(
        params,
        drive,
        periods * period,
        options=SimulationOptions(rtol=1e-10, sample_interval=period / 400),
    )
    t = ds.time.values
    X = ds.states.values
    contact = ds.contact.values
    runs: dict[tuple[int, ...], list[list[int]]] = {}
    for k in range(len(t)):
        if t[k] < (periods - 1) * period:
            continue
        pat = tuple(int(v != 0) for v in contact[k])
        if 2 in contact[k]:
            continue
        bucket = runs.setdefault(pat, [])
        if bucket and bucket[-1][-1] == k - 1:
            bucket[-1].append(k)
        else:
            bucket.append([k])
    chosen = {}
    for pat, segments in runs.items():
        candidates = [k for seg in segments for k in seg[3:-3]] or [
            k for seg in segments for k in seg
        ]

        def score(k: int, pat: tuple[int, ...] = pat) -> float:
            slip = _slip_speeds(params, X[k])
            on = [j for j in range(3) if pat[j]]
            return float(min(slip[on])) if on else 1.0

        best = max(candidates, key=score)
        chosen[pat] = (float(t[best]), X[best].copy())
    return chosen


def analyze_voltages(
    params: StageParameters | None = None,
    drive: Any = None,
    *,
    horizon: float = 0.25,
    subsets: bool = True,
    cycle_maps: bool = True,
) -> VoltageAnalysis:
    """Controllability and observability of the whole stage with the nine voltages as inputs.

    The thesis leaves this open at the end of section 3.6.  Here it is answered two ways:

    1. the 36-state hybrid model is linearised (:func:`linearise_voltages`) about states of a
       simulated trajectory, one per contact pattern (free flight; all tips in contact; and,
       from the same drive with phases 0, 120, 240 deg, pairs and single tips), and the
       controllable and observable subspaces, the reach on the pose and the velocity and the
       PBH test are computed (:func:`analyze_operating_point`);
    2. the per-cycle map from the drive settings of a cycle to the pose change over it, from
       rest, is differentiated through full-model runs (:func:`cycle_map`), with the
       directions and amplitudes and with the nine element-voltage amplitudes as inputs, and
       once below the threshold amplitude.

    Parameters
    ----------
    params : StageParameters, optional
        The stage (default: the thesis preset).
    drive : EllipticalDrive, optional
        The nominal drive (default: the thesis's combined case, directions 75, 135, 15 deg).
    horizon : float
        Horizon of the Gramians [drive periods].
    subsets : bool
        Also analyse one and two tips in contact (a second, staggered-phase trajectory).
    cycle_maps : bool
        Compute the per-cycle maps (some 70 one-period runs, about a second).

    Returns
    -------
    VoltageAnalysis
        Format it with :func:`format_voltage_analysis`.
    """
    import dataclasses

    from frictionstage.control.drivemap import threshold_amplitude
    from frictionstage.drive import EllipticalDrive

    params = StageParameters.preset("thesis") if params is None else _check_params(params)
    if drive is None:
        drive = EllipticalDrive((75.0, 135.0, 15.0))
    if not isinstance(drive, EllipticalDrive):
        raise ParameterError(f"drive: expected an EllipticalDrive, got {type(drive).__name__}")
    h = float(horizon)
    if not (math.isfinite(h) and h > 0):
        raise ParameterError(f"horizon: must be a positive number of drive periods, got {horizon}")

    points = dict(_pick_points(params, drive))
    if subsets:
        staggered = dataclasses.replace(drive, phase_deg=(0.0, 120.0, 240.0))
        for pat, point in _pick_points(params, staggered).items():
            if sum(pat) in (1, 2):
                points.setdefault(pat, (*point, staggered))
    order = sorted(points, key=lambda p: (-sum(p) if sum(p) else -10, p))
    analyses = []
    for pat in order:
        time, state, *which = points[pat]
        source = which[0] if which else drive
        lin = linearise_voltages(params, source, time, state, pat)
        analyses.append(analyze_operating_point(lin, _pattern_label(pat), horizon=h))

    maps: tuple[CycleMapAnalysis, ...] = ()
    below = None
    if cycle_maps:
        maps = tuple(cycle_map(params, drive, p) for p in CYCLE_PARAMETRISATIONS)
        frequency = min(drive.frequencies)
        weak = dataclasses.replace(drive, amplitude=0.5 * threshold_amplitude(params, frequency))
        below = cycle_map(params, weak)
    return VoltageAnalysis(drive, tuple(analyses), maps, below, h)


def _fmt_dir(v: np.ndarray) -> str:
    return f"({v[0]:+.2f} x, {v[1]:+.2f} y, {v[2]:+.2f} r_a theta)"


def _fmt_groups(groups: dict, total: float) -> str:
    parts = [f"{name} {value:.1f}" for name, value in groups.items() if value > 0.05]
    return ", ".join(parts) if parts and total > 0.5 else "none"


def format_voltage_analysis(result: VoltageAnalysis) -> str:
    """A readable report of :func:`analyze_voltages`: the numbers and what they mean.

    Parameters
    ----------
    result : VoltageAnalysis
        The analysis.

    Returns
    -------
    str
        The report (no trailing newline).
    """
    if not isinstance(result, VoltageAnalysis):
        raise ParameterError(f"result: expected VoltageAnalysis, got {type(result).__name__}")
    d = result.drive
    pts = result.operating_points
    lines = [
        "Voltage-input controllability and observability (thesis section 3.6, left open there)",
        f"  drive: directions {', '.join(f'{a:g}' for a in d.directions_deg)} deg, amplitude "
        f"{', '.join(f'{a:g}' for a in d.amplitudes)} V, {min(d.frequencies):g} Hz",
        "",
        "1. The hybrid model (36 states of d77.m) linearised about in-contact states of a",
        "   simulated trajectory, contact mode frozen, inputs the nine element voltages e_ji.",
        "   Dimensionless: states by their characteristic sizes, time by 1/omega, voltages by",
        "   the amplitude; ranks by an orthogonal Krylov basis (block Arnoldi) and PBH.",
    ]
    if pts:
        fd = max(p.linearisation.finite_difference_discrepancy for p in pts)
        bd = max(p.linearisation.input_discrepancy for p in pts)
        lines.append(
            f"   Finite differences: two step sizes agree to {fd:.1e}; dF/de matches its exact "
            f"value N/ma to {bd:.1e}."
        )
    lines.append("")
    header = (
        f"   {'operating point':<38}{'t [ms]':>8}{'slip':>8}{'ctrl':>6}{'PBH':>5}{'ctrb':>6}"
        f"{'pose':>6}{'direct':>8}{'Gram. cond':>11}{'obs(pose)':>10}{'obs(vel)':>9}"
    )
    lines.append(header)
    for p in pts:
        lin = p.linearisation
        on = [j for j in range(3) if lin.mode[j]]
        slip = f"{min(lin.slip_speed[on]):.3f}" if on else "-"
        direct = (
            f"{p.pose.instantaneous_rank}@{p.pose.relative_degree + 1}"
            if p.pose.relative_degree >= 0
            else "0"
        )
        lines.append(
            f"   {p.label:<38}{1e3 * lin.time:>8.3f}{slip:>8}{p.controllable_dimension:>6}"
            f"{p.pbh_uncontrollable:>5}{p.ctrb_rank:>6}{p.pose.rank:>6}{direct:>8}"
            f"{p.pose.gramian_condition_number:>11.3g}{p.observable_with_pose:>10}"
            f"{p.observable_with_velocity:>9}"
        )
    lines += [
        "   (slip: smallest slip speed of the tips in contact [m/s]; ctrl: dimension of the",
        "   controllable subspace of 36; PBH: uncontrollable directions by the PBH test; ctrb:",
        "   rank of python-control's ctrb of the same scaled model; pose: rank of the pose",
        "   reachable; direct: rank of C A^k B, the pose directions the voltages act on through",
        "   the fewest integrations (@ how many); Gram. cond: condition number of the pose",
        f"   Gramian over {result.horizon:g} drive period; obs: observable subspace with the",
        "   pose or the stage velocity measured)",
        "",
        "   What it means:",
    ]
    lines += [f"   - {s}" for s in _operating_point_findings(pts)]
    if result.cycle_maps:
        lines += [
            "",
            "2. The per-cycle map: drive settings of one cycle -> pose change over it, from rest,",
            "   full hybrid model; Jacobian by central differences (pose as dx, dy, r_a dtheta).",
        ]
        for m in result.cycle_maps:
            what = (
                "directions [rad] and relative amplitudes of the 3 actuators"
                if m.parametrisation == "directions-amplitudes"
                else "relative amplitudes of the 9 element voltages"
            )
            lines.append(
                f"   {what}: rank {m.rank}, singular values "
                + ", ".join(f"{v:.3g}" for v in m.singular_values)
                + f" m, condition number {m.condition_number:.3g}; weakest pose change "
                f"{_fmt_dir(m.weakest_direction)}; step sizes agree to "
                f"{m.finite_difference_discrepancy:.1e}"
            )
        if result.below_threshold is not None:
            b = result.below_threshold
            lines.append(
                f"   at half the threshold amplitude (the tips never reach the stage): rank "
                f"{b.rank}, largest singular value {b.singular_values[0]:.3g} m"
            )
        lines += ["", "   What it means:"]
        lines += [f"   - {s}" for s in _cycle_findings(result)]
    design = _design_findings(result)
    if design:
        lines += ["", "For the design:"]
        lines += [f"  - {s}" for s in design]
    return "\n".join(lines)


def _design_findings(result: VoltageAnalysis) -> list[str]:
    out = []
    by_count: dict[int, list[float]] = {}
    for p in result.operating_points:
        n_on = sum(p.linearisation.mode)
        if n_on:
            by_count.setdefault(n_on, []).append(p.pose.gramian_condition_number)
    if len(by_count) > 1:
        parts = [
            f"{n} tip{'s' if n > 1 else ''} {min(v):.3g}"
            + (f"-{max(v):.3g}" if max(v) > min(v) * 1.01 else "")
            for n, v in sorted(by_count.items(), reverse=True)
        ]
        out.append(
            "Conditioning of the pose reach falls with fewer tips in contact (Gramian "
            "condition numbers: " + ", ".join(parts) + "), and one tip alone acts on only two "
            "pose directions directly: at the points analysed, drives that keep two or three tips "
            "in contact together (the thesis's in-phase drive) are better conditioned than "
            "staggered ones."
        )
    weakest = [
        p.pose.weakest_direction for p in result.operating_points if any(p.linearisation.mode)
    ] + [m.weakest_direction for m in result.cycle_maps if m.rank == 3]
    if weakest and all(int(np.argmax(np.abs(w))) == 2 for w in weakest):
        out.append(
            "Rotation is the largest component of every weakest direction found, in the "
            "linearised model and in the per-cycle map alike."
        )
    if any(not any(p.linearisation.mode) for p in result.operating_points) or (
        result.below_threshold is not None and result.below_threshold.rank == 0
    ):
        out.append(
            "The voltages reach the stage only while a tip touches it, and a pose sensor sees "
            "nothing of the actuators in free flight: a voltage-level controller can act only "
            "during contact, which the per-cycle map (one decision per drive cycle) matches."
        )
    out.append(
        "Limits: the continuous analysis freezes the contact mode at single states (a local, "
        "frozen-time statement about a periodic hybrid system); the per-cycle map starts from "
        "rest. Neither is a proof of controllability of the hybrid system over many cycles."
    )
    return out


def _operating_point_findings(pts: tuple[OperatingPointAnalysis, ...]) -> list[str]:
    out = []
    free = [p for p in pts if not any(p.linearisation.mode)]
    contact = [p for p in pts if any(p.linearisation.mode)]
    for p in free:
        out.append(
            f"In free flight the stage is uncontrollable from the voltages: pose and velocity "
            f"rank {p.pose.rank} and {p.velocity.rank}; only {p.controllable_dimension} element "
            f"states respond (two per element: Fcm and z move together). A pose sensor then "
            f"observes only {p.observable_with_pose} states (the stage's own), nothing of the "
            f"actuators."
        )
    for p in contact:
        unc = p.order - p.controllable_dimension
        explained = min(p.known_conserved, unc)
        text = (
            f"{p.label[0].upper()}{p.label[1:]}: {p.controllable_dimension} of 36 states "
            f"controllable; the {unc} others are invariants (PBH finds them all at lambda = "
            f"0), {explained} of them the model's known ones (Fcm - z/Cm per element, "
            f"Fcz - kz za per tip)"
        )
        for groups in p.extra_invariants:
            share = ", ".join(
                f"{name} {100 * v:.0f}%" for name, v in sorted(groups.items(), key=lambda g: -g[1])
            )
            text += f", plus one more tying together {share}"
        text += ". "
        if p.pose.rank == 3:
            text += (
                f"The pose is output-controllable; the voltages act on "
                f"{p.pose.instantaneous_rank} pose direction(s) directly (through "
                f"{p.pose.relative_degree + 1} integrations)"
            )
            if p.pose.instantaneous_rank < 3:
                text += (
                    ", the others only through the dynamics (a single point force cannot make "
                    "an independent torque)"
                )
            text += (
                f"; within the horizon the weakest pose direction "
                f"{_fmt_dir(p.pose.weakest_direction)} is reached "
                f"{p.pose.gramian_condition_number:.3g} times less than the strongest."
            )
        else:
            text += f"Only {p.pose.rank} pose direction(s) can be steered."
        out.append(text)
    if contact:
        ctrb = sorted({p.ctrb_rank for p in contact})
        dims = sorted({p.controllable_dimension for p in contact})
        if ctrb != dims:
            out.append(
                f"python-control's ctrb gives rank {', '.join(map(str, ctrb))} where the "
                f"orthogonal basis and PBH agree on {', '.join(map(str, dims))}: at 36 states "
                f"the powers A^k B span too many orders of magnitude; do not trust ctrb on the "
                f"full model."
            )
        all3 = [p for p in contact if all(p.linearisation.mode)]
        for p in all3:
            lost = _fmt_groups(p.unobservable_groups_pose or {}, 36 - p.observable_with_pose)
            text = (
                f"Observability with all tips in contact: a pose sensor observes "
                f"{p.observable_with_pose} of 36 states (unobservable: {lost}); a velocity "
                f"sensor {p.observable_with_velocity} (it cannot see the pose, as in the force "
                f"model)."
            )
            groups = p.unobservable_groups_pose or {}
            if groups.get("element elongation z", 0) > 0.95 * (36 - p.observable_with_pose) > 0:
                text += (
                    " The elongations z enter the frozen-mode dynamics nowhere (Fcm carries the "
                    "element spring force; z only decides the contact switches), so their "
                    "invisibility belongs to the linearisation: in the hybrid system the switch "
                    "times reveal them."
                )
            out.append(text)
        single = [p for p in contact if sum(p.linearisation.mode) == 1]
        if single:
            out.append(
                f"With a single tip in contact a pose sensor observes "
                f"{min(p.observable_with_pose for p in single)} states: the lifted actuators' "
                f"states are invisible until their tips touch again."
            )
    return out


def _cycle_findings(result: VoltageAnalysis) -> list[str]:
    out = []
    names = {
        "directions-amplitudes": "3 directions and 3 amplitudes",
        "voltage-amplitudes": "9 element-voltage amplitudes",
    }
    for m in result.cycle_maps:
        what = names[m.parametrisation]
        if m.rank == 3:
            main = ["x", "y", "rotation"][int(np.argmax(np.abs(m.weakest_direction)))]
            out.append(
                f"With the {what} as per-cycle inputs every pose change can be commanded "
                f"(rank 3), with a condition number of {m.condition_number:.3g}: the weakest "
                f"direction, mostly {main}, needs that many times the setting change of the "
                f"strongest; {len(m.inputs) - 3} settings are redundant for positioning."
            )
        else:
            out.append(f"With the {what} the map has rank {m.rank}: not every pose change.")
        if m.finite_difference_discrepancy > 1e-3:
            out.append(
                f"The map of the {what} is reproducible only to about "
                f"{m.finite_difference_discrepancy:.0e}: central differences at two step sizes "
                f"differ by that much and the gap does not close as the steps shrink, so the "
                f"map is rough at that level (the cause was not isolated; a tighter integrator "
                f"tolerance does not change it). Its singular values, rank and conditioning are "
                f"good to about that level, not better."
            )
    if len(result.cycle_maps) == 2 and all(m.rank == 3 for m in result.cycle_maps):
        a, b = result.cycle_maps
        out.append(
            f"Per-element voltage control adds no pose authority over the per-actuator "
            f"settings: both reach all three pose directions, with condition numbers "
            f"{a.condition_number:.3g} and {b.condition_number:.3g}."
        )
    b = result.below_threshold
    if b is not None:
        out.append(
            f"Below the threshold amplitude the map is exactly zero (rank {b.rank}): no contact, "
            f"no control; per-cycle control must keep the amplitude above it."
        )
    return out
