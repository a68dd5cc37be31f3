"""Closed loop on the full hybrid plant: the standard move under disturbances, plant and
model apart, long travel in coarse and fine phases, tracking, and the API's checks."""

import json
import math

import numpy as np
import pytest

from frictionstage import EllipticalDrive, ParameterError, Problem, SolverOptions, Stepper
from frictionstage import simulate as run_simulate
from frictionstage.control.closedloop import (
    PositionSensor,
    Window,
    move,
    run_closed_loop,
    track_circle,
)
from frictionstage.control.drivemap import DriveMap, threshold_amplitude

STANDARD = (1e-4, 5e-5, 5e-4)
WINDOW = {"x_m": 1e-9, "y_m": 1e-9, "theta_rad": 1e-7}


def _summary(run):
    s = run.summary()
    assert s == json.loads(run.to_dataset().attrs["summary"]), "the dataset holds the summary"
    return s


def _assert_settled(s, within, hold=20):
    assert s["settled"], s
    assert s["settle_cycles"] <= within, s["settle_cycles"]
    assert s["hold_cycles"] >= hold
    for axis, limit in WINDOW.items():
        assert abs(s["final_error"][axis]) <= limit
        assert s["max_error_while_holding"][axis] <= limit


@pytest.fixture(scope="module")
def thesis_problem():
    return Problem.from_preset("thesis")


# ---------------------------------------------------------------------- the standard move
def test_standard_move_settles_near_the_drive_limit(thesis_problem):
    s = _summary(move(thesis_problem, STANDARD))
    _assert_settled(s, 150)
    # the drive's own limit (fewest cycles of full drive) is about 70 cycles; the
    # controller needs a few more for the fine approach, not tens
    assert 60 < s["drive_limit_cycles"] < 80
    assert s["settle_cycles"] <= s["drive_limit_cycles"] + 10
    assert s["phases"]["coarse"] > 0 and s["phases"]["fine"] > 0


PLANT_CASES = {
    "friction coefficient +5%": {"parameters.friction_coefficient": 0.21},
    "friction coefficient -5%": {"parameters.friction_coefficient": 0.19},
    "transformer modulus +5%": {"parameters.transformer_modulus": 8.4},
    "transformer modulus -5%": {"parameters.transformer_modulus": 7.6},
    "contact stiffness +30%": {"parameters.contact_stiffness": 1.3e7},
    "contact stiffness -30%": {"parameters.contact_stiffness": 0.7e7},
    "gap +5%": {"parameters.gap": 1.05e-5},
    "gap -5%": {"parameters.gap": 0.95e-5},
    "all four low together": {
        "parameters.friction_coefficient": 0.19,
        "parameters.transformer_modulus": 7.6,
        "parameters.contact_stiffness": 0.7e7,
        "parameters.gap": 1.05e-5,
    },
    "stick-slip friction": {"model.friction": "stick-slip"},
    "LuGre friction": {"model.friction": "lugre"},
}


#: The long cases (15-25 s each: a re-fit of the model on the way), run with ``-m slow``.
_LONG_PLANT_CASES = ("all four low together", "LuGre friction")


@pytest.mark.parametrize(
    "case",
    [pytest.param(c, marks=pytest.mark.slow) if c in _LONG_PLANT_CASES else c for c in PLANT_CASES],
)
def test_standard_move_with_a_plant_unlike_the_model(thesis_problem, case):
    """The controller keeps the thesis model; only the plant differs."""
    plant = thesis_problem.with_values(PLANT_CASES[case])
    ds = move(plant, STANDARD, model=thesis_problem)
    s = _summary(ds)
    _assert_settled(s, 150)
    differ = s["plant_differs_from_model"]
    assert differ, "the summary names what differs"
    for path in PLANT_CASES[case]:
        assert path in differ


@pytest.mark.parametrize("noise, seed", [(0.2e-9, 1), (0.5e-9, 2), (0.5e-9, 5)])
def test_standard_move_with_a_noisy_sensor(thesis_problem, noise, seed):
    ds = move(thesis_problem, STANDARD, sensor=PositionSensor(noise_rms=noise, seed=seed))
    s = _summary(ds)
    _assert_settled(s, 150)
    assert s["sensor"]["noise_rms"] == noise
    # the readings really are noisy: the controller held the true pose, not the reading
    measured = ds.records.measured_pose.values[-10:, 0]
    assert np.std(measured) > 0.3 * noise


