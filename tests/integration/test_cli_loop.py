"""``move`` and ``track`` as a user runs them: plant and model apart, the sensor, exit codes,
and one-line answers to bad input."""

import json
import subprocess
import sys

import pytest

CLI = [sys.executable, "-m", "frictionstage.cli"]


def run(*args):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)


def summary(out):
    return json.loads((out / "summary.json").read_text())


@pytest.mark.slow  # 15-20 s
def test_plant_flags_change_the_plant_only(tmp_path):
    out = tmp_path / "m"
    r = run(
        "move", "--to", "2e-5", "1e-5", "1e-4",
        "--set", "gap=1e-5",                     # both
        "--plant-set", "contact_stiffness=8e6",  # the plant only
        "--friction", "lugre",                   # the plant only
        "--sensor-noise", "2e-10", "--seed", "7",
        "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    s = summary(out)
    assert s["settled"] and s["settle_cycles"] <= 150
    assert s["plant"]["parameters"]["contact_stiffness"] == 8e6
    assert s["model"]["parameters"]["contact_stiffness"] == 1e7
    assert s["plant"]["model"]["friction"] == "lugre"
    assert s["model"]["model"]["friction"] == "thesis"
    assert set(s["plant_differs_from_model"]) == {
        "parameters.contact_stiffness",
        "model.friction",
    }
    assert s["sensor"]["noise_rms"] == 2e-10 and s["sensor"]["seed"] == 7
    assert s["model"]["parameters"]["gap"] == s["plant"]["parameters"]["gap"] == 1e-5
    assert (out / "problem.toml").is_file() and (out / "model.toml").is_file()
    assert "coarse" in r.stdout and "fine" in r.stdout


def test_every_model_option_flag_of_move_changes_the_plant_only(tmp_path):
    """The option flags come from the model options' own metadata; each changes the plant
    and leaves the controller's model as it was (--plant-model once changed both)."""
    from frictionstage.modeloptions import option_flags

    assert {o.dest for o in option_flags()} == {
        "kinematics", "tripod", "normal_contact", "external_load", "equations",
    }  # fmt: skip
    out = tmp_path / "m"
    r = run("move", "--to", "1e-5", "0", "0", "--plant-model", "bondgraph", "--out", str(out))
    assert r.returncode == 0, r.stderr
    s = summary(out)
    assert s["plant"]["model"]["equations"] == "bondgraph"
    assert s["model"]["model"]["equations"] == "hand"
    assert set(s["plant_differs_from_model"]) == {"model.equations"}
    assert s["settled"]


def test_plant_params_file(tmp_path):
    plant = tmp_path / "plant.toml"
    plant.write_text(
        "[parameters]\nfriction_coefficient = 0.21\n[model]\nfriction = 'stick-slip'\n"
    )
    out = tmp_path / "m"
    r = run("move", "--to", "1e-5", "0", "0", "--plant-params", str(plant), "--out", str(out))
    assert r.returncode == 0, r.stderr
    s = summary(out)
    assert s["plant"]["parameters"]["friction_coefficient"] == 0.21
    assert s["model"]["parameters"]["friction_coefficient"] == 0.2
    assert s["plant"]["model"]["friction"] == "stick-slip"


def test_move_that_runs_out_of_cycles_exits_1(tmp_path):
    out = tmp_path / "m"
    r = run("move", "--to", "10", "0", "0", "--max-cycles", "5", "--out", str(out))
    assert r.returncode == 1
    assert "did not settle within 5 cycles" in r.stdout
    assert "None" not in r.stdout
    s = summary(out)
    assert s["settled"] is False and s["cycles_run"] == 5 and s["settle_cycles"] is None
    # told before it starts that the travel does not fit in the cycles allowed
    assert "note: the travel needs about 4.66e+06 cycles" in r.stderr
    assert "cannot settle" in r.stderr


def test_track_failure_exits_1_and_says_so(tmp_path):
    out = tmp_path / "t"
    r = run("track", "--circle", "0.1", "0.5", "--periods", "0.05", "--out", str(out))
    assert r.returncode == 1
    assert "tracking failed" in r.stderr and "--max-error" in r.stderr
    s = summary(out)
    assert s["within_max_error"] is False and s["peak_error_m"] > 1e-3
    assert s["max_error_m"] == 1e-7
    assert (out / "track.png").stat().st_size > 10_000


def test_track_within_its_limit_exits_0(tmp_path):
    out = tmp_path / "t"
    r = run(
        "track", "--circle", "5e-6", "0.05", "--periods", "0.4", "--max-error", "5e-8",
        "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    s = summary(out)
    assert s["within_max_error"] is True and s["peak_error_m"] <= 5e-8
    assert "RMS tracking error" in r.stdout


@pytest.mark.parametrize(
    "args, field",
    [
        (["track", "--circle", "50e-6", "1e-4"], "period:"),
        (["track", "--circle", "5e-6", "0.05", "--frequency", "0"], "--frequency"),
        (["track", "--circle", "5e-6", "0.05", "--frequency", "nan"], "--frequency"),
        (["track", "--circle", "5e-6", "0.05", "--periods", "1e9"], "n_periods:"),
        (["track", "--circle", "-5e-6", "0.05"], "radius"),
        (["track", "--circle", "5e-6", "0.05", "--max-error", "0"], "max_error"),
        (["move", "--to", "10", "0", "0"], "to: a move of 10 m"),
        (["move", "--to", "1e-6", "0", "0", "--max-cycles", "2.5"], "--max-cycles"),
        (["move", "--to", "1e-6", "0", "0", "--max-cycles", "0"], "max_cycles"),
        (["move", "--to", "1e-6", "0", "0", "--hold-cycles", "-1"], "hold_cycles"),
        (["move", "--to", "1e-6", "0", "0", "--plant-set", "bogus=1"], "--plant-set: bogus"),
        (["move", "--to", "1e-6", "0", "0", "--sensor-noise", "-1"], "noise_rms"),
        (["move", "--to", "1e-6", "0", "0", "--plant-params", "/no/such.toml"], "params file"),
    ],
)
def test_bad_input_one_line(tmp_path, args, field):
    out = tmp_path / "o"
    r = run(*args, "--out", str(out))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and field in lines[0], r.stderr
    assert not out.exists()


@pytest.mark.slow  # 15-20 s
def test_track_says_when_the_reduced_model_is_weak(tmp_path):
    """At the thesis's section-4.1 gap of 1 um the controller's reduced model predicts the
    fine motion with percent-level errors: track says so, and what it limits; at the
    code's 10 um it predicts to well under its threshold and says nothing."""
    weak = run("track", "--circle", "50e-6", "0.5", "--set", "gap=1e-6",
                   "--out", str(tmp_path / "weak"))  # fmt: skip
    assert "reduced model predicts the fine motion with" in weak.stderr
    assert "tracking errors and settling times grow" in weak.stderr
    good = run("track", "--circle", "50e-6", "0.5", "--out", str(tmp_path / "good"))
    assert good.returncode == 0, good.stderr
    assert "reduced model predicts" not in good.stderr
