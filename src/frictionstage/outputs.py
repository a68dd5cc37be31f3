"""Output folders: complete or absent, and never deleting what frictionstage did not write.

Every command that writes results (``simulate``, ``move``, ``track``, ``reproduce``) goes
through :func:`output_folder`::

    with output_folder("run", command="simulate") as tmp:
        (tmp / "summary.json").write_text(...)

The block writes into ``tmp``, a fresh empty folder.  When the block succeeds its files are
moved into the target:

- a target that does not exist is built beside it under a hidden temporary name
  (``.run.frictionstage-partial-*``) and renamed into place, so it appears only when complete;
- an existing target (an empty folder, an earlier frictionstage output, ``.``, a mount point, a
  symbolic link to a folder) is updated in place, file by file: each file is written under a
  temporary name inside the target and renamed over its final name, so a reader never sees a
  half-written file.  The folder itself is never renamed or removed.

Each output folder carries a manifest, :data:`MANIFEST_NAME`, naming the tool, its version, the
command and the files it wrote.  An existing folder is written into only if it is empty or a
frictionstage output folder that holds nothing beyond its manifest's files; anything else is
refused with a one-line :class:`~frictionstage.params.ParameterError` unless ``overwrite`` is
given.  With ``overwrite`` frictionstage writes its own files into the folder (replacing files
of the same name) and keeps everything else: it deletes only files that its manifest says it
wrote.

A lock (:func:`fcntl.flock` on a hidden lock file beside the target, or inside it when its
parent cannot be written) is taken when the block starts, so a second concurrent writer to the
same folder fails at once, naming the folder and the process that holds it.

SIGTERM and SIGHUP during the block become a :class:`Terminated` exception (see
:func:`install_signal_handlers`), so the temporary files are removed as they are on Ctrl-C and
the process exits with status 128 + the signal number.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import json
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from frictionstage.params import ParameterError

__all__ = [
    "MANIFEST_NAME",
    "Terminated",
    "check_output_folder",
    "folder_lock",
    "install_signal_handlers",
    "output_folder",
    "read_manifest",
    "record_files",
]

#: Name of the manifest file that marks a frictionstage output folder.
MANIFEST_NAME = ".frictionstage.json"

#: Name of the lock file inside a target whose parent folder cannot be written.
_INSIDE_LOCK = ".frictionstage.lock"
#: Prefix of the staging folder inside a target that is updated in place.
_STAGING_PREFIX = ".frictionstage-partial-"
#: Prefix of a file being renamed into place (the manifest).
_TMP_FILE_PREFIX = ".frictionstage-tmp-"
#: Names inside a target that are frictionstage's own bookkeeping, never a user's file.
_OWN_NAMES = (MANIFEST_NAME, _INSIDE_LOCK)


# ---------------------------------------------------------------------------- signals
class Terminated(SystemExit):
    """SIGTERM or SIGHUP received: unwinds like Ctrl-C, then exits with 128 + the signal.

    It derives from :class:`SystemExit`, so a caller that does not catch it still exits with the
    conventional status and without a traceback; the CLI may catch it to print a message.

    Attributes
    ----------
    signum : int
        The signal number.
    exit_status : int
        ``128 + signum`` (143 for SIGTERM, 129 for SIGHUP).
    """

    def __init__(self, signum: int) -> None:
        super().__init__(128 + signum)
        self.signum = signum
        self.exit_status = 128 + signum

    @property
    def signal_name(self) -> str:
        """The signal's name, e.g. ``"SIGTERM"``."""
        try:
            return signal.Signals(self.signum).name
        except ValueError:  # pragma: no cover - only the signals we install are raised
            return f"signal {self.signum}"

    def __str__(self) -> str:
        return f"terminated by {self.signal_name}"


#: Signals turned into :class:`Terminated` by :func:`install_signal_handlers`.
TERMINATING_SIGNALS: tuple[int, ...] = tuple(
    s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None
)

