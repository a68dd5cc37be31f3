"""The report: self-contained HTML that names the axes, plots every output against every axis
and lists the failures; rendered in headless Chromium without JavaScript errors."""

import re
import shutil
import subprocess

import pytest

from frictionstage.study import StudyStore, parse_study, render_report, run_case, write_report
from frictionstage.study.report import PLOTTED_OUTPUTS

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")


def filled_store(path, data, fail=()):
    """A store whose cases are run in process, some marked failed."""
    study = parse_study(data, source_text="# the study file\n[study]\nduration = 0.002\n")
    store = StudyStore.open(path, study)
    results = []
    for i in range(study.n_cases):
        if i in fail:
            results.append({"index": i, "status": 2, "error": "SimulationError: on purpose <&>"})
            continue
        changes, duration = study.split(i, study.case_values(i))
        r = run_case(study.problem, changes, duration)
        r.update(index=i, attempts=1)
        results.append(r)
    with store.locked():
        store.write(results)
    return study


GRID = {
    "title": "grid <report> test",
    "problem": {"drive": {"directions_deg": [60, 60, 60]}},
    "study": {"duration": 2e-3},
    "axes": {
        "drive.amplitude": [100.0, 125.0, 150.0],
        "parameters.friction_coefficient": [0.1, 0.2],
        "model.friction": ["thesis", "lugre"],
    },
}
LHS = {
    "problem": {"drive": {"directions_deg": [75, 135, 15]}},
    "study": {"duration": 2e-3, "sampling": "latin-hypercube", "n": 16, "seed": 1},
    "axes": {"parameters.contact_stiffness": {"relative": 0.01}, "parameters.gap": [9e-6, 1.1e-5]},
}


@pytest.fixture(scope="module")
def grid_report(tmp_path_factory):
    path = tmp_path_factory.mktemp("grid") / "store"
    filled_store(path, GRID, fail=(4,))
    return write_report(path)


def test_report_plots_each_output_against_each_axis(grid_report):
    text = grid_report.read_text()
    assert text.startswith("<!DOCTYPE html>")
    assert "grid &lt;report&gt; test" in text  # escaped
    for axis in GRID["axes"]:
        assert text.count(f"against <b>{axis}</b>") == len(PLOTTED_OUTPUTS)
    assert text.count("<svg") == 3 * len(PLOTTED_OUTPUTS)
    assert "<polyline" in text  # lines for a grid
    # the failed case: listed with its (escaped) message, and left out of the plots
    assert "SimulationError: on purpose &lt;&amp;&gt;" in text
    assert re.search(r"<td>4</td><td>125</td><td>0.1</td><td>thesis</td>", text)
    assert "# the study file" in text
    # offline: nothing is fetched
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", text)


def test_random_sampling_gives_scatter_and_correlations(tmp_path):
    filled_store(tmp_path / "s", LHS)
    text = render_report(tmp_path / "s")
    assert "<polyline" not in text and 'stroke-linecap="round"' in text
    assert "Correlation of each output with each axis" in text
    # the gap sets whether and how hard the tips reach the stage: x follows it
    row = re.search(r"<tr><th>x_m</th>(.*?)</tr>", text).group(1)
    values = [float(v) for v in re.findall(r">([+-]\d\.\d\d)<", row)]
    assert len(values) == 2 and abs(values[1]) > 0.9


def chromium(*args, user_dir):
    cmd = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
        "--no-first-run", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", f"--user-data-dir={user_dir}", "--enable-logging=stderr", "--v=0",
        *args,
    ]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


def js_errors(stderr):
    return [ln for ln in stderr.splitlines() if "CONSOLE" in ln and "Uncaught" in ln]


@needs_chromium
def test_report_renders_in_chromium_without_javascript_errors(grid_report, tmp_path):
    url = grid_report.as_uri()
    r = chromium("--dump-dom", url, user_dir=tmp_path / "u1")
    assert r.returncode == 0, r.stderr[-2000:]
    assert js_errors(r.stderr) == []
    dom = r.stdout
    for axis in GRID["axes"]:
        assert f"<b>{axis}</b>" in dom
    # the script ran: it counted the sections it shows
    assert f"{len(PLOTTED_OUTPUTS)} of {len(PLOTTED_OUTPUTS)} outputs shown" in dom
    shot = tmp_path / "report.png"
    r = chromium("--window-size=1200,1600", f"--screenshot={shot}", url, user_dir=tmp_path / "u2")
    assert r.returncode == 0 and shot.is_file()
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)[..., :3]
    assert pixels.std() > 0.05  # not blank: charts and text
    assert (pixels.min(axis=2) < 0.5).mean() > 0.005  # some dark ink


@needs_chromium
def test_the_javascript_error_check_can_fail(tmp_path):
    page = tmp_path / "bad.html"
    page.write_text("<html><body><p>x</p><script>notDefinedAnywhere();</script></body></html>")
    r = chromium("--dump-dom", page.as_uri(), user_dir=tmp_path / "u")
    errors = js_errors(r.stderr)
    assert len(errors) == 1 and "notDefinedAnywhere" in errors[0]


def test_large_store_plots_a_subset(tmp_path, monkeypatch):
    from frictionstage.study import report

    monkeypatch.setattr(report, "MAX_PLOTTED", 5)
    filled_store(tmp_path / "s", LHS)
    text = render_report(tmp_path / "s")
    assert "Plotted: 5 of the 16 cases" in text
    points = re.findall(r'<path d="((?:M[-\d.]+ [-\d.]+h0)+)"', text)
    assert points and all(p.count("h0") == 5 for p in points)
