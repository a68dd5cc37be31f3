"""The experiment file: CSV and NetCDF channels, a simulated trajectory.csv as a pose
channel, and bad files answered with one line that names the field."""

import numpy as np
import pytest

from frictionstage.identify import load_experiments, parse_experiments
from frictionstage.identify.parameters import parse_free
from frictionstage.params import ParameterError
from frictionstage.problem import Problem

POSE = {"kind": "pose", "time_s": [1e-4, 2e-4], "x_m": [0.0, 1e-9], "sigma": {"x_m": 1e-9}}


def one(channel=None, **experiment):
    return {"experiment": [{"name": "e", "channel": [channel or POSE], **experiment}]}


def test_csv_and_netcdf_channels(tmp_path):
    import xarray as xr

    (tmp_path / "pose.csv").write_text(
        "# a comment line\ntime_s,x_m,y_m,extra\n1e-4,1e-9,2e-9,7\n2e-4,3e-9,4e-9,8\n"
    )
    t = np.array([1e-4, 2e-4, 3e-4])
    ds = xr.Dataset(
        {"theta_rad": ("time", [1e-8, 2e-8, 3e-8], {"units": "rad"})},
        coords={"time": ("time", t, {"units": "s"})},
    )
    ds.to_netcdf(tmp_path / "pose.nc")
    (tmp_path / "stage.toml").write_text("preset = 'thesis'\n[parameters]\ngap = 5e-6\n")
    (tmp_path / "exp.toml").write_text(
        """
params = "stage.toml"
set = { kz = 9e6 }
[[experiment]]
name = "a"
set = { "drive.directions_deg" = [60, 60, 60] }
duration = 1e-3
[[experiment.channel]]
kind = "pose"
file = "pose.csv"
sigma = { x_m = 1e-9, y_m = 2e-9 }
[[experiment.channel]]
kind = "pose"
file = "pose.nc"
sigma = { theta_rad = 1e-8 }
"""
    )
    exps = load_experiments(tmp_path / "exp.toml")
    (e,) = exps.experiments
    assert e.problem.parameters.gap == 5e-6 and e.problem.parameters.contact_stiffness == 9e6
    assert e.problem.drive.directions_deg == (60.0, 60.0, 60.0)
    csv_ch, nc_ch = e.channels
    assert (csv_ch.name, nc_ch.name) == ("pose", "pose-2")
    assert list(csv_ch.values) == ["x_m", "y_m"] and csv_ch.values["y_m"][1] == 4e-9
    assert np.allclose(nc_ch.index["time_s"], t) and nc_ch.values["theta_rad"][2] == 3e-8
    assert e.n_data == 4 + 3 and exps.base.parameters.contact_stiffness == 9e6


def test_simulated_trajectory_csv_is_a_pose_channel(tmp_path):
    from frictionstage.cli import main

    out = tmp_path / "run"
    args = ["simulate", "--directions", "60", "60", "60", "--duration", "1e-3"]
    assert main([*args, "--sample-interval", "1e-4", "--out", str(out)]) == 0
    (tmp_path / "exp.toml").write_text(
        """
[[experiment]]
set = { "drive.directions_deg" = [60, 60, 60] }
[[experiment.channel]]
kind = "pose"
file = "run/trajectory.csv"
sigma = { x_m = 1e-9, y_m = 1e-9, theta_rad = 1e-8 }
"""
    )
    (e,) = load_experiments(tmp_path / "exp.toml").experiments
    assert e.name == "experiment-1" and e.duration == pytest.approx(1e-3)
    assert e.channels[0].n_rows == 11  # t = 0 included: the model's pose there is 0 too


