"""The report: self-contained HTML, physics first in engineering units, heat maps for grids and
a scatter matrix for sampled studies, failed cases marked with their full messages, rounding
noise listed as constant; rendered in headless Chromium without JavaScript errors."""

import re
import shutil
import subprocess

import numpy as np
import pytest

from frictionstage.study import StudyStore, parse_study, render_report, run_case, write_report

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


LONG_ERROR = (
    "SimulationError: on purpose <&>\n" + "the friction force flips sign with the slip " * 12
)


@pytest.fixture(scope="module")
def grid_report(tmp_path_factory):
    path = tmp_path_factory.mktemp("grid") / "store"
    filled_store(path, GRID, fail=(4,))
    return write_report(path)


def test_grid_report_puts_physics_first_with_units_heat_maps_and_the_failed_case(grid_report):
    text = grid_report.read_text()
    assert text.startswith("<!DOCTYPE html>")
    assert "grid &lt;report&gt; test" in text  # escaped
    assert text.index("<h2>Physics</h2>") < text.index('id="diagnostics"')
    # the physics, in engineering units, on the axes, in the legends and in the table
    for label in ("mean speed [mm/s]", "step per cycle [µm]", "peak contact force [N]",
                  "peak element voltage [V]", "drive.amplitude [V]"):  # fmt: skip
        assert label in text, label
    assert "drive.amplitude = 100 V" in text  # a legend carries its unit
    assert not re.search(r"e-0?\d</text>", text)  # no SI e-notation on an axis
    # three axes, two of them with most values: a heat map per law (the third axis)
    varying = re.findall(r'<section class="output" data-output="(\w+)"', text)
    assert "speed_m_s" in varying and "peak_contact_force_N" in varying
    assert text.count('class="chart heat"') == 2 * len(varying)
    assert "heat map: mean speed [mm/s] at model.friction = lugre" in text
    # drives at 60 deg translate: the rotation is rounding, the direction constant
    for name in ("theta_rad", "per_cycle_rotation_rad", "direction_deg"):
        assert name not in varying
        assert f"<code>{name}</code>" in text.split('id="constant"')[1].split("</table>")[0]
    assert "<td colspan=3>0 µrad (rounding)</td>" in text  # noise is not shown as a value
    corr = text.split("Correlation of each output")[1].split("</table>")[0]
    assert "final rotation" not in corr and "mean speed" in corr
    # the failed case: marked in every chart and heat map, linked to its full message
    marks = text.count('href="#case-4"')
    assert marks == len(varying) * 4  # its heat map (of its law) and 3 charts per output
    assert "FAILED (simulation failed): SimulationError: on purpose &lt;&amp;&gt;" in text
    assert re.search(r'<tr id="case-4"><td>4</td><td>125</td><td>0.1</td><td>thesis</td>', text)
    assert (
        "1 of 12 cases failed: 1 &times; <q>SimulationError: on purpose &lt;&amp;&gt;</q>" in text
    )
    # hovering a point shows the case's values
    assert re.search(
        r"<title>case 0: drive.amplitude = 100 V, [^<]*\nmean speed = [\d.]+ mm/s", text
    )
    assert "Solver diagnostics" in text and "accepted steps" in text
    assert "# the study file" in text
    # offline: nothing is fetched
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", text)


def test_random_sampling_gives_a_scatter_matrix_and_correlations(tmp_path):
    filled_store(tmp_path / "s", LHS)
    text = render_report(tmp_path / "s")
    assert "<polyline" not in text and "chart heat" not in text
    assert 'aria-label="scatter matrix"' in text
    assert "contact_stiffness [MN/m]" in text and "gap [µm]" in text
    assert "Correlation of each output with each axis" in text
    # the gap sets whether and how hard the tips reach the stage: x follows it
    row = re.search(r'<tr data-output="x_m"><th>final x</th>(.*?)</tr>', text).group(1)
    values = [float(v) for v in re.findall(r">([+-]\d\.\d\d)<", row)]
    assert len(values) == 2 and abs(values[1]) > 0.9
    # sensitivities: a wider gap slows the stage (about -9 % for +1 um around 10 um)
    sens = text.split("<h3>Sensitivities</h3>")[1].split("</figure>")[0]
    assert "mean speed: change for half the range" in sens
    gap = float(re.search(r"<title>parameters.gap: ([-+][\d.]+) %</title>", sens).group(1))
    assert -15 < gap < -4
    # the drive is the same in every case: its peak voltage is constant
    assert "<code>peak_element_voltage_V</code>" in text.split('id="constant"')[1]


