"""Progress: a bar with done/total, rate and ETA on a terminal; log lines otherwise; the ETA
from the measured case costs, never from the start-up before the first result."""

import io
import re

from frictionstage.study.progress import Progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


class Clock:
    """A clock the test moves by hand."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_bar_on_a_terminal():
    out = Terminal()
    clock = Clock()
    p = Progress(10, done=2, stream=out, clock=clock)  # two reused
    clock.now += 30.0  # start-up and compilation
    p.measured(0.5, workers=1)
    p.update(3)
    p.measured(0.5, workers=1)
    p.update(1, failed=1)
    p.close()
    text = out.getvalue()
    assert "6/10" in text and "cases/s" in text
    assert "ETA 2 s" in text  # 4 cases left at 2 cases/s
    assert "1 failed" in text


def test_log_lines_without_a_terminal():
    out = io.StringIO()
    clock = Clock()
    p = Progress(100, stream=out, interval=0.0, clock=clock)
    clock.now += 1.0
    p.measured(0.1, workers=1)
    p.update(25, failed=2)
    p.close()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("study: 25/100 cases (25.0%), 2 failed, ")
    assert re.search(r"[\d.]+ cases/s, ETA \d+ s$", lines[0])
    quiet = io.StringIO()
    p = Progress(100, stream=quiet, interval=3600.0, clock=clock)
    p.update(10)
    assert quiet.getvalue() == ""  # not before the interval is over
    p.close()
    assert "10/100" in quiet.getvalue()  # a last line at the end


def test_eta_ignores_the_start_up_and_follows_the_throughput():
    clock = Clock()
    p = Progress(1000, stream=io.StringIO(), interval=float("inf"), clock=clock)
    assert p.eta_s == float("inf")  # nothing measured: unknown, not a guess
    clock.now += 25.0  # both workers compile the core before their first case
    for _ in range(2):
        p.measured(0.1, workers=2)  # 0.1 s per case on each of 2 workers: 20 cases/s
        p.update(1)
    # a rate over the whole run would say 2 cases in 25 s: an ETA of over 3 hours
    assert p.eta_s == 998 / 20.0
    # once cases come in after the first one, their throughput sets the rate
    for _ in range(10):
        clock.now += 0.1
        p.measured(0.1, workers=2)
        p.update(1)
    # (11 cases came after the first result, in the second since)
    assert abs(p.rate - 11 / 1.0) < 1e-9
    assert abs(p.eta_s - 988 / 11.0) < 1e-9
    p.done = 1000
    assert p.eta_s == 0.0
