"""The stage's bond graph as a model of the compiled core (``--model bondgraph``): the
thesis cases against the independent reference of the thesis code."""

import math

import numpy as np
import pytest

from frictionstage import EllipticalDrive, ParameterError, Problem, energy_balance_of, simulate
from frictionstage.simulate import final_pose
from reference import reference_run

CASES = {"linear": (60, 60, 60), "rotation": (90, 210, 330), "combined": (75, 135, 15)}


@pytest.mark.parametrize("name", list(CASES))
def test_bondgraph_model_agrees_with_the_reference(thesis, name):
    drive = EllipticalDrive(CASES[name])
    pb = Problem(parameters=thesis, drive=drive).with_values({"model.equations": "bondgraph"})
    ds = simulate(pb, 3e-3)
    assert ds.attrs["model_friction"] == "thesis"
    _, ref, _ = reference_run(thesis, drive, 3e-3)
    r = ref[-1]
    f = final_pose(ds)
    ra = thesis.actuator_radius
    motion = max(math.hypot(r[33], r[34]), ra * abs(r[35]))
    err = max(math.hypot(f["x_m"] - r[33], f["y_m"] - r[34]), ra * abs(f["theta_rad"] - r[35]))
    assert err < 1e-6 * motion  # the check asks 1e-5
    e = energy_balance_of(ds)
    assert abs(e.unexplained_residual_J) < 1e-8 * e.input_work_J
    # the graph's equations ran (not the hand ones): free flight was integrated, not solved
    assert int(ds.solver_statistics.sel(statistic="free_flight_phases")) == 0


@pytest.mark.slow  # compiles the exact-kinematics graph core
def test_exact_kinematics_graph_equals_the_hand_model(thesis):
    drive = EllipticalDrive((90, 210, 330))
    base = Problem(parameters=thesis, drive=drive).with_values(
        {"model.kinematics": "exact", "solver.rtol": 1e-11}
    )
    hand = simulate(base, 5e-3)
    graph = simulate(base.with_values({"model.equations": "bondgraph"}), 5e-3)
    np.testing.assert_allclose(graph.theta_rad.values, hand.theta_rad.values, rtol=1e-8, atol=1e-15)
    assert energy_balance_of(graph).lever_arm_mismatch_J == 0.0


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ({"model.friction": "lugre"}, "friction must be 'thesis'"),
        ({"model.tripod": "nonlinear"}, "tripod must be 'linear'"),
        (
            {
                "parameters.actuator_angles_deg": [0, 90, 180, 270],
                "drive.directions_deg": [0, 0, 0, 0],
            },
            "three actuators",
        ),  # fmt: skip
    ],
)
def test_graph_model_refuses_what_it_does_not_model(thesis, values, match):
    with pytest.raises(ParameterError, match=match):
        Problem(parameters=thesis).with_values({"model.equations": "bondgraph", **values})
