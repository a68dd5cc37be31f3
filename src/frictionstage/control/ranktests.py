"""Rank tests of linear models: Kalman with a Popov-Belevitch-Hautus (PBH) cross-check for
small models, and for large ones an orthogonal Krylov basis, PBH margins and the
controllability Gramian.

The small-model tests (:class:`RankTest`) rescale time and the velocities first: in SI units
the entries of the stage's six-state matrices span some 21 orders of magnitude and a plain SVD
rank would be wrong.  The large-model tools never form the powers of ``A`` (block Arnoldi with
re-orthogonalisation), so they stay reliable where ``control.ctrb`` of dozens of states does
not.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

__all__ = ["RankTest"]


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


# ---------------------------------------------------------------------------- large models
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
