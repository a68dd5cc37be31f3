"""One value per field: a field named twice (by its name and its thesis symbol, or by two
``--set``, or a ``--set`` and its flag) with different values is refused naming both, and the
precedence of the command line's inputs is file, then ``--preset``, then flags."""

import pytest

from frictionstage import Problem, StageParameters
from frictionstage.cli import load_problem_args
from frictionstage.cli.parser import _build_parser
from frictionstage.params import ParameterError
from frictionstage.problem import load_problem


def args(*argv):
    return _build_parser().parse_args(["simulate", *argv, "--duration", "1e-3", "--out", "x"])


def test_a_symbol_and_its_name_with_different_values_are_refused_naming_both(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[parameters]\ncontact_stiffness = 1e7\nkz = 2e7\n")
    with pytest.raises(ParameterError, match=r"contact_stiffness = .* and kz = .*both set") as e:
        load_problem(path)
    assert "p.toml" in str(e.value)
    with pytest.raises(ParameterError, match="both set contact_stiffness"):
        StageParameters().replace(kz=2e7, contact_stiffness=1e7)
    with pytest.raises(ParameterError, match="both set contact_stiffness"):
        Problem().with_values({"parameters.kz": 2e7, "parameters.contact_stiffness": 1e7})


def test_a_symbol_and_its_name_with_one_value_are_taken(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[parameters]\ncontact_stiffness = 2e7\nkz = 2e7\n")
    assert load_problem(path)[0].parameters.contact_stiffness == 2e7


@pytest.mark.parametrize(
    "sets",
    [
        ("kz=7e6", "contact_stiffness=8e6"),
        ("kz=7e6", "parameters.contact_stiffness=8e6"),
        ("parameters.kz=7e6", "kz=8e6"),
        ("drive.amplitude=120", "drive.amplitude=130"),
    ],
)
def test_two_set_of_one_field_are_refused_naming_both(sets):
    argv = [item for s in sets for item in ("--set", s)]
    with pytest.raises(ParameterError, match="both set") as e:
        load_problem_args(args(*argv))
    assert f"--set {sets[0]}" in str(e.value) and f"--set {sets[1]}" in str(e.value)


def test_a_set_and_the_flag_of_that_field_are_refused_naming_both():
    with pytest.raises(ParameterError, match=r"--set drive.amplitude=120 and --amplitude 100"):
        load_problem_args(args("--set", "drive.amplitude=120", "--amplitude", "100"))
    with pytest.raises(ParameterError, match=r"--set model.friction=lugre and --friction"):
        load_problem_args(args("--set", "model.friction=lugre", "--friction", "stick-slip"))


def test_two_set_of_one_field_with_one_value_are_taken():
    problem, _ = load_problem_args(args("--set", "kz=7e6", "--set", "contact_stiffness=7e6"))
    assert problem.parameters.contact_stiffness == 7e6


def test_precedence_file_then_preset_then_flags(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text('preset = "realistic"\n[parameters]\ngap = 2e-6\n')
    # the file alone: its own preset under its values
    alone, _ = load_problem_args(args("--params", str(path)))
    assert alone.preset == "realistic"
    assert alone.parameters == StageParameters.preset("realistic").replace(gap=2e-6)
    # --preset replaces the file's preset; the file's values stay on top of it
    flagged, _ = load_problem_args(args("--preset", "thesis", "--params", str(path)))
    assert flagged.preset == "thesis"
    assert flagged.parameters == StageParameters.preset("thesis").replace(gap=2e-6)
    assert "--preset thesis replaces the file's preset = 'realistic'" in capsys.readouterr().err
    # --set overrides both
    top, _ = load_problem_args(
        args("--preset", "thesis", "--params", str(path), "--set", "gap=3e-6")
    )
    assert top.parameters == StageParameters.preset("thesis").replace(gap=3e-6)
