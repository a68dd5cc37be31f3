"""The per-axis model memory, observers and MPC gain of the pose controller.

:class:`~frictionstage.control.controller.PoseController` keeps one :class:`_Axis` per axis
(x, y, theta): the memory of the inputs given, whose taps come from the identified reduced
model (:class:`~frictionstage.control.reduced.AxisResponse`), a Kalman observer of the
position (and, for a coasting stage, of the tail) and the MPC's first-move gain.  For a
stage that stops within the cycle, a :class:`_GainFilter` observes the axes that share one
gain (x and y; theta) and also estimates the plant's gain relative to the model's and a
drift per axis.  All of it is scalar Python run once per cycle.
"""

from __future__ import annotations

import math

import numpy as np

from frictionstage.control.reduced import AxisResponse


class _Axis:
    """Model memory, observer and MPC gain of one axis (scalar Python, per cycle).

    The model: the position ``x``; the inputs of the last ``K - 1`` cycles, whose taps
    (the push and the elements' ringing) are a known memory; and the tail ``c``, the
    per-cycle displacement that coasts on (``c <- decay c + tail_start u_(k-K+1)``).  The
    observer estimates ``x`` and ``c`` from the sensor (``c`` is the stage's velocity
    beyond the ringing: it is trusted to the sensor, not to the model's memory).
    """

    def __init__(
        self,
        response: AxisResponse,
        *,
        horizon: int,
        moves: int,
        terminal: float,
        effort: float,
        noise: float,
        uncertainty: float,
    ) -> None:
        self.resp = response
        taps = list(response.taps)
        self.h = np.array(taps)
        self.h_rest = self.h[1:].copy()
        self.decay = response.decay
        self.n_past = len(taps) - 1
        self.tail_in = response.tap(len(taps))  # tail_start: the oldest input's entry
        self.eventual = response.eventual
        n_max = horizon + len(taps) + 2
        cum = [0.0]
        for i in range(n_max):
            cum.append(cum[-1] + response.tap(i))
        self.cum = cum
        self.R = noise * noise
        self.eps = uncertainty
        self.velocity_state = self.decay > 0.0
        # a stage that stops within the cycle: the observer also estimates the plant's gain
        # relative to the model's (an adaptive deadbeat); a coasting one carries the gain
        # error in its velocity state instead
        self.adaptive = not self.velocity_state
        self._gain(horizon, moves, terminal, effort)
        self.reset(0.0)

    def _gain(self, hp: int, hc: int, terminal: float, effort: float) -> None:
        """The MPC's first-move gain (see :class:`PoseController`)."""
        cum = self.cum
        e = self.eventual
        g_c = self.decay
        S = np.zeros((hp + 1, hc))
        for j in range(1, hp + 1):
            for lag in range(min(j, hc)):
                S[j - 1, lag] = cum[j - lag]
        S[hp, :] = e
        L = self.n_past
        phi_u = np.zeros((hp + 1, L))
        for i in range(1, L + 1):
            for j in range(1, hp + 1):
                phi_u[j - 1, i - 1] = cum[i + j] - cum[i]
            phi_u[hp, i - 1] = e - cum[i]
        phi_c = np.empty(hp + 1)
        for j in range(1, hp + 1):
            phi_c[j - 1] = (1.0 - g_c**j) / (1.0 - g_c)
        phi_c[hp] = 1.0 / (1.0 - g_c)
        w = np.ones(hp + 1)
        w[hp] = terminal
        A = S.T @ (w[:, None] * S) + effort * e * e * np.eye(hc)
        M = np.linalg.solve(A, S.T * w[None, :])
        g = M[0]
        self.g = g
        self.k_x = float(g.sum())
        self.v_u = g @ phi_u
        self.v_c = float(g @ phi_c)
        self.rest_c = 1.0 / (1.0 - g_c)
        self.rest_u = np.array([e - self.cum[i] for i in range(1, L + 1)])

    def reset(self, measured: float, repeated: float = 0.0, moved: float | None = None) -> None:
        """Start the observer at ``measured`` with the memory of ``repeated`` held long.

        ``moved``: after a held input, the displacement the model predicted for it (the
        reading then tells the gain: see :meth:`held`).
        """
        if moved is None:
            # set by the gain filter of an adaptive axis (see _GainFilter)
            self.m = 1.0
            self.drift_used = 0.0
        self.x = float(measured)
        self.past = np.full(self.n_past, float(repeated))
        if repeated and self.decay > 0.0:
            self.c = repeated * self.tail_in / (1.0 - self.decay)
        else:
            self.c = 0.0
        self.cov = [[self.R, 0.0], [0.0, (self.eps * self.c) ** 2]]
        self.d_fir = 0.0
        self.c_in = 0.0

    def fir_step(self, u: float) -> float:
        """The memory's displacement in this cycle for input ``u`` (the tail apart)."""
        d = self.h[0] * u
        if self.n_past:
            d += float(np.dot(self.h_rest, self.past))
        return d

    def pending(self) -> float:
        """Displacement still to come from past inputs and the tail."""
        out = self.c * self.rest_c
        if self.n_past:
            out += float(np.dot(self.rest_u, self.past)) * (self.m if self.adaptive else 1.0)
        return out

    def applied(self, u: float) -> None:
        """Advance the memory by one cycle with the input ``u`` actually given (the tail
        itself is advanced by the observer)."""
        self.d_fir = self.fir_step(u)
        if self.n_past:
            oldest = float(self.past[-1])
            self.past[1:] = self.past[:-1]
            self.past[0] = u
        else:
            oldest = u
        self.c_in = self.tail_in * oldest

    def observe(self, y: float, extra: float = 0.0) -> None:
        """Kalman update with the reading at the start of the cycle (``extra``: more
        process noise on the position, from the other axes' motion); an adaptive axis is
        observed by its :class:`_GainFilter` instead."""
        d = self.d_fir
        cov = self.cov
        q_x = (self.eps * d) ** 2 + 1e-6 * self.R + 1e-36 + extra
        if self.velocity_state:
            g = self.decay
            c = self.c
            # the tail may be wrong by a fraction of what enters it and of what it carries
            q_c = (self.eps * self.c_in) ** 2 + (self.eps * (1.0 - g) * (c + d)) ** 2
            q_c += 1e-6 * self.R + 1e-36
            x_pred = self.x + d + c
            c_pred = g * c + self.c_in
            p00 = cov[0][0] + 2 * cov[0][1] + cov[1][1] + q_x
            p01 = g * (cov[0][1] + cov[1][1])
            p11 = g * g * cov[1][1] + q_c
            s = p00 + self.R
            k0, k1 = p00 / s, p01 / s
            nu = y - x_pred
            self.x = x_pred + k0 * nu
            self.c = c_pred + k1 * nu
            self.cov = [
                [(1 - k0) * p00, (1 - k0) * p01],
                [(1 - k0) * p01, p11 - k1 * p01],
            ]
        else:
            x_pred = self.x + d
            p = cov[0][0] + q_x
            k0 = p / (p + self.R)
            self.x = x_pred + k0 * (y - x_pred)
            self.cov = [[(1 - k0) * p, 0.0], [0.0, 0.0]]

    def control(self, reference: np.ndarray | float) -> float:
        """The MPC's input for this cycle (before saturation)."""
        if isinstance(reference, float):
            r_term = self.k_x * reference
        else:
            # rows 1..Hp of the reference, and the last one for the rest position
            r_term = float(np.dot(self.g[:-1], reference)) + self.g[-1] * float(reference[-1])
        u = r_term - self.k_x * self.x - self.v_c * self.c
        if self.drift_used:
            # a known drift moves the stage on its own: cancel it at full gain (the effort
            # weight damps the feedback, not this)
            u -= self.drift_used / self.eventual
        if self.n_past:
            # the memory's displacement is the model's times the gain estimate
            u -= float(np.dot(self.v_u, self.past)) * (self.m if self.adaptive else 1.0)
        return u / self.m if self.adaptive else u


