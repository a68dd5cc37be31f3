"""Drive schedules: segments with their own drives, run one after the other."""

import json

import numpy as np
import pytest

from frictionstage import Problem, simulate
from frictionstage.cli import main
from frictionstage.engine.layout import EventKind
from frictionstage.params import ParameterError
from frictionstage.schedule import DriveSchedule, Segment, load_schedule, simulate_schedule
from frictionstage.stepping import Stepper

LINEAR = [60.0, 60.0, 60.0]
BACK = [120.0, 120.0, 120.0]


@pytest.fixture(scope="module")
def problem():
    return Problem.from_preset("thesis").with_values({"solver.sample_interval": 1e-5})


def _three(problem):
    return DriveSchedule.from_list(
        [
            {"cycles": 3, "drive": {"directions_deg": LINEAR}},
            {"duration": 2e-3, "rest": True},
            {"cycles": 2, "drive": {"directions_deg": BACK}},
        ]
    )


def test_a_schedule_is_the_stepper_driven_by_hand(problem):
    """The schedule's run ends where a Stepper ends whose drive is changed by hand at the
    same instants, and its samples carry their segment (a boundary sample belongs to the
    segment that starts there)."""
    ds = simulate_schedule(problem, _three(problem))
    s = Stepper(problem.with_values({"drive.directions_deg": LINEAR}))
    s.advance_cycles(3)
    s.set_drive(problem.drive.at_rest())
    s.advance(2e-3)
    s.set_drive(problem.with_values({"drive.directions_deg": BACK}).drive)
    s.advance_cycles(2)
    np.testing.assert_allclose(
        [float(ds.x_m[-1]), float(ds.y_m[-1]), float(ds.theta_rad[-1])],
        s.pose,
        rtol=1e-12,
        atol=1e-20,
    )
    assert float(ds.time[-1]) == pytest.approx(7e-3)
    seg = ds["segment"].values
    t = ds["time"].values
    assert seg[0] == 1 and seg[-1] == 3
    assert set(seg[(t > 3e-3 + 1e-9) & (t < 5e-3 - 1e-9)]) == {2}
    assert seg[np.argmin(abs(t - 3e-3))] == 2 and seg[np.argmin(abs(t - 5e-3))] == 3
    np.testing.assert_allclose(ds["segment_start_s"].values, [0.0, 3e-3, 5e-3], atol=1e-15)


def test_one_segment_is_a_plain_run(problem):
    sch = DriveSchedule((Segment(cycles=2),))
    a = simulate_schedule(problem, sch)
    b = simulate(problem, 2e-3)
    np.testing.assert_array_equal(a["states"].values, b["states"].values)


def test_at_rest_no_tip_touches_and_no_work_is_put_in(problem):
    """With every element voltage zero no tip reaches the gap: no contact starts after the
    drive stops, and the whole run's input work equals the driven segment's."""
    driven = simulate(problem.with_values({"drive.directions_deg": LINEAR}), 3e-3)
    sch = DriveSchedule.from_list(
        [{"cycles": 3, "drive": {"directions_deg": LINEAR}}, {"duration": 3e-3, "rest": True}]
    )
    ds = simulate_schedule(problem, sch)
    starts = ds["event_time"].values[ds["event_kind"].values == int(EventKind.CONTACT_START)]
    assert starts.size > 0 and starts.max() < 3e-3 + 2e-4
    work = ds["energy"].sel(energy_term="input_work_J")
    assert float(work) == pytest.approx(float(driven["energy"].sel(energy_term="input_work_J")),
                                        rel=1e-6)  # fmt: skip
    # the energy balance holds over the drive's changes
    residual = float(ds["energy"].sel(energy_term="unexplained_residual_J"))
    assert abs(residual) < 1e-7 * float(work)


def test_the_two_directions_of_a_schedule_add_as_their_geometry_says(problem):
    """60 deg then 120 deg for the same number of cycles from rest: the x components cancel
    (cos 60 + cos 120 = 0), the y components add."""
    sch = DriveSchedule.from_list(
        [
            {"cycles": 5, "drive": {"directions_deg": LINEAR}},
            {"duration": 5e-3, "rest": True},
            {"cycles": 5, "drive": {"directions_deg": BACK}},
            {"duration": 5e-3, "rest": True},
        ]
    )
    ds = simulate_schedule(problem, sch)
    x, y = float(ds.x_m[-1]), float(ds.y_m[-1])
    assert y > 0 and abs(x) < 1e-3 * y


@pytest.mark.parametrize(
    ("items", "words"),
    [
        ([{"cycles": 2, "duration": 1e-3}], "schedule[0]: give either duration"),
        ([{}], "schedule[0]: give either duration"),
        ([{"cycles": 0}], "schedule[0]: cycles: must be a positive whole number"),
        ([{"cycles": 1}, {"duration": -1.0}], "schedule[1]: duration: must be positive"),
        ([{"cycles": 1, "rest": True, "drive": {"amplitude": 1.0}}], "rest: a segment at rest"),
        ([{"cycles": 1, "speed": 3}], "unknown key 'speed'"),
        ([], "at least one segment"),
    ],
)
def test_a_bad_segment_is_refused_naming_it(items, words):
    with pytest.raises(ParameterError, match=words.replace("[", r"\[").replace("]", r"\]")):
        DriveSchedule.from_list(items)


