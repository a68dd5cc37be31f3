"""Identification inside the closed loop: the controller's model fitted to the run's own
record when its replay and the sensor disagree beyond the sensor's noise (the plant and the
model apart, the plant never seen by the controller)."""

import math

import numpy as np
import pytest

from frictionstage import Problem
from frictionstage.control.closedloop import PositionSensor, loop_problems, move, track_circle
from frictionstage.control.loopfit import CHI2_LIMIT, fit_record, replay

STANDARD = (1e-4, 5e-5, 5e-4)


def _summary(ds):
    return ds.summary()


@pytest.fixture(scope="module")
def thesis_problem():
    return Problem.from_preset("thesis")


def _taken(s):
    return [f for f in s["model_fits"] if f["taken"]]


def _check_record_of_a_fit(fit):
    """What the summary says of a fit: when, what (from, to, bounds, error), how well."""
    assert fit["cycle"] >= 1
    assert fit["reason"]
    assert fit["chi2_before"] > CHI2_LIMIT >= fit["chi2_after"]
    assert len(fit["rms_residual_before"]) == 3 and len(fit["rms_residual_after"]) == 3
    assert max(fit["rms_residual_after"][:2]) < max(fit["rms_residual_before"][:2]) or (
        fit["rms_residual_after"][2] < fit["rms_residual_before"][2]
    )
    for change in fit["changed"].values():
        assert change["low"] <= change["to"] <= change["high"]
        assert change["from"] != change["to"]
        assert change["relative_sigma"] >= 0.0
    assert fit["replays"] > 0 and "seconds" in fit  # its time is for benchmarks/
    assert "model" not in fit  # the TOML stays in the dataset's attrs


# ---------------------------------------------------------------------- no fit
def test_a_plant_equal_to_the_model_triggers_no_fit(thesis_problem):
    """The record is checked, and it agrees with the model within the sensor's noise."""
    ds = move(thesis_problem, STANDARD, sensor=PositionSensor(noise_rms=5e-10, seed=3))
    s = _summary(ds)
    assert s["settled"]
    assert s["model_fits"] == []
    assert s["model_refit"] is None
    assert s["model_checks"], "the record was checked"
    for check in s["model_checks"]:
        assert check["chi2_per_reading"] < CHI2_LIMIT
        assert check["beyond_noise"] is False


def test_refit_off_keeps_the_model(thesis_problem):
    plant = thesis_problem.with_values({"parameters.contact_stiffness": 7e6})
    s = _summary(move(plant, STANDARD, model=thesis_problem, refit=False))
    assert s["settled"]
    assert "model_fits" not in s and s["model_refit"] is None


# ---------------------------------------------------------------------- the fit itself
def test_fit_record_finds_the_parameter_that_explains_a_record(thesis_problem):
    """A record made on a hidden plant (the gap at 60 % of the model's) is explained by the
    gap alone; another record, of a stage that moved backwards, by nothing."""
    _, model, settings = loop_problems(thesis_problem)
    plant = model.with_values({"parameters.gap": 6e-6})
    rng = np.random.default_rng(0)
    dirs = 30.0 * rng.standard_normal((12, 3)) + np.array([0.0, 120.0, -120.0])
    amps = np.full((12, 3), 150.0)
    sensor = PositionSensor()
    readings = sensor.measure_many(replay(plant, dirs, amps, settings.period), rng)
    fit = fit_record(
        model, dirs, amps, readings, settings.period, sensor, amplitude=150.0
    )  # fmt: skip
    assert fit.explains
    assert list(fit.fields) == ["parameters.gap"]
    change = fit.fields["parameters.gap"]
    assert change["to"] == pytest.approx(6e-6, rel=1e-3)
    assert abs(math.log(change["to"] / 6e-6)) < 3 * change["relative_sigma"] + 1e-4
    assert fit.chi2_after < CHI2_LIMIT < fit.chi2_before
    backwards = readings.copy()
    backwards[1:] = -backwards[1:] * 3.0
    nothing = fit_record(
        model, dirs, amps, backwards, settings.period, sensor, amplitude=150.0
    )  # fmt: skip
    assert not nothing.explains


# ---------------------------------------------------------------------- the targets
def test_rotational_damping_far_below_the_models_is_fitted_and_settles(thesis_problem):
    """A plant whose rotation coasts (1 N m s under the model's 100): fitted at the first
    held drive, and the controller on a model that coasts in rotation and stops in
    translation settles the standard move (it oscillated for 488 cycles before)."""
    plant = thesis_problem.with_values({"parameters.rotational_damping": 1.0})
    s = _summary(move(plant, STANDARD, model=thesis_problem))
    assert s["settled"] and s["settle_cycles"] <= 150, s["settle_cycles"]
    fit = _taken(s)[0]
    _check_record_of_a_fit(fit)
    assert list(fit["changed"]) == ["parameters.rotational_damping"]
    assert fit["changed"]["parameters.rotational_damping"]["to"] == pytest.approx(1.0, rel=0.02)
    assert s["controller"]["coasting_model"] is True