def test_long_errors_are_shown_in_full(tmp_path):
    study = parse_study(GRID)
    store = StudyStore.open(tmp_path / "s", study)
    with store.locked():
        store.write([{"index": 2, "status": 2, "error": LONG_ERROR, "attempts": 1}])
    text = render_report(tmp_path / "s")
    assert text.count("with the slip ") >= 12  # the table, never cut


def test_rounding_noise_is_constant_and_real_spread_is_not():
    from frictionstage.study.report import _constant, display_unit

    rng = np.random.default_rng(0)
    assert _constant(rng.normal(0, 1e-19, 12), "rad")  # theta of a pure translation
    assert _constant(60.0 + rng.normal(0, 8e-14, 12), "deg")
    assert _constant(np.full(5, 326.3), "V")
    assert _constant(np.full(5, np.nan), "deg")
    assert _constant(1.4e-6 * (1 + 0.01 * rng.normal(size=12)), "m") is None
    assert _constant(74.9 + 0.004 * rng.normal(size=12), "deg") is None
    assert display_unit("m", np.array([2e-5])).label == "µm"
    assert display_unit("m", np.array([1.4e-6, 9e-7])).label == "µm"
    assert display_unit("m", np.array([4e-7])).label == "nm"
    assert display_unit("m/s", np.array([1.4e-3])).label == "mm/s"
    assert display_unit("rad", np.array([1.1e-5])).label == "µrad"
    assert display_unit("N", np.array([133.0])).label == "N"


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
    n = len(re.findall(r'<section class="output"', dom))
    assert n >= 5 and f"{n} of {n} outputs shown" in dom
    assert "FAILED (simulation failed)" in dom  # the hover text of the failed case
    shot = tmp_path / "report.png"
    r = chromium("--window-size=1400,1600", f"--screenshot={shot}", url, user_dir=tmp_path / "u2")
    assert r.returncode == 0 and shot.is_file()
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)[..., :3]
    assert pixels.std() > 0.05  # not blank: charts and text
    assert (pixels.min(axis=2) < 0.5).mean() > 0.005  # some dark ink
    red = (pixels[..., 0] > 0.7) & (pixels[..., 1] < 0.3) & (pixels[..., 2] < 0.3)
    assert red.sum() > 50  # the failed case's crosses (and the failure line) are drawn
    viridis = (pixels[..., 2] > 0.3) & (pixels[..., 0] < 0.35) & (pixels[..., 1] < 0.2)
    assert viridis.sum() > 200  # the dark end of a heat map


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
    monkeypatch.setattr(report, "MAX_HOVER", 3)
    filled_store(tmp_path / "s", LHS)
    text = render_report(tmp_path / "s")
    assert "Plotted: 5 of the 16 cases" in text
    assert "the points carry no hover text" in text
    points = re.findall(r'<path d="((?:M[-\d.]+ [-\d.]+h0)+)"', text)
    assert points and all(p.count("h0") == 5 for p in points)


def test_an_axis_of_one_value_gets_no_chart(tmp_path):
    data = {
        "problem": {"drive": {"directions_deg": [60, 60, 60]}},
        "study": {"duration": 1e-3},
        "axes": {"drive.amplitude": [120.0, 150.0], "solver.rtol": [1e-8]},
    }
    filled_store(tmp_path / "store", data)
    html = render_report(tmp_path / "store")
    assert "against <b>drive.amplitude</b>" in html
    assert "against <b>solver.rtol</b>" not in html
