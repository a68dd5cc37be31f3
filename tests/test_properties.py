"""Property-based tests: random parameter files, flag combinations and API arguments each
end in a result or in a one-line error that names the field, in bounded time, with no
traceback and nothing deleted."""

import math
import string

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from frictionstage import (
    EllipticalDrive,
    ModelOptions,
    ParameterError,
    Problem,
    SolverOptions,
    StageParameters,
)
from frictionstage.cli import main

FIELDS = StageParameters.field_names()

# values a user might give: numbers of every size and sign, the non-finite ones, and things
# that are not numbers at all
weird = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e6, max_value=1e6),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.text(max_size=5),
    st.none(),
    st.booleans(),
    st.lists(st.floats(min_value=-400, max_value=400), max_size=7),
)


def _names_a_field(message, names):
    head = message.split(":", 1)[0]
    return any(n in head for n in names) or any(message.startswith(n) for n in names)


@settings(max_examples=300, deadline=2000)
@given(st.dictionaries(st.sampled_from(FIELDS), weird, max_size=4))
def test_stage_parameters_are_built_or_refused_naming_the_field(values):
    try:
        p = StageParameters(**values)
    except ParameterError as exc:
        assert _names_a_field(str(exc), values), str(exc)
        assert "\n" not in str(exc)
    else:
        for name in FIELDS:
            v = getattr(p, name)
            assert v is None or isinstance(v, (float, tuple))


@settings(max_examples=200, deadline=2000)
@given(
    st.dictionaries(
        st.sampled_from(["amplitude", "ellipse_ratio", "frequency", "phase_deg"]), weird,
        max_size=3,
    ),
    weird,
)  # fmt: skip
def test_drives_are_built_or_refused_naming_the_field(values, directions):
    for dirs in (directions, (60, 60, 60)):
        try:
            EllipticalDrive(dirs, **values)
        except ParameterError as exc:
            assert _names_a_field(str(exc), [*values, "directions"]), str(exc)


PATHS = [
    "parameters.gap", "parameters.kz", "parameters.stage_mass", "parameters.actuator_angles_deg",
    "model.friction", "model.kinematics", "model.friction.sigma1", "model.external_load",
    "drive.amplitude", "drive.directions_deg", "drive.frequency", "solver.rtol",
    "solver.sample_interval", "solver.max_steps", "nonsense.path", "parameters.nope",
]  # fmt: skip


@settings(max_examples=300, deadline=2000)
@given(st.dictionaries(st.sampled_from(PATHS), weird, max_size=3))
def test_problem_paths_are_applied_or_refused_naming_the_field(values):
    base = Problem.from_preset("thesis")
    try:
        p = base.with_values(values)
    except ParameterError as exc:
        leaves = [k.split(".")[-1] for k in values] + list(values) + ["directions", "friction"]
        for k in values:  # a thesis symbol is reported by its field's name
            try:
                leaves.append(StageParameters.resolve_name(k.split(".")[-1]))
            except ParameterError:
                pass
        assert _names_a_field(str(exc), leaves) or any(k in str(exc) for k in values), str(exc)
    else:
        assert Problem.from_toml_string(p.to_toml_string()) == p


@settings(max_examples=100, deadline=2000)
@given(
    st.dictionaries(
        st.sampled_from(
            ["rtol", "sample_interval", "max_steps", "chunk_samples", "free_flight", "simultaneity"]
        ),  # fmt: skip
        weird,
        max_size=3,
    )
)
def test_solver_options_are_built_or_refused(values):
    try:
        SolverOptions(**values)
    except ParameterError as exc:
        assert _names_a_field(str(exc), values), str(exc)


@settings(max_examples=100, deadline=2000)
@given(
    st.dictionaries(
        st.sampled_from(
            [
                "friction",
                "kinematics",
                "tripod",
                "normal_contact",
                "external_load",
                "vertical_damping",
                "equations",
            ]
        ),  # fmt: skip
        weird,
        max_size=3,
    )
)
def test_model_options_are_built_or_refused(values):
    try:
        ModelOptions(**values)
    except ParameterError as exc:
        assert _names_a_field(str(exc), values), str(exc)


toml_key = st.sampled_from(
    ["gap", "kz", "stage_mass", "mu", "actuator_angles_deg", "preset", "Ms", "friction", "nope"]
)
toml_value = st.one_of(
    st.floats(min_value=-1e3, max_value=1e3).map(repr),
    st.sampled_from(
        [
            '"thesis"',
            '"realistic"',
            '"lugre"',
            "[0, 90, 180]",
            "[1, 2]",
            "true",
            "nan",
            "inf",
            "-1e-9",
            "1e-7",
            '"x"',
            "[",
            "= =",
            "\\xff",
        ]
    ),  # fmt: skip
)
flags = st.lists(
    st.sampled_from(
        [
            ["--friction", "stick-slip"], ["--friction", "bogus"], ["--kinematics", "exact"],
            ["--amplitude", "-1e2"], ["--amplitude", "40"], ["--rtol", "1e-3"],
            ["--rtol", "2"], ["--sample-interval", "1e-4"], ["--set", "gap=2e-6"],
            ["--set", "kz=-5"], ["--set", "drive.amplitude=120"], ["--set", "nonsense=1"],
            ["--external-load", "-1e1", "0", "0"], ["--drive", "dc"], ["--mat"],
            ["--directions", "0", "0"], ["--directions", "10", "-2e1", "30"],
            ["--duration", "-1e-3"], ["--duration", "nan"], ["--model", "bondgraph"],
        ]
    ),
    max_size=3,
)  # fmt: skip


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(st.lists(st.tuples(toml_key, toml_value), max_size=4), flags)
def test_cli_ends_in_a_result_or_one_line(tmp_path_factory, capsys, entries, flag_sets):
    folder = tmp_path_factory.mktemp("run")
    params = folder / "p.toml"
    params.write_text("\n".join(f"{k} = {v}" for k, v in entries) + "\n", encoding="utf-8")
    out = folder / "out"
    out.mkdir()
    (out / "keep.txt").write_text("the user's own file")
    argv = ["simulate", "--params", str(params), "--out", str(out), "--duration", "5e-4",
            "--directions", "60", "60", "60", "--no-progress"]  # fmt: skip
    for f in flag_sets:
        argv += f
    code = main(argv)
    captured = capsys.readouterr()
    assert code in (0, 1, 2), captured.err
    assert "Traceback" not in captured.err
    if code:
        lines = [line for line in captured.err.strip().splitlines() if "note:" not in line]
        assert len(lines) == 1, captured.err
    assert (out / "keep.txt").read_text() == "the user's own file"  # nothing deleted


def test_numpy_numbers_are_numbers():
    p = StageParameters(stage_mass=np.float32(2.0), gap=np.int64(1) * 1e-5)
    assert p.stage_mass == 2.0 and isinstance(p.stage_mass, float)
    d = EllipticalDrive(np.array([60.0, 60.0, 60.0]), amplitude=np.int16(100))
    assert d.amplitudes == (100.0,) * 3
    assert math.isclose(
        Problem(drive=d).with_values({"solver.rtol": np.float64(1e-9)}).solver.rtol, 1e-9
    )
    with pytest.raises(ParameterError, match="stage_mass: must be a number"):
        StageParameters(stage_mass="1")
    assert set(string.ascii_letters)  # keep the import used
