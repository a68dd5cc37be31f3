"""A problem is what it holds: a sampled drive is known by its samples, not its file name.

Equality, hashing, the TOML round trip, ``with_values`` and a study's fingerprint go by the
samples; relative waveform paths resolve against the file that names them, never against
the working folder; a changed actuator count keeps or refuses the drive.
"""

import math

import numpy as np
import pytest

from frictionstage import Problem
from frictionstage.drive import EllipticalDrive, SampledDrive
from frictionstage.params import ParameterError
from frictionstage.problem import load_problem
from frictionstage.study import load_study


def wave(scale=1.0, rows=33):
    """A smooth periodic waveform for three actuators (the last row equals the first)."""
    t = np.linspace(0.0, 1e-3, rows)
    phase = 2.0 * math.pi * t / t[-1]
    e = np.empty((rows, 3, 3))
    for j in range(3):
        for i in range(3):
            e[:, j, i] = scale * 100.0 * np.sin(phase + 0.3 * i + 0.1 * j)
    e[-1] = e[0]
    return t, e


def sampled_problem(drive):
    return Problem.from_preset("thesis").replace(drive=drive)


def write_csv(path, scale=1.0):
    SampledDrive(*wave(scale)).to_csv(path)
    return path


def test_problems_with_other_samples_differ_and_equal_samples_are_equal(tmp_path):
    a = sampled_problem(SampledDrive(*wave(1.0)))
    b = sampled_problem(SampledDrive(*wave(1.5)))
    assert a != b
    assert hash(a) != hash(b)
    # the same samples read from two files in two folders: one problem
    (tmp_path / "x").mkdir()
    (tmp_path / "y").mkdir()
    c = sampled_problem(SampledDrive.from_csv(write_csv(tmp_path / "x" / "one.csv")))
    d = sampled_problem(SampledDrive.from_csv(write_csv(tmp_path / "y" / "two.csv")))
    assert c == d
    assert hash(c) == hash(d)
    assert c == a  # and the same as the samples given in memory


def test_toml_round_trip_keeps_a_copy_of_the_samples(tmp_path, monkeypatch):
    problem = sampled_problem(SampledDrive(*wave(1.2)))
    out = tmp_path / "run"
    out.mkdir()
    problem.to_toml(out / "problem.toml", run={"duration": 1e-3})
    assert (out / "waveform.csv").is_file()
    text = (out / "problem.toml").read_text()
    assert 'waveform = "waveform.csv"' in text
    assert problem.drive.sha256 in text
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    back, run = load_problem(out / "problem.toml")
    assert back == problem
    assert run == {"duration": 1e-3}
    np.testing.assert_array_equal(back.drive.samples, problem.drive.samples)


def test_an_edited_waveform_is_refused_by_the_problem_that_recorded_it(tmp_path):
    problem = sampled_problem(SampledDrive(*wave(1.0)))
    problem.to_toml(tmp_path / "problem.toml")
    write_csv(tmp_path / "waveform.csv", scale=2.0)
    with pytest.raises(ParameterError, match=r"waveform .*waveform\.csv.*other samples"):
        load_problem(tmp_path / "problem.toml")


def test_to_toml_never_overwrites_another_waveform(tmp_path):
    write_csv(tmp_path / "waveform.csv", scale=3.0)
    before = (tmp_path / "waveform.csv").read_bytes()
    problem = sampled_problem(SampledDrive(*wave(1.0)))
    with pytest.raises(ParameterError, match="holds another waveform"):
        problem.to_toml(tmp_path / "problem.toml")
    assert (tmp_path / "waveform.csv").read_bytes() == before
    assert not (tmp_path / "problem.toml").exists()


