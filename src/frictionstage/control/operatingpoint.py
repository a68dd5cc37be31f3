"""Controllability and observability of the linearised hybrid model at one operating point.

The model of :func:`~frictionstage.control.linearisation.linearise_voltages` is made
dimensionless and its controllable and observable subspaces, PBH test, invariants and the
reach of the voltages on the pose and the stage velocity are computed with the large-model
tools of :mod:`~frictionstage.control.ranktests`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from frictionstage.control.linearisation import (
    VoltageLinearisation,
    known_invariants,
    state_groups,
)
from frictionstage.control.ranktests import _gramian, _krylov_subspace, _pbh
from frictionstage.control.wrenchmap import _frozen

__all__ = ["OperatingPointAnalysis", "OutputAuthority", "analyze_operating_point"]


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
        Dimension of the controllable subspace (block Arnoldi), of :attr:`order`.
    pbh_uncontrollable : int
        Uncontrollable directions counted by the PBH test (sum of the rank deficiencies).
    ctrb_rank : int
        ``numpy.linalg.matrix_rank(control.ctrb(A, B))`` of the scaled model, for comparison;
        unreliable at 36 states and more (powers up to ``A^35``).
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
        each actuator ``Fcz - kz za`` in contact or ``Fcz`` when free.  Of ``4 N`` (12 for
        three actuators).
    unobservable_groups_pose : dict
        For each state group, how much of the subspace unobservable from the pose lies in
        it.
    extra_invariants : tuple of dict
        Invariants beyond the known ``4 N``: for each, the share (squared components, scaled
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
        """Number of states, ``6 + 10 N`` (36 for three actuators)."""
        return self.linearisation.order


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


def _dimensionless(lin: VoltageLinearisation) -> tuple[float, np.ndarray, np.ndarray]:
    """``(tau, A, B)``: states by their characteristic sizes, time by the drive's
    ``tau = 1/omega`` (the element scales are ``z`` and ``omega z``)."""
    S = lin.scale
    lay = lin.layout
    tau = float(S[lay.z] / S[lay.v])
    A = tau * (lin.A * S[None, :]) / S[:, None]
    B = tau * lin.B / S[:, None]
    return tau, A, B


def _shares(projector: np.ndarray, groups: dict[str, list[int]]) -> dict[str, float]:
    """How much of a subspace (its orthogonal projector) lies in each state group."""
    return {name: float(np.trace(projector[np.ix_(idx, idx)])) for name, idx in groups.items()}


def _outputs(lin: VoltageLinearisation) -> tuple[np.ndarray, np.ndarray]:
    """The output matrices of a pose sensor and of a stage-velocity sensor."""
    lay = lin.layout
    C_pose = np.zeros((3, lin.order))
    C_pose[:, lay.pose_slice()] = np.eye(3)
    C_vel = np.zeros((3, lin.order))
    C_vel[:, lay.velocity_slice()] = np.eye(3)
    return C_pose, C_vel


def _invariants(
    lin: VoltageLinearisation, A: np.ndarray, Bn: np.ndarray, rtol: float
) -> tuple[int, int, tuple[dict, ...]]:
    """``(conserved, known_conserved, extra_invariants)`` of :class:`OperatingPointAnalysis`:
    the left null space of ``[A, B]``, the known invariants in it, and the state groups of
    the others."""
    n = lin.order
    AB = np.hstack([A, Bn])
    U_left, s_left, _ = np.linalg.svd(AB)
    scale_ab = max(float(s_left[0]), 1e-300)
    conserved = n - int(np.sum(s_left > rtol * scale_ab))
    # A functional y of the state is invariant when y^T A = 0 and y^T B = 0; scaled: y S.
    K = known_invariants(lin) * lin.scale[None, :]
    K = K / np.linalg.norm(K, axis=1, keepdims=True)
    holds = np.linalg.norm(K @ AB, axis=1) <= rtol * scale_ab
    known_conserved = int(np.sum(holds))
    null = U_left[:, n - conserved :] if conserved else np.zeros((n, 0))
    Kq = np.linalg.qr(K[holds].T)[0] if known_conserved else np.zeros((n, 0))
    rest = null - Kq @ (Kq.T @ null)
    extra_basis, extra_sv, _ = np.linalg.svd(rest, full_matrices=False)
    extra_basis = extra_basis[:, extra_sv > 1e-6]
    groups = state_groups(lin.n_actuators)
    extra = tuple(
        {
            name: float(np.sum(extra_basis[idx, k] ** 2))
            for name, idx in groups.items()
            if np.sum(extra_basis[idx, k] ** 2) > 0.02
        }
        for k in range(extra_basis.shape[1])
    )
    return conserved, known_conserved, extra


def analyze_operating_point(
    lin: VoltageLinearisation, label: str = "", *, rtol: float = 1e-9, horizon: float = 0.25
) -> OperatingPointAnalysis:
    """Ranks and conditioning of one :class:`VoltageLinearisation` (dimensionless).

    The model is made dimensionless (states by their characteristic sizes, time by the
    drive's ``1/omega``, voltages by the amplitude) before any rank is taken.

    Parameters
    ----------
    lin : VoltageLinearisation
        From :func:`~frictionstage.control.linearisation.linearise_voltages`, any number of
        actuators.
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
    tau, A, B = _dimensionless(lin)
    n = lin.order
    groups = state_groups(lin.n_actuators)
    V, _ = _krylov_subspace(A, B, rtol)
    pbh = _pbh(A, B, rtol)
    controllable = [(lam, margin) for lam, d, margin in pbh if d == 0]
    weakest = min(controllable, key=lambda p: p[1]) if controllable else (0j, 0.0)
    Bn = B / max(float(np.linalg.norm(B, 2)), 1e-300)
    conserved, known_conserved, extra = _invariants(lin, A, Bn, rtol)
    C_pose, C_vel = _outputs(lin)
    W = _gramian(A, Bn, 2 * math.pi * horizon)
    V_obs = _krylov_subspace(A.T, C_pose.T, rtol)[0]
    return OperatingPointAnalysis(
        label=label,
        linearisation=lin,
        controllable_dimension=V.shape[1],
        pbh_uncontrollable=int(sum(d for _, d, _ in pbh)),
        ctrb_rank=int(np.linalg.matrix_rank(control.ctrb(A, Bn))),
        uncontrollable_modes=tuple(lam / tau for lam, d, _ in pbh if d > 0),
        weakest_mode=(weakest[0] / tau, weakest[1]),
        conserved=conserved,
        uncontrollable_groups=_shares(np.eye(n) - V @ V.T, groups),
        pose=_output_authority("pose", A, B, C_pose, V, rtol, W),
        velocity=_output_authority("velocity", A, B, C_vel, V, rtol, W),
        observable_with_pose=V_obs.shape[1],
        observable_with_velocity=_krylov_subspace(A.T, C_vel.T, rtol)[0].shape[1],
        known_conserved=known_conserved,
        unobservable_groups_pose=_shares(np.eye(n) - V_obs @ V_obs.T, groups),
        extra_invariants=extra,
    )
