import os
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from frictionstage import EllipticalDrive, StageParameters  # noqa: E402

THESIS_CASES = {
    "linear": (60.0, 60.0, 60.0),
    "rotation": (90.0, 210.0, 330.0),
    "combined": (75.0, 135.0, 15.0),
}


@pytest.fixture(scope="session")
def thesis():
    return StageParameters.preset("thesis")


@pytest.fixture(scope="session", params=list(THESIS_CASES))
def case(request):
    return request.param, EllipticalDrive(THESIS_CASES[request.param])


def pytest_configure(config):
    """A parallel session (pytest-xdist, ``-n``) first compiles the package's core shapes,
    several at once (``frictionstage warmup``), so that its workers load them from the
    disk cache instead of each compiling the same ones.

    The session's processes (its workers and the command-line runs of the tests) write
    Python's bytecode even where ``PYTHONDONTWRITEBYTECODE`` is set: on a fresh clone every
    one of some hundred processes would otherwise compile the package's sources again
    (about 0.2 s of CPU each)."""
    if os.environ.pop("PYTHONDONTWRITEBYTECODE", None) is not None:
        sys.dont_write_bytecode = False
    if os.environ.get("PYTEST_XDIST_WORKER") or os.environ.get("FRICTIONSTAGE_NO_WARMUP"):
        return
    workers = getattr(config.option, "numprocesses", None)
    if not workers or config.option.collectonly:
        return
    from frictionstage.warmup import SHAPES, warm

    start = time.monotonic()
    results = warm(SHAPES, jobs=os.cpu_count())
    failed = [f"{r.name}: {r.error}" for r in results if r.error]
    sys.stderr.write(
        f"frictionstage: {len(results)} core shapes ready in {time.monotonic() - start:.0f} s"
        + (f"; failed: {'; '.join(failed)}" if failed else "")
        + "\n"
    )
