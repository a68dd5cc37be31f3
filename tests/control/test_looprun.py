"""A closed-loop run is one typed result: what ran as objects, its records as a dataset,
its summary computed from them, and a file that reads back as the same run."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import xarray as xr

from frictionstage import Problem
from frictionstage.control import LoopRun, PositionSensor, Window, move
from frictionstage.control.loopsummary import loop_summary


@pytest.fixture(scope="module")
def run():
    plant = Problem.from_preset("thesis")
    model = plant.with_values(
        {"parameters.bearing_damping": 2.0 * plant.parameters.bearing_damping}
    )
    sensor = PositionSensor(noise_rms=2e-10, seed=4)
    return move(plant, (2e-5, -1e-5, 1e-4), model=model, sensor=sensor, max_cycles=40)


def test_what_ran_is_held_as_objects(run):
    assert isinstance(run, LoopRun)
    assert isinstance(run.plant, Problem) and isinstance(run.model, Problem)
    assert run.model.parameters.bearing_damping == 2.0 * run.plant.parameters.bearing_damping
    assert run.sensor == PositionSensor(noise_rms=2e-10, seed=4)
    assert run.window == Window()
    s = run.summary()
    # the summary names the difference between plant and model it was given
    assert set(s["plant_differs_from_model"]) == {"parameters.bearing_damping"}
    assert s["sensor"]["noise_rms"] == 2e-10
    assert s["target"] == {"x_m": 2e-5, "y_m": -1e-5, "theta_rad": 1e-4}


def test_the_summary_is_computed_from_the_records(run):
    s = run.summary()
    err = run.records.error.values
    assert s["cycles_run"] == run.records.sizes["cycle"] - 1
    assert s["final_error"]["x_m"] == err[-1, 0]
    # the error is the true pose minus the target, row by row
    np.testing.assert_array_equal(
        err, run.records.true_pose.values - run.records.target_pose.values
    )
    assert sum(s["phases"].values()) == s["cycles_run"]
    # the outcome is the loop's summary with the move's own items
    again = loop_summary(run, 20)
    assert {k: s[k] for k in again} == json.loads(json.dumps(again))


def test_the_dataset_written_to_a_file_reads_back_as_the_same_run(run, tmp_path):
    path = tmp_path / "run.nc"
    run.to_dataset().to_netcdf(path)
    with xr.open_dataset(path) as ds:
        back = LoopRun.from_dataset(ds.load())
    assert back.summary() == run.summary()
    assert back.plant == run.plant and back.model == run.model
    assert back.window == run.window and back.sensor == run.sensor
    assert back.fits == run.fits and back.checks == run.checks
    xr.testing.assert_identical(back.records, run.records)


def test_the_old_dataset_access_warns_and_still_answers(run):
    with pytest.warns(DeprecationWarning, match="LoopRun"):
        old = json.loads(run.attrs["summary"])
    assert old == run.summary()
    with pytest.warns(DeprecationWarning, match=r"\.records\.error"):
        np.testing.assert_array_equal(run.error.values, run.records.error.values)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert run["error"].shape == run.records.error.shape  # indexing is the records'
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        run.nonsense  # noqa: B018


def test_the_drive_directions_have_the_drive_fields_name_and_the_old_one_warns(run, tmp_path):
    """``direction_deg`` is the stage's direction of motion in every result; the records
    name the actuators' drive directions as the drive does, ``directions_deg``."""
    assert "direction_deg" not in run.records
    assert run.records.directions_deg.dims == ("cycle", "actuator")
    with pytest.warns(DeprecationWarning, match="'direction_deg' is deprecated.*'directions_deg'"):
        old = run["direction_deg"]
    xr.testing.assert_identical(old, run.records.directions_deg)
    with pytest.warns(DeprecationWarning, match="'direction_deg' is deprecated"):
        xr.testing.assert_identical(run.direction_deg, run.records.directions_deg)
    # a run written by an earlier version reads back under the current name
    ds = run.to_dataset().rename({"directions_deg": "direction_deg"})
    with pytest.warns(DeprecationWarning, match="deprecated names direction_deg .*directions_deg"):
        back = LoopRun.from_dataset(ds)
    xr.testing.assert_identical(back.records, run.records)