BAD = [
    (one({**POSE, "kind": "position"}), "kind: expected one of pose, steps, velocity"),
    (one({**POSE, "time_s": [2e-4, 1e-4]}), "time_s: must increase; row 2"),
    (one({**POSE, "time_s": [1e-4, float("nan")]}), "time_s: row 2 is not a finite number"),
    (one({**POSE, "time_s": [-1e-4, 1e-4]}), "time_s: row 1 is before 0"),
    (one(POSE, duration=1.5e-4), "time_s: reaches 0.0002 s, after the experiment's duration"),
    (one({**POSE, "x_um": [0, 1]}),
     "x_um: only SI units are accepted (s, m, rad, m/s, rad/s, 1); give it as x_m"),
    (one({**POSE, "sigma": {}}), "sigma: missing x_m"),
    (one({**POSE, "sigma": {"x_m": -1}}), "sigma.x_m: must be a positive number [m]"),
    (one({**POSE, "sigma": {"x_m": 1e-9, "y_m": 1e-9}}), "sigma.y_m: not a value column"),
    (one({**POSE, "x_m": [0.0]}), "x_m: has 1 rows, time_s has 2"),
    (one({"kind": "pose", "time_s": [1e-4], "sigma": {}}), "no value column"),
    (one({**POSE, "colour": 1}), "colour: unknown key"),
    (one({"kind": "steps", "cycle": [1, 2.5], "dx_m": [0, 0], "sigma": {"dx_m": 1}}),
     "cycle: row 2 must be a whole cycle number"),
    (one({"kind": "velocity", "t_start_s": [2e-4], "t_end_s": [1e-4], "vx_m_s": [0],
          "sigma": {"vx_m_s": 1}}), "t_end_s: row 1 ends at 0.0001 s, not after its start"),
    (one(POSE, set={"bogus": 1}), "set: parameters.bogus: unknown parameter"),
    (one(POSE, set={"drive.amplitude": -5}), "drive.amplitude"),
    (one(POSE, validate="yes"), "validate: expected true or false"),
    (one(POSE, wibble=1), "wibble: unknown key"),
    ({"experiment": []}, "no experiment"),
    ({"experiment": [{"name": "e"}]}, "experiment 'e': no channel"),
    ({"experiment": [{"name": "e", "channel": [POSE]}, {"name": "e", "channel": [POSE]}]},
     "name: two experiments are called 'e'"),
    ({"stage": 1, "experiment": []}, "stage: unknown key"),
    (one({**POSE, "file": "nope.csv", "x_m": [0, 1]}),
     "give the columns in the file or inline, not both"),
]  # fmt: skip


@pytest.mark.parametrize(("data", "message"), BAD, ids=[m[:30] for _, m in BAD])
def test_bad_experiment_files_say_which_field_in_one_line(data, message):
    with pytest.raises(ParameterError) as info:
        parse_experiments(data, source="experiments.toml")
    text = str(info.value)
    assert message in text, text
    assert "\n" not in text and text.startswith("experiments.toml")


def test_bad_csv_and_netcdf_files(tmp_path):
    import xarray as xr

    (tmp_path / "short.csv").write_text("time_s,x_m\n1e-4,1e-9,5\n")
    (tmp_path / "um.csv").write_text("time_s,x_um\n1e-4,1\n")
    xr.Dataset({"x_m": ("time", [1.0], {"units": "um"})}, coords={"time": [1e-4]}).to_netcdf(
        tmp_path / "um.nc"
    )
    cases = {
        "missing.csv": "no such file",
        "short.csv": "row 2 has 3 fields, the header 2",
        "um.csv": "column x_um: only SI units are accepted",
        "um.nc": "column x_m: units 'um'; only SI is accepted, 'm'",
    }
    for name, message in cases.items():
        ch = {"kind": "pose", "file": name, "sigma": {"x_m": 1e-9}}
        with pytest.raises(ParameterError) as info:
            parse_experiments(one(ch), base_dir=tmp_path, source="f")
        assert message in str(info.value), (name, str(info.value))
        assert "experiment 'e' channel 'pose'" in str(info.value)


def test_bad_free_parameters():
    problem = Problem.from_preset("thesis")
    cases = {
        "bogus": "--free bogus: bogus: unknown parameter",
        "kz=1e7": "expected NAME=LO:HI",
        "kz=2e7:1e7": "the upper bound 1e+07 must exceed the lower 2e+07",
        "kz=2e7:3e7": "the start 1e+07 lies outside the bounds",
        "kz=-1:2e7:log": "log scaling needs positive bounds",
        "model.external_load[0]=0:1:log": "log scaling needs a positive start",
        "model.kinematics": "must be one number",
        "kz=1:2e7:cubic": "the scale must be log or linear",
    }
    for text, message in cases.items():
        with pytest.raises(ParameterError) as info:
            parse_free(problem, text)
        assert message in str(info.value), (text, str(info.value))


def test_measurements_are_read_only_and_travel_to_workers():
    import pickle

    (e,) = parse_experiments(one()).experiments
    with pytest.raises(ValueError):
        e.channels[0].values["x_m"][0] = 1.0
    copy = pickle.loads(pickle.dumps(e))
    assert np.array_equal(copy.channels[0].values["x_m"], e.channels[0].values["x_m"])


def test_start_of_a_parameter_that_is_not_free_is_refused():
    from frictionstage.identify import fit

    with pytest.raises(ParameterError, match="--start kz: not a free parameter"):
        fit(parse_experiments(one()), ["mu"], starts={"kz": 1e7}, scheduler="inline")
