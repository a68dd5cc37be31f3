"""Output folders: user files survive, concurrent writers fail, signals leave nothing partial."""

import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import frictionstage
from frictionstage.outputs import (
    MANIFEST_NAME,
    Terminated,
    check_output_folder,
    install_signal_handlers,
    output_folder,
    read_manifest,
)
from frictionstage.params import ParameterError

OUR_FILES = [MANIFEST_NAME, "summary.json", "trajectory.csv"]
SRC = str(Path(frictionstage.__file__).resolve().parents[1])


def _tree(folder: Path) -> dict[str, str]:
    """Every file below ``folder`` with its text (folders end in ``/``)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        out[rel + "/" if p.is_dir() else rel] = "" if p.is_dir() else p.read_text()
    return out


def _user_folder(path: Path) -> dict[str, str]:
    (path / "chapter").mkdir(parents=True)
    (path / "chapter" / "intro.tex").write_text("\\section{Intro}")
    (path / "data.csv").write_text("1,2\n")
    (path / "summary.json").write_text("the user's own summary")
    return _tree(path)


def _write_results(tmp: Path, tag: str = "new", names=("summary.json", "trajectory.csv")) -> None:
    for name in names:
        (tmp / name).write_text(f"{tag} {name}")


# ---------------------------------------------------------------------------- new folder
def test_new_folder_appears_complete_with_a_manifest(tmp_path):
    out = tmp_path / "run"
    with output_folder(out, command="simulate") as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".run.frictionstage-partial-")
        assert not out.exists()  # appears only when complete
        _write_results(tmp)
        (tmp / "figs").mkdir()
        (tmp / "figs" / "a.png").write_text("png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no lock, no temporary
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["tool"] == "frictionstage" and manifest["command"] == "simulate"
    assert manifest["version"] == frictionstage.__version__
    assert manifest["files"] == ["figs/a.png", "summary.json", "trajectory.csv"]
    assert (out / "summary.json").read_text() == "new summary.json"


def test_failed_block_leaves_nothing(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="boom"), output_folder(out) as tmp:
        _write_results(tmp)
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------- existing folder
def test_folder_of_user_files_is_refused_and_untouched(tmp_path):
    out = tmp_path / "mine"
    before = _user_folder(out)
    with pytest.raises(ParameterError) as info:
        with output_folder(out, command="simulate") as tmp:
            _write_results(tmp)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("--out ")
    assert "not a frictionstage output folder" in msg
    for name in ("chapter/", "data.csv", "summary.json", "--overwrite"):
        assert name in msg
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]
    with pytest.raises(ParameterError, match="out_dir"):
        check_output_folder(out, flag="out_dir")


def test_overwrite_writes_into_it_and_keeps_user_files(tmp_path):
    out = tmp_path / "mine"
    before = _user_folder(out)
    with output_folder(out, overwrite=True, command="simulate") as tmp:
        _write_results(tmp, "first", ("summary.json", "trajectory.csv", "extra.png"))
    after = _tree(out)
    for name in ("chapter/", "chapter/intro.tex", "data.csv"):
        assert after[name] == before[name]
    assert after["summary.json"] == "first summary.json"  # a same-named file is replaced
    assert read_manifest(out)["files"] == ["extra.png", "summary.json", "trajectory.csv"]

    # A folder holding our files and the user's is still refused without overwrite ...
    with pytest.raises(ParameterError, match="did not write .*chapter/, data.csv"):
        check_output_folder(out)
    # ... and a second overwrite replaces our earlier files, dropping the one not written again.
    with output_folder(out, overwrite=True) as tmp:
        _write_results(tmp, "second")
    after = _tree(out)
    assert "extra.png" not in after
    assert after["trajectory.csv"] == "second trajectory.csv"
    assert after["data.csv"] == before["data.csv"] and after["chapter/intro.tex"]
    assert read_manifest(out)["files"] == ["summary.json", "trajectory.csv"]


def test_earlier_output_is_replaced_without_overwrite(tmp_path):
    out = tmp_path / "run"
    with output_folder(out, command="simulate") as tmp:
        _write_results(tmp, "old", ("summary.json", "trajectory.csv", "x"))
        (tmp / "sub").mkdir()
        (tmp / "sub" / "old.txt").write_text("old")
    with output_folder(out, command="move") as tmp:
        _write_results(tmp, "new", ("summary.json", "error.png"))
    assert _tree(out) == {
        MANIFEST_NAME: (out / MANIFEST_NAME).read_text(),
        "error.png": "new error.png",
        "summary.json": "new summary.json",
    }
    assert read_manifest(out)["command"] == "move"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_empty_folder_is_written_in_place(tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    ino = out.stat().st_ino
    with output_folder(out) as tmp:
        assert tmp.parent == out  # staged inside: each file renamed on the same file system
        _write_results(tmp)
    assert out.stat().st_ino == ino  # the folder itself was neither renamed nor replaced
    assert sorted(p.name for p in out.iterdir()) == [
        MANIFEST_NAME,
        "summary.json",
        "trajectory.csv",
    ]


def test_failure_in_an_existing_folder_keeps_everything(tmp_path):
    out = tmp_path / "mine"
    before = _user_folder(out)
    with pytest.raises(RuntimeError), output_folder(out, overwrite=True) as tmp:
        _write_results(tmp)
        raise RuntimeError("boom")
    assert _tree(out) == before


def test_manifest_cannot_claim_files_outside_its_folder(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (tmp_path / "precious.txt").write_text("keep")
    (out / "a.txt").write_text("a")
    manifest = {"tool": "frictionstage", "files": ["a.txt", "../precious.txt"]}
    (out / MANIFEST_NAME).write_text(json.dumps(manifest))
    assert read_manifest(out) is None
    with pytest.raises(ParameterError, match="not a frictionstage output folder"):
        check_output_folder(out)
    with output_folder(out, overwrite=True) as tmp:
        _write_results(tmp)
    assert (tmp_path / "precious.txt").read_text() == "keep"
    assert (out / "a.txt").read_text() == "a"


# ---------------------------------------------------------------------------- ., links, mounts
def test_out_dot_writes_into_the_current_folder(tmp_path, monkeypatch):
    cwd = tmp_path / "work"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    with output_folder(".", command="simulate") as tmp:
        _write_results(tmp)
    assert Path.cwd() == cwd and cwd.is_dir()
    assert sorted(p.name for p in cwd.iterdir()) == [
        MANIFEST_NAME,
        "summary.json",
        "trajectory.csv",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]  # no ..partial-* debris
    with output_folder(".") as tmp:  # an earlier output in the current folder: replaced
        _write_results(tmp, "again")
    assert (cwd / "summary.json").read_text() == "again summary.json"


def test_symlink_to_a_folder_writes_into_its_target(tmp_path):
    target = tmp_path / "real"
    target.mkdir()
    link = tmp_path / "link"
    link.symlink_to(target, target_is_directory=True)
    for tag in ("first", "second"):
        with output_folder(link) as tmp:
            _write_results(tmp, tag)
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert (target / "summary.json").read_text() == "second summary.json"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]  # no .old-* debris


@pytest.mark.parametrize(
    ("make", "out", "expected"),
    [
        (lambda d: (d / "out").write_text("x"), "out", "exists and is not a folder"),
        (lambda d: None, "missing/out", "parent folder .* does not exist"),
        (lambda d: (d / "a").write_text("x"), "a/out", "is not a folder"),
        (lambda d: (d / "out").symlink_to(d / "gone"), "out", "symbolic link to a missing"),
    ],
)
def test_unusable_places_give_one_line_naming_out(tmp_path, make, out, expected):
    make(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(ParameterError, match=expected) as info:
        with output_folder(tmp_path / out):
            pass
    assert str(info.value).startswith("--out ") and "\n" not in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def _chmod_is_effective(folder: Path) -> bool:
    probe = folder / "probe"
    try:
        probe.write_text("x")
    except PermissionError:
        return True
    probe.unlink()
    return False


def test_read_only_parent(tmp_path):
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o555)
    try:
        if not _chmod_is_effective(parent):
            pytest.skip("running as root: chmod does not stop writing")
        with pytest.raises(ParameterError, match=r"--out .*cannot write there"):
            with output_folder(parent / "out"):
                pass
        assert list(parent.iterdir()) == []
    finally:
        parent.chmod(0o755)


def test_read_only_file_system_is_one_line(tmp_path, monkeypatch):
    # A read-only mount, emulated: creating anything below tmp_path fails with EROFS.
    real_open, real_mkdir = os.open, os.mkdir

    def refuse(path, *args, **kwargs):
        if str(path).startswith(str(tmp_path)):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return (real_open if refuse.kind == "open" else real_mkdir)(path, *args, **kwargs)

    def fake_open(path, *args, **kwargs):
        refuse.kind = "open"
        return refuse(path, *args, **kwargs)

    def fake_mkdir(path, *args, **kwargs):
        refuse.kind = "mkdir"
        return refuse(path, *args, **kwargs)

    monkeypatch.setattr(os, "open", fake_open)
    monkeypatch.setattr(os, "mkdir", fake_mkdir)
    with pytest.raises(ParameterError) as info:
        with output_folder(tmp_path / "out"):
            pass
    msg = str(info.value)
    assert msg.startswith("--out ") and "cannot write there (Read-only file system)" in msg


# ---------------------------------------------------------------------------- permissions
@pytest.mark.parametrize("umask", [0o022, 0o027])
@pytest.mark.parametrize("exists", [False, True])
def test_folders_get_normal_permissions(tmp_path, umask, exists):
    out = tmp_path / "run"
    if exists:
        out.mkdir(mode=0o700)
        out.chmod(0o700)
    old = os.umask(umask)
    try:
        with output_folder(out) as tmp:
            (tmp / "sub").mkdir()
            (tmp / "sub" / "f").write_text("x")
    finally:
        os.umask(old)
    if not exists:  # an existing folder keeps the permissions its owner gave it
        assert out.stat().st_mode & 0o777 == 0o777 & ~umask
    assert (out / MANIFEST_NAME).stat().st_mode & 0o777 == 0o666 & ~umask


# ---------------------------------------------------------------------------- processes
def _child(tmp_path: Path, body: str) -> subprocess.Popen:
    script = tmp_path / "child.py"
    script.write_text(
        "import sys, time\nfrom pathlib import Path\n"
        "from frictionstage.outputs import output_folder\n" + textwrap.dedent(body)
    )
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    line = child.stdout.readline()  # the child says when it is inside the block
    if line.strip() != "ready":
        child.kill()
        raise AssertionError(f"child did not start: {line!r} {child.communicate()[1]}")
    return child


def test_second_concurrent_writer_fails_at_once(tmp_path):
    out = tmp_path / "run"
    child = _child(
        tmp_path,
        f"""
        with output_folder({str(out)!r}, command="simulate") as tmp:
            (tmp / "summary.json").write_text("child")
            print("ready", flush=True)
            time.sleep(60)
        """,
    )
    try:
        with pytest.raises(ParameterError) as info:
            with output_folder(out, command="move") as tmp:
                (tmp / "summary.json").write_text("parent")
        assert child.poll() is None  # refused while the other run holds it, not after it
        msg = str(info.value)
        assert msg.startswith(f"--out {str(out)!r}") and "\n" not in msg
        assert f"pid {child.pid}" in msg and "simulate" in msg and "another frictionstage" in msg
    finally:
        child.kill()  # SIGKILL: no cleanup in the child
        child.wait()
    # The killed holder's lock is released by the kernel: the next writer proceeds, and removes
    # the staging folder the killed run left beside the target.
    with output_folder(out) as tmp:
        (tmp / "summary.json").write_text("after")
    assert (out / "summary.json").read_text() == "after"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["child.py", "run"]


@pytest.mark.parametrize("existing", [False, True])
@pytest.mark.parametrize("signame", ["SIGTERM", "SIGHUP"])
def test_signal_mid_block_leaves_nothing_partial(tmp_path, signame, existing):
    out = tmp_path / "run"
    before = _user_folder(out) if existing else None
    child = _child(
        tmp_path,
        f"""
        with output_folder({str(out)!r}, overwrite=True) as tmp:
            with open(tmp / "trajectory.csv", "w") as fh:
                fh.write("time_s\\n0\\n")
                fh.flush()
                print("ready", flush=True)
                time.sleep(60)
        print("block ended normally", flush=True)
        """,
    )
    child.send_signal(getattr(signal, signame))
    stdout, stderr = child.communicate(timeout=30)
    assert child.returncode == 128 + getattr(signal, signame), stderr
    assert "Traceback" not in stderr and "ended normally" not in stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["child.py"] + (
        ["run"] if existing else []
    )
    if existing:
        assert _tree(out) == before


def test_ignored_sighup_stays_ignored_and_handlers_are_restored(tmp_path):
    old_hup = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as under nohup
    try:
        with output_folder(tmp_path / "run"):
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    finally:
        signal.signal(signal.SIGHUP, old_hup)


def test_install_signal_handlers_raises_terminated():
    restore = install_signal_handlers()
    try:
        with pytest.raises(Terminated) as info:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)  # the handler runs at the next bytecode boundary
        assert info.value.exit_status == 143 and info.value.code == 143
        assert str(info.value) == "terminated by SIGTERM"
        assert isinstance(info.value, SystemExit)
    finally:
        restore()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_debris_of_a_killed_run_is_not_a_user_file(tmp_path):
    out = tmp_path / "run"
    with output_folder(out) as tmp:
        _write_results(tmp)
    # what SIGKILL during an in-place update leaves: a staging folder and a stale lock file
    (out / ".frictionstage-partial-abc123").mkdir()
    (out / ".frictionstage-partial-abc123" / "summary.json").write_text("half")
    (tmp_path / ".run.frictionstage.lock").write_text('{"pid": 1}')
    with output_folder(out) as tmp:
        _write_results(tmp, "next")
    assert sorted(p.name for p in out.iterdir()) == [
        MANIFEST_NAME,
        "summary.json",
        "trajectory.csv",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
