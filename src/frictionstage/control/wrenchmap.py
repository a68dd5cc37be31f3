"""The stage driven by ideal forces (thesis section 3.6): wrench map, state matrices, allocation.

With the actuators taken as ideal force sources, the stage obeys equations 67-69::

    Ms x_s'' + bs x_s'         = fx1 + ... + fxN
    Ms y_s'' + bs y_s'         = fy1 + ... + fyN
    I  theta'' + b_theta theta' = Tz

with the torque about the centre of mass (equations 70-71)
``Tz = sum_j d_j fx_j + d_(j+N) fy_j``, ``d_j = -(b_j - y_s)``, ``d_(j+N) = a_j - x_s``.  In
state form (equation 72), with ``X = [x_s, x_s', y_s, y_s', theta, theta']`` and
``u = [fx1 ... fxN, fy1 ... fyN]``, ``dX/dt = A X + B(X) u``.  The thesis has ``N = 3``; every
function here takes any number of actuators ``N`` at any positions ``(a_j, b_j)``.  The rank
tests of these matrices are in :mod:`~frictionstage.control.layoutanalysis`.

The wrench map ``E`` (equation 75, 3 x 2N) sends ``u`` to the planar wrench ``(Fx, Fy, Tz)``;
the linearising feedback ``u = G v`` with ``G = E^T (E E^T)^-1`` (equations 76-77), the
pseudo-inverse of ``E``, decouples the stage into three damped double integrators (equation 79)
whenever ``E`` has rank 3.

A correction to the thesis, checked by the tests (a second one, on observability, is in
:mod:`~frictionstage.control.layoutanalysis`):

* **B drops Ms and I.**  Equation 74 writes ``B`` with ones and ``d_k`` on the velocity rows,
  i.e. it silently assumes ``Ms = 1`` and ``I = 1``.  The physical matrix has ``1/Ms`` on the
  force rows and ``d_k / I`` on the torque row, so ``B G`` (equation 79) has ``1/Ms, 1/Ms, 1/I``
  where the thesis has ones.  Scaling rows by nonzero constants changes no rank, so the
  thesis's rank and controllability conclusions stand.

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
from typing import Any, NamedTuple

import numpy as np

from frictionstage.params import ParameterError, StageParameters

__all__ = [
    "MAX_POSE_DISTANCE",
    "NEAR_SINGULAR_CONDITION",
    "SINGULAR_RTOL",
    "SingularLayoutError",
    "StateMatrices",
    "allocation_matrix",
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
