"""Study files: parsing, the case order, zip groups, random and latin-hypercube sampling,
lazy generation of a million cases, and one-line errors that name the field."""

import math
import tomllib
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from frictionstage import Problem
from frictionstage.params import ParameterError
from frictionstage.study import load_study, parse_study

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ISSUE_STUDY = EXAMPLES / "study.toml"


def base(**study):
    return {
        "problem": {"drive": {"directions_deg": [60, 60, 60]}},
        "study": {"duration": 1e-3, **study},
    }


def test_the_issue_study_file_as_written():
    study = load_study(ISSUE_STUDY)
    assert study.n_cases == 12
    assert study.shape == (3, 2, 2)
    assert study.axis_names == (
        "drive.amplitude",
        "parameters.friction_coefficient",
        "model.friction",
    )
    assert study.duration == 0.02
    # The last axis varies fastest, and each case is the base problem with its values.
    assert study.case_values(0) == {
        "drive.amplitude": 100.0,
        "parameters.friction_coefficient": 0.1,
        "model.friction": "thesis",
    }
    assert study.case_values(11) == {
        "drive.amplitude": 150.0,
        "parameters.friction_coefficient": 0.2,
        "model.friction": "lugre",
    }
    problem, duration = study.case_problem(7)
    assert duration == 0.02
    assert problem.drive.amplitudes == (125.0, 125.0, 125.0)
    assert problem.parameters.friction_coefficient == 0.2
    assert problem.model.friction_name == "lugre"
    assert problem.drive.directions_deg == (60.0, 60.0, 60.0)
    coords = study.coordinates(0, 12)
    np.testing.assert_array_equal(coords["drive.amplitude"], np.repeat([100.0, 125.0, 150.0], 4))
    assert list(coords["model.friction"]) == ["thesis", "lugre"] * 6


def test_zip_group_varies_fields_together_and_duration_is_an_axis():
    data = base()
    del data["study"]["duration"]
    data["axes"] = {"duration": [1e-3, 2e-3]}
    data["zip"] = [{"drive.frequency": [1000.0, 2000.0], "parameters.kz": [1e7, 2e7]}]
    study = parse_study(data)
    assert study.shape == (2, 2)
    assert study.n_cases == 4
    values = [study.case_values(i) for i in range(4)]
    assert [v["drive.frequency"] for v in values] == [1000.0, 2000.0, 1000.0, 2000.0]
    assert [v["parameters.kz"] for v in values] == [1e7, 2e7, 1e7, 2e7]
    problem, duration = study.case_problem(3)
    assert duration == 2e-3
    assert problem.parameters.contact_stiffness == 2e7  # the thesis symbol resolves
    assert problem.drive.frequency == 2000.0
    with pytest.raises(ParameterError, match=r"\[\[zip\]\] #1: zipped axes need lists of one"):
        parse_study({**base(), "zip": [{"drive.frequency": [1e3, 2e3], "parameters.gap": [1e-5]}]})


def test_per_actuator_values_are_labels():
    study = parse_study({**base(), "axes": {"drive.directions_deg": [[60, 60, 60], [75, 135, 15]]}})
    assert study.case_values(1) == {"drive.directions_deg": [75, 135, 15]}
    assert list(study.coordinates(0, 2)["drive.directions_deg"]) == ["60,60,60", "75,135,15"]


@pytest.mark.parametrize("sampling", ["random", "latin-hypercube"])
def test_random_sampling_is_reproducible_and_in_range(sampling):
    data = {
        **base(sampling=sampling, n=500, seed=7),
        "axes": {
            "drive.amplitude": [100.0, 150.0],
            "parameters.contact_stiffness": {"low": 1e6, "high": 1e8, "scale": "log"},
            "parameters.friction_coefficient": {"relative": 0.01},
            "model.friction": ["thesis", "lugre"],
        },
    }
    study = parse_study(data)
    assert study.n_cases == 500
    coords = study.coordinates(0, 500)
    amp = coords["drive.amplitude"]
    assert amp.min() >= 100.0 and amp.max() < 150.0
    kz = coords["parameters.contact_stiffness"]
    assert kz.min() >= 1e6 and kz.max() <= 1e8
    # log-uniform: the median sits near the geometric mean 1e7, not the arithmetic 5e7
    assert 5e6 < np.median(kz) < 2e7
    mu = coords["parameters.friction_coefficient"]
    assert mu.min() >= 0.2 * 0.99 and mu.max() <= 0.2 * 1.01
    assert set(coords["model.friction"]) == {"thesis", "lugre"}
    # One case's values equal its row of the bulk coordinates, and a second parse agrees.
    again = parse_study(data)
    for i in (0, 123, 499):
        v = again.case_values(i)
        assert v["drive.amplitude"] == amp[i]
        assert v["parameters.contact_stiffness"] == kz[i]
        assert v["model.friction"] == coords["model.friction"][i]
    other = parse_study({**data, "study": {**data["study"], "seed": 8}})
    assert not np.array_equal(other.coordinates(0, 500)["drive.amplitude"], amp)
    assert other.fingerprint != study.fingerprint