def test_standard_move_on_light_bearings(thesis_problem):
    """Bearing damping 100 kg/s: the stage coasts for tens of cycles after each push."""
    p = thesis_problem.with_values({"parameters.bearing_damping": 100.0})
    s = _summary(move(p, STANDARD))
    _assert_settled(s, 150)
    assert s["controller"]["coasting_model"] is True


@pytest.mark.slow  # 15-20 s each
@pytest.mark.parametrize("load", [(0.1, 0.0, 0.0), (0.5, 0.3, 0.01)])
def test_standard_move_against_a_constant_load(thesis_problem, load):
    """A load the controller's model does not know drifts the stage a window a cycle or
    more with the drive off: the observer learns the drift (apart from the gain, which
    cannot tell it from a small, steady input) and the controller cancels it."""
    plant = thesis_problem.replace(model=thesis_problem.model.replace(external_load=load))
    s = _summary(move(plant, STANDARD, model=thesis_problem))
    _assert_settled(s, 150)
    assert "model.external_load" in s["plant_differs_from_model"]


def test_a_model_that_does_not_describe_the_plant_stops_the_drive(thesis_problem):
    """Light bearings on the plant only: it coasts where the model stops within the cycle
    (a 30-fold gain). The first held drive is short; what it does trips a fault. Without a
    re-fit of the model the drive goes off and the summary says why, instead of a run away."""
    plant = thesis_problem.with_values({"parameters.bearing_damping": 100.0})
    ds = move(plant, STANDARD, model=thesis_problem, max_cycles=60, refit=False)
    s = _summary(ds)
    assert not s["settled"]
    assert "does not describe this plant" in s["fault"]
    assert s["model_refit"] is None
    assert s["phases"]["coarse"] <= 8
    amps = ds.records.amplitude_V.values
    assert np.all(amps[9:] == 0.0)  # off after the fault


@pytest.mark.parametrize("damping", [30.0, 100.0, 1000.0])
def test_light_bearings_on_the_plant_only_are_fitted_and_settle(thesis_problem, damping):
    """The same fault, re-fitted: the model's bearing damping is fitted to the held drive
    (it finds the plant's own value, which the controller never sees), the controller is
    re-identified, warm-started from the run so far, and the move settles."""
    plant = thesis_problem.with_values({"parameters.bearing_damping": damping})
    ds = move(plant, STANDARD, model=thesis_problem)
    s = _summary(ds)
    _assert_settled(s, 150)
    refit = s["model_refit"]
    # the record disagrees with the model at the first held drive (or its fault): fitted
    assert refit["cycle"] <= 20
    assert refit["chi2_before"] > 1e6 and refit["chi2_after"] < 9.0
    fitted = refit["changed"]["parameters.bearing_damping"]
    assert fitted["from"] == thesis_problem.parameters.bearing_damping
    assert fitted["to"] == pytest.approx(damping, rel=0.02)
    assert "parameters.rotational_damping" not in refit["changed"]  # its motion was right
    assert s["fault"] is None
    if damping <= 100.0:
        assert s["controller"]["coasting_model"] is True  # the controller on the fitted model
    # the model of record is still the one given; the fitted one is kept beside it
    fitted_model = ds.fitted_model
    assert fitted_model.parameters.bearing_damping == pytest.approx(damping, rel=0.02)


def test_light_bearings_on_the_plant_with_a_noisy_sensor(thesis_problem):
    plant = thesis_problem.with_values({"parameters.bearing_damping": 100.0})
    sensor = PositionSensor(noise_rms=5e-10, seed=1)
    s = _summary(move(plant, STANDARD, model=thesis_problem, sensor=sensor))
    _assert_settled(s, 150)
    assert s["model_refit"]["changed"]["parameters.bearing_damping"]["to"] == pytest.approx(
        100.0, rel=0.05
    )


