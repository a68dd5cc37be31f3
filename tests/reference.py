"""An independent reference for the compiled core: the plain ``d77.m`` transcription
(:func:`frictionstage.engine.model.rhs_reference`) integrated by SciPy's DOP853 at tight
tolerance, with each contact switch located by SciPy's own event machinery (terminal
events, restart in the new mode).  Slow, simple, and sharing no code with the compiled
integrator beyond the parameter and drive objects.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from frictionstage.engine.model import rhs_reference
from frictionstage.kinematics import thesis_jacobian


def reference_run(params, drive, duration, *, rtol=1e-12, max_step=None, t_eval=None):
    """Return (t, x) sampled at ``t_eval`` (36 states) and the list of switch times."""
    coeffs = drive.coefficients(params)
    j3 = thesis_jacobian(params.element_positions(), params.tip_length)[2]
    period = drive.period
    max_step = max_step or period / 50
    scale = np.full(36, 1e-5)
    scale[0:3] = 1e-3
    scale[3:6] = 100.0
    scale[6:15] = 0.1
    scale[15:24] = 1e3
    atol = rtol * scale
    mode = np.zeros(3, dtype=int)
    t, x = 0.0, np.zeros(36)
    ts, xs, switches = [], [], []
    t_eval = np.asarray(t_eval) if t_eval is not None else np.array([duration])

    def make_event(j):
        def ev(_t, y):
            return j3 @ y[24 + 3 * j : 27 + 3 * j] - params.gap

        ev.terminal = True
        ev.direction = -1.0 if mode[j] else 1.0
        return ev

    while t < duration:
        events = [make_event(j) for j in range(3)]
        sel = t_eval[(t_eval > t) | ((t_eval == t) & (t == 0.0))]
        sol = solve_ivp(
            lambda tt, yy: rhs_reference(tt, yy, params, coeffs, mode),
            (t, duration),
            x,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            max_step=max_step,
            events=events,
            dense_output=True,
        )
        t_stop = sol.t[-1]
        keep = sel[sel <= t_stop]
        if keep.size:
            ts.append(keep)
            xs.append(sol.sol(keep).T)
        x = sol.y[:, -1].copy()
        if sol.status == 1:
            # SciPy stops at the first event; tips that switch at the same instant (to
            # rounding) are set from their own height and its slope there.
            hit = []
            for j in range(3):
                g = j3 @ x[24 + 3 * j : 27 + 3 * j] - params.gap
                gd = j3 @ x[6 + 3 * j : 9 + 3 * j]
                near = abs(g) <= 1e-7 * params.gap
                new = int(g > 0) if not near else int(gd > 0)
                if sol.t_events[j].size:
                    new = 1 - mode[j]
                if new != mode[j]:
                    hit.append(j)
                    mode[j] = new
            switches.append((t_stop, tuple(hit)))
        t = t_stop
    return np.concatenate(ts), np.concatenate(xs), switches