def test_a_plant_softer_in_contact_is_fitted(thesis_problem):
    """30 % softer in contact: the contact stiffness is fitted at the first held drive; the
    move settles near the softer plant's own drive limit (94 cycles, against the model's
    70: no drive of 150 V moves it faster; benchmarks/move_bound.py)."""
    plant = thesis_problem.with_values({"parameters.contact_stiffness": 7e6})
    s = _summary(move(plant, STANDARD, model=thesis_problem))
    fit = _taken(s)[0]
    _check_record_of_a_fit(fit)
    assert fit["cycle"] <= 8
    assert list(fit["changed"]) == ["parameters.contact_stiffness"]
    assert fit["changed"]["parameters.contact_stiffness"]["to"] == pytest.approx(7e6, rel=0.01)
    assert s["settled"] and s["settle_cycles"] <= 100
    own = _summary(move(plant, STANDARD))
    assert own["drive_limit_cycles"] > 90
    assert s["settle_cycles"] <= own["drive_limit_cycles"] + 5


def test_track_at_the_1um_gap(thesis_problem):
    """The thesis's 1 um gap (plant and model alike): the circle within 5 nm RMS (68 nm
    before: the rest-position term of the MPC lagged the circle), with no fit."""
    p = thesis_problem.with_values({"parameters.gap": 1e-6})
    ds = track_circle(p, 50e-6, 0.5)
    s = _summary(ds)
    assert s["rms_error_m"] <= 5e-9, s["rms_error_m"]
    assert s["within_max_error"]
    assert s["model_fits"] == []


def test_track_with_the_plant_alone_at_the_1um_gap(thesis_problem):
    """The plant at 1 um under a model at 10 um: the gap is fitted after the first cycle;
    from then on the circle is tracked within 5 nm RMS.  (The first cycle, planned on the
    model, moves the plant twice as far: 0.49 um of error, 22 nm RMS over the 500 cycles
    on its own.)"""
    plant = thesis_problem.with_values({"parameters.gap": 1e-6})
    s = _summary(track_circle(plant, 50e-6, 0.5, model=thesis_problem))
    fit = _taken(s)[0]
    _check_record_of_a_fit(fit)
    assert fit["cycle"] <= 2
    assert fit["changed"]["parameters.gap"]["to"] == pytest.approx(1e-6, rel=0.01)
    assert s["rms_error_after_first_5_cycles_m"] <= 5e-9


UNSEEN = {
    "friction coefficient 0.15": {"parameters.friction_coefficient": 0.15},
    "gap 13 um": {"parameters.gap": 1.3e-5},
    "transformer modulus 6.5": {"parameters.transformer_modulus": 6.5},
    "bearings 300, rotation 3": {
        "parameters.bearing_damping": 300.0,
        "parameters.rotational_damping": 3.0,
    },
    "elements' damping 2000": {"parameters.element_damping": 2000.0},
}


@pytest.mark.parametrize("case", list(UNSEEN))
def test_the_standard_move_fits_what_differs(thesis_problem, case):
    """Plants unlike the model in one or two parameters, with a noisy sensor: the fit names
    those parameters and finds their values, and the move settles."""
    changes = UNSEEN[case]
    plant = thesis_problem.with_values(changes)
    sensor = PositionSensor(noise_rms=5e-10, seed=1)
    s = _summary(move(plant, STANDARD, model=thesis_problem, sensor=sensor))
    assert s["settled"] and s["settle_cycles"] <= 150
    fit = _taken(s)[0]
    _check_record_of_a_fit(fit)
    assert sorted(fit["changed"]) == sorted(changes)
    for field, value in changes.items():
        assert fit["changed"][field]["to"] == pytest.approx(value, rel=0.02)


def test_tracking_refines_its_commands_on_the_full_model(thesis_problem):
    """The thesis's stage, plant and model alike: the reduced model alone left 2.2 nm RMS;
    each command refined on the full model leaves a fraction of a nanometre."""
    s = _summary(track_circle(thesis_problem, 50e-6, 0.5))
    assert s["rms_error_m"] <= 0.5e-9, s["rms_error_m"]
    assert s["model_fits"] == []


def test_a_tracking_plant_that_coasts_is_fitted_and_tracked(thesis_problem):
    """Bearings far lighter than the model's on the plant alone (it coasts where the model
    stops): fitted within the first cycles; the controller on the fitted model looks as far
    ahead along the circle as it needs, and tracks it (28 nm RMS when it saw two rows)."""
    plant = thesis_problem.with_values(
        {"parameters.bearing_damping": 300.0, "parameters.rotational_damping": 3.0}
    )
    ds = track_circle(plant, 50e-6, 0.5, model=thesis_problem)
    s = _summary(ds)
    fits = _taken(s)
    assert fits[0]["cycle"] <= 4
    fitted = ds.fitted_model
    assert fitted.parameters.bearing_damping == pytest.approx(300.0, rel=0.02)
    assert fitted.parameters.rotational_damping == pytest.approx(3.0, rel=0.05)
    assert s["controller"]["coasting_model"] is True
    assert s["rms_error_after_first_5_cycles_m"] <= 5e-9