def test_refit_damping_refuses_what_no_damping_explains(thesis_problem):
    """A held drive that moved the stage backwards (or a thousand-fold beyond any damping's
    reach) is not fitted: the fault stands.  (The retired damping-only fit, kept for
    callers of the API: it says so.)"""
    from frictionstage.control.closedloop import loop_problems, refit_damping

    _, model, settings = loop_problems(thesis_problem)
    dirs = np.tile([60.0, 15.0, 0.0], (8, 1))
    amps = np.full((8, 3), 150.0)
    hold = {
        "start_cycle": 0,
        "cycles": 8,
        "start_reading": np.zeros(3),
        "ratios": {"translation": 30.0, "rotation": 1.0},
    }
    backwards = dict(hold, end_reading=np.array([-3e-4, -1.5e-4, 6e-5]))
    with pytest.warns(DeprecationWarning, match="retired"):
        assert refit_damping(model, backwards, dirs, amps, settings.period) is None
    far = dict(hold, end_reading=np.array([3.0, 1.5, 6e-5]))
    with pytest.warns(DeprecationWarning, match="retired"):
        assert refit_damping(model, far, dirs, amps, settings.period) is None
    # the same hold with the motion of a plant on 100 kg/s bearings is fitted
    plant = model.with_values({"parameters.bearing_damping": 100.0})
    st = Stepper(plant)
    st.set_elliptical(tuple(dirs[0]), tuple(amps[0]))
    st.advance_to(st.time + 8 * settings.period)
    with pytest.warns(DeprecationWarning, match="retired"):
        fit = refit_damping(model, dict(hold, end_reading=st.pose), dirs, amps, settings.period)
    assert fit is not None
    assert fit[1]["parameters.bearing_damping"]["to"] == pytest.approx(100.0, rel=1e-3)


def test_realistic_preset_settles():
    """A preloaded 30 kHz stage on light bearings whose elements ring for tens of cycles
    (and whose stickless friction cannot have the drive off: the hold keeps it balanced)."""
    s = _summary(move(Problem.from_preset("realistic"), STANDARD))
    _assert_settled(s, 3000)
    assert s["phases"]["hold"] == 0 or s["controller"]["reduced_model"]["drive_off"] != (
        "forbidden"
    )
    # its cost is recorded (and measured in benchmarks/bench_loop.py), not checked here
    assert "identification_s" in s["controller"]["reduced_model"]


# ---------------------------------------------------------------------- long travel
@pytest.mark.parametrize("kinematics", ["thesis", "exact"])
def test_long_move_coarse_then_fine(thesis_problem, kinematics):
    """6 mm and 1 mrad: thousands of cycles of held full drive (coarse), then the fine
    approach; within 1.1 times the drive's own limit."""
    p = thesis_problem.with_values({"model.kinematics": kinematics})
    s = _summary(move(p, (5e-3, 3e-3, 1e-3)))
    _assert_settled(s, 5000)
    limit = s["drive_limit_cycles"]
    assert limit > 2500
    assert s["settle_cycles"] <= 1.1 * limit
    assert s["phases"]["coarse"] > 0.9 * limit
    assert s["phases"]["fine"] >= 1


def test_held_drives_record_the_pose_of_every_cycle(thesis_problem):
    """Replaying the recorded commands one cycle at a time on a fresh plant gives the
    recorded poses (the coarse phase holds one drive over many cycles in one call)."""
    ds = move(thesis_problem, (1e-3, -4e-4, 2e-4))
    s = _summary(ds)
    assert s["settled"] and s["phases"]["coarse"] > 100
    plant = ds.plant
    stepper = Stepper(plant)
    dirs, amps = ds.records.directions_deg.values, ds.records.amplitude_V.values
    true = ds.records.true_pose.values
    worst = 0.0
    for k in range(len(true) - 1):
        stepper.set_elliptical(dirs[k], amps[k])
        stepper.advance_to((k + 1) * 1e-3)
        worst = max(worst, float(np.max(np.abs(stepper.pose - true[k + 1]))))
    # the same to rounding (a relative 1e-11 of the travel, over 500 cycles)
    assert worst < 1e-11 * float(np.max(np.abs(true)))


