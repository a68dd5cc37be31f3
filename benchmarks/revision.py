"""A baseline revision checked out beside this one, and the same-run ratios' summary line,
shared by the benchmarks that compare this checkout with a revision."""

from __future__ import annotations

import contextlib
import os
import statistics
import subprocess
from collections.abc import Iterator, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def child_env(**values: str) -> dict[str, str]:
    """The environment of a measured child process: this one's with ``values`` set, and
    without ``PYTHONDONTWRITEBYTECODE``, so that a child writes and reuses Python's bytecode
    as a user's processes do (with it set, a checkout whose bytecode was never written
    compiles the package's sixty modules from source at every start: about 0.2 s of CPU)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(values)
    return env


@contextlib.contextmanager
def checked_out(rev: str | None, folder: Path) -> Iterator[Path | None]:
    """Revision ``rev`` of this repository as a detached git worktree at ``folder`` for the
    block (None for no revision); the worktree is removed after it."""
    if rev is None:
        yield None
        return
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(folder), rev],
                   check=True, capture_output=True)  # fmt: skip
    try:
        yield folder
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(folder)],
                       capture_output=True)  # fmt: skip


def ratio_line(ratios: Sequence[float], of: str) -> str:
    """``ratio (this / baseline), median of N <of>: M (range a-b)``."""
    spread = f"range {min(ratios):.3f}-{max(ratios):.3f}"
    return (f"  ratio (this / baseline), median of {len(ratios)} {of}: "
            f"{statistics.median(ratios):.3f} ({spread})")  # fmt: skip
