"""A store that checks itself: on resume every chunk a finished case depends on is read back;
a damaged store is refused naming what is broken, or repaired (--repair) by computing the
damaged cases again; nothing damaged is counted as reused."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import frictionstage
from frictionstage.params import ParameterError
from frictionstage.study import CaseStatus, load_study
from frictionstage.study.store import StudyStore

STUDY = '[study]\nduration = 1e-3\n\n[axes]\n"drive.amplitude" = [120.0, 140.0, 150.0]\n'

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def fake(index, x):
    return {"index": index, "status": 0, "error": "", "attempts": 1, "x_m": x, "y_m": 2 * x}


def truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: max(1, len(data) // 2)])


@pytest.fixture
def store(tmp_path):
    (tmp_path / "study.toml").write_text(STUDY)
    study = load_study(tmp_path / "study.toml")
    st = StudyStore.open(tmp_path / "s", study)
    with st.locked():
        st.write([fake(0, 1e-6), fake(1, 2e-6)])
    return tmp_path / "s", study


def test_a_sound_store_has_no_damage(store):
    path, study = store
    assert StudyStore.open(path, study).check() == []


@pytest.mark.parametrize("array", ["x_m", "status", "drive.amplitude"])
def test_a_truncated_chunk_is_found_and_named(store, array):
    path, study = store
    truncate(path / array / "c" / "0")
    damage = StudyStore.open(path, study).check()
    assert [d.array for d in damage] == [array]
    assert (damage[0].start, damage[0].stop) == (0, 3)


def test_a_missing_chunk_of_finished_cases_is_damage(store):
    path, study = store
    st = StudyStore.open(path, study)
    with st.locked():
        st.record_files()  # the manifest lists the chunk files written
    (path / "y_m" / "c" / "0").unlink()
    damage = StudyStore.open(path, study).check()
    assert [(d.array, d.reason) for d in damage] == [("y_m", "its chunk file is missing")]


def test_a_missing_chunk_of_pending_cases_only_is_not_damage(tmp_path):
    (tmp_path / "study.toml").write_text(STUDY)
    study = load_study(tmp_path / "study.toml")
    StudyStore.open(tmp_path / "s", study)  # nothing computed: no output chunk written yet
    assert StudyStore.open(tmp_path / "s", study).check() == []


def test_repair_makes_the_damaged_cases_pending_and_the_store_readable(store):
    path, study = store
    truncate(path / "x_m" / "c" / "0")
    st = StudyStore.open(path, study)
    with st.locked():
        assert st.repair(st.check()) == 2  # the two finished cases of the chunk
        assert st.check() == []
        assert st.counts() == {"ok": 0, "failed": 0, "pending": 3}
    ds = xr.open_zarr(path)
    assert (ds.status.values == CaseStatus.PENDING).all()


def test_unreadable_metadata_is_damage_named_in_one_line(store):
    path, study = store
    (path / "zarr.json").write_text("{ not json")
    with pytest.raises(ParameterError, match=r"study store is damaged \(its Zarr metadata"):
        StudyStore.open(path, study)


def cli(*args):
    env = dict(os.environ)
    src = str(Path(frictionstage.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-m", "frictionstage.cli", "study", *map(str, args)],
        capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip


def test_a_damaged_store_is_refused_then_repaired_and_never_counted_as_reused(tmp_path):
    (tmp_path / "study.toml").write_text(STUDY)
    out = tmp_path / "s"
    first = cli(tmp_path / "study.toml", "--out", out, "--workers", "1", "--no-report")
    assert first.returncode == 0, first.stderr
    x_before = xr.open_zarr(out).x_m.values.copy()
    truncate(out / "x_m" / "c" / "0")
    refused = cli(tmp_path / "study.toml", "--out", out, "--workers", "1", "--no-report")
    assert refused.returncode == 2, refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    assert "damaged: x_m (cases 0-2" in refused.stderr and "--repair" in refused.stderr
    repaired = cli(
        tmp_path / "study.toml", "--out", out, "--workers", "1", "--no-report", "--repair"
    )
    assert repaired.returncode == 0, repaired.stderr
    info = json.loads((out / "study.json").read_text())
    assert info["cases_reused"] == 0 and info["cases_computed_this_run"] == 3
    assert info["cases_repaired"] == 3
    np.testing.assert_array_equal(xr.open_zarr(out).x_m.values, x_before)
