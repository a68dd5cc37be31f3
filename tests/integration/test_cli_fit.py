"""``frictionstage fit`` as a user runs it (a subprocess, the local process pool): the
outputs, fitted.toml that simulate takes, fit.html in headless Chromium, bad input in one
line with exit code 2."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from identify_data import pose_experiment  # noqa: E402

CLI = [sys.executable, "-m", "frictionstage"]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def run(*args, cwd=None):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def write_experiments(folder: Path) -> Path:
    """Two fitted experiments and one held back, pose channels as CSV files."""
    import tomli_w

    rng = np.random.default_rng(7)
    tables = [
        pose_experiment("linear", (60, 60, 60), rng),
        pose_experiment("combined", (75, 135, 15), rng),
        pose_experiment("rotation", (90, 210, 330), rng, validate=True),
    ]
    for t in tables:
        ch = t["channel"][0]
        cols = ["time_s", "x_m", "y_m", "theta_rad"]
        rows = zip(*(ch.pop(c) for c in cols), strict=True)
        name = f"{t['name']}.csv"
        text = (
            ",".join(cols) + "\n" + "".join(",".join(f"{v:.12g}" for v in r) + "\n" for r in rows)
        )
        (folder / name).write_text(text)
        ch["file"] = name
    path = folder / "experiments.toml"
    path.write_text(tomli_w.dumps({"preset": "thesis", "experiment": tables}))
    return path


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fit")
    exp = write_experiments(folder)
    out = folder / "out"
    r = run(
        "fit", str(exp), "--free", "mu=0.05:0.6", "--free", "kz", "--free", "bs",
        "--free", "gravity", "--scheduler", "local", "--workers", "2", "--no-progress",
        "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    return folder, out, r.stdout


def test_fit_writes_its_outputs(fitted):
    folder, out, stdout = fitted
    names = {p.name for p in out.iterdir()}
    for name in ("fitted.toml", "fit.json", "fit.html", "fitted-linear.toml",
                 "fitted-rotation.toml", "residuals-linear-pose.png",
                 "residuals-rotation-pose.png"):  # fmt: skip
        assert name in names, names
    data = json.loads((out / "fit.json").read_text())
    by_name = {p["name"]: p for p in data["parameters"]}
    mu = by_name["friction_coefficient"]
    assert mu["identifiable"] and abs(mu["estimate"] - 0.23) < 3 * mu["stderr"]
    assert mu["lower"] == 0.05 and mu["upper"] == 0.6 and mu["scale"] == "log"
    assert by_name["gravity"]["estimate"] is None and not by_name["gravity"]["identifiable"]
    assert data["validation"][0]["experiment"] == "rotation" and data["validation"][0]["ok"]
    assert data["evaluations"] > 10 and "local process pool, 2 workers" in data["scheduler"]
    assert data["residuals"]["linear"]["pose"]["x_m"]["n"] == 60
    assert "friction_coefficient = 0.2" in stdout and "gravity: not identifiable" in stdout
    head = (out / "fitted.toml").read_text().splitlines()[:8]
    assert any("NOT AN ESTIMATE" in line and "gravity" in line for line in head)


def test_fitted_toml_is_a_problem_file_simulate_takes(fitted):
    folder, out, _ = fitted
    from frictionstage.problem import load_problem

    problem, _ = load_problem(out / "fitted.toml")
    data = json.loads((out / "fit.json").read_text())
    kz = next(p for p in data["parameters"] if p["name"] == "contact_stiffness")
    assert problem.parameters.contact_stiffness == pytest.approx(kz["estimate"], rel=1e-12)
    r = run("simulate", "--params", str(out / "fitted-linear.toml"), "--out", str(folder / "sim"))
    assert r.returncode == 0, r.stderr
    summary = json.loads((folder / "sim" / "summary.json").read_text())
    assert summary["duration_s"] == pytest.approx(3e-3)
    r = run("simulate", "--params", str(out / "fitted.toml"), "--duration", "1e-3",
            "--out", str(folder / "sim2"))  # fmt: skip
    assert r.returncode == 0, r.stderr


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")
def test_fit_html_renders_in_headless_chromium(fitted, tmp_path):
    _, out, _ = fitted
    common = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
              "--disable-background-networking", "--disable-component-update",
              "--enable-logging=stderr", "--v=0"]  # fmt: skip
    url = (out / "fit.html").as_uri()
    r = subprocess.run([*common, f"--user-data-dir={tmp_path / 'u1'}", "--dump-dom", url],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert not [ln for ln in r.stderr.splitlines() if "CONSOLE" in ln and "Uncaught" in ln]
    dom = r.stdout
    assert "3 residual plots" in dom  # the page's script ran
    assert "not identifiable" in dom and "gravity" in dom
    assert dom.count('src="data:image/png;base64,') == 3  # self-contained
    shot = tmp_path / "fit.png"
    r = subprocess.run([*common, f"--user-data-dir={tmp_path / 'u2'}", "--window-size=1300,2400",
                        f"--screenshot={shot}", url], capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    assert r.returncode == 0 and shot.is_file()
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)[..., :3]
    assert pixels.std() > 0.05 and (pixels.min(axis=2) < 0.5).mean() > 0.005
    blue = (pixels[..., 2] > 0.6) & (pixels[..., 0] < 0.3) & (pixels[..., 1] < 0.6)
    assert blue.sum() > 200  # the fitted model's lines are drawn


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    exp = tmp_path / "bad.toml"
    exp.write_text(
        '[[experiment]]\n[[experiment.channel]]\nkind = "pose"\ntime_s = [2e-4, 1e-4]\n'
        "x_m = [0, 0]\nsigma = { x_m = 1e-9 }\n"
    )
    cases = [
        (["fit", str(exp), "--free", "mu"], "time_s: must increase"),
        (["fit", str(tmp_path / "none.toml"), "--free", "mu"], "no such file"),
        (["fit", str(exp)], "--free"),
    ]
    for args, message in cases:
        r = run(*args, "--scheduler", "inline", "--out", str(tmp_path / "o"))
        assert r.returncode == 2, r.stderr
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and message in lines[0], r.stderr
        assert "Traceback" not in r.stderr
        assert not (tmp_path / "o").exists()
