"""The pose controller's own contract: a controller rebuilt on a model and warm-started from
a run's readings and commands is in the state the original reached."""

import numpy as np
import pytest

from frictionstage import Problem
from frictionstage.control.closedloop import loop_problems, make_controller, run_closed_loop


def test_warm_start_reproduces_the_observer_of_the_run():
    # light bearings: a coasting model, one command per cycle (no held drives)
    plant = Problem.from_preset("thesis").with_values({"parameters.bearing_damping": 100.0})
    plant, model, settings = loop_problems(plant)
    ctrl = make_controller(model, settings)
    assert ctrl.coasting
    n = 30
    ds = run_closed_loop(plant, (1e-4, 5e-5, 5e-4), n, controller=ctrl, refit=False)
    readings = ds.records.measured_pose.values[:n]  # the readings the controller was given
    history = ctrl.history
    assert [h[0] for h in history] == list(range(n))  # every cycle's command is kept
    other = ctrl.with_model(ctrl.model)
    # the original's last call observed reading n - 1, then gave cycle n - 1's command
    other.warm_start(readings, history[:-1])
    assert other.history == history[:-1]
    for a, b in zip(ctrl.axes, other.axes, strict=True):
        scale = max(abs(a.x), 1e-12)
        assert abs(a.x - b.x) <= 1e-12 * scale
        assert b.c == pytest.approx(a.c, rel=1e-9, abs=1e-18)
        np.testing.assert_allclose(b.cov, a.cov, rtol=1e-9, atol=1e-30)
    # with that command applied as well, its memory and its next decision are the same
    ref = np.array([1e-4, 5e-5, 5e-4])
    for a, b, u in zip(ctrl.axes, other.axes, history[-1][2], strict=True):
        b.applied(u)
        assert b.pending() == pytest.approx(a.pending(), rel=1e-9, abs=1e-18)
        assert b.control(float(ref[0])) == pytest.approx(a.control(float(ref[0])), rel=1e-9)


def test_warm_start_without_history_starts_at_the_reading():
    plant, model, settings = loop_problems(Problem.from_preset("thesis"))
    ctrl = make_controller(model, settings)
    ctrl.warm_start(np.array([[1e-6, 0.0, 0.0]]), [])
    assert ctrl.axes[0].x == pytest.approx(1e-6)
    assert ctrl.history == []
