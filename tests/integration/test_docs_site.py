"""The manual builds from the sources with warnings as errors, its tutorials executed, and
its pages render in headless Chromium (needs ``pip install -e '.[docs]'``; CI installs it)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    pytest.importorskip("sphinx")
    pytest.importorskip("myst_nb")
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, FRICTIONSTAGE_DOCS_EXECUTE="force")
    r = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q",
         "-d", str(out / "doctrees"), str(ROOT / "docs"), str(out / "html")],
        capture_output=True, text=True, timeout=1800, cwd=out, env=env,
    )  # fmt: skip
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    return out / "html"


def test_every_page_of_the_manual_is_built(site):
    for page in ("index", "api", "conventions", "formats", "datasheet", "studies",
                 "tutorials/getting_started", "tutorials/four_actuator_layout"):  # fmt: skip
        assert (site / f"{page}.html").is_file(), page


def test_the_tutorials_ran_and_show_their_results(site):
    text = (site / "tutorials" / "four_actuator_layout.html").read_text(encoding="utf-8")
    assert "rank of the wrench map: 3" in text
    assert "settled: True" in text
    start = (site / "tutorials" / "getting_started.html").read_text(encoding="utf-8")
    assert "unexplained" in start
    assert "data:image/png;base64" in start or "_images/" in start  # the figure was drawn


def test_the_api_reference_comes_from_the_docstrings(site):
    text = (site / "api.html").read_text(encoding="utf-8")
    names = ("problem.Problem", "simulate.simulate", "stepping.Stepper", "drive.EllipticalDrive")
    for name in (f"frictionstage.{n}" for n in names):
        assert f'id="{name}"' in text, name


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")
def test_the_pages_render_in_headless_chromium(site, tmp_path):
    common = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
              "--disable-background-networking", "--disable-component-update",
              "--enable-logging=stderr", "--v=0"]  # fmt: skip
    for k, page in enumerate(("index", "tutorials/four_actuator_layout", "api")):
        url = (site / f"{page}.html").as_uri()
        r = subprocess.run([*common, f"--user-data-dir={tmp_path / f'u{k}'}", "--dump-dom", url],
                           capture_output=True, text=True, timeout=120)  # fmt: skip
        assert r.returncode == 0, r.stderr[-2000:]
        assert not [ln for ln in r.stderr.splitlines() if "CONSOLE" in ln and "Uncaught" in ln]
        assert "frictionstage" in r.stdout
    shot = tmp_path / "tutorial.png"
    url = (site / "tutorials" / "four_actuator_layout.html").as_uri()
    r = subprocess.run([*common, f"--user-data-dir={tmp_path / 'shot'}", "--window-size=1300,2000",
                        f"--screenshot={shot}", url], capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    assert r.returncode == 0 and shot.is_file()
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)[..., :3]
    assert pixels.std() > 0.05  # a page, not a blank