def test_sideways_and_rotation_far_from_the_actuators(thesis_problem):
    """Near the end of a long travel the lever arm is 0.4 m: a small correction there
    turns the stage unless the allocation counters the torque (the kinematic steering
    of the tips' contact points would fail here)."""
    p = thesis_problem.with_values({"model.kinematics": "exact"})
    start = np.array([0.28, 0.28, 0.0])
    n = p.n_actuators
    lay = Stepper(p).layout
    state = np.zeros(lay.n_physical + lay.n_extra)
    state[lay.x], state[lay.x + 1] = start[0], start[1]
    ds = run_closed_loop(
        p.replace(drive=EllipticalDrive((0.0,) * n, amplitude=0.0)),
        start + np.array([2e-6, -3e-6, 2e-6]),
        200,
        hold_cycles=20,
        initial_state=state,
    )
    s_err = np.abs(ds.records.error.values[-1])
    assert s_err[0] <= 1e-9 and s_err[1] <= 1e-9 and s_err[2] <= 1e-7


def test_a_controller_of_ones_own(thesis_problem):
    """The Controller contract: the loop runs any controller, holds its drives as asked
    and records its phases."""
    from frictionstage.control.controller import Command, Controller

    class PushThenStop(Controller):
        horizon = 1

        def reset(self, measured):
            self.calls = []

        def command(self, k, measured, reference):
            self.calls.append(k)
            if k == 0:
                return Command((0.0, 0.0, 0.0), (150.0,) * 3, hold=5, phase=0)
            return Command((0.0, 120.0, -120.0), (0.0,) * 3, hold=1, phase=2)

    c = PushThenStop()
    ds = run_closed_loop(thesis_problem, (1e-3, 0.0, 0.0), 8, controller=c)
    assert c.calls == [0, 5, 6, 7]  # one call for the five held cycles
    x = ds.records.true_pose.values[:, 0]
    assert np.all(np.diff(x[:6]) > 1e-6)
    # the drive off: the decaying elements touch once more (nanometres), then nothing
    assert 0 < x[6] - x[5] < 1e-8 and np.all(np.abs(np.diff(x[6:])) < 1e-12)
    assert list(ds.records.phase.values[:6]) == [0] * 5 + [2]
    assert ds.controller["controller"] == "PushThenStop"


def test_the_drive_map_refuses_a_preloaded_stage_at_once():
    with pytest.raises(ParameterError, match="preload"):
        DriveMap.calibrate(Problem.from_preset("realistic"), cache=False)


# ---------------------------------------------------------------------- tracking
def test_track_circle_short(thesis_problem):
    ds = track_circle(thesis_problem, 5e-6, 0.05, n_periods=0.5)
    s = _summary(ds)
    assert s["cycles"] == 25
    assert s["within_max_error"] and s["peak_error_m"] < 1e-7
    assert s["rms_error_m"] < 2e-8
    assert "tracked" in s["verdict"]


def test_track_failure_is_reported(thesis_problem):
    """A circle faster than the drive: the summary says the error exceeds the limit."""
    ds = track_circle(thesis_problem, 1e-3, 0.05, n_periods=0.2)
    s = _summary(ds)
    assert not s["within_max_error"]
    assert "exceeds --max-error" in s["verdict"]
    assert s["peak_error_m"] > 1e-5


# ---------------------------------------------------------------------- checks
def test_bad_targets_and_counts_name_the_field(thesis_problem):
    with pytest.raises(ParameterError, match="^to: "):
        move(thesis_problem, "abc")
    with pytest.raises(ParameterError, match="^to: "):
        move(thesis_problem, (float("nan"), 0.0, 0.0))
    with pytest.raises(ParameterError, match="^to: "):
        move(thesis_problem, (1.0, 2.0))
    with pytest.raises(ParameterError, match="^hold_cycles: must be a whole number"):
        move(thesis_problem, STANDARD, hold_cycles="5")
    with pytest.raises(ParameterError, match="^max_cycles: must be a whole number"):
        move(thesis_problem, STANDARD, max_cycles=2.5)
    with pytest.raises(ParameterError, match="^max_cycles: must be at least 1"):
        move(thesis_problem, STANDARD, max_cycles=0)
    with pytest.raises(ParameterError, match="^plant: expected a Problem"):
        move("thesis", STANDARD)
    with pytest.raises(ParameterError, match="^frequency: must be positive"):
        track_circle(thesis_problem, 5e-6, 0.05, frequency=0.0)
    with pytest.raises(ParameterError, match="^frequency: must be finite"):
        track_circle(thesis_problem, 5e-6, 0.05, frequency=float("nan"))
    with pytest.raises(ParameterError, match="^period: .* at least one cycle"):
        track_circle(thesis_problem, 50e-6, 1e-4)
    with pytest.raises(ParameterError, match="^n_periods: .* beyond the limit"):
        track_circle(thesis_problem, 5e-6, 0.05, n_periods=1e9)
    with pytest.raises(ParameterError, match="^sensor: expected a PositionSensor"):
        move(thesis_problem, STANDARD, sensor="0.1 nm")


