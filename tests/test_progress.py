"""One progress contract (frictionstage.progress) for simulate, the Stepper and studies."""

import io

import numpy as np
import pytest

from frictionstage import EllipticalDrive, ParameterError, Problem, Stepper, simulate
from frictionstage.progress import (
    BarProgress,
    CallbackProgress,
    LogProgress,
    NoProgress,
    progress_meter,
)
from frictionstage.study.progress import Progress


def test_every_spelling_gives_its_meter(monkeypatch):
    assert isinstance(progress_meter(False, total=1), NoProgress)
    assert isinstance(progress_meter("none", total=1), NoProgress)
    assert isinstance(progress_meter("log", total=1), LogProgress)
    assert isinstance(progress_meter(lambda d, t: None, total=1), CallbackProgress)
    assert isinstance(progress_meter(None, total=1, auto=False), NoProgress)
    bar = progress_meter("bar", total=1)
    assert isinstance(bar, BarProgress)
    bar.close()
    with pytest.raises(ParameterError, match="progress: unknown choice 'loud'; valid: auto"):
        progress_meter("loud", total=1)
    with pytest.raises(ParameterError, match="progress: expected None"):
        progress_meter(3.5, total=1)


def test_simulate_and_the_stepper_report_done_and_total(thesis):
    problem = Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60)))
    seen = []
    simulate(problem, 2e-3, progress=lambda done, total: seen.append((done, total)))
    done = np.array([d for d, _ in seen])
    assert seen and all(t == 2e-3 for _, t in seen)
    assert np.all(np.diff(done) >= 0) and done[0] > 0
    assert done[-1] == pytest.approx(2e-3, rel=1e-12)

    stepper = Stepper(problem)
    stepper.advance_cycles(1)
    calls = []
    stepper.advance_to(stepper.time + 1e-3, progress=lambda d, t: calls.append((d, t)))
    assert calls and calls[-1][0] == pytest.approx(1e-3) and calls[-1][1] == pytest.approx(1e-3)


def test_log_progress_writes_lines():
    out = io.StringIO()
    meter = LogProgress(10.0, unit="case", desc="study", interval=0.0, stream=out)
    meter.update(4.0)
    meter.close()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("study: 4/10 case (40.0%)") and len(lines) == 2


def test_a_study_takes_the_same_contract():
    seen = []
    p = Progress.from_spec(lambda d, t: seen.append((d, t)), 5, done=2)
    p.update(1)
    p.update(2, failed=1)
    assert seen == [(3, 5), (5, 5)]
    quiet = Progress.from_spec("none", 5)
    quiet.stream = io.StringIO()
    quiet.update(3)
    assert quiet.stream.getvalue() == ""
    with pytest.raises(ParameterError, match="unknown choice"):
        Progress.from_spec("loud", 5)