def test_a_bad_drive_field_names_the_segment(problem):
    sch = DriveSchedule.from_list([{"cycles": 1}, {"cycles": 1, "drive": {"colour": 3}}])
    with pytest.raises(ParameterError, match=r"schedule\[1\]: drive.colour"):
        simulate_schedule(problem, sch)


def test_the_command_line_runs_a_schedule_and_repeats_it_from_its_problem_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(
        "[[schedule]]\ncycles = 2\ndrive = { directions_deg = [60.0, 60.0, 60.0] }\n"
        "[[schedule]]\nduration = 1e-3\nrest = true\n",
        encoding="utf-8",
    )
    out1, out2 = tmp_path / "a", tmp_path / "b"
    assert main(["simulate", "--schedule", str(f), "--sample-interval", "1e-5", "--netcdf",
                 "--out", str(out1)]) == 0  # fmt: skip
    assert load_schedule(out1 / "problem.toml").to_list() == load_schedule(f).to_list()
    assert main(["simulate", "--params", str(out1 / "problem.toml"), "--sample-interval", "1e-5",
                 "--out", str(out2)]) == 0  # fmt: skip
    a = json.loads((out1 / "summary.json").read_text())
    b = json.loads((out2 / "summary.json").read_text())
    assert a["final"] == b["final"] and a["duration_s"] == pytest.approx(3e-3)
    assert a["schedule"] == ["2 cycles with directions_deg = [60.0, 60.0, 60.0]", "0.001 s at rest"]
    import xarray as xr

    with xr.open_dataset(out1 / "trajectory.nc") as ds:
        assert int(ds["segment"].max()) == 2
    assert main(["simulate", "--schedule", str(f), "--duration", "1", "--out",
                 str(tmp_path / "c")]) == 2  # fmt: skip
    bad = tmp_path / "bad.toml"
    bad.write_text("[[schedule]]\ncycles = 'ten'\n", encoding="utf-8")
    assert main(["simulate", "--schedule", str(bad), "--out", str(tmp_path / "d")]) == 2


def test_a_ramp_is_its_per_cycle_stairs(problem):
    """A ramp of the amplitude from 60 V to 150 V over 6 cycles is the same run, to the bit,
    as six one-cycle segments at 75, 90, ... 150 V; the Dataset labels the ramp one segment,
    and above the contact threshold each cycle's step grows with the amplitude."""
    ramp = DriveSchedule.from_list(
        [{"cycles": 6, "drive": {"directions_deg": LINEAR}, "ramp": {"amplitude": [60.0, 150.0]}}]
    )
    stairs = DriveSchedule.from_list(
        [{"cycles": 1, "drive": {"directions_deg": LINEAR, "amplitude": 60.0 + 15.0 * k}}
         for k in range(1, 7)]
    )  # fmt: skip
    a, b = simulate_schedule(problem, ramp), simulate_schedule(problem, stairs)
    np.testing.assert_array_equal(a["states"].values, b["states"].values)
    assert a["segment_number"].size == 1 and b["segment_number"].size == 6
    assert ramp.spans(problem) == [pytest.approx(6e-3)]
    assert "ramping amplitude from 60.0 to 150.0" in a.attrs["schedule_text"]
    y = a["y_m"].values[:: round(1e-3 / 1e-5)]  # the pose at whole cycles
    steps = np.diff(y)
    assert np.all(np.diff(steps[1:]) > 0)  # (the first cycle starts from rest)
    np.testing.assert_allclose(
        a["element_voltage_V"].values.max(axis=(1, 2))[-50:].max(),
        b["element_voltage_V"].values.max(axis=(1, 2))[-50:].max(),
    )


@pytest.mark.parametrize(
    "segment,match",
    [
        ({"duration": 1e-3, "ramp": {"amplitude": [0.0, 1.0]}}, "give cycles"),
        ({"cycles": 2, "rest": True, "ramp": {"amplitude": [0.0, 1.0]}}, "at rest ramps nothing"),
        ({"cycles": 2, "ramp": {"amplitude": [0.0]}}, "from, to"),
        ({"cycles": 2, "ramp": {"amplitude": [0.0, "x"]}}, "from, to"),
        ({"cycles": 2, "drive": {"amplitude": 1.0}, "ramp": {"amplitude": [0.0, 1.0]}},
         "give it once"),
    ],
)  # fmt: skip
def test_a_bad_ramp_is_one_line_naming_it(segment, match):
    with pytest.raises(ParameterError, match=match):
        DriveSchedule.from_list([segment])


def test_a_ramp_of_a_per_actuator_field_and_a_bad_value_named(problem):
    ramp = DriveSchedule.from_list(
        [{"cycles": 2, "ramp": {"directions_deg": [[0.0, 0.0, 0.0], [90.0, 90.0, 90.0]]}}]
    )
    (_, first), (_, second) = ramp.plan(problem)
    assert first.directions_deg == (45.0, 45.0, 45.0) and second.directions_deg == (90.0,) * 3
    bad = DriveSchedule.from_list([{"cycles": 2, "ramp": {"amplitude": [0.0, -10.0]}}])
    with pytest.raises(ParameterError, match=r"schedule\[0\]: .*amplitude"):
        bad.plan(problem)
