"""Convergence of the default tolerance over long runs, and its cost.

For each thesis case, runs of 0.1 s (100 cycles) and 10 s (10,000 cycles) at the default
``rtol`` and at tighter ones, against a reference at ``rtol = 1e-13``; prints the pose
error relative to the motion (rotation taken at the actuator radius) and the wall time of
each run relative to the default's, measured in the same run.

    python benchmarks/convergence.py            # 10 s runs (about a minute)
    python benchmarks/convergence.py --quick    # 1 s runs
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from frictionstage import DEFAULT_RTOL, EllipticalDrive, Problem, simulate
from frictionstage.simulate import final_pose

CASES = {"linear": (60, 60, 60), "rotation": (90, 210, 330), "combined": (75, 135, 15)}


def run(problem: Problem, duration: float, rtol: float) -> tuple[np.ndarray, float]:
    pb = problem.with_values({"solver.rtol": rtol, "solver.sample_interval": duration})
    simulate(pb, 1e-3, keep_samples=False)  # load the compiled core first
    t0 = time.perf_counter()
    f = final_pose(simulate(pb, duration, keep_samples=False))
    return np.array([f["x_m"], f["y_m"], f["theta_rad"]]), time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 s runs instead of 10 s")
    args = ap.parse_args()
    long = 1.0 if args.quick else 10.0
    ra = Problem.from_preset("thesis").parameters.actuator_radius
    print(f"default rtol {DEFAULT_RTOL:g}; reference rtol 1e-13")
    print("| case | duration [s] | rtol | error / motion | time / default's |")
    print("|---|---|---|---|---|")
    for name, dirs in CASES.items():
        problem = Problem.from_preset("thesis").replace(drive=EllipticalDrive(dirs))
        for duration in (0.1, long):
            ref, _ = run(problem, duration, 1e-13)
            motion = max(math.hypot(*ref[:2]), ra * abs(ref[2]))
            _, t_default = run(problem, duration, DEFAULT_RTOL)
            for rtol in (DEFAULT_RTOL, 1e-9, 1e-10, 1e-12):
                pose, wall = run(problem, duration, rtol)
                err = max(math.hypot(*(pose[:2] - ref[:2])), ra * abs(pose[2] - ref[2]))
                print(
                    f"| {name} | {duration:g} | {rtol:g} | {err / motion:.2e} | "
                    f"{wall / t_default:.2f} |"
                )


if __name__ == "__main__":
    main()
