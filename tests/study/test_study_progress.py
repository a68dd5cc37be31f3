"""Progress: a bar with done/total, rate and ETA on a terminal; log lines otherwise."""

import io
import re
import time

from frictionstage.study.progress import Progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bar_on_a_terminal():
    out = Terminal()
    p = Progress(10, done=2, stream=out)  # two reused
    time.sleep(0.05)
    p.update(3)
    p.update(1, failed=1)
    p.close()
    text = out.getvalue()
    assert "6/10" in text and "case/s" in text
    assert re.search(r"<\d\d:\d\d", text)  # the ETA
    assert "failed=1" in text


def test_log_lines_without_a_terminal():
    out = io.StringIO()
    p = Progress(100, stream=out, interval=0.0)
    time.sleep(0.02)
    p.update(25, failed=2)
    p.close()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("study: 25/100 cases (25.0%), 2 failed, ")
    assert re.search(r"[\d.]+ cases/s, ETA \d+ s$", lines[0])
    quiet = io.StringIO()
    p = Progress(100, stream=quiet, interval=3600.0)
    p.update(10)
    assert quiet.getvalue() == ""  # not before the interval is over
    p.close()
    assert "10/100" in quiet.getvalue()  # a last line at the end
