"""Push directions that realise a wrench at a fixed drive amplitude (any number of actuators).

At a drive amplitude well above the contact threshold every tip pushes the stage with
(nearly) the same friction impulse per cycle, along its ellipse direction: the stage moves
much more slowly than the tips, so the Coulomb force points along the tip's own lateral
velocity whatever the stage does.  The per-cycle wrench on the stage is then

.. math::

    w(\\varphi) = \\sum_j M_j \\hat e_j, \\qquad \\hat e_j = (\\cos\\varphi_j, \\sin\\varphi_j),
    \\qquad M_j = \\begin{pmatrix} 1 & 0 \\\\ 0 & 1 \\\\ -\\Delta y_j/\\rho & \\Delta x_j/\\rho
    \\end{pmatrix}

in units of one tip's impulse: force x, force y and the torque about the stage's centre
divided by a reference radius ``rho`` (``(dx_j, dy_j) = r_j - r_s`` is the lever arm from the
centre of the stage to actuator j; the thesis's torque, equation 66, uses it too).

The controller steers only the directions ``phi_j``; the amplitude stays where the impulse is
insensitive to the model's parameters.  That is what makes the loop robust:

- the **null** set of directions (every tip pushing outward, balanced) gives exactly zero
  wrench whatever the friction coefficient, transformer modulus, stiffness or gap, because
  all tips are alike; a small wrench is a small rotation of the directions from the null, a
  smooth, linear lever (no amplitude near the threshold, where the step grows as the square
  root of the excess voltage);
- the largest wrench in a direction (saturation) lies on the boundary of the convex hull of
  the sums of the ``M_j`` disks, whose extreme points have unit vectors: at the boundary a
  fixed amplitude loses nothing.

Everything here is scalar Python on a handful of numbers: it runs once per cycle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["DirectionAllocator", "Allocation"]

#: Newton iterations for an interior solve (from a warm start it takes one or two).
_NEWTON_ITERATIONS = 12
#: Relative residual (to one tip's impulse) accepted by the interior solve.
_RESIDUAL = 1e-10


@dataclass(frozen=True)
class Allocation:
    """Directions (and strengths) for one cycle.

    Attributes
    ----------
    directions_rad : tuple of float
        Push direction of each actuator [rad].
    strengths : tuple of float
        Impulse of each tip relative to a full push (1 but near saturation, where a tip
        that is not needed at full strength pushes less: a lower amplitude).
    wrench : tuple of float
        The wrench they give ``(Fx, Fy, T / rho)`` in tip impulses.
    saturated : bool
        Whether the wanted wrench was beyond reach and was scaled down.
    scale : float
        The fraction of the wanted wrench given (1 unless saturated).
    """

    directions_rad: tuple[float, ...]
    strengths: tuple[float, ...]
    wrench: tuple[float, float, float]
    saturated: bool
    scale: float


def _solve3(a: list[list[float]], b: Sequence[float]) -> list[float] | None:
    """Solve a 3x3 system by Cramer's rule (None if singular)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    c0 = a11 * a22 - a12 * a21
    c1 = a12 * a20 - a10 * a22
    c2 = a10 * a21 - a11 * a20
    det = a00 * c0 + a01 * c1 + a02 * c2
    if det == 0.0 or not math.isfinite(det):
        return None
    b0, b1, b2 = b
    x0 = (b0 * c0 + b1 * (a02 * a21 - a01 * a22) + b2 * (a01 * a12 - a02 * a11)) / det
    x1 = (b0 * c1 + b1 * (a00 * a22 - a02 * a20) + b2 * (a02 * a10 - a00 * a12)) / det
    x2 = (b0 * c2 + b1 * (a01 * a20 - a00 * a21) + b2 * (a00 * a11 - a01 * a10)) / det
    return [x0, x1, x2]