def test_numpy_numbers_are_accepted(thesis_problem):
    ds = move(
        thesis_problem,
        np.array([2e-6, -1e-6, 1e-5], dtype=np.float32).astype(np.float64),
        hold_cycles=np.int64(3),
        max_cycles=np.int32(60),
        sensor=PositionSensor(noise_rms=np.float64(1e-10), seed=np.int64(3)),
        window=Window(x=np.float32(2e-9), y=2e-9, theta=1e-7),
    )
    assert _summary(ds)["settled"]


def test_a_move_that_runs_out_of_cycles_says_so(thesis_problem):
    ds = move(thesis_problem, (5e-5, 0.0, 0.0), hold_cycles=5, max_cycles=3)
    s = _summary(ds)
    assert s["cycles_run"] == 3 and not s["settled"] and s["settle_cycles"] is None
    # the last row is the pose the last cycle ended at
    assert s["final_error"]["x_m"] == pytest.approx(ds.records.true_pose.values[-1, 0] - 5e-5)
    assert ds.records.true_pose.values[-1, 0] > 5e-6


def test_travel_beyond_the_run_limit_is_refused(thesis_problem):
    with pytest.raises(ParameterError, match="^to: a move of 10 m"):
        move(thesis_problem, (10.0, 0.0, 0.0))


def test_sensor_quantises_and_draws_noise_in_order():
    s = PositionSensor(resolution=1e-10, angle_resolution=1e-9)
    m = s.measure(np.array([1.23456e-6, -7.77e-11, 3.3e-9]), np.random.default_rng(0))
    assert m[0] == pytest.approx(1.2346e-6, abs=1e-16)
    assert m[1] == pytest.approx(-1e-10, abs=1e-16)
    assert m[2] == pytest.approx(3e-9, abs=1e-16)
    noisy = PositionSensor(noise_rms=1e-9, angle_noise_rms=1e-8, seed=4)
    poses = np.random.default_rng(1).normal(size=(7, 3)) * 1e-6
    one_by_one = np.array(
        [noisy.measure(p, rng) for rng in [np.random.default_rng(4)] for p in poses]
    )
    together = noisy.measure_many(poses, np.random.default_rng(4))
    np.testing.assert_array_equal(one_by_one, together)
    with pytest.raises(ParameterError, match="resolution"):
        PositionSensor(resolution=0.0)
    with pytest.raises(ParameterError, match="noise_rms"):
        PositionSensor(noise_rms=-1.0)


# ---------------------------------------------------------------------- the drive map
def test_threshold_amplitude_is_where_contact_starts(thesis):
    a_th = threshold_amplitude(thesis, 1e3)
    opts = SolverOptions(sample_interval=1e-3)

    def contacts(amp):
        drive = EllipticalDrive((0, 0, 0), amplitude=amp)
        ds = run_simulate(Problem(parameters=thesis, drive=drive, solver=opts), 30e-3)
        return int(ds["contact_periods"].values.sum())

    # the start transient overshoots, so look only at whether contact persists
    assert contacts(0.99 * a_th) <= 3 * 3
    assert contacts(1.01 * a_th) >= 3 * 25


def test_drive_map_is_monotone_and_inverts(thesis):
    dmap = DriveMap.calibrate(thesis, cache=False, points=12)
    s = np.asarray(dmap.steps)
    assert s[0] == 0.0 and np.all(np.diff(s) >= 0) and s[-1] > 1e-6
    for step in (1e-10, 1e-9, 5e-8, 1e-6):
        a = dmap.amplitude_for_step(step)
        assert dmap.threshold < a <= dmap.max_amplitude
        if step >= dmap.steps[1]:
            assert dmap.step(a) == pytest.approx(step, rel=1e-9)
    assert math.isfinite(dmap.rotation_factor)