# A signal that arrives while files are being renamed into place (or removed) is held until
# that finishes, so it cannot leave a half-moved folder; a thread-local counter would not help,
# since Python runs every handler on the main thread.
_defer_depth = 0
_pending_signal: int | None = None


def _raise_terminated(signum: int, frame: Any) -> None:
    global _pending_signal
    if _defer_depth > 0:
        _pending_signal = signum
        return
    raise Terminated(signum)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold :class:`Terminated` (and Ctrl-C) until the block has finished."""
    global _defer_depth, _pending_signal
    main = threading.current_thread() is threading.main_thread()
    old_int = None
    if main and _defer_depth == 0:
        old_int = signal.getsignal(signal.SIGINT)
        if old_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, _raise_terminated_or_interrupt)
        else:
            old_int = None
    _defer_depth += 1
    try:
        yield
    finally:
        _defer_depth -= 1
        if old_int is not None:
            signal.signal(signal.SIGINT, old_int)
        if _defer_depth == 0 and _pending_signal is not None:
            signum, _pending_signal = _pending_signal, None
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            raise Terminated(signum)


def _raise_terminated_or_interrupt(signum: int, frame: Any) -> None:
    global _pending_signal
    if _defer_depth > 0:
        _pending_signal = signum
        return
    raise KeyboardInterrupt


def install_signal_handlers(
    signals: Iterable[int] = TERMINATING_SIGNALS, *, only_default: bool = False
) -> Callable[[], None]:
    """Turn SIGTERM and SIGHUP into a :class:`Terminated` exception.

    Without this, SIGTERM (``kill``, a batch system's time limit) or SIGHUP (a closed terminal)
    ends the process at once and leaves its temporary output behind; with it, ``finally``
    blocks and context managers run as they do on Ctrl-C.

    Parameters
    ----------
    signals : iterable of int
        Signal numbers (default SIGTERM and SIGHUP).
    only_default : bool
        Leave alone a signal whose handler is not the default one: a signal the caller ignores
        (``nohup`` sets SIGHUP to ignored) or handles itself keeps its handler.

    Returns
    -------
    callable
        A function without arguments that restores the previous handlers.

    Raises
    ------
    ValueError
        If called outside the main thread (Python runs signal handlers only there).
    """
    previous: dict[int, Any] = {}
    for signum in signals:
        current = signal.getsignal(signum)
        if only_default and current is not signal.SIG_DFL:
            continue
        previous[signum] = current
        signal.signal(signum, _raise_terminated)

    def restore() -> None:
        for signum, handler in previous.items():
            signal.signal(signum, handler)

    return restore


@contextlib.contextmanager
def _terminating_signals_raise(enabled: bool) -> Iterator[None]:
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield
        return
    restore = install_signal_handlers(only_default=True)
    try:
        yield
    finally:
        restore()


# ---------------------------------------------------------------------------- checks
def _umask() -> int:
    """The process's umask, read without changing it (``os.umask`` would race other threads)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _folder_mode() -> int:
    return 0o777 & ~_umask()


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _show(name: str) -> str:
    return name if name.isprintable() else repr(name)


def read_manifest(folder: str | Path) -> dict | None:
    """The manifest of a frictionstage output folder, or None if it has none (or a broken one).

    Parameters
    ----------
    folder : str or Path
        The folder.

    Returns
    -------
    dict or None
        ``tool`` (``"frictionstage"``), ``version``, ``command``, ``written`` (UTC time, ISO
        8601) and ``files`` (relative paths with ``/``, sorted).
    """
    try:
        with open(Path(folder) / MANIFEST_NAME, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("tool") != "frictionstage":
        return None
    files = data.get("files")
    if not isinstance(files, list) or not all(isinstance(f, str) and _safe_rel(f) for f in files):
        return None
    return data


def _safe_rel(rel: str) -> bool:
    """A manifest path that stays inside its folder (never trust a file to name ``../x``)."""
    parts = rel.split("/")
    return bool(rel) and not rel.startswith("/") and all(p not in ("", ".", "..") for p in parts)


def _foreign_entries(target: Path, manifest: dict | None) -> list[str]:
    """What in ``target`` frictionstage did not write (top-level names, folders with ``/``).

    Only folders that the manifest has files in are descended into, so a large unrelated
    folder is answered from its top level.
    """
    own_files = set(manifest["files"]) if manifest else set()
    own_dirs: set[str] = set()
    for rel in own_files:
        parts = rel.split("/")
        own_dirs.update("/".join(parts[:i]) for i in range(1, len(parts)))
    foreign: list[str] = []

    def scan(folder: Path, prefix: str) -> None:
        with os.scandir(folder) as it:
            for entry in sorted(it, key=lambda e: e.name):
                rel = prefix + entry.name
                if not prefix and (entry.name in _OWN_NAMES or _is_own_debris(entry)):
                    continue
                if entry.is_dir(follow_symlinks=False):
                    if rel in own_dirs:
                        scan(Path(entry.path), rel + "/")
                    else:
                        foreign.append(rel + "/")
                elif rel not in own_files:
                    foreign.append(rel)

    scan(target, "")
    return foreign


def _is_own_debris(entry: os.DirEntry) -> bool:
    """A staging folder or temporary file that a killed frictionstage run left in a target."""
    name = entry.name
    if name.startswith(_STAGING_PREFIX):
        return entry.is_dir(follow_symlinks=False)
    return name.startswith(_TMP_FILE_PREFIX) and entry.is_file(follow_symlinks=False)


def _listing(names: list[str]) -> str:
    shown = ", ".join(_show(n) for n in names[:4])
    return shown + (f" and {len(names) - 4} more" if len(names) > 4 else "")


@dataclass(frozen=True)
class _Target:
    """Where the output goes, as found by :func:`_inspect`."""

    given: str  # as the user wrote it, for messages
    path: Path  # absolute, symbolic links resolved
    exists: bool
    lock_path: Path


def _inspect(out: str | Path, overwrite: bool, flag: str) -> _Target:
    given = str(out)
    label = f"{flag} {given!r}"
    raw = Path(out if str(out) else ".")
    try:
        if raw.is_symlink() and not raw.exists():
            raise ParameterError(f"{label}: is a symbolic link to a missing folder")
        path = Path(os.path.realpath(raw))
    except OSError as exc:
        raise ParameterError(f"{label}: cannot be read ({_reason(exc)})") from None
    parent = path.parent
    if path.exists() and not path.is_dir():
        raise ParameterError(f"{label}: exists and is not a folder")
    exists = path.is_dir()
    if not exists:
        if parent.exists() and not parent.is_dir():
            raise ParameterError(f"{label}: {str(parent)!r} is not a folder")
        if not parent.is_dir():
            raise ParameterError(f"{label}: parent folder {str(parent)!r} does not exist")
    if exists and not os.access(path, os.W_OK | os.X_OK):
        raise ParameterError(f"{label}: cannot write there ({_unwritable_reason(path)})")
    if exists:
        try:
            manifest = read_manifest(path)
            foreign = _foreign_entries(path, manifest)
        except OSError as exc:
            raise ParameterError(f"{label}: cannot be read ({_reason(exc)})") from None
        if foreign and not overwrite:
            if manifest is None:
                what = "is not empty and not a frictionstage output folder"
            else:
                what = "holds files that frictionstage did not write"
            raise ParameterError(
                f"{label}: {what} ({_listing(foreign)}); --overwrite writes frictionstage's "
                f"files into it anyway and keeps the others"
            )
    # The lock sits beside the target, so the same folder gets the same lock whether it exists
    # yet or not; only when the parent is read-only (cwd in a home folder's parent, a mount
    # point) does it go inside, where the files are written anyway.
    if os.access(parent, os.W_OK | os.X_OK) and parent != path:
        name = path.name or "root"
        lock_path = parent / f".{name}.frictionstage.lock"
    elif exists:
        lock_path = path / _INSIDE_LOCK
    else:
        raise ParameterError(f"{label}: cannot write there ({_unwritable_reason(parent)})")
    return _Target(given, path, exists, lock_path)


def _unwritable_reason(folder: Path) -> str:
    try:
        if os.statvfs(folder).f_flag & os.ST_RDONLY:
            return "Read-only file system"
    except OSError:
        pass
    return f"no write permission in {str(folder)!r}"


def _through_symlink(target: Path, rel: str) -> bool:
    """Whether a folder on the way from ``target`` to ``rel`` is a symbolic link (or a file)."""
    for ancestor in reversed(list(Path(rel).parents)[:-1]):
        p = target / ancestor
        if p.is_symlink() or (p.exists() and not p.is_dir()):
            return True
    return False


def check_output_folder(out: str | Path, *, overwrite: bool = False, flag: str = "--out") -> Path:
    """Check, before any work, that ``out`` could be written by :func:`output_folder`.

    Parameters
    ----------
    out : str or Path
        The output folder.
    overwrite : bool
        Accept a non-empty folder that is not (only) a frictionstage output folder.
    flag : str
        How the messages name the folder (``--out`` for the CLI, ``out_dir`` for the API).

    Returns
    -------
    Path
        The folder, absolute, with symbolic links resolved.

    Raises
    ------
    ParameterError
        One line naming ``flag``: the parent is missing, a file is in the way, or the folder
        holds files frictionstage did not write and ``overwrite`` is not given.
    """
    return _inspect(out, overwrite, flag).path


# ---------------------------------------------------------------------------- lock
def _describe_holder(lock_path: Path) -> str:
    try:
        info = json.loads(lock_path.read_text(encoding="utf-8"))
        return f"pid {int(info['pid'])}, {info.get('command') or 'frictionstage'}" + (
            f", since {info['started']}" if info.get("started") else ""
        )
    except (OSError, ValueError, KeyError, TypeError):
        return "another process"


@contextlib.contextmanager
def _locked(target: _Target, command: str, flag: str) -> Iterator[None]:
    """Hold an exclusive lock for ``target``; a second holder fails at once."""
    label = f"{flag} {target.given!r}"
    while True:
        try:
            fd = os.open(target.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            raise ParameterError(f"{label}: cannot write there ({_reason(exc)})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EAGAIN, errno.EACCES):
                raise ParameterError(f"{label}: cannot lock it ({_reason(exc)})") from None
            raise ParameterError(
                f"{label}: another frictionstage run ({_describe_holder(target.lock_path)}) is "
                f"writing to {str(target.path)!r}; wait for it or choose another folder"
            ) from None
        # The holder before us removes the lock file on release; if we locked a file that is no
        # longer the one at lock_path, a third process may lock the new one: start again.
        try:
            same = os.stat(target.lock_path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        info = {
            "pid": os.getpid(),
            "command": command,
            "started": _dt.datetime.now().isoformat(timespec="seconds"),
        }
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps(info).encode())
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(target.lock_path)  # while still holding it (see above)
        os.close(fd)


# ---------------------------------------------------------------------------- writing
def _version() -> str:
    from frictionstage import __version__

    return __version__


def _written_files(folder: Path) -> list[str]:
    """Every file below ``folder``, as relative paths with ``/``, sorted."""
    files = []
    for root, dirs, names in os.walk(folder):
        dirs.sort()
        rel_root = Path(root).relative_to(folder)
        for name in names:
            files.append((rel_root / name).as_posix())
    return sorted(files)


def _write_manifest(folder: Path, command: str, files: list[str]) -> None:
    data = {
        "tool": "frictionstage",
        "version": _version(),
        "command": command,
        "written": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "files": sorted(files),
    }
    _write_file_atomically(folder / MANIFEST_NAME, json.dumps(data, indent=2) + "\n")


def _write_file_atomically(path: Path, text: str) -> None:
    tmp = path.parent / f"{_TMP_FILE_PREFIX}{os.getpid()}-{path.name}"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o666)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _commit_in_place(staging: Path, target: Path, command: str, label: str) -> None:
    """Move the staged files into ``target`` one by one; delete only our own stale files."""
    new = _written_files(staging)
    old_manifest = read_manifest(target)
    old = set(old_manifest["files"]) if old_manifest else set()
    # Everything that could stop the move is checked before the first file moves.
    for rel in new:
        dest = target / rel
        if _through_symlink(target, rel):
            raise ParameterError(
                f"{label}: a file or symbolic link in the way of {rel!r}; frictionstage writes "
                f"only into real folders"
            )
        if dest.is_dir() and not dest.is_symlink():
            raise ParameterError(f"{label}: {str(dest)!r} is a folder; cannot write a file there")
    # While files move, the manifest names both sets, so a killed run still leaves a folder
    # that is recognised as frictionstage's.
    _write_manifest(target, command, sorted(old | set(new)))
    mode = _folder_mode()
    for rel in new:
        dest = target / rel
        if not dest.parent.is_dir():
            dest.parent.mkdir(parents=True, mode=mode)
        os.replace(staging / rel, dest)
    for rel in sorted(old - set(new)):
        path = target / rel
        if _through_symlink(target, rel):
            continue  # never follow a link out of the folder to delete something
        if path.is_file() or path.is_symlink():
            with contextlib.suppress(OSError):
                path.unlink()
        for ancestor in list(Path(rel).parents)[:-1]:
            with contextlib.suppress(OSError):  # only if empty: a user's file keeps it
                (target / ancestor).rmdir()
    _write_manifest(target, command, new)


def _remove_own_debris(target: Path) -> None:
    """Staging folders and temporary files of earlier killed runs (we hold the lock)."""
    with contextlib.suppress(OSError), os.scandir(target) as it:
        for entry in list(it):
            if _is_own_debris(entry):
                if entry.is_dir(follow_symlinks=False):
                    shutil.rmtree(entry.path, ignore_errors=True)
                else:
                    with contextlib.suppress(OSError):
                        os.unlink(entry.path)


def _sibling_prefix(target: Path) -> str:
    return f".{target.name}{_STAGING_PREFIX}"


def _remove_stale_siblings(target: Path) -> None:
    """Staging folders beside ``target`` of earlier runs that were killed (SIGKILL, power).

    Only a writer holding the lock for ``target`` stages there, and we hold it, so every
    folder with the prefix belongs to a dead run.
    """
    prefix = _sibling_prefix(target)
    with contextlib.suppress(OSError), os.scandir(target.parent) as it:
        for entry in list(it):
            if entry.name.startswith(prefix) and entry.is_dir(follow_symlinks=False):
                shutil.rmtree(entry.path, ignore_errors=True)


@contextlib.contextmanager
def output_folder(
    out: str | Path,
    *,
    overwrite: bool = False,
    command: str = "",
    flag: str = "--out",
    handle_signals: bool = True,
) -> Iterator[Path]:
    """A fresh folder to write results into; they reach ``out`` only if the block succeeds.

    Parameters
    ----------
    out : str or Path
        The output folder: a new one, an empty one, an earlier frictionstage output folder,
        ``.``, or (with ``overwrite``) any folder; a symbolic link to a folder writes into
        its target.
    overwrite : bool
        Write into a folder that holds files frictionstage did not write; those are kept.
    command : str
        The command recorded in the manifest and in the lock (``"simulate"``, ...).
    flag : str
        How error messages name the folder (``--out`` for the CLI, ``out_dir`` for the API).
    handle_signals : bool
        During the block, turn SIGTERM and SIGHUP (where their handler is the default one)
        into :class:`Terminated`, so an interrupted run leaves nothing partial.

    Yields
    ------
    Path
        An empty folder on the same file system as ``out``; write the results there.

    Raises
    ------
    ParameterError
        One line naming ``flag``: the folder cannot be written (missing parent, a file in the
        way, a read-only file system, no permission), holds files frictionstage did not write
        (without ``overwrite``), or another frictionstage run is writing to it.
    Terminated
        SIGTERM or SIGHUP arrived during the block (after the temporary files are removed).

    Notes
    -----
    Files are never deleted unless the previous manifest lists them and this run does not
    write them again.  The folder gets normal permissions (``0o777 & ~umask``).
    """
    label = f"{flag} {str(out)!r}"
    with _terminating_signals_raise(handle_signals):
        target = _inspect(out, overwrite, flag)
        with _locked(target, command, flag):
            # Checked again under the lock: the folder may have changed while we waited.
            target = _inspect(out, overwrite, flag)
            staging_parent = target.path if target.exists else target.path.parent
            prefix = _STAGING_PREFIX if target.exists else _sibling_prefix(target.path)
            try:
                if target.exists:
                    _remove_own_debris(target.path)
                _remove_stale_siblings(target.path)
                staging = Path(tempfile.mkdtemp(prefix=prefix, dir=staging_parent))
                os.chmod(staging, _folder_mode())  # mkdtemp makes it private
            except OSError as exc:
                raise ParameterError(f"{label}: cannot write there ({_reason(exc)})") from None
            try:
                yield staging
                with _signals_deferred():
                    _commit(staging, target, command, overwrite, flag, label)
            finally:
                # Success: what is left are empty subfolders of an in-place commit; failure:
                # partial results.  The staging folder is ours alone either way.
                with _signals_deferred():
                    shutil.rmtree(staging, ignore_errors=True)


def _commit(
    staging: Path, target: _Target, command: str, overwrite: bool, flag: str, label: str
) -> None:
    try:
        if target.exists:
            _commit_in_place(staging, target.path, command, label)
            return
        _write_manifest(staging, command, _written_files(staging))
        try:
            # rename() replaces an empty folder silently and fails on a non-empty one, so a
            # folder that appeared meanwhile is never lost.
            os.rename(staging, target.path)
            return
        except OSError as exc:
            if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
        again = _inspect(target.given, overwrite, flag)  # refuses a foreign folder
        os.unlink(staging / MANIFEST_NAME)
        _commit_in_place(staging, again.path, command, label)
    except OSError as exc:
        raise ParameterError(f"{label}: cannot write there ({_reason(exc)})") from None


# ---------------------------------------------------------------------------- in place
# A study's store is written in place as its cases finish (so that an interrupted study keeps
# them): it is created through output_folder, then held by the same lock while it is written,
# and its manifest is brought up to date with what it holds.
@contextlib.contextmanager
def folder_lock(out: str | Path, *, command: str = "", flag: str = "--out") -> Iterator[Path]:
    """Hold the lock :func:`output_folder` takes for ``out``, without staging anything.

    For a folder that is written in place while the work goes on (a study's store, written
    case batch by case batch).  Whether the folder may be written is the caller's check.

    Parameters
    ----------
    out : str or Path
        The folder (existing or not).
    command : str
        Recorded in the lock, so that a second writer's message names the holder.
    flag : str
        How error messages name the folder.

    Yields
    ------
    Path
        The folder, absolute, with symbolic links resolved.

    Raises
    ------
    ParameterError
        Another frictionstage run holds the lock, or the folder cannot be written.
    """
    target = _inspect(out, True, flag)
    with _locked(target, command, flag):
        yield target.path


def record_files(folder: str | Path, command: str) -> None:
    """Rewrite the manifest of a folder written in place to name every file it holds now
    (after :func:`folder_lock`; frictionstage's own lock file and debris are left out)."""
    folder = Path(folder)
    files = [
        rel
        for rel in _written_files(folder)
        if rel not in _OWN_NAMES
        and not rel.split("/")[-1].startswith(_TMP_FILE_PREFIX)
        and not rel.startswith(_STAGING_PREFIX)
    ]
    _write_manifest(folder, command, files)