class _GainFilter:
    """Kalman filter over axes that share one gain: their positions, the plant's gain
    relative to the model's, and a drift per axis (for a stage that stops within the cycle).

    State ``(p_1 .. p_k, m, b_1 .. b_k)``; per cycle ``p_i <- p_i + m d_i + b_i`` with ``d_i``
    the model's displacement for the input given; ``m`` and ``b_i`` are slow random walks.
    ``m`` scales the model (a plant stiffer, softer, of other friction: the adaptive
    deadbeat); ``b_i`` is what moves the stage whatever the input (a constant load), told
    apart from a gain error by not following the input.  The axes get ``m`` and, once it
    stands out of its own uncertainty (four RMS), ``b_i`` to aim off by.
    """

    #: Bounds of the gain estimate relative to the model's.
    GAIN_RANGE = (0.5, 2.0)
    #: Per-cycle random walk of the gain estimate (RMS, relative).
    GAIN_WALK = 2e-3

    def __init__(
        self, axes: list[_Axis], uncertainty: float, drift_prior: float, informative: float
    ) -> None:
        self.axes = axes
        self.k = len(axes)
        self.uncertainty = uncertainty
        self.drift_prior = drift_prior
        self.informative = informative
        self.R = np.array([ax.R for ax in axes])
        self.H = np.hstack([np.eye(self.k), np.zeros((self.k, self.k + 1))])
        self.reset()

    def reset(self) -> None:
        k = self.k
        self.z = np.zeros(2 * k + 1)
        self.z[:k] = [ax.x for ax in self.axes]
        self.z[k] = 1.0
        self.cov = np.diag([*self.R, self.uncertainty**2, *([self.drift_prior**2] * k)])
        self.nis = np.ones(k)
        self._publish()

    def _publish(self) -> None:
        k = self.k
        lo, hi = self.GAIN_RANGE
        self.z[k] = min(hi, max(lo, float(self.z[k])))
        m = float(self.z[k])
        for i, ax in enumerate(self.axes):
            ax.x = float(self.z[i])
            ax.cov[0][0] = float(self.cov[i, i])
            ax.m = m
            b = float(self.z[k + 1 + i])
            ax.drift_used = b if b * b > 16.0 * float(self.cov[k + 1 + i, k + 1 + i]) else 0.0

    @property
    def gain(self) -> float:
        return float(self.z[self.k])

    def observe(self, readings, extra) -> None:
        """One predict-and-update with the readings at the start of the cycle."""
        k = self.k
        d = [ax.d_fir for ax in self.axes]
        F = np.eye(2 * k + 1)
        for i in range(k):
            F[i, k] = d[i]
            F[i, k + 1 + i] = 1.0
        # what neither the gain nor a drift explains scales with the whole motion (the
        # cross-talk of a large step on one axis into the other)
        moved = math.sqrt(sum(v * v for v in d))
        q = np.empty(2 * k + 1)
        for i in range(k):
            q[i] = (0.015 * moved) ** 2 + 1e-6 * self.R[i] + 1e-36 + extra[i]
            q[k + 1 + i] = 1e-6 * self.R[i] + 1e-36
        q[k] = self.GAIN_WALK**2
        z = F @ self.z
        Pp = F @ self.cov @ F.T + np.diag(q)
        nu = np.asarray(readings, dtype=float) - z[:k]
        S = Pp[:k, :k] + np.diag(self.R)
        # consistency: innovations persistently larger than the filter expects (a load
        # beyond the drift's prior) widen the drift's uncertainty, so it is learnt
        nis = nu * nu / np.diag(S)
        self.nis = 0.8 * self.nis + 0.2 * nis
        for i in range(k):
            if self.nis[i] > 9.0:
                Pp[k + 1 + i, k + 1 + i] += nu[i] * nu[i]
                self.nis[i] = 1.0
        S = Pp[:k, :k] + np.diag(self.R)
        K = Pp[:, :k] @ np.linalg.inv(S)
        if moved < self.informative:
            # a small motion cannot tell a gain error from a drift (a load held against
            # is a nearly constant input): the gain is taken as known this cycle, learnt
            # from large motions only (the Joseph form keeps the covariance right)
            K[k, :] = 0.0
        self.z = z + K @ nu
        A = np.eye(2 * k + 1) - K @ self.H
        self.cov = A @ Pp @ A.T + K @ np.diag(self.R) @ K.T
        self._publish()

    def held(self, readings, starts, predicted) -> float | None:
        """After a held input: the readings restart the positions, and the motion against
        the model's prediction (with the current gain) tells the gain.  Returns that gain
        (before its bounds), or None if the motion was too small to tell."""
        k = self.k
        r = np.asarray(readings, dtype=float)
        pred = np.asarray(predicted, dtype=float)
        size = float(np.linalg.norm(pred))
        sigma = math.sqrt(2.0 * float(self.R.max()))
        self.z[:k] = r
        self.cov[:k, :] = 0.0
        self.cov[:, :k] = 0.0
        self.cov[:k, :k] = np.diag(self.R)
        raw = None
        if size >= 20.0 * sigma:
            moved = r - np.asarray(starts, dtype=float)
            raw = float(moved @ pred) / (size * size) * self.gain
            self.z[k] = raw
            self.cov[k, :] = 0.0
            self.cov[:, k] = 0.0
            self.cov[k, k] = (sigma / size) ** 2 + 0.01**2
        self._publish()
        return raw
