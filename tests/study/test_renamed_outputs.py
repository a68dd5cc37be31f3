"""One name per quantity: the study's outputs are named as ``summary.json``'s solver and
energy groups name them, and the names of earlier versions still work, with a warning."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from frictionstage import Problem
from frictionstage.quantities import RENAMED, RenamedKeys, current_name
from frictionstage.study import StudyStore, load_study, parse_study, run_case
from frictionstage.study.report import render_report
from frictionstage.study.results import OUTPUTS, CaseResult
from frictionstage.trajectory import ENERGY_TERMS, SolverStatistics

ISSUE_STUDY = Path(__file__).resolve().parents[2] / "examples" / "study.toml"


def test_the_outputs_use_the_summarys_names_and_no_old_one():
    names = {o.name for o in OUTPUTS}
    assert not names & set(RENAMED)
    assert set(RENAMED.values()) <= names
    # the same names as the energy balance and the solver's statistics
    energy = {n for n in names if n.endswith("_J")}
    assert energy <= set(ENERGY_TERMS)
    stats = set(SolverStatistics.__dataclass_fields__)
    assert {"steps", "rejected_steps", "rhs_evaluations", "events"} <= stats & names


def test_a_case_gives_the_summary_values_under_the_summary_names():
    problem = Problem.from_preset("thesis")
    out = run_case(problem, {}, 2e-3)
    assert out["status"] == 0
    from frictionstage import simulate_result

    s = simulate_result(problem.with_values({"solver.sample_interval": 2e-3}), 2e-3).summary()
    compared = [*RENAMED.values(), "rejected_steps", "rhs_evaluations", "input_work_J"]
    for name in compared:
        group = "energy" if name.endswith("_J") else "solver"
        assert out[name] == s[group][name], name


def test_current_name_and_the_mapping_warn_for_an_old_name_only():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert current_name("steps", "here") == "steps"
    with pytest.warns(DeprecationWarning, match=r"frictionstage\.here: .*'solver_steps'.*'steps'"):
        assert current_name("solver_steps", "here") == "steps"
    view = RenamedKeys({"steps": 7, "balance_residual_J": 1e-9}, "there")
    assert list(view) == ["steps", "balance_residual_J"] and len(view) == 2
    assert "solver_steps" in view and "contact_events" not in view
    with pytest.warns(DeprecationWarning, match="'energy_residual_J' is deprecated"):
        assert view["energy_residual_J"] == 1e-9
    with pytest.raises(KeyError):
        view["nonsense"]


def test_a_derived_output_reading_an_old_name_still_gets_its_value():
    case = CaseResult(Problem.from_preset("thesis"), 1e-3, {"steps": 11})
    with pytest.warns(DeprecationWarning, match="'solver_steps' is deprecated"):
        assert case.outputs["solver_steps"] == 11


def test_a_study_naming_an_old_output_as_derived_warns_and_drops_it():
    text = ISSUE_STUDY.read_text()
    import tomllib

    data = tomllib.loads(text)
    data["study"]["derived"] = ["solver_steps"]
    with pytest.warns(DeprecationWarning, match="'solver_steps' is deprecated"):
        study = parse_study(data, base_dir=ISSUE_STUDY.parent, source="test")
    assert "solver_steps" not in study.derived and "steps" not in study.derived


def _old_store(path: Path) -> None:
    """Turn the store at ``path`` into one written under the earlier output names."""
    import zarr

    for old, new in RENAMED.items():
        os.rename(path / new, path / old)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        zarr.consolidate_metadata(str(path), zarr_format=3)


def test_a_store_of_an_earlier_version_is_still_written_and_reported(tmp_path):
    study = load_study(ISSUE_STUDY)
    store = StudyStore.open(tmp_path / "s", study)
    base = {"status": 0, "error": "", "attempts": 1, "x_m": 1e-6}
    with store.locked():
        store.write([{"index": 0, **base, "steps": 5, "balance_residual_J": 1e-10}])
    _old_store(tmp_path / "s")
    with pytest.warns(DeprecationWarning, match="deprecated names.*'steps' as 'solver_steps'"):
        again = StudyStore.open(tmp_path / "s", load_study(ISSUE_STUDY))
    with again.locked():
        again.write([{"index": 1, **base, "steps": 6, "balance_residual_J": 2e-10}])
    ds = xr.open_zarr(tmp_path / "s").load()
    np.testing.assert_array_equal(ds.solver_steps.values[:3], [5, 6, -1])
    np.testing.assert_array_equal(ds.energy_residual_J.values[:2], [1e-10, 2e-10])
    with pytest.warns(
        DeprecationWarning, match="the deprecated names solver_steps, contact_events"
    ):
        html = render_report(tmp_path / "s")
    assert "accepted steps" in html and "energy balance residual" in html
