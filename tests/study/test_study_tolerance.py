"""The tolerance study example, against an independent linear prediction: central finite
differences of direct runs, one parameter at a time."""

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import frictionstage
from frictionstage import Problem, simulate

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "tolerance_study.py"
N, CYCLES = 48, 5


def load_example():
    spec = importlib.util.spec_from_file_location("tolerance_study", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tolerance")
    env = dict(os.environ)
    src = str(Path(frictionstage.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")])
    r = subprocess.run(
        [sys.executable, str(EXAMPLE), "--out", str(out), "--n", str(N), "--cycles", str(CYCLES),
         "--workers", "2"],
        capture_output=True, text=True, timeout=300, env=env,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    return out, r.stdout, json.loads((out / "tolerance.json").read_text())


def step_of(problem, duration):
    ds = simulate(problem.with_values({"solver.sample_interval": duration}), duration)
    return math.hypot(float(ds.x_m[-1]), float(ds.y_m[-1])) / (duration * 1e3)


def test_tolerance_study_reports_the_spreads(run):
    out, stdout, result = run
    assert result["cases"] == N and result["failed"] == 0
    assert "per-cycle step spread: std" in stdout and "direction error: std" in stdout
    assert (out / "tolerance.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "store" / "report.html").is_file()
    assert 0.3 < result["step_std_pct"] < 10.0  # 1 % tolerances: a few percent, not zero
    assert result["direction_error_std_deg"] > 0.0
    lo, hi = result["step_range_90_pct"]
    assert lo < 0.0 < hi


def test_spread_matches_the_linear_prediction_of_finite_differences(run):
    _, _, result = run
    example = load_example()
    base = Problem.from_preset("thesis").with_values({"drive.directions_deg": [75, 135, 15]})
    duration = CYCLES * 1e-3
    nominal = step_of(base, duration)
    assert nominal == pytest.approx(result["nominal_step_m"], rel=1e-12)
    effects = {}
    for name, (value, half) in example.tolerances().items():
        field, _, element = name.partition("[")
        steps = []
        for sign in (-1.0, 1.0):
            if element:
                attr = getattr(base.parameters, field.removeprefix("parameters."))
                seq = list(attr or [base.parameters.actuator_radius] * 3)
                seq[int(element[:-1])] = value + sign * half
                changed = base.with_values({field: seq})
            else:
                changed = base.with_values({field: value + sign * half})
            steps.append(step_of(changed, duration))
        effects[name] = (steps[1] - steps[0]) / 2.0 / nominal * 100.0  # % per tolerance
    # uniform on [-1, 1] tolerance: variance 1/3 of the squared effect, summed
    predicted = math.sqrt(sum(e * e for e in effects.values()) / 3.0)
    assert result["step_std_pct"] == pytest.approx(predicted, rel=0.2)
    fitted = result["step_pct_per_tolerance"]
    top = sorted(effects, key=lambda k: -abs(effects[k]))[:4]
    assert set(top) == set(sorted(fitted, key=lambda k: -abs(fitted[k]))[:4])
    for name in top:
        assert fitted[name] == pytest.approx(effects[name], rel=0.05), name
    assert np.isfinite(list(fitted.values())).all()
