"""The problem description: validated, immutable, round-tripping through one TOML file,
with dotted paths, taken by every entry point."""

import dataclasses

import numpy as np
import pytest

from frictionstage import (
    DCDrive,
    EllipticalDrive,
    HarmonicDrive,
    ModelOptions,
    ParameterError,
    Problem,
    SolverOptions,
    StageParameters,
    load_problem,
)


def test_preset_problem_holds_the_preset_parts():
    p = Problem.from_preset("realistic")
    assert p.parameters == StageParameters.preset("realistic")
    assert p.model.normal_contact == "preload"
    assert p.drive.frequencies == (30e3,) * 3 and p.drive.amplitudes == (40.0,) * 3
    assert p.preset == "realistic"


@pytest.mark.parametrize(
    "problem",
    [
        Problem.from_preset("thesis"),
        Problem.from_preset("realistic").with_values({"model.friction": "stick-slip"}),
        Problem(
            parameters=StageParameters(actuator_angles_deg=(0, 90, 180, 270)),
            drive=EllipticalDrive((1, 2, 3, 4), amplitude=(100, 110, 120, 130)),
            model=ModelOptions(friction={"law": "lugre", "sigma1": 12.0}, kinematics="exact"),
            solver=SolverOptions(rtol=1e-9, sample_interval=1e-5),
        ),
        Problem(drive=DCDrive((0, 0, 0)), model=ModelOptions(friction="stick-slip")),
        Problem(drive=HarmonicDrive(sin_amplitudes=np.ones((3, 3, 2)), frequency=500.0)),
    ],
    ids=["thesis", "realistic", "four-lugre", "dc", "harmonic"],
)
def test_toml_round_trip(problem, tmp_path):
    text = problem.to_toml_string()
    for section in ("[parameters]", "[model]", "[drive]", "[solver]"):
        assert section in text
    assert Problem.from_toml_string(text) == problem
    problem.to_toml(tmp_path / "p.toml", run={"duration": 0.003})
    back, run = load_problem(tmp_path / "p.toml")
    assert back == problem and run == {"duration": 0.003}


def test_sections_apply_on_top_of_the_preset(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(
        'preset = "realistic"\n[parameters]\ngap = 2e-6\n[drive]\namplitude = 35.0\n'
        '[model]\nfriction = "lugre"\n[solver]\nrtol = 1e-9\n'
    )
    p = Problem.from_toml(path)
    assert p.parameters.gap == 2e-6 and p.parameters.stage_mass == 0.5
    assert p.drive.amplitudes == (35.0,) * 3 and p.drive.frequencies == (30e3,) * 3
    assert p.model.friction == "lugre" and p.model.normal_contact == "preload"
    assert p.solver.rtol == 1e-9


def test_with_values_and_get():
    p = Problem.from_preset("thesis").with_values(
        {
            "parameters.kz": 2e7,  # a thesis symbol
            "drive.directions_deg": np.array([10.0, 20.0, 30.0]),
            "model.friction.Rv": 5.0,  # a law parameter: the law becomes a table
            "solver.rtol": np.float64(1e-9),
        }
    )
    assert p.parameters.contact_stiffness == 2e7
    assert p.drive.directions_deg == (10.0, 20.0, 30.0)
    assert p.model.friction == {"law": "thesis", "Rv": 5.0}
    assert p.model.law(p.parameters).Rv == 5.0 and p.model.law(p.parameters).mu == 0.2
    assert p.get("solver.rtol") == 1e-9
    assert p.get("parameters.kz") == 2e7


def test_law_parameters_are_checked_against_the_law():
    with pytest.raises(ParameterError, match="sigma1: not a parameter of the 'thesis'"):
        Problem.from_preset("thesis").with_values({"model.friction.sigma1": 3.0})
    p = Problem.from_preset("thesis").with_values(
        {"model.friction": "lugre", "model.friction.sigma1": 3.0}
    )
    assert p.model.law(p.parameters).sigma1 == 3.0


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ({"parameters.stage_mass": -1.0}, "stage_mass: must be positive"),
        ({"parameters.nonsense": 1.0}, "nonsense: unknown parameter"),
        ({"drive.amplitude": "150"}, "amplitude: must be a number"),
        ({"drive.directions_deg": [0, 0]}, "directions"),
        ({"model.friction": "coulomb"}, "friction: unknown law"),
        ({"model.kinematics": "fast"}, "kinematics: unknown option"),
        ({"solver.rtol": float("nan")}, "rtol"),
        ({"solver.max_steps": 2.5}, "max_steps: must be a whole number"),
        ({"weather.today": 1}, "weather.today: unknown path"),
        ({"parameters.gap.x": 1}, "unknown path"),
        # (found by hypothesis: a law parameter after the law was set to nothing)
        ({"model.friction": None, "model.friction.sigma1": 1.0}, "model.friction: expected"),
    ],
)
def test_bad_paths_and_values_are_named(values, match):
    with pytest.raises(ParameterError, match=match):
        Problem.from_preset("thesis").with_values(values)


