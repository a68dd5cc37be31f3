"""The examples run as a user would copy them, and print what they promise."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def run_example(name: str) -> str:
    r = subprocess.run(
        [sys.executable, str(EXAMPLES / name)], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_thesis_cases():
    out = run_example("thesis_cases.py")
    assert "direction 60.000000 deg" in out
    assert "theta =   51.252 urad" in out


@pytest.mark.parametrize("name", ["friction_laws.py", "closed_loop.py", "custom_controller.py"])
def test_other_examples_run(name):
    out = run_example(name)
    assert out.strip()
    if name in ("closed_loop.py", "custom_controller.py"):
        assert "settled: True" in out
