"""The identification example: make_data.py makes the committed measurements, and the fit
of docs/identification.md recovers the hidden stage within its stated errors."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "identification"
HIDDEN = {
    "friction_coefficient": 0.23,
    "contact_stiffness": 8.0e6,
    "bearing_damping": 1.3e4,
    "rotational_damping": 80.0,
    "transformer_modulus": 7.4,
}


def read(path: Path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return {h: np.array([float(r[k]) for r in rows[1:]]) for k, h in enumerate(rows[0])}


def test_make_data_makes_the_committed_measurements(tmp_path):
    r = subprocess.run([sys.executable, str(EXAMPLE / "make_data.py"), str(tmp_path)],
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in tmp_path.glob("*.csv"))
    assert names == sorted(p.name for p in EXAMPLE.glob("*.csv")) and len(names) == 5
    for name in names:
        made, committed = read(tmp_path / name), read(EXAMPLE / name)
        assert list(made) == list(committed)
        for col in made:
            assert np.allclose(made[col], committed[col], rtol=1e-9, atol=1e-18), (name, col)


@pytest.mark.slow  # 14-23 s: the documented fit, run in full
def test_the_documented_fit_recovers_the_hidden_stage(tmp_path):
    out = tmp_path / "fit"
    cmd = [sys.executable, "-m", "frictionstage", "fit", str(EXAMPLE / "experiments.toml"),
           "--free", "mu", "--free", "kz", "--free", "bs", "--free", "b_theta", "--free", "N",
           "--workers", "2", "--no-progress", "--out", str(out)]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    data = json.loads((out / "fit.json").read_text())
    assert data["identifiable"] and data["noise_consistent"]
    for p in data["parameters"]:
        assert abs(p["estimate"] - HIDDEN[p["name"]]) < 3 * p["stderr"], p
    (val,) = data["validation"]
    assert val["experiment"] == "rotation" and val["ok"]
    assert "chi2/dof = 1.03" in r.stdout