def test_relative_waveform_resolves_against_the_file_not_the_working_folder(tmp_path, monkeypatch):
    (tmp_path / "case").mkdir()
    write_csv(tmp_path / "case" / "w.csv", scale=1.0)
    (tmp_path / "case" / "p.toml").write_text('[drive]\nkind = "samples"\nwaveform = "w.csv"\n')
    decoy = tmp_path / "cwd"
    decoy.mkdir()
    write_csv(decoy / "w.csv", scale=5.0)
    monkeypatch.chdir(decoy)
    problem, _ = load_problem(tmp_path / "case" / "p.toml")
    assert problem.drive == SampledDrive(*wave(1.0))
    assert problem.drive != SampledDrive(*wave(5.0))


def test_with_values_of_an_in_memory_drive_reads_no_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_csv(tmp_path / "waveform.csv", scale=4.0)  # an unrelated file in the working folder
    drive = SampledDrive(*wave(1.0))
    problem = sampled_problem(drive)
    changed = problem.with_values({"drive.interpolation": "cubic"})
    assert changed.drive.interpolation == "cubic"
    np.testing.assert_array_equal(changed.drive.samples, drive.samples)
    same = problem.with_values({"parameters.gap": 2e-6})
    assert same.drive == drive
    with pytest.raises(ParameterError, match="drive.waveform: expected an absolute path"):
        problem.with_values({"drive.waveform": "waveform.csv"})
    other = problem.with_values({"drive.waveform": str(tmp_path / "waveform.csv")})
    assert other.drive == SampledDrive(*wave(4.0))


def test_a_changed_waveform_changes_the_study_fingerprint(tmp_path):
    write_csv(tmp_path / "w.csv", scale=1.0)
    (tmp_path / "study.toml").write_text(
        '[problem.drive]\nkind = "samples"\nwaveform = "w.csv"\n\n'
        '[study]\nduration = 1e-3\n\n[axes]\n"parameters.gap" = [1e-6, 2e-6]\n'
    )
    first = load_study(tmp_path / "study.toml").fingerprint
    assert load_study(tmp_path / "study.toml").fingerprint == first
    write_csv(tmp_path / "w.csv", scale=1.01)
    assert load_study(tmp_path / "study.toml").fingerprint != first


def test_an_edited_waveform_recomputes_the_studys_cases(tmp_path, capsys):
    """The store of a study on a sampled drive, run again after its CSV was edited in place:
    every case is computed again (none reused), with a note naming the waveform, and the
    store then holds what a fresh store of the edited study holds.  Anything else that
    differs is still refused."""
    import xarray as xr

    from frictionstage.study import run_study

    write_csv(tmp_path / "w.csv", scale=1.0)
    study = tmp_path / "study.toml"
    study.write_text(
        '[problem.drive]\nkind = "samples"\nwaveform = "w.csv"\n\n'
        '[study]\nduration = 1e-3\n\n[axes]\n"parameters.gap" = [1e-6, 2e-6]\n'
    )
    kw = {"scheduler": "inline", "progress": False, "report": False}
    first = run_study(study, tmp_path / "s", **kw)
    assert first.cases_computed_this_run == 2
    before = xr.open_zarr(tmp_path / "s", chunks=None).x_m.values
    write_csv(tmp_path / "w.csv", scale=0.8)
    again = run_study(study, tmp_path / "s", **kw)
    assert again.cases_computed_this_run == 2 and again.cases_reused == 0
    assert "drive.waveform (its samples) changed" in capsys.readouterr().err
    fresh = run_study(study, tmp_path / "fresh", **kw)
    a = xr.open_zarr(tmp_path / "s", chunks=None)
    b = xr.open_zarr(tmp_path / "fresh", chunks=None)
    np.testing.assert_array_equal(a.x_m.values, b.x_m.values)
    assert np.all(np.abs(a.x_m.values - before) > 0)  # the edit moved every case
    # the same store, run once more, reuses everything
    assert run_study(study, tmp_path / "s", **kw).cases_reused == fresh.cases_computed_this_run
    study.write_text(study.read_text().replace("2e-6]", "3e-6]"))
    with pytest.raises(ParameterError, match="holds a different study"):
        run_study(study, tmp_path / "s", **kw)


