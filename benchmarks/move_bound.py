"""The fewest cycles any drive at the loop's amplitude needs for a move (a lower bound).

A stage that stops within the cycle moves, per cycle, by a step that depends only on that
cycle's push directions (the amplitude at its largest: a lower one pushes less).  For any
weights ``c`` on the pose, no sequence of cycles moves ``c . delta`` faster than the largest
``c . step`` over all direction sets, so a move of ``delta`` needs at least
``c . delta / max c . step`` cycles.  The script finds ``max c . step`` on the full model
(random direction sets, then Nelder-Mead from the best four), for a few ``c``, and prints the
largest bound: for the standard move, what no controller can beat on that plant.

    python benchmarks/move_bound.py                           # the thesis and 30 % softer
    python benchmarks/move_bound.py --set contact_stiffness=7e6

Measured: the thesis stage at least 66.8 cycles (the loop settles in 73); 30 % softer in
contact (``contact_stiffness=7e6``) at least 89.4 (the loop settles in 96, its reduced
model's drive limit is 94).
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.optimize import minimize

from frictionstage import Problem, Stepper
from frictionstage.control.loopsetup import loop_problems

STANDARD = np.array([1e-4, 5e-5, 5e-4])


def bound(problem: Problem, delta: np.ndarray, *, seed: int = 1) -> float:
    """The largest lower bound on the cycles of a move of ``delta`` [m, m, rad] over a
    few weightings of the rotation against the translation."""
    _, model, settings = loop_problems(problem)
    n = model.n_actuators
    st = Stepper(model)
    st.set_elliptical(tuple(model.parameters.actuator_angles_deg), settings.max_amplitude)
    st.advance_cycles(20)
    warm = st.snapshot()

    def step(directions) -> np.ndarray:
        st.restore(warm)
        st.set_elliptical(tuple(directions), settings.max_amplitude)
        st.advance_cycles(2)
        before = st.pose
        st.advance_cycles(1)
        return st.pose - before

    best = 0.0
    for weight in (0.0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.15):
        c = np.array([delta[0], delta[1], weight * delta[2]])
        c = c / np.linalg.norm(c)
        rng = np.random.default_rng(seed)
        tries = sorted(
            ((float(step(d) @ c), d) for d in rng.uniform(-180, 180, (40, n))),
            key=lambda t: -t[0],
        )
        top = tries[0][0]
        for _, d in tries[:4]:
            r = minimize(
                lambda x, c=c: -float(step(x) @ c),
                d,
                method="Nelder-Mead",
                options={"xatol": 0.05, "fatol": 1e-12, "maxiter": 200},
            )
            top = max(top, -float(r.fun))
        cycles = float(c @ delta) / top
        print(
            f"  rotation weight {weight:<5g} largest c.step {top:.4e}: at least {cycles:.1f} cycles"
        )
        best = max(best, cycles)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    cases = (
        [dict(s.split("=", 1) for s in args.set)]
        if args.set
        else [{}, {"contact_stiffness": "7e6"}]
    )
    for changes in cases:
        problem = Problem.from_preset("thesis").with_values(
            {f"parameters.{k}": float(v) for k, v in changes.items()}
        )
        print(f"thesis {changes or ''}: the standard move {STANDARD.tolist()}")
        print(f"  => at least {bound(problem, STANDARD):.1f} cycles at full amplitude")


if __name__ == "__main__":
    main()
