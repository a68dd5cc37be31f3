"""Every subcommand, given a malformed path or file where it takes one, refuses it with exit
code 2 and one line naming it: never an internal exception, never a traceback."""

import pytest

from frictionstage.cli import main

BOM = b"\xef\xbb\xbf"

#: Malformed input files, by name: their bytes (None: a folder of that name; absent: missing).
FILES = {
    "missing.toml": ...,
    "folder.toml": None,
    "binary.toml": b"\x00\xff\xfe\x80 junk",
    "empty.toml": b"",  # an empty problem file is a valid one; a graph or study needs more
    "bom-garbage.toml": BOM + b"[parameters\n",
    "truncated.toml": b"[parameters]\ngap = ",
    "alias.toml": b"[parameters]\nkz = 1e7\ncontact_stiffness = 2e7\n",
    "unknown.toml": b"[parameters]\nno_such_field = 1\n",
    "badrun.toml": b"[run]\nduration = 'long'\n",
    "wave-missing.toml": b"[drive]\nkind = 'samples'\nwaveform = 'nowhere.csv'\n",
    "missing.csv": ...,
    "folder.csv": None,
    "binary.csv": b"\xff\xfe\x00\x01",
    "empty.csv": b"",
    "header-only.csv": b"time_s,e_1_1,e_2_1,e_3_1\n",
    "text.csv": b"time_s,e_1_1\nzero,one\n",
}

#: Each subcommand's arguments when everything else is fine ({out}: a fresh output path).
BASE = {
    "simulate": ["simulate", "--duration", "1e-3", "--out", "{out}"],
    "reproduce": ["reproduce", "--out", "{out}"],
    "move": ["move", "--to", "1e-6", "0", "0", "--out", "{out}"],
    "track": ["track", "--circle", "1e-6", "2", "--out", "{out}"],
    "analyze": ["analyze"],
    "export-fmu": ["export-fmu", "--out", "{out}.fmu"],
    "bondgraph": ["bondgraph", "--graph", "stage", "--out", "{out}"],
    "study": ["study", "study.toml", "--out", "{out}"],
}
PROBLEM_COMMANDS = ("simulate", "move", "track", "analyze", "export-fmu")
OUT_COMMANDS = ("simulate", "reproduce", "move", "track", "bondgraph", "study")
BAD_PARAMS = [name for name in FILES if name.endswith(".toml") and name != "empty.toml"]
BAD_CSV = [name for name in FILES if name.endswith(".csv")]


@pytest.fixture
def folder(tmp_path, monkeypatch):
    for name, content in FILES.items():
        if content is None:
            (tmp_path / name).mkdir()
        elif content is not ...:
            (tmp_path / name).write_bytes(content)
    (tmp_path / "afile").write_text("a file, not a folder\n")
    (tmp_path / "study.toml").write_text(
        '[study]\nduration = 1e-3\n\n[axes]\n"parameters.gap" = [1e-6, 2e-6]\n'
    )
    monkeypatch.chdir(tmp_path)
    return tmp_path


def refused(argv, capsys):
    """Run the command line in this process: exit 2, one line, no traceback."""
    code = main([a.replace("{out}", "fresh-out") for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, (argv, code, err)
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


def with_arg(command, flag, value):
    argv = list(BASE[command])
    if flag in argv:
        argv[argv.index(flag) + 1] = value
    else:
        argv += [flag, value]
    return argv


@pytest.mark.parametrize("name", BAD_PARAMS)
@pytest.mark.parametrize("command", PROBLEM_COMMANDS)
def test_malformed_problem_files_are_refused(folder, capsys, command, name):
    err = refused(with_arg(command, "--params", name), capsys)
    assert name in err or "nowhere.csv" in err


@pytest.mark.parametrize("name", ["missing.toml", "folder.toml", "binary.toml", "alias.toml"])
@pytest.mark.parametrize("command", ["move", "track"])
def test_malformed_plant_files_are_refused(folder, capsys, command, name):
    err = refused(with_arg(command, "--plant-params", name), capsys)
    assert name in err


@pytest.mark.parametrize("out", ["afile", "afile/sub", "no/such/parent/out"])
@pytest.mark.parametrize("command", OUT_COMMANDS)
def test_malformed_output_folders_are_refused(folder, capsys, command, out):
    err = refused(with_arg(command, "--out", out), capsys)
    assert "--out" in err and out in err


@pytest.mark.parametrize("out", ["afile/stage.fmu", "folder.toml", "stage.txt"])
def test_malformed_fmu_paths_are_refused(folder, capsys, out):
    err = refused(with_arg("export-fmu", "--out", out), capsys)
    assert "--out" in err and out in err


@pytest.mark.parametrize("name", BAD_CSV)
def test_malformed_waveforms_are_refused(folder, capsys, name):
    argv = [*BASE["simulate"], "--drive", "samples", "--waveform", name]
    assert name in refused(argv, capsys)


@pytest.mark.parametrize("name", ["missing.toml", "folder.toml", "binary.toml", "empty.toml"])
def test_malformed_graphs_are_refused(folder, capsys, name):
    assert name in refused(with_arg("bondgraph", "--graph", name), capsys)


@pytest.mark.parametrize(
    "name", ["missing.toml", "folder.toml", "binary.toml", "empty.toml", "bom-garbage.toml"]
)
def test_malformed_study_files_are_refused(folder, capsys, name):
    argv = list(BASE["study"])
    argv[1] = name
    assert name in refused(argv, capsys)
