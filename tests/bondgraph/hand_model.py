"""The thesis code ``d77.m`` transcribed by hand into sympy: the symbolic hand model that the
bond-graph derivation must reproduce (the numeric one is frictionstage.engine.model.rhs_reference).

Same names as the derived stage (parameters Ms, I, ..., J11..J33, a1..a3, b1..b3; states of
frictionstage.engine.model.STATE_NAMES); ``mode[j]`` 1 is "actuator j in contact".
"""

from __future__ import annotations

import sympy as sp


def d77_symbolic(symbols: dict[str, sp.Symbol], mode) -> list[sp.Expr]:
    """The 36 derivatives of ``d77.m`` for a contact mode, in ``d77.m``'s order."""
    S = symbols
    ms, inertia, ma, cm, nmod = S["Ms"], S["I"], S["Ma"], S["Cm"], S["N"]
    kz0, bs, bi, ba, bx, myu = S["kz"], S["bs"], S["b_theta"], S["ba"], S["Rv"], S["mu"]
    jac = sp.Matrix(3, 3, [S[f"J{r}{c}"] for r in (1, 2, 3) for c in (1, 2, 3)])
    a = [S["a1"], S["a2"], S["a3"]]
    b = [S["b1"], S["b2"], S["b3"]]
    x = [S[n] for n in _STATES]
    xdot = [sp.Integer(0)] * 36
    fx = [sp.Integer(0)] * 3
    fy = [sp.Integer(0)] * 3
    for j in range(3):
        v = sp.Matrix(x[6 + 3 * j : 9 + 3 * j])
        va = jac * v
        if mode[j]:
            fz = x[3 + j]
            del_vx = va[0] - (x[0] - b[j] * x[2])
            del_vy = va[1] - (x[1] + a[j] * x[2])
            vabs = sp.sqrt(del_vx**2 + del_vy**2)
            coul = sp.Piecewise((myu * fz / vabs, vabs > 0), (0, True))
            fx[j] = coul * del_vx + bx * del_vx
            fy[j] = coul * del_vy + bx * del_vy
            F = jac.T * sp.Matrix([fx[j], fy[j], fz])
            kz = kz0
        else:
            F = sp.zeros(3, 1)
            kz = 0
        xdot[3 + j] = kz * va[2]
        for i in range(3):
            e = S[f"e_{i + 1}_{j + 1}"]
            xdot[6 + 3 * j + i] = (
                -x[15 + 3 * j + i] - ba * x[6 + 3 * j + i] - F[i] + nmod * e
            ) / ma
            xdot[15 + 3 * j + i] = x[6 + 3 * j + i] / cm
            xdot[24 + 3 * j + i] = x[6 + 3 * j + i]
    xdot[0] = -(bs / ms * x[0]) + sum(fx) / ms
    xdot[1] = -(bs / ms * x[1]) + sum(fy) / ms
    torque = (
        -x[33] * sum(fy)
        + x[34] * sum(fx)
        + sum(a[j] * fy[j] for j in range(3))
        - sum(b[j] * fx[j] for j in range(3))
    )
    xdot[2] = -(bi / inertia * x[2]) + torque / inertia
    xdot[33], xdot[34], xdot[35] = x[0], x[1], x[2]
    return xdot


def _names() -> list[str]:
    names = ["vx", "vy", "omega"] + [f"Fcz{j + 1}" for j in range(3)]
    for block in ("v", "Fcm", "z"):
        names += [f"{block}{i + 1}{j + 1}" for j in range(3) for i in range(3)]
    return names + ["x", "y", "theta"]


_STATES = _names()
