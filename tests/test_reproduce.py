"""Reproduction of thesis chapter 4: scenarios, plots, the report and its verdicts."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from frictionstage.params import ParameterError, StageParameters
from frictionstage.plots import plot_schematic, plot_time_response, plot_voltages, plot_xy
from frictionstage.problem import Problem
from frictionstage.reproduce import reproduce
from frictionstage.scenarios import THESIS_CASES, thesis_case, thesis_solver_run
from frictionstage.simulate import simulate

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
FIGURES = [f"fig{n:02d}.png" for n in range(9, 33)]


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "chapter4"
    numbers = reproduce(out)
    return out, numbers


@pytest.fixture(scope="module")
def params():
    return StageParameters.preset("thesis")


@pytest.fixture(scope="module")
def linear_run(params):
    case = THESIS_CASES["linear"]
    return simulate(Problem(parameters=params, drive=case.drive()), case.duration)


# ---------------------------------------------------------------------------- scenarios
def test_thesis_cases_are_the_thesis_data():
    assert THESIS_CASES["linear"].directions_deg == (60.0, 60.0, 60.0)
    assert THESIS_CASES["rotation"].directions_deg == (90.0, 210.0, 330.0)
    assert THESIS_CASES["combined"].directions_deg == (75.0, 135.0, 15.0)
    numbers = [n for c in THESIS_CASES.values() for n in c.figure_numbers.values()]
    assert numbers == list(range(9, 33))
    assert all(c.duration == pytest.approx(3e-3) for c in THESIS_CASES.values())


def test_unknown_case_lists_valid_names():
    with pytest.raises(ParameterError, match="linear, rotation, combined"):
        thesis_case("diagonal")


def test_thesis_solver_run_outputs_refined_steps(params):
    case = THESIS_CASES["linear"]
    run = thesis_solver_run(params, case.drive(), case.duration)
    t, states = run
    assert states.shape == (t.size, 36)
    assert t.size == 4 * run.steps + 1  # ode45's Refine = 4
    assert t[0] == 0.0 and t[-1] == pytest.approx(case.duration)
    assert np.all(np.diff(t) > 0)
    assert np.all(np.isfinite(states))
    assert 1e-6 < states[-1, 33] < 1e-5  # it moves micrometres, as the thesis shows


# ---------------------------------------------------------------------------- reproduce
def test_all_figures_written_as_real_pngs(reproduced):
    out, numbers = reproduced
    assert sorted(p.name for p in out.glob("*.png")) == FIGURES
    assert sorted(numbers["figures"]) == FIGURES
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == PNG_SIGNATURE, name
        assert len(data) > 20_000, name
        width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        assert width >= 600 and height >= 500, name


def test_no_partial_folders_left(reproduced):
    out, _ = reproduced
    assert [p.name for p in out.parent.iterdir()] == [out.name]


def test_report_has_table_and_every_verdict_passes(reproduced):
    out, numbers = reproduced
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "## Key numbers" in text
    assert "| quantity | linear (60, 60, 60 deg) | rotation (90, 210, 330 deg) |" in text
    for row in (
        "final x_s [um]",
        "direction of motion [deg]",
        "step length per cycle [nm]",
        "rotation per cycle [urad]",
        "peak contact force",
        "contact periods",
    ):
        assert f"| {row}" in text, row
    assert "10 um" in text and "section 4.1 says 1 um" in text
    assert "reproduce(" in text  # the command that made it
    verdicts = re.findall(r"\| (PASS|FAIL) \|$", text, flags=re.MULTILINE)
    assert len(verdicts) == len(numbers["checks"]) >= 10
    assert set(verdicts) == {"PASS"}
    assert "FAIL" not in text
    assert numbers["all_pass"] and all(numbers["verdicts"].values())


def test_linear_case_moves_at_60_degrees_without_rotation(reproduced):
    lin = reproduced[1]["cases"]["linear"]
    assert abs(lin["direction_deg"] - 60.0) < 1e-9
    assert lin["max_abs"]["theta_rad"] < 1e-15
    assert lin["final"]["x_m"] > 1e-6


def test_rotation_case_does_not_translate(reproduced):
    rot = reproduced[1]["cases"]["rotation"]
    assert rot["max_abs"]["x_m"] < 1e-15
    assert rot["max_abs"]["y_m"] < 1e-15
    assert rot["final"]["theta_rad"] > 1e-5
    assert rot["direction_deg"] is None


def test_thesis_solver_difference_reported_and_nonzero(reproduced):
    out, numbers = reproduced
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "## Thesis solver settings against the converged result" in text
    assert "difference in position [nm]" in text
    cases = numbers["cases"]
    for name in ("linear", "combined"):
        assert cases[name]["thesis_solver"]["difference"]["translation_m"] > 1e-9
    for name in ("rotation", "combined"):
        assert abs(cases[name]["thesis_solver"]["difference"]["dtheta_rad"]) > 1e-9
    # The converged result itself is stable far below that difference.
    for c in cases.values():
        assert c["convergence"]["translation_m"] < 1e-10


def test_energy_balance_reported(reproduced):
    out, numbers = reproduced
    text = (out / "report.md").read_text(encoding="utf-8")
    for label in (
        "input work",
        "dissipated (total)",
        "stored change",
        "balance residual",
        "lever-arm mismatch",
        "unexplained residual",
    ):
        assert f"| {label} |" in text
    e = numbers["cases"]["linear"]["energy"]
    assert e["input_work_J"] > 0


def test_reproduce_refuses_a_folder_of_user_files_before_any_work(tmp_path):
    out = tmp_path / "out"
    (out / "mydata").mkdir(parents=True)
    (out / "old.txt").write_text("old")
    with pytest.raises(ParameterError, match=r"out_dir .*mydata/.*old\.txt.*--overwrite"):
        reproduce(out)
    assert sorted(p.name for p in out.iterdir()) == ["mydata", "old.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_reproduce_rejects_a_file_as_output(tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(ParameterError, match="not a folder"):
        reproduce(target)


# ---------------------------------------------------------------------------- plots
def _labels(fig: Figure) -> tuple[str, str]:
    ax = fig.axes[0]
    return ax.get_xlabel(), ax.get_ylabel()


def test_plot_functions_return_figures_with_units(params, linear_run):
    case = THESIS_CASES["linear"]
    thesis = thesis_solver_run(params, case.drive(), case.duration)
    figs = {
        "schematic": plot_schematic(params, case.directions_deg, "linear"),
        "x": plot_time_response(linear_run, "x", thesis),
        "y": plot_time_response(linear_run, "y"),
        "theta": plot_time_response(linear_run, "theta"),
        "xy": plot_xy(linear_run, thesis),
        "voltages": plot_voltages(params, case.drive(), 2),
    }
    for fig in figs.values():
        assert isinstance(fig, Figure)
        assert fig.dpi == 150
        xlabel, ylabel = _labels(fig)
        assert re.search(r"\[.+\]", xlabel) and re.search(r"\[.+\]", ylabel)
    assert _labels(figs["schematic"]) == ("X [m]", "Y [m]")
    for key in ("x", "y", "theta"):
        assert _labels(figs[key])[0] == "Time [ms]"
        assert "[100 N]" in _labels(figs[key])[1]
    assert "[mm/s]" in _labels(figs["x"])[1] and "[µm]" in _labels(figs["x"])[1]
    assert "[10 mrad/s]" in _labels(figs["theta"])[1]
    assert "[10 µrad]" in _labels(figs["theta"])[1]
    assert all("[µm]" in label for label in _labels(figs["xy"]))
    assert _labels(figs["voltages"])[1].endswith("[V]")
    assert figs["voltages"].axes[0].get_ylim() == (-600.0, 600.0)
    assert figs["x"].axes[0].get_ylim() == (-5.0, 10.0)
    # Solid, dashed, dotted: told apart in grayscale.
    styles = [line.get_linestyle() for line in figs["voltages"].axes[0].get_lines()]
    assert styles == ["-", "--", ":"]


def test_plot_arguments_are_checked(params, linear_run):
    with pytest.raises(ParameterError, match="which"):
        plot_time_response(linear_run, "z")
    with pytest.raises(ParameterError, match="actuator"):
        plot_voltages(params, THESIS_CASES["linear"].drive(), 0)
    with pytest.raises(ParameterError, match="directions"):
        plot_schematic(params, (60.0, 60.0))


def test_figure_saves_without_pyplot(tmp_path, params):
    fig = plot_schematic(params, THESIS_CASES["rotation"].directions_deg)
    path = Path(tmp_path) / "s.png"
    fig.savefig(path)
    assert path.read_bytes()[:8] == PNG_SIGNATURE
