"""Steps per cycle over a long run: does the step size creep as the pose grows?

Run ``python benchmarks/step_creep.py [SEGMENTS]`` (default 8): the thesis's combined case
advanced 10 s at a time on one ``Stepper``; each line gives the steps, rejected steps and
right-hand side evaluations per cycle of that segment.  A converged step-size rule gives the
same numbers in every segment.
"""

from __future__ import annotations

import sys

from frictionstage import EllipticalDrive, Problem, Stepper


def main(segments: int = 8) -> None:
    pb = Problem.from_preset("thesis").replace(drive=EllipticalDrive((75, 135, 15)))
    stepper = Stepper(pb)
    cycles = round(10.0 / pb.period)
    before = dict(stepper.statistics)
    for _ in range(segments):
        stepper.advance(10.0)
        now = stepper.statistics
        per = {k: (now[k] - before[k]) / cycles for k in now}
        print(
            f"t = {stepper.time:5.0f} s: {per['steps']:.3f} steps, "
            f"{per['rejected_steps']:.3f} rejected, {per['rhs_evaluations']:.2f} RHS per cycle; "
            f"x = {stepper.pose[0]:.4e} m",
            flush=True,
        )
        before = dict(now)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 8)
