"""The store: opened by xarray as it is written, batches in any order, the study's identity,
the lock and the manifest."""

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from frictionstage.outputs import read_manifest
from frictionstage.params import ParameterError
from frictionstage.study import StudyStore, load_study, parse_study
from frictionstage.study.store import STUDY_FILE, STUDY_JSON

ISSUE_STUDY = Path(__file__).resolve().parents[2] / "examples" / "study.toml"


def fake(index, x, status=0, error=""):
    out = {"index": index, "status": status, "error": error, "attempts": 1}
    if status == 0:
        out.update(x_m=x, y_m=2 * x, contact_periods=[index, index + 1, index + 2], steps=7)
    return out


def test_new_store_opens_in_xarray_with_axes_as_coordinates(tmp_path):
    study = load_study(ISSUE_STUDY)
    store = StudyStore.open(tmp_path / "s", study)
    assert store.created
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # consolidated metadata: no fallback warning
        ds = xr.open_zarr(tmp_path / "s")
    assert dict(ds.sizes) == {"case": 12, "actuator": 3}
    for name in study.axis_names:
        assert name in ds.coords and ds[name].dims == ("case",)
    np.testing.assert_array_equal(ds["drive.amplitude"], np.repeat([100.0, 125.0, 150.0], 4))
    assert list(ds["model.friction"].values) == ["thesis", "lugre"] * 6
    assert ds["parameters.friction_coefficient"].attrs["units"] == "1"
    for name in ("x_m", "y_m", "theta_rad", "status", "error", "contact_periods"):
        assert name in ds.data_vars
    assert ds.x_m.attrs["units"] == "m"
    assert (ds.status.values == -1).all()  # nothing computed yet
    assert np.isnan(ds.x_m.values).all()
    assert set(ds.error.values.tolist()) == {""}
    assert ds.contact_periods.dims == ("case", "actuator")
    info = json.loads((tmp_path / "s" / STUDY_JSON).read_text())
    assert info["cases_total"] == 12 and info["fingerprint"] == study.fingerprint
    assert (tmp_path / "s" / STUDY_FILE).read_text() == ISSUE_STUDY.read_text()
    assert read_manifest(tmp_path / "s")["command"] == "study"


def test_batches_in_any_order_and_status_marks_finished(tmp_path):
    study = load_study(ISSUE_STUDY)
    store = StudyStore.open(tmp_path / "s", study)
    with store.locked():
        store.write([fake(5, 5e-6), fake(2, 2e-6)])  # not contiguous, not sorted
        store.write([fake(3, 3e-6), fake(4, 4e-6, status=2, error="boom")])  # contiguous
        assert store.counts() == {"ok": 3, "failed": 1, "pending": 8}
        assert list(store.iter_todo()) == [0, 1, 6, 7, 8, 9, 10, 11]
        assert list(store.iter_todo(retry_failed=True)) == [0, 1, 4, 6, 7, 8, 9, 10, 11]
    ds = xr.open_zarr(tmp_path / "s").load()
    np.testing.assert_array_equal(ds.status, [-1, -1, 0, 0, 2, 0, -1, -1, -1, -1, -1, -1])
    assert ds.x_m.values[5] == 5e-6 and ds.y_m.values[3] == 6e-6
    assert np.isnan(ds.x_m.values[4]) and ds.error.values[4] == "boom"
    np.testing.assert_array_equal(ds.contact_periods.values[2], [2, 3, 4])
    np.testing.assert_array_equal(ds.contact_periods.values[4], [-1, -1, -1])
    assert ds.steps.values[5] == 7 and ds.steps.values[0] == -1


def test_same_study_reopens_other_study_is_refused(tmp_path):
    study = load_study(ISSUE_STUDY)
    StudyStore.open(tmp_path / "s", study)
    again = StudyStore.open(tmp_path / "s", load_study(ISSUE_STUDY))
    assert not again.created
    other = tmp_path / "other.toml"
    other.write_text(ISSUE_STUDY.read_text().replace("[0.1, 0.2]", "[0.1, 0.3]"))
    with pytest.raises(ParameterError, match=r"holds a different study \(it differs in the axes"):
        StudyStore.open(tmp_path / "s", load_study(other))
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(ParameterError, match="not a frictionstage study store"):
        StudyStore.open(foreign, study)
    assert (foreign / "notes.txt").read_text() == "mine"  # never touched


def test_second_writer_is_refused_and_manifest_lists_chunks(tmp_path):
    study = parse_study(
        {
            "problem": {"drive": {"directions_deg": [60, 60, 60]}},
            "study": {"duration": 1e-3},
            "axes": {"drive.amplitude": [100.0, 150.0]},
        }
    )
    store = StudyStore.open(tmp_path / "s", study)
    with store.locked():
        with pytest.raises(ParameterError, match="another frictionstage run"):
            with StudyStore.open(tmp_path / "s", study).locked():
                pass
        store.write([fake(0, 1e-6)])
        store.record_files()
    files = read_manifest(tmp_path / "s")["files"]
    assert "x_m/c/0" in files and "status/c/0" in files and STUDY_JSON in files


def test_damaged_store_is_named(tmp_path):
    study = load_study(ISSUE_STUDY)
    StudyStore.open(tmp_path / "s", study)
    shutil.rmtree(tmp_path / "s" / "status")
    with pytest.raises(ParameterError, match="damaged"):
        StudyStore.open(tmp_path / "s", study)


def test_error_messages_are_stored_in_full(tmp_path):
    study = load_study(ISSUE_STUDY)
    store = StudyStore.open(tmp_path / "s", study)
    message = "SimulationError: the friction force flips sign with the slip; " * 40 + "end."
    with store.locked():
        store.write([fake(0, 1e-6), fake(3, 0.0, status=2, error=message)])
    ds = xr.open_zarr(tmp_path / "s", chunks=None)
    assert ds.error.values[3] == message and len(message) > 2000  # text, not bytes
    assert ds.error.values[0] == "" and ds.error.values[5] == ""
    # every xarray operation takes it: a selection that fills the rest with NaN
    picked = ds.where(ds.status == 2, drop=True)
    assert list(picked.error.values) == [message]
    with store.locked():
        assert store.failure_reasons() == [(message.split("\n")[0], 1)]


def test_a_different_study_names_what_differs_in_its_problem():
    from frictionstage.study.store import _differences

    old = {"problem": {"parameters": {"gap": 1e-5, "kz": 1e7}, "drive": {"sha256": "aa"}}}
    new = {"problem": {"parameters": {"gap": 9e-6, "kz": 1e7}, "drive": {"sha256": "bb"}}}
    text = _differences(old, new)
    assert "parameters.gap" in text and "drive.waveform (its samples)" in text
    assert "kz" not in text
    assert _differences(old, old) == "its fingerprint"
