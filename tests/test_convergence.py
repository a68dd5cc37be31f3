"""Converged defaults over long runs: 10 s (10,000 cycles) of each thesis case at the
default tolerance ends within 1e-6 relative of the converged answer."""

import math

import numpy as np
import pytest

from frictionstage import EllipticalDrive, Problem, simulate
from frictionstage.simulate import final_pose

CASES = {"linear": (60, 60, 60), "rotation": (90, 210, 330), "combined": (75, 135, 15)}


def _pose(problem, rtol):
    pb = problem.with_values({"solver.rtol": rtol, "solver.sample_interval": 10.0})
    f = final_pose(simulate(pb, 10.0, keep_samples=False))
    return np.array([f["x_m"], f["y_m"], f["theta_rad"]])


@pytest.mark.parametrize("name", list(CASES))
def test_ten_seconds_at_the_default_tolerance_are_converged(thesis, name):
    problem = Problem(parameters=thesis, drive=EllipticalDrive(CASES[name]))
    default = _pose(problem, problem.solver.rtol)
    tight = _pose(problem, 1e-12)
    tighter = _pose(problem, 1e-13)
    ra = thesis.actuator_radius
    # the motion: translation, and rotation taken at the actuator radius
    motion = max(math.hypot(*tight[:2]), ra * abs(tight[2]))
    assert motion > 1e-3  # 10,000 cycles: millimetres

    def distance(a, b):
        return max(math.hypot(*(a[:2] - b[:2])), ra * abs(a[2] - b[2]))

    # the reference has converged far below the claim ...
    assert distance(tight, tighter) < 1e-8 * motion
    # ... and the default lands within 1e-6 relative of it
    assert distance(default, tight) < 1e-6 * motion