def test_parts_are_type_checked_and_immutable():
    with pytest.raises(ParameterError, match="parameters: expected StageParameters"):
        Problem(parameters={"gap": 1e-6})
    with pytest.raises(ParameterError, match="drive: expected a DriveSignal"):
        Problem(drive=(60, 60, 60))
    with pytest.raises(ParameterError, match="preset: unknown preset"):
        Problem(preset="fast")
    p = Problem.from_preset("thesis")
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.parameters = StageParameters()  # type: ignore[misc]


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"gap = [", "malformed TOML"),
        (b"\xff\xfe gap = 1", "not UTF-8"),
        (b"[parameters]\nstage_mass = -1\n", "stage_mass"),
        (b"[drive]\nkind = 'wave'\n", "unknown drive kind 'wave'"),
        (b"[run]\nlength = 3\n", "unknown key 'length'"),
        (b"[solver]\nrtol = 'tight'\n", "rtol: must be a number"),
    ],
)
def test_bad_problem_files_name_the_file_and_field(tmp_path, content, match):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(ParameterError, match=match) as info:
        load_problem(path)
    assert "bad.toml" in str(info.value)


def test_every_cli_output_repeats_from_its_problem_file(tmp_path):
    """simulate writes problem.toml; simulate --params that file gives the same result."""
    import json
    import subprocess
    import sys

    def cli(*args):
        r = subprocess.run(
            [sys.executable, "-m", "frictionstage.cli", *args], capture_output=True, text=True,
            timeout=600,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        return r

    a, b = tmp_path / "a", tmp_path / "b"
    flags = ["--friction", "stick-slip", "--set", "gap=9e-6", "--set", "drive.amplitude=140"]
    cli(
        "simulate", "--directions", "75", "135", "15", "--duration", "2e-3", *flags, "--out", str(a)
    )
    cli("simulate", "--params", str(a / "problem.toml"), "--out", str(b))
    sa = json.loads((a / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    assert sa["final"] == sb["final"]
    assert sb["model"]["friction"] == "stick-slip" and sb["parameters"]["gap"] == 9e-6


def test_element_paths_change_one_element_of_a_list_field():
    p = Problem.from_preset("thesis")
    q = p.with_values({"drive.directions_deg[1]": 30.0, "drive.amplitude[2]": 120.0})
    assert q.drive.directions_deg == (0.0, 30.0, 0.0)
    # the amplitude was one number for all: it becomes one per actuator
    assert q.drive.amplitudes == (150.0, 150.0, 120.0)
    assert q.get("drive.directions_deg[1]") == 30.0 == q.drive.directions_deg[1]
    r = p.with_values({"parameters.actuator_angles_deg[1]": 100.0})
    assert r.parameters.actuator_angles_deg == (0.0, 100.0, 240.0)
    assert r.with_values({"parameters.actuator_angles_deg[1]": 120.0}) == p
    with pytest.raises(ParameterError, match=r"index 5 out of range; drive.directions_deg has 3"):
        p.with_values({"drive.directions_deg[5]": 1.0})
    with pytest.raises(ParameterError, match="parameters.gap is one number, not a list"):
        p.with_values({"parameters.gap[0]": 1.0})
    with pytest.raises(ParameterError, match="given whole too"):
        p.with_values({"drive.directions_deg[0]": 1.0, "drive.directions_deg": [1, 2, 3]})