def test_latin_hypercube_puts_one_case_in_each_stratum():
    n = 64
    data = {
        **base(sampling="latin-hypercube", n=n, seed=3),
        "axes": {"drive.amplitude": [100.0, 150.0], "parameters.gap": [5e-6, 1.5e-5]},
    }
    coords = parse_study(data).coordinates(0, n)
    for name, (lo, hi) in (("drive.amplitude", (100.0, 150.0)), ("parameters.gap", (5e-6, 1.5e-5))):
        strata = np.floor((coords[name] - lo) / (hi - lo) * n).astype(int)
        assert sorted(strata) == list(range(n)), name
    # Random sampling does not stratify: some stratum holds two cases.
    rnd = parse_study({**data, "study": {**data["study"], "sampling": "random"}}).coordinates(0, n)
    strata = np.floor((rnd["drive.amplitude"] - 100.0) / 50.0 * n).astype(int)
    assert len(set(strata)) < n


def test_a_million_cases_are_never_built():
    data = {
        **base(),
        "axes": {
            "drive.amplitude": {"start": 100.0, "stop": 150.0, "num": 100},
            "parameters.friction_coefficient": {"start": 0.1, "stop": 0.3, "num": 100},
            "model.friction": {"values": ["thesis", "regularized", "stick-slip", "lugre"]},
            "parameters.gap": {"start": 5e-6, "stop": 1.5e-5, "num": 25},
        },
    }
    tracemalloc.start()
    study = parse_study(data)
    last = study.case_values(study.n_cases - 1)
    chunk = study.coordinates(500_000, 500_100)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert study.n_cases == 1_000_000
    assert last == {
        "drive.amplitude": 150.0,
        "parameters.friction_coefficient": 0.3,
        "model.friction": "lugre",
        "parameters.gap": 1.5e-5,
    }
    # case 500_000 = digits (50, 0, 0, 0): amplitude index 50
    assert chunk["drive.amplitude"][0] == pytest.approx(100.0 + 50 * 50.0 / 99)
    assert peak < 20e6  # bytes: far from a million problems (the axis stays lazy)

    rnd = parse_study({**base(sampling="random", n=1_000_000), "axes": {"drive.amplitude": [1, 2]}})
    v = rnd.case_values(999_999)["drive.amplitude"]
    assert 1.0 <= v < 2.0
    assert v == rnd.coordinates(999_990, 1_000_000)["drive.amplitude"][-1]


def test_fingerprint_ignores_layout_and_comments(tmp_path):
    text = ISSUE_STUDY.read_text()
    reformatted = "# the same study\n" + text.replace("[axes]", "\n\n[axes]  # varied\n")
    f = tmp_path / "same.toml"
    f.write_text(reformatted)
    assert load_study(f).fingerprint == load_study(ISSUE_STUDY).fingerprint
    changed = tmp_path / "changed.toml"
    changed.write_text(text.replace("[100.0, 125.0, 150.0]", "[100.0, 125.0, 150.5]"))
    assert load_study(changed).fingerprint != load_study(ISSUE_STUDY).fingerprint


def test_sample_interval_explicit_only_when_given():
    assert not load_study(ISSUE_STUDY).sample_interval_explicit
    data = tomllib.loads(ISSUE_STUDY.read_text())
    data["problem"]["solver"] = {"sample_interval": 1e-4}
    assert parse_study(data).sample_interval_explicit


@pytest.mark.parametrize(
    "change, message",
    [
        ({"axes": {"drive.amplitud": [1.0]}}, r"'drive.amplitud'.*valid: directions_deg"),
        ({"axes": {"parameters.contact_stifness": [1.0]}}, r"contact_stifness"),
        ({"axes": {"amplitude": [1.0]}}, r"'amplitude': unknown axis; an axis is a dotted path"),
        ({"axes": {"parameters.gap": [1e-5, -1.0]}}, r"'parameters.gap': must be positive"),
        ({"axes": {"model.friction": ["thesis", "coulomb"]}}, r"'model.friction'.*coulomb"),
        ({"axes": {"parameters.gap": []}}, r"the axis has no values"),
        ({"axes": {"parameters.gap": [1e-5], "parameters.delta": [2e-5]}}, r"varies already"),
        ({"study": {"duration": -1.0}}, r"duration must be positive"),
        ({"study": {}}, r"\[study\] duration: missing"),
        ({"study": {"duration": 1e-3, "samples": 3}}, r"unknown key 'samples'"),
        ({"study": {"duration": 1e-3, "n": 3}}, r"\[study\] n: a grid has as many"),
        ({"study": {"duration": 1e-3, "sampling": "sobol"}}, r"sampling: must be one of"),
        ({"study": {"duration": 1e-3, "sampling": "random"}}, r"needs the number of cases"),
        (
            {
                "study": {"duration": 1e-3, "sampling": "random", "n": 4},
                "axes": {"drive.amplitude": [150.0, 100.0]},
            },
            r"low must be below high",
        ),  # fmt: skip
        ({"study": {"duration": 1e-3, "derived": ["nope"]}}, r"unknown derived output"),
        ({"axis": {}}, r"unknown key 'axis'"),
    ],
)
def test_bad_study_names_the_field(change, message):
    data = {**base(), **change}
    with pytest.raises(ParameterError, match=message) as info:
        parse_study(data, source="study file 'x.toml'")
    assert "\n" not in str(info.value)


def test_file_errors(tmp_path):
    with pytest.raises(ParameterError, match="no such file"):
        load_study(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[study\nduration = 1")
    with pytest.raises(ParameterError, match="malformed TOML"):
        load_study(bad)


def test_problem_table_is_a_problem_file():
    data = tomllib.loads(ISSUE_STUDY.read_text())
    study = parse_study(data)
    expected = Problem.from_preset("thesis").with_values(
        {"drive.directions_deg": [60, 60, 60], "drive.amplitude": 150.0, "drive.frequency": 1e3}
    )
    assert study.problem == expected
    assert math.isclose(study.problem.period, 1e-3)