class DirectionAllocator:
    """Directions of ``N`` tips for a wanted per-cycle wrench (see the module docstring).

    Parameters
    ----------
    positions : sequence of (x, y)
        Actuator contact positions in the world frame [m].
    rho : float
        Reference radius for the torque unit [m] (the mean actuator radius).
    """

    def __init__(self, positions: Sequence[Sequence[float]], rho: float) -> None:
        self.positions = [(float(p[0]), float(p[1])) for p in positions]
        self.n = len(self.positions)
        if self.n < 2:
            raise ValueError("positions: at least two actuators")
        self.rho = float(rho)
        cx = sum(p[0] for p in self.positions) / self.n
        cy = sum(p[1] for p in self.positions) / self.n
        self.centroid = (cx, cy)
        radial = [math.atan2(p[1] - cy, p[0] - cx) for p in self.positions]
        # The null does not depend on the stage's position: with zero net force the torque
        # about any point is the same, so solve it once about the centroid.
        null = self._newton((0.0, 0.0, 0.0), radial, (0.0, 0.0), 40, 1e-15)
        if null is None:
            raise ValueError("positions: no balanced set of push directions for this layout")
        self.null = tuple(null)

    # ------------------------------------------------------------------ the map
    def lever_arms(self, centre: tuple[float, float]) -> list[tuple[float, float]]:
        """``r_j - r_s`` [m] for the stage's centre at ``centre``."""
        sx, sy = centre
        return [(px - sx, py - sy) for px, py in self.positions]

    def wrench(self, phi: Sequence[float], centre: tuple[float, float]) -> tuple[float, ...]:
        """The wrench ``(Fx, Fy, T / rho)`` of directions ``phi`` [rad]."""
        fx = fy = tz = 0.0
        inv = 1.0 / self.rho
        for (dx, dy), p in zip(self.lever_arms(centre), phi, strict=True):
            c, s = math.cos(p), math.sin(p)
            fx += c
            fy += s
            tz += (dx * s - dy * c) * inv
        return (fx, fy, tz)

    def _newton(
        self,
        target: Sequence[float],
        start: Sequence[float],
        centre: tuple[float, float],
        iterations: int = _NEWTON_ITERATIONS,
        tolerance: float = _RESIDUAL,
    ) -> list[float] | None:
        """Directions near ``start`` whose wrench is ``target`` (least change for N > 3)."""
        arms = self.lever_arms(centre)
        inv = 1.0 / self.rho
        phi = list(start)
        t0, t1, t2 = target
        n = self.n
        for _ in range(iterations):
            fx = fy = tz = 0.0
            cols = []
            for j in range(n):
                dx, dy = arms[j]
                c, s = math.cos(phi[j]), math.sin(phi[j])
                fx += c
                fy += s
                tz += (dx * s - dy * c) * inv
                cols.append((-s, c, (dx * c + dy * s) * inv))
            r0, r1, r2 = t0 - fx, t1 - fy, t2 - tz
            if abs(r0) + abs(r1) + abs(r2) <= tolerance:
                return phi
            if n == 3:
                a = [[cols[k][i] for k in range(3)] for i in range(3)]
                step = _solve3(a, (r0, r1, r2))
            else:
                # least-norm step: J^T (J J^T)^-1 r
                g = [[sum(col[i] * col[k] for col in cols) for k in range(3)] for i in range(3)]
                y = _solve3(g, (r0, r1, r2))
                step = (
                    None if y is None else [c[0] * y[0] + c[1] * y[1] + c[2] * y[2] for c in cols]
                )
            if step is None:
                return None
            biggest = max(abs(v) for v in step)
            if not math.isfinite(biggest):
                return None
            damp = (
                1.0 if biggest <= 0.5 else 0.5 / biggest
            )  # keep each step inside the linear range
            for j in range(n):
                phi[j] += damp * step[j]
        fx, fy, tz = self.wrench(phi, centre)
        if abs(t0 - fx) + abs(t1 - fy) + abs(t2 - tz) <= 1e3 * tolerance:
            return phi
        return None

    # ------------------------------------------------------------------ boundary
    def capacity(
        self, direction: Sequence[float], centre: tuple[float, float]
    ) -> tuple[float, list[tuple[float, float]]]:
        """The largest wrench along ``direction`` and the push vectors that give it.

        The reachable wrenches of push vectors ``u_j`` with ``|u_j| <= 1`` form a convex set
        whose support function is ``h(c) = sum_j |M_j^T c|``; its boundary along ``d`` is at
        ``s = min h(c)`` over ``c . d = 1``, reached by ``u_j = M_j^T c / |M_j^T c|``.  The
        minimum is found by Newton's method in the plane normal to ``d`` on a smoothed
        ``h`` (``sqrt(|v|^2 + eps^2)``), so a tip whose ``M_j^T c`` vanishes at the optimum
        (its push is not needed at full strength) gets ``|u_j| < 1``.

        Returns ``(s, u)``: the wrench ``s d`` (``d`` normalised) and the push vectors.
        """
        d0, d1, d2 = (float(v) for v in direction)
        norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if norm == 0.0:
            return 0.0, [(math.cos(p), math.sin(p)) for p in self.null]
        d = (d0 / norm, d1 / norm, d2 / norm)
        # an orthonormal basis (e1, e2) of the plane normal to d (Gram-Schmidt from the
        # coordinate axis least aligned with d)
        k = min(range(3), key=lambda i: abs(d[i]))
        e1 = [-d[k] * d[0], -d[k] * d[1], -d[k] * d[2]]
        e1[k] += 1.0
        n1 = math.sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2])
        e1 = (e1[0] / n1, e1[1] / n1, e1[2] / n1)
        e2 = (
            d[1] * e1[2] - d[2] * e1[1],
            d[2] * e1[0] - d[0] * e1[2],
            d[0] * e1[1] - d[1] * e1[0],
        )
        inv = 1.0 / self.rho
        # each M_j in the reduced coordinates (a, b): M_j^T c = p_j + a q_j + b r_j
        terms = []
        rows = []
        for dx, dy in self.lever_arms(centre):
            m0, m1 = -dy * inv, dx * inv
            rows.append((m0, m1))

            def mt(c, m0=m0, m1=m1):
                return (c[0] + m0 * c[2], c[1] + m1 * c[2])

            terms.append((mt(d), mt(e1), mt(e2)))
        eps2 = 1e-6

        def evaluate(a: float, b: float):
            f = ga = gb = haa = hab = hbb = 0.0
            for (px, py), (qx, qy), (rx, ry) in terms:
                vx = px + a * qx + b * rx
                vy = py + a * qy + b * ry
                r = math.sqrt(vx * vx + vy * vy + eps2)
                f += r
                ux, uy = vx / r, vy / r
                ga += ux * qx + uy * qy
                gb += ux * rx + uy * ry
                # Hessian of sqrt(|v|^2 + eps^2): (I - u u^T) / r in v
                qq = qx * qx + qy * qy - (ux * qx + uy * qy) ** 2
                rr = rx * rx + ry * ry - (ux * rx + uy * ry) ** 2
                qr = qx * rx + qy * ry - (ux * qx + uy * qy) * (ux * rx + uy * ry)
                haa += qq / r
                hbb += rr / r
                hab += qr / r
            return f, ga, gb, haa, hab, hbb

        a = b = 0.0
        f, ga, gb, haa, hab, hbb = evaluate(a, b)
        for _ in range(50):
            if abs(ga) + abs(gb) < 1e-12 * max(f, 1.0):
                break
            det = haa * hbb - hab * hab
            if det > 1e-300 and haa > 0:
                sa = -(hbb * ga - hab * gb) / det
                sb = -(haa * gb - hab * ga) / det
            else:
                sa, sb = -ga, -gb
            slope = ga * sa + gb * sb
            if slope >= 0:
                sa, sb, slope = -ga, -gb, -(ga * ga + gb * gb)
            t = 1.0
            while t > 1e-14:
                trial = evaluate(a + t * sa, b + t * sb)
                if trial[0] <= f + 1e-4 * t * slope:
                    break
                t *= 0.5
            else:
                break
            a, b = a + t * sa, b + t * sb
            f, ga, gb, haa, hab, hbb = trial
        pushes = []
        reach = 0.0
        for ((px, py), (qx, qy), (rx, ry)), (m0, m1) in zip(terms, rows, strict=True):
            vx = px + a * qx + b * rx
            vy = py + a * qy + b * ry
            r = math.sqrt(vx * vx + vy * vy + eps2)
            ux, uy = vx / r, vy / r
            pushes.append((ux, uy))
            # the wrench these pushes give, along d (the smoothed support overstates it)
            reach += ux * d[0] + uy * d[1] + (m0 * ux + m1 * uy) * d[2]
        return reach, pushes

    # ------------------------------------------------------------------ one cycle
    def allocate(
        self,
        wanted: Sequence[float],
        centre: tuple[float, float],
        start: Sequence[float] | None = None,
        *,
        min_strength: float = 1.0,
        interior_fraction: float = 0.9,
    ) -> Allocation:
        """Directions for the wrench ``wanted`` = ``(Fx, Fy, T / rho)`` [tip impulses].

        A wrench well inside the reachable set is solved with every tip at full strength
        by Newton's method from ``start`` (the last cycle's directions) or from the null.
        Near or beyond the boundary the boundary's own pushes are used, scaled to the wanted
        size (beyond it: the boundary), provided no tip would push with less than
        ``min_strength`` (the amplitude map's range); otherwise the wrench is given as the
        largest fraction of it that full-strength tips reach.
        """
        w0, w1, w2 = (float(v) for v in wanted)
        n = self.n
        ones = (1.0,) * n
        size = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if size == 0.0:
            return Allocation(self.null, ones, (0.0, 0.0, 0.0), False, 1.0)
        starts = [start, self.null] if start is not None else [self.null]
        if size <= 0.5:
            # small: one or two Newton steps from the warm start
            for s0 in starts:
                phi = self._newton((w0, w1, w2), s0, centre, iterations=6)
                if phi is not None:
                    return Allocation(tuple(phi), ones, (w0, w1, w2), False, 1.0)
        cap, pushes = self.capacity((w0, w1, w2), centre)
        fraction = min(1.0, size / cap) if cap > 0 else 0.0
        if fraction <= interior_fraction:
            for s0 in starts:
                phi = self._newton((w0, w1, w2), s0, centre)
                if phi is not None:
                    return Allocation(tuple(phi), ones, (w0, w1, w2), False, 1.0)
        strengths = [math.hypot(ux, uy) * fraction for ux, uy in pushes]
        # a tip within 2 % of full strength pushes at full strength: equal amplitudes keep
        # the contacts simultaneous (each tip's own contact events cost integration steps)
        strengths = [1.0 if v >= 0.98 else v for v in strengths]
        if fraction > 0.5 and min(strengths) >= min_strength * (1.0 - 1e-9):
            phi = tuple(math.atan2(uy, ux) for ux, uy in pushes)
            got = self._weighted_wrench(phi, strengths, centre)
            saturated = size > cap
            return Allocation(phi, tuple(min(1.0, v) for v in strengths), got, saturated,
                              fraction * cap / size)  # fmt: skip
        # full-strength tips only: the largest reachable fraction, by continuation
        target = min(1.0, interior_fraction * cap / size)
        phi = list(starts[0])
        done = 0.0
        for frac in (0.25, 0.5, 0.7, 0.85, 1.0):
            nxt = self._newton((w0 * target * frac, w1 * target * frac, w2 * target * frac),
                               phi, centre)  # fmt: skip
            if nxt is None:
                break
            phi, done = nxt, frac
        if done == 0.0:
            phi = list(self.null)
        k = target * done
        return Allocation(tuple(phi), ones, (w0 * k, w1 * k, w2 * k), k < 1.0, k)

    def _weighted_wrench(
        self, phi: Sequence[float], strengths: Sequence[float], centre: tuple[float, float]
    ) -> tuple[float, float, float]:
        fx = fy = tz = 0.0
        inv = 1.0 / self.rho
        for (dx, dy), p, a in zip(self.lever_arms(centre), phi, strengths, strict=True):
            c, s = a * math.cos(p), a * math.sin(p)
            fx += c
            fy += s
            tz += (dx * s - dy * c) * inv
        return (fx, fy, tz)
