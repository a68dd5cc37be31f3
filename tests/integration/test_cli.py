"""The command-line tool, run as a user would (a subprocess), and its bad-input answers."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

CLI = [sys.executable, "-m", "frictionstage.cli"]


def run(*args, cwd=None):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_simulate_writes_summary_and_trajectory(tmp_path):
    out = tmp_path / "run"
    r = run(
        "simulate",
        "--directions",
        "60",
        "60",
        "60",
        "--duration",
        "2e-3",
        "--set",
        "gap=1e-6",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    for key in ("x_m", "y_m", "theta_rad", "vx_m_s", "vy_m_s", "omega_rad_s"):
        assert key in s["final"]
    assert abs(s["direction_deg"] - 60.0) < 1e-9
    assert s["contact_periods"] == [2, 2, 2]
    for key in ("steps", "rhs_evaluations", "events", "rtol", "wall_time_s"):
        assert key in s["solver"]
    for key in ("input_work_J", "balance_residual_J", "stored_change_J"):
        assert key in s["energy"]
    assert s["parameters"]["gap"] == 1e-6
    assert s["model"]["friction"] == "thesis"
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == [
        "time_s",
        "x_m",
        "y_m",
        "theta_rad",
        "vx_m_s",
        "vy_m_s",
        "omega_rad_s",
        "contact_force_1_N",
        "contact_force_2_N",
        "contact_force_3_N",
        "tip_height_1_m",
        "tip_height_2_m",
        "tip_height_3_m",
    ]
    assert len(rows) == 2001
    assert float(rows[-1]["x_m"]) == pytest.approx(s["final"]["x_m"], rel=1e-12)
    assert float(rows[1000]["time_s"]) == pytest.approx(1e-3)


def test_long_trajectory_is_written_as_percent_15g(tmp_path):
    """5,001 samples of 13 columns: the compiled formatter writes them
    (frictionstage.csvtext.use_compiled); every number is what "%.15g" writes of it (a
    15-digit decimal reads back as the double that formats to it again)."""
    from frictionstage.csvtext import COMPILED_FROM

    out = tmp_path / "run"
    r = run("simulate", "--directions", "75", "135", "15", "--duration", "5e-3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert len(lines) == 5002 and (len(lines) - 1) * 13 >= COMPILED_FROM
    for line in lines[1:]:
        assert line == ",".join("%.15g" % float(v) for v in line.split(",")), line  # noqa: UP031
    s = json.loads((out / "summary.json").read_text())
    assert float(lines[-1].split(",")[1]) == pytest.approx(s["final"]["x_m"], rel=1e-12)


def test_params_file_and_preset(tmp_path):
    toml = tmp_path / "p.toml"
    toml.write_text('preset = "thesis"\n[parameters]\ngap = 2e-6\n')
    out = tmp_path / "run"
    r = run(
        "simulate",
        "--directions",
        "90",
        "210",
        "330",
        "--duration",
        "1e-3",
        "--params",
        str(toml),
        "--sample-interval",
        "1e-4",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["parameters"]["gap"] == 2e-6


@pytest.mark.parametrize(
    "args,field",
    [
        (["--directions", "1", "2", "--duration", "1e-3"], "directions"),
        (["--directions", "1", "2", "3", "4", "--duration", "1e-3"], "directions"),
        (["--directions", "1", "2", "3", "--duration", "0"], "duration"),
        (["--directions", "1", "2", "3", "--duration", "-1"], "duration"),
        (["--directions", "1", "2", "3", "--duration", "nan"], "duration"),
        (["--directions", "1", "2", "3", "--duration", "1e-3", "--amplitude", "-1"], "amplitude"),
        (["--directions", "1", "2", "3", "--duration", "1e-3", "--rtol", "1.5"], "rtol"),
        (["--directions", "1", "2", "3", "--duration", "1e-3", "--rtol", "0"], "rtol"),
        (["--directions", "1", "2", "3", "--duration", "1e-3", "--frequency", "0"], "frequency"),
        (["--directions", "1", "2", "3", "--duration", "1e-3", "--preset", "x"], "preset"),
        (
            ["--directions", "1", "2", "3", "--duration", "1e-3", "--set", "stage_mass=-1"],
            "stage_mass",
        ),
        (
            ["--directions", "1", "2", "3", "--duration", "1e-3", "--set", "stage_inertia=0"],
            "stage_inertia",
        ),
        (["--directions", "1", "2", "3", "--duration", "1e-3", "--set", "gap=-1e-6"], "gap"),
        (
            ["--directions", "1", "2", "3", "--duration", "1e-3", "--set", "kz=nan"],
            "contact_stiffness",
        ),
        (["--directions", "1", "2", "3", "--duration", "1e-3", "--set", "bogus=1"], "bogus"),
        (
            ["--directions", "1", "2", "3", "--duration", "1e-3", "--params", "/no/such.toml"],
            "params file",
        ),
    ],
)
def test_bad_input_one_line_no_output(tmp_path, args, field):
    out = tmp_path / "out"
    r = run("simulate", *args, "--out", str(out))
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert field in lines[-1]
    assert not out.exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_malformed_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("gap = = 3\n")
    out = tmp_path / "out"
    r = run(
        "simulate",
        "--directions",
        "1",
        "2",
        "3",
        "--duration",
        "1e-3",
        "--params",
        str(bad),
        "--out",
        str(out),
    )
    assert r.returncode == 2
    assert "malformed TOML" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_existing_output_replaced_only_on_success(tmp_path):
    out = tmp_path / "out"
    r = run("simulate", "--directions", "1", "2", "3", "--duration", "1e-4", "--out", str(out))
    assert r.returncode == 0, r.stderr
    first = (out / "summary.json").read_text()
    r = run("simulate", "--directions", "1", "2", "3", "--duration", "-1", "--out", str(out))
    assert r.returncode == 2
    assert (out / "summary.json").read_text() == first
    r = run("simulate", "--directions", "4", "5", "6", "--duration", "1e-4", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "summary.json").read_text() != first


def test_folder_of_user_files_refused_and_kept(tmp_path):
    out = tmp_path / "out"
    (out / "chapter").mkdir(parents=True)
    (out / "data.csv").write_text("1,2\n")
    r = run("simulate", "--directions", "1", "2", "3", "--duration", "1e-4", "--out", str(out))
    assert r.returncode == 2
    assert "--out" in r.stderr and "data.csv" in r.stderr and "--overwrite" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["chapter", "data.csv"]


def test_out_dot_writes_into_the_current_folder(tmp_path):
    cwd = tmp_path / "here"
    cwd.mkdir()
    r = run("simulate", "--directions", "1", "2", "3", "--duration", "1e-4", "--out", ".", cwd=cwd)
    assert r.returncode == 0, r.stderr
    assert (cwd / "summary.json").exists() and (cwd / "trajectory.csv").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["here"]


def test_analyze_prints_report():
    r = run("analyze")
    assert r.returncode == 0, r.stderr
    assert "rank" in r.stdout.lower()
    r = run("analyze", "--layout", "0.05", "0", "0.05", "0", "0.05", "0")
    assert r.returncode != 0
    assert "Traceback" not in r.stderr


@pytest.mark.slow  # 15-20 s
def test_analyze_voltages_reports_ranks_for_the_given_drive(tmp_path):
    r = run("analyze", "--voltages", "--directions", "75", "135", "15", "--no-cycle-maps")
    assert r.returncode == 0, r.stderr
    assert "directions 75, 135, 15 deg" in r.stdout
    # all tips in contact: the pose is reachable in all three directions
    row = next(line for line in r.stdout.splitlines() if "all three tips in contact" in line)
    assert row.split()[11] == "3"  # the pose column
    assert "2. The per-cycle map" not in r.stdout
    dc = tmp_path / "dc.toml"
    dc.write_text(
        'preset = "thesis"\n[model]\nfriction = "stick-slip"\n'
        '[drive]\nkind = "dc"\ndirections_deg = [0.0, 0.0, 0.0]\n'
    )
    for bad, name in [
        (["--horizon", "-1"], "horizon"),
        (["--params", str(dc)], "elliptical"),
        (["--directions", "0", "0"], "directions"),
        (["--layout", "0", "120", "240"], "--layout"),
    ]:
        r = run("analyze", "--voltages", *bad)
        assert r.returncode != 0
        assert name in r.stderr and "Traceback" not in r.stderr


def test_analyze_voltages_of_a_four_actuator_stage(tmp_path):
    four = tmp_path / "four.toml"
    four.write_text(
        'preset = "thesis"\n[parameters]\nactuator_angles_deg = [0.0, 90.0, 180.0, 270.0]\n'
        '[drive]\nkind = "elliptical"\ndirections_deg = [60.0, 150.0, 240.0, 330.0]\n'
    )
    r = run("analyze", "--voltages", "--params", str(four), "--no-cycle-maps")
    assert r.returncode == 0, r.stderr
    # 6 + 10 N = 46 states, of which the 4 N = 16 invariants are not controllable
    assert "46 states of d77.m" in r.stdout and "the 12 element voltages" in r.stdout
    row = next(line for line in r.stdout.splitlines() if "all four tips in contact" in line)
    columns = row.split()
    assert (columns[8], columns[9], columns[11]) == ("30", "16", "3")  # ctrl, PBH, pose


def test_move_writes_summary_and_plots(tmp_path):
    out = tmp_path / "move"
    r = run("move", "--to", "4e-6", "2e-6", "1e-5", "--hold-cycles", "5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["settled"] is True
    assert s["settle_cycles"] <= 150
    for axis, limit in (("x_m", 1e-9), ("y_m", 1e-9), ("theta_rad", 1e-7)):
        assert abs(s["final_error"][axis]) <= limit
        assert s["max_error_while_holding"][axis] <= limit
    assert (out / "error.png").stat().st_size > 10_000
    assert (out / "drive.png").stat().st_size > 10_000
    with open(out / "trajectory.csv") as fh:
        header = fh.readline().strip().split(",")
    assert "error_x_m" in header and "amplitude_3_V" in header


def test_track_circle_cli(tmp_path):
    out = tmp_path / "track"
    r = run("track", "--circle", "5e-6", "0.05", "--periods", "0.4", "--out", str(out))
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["rms_error_m"] < 5e-8 and s["peak_error_m"] < 1e-6


def test_move_bad_target(tmp_path):
    r = run("move", "--to", "nan", "0", "0", "--out", str(tmp_path / "m"))
    assert r.returncode == 2 and "to:" in r.stderr and "Traceback" not in r.stderr


def test_model_options_on_the_command_line(tmp_path):
    out = tmp_path / "opts"
    r = run(
        "simulate",
        "--directions",
        "90",
        "210",
        "330",
        "--duration",
        "5e-3",
        "--kinematics",
        "exact",
        "--friction",
        "stick-slip",
        "--sample-interval",
        "1e-4",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    model = dict(s["model"])
    # the law's parameters as run: its defaults from the stage (mu_k = friction_coefficient)
    law = model.pop("friction_parameters")
    assert law["mu_k"] == s["parameters"]["friction_coefficient"]
    assert law["Rv"] == s["parameters"]["viscous_friction"]
    assert model == {
        "friction": "stick-slip",
        "kinematics": "exact",
        "tripod": "linear",
        "normal_contact": "state",
        "equations": "hand",
        "external_load": [0.0, 0.0, 0.0],
    }
    assert abs(s["energy"]["balance_residual_J"]) < 1e-6 * s["energy"]["input_work_J"]
    r = run(
        "simulate",
        "--directions",
        "1",
        "2",
        "3",
        "--duration",
        "1e-3",
        "--tripod",
        "bent",
        "--out",
        str(tmp_path / "bad"),
    )
    assert r.returncode == 2 and "tripod" in r.stderr and "Traceback" not in r.stderr


def test_model_table_in_params_file(tmp_path):
    toml = tmp_path / "p.toml"
    toml.write_text('preset = "thesis"\n[model]\nnormal_contact = "algebraic"\n')
    out = tmp_path / "run"
    r = run(
        "simulate",
        "--directions",
        "60",
        "60",
        "60",
        "--duration",
        "1e-3",
        "--params",
        str(toml),
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["model"]["normal_contact"] == (
        "algebraic"
    )
    bad = tmp_path / "bad.toml"
    bad.write_text("[model]\nfriction_law = 'lugre'\n")
    r = run(
        "simulate",
        "--directions",
        "60",
        "60",
        "60",
        "--duration",
        "1e-3",
        "--params",
        str(bad),
        "--out",
        str(tmp_path / "x"),
    )
    assert r.returncode == 2 and "friction_law" in r.stderr


def test_dc_drive_stick_follows_tips_and_load_stays_put(tmp_path):
    out = tmp_path / "dc"
    r = run(
        "simulate",
        "--drive",
        "dc",
        "--directions",
        "0",
        "0",
        "0",
        "--duration",
        "0.0125",
        "--frequency",
        "20",
        "--lateral-amplitude",
        "20",
        "--friction",
        "stick-slip",
        "--sample-interval",
        "1e-4",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    tip = s["tips"]["lateral_change_m"][0][0]
    assert tip > 3e-6
    # the stage follows the tip (up to the slip while the tips first press into contact)
    assert s["final"]["x_m"] == pytest.approx(tip, rel=0.01)
    out2 = tmp_path / "hold"
    r = run(
        "simulate",
        "--drive",
        "dc",
        "--directions",
        "0",
        "0",
        "0",
        "--duration",
        "0.02",
        "--lateral-amplitude",
        "0",
        "--external-load",
        "5",
        "0",
        "0",
        "--friction",
        "stick-slip",
        "--sample-interval",
        "1e-3",
        "--out",
        str(out2),
    )
    assert r.returncode == 0, r.stderr
    with open(out2 / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    xs = [float(row["x_m"]) for row in rows]
    assert abs(xs[-1]) < 1e-7 and abs(xs[-1] - xs[-5]) < 1e-12


def test_params_file_on_top_of_preset_keeps_explicit_defaults(tmp_path):
    import argparse

    from frictionstage.cli import load_problem_args

    toml = tmp_path / "p.toml"
    toml.write_text("gap = 10e-6\n")  # the thesis value, on top of the realistic preset

    def args(preset):
        return argparse.Namespace(preset=preset, params=str(toml), set=[])

    problem, _ = load_problem_args(args("realistic"))
    assert problem.parameters.gap == 10e-6
    assert problem.parameters.stage_mass == 0.5  # the realistic preset's
    assert problem.model.normal_contact == "preload"  # with the preset's model options
    assert load_problem_args(args(None))[0].parameters.stage_mass == 1.0


def test_more_bad_inputs(tmp_path):
    bad = tmp_path / "load.toml"
    bad.write_text("[model]\nexternal_load = 5\n")
    r = run(
        "simulate",
        "--directions",
        "0",
        "0",
        "0",
        "--duration",
        "1e-3",
        "--params",
        str(bad),
        "--out",
        str(tmp_path / "a"),
    )
    assert r.returncode == 2 and "external_load" in r.stderr and "Traceback" not in r.stderr
    r = run(
        "simulate",
        "--directions",
        "0",
        "0",
        "0",
        "--duration",
        "1e-3",
        "--out",
        str(tmp_path / "load.toml" / "x"),
    )
    assert r.returncode == 2 and "--out" in r.stderr
    r = run(
        "simulate",
        "--drive",
        "dc",
        "--directions",
        "0",
        "0",
        "0",
        "--duration",
        "1e-3",
        "--out",
        str(tmp_path / "b"),
    )
    assert r.returncode == 2 and "friction" in r.stderr
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_output_folder_is_a_normal_folder(tmp_path):
    out = tmp_path / "perm"
    r = run("simulate", "--directions", "0", "0", "0", "--duration", "1e-4", "--out", str(out))
    assert r.returncode == 0
    assert out.stat().st_mode & 0o055  # readable by others, as the umask allows


def test_simulate_writes_netcdf_mat_with_parameters_and_a_quick_look(tmp_path):
    import scipy.io
    import xarray as xr

    out = tmp_path / "run"
    r = run("simulate", "--directions", "75", "135", "15", "--duration", "2e-3",
            "--set", "kz=2e7", "--mat", "--netcdf", "--plot", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert (out / "quicklook.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ds = xr.open_dataset(out / "trajectory.nc")
    assert ds["x_m"].attrs["units"] == "m" and ds.sizes["time"] == 2001
    m = scipy.io.loadmat(out / "trajectory.mat", squeeze_me=True)
    assert float(m["parameters"]["contact_stiffness"]) == 2e7
    assert str(m["units"]["x_m"]) == "m" and str(m["units"]["t"]) == "s"
    legend = [str(s).strip() for s in m["event_kind_legend"]]
    assert legend[:2] == ["0: contact_end", "1: contact_start"]
    # the legend explains every code that occurs
    codes = {int(k) for k in np.atleast_1d(m["event_kind"])}
    assert codes and codes <= {int(s.split(":")[0]) for s in legend}
    np.testing.assert_array_equal(np.ravel(m["x_m"]), ds["x_m"].values)
    quiet = run("simulate", "--duration", "1e-3", "--out", str(tmp_path / "q"))
    assert quiet.returncode == 0, quiet.stderr
    assert not (tmp_path / "q" / "quicklook.png").exists()


def test_a_failed_simulate_keeps_what_it_computed_beside_the_output(tmp_path):
    """The run stops at solver.max_steps: --out is not created, OUT.failed holds the
    problem, the trajectory up to the failure and the message."""
    out = tmp_path / "run"
    r = run("simulate", "--directions", "60", "60", "60", "--duration", "2e-2",
            "--set", "solver.max_steps=100", "--out", str(out))  # fmt: skip
    assert r.returncode == 1 and "took more steps than allowed" in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()
    failed = tmp_path / "run.failed"
    assert "took more steps than allowed" in (failed / "FAILED.txt").read_text()
    with open(failed / "trajectory.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    t_stop = float(r.stderr.split("integration stopped at t = ")[1].split(" s")[0])
    t_last = float(rows[-1][0])
    # the samples run up to the failure, and no further
    assert rows[0][0] == "time_s" and 0.5 * t_stop < t_last <= t_stop
    again = run("simulate", "--params", str(failed / "problem.toml"), "--set",
                "solver.max_steps=1000000", "--out", str(tmp_path / "again"))  # fmt: skip
    assert again.returncode == 0, again.stderr


def test_a_long_run_at_the_default_interval_does_not_write_gigabytes(tmp_path, monkeypatch, capsys):
    """Beyond DEFAULT_MAX_SAMPLES at the default interval, simulate samples more coarsely
    (a 1-2-5 interval) and says so; an interval the user gave is kept."""
    from frictionstage import cli
    from frictionstage.cli import runs

    monkeypatch.setattr(runs, "DEFAULT_MAX_SAMPLES", 1000)
    assert cli.main(["simulate", "--duration", "3e-3", "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "3e+03 samples at the default interval" in err and "every 5e-06 s instead" in err
    with open(tmp_path / "a" / "trajectory.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) == 1 + 601 and float(rows[2][0]) == 5e-6
    assert cli.main(["simulate", "--duration", "3e-3", "--sample-interval", "1e-6",
                     "--out", str(tmp_path / "b")]) == 0  # fmt: skip
    assert "default interval" not in capsys.readouterr().err
    with open(tmp_path / "b" / "trajectory.csv", newline="") as fh:
        assert sum(1 for _ in fh) == 1 + 3001
    assert [runs._nice_interval(x) for x in (1e-5, 1.2e-5, 2.5e-6, 7e-6)] == [
        1e-5, 2e-5, 5e-6, 1e-5,
    ]  # fmt: skip
