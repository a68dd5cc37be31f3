"""The stepper's recorder: the trajectory of its calls as a labelled Dataset."""

import numpy as np
import pytest

from frictionstage import EllipticalDrive, ParameterError, Problem, Stepper, simulate


@pytest.fixture
def problem(thesis):
    return Problem(parameters=thesis, drive=EllipticalDrive((75.0, 135.0, 15.0)))


def test_recorded_calls_are_the_samples_of_one_simulate_run(problem):
    dt = 2e-5
    stepper = Stepper(problem)
    rec = stepper.recorder(dt)
    for _ in range(3):
        stepper.advance_cycles(1, sampler=rec)
    ds = rec.to_dataset()
    ref = simulate(problem.with_values({"solver.sample_interval": dt}), 3e-3)
    assert ds.sizes["time"] == ref.sizes["time"] == 151
    np.testing.assert_allclose(ds["time"].values, ref["time"].values, rtol=0, atol=1e-15)
    for name in ("x_m", "vy_m_s", "theta_rad", "contact_force_N", "tip_height_m", "tip_lateral_m"):
        scale = float(np.abs(ref[name]).max())
        np.testing.assert_allclose(ds[name].values, ref[name].values, atol=1e-9 * scale)
        assert ds[name].attrs["units"] == ref[name].attrs["units"]
    assert ds["x_m"].attrs["long_name"] and "problem" in ds.attrs


def test_a_call_without_the_recorder_leaves_a_gap(problem):
    stepper = Stepper(problem)
    rec = stepper.recorder(1e-4)
    stepper.advance_cycles(1, sampler=rec)
    stepper.advance_cycles(1)
    stepper.advance_cycles(1, sampler=rec)
    ds = rec.to_dataset()
    t = ds["time"].values
    assert len(t) == 22  # samples 0..10, then 20..30: the third cycle
    assert (
        np.all(np.diff(t) > 0) and t[11] == pytest.approx(2.0e-3) and t[-1] == pytest.approx(3e-3)
    )
    ref = simulate(problem.with_values({"solver.sample_interval": 1e-4}), 3e-3)
    keep = np.r_[0:11, 20:31]
    scale = float(np.abs(ref["x_m"]).max())
    np.testing.assert_allclose(ds["x_m"].values, ref["x_m"].values[keep], atol=1e-9 * scale)


def test_a_recorder_is_its_own_steppers(problem):
    a, b = Stepper(problem), Stepper(problem)
    rec = a.recorder(1e-4)
    with pytest.raises(ParameterError, match="belongs to another stepper"):
        b.advance_cycles(1, sampler=rec)
    with pytest.raises(ParameterError, match="interval"):
        a.recorder(-1.0)
