"""A thesis case simulated from the bond graph agrees with the independent reference."""

import numpy as np
import pytest

from frictionstage import EllipticalDrive
from frictionstage.bondgraph import simulate_graph
from reference import reference_run

CASES = {"linear": (60, 60, 60), "rotation": (90, 210, 330), "combined": (75, 135, 15)}


@pytest.mark.parametrize(
    "name",
    [
        "combined",
        pytest.param("linear", marks=pytest.mark.slow),
        pytest.param("rotation", marks=pytest.mark.slow),
    ],
)
def test_3ms_from_the_graph_agrees_with_the_reference(stage_compiled, thesis, name):
    drive = EllipticalDrive(CASES[name])
    samples = np.linspace(0.0, 3e-3, 7)
    run = simulate_graph(stage_compiled, thesis, drive, 3e-3, rtol=1e-12, t_eval=samples)
    t_ref, x_ref, switches = reference_run(thesis, drive, 3e-3, t_eval=samples)
    np.testing.assert_array_equal(run.t, t_ref)
    # the pose: 1e-6 relative to its size (it agrees to ~1e-12)
    pose, pose_ref = run.y[:, 33:36], x_ref[:, 33:36]
    assert np.abs(pose - pose_ref).max() <= 1e-6 * np.abs(pose_ref).max()
    # every state, relative to its typical magnitude
    scale = np.array([run.model.derived.state_info[s].scale for s in run.names[:36]])
    assert np.abs(run.y[:, :36] - x_ref).max(axis=0).max() <= 1e-6 * scale.max()
    assert np.all(np.abs(run.y[:, :36] - x_ref) <= 1e-6 * scale)
    # the same contact switches, to 1e-12 s
    assert len(run.switches) == len(switches)
    for (t_a, js_a), (t_b, js_b) in zip(run.switches, switches, strict=True):
        assert abs(t_a - t_b) < 1e-12 and js_a == js_b