def test_csv_with_a_byte_order_mark_is_read(tmp_path):
    plain = write_csv(tmp_path / "plain.csv")
    marked = tmp_path / "marked.csv"
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    assert SampledDrive.from_csv(marked) == SampledDrive.from_csv(plain)


def test_toml_with_a_byte_order_mark_is_read(tmp_path):
    path = tmp_path / "p.toml"
    path.write_bytes(b"\xef\xbb\xbf[parameters]\ngap = 3e-6\n")
    problem, _ = load_problem(path)
    assert problem.parameters.gap == 3e-6


@pytest.mark.parametrize("column", ["time_s", "e_2_1"])
def test_duplicated_csv_columns_are_refused(tmp_path, column):
    plain = write_csv(tmp_path / "plain.csv").read_text().splitlines()
    header = plain[0].split(",")
    body = [line.split(",") for line in plain[1:]]
    k = header.index(column)
    lines = [",".join(header + [column])] + [",".join(row + [row[k]]) for row in body]
    (tmp_path / "dup.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ParameterError, match=f"column '{column}' appears twice"):
        SampledDrive.from_csv(tmp_path / "dup.csv")


def test_quoted_cells_and_blank_lines_read_as_plain_ones(tmp_path):
    plain = write_csv(tmp_path / "plain.csv").read_text().splitlines()
    quoted = [plain[0]] + [",".join(f'"{c}"' for c in line.split(",")) for line in plain[1:]]
    quoted.insert(3, "")
    (tmp_path / "q.csv").write_text("\n".join(quoted) + "\n")
    assert SampledDrive.from_csv(tmp_path / "q.csv") == SampledDrive.from_csv(
        tmp_path / "plain.csv"
    )


def test_changing_the_actuator_count_keeps_a_uniform_drive():
    problem = Problem.from_preset("thesis").replace(
        drive=EllipticalDrive((30.0, 30.0, 30.0), amplitude=120.0)
    )
    four = problem.with_values({"parameters.actuator_angles_deg": [0, 90, 180, 270]})
    assert four.drive.directions_deg == (30.0, 30.0, 30.0, 30.0)
    assert four.drive.amplitudes == (120.0,) * 4


def test_changing_the_actuator_count_refuses_a_drive_it_cannot_carry_over():
    problem = Problem.from_preset("thesis").replace(drive=EllipticalDrive((0.0, 60.0, 120.0)))
    with pytest.raises(ParameterError, match=r"drive\.directions_deg: .*4 actuators"):
        problem.with_values({"parameters.actuator_angles_deg": [0, 90, 180, 270]})
    sampled = sampled_problem(SampledDrive(*wave()))
    with pytest.raises(ParameterError, match="drive: .*waveform has columns per actuator"):
        sampled.with_values({"parameters.actuator_angles_deg": [0, 90, 180, 270]})
    # given together with the drive, the change is taken
    both = problem.with_values(
        {
            "parameters.actuator_angles_deg": [0, 90, 180, 270],
            "drive.directions_deg": [0, 10, 20, 30],
        }
    )
    assert both.drive.directions_deg == (0.0, 10.0, 20.0, 30.0)


def test_study_and_parameter_files_with_a_byte_order_mark_are_read(tmp_path):
    from frictionstage import StageParameters

    (tmp_path / "study.toml").write_bytes(
        b'\xef\xbb\xbf[study]\nduration = 1e-3\n\n[axes]\n"parameters.gap" = [1e-6, 2e-6]\n'
    )
    assert load_study(tmp_path / "study.toml").n_cases == 2
    (tmp_path / "p.toml").write_bytes(b"\xef\xbb\xbf[parameters]\ngap = 4e-6\n")
    assert StageParameters.from_toml(tmp_path / "p.toml").gap == 4e-6
