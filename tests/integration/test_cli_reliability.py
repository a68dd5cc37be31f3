"""The command line as a hostile but fair user meets it: runs repeat from their own output,
contradictory inputs are refused naming both, and no malformed path or file ends in a
traceback."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from frictionstage.drive import SampledDrive

CLI = [sys.executable, "-m", "frictionstage.cli"]


def run(*args, cwd=None):
    return subprocess.run(
        [*CLI, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=600
    )


def one_line_error(r):
    """The run failed on its input: exit 2, one line on stderr, no traceback."""
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    return lines[0]


def test_a_sampled_drive_run_repeats_from_its_output(tmp_path):
    t = np.linspace(0.0, 1e-3, 41)
    phase = 2.0 * math.pi * t / t[-1]
    e = np.stack([np.stack([150.0 * np.sin(phase + k) for k in (0.0, 2.1, 4.2)], -1)] * 3, 1)
    e[-1] = e[0]
    SampledDrive(t, e).to_csv(tmp_path / "w.csv")
    first = run(
        "simulate", "--drive", "samples", "--waveform", "w.csv", "--duration", "2e-3",
        "--out", "run1", cwd=tmp_path,
    )  # fmt: skip
    assert first.returncode == 0, first.stderr
    assert (tmp_path / "run1" / "waveform.csv").is_file()
    (tmp_path / "w.csv").unlink()  # the output alone must be enough
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    again = run(
        "simulate", "--params", tmp_path / "run1" / "problem.toml", "--out", "run2",
        cwd=elsewhere,
    )  # fmt: skip
    assert again.returncode == 0, again.stderr
    a = json.loads((tmp_path / "run1" / "summary.json").read_text())
    b = json.loads((elsewhere / "run2" / "summary.json").read_text())
    for key in ("x_m", "y_m", "theta_rad"):
        assert b["final"][key] == pytest.approx(a["final"][key], rel=1e-9, abs=1e-18)
