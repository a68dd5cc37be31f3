"""Plugins named in data: a friction law, a drive and an output defined in a module outside
the package (``examples/plugins/stage_plugins.py``), named by a problem or study file's
``plugins`` or ``--plugin``, through simulate, the problem.toml a run writes, studies on the
local pool and on dask, move, the stepping interface and the FMU; and the registries'
contracts."""

import json
import math
import os
import pickle
import subprocess
import sys
import textwrap
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

import frictionstage
from frictionstage import EllipticalDrive, Problem, simulate
from frictionstage.drive import DRIVES, STEERABLE, DriveSignal, register_drive
from frictionstage.driveflags import setting
from frictionstage.params import ParameterError
from frictionstage.plugins import load, resolve

ROOT = Path(__file__).resolve().parents[1]
PLUGIN_DIR = ROOT / "examples" / "plugins"
PLUGIN = PLUGIN_DIR / "stage_plugins.py"
PROBLEM = PLUGIN_DIR / "problem.toml"


def cli(*args, cwd=None, timeout=600):
    env = dict(os.environ)
    src = str(Path(frictionstage.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-m", "frictionstage", *map(str, args)],
        capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd,
    )  # fmt: skip


@pytest.fixture(scope="module")
def plugin():
    from frictionstage.plugins import loaded

    (name,) = load([str(PLUGIN)])
    return sys.modules[loaded()[name]]


@pytest.fixture(scope="module")
def plugin_problem(plugin):
    return Problem.from_toml(PROBLEM)


# ---------------------------------------------------------------------- names in data
def test_a_problem_file_names_its_plugins_relative_to_itself(plugin_problem, tmp_path):
    assert plugin_problem.plugins == (str(PLUGIN),)
    assert plugin_problem.model.friction_name == "stribeck"
    assert plugin_problem.drive.kind == "ramped"
    # the problem written anywhere names the plugin so that it loads from there
    out = tmp_path / "elsewhere" / "problem.toml"
    out.parent.mkdir()
    plugin_problem.to_toml(out)
    assert Problem.from_toml(out) == plugin_problem
    # a missing plugin file is named, relative to the file that names it
    bad = tmp_path / "bad.toml"
    bad.write_text('plugins = ["nowhere.py"]\n', encoding="utf-8")
    with pytest.raises(ParameterError, match=r"plugins: plugin file 'nowhere.py' not found"):
        Problem.from_toml(bad)
    with pytest.raises(ParameterError, match="cannot import plugin 'no_such_module_xyz'"):
        resolve("no_such_module_xyz", tmp_path)


def test_a_pickled_problem_loads_its_plugins_in_a_fresh_process(plugin_problem, tmp_path):
    blob = tmp_path / "problem.pickle"
    blob.write_bytes(pickle.dumps(plugin_problem))
    code = textwrap.dedent(
        f"""
        import pickle, sys
        p = pickle.loads(open({str(blob)!r}, "rb").read())
        print(p.model.friction_name, p.drive.kind, "stage_plugins" in sys.modules)
        """
    )
    env = dict(os.environ, PYTHONPATH=str(Path(frictionstage.__file__).resolve().parents[1]))
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["stribeck", "ramped", "True"]


# ---------------------------------------------------------------------- the units' physics
def test_ramped_drive_is_the_elliptical_drive_scaled_by_its_ramp(plugin, thesis):
    drive = plugin.RampedDrive((75.0, 135.0, 15.0), ramp_time=2e-3)
    ell = EllipticalDrive((75.0, 135.0, 15.0))
    t = np.array([0.0, 0.37e-3, 1e-3, 1.9e-3, 2e-3, 2.6e-3, 5.1e-3])
    scale = np.minimum(t / 2e-3, 1.0)[:, None, None]
    np.testing.assert_allclose(
        drive.voltages(thesis, t), scale * ell.voltages(thesis, t), rtol=1e-13, atol=1e-10
    )
    assert not drive.supports(STEERABLE)


@pytest.mark.slow  # compiles the plugin law's and drive's cores
def test_stribeck_with_equal_levels_is_the_regularized_law(plugin_problem):
    same = plugin_problem.with_values(
        {"model.friction": {"law": "stribeck", "mu_k": 0.2, "mu_s": 0.2, "v_reg": 1e-6}}
    )
    ref = plugin_problem.with_values(
        {"model.friction": {"law": "regularized", "mu": 0.2, "v_reg": 1e-6}}
    )
    a = simulate(same, 2e-3)
    b = simulate(ref, 2e-3)
    scale = float(np.abs(b.x_m).max())
    np.testing.assert_allclose(a.x_m.values, b.x_m.values, atol=1e-7 * scale)
    # a higher static level pushes harder at low slip: the stage moves farther
    more = simulate(plugin_problem, 2e-3)
    assert float(np.hypot(more.x_m[-1], more.y_m[-1])) > float(np.hypot(a.x_m[-1], a.y_m[-1]))


# ---------------------------------------------------------------------- the command line
@pytest.mark.slow  # compiles the plugin law's and drive's cores
def test_simulate_with_plugins_and_again_from_its_own_output(tmp_path):
    first = cli("simulate", "--params", PROBLEM, "--out", tmp_path / "a", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    again = cli(
        "simulate", "--params", tmp_path / "a" / "problem.toml", "--out", tmp_path / "b",
        cwd="/",
    )  # fmt: skip
    assert again.returncode == 0, again.stderr
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert a["final"] == b["final"]
    assert a["model"]["friction"] == "stribeck"
    # the plugin's output, in summary.json, from the run's own final velocities
    speed = a["outputs"]["peak_speed_m_s"]
    assert speed["units"] == "m/s"
    assert speed["value"] == pytest.approx(
        math.hypot(a["final"]["vx_m_s"], a["final"]["vy_m_s"]), rel=1e-12
    )
    # --plugin makes the law a --friction choice
    flag = cli(
        "simulate", "--plugin", PLUGIN, "--friction", "stribeck", "--directions", "60", "60",
        "60", "--duration", "1e-3", "--out", tmp_path / "c",
    )  # fmt: skip
    assert flag.returncode == 0, flag.stderr
    assert "stage_plugins.py" in (tmp_path / "c" / "problem.toml").read_text()
    unknown = cli("simulate", "--friction", "stribeck", "--out", tmp_path / "d")
    assert unknown.returncode == 2 and "stribeck" in unknown.stderr
    assert "Traceback" not in unknown.stderr
    # the plugin drive's settings are flags of its own, from its fields
    ramped = cli(
        "simulate", "--plugin", PLUGIN, "--drive", "ramped", "--directions", "0", "0", "0",
        "--ramp-time", "2e-3", "--amplitude", "120", "--duration", "1e-3", "--out",
        tmp_path / "e",
    )  # fmt: skip
    assert ramped.returncode == 0, ramped.stderr
    drive = tomllib.loads((tmp_path / "e" / "problem.toml").read_text())["drive"]
    assert drive["kind"] == "ramped" and drive["ramp_time"] == 2e-3 and drive["amplitude"] == 120
    wrong = cli(
        "simulate", "--plugin", PLUGIN, "--drive", "ramped", "--press-voltage", "50",
        "--out", tmp_path / "f",
    )  # fmt: skip
    assert wrong.returncode == 2
    assert "--press-voltage: not used by the ramped drive" in wrong.stderr
    assert "--ramp-time" in wrong.stderr  # its own settings, named
    shown = cli("simulate", "--plugin", PLUGIN, "--help")
    assert "ramped drive: duration of the ramp [s] (default 0.001 s)" in " ".join(
        shown.stdout.split()
    )


@pytest.mark.slow  # compiles the plugin law's and drive's cores
def test_study_with_plugins_on_the_local_pool_and_on_dask(tmp_path):
    import xarray as xr

    study = tmp_path / "study.toml"
    study.write_text(
        textwrap.dedent(
            f"""
            plugins = [{str(PLUGIN)!r}]
            [problem.model.friction]
            law = "stribeck"
            [problem.drive]
            kind = "ramped"
            directions_deg = [60.0, 60.0, 60.0]
            ramp_time = 5e-4
            [study]
            duration = 1e-3
            [axes]
            "drive.amplitude" = [120.0, 150.0]
            """
        ),
        encoding="utf-8",
    )
    stores = {}
    for scheduler in ("local", "dask-local"):
        out = tmp_path / scheduler
        run = cli("study", study, "--out", out, "--scheduler", scheduler, "--workers", "2")
        assert run.returncode == 0, run.stderr
        with xr.open_zarr(out) as ds:
            stores[scheduler] = ds.load()
        assert "peak_speed_m_s" in (out / "report.html").read_text(encoding="utf-8")
    local, dask = stores["local"], stores["dask-local"]
    assert (local.status.values == 0).all()
    np.testing.assert_array_equal(local.x_m.values, dask.x_m.values)
    np.testing.assert_allclose(
        local.peak_speed_m_s.values, np.hypot(local.vx_m_s.values, local.vy_m_s.values)
    )
    # the louder drive moves the stage farther in the same time
    assert local.peak_speed_m_s.values[1] > local.peak_speed_m_s.values[0] > 0


def test_batch_runs_compute_the_plugin_output_in_their_workers(plugin):
    """A batch over the plugin's problem on the local pool: its output is computed in the
    workers (they import the problem's plugins) and is a variable of the result."""
    from frictionstage.sweep import simulate_batch

    base = Problem.from_preset("thesis").with_values({"drive.directions_deg": [75, 135, 15]})
    named = base.replace(plugins=(str(PLUGIN),))
    problems = [named.with_values({"drive.amplitude": a}) for a in (100.0, 150.0)]
    ds = simulate_batch(problems, 2e-3, processes=2)
    assert set(ds.error.values) == {""}
    assert ds["peak_speed_m_s"].attrs["units"] == "m/s"
    expected = np.hypot(ds.vx_m_s.values, ds.vy_m_s.values)
    np.testing.assert_allclose(ds["peak_speed_m_s"].values, expected, rtol=1e-15)
    assert np.all(expected > 0)
    # a problem that does not name the plugin file still runs on the pool (its workers do
    # not import the file, so its output is left out rather than failing every run)
    other = simulate_batch([base, base], 1e-3, processes=2)
    assert set(other.error.values) == {""} and "peak_speed_m_s" not in other
    # and in one batch with a problem that names it: computed for that one, NaN for the other
    mixed = simulate_batch([base, named], 1e-3, processes=2)
    assert set(mixed.error.values) == {""}
    assert np.isnan(mixed["peak_speed_m_s"][0]) and mixed["peak_speed_m_s"][1] > 0


@pytest.mark.slow  # compiles the plugin law's and drive's cores
def test_move_with_the_plugin_law_as_the_plant(tmp_path):
    run = cli(
        "move", "--plugin", PLUGIN, "--friction", "stribeck", "--to", "2e-6", "1e-6", "0",
        "--out", tmp_path / "mv",
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "mv" / "summary.json").read_text())
    assert summary["settled"] is True
    assert "stribeck" in (tmp_path / "mv" / "problem.toml").read_text()


# ---------------------------------------------------------------------- stepping and FMU
@pytest.mark.slow  # compiles the plugin law's and drive's cores
def test_stepper_and_fmu_take_the_plugin_drive(plugin_problem):
    from frictionstage.fmu import StageFmu
    from frictionstage.stepping import Stepper

    period = plugin_problem.period
    ref = simulate(plugin_problem.with_values({"solver.sample_interval": period}), 3 * period)
    stepper = Stepper(plugin_problem)
    stepper.advance_cycles(3)
    scale = float(np.abs(ref.x_m).max())
    assert stepper.pose[0] == pytest.approx(float(ref.x_m[-1]), abs=1e-7 * scale)
    with pytest.raises(ParameterError, match="set_elliptical needs a drive that is steerable"):
        stepper.set_elliptical((0, 0, 0), 100.0)

    model = StageFmu(plugin_problem)
    assert not model.steerable
    assert not [v for v in model.variables if v.causality == "input"]
    model.setup_experiment(0.0)
    model.exit_initialization_mode()
    for k in range(3):
        model.do_step(k * period, period)
    assert model.get("x_m") == pytest.approx(float(ref.x_m[-1]), abs=1e-7 * scale)


# ---------------------------------------------------------------------- registries
def test_register_drive_checks_the_contract_and_refuses_to_overwrite():
    with pytest.raises(ParameterError, match="not a DriveSignal subclass"):
        register_drive(int)

    @dataclass
    class Loose(DriveSignal):
        kind: ClassVar[str] = "loose"

    with pytest.raises(ParameterError, match="must be a frozen dataclass"):
        register_drive(Loose)

    @dataclass(frozen=True)
    class Half(DriveSignal):
        kind: ClassVar[str] = "half"

    with pytest.raises(ParameterError, match="does not implement compiled"):
        register_drive(Half)

    @dataclass(frozen=True)
    class Impostor(EllipticalDrive):
        kind: ClassVar[str] = "elliptical"

    with pytest.raises(ParameterError, match="the kind 'elliptical' is taken by EllipticalDrive"):
        register_drive(Impostor)
    assert DRIVES["elliptical"] is EllipticalDrive

    @dataclass(frozen=True)
    class Claims(EllipticalDrive):
        kind: ClassVar[str] = "claims"
        capabilities: ClassVar[frozenset[str]] = frozenset({"teleport"})

    with pytest.raises(ParameterError, match="unknown capabilities"):
        register_drive(Claims)
    assert "claims" not in DRIVES

    @dataclass(frozen=True)
    class Clash(EllipticalDrive):
        """A drive whose --amplitude would take text where the others' take a number."""

        kind: ClassVar[str] = "clash"
        amplitude: Any = setting("high", unit="", doc="a level", flag="amplitude", number=False)

    with pytest.raises(ParameterError, match="flag --amplitude takes one value .text."):
        register_drive(Clash)
    assert "clash" not in DRIVES


def test_an_installed_plugin_is_found_through_its_entry_point(tmp_path, monkeypatch):
    import frictionstage.plugins as plugins
    from frictionstage.friction import FRICTION_LAWS

    package = tmp_path / "site"
    (package / "fs_ep_plugin").mkdir(parents=True)
    (package / "fs_ep_plugin" / "__init__.py").write_text(
        textwrap.dedent(
            """
            from dataclasses import dataclass
            from typing import ClassVar
            from frictionstage.friction import RegularizedFriction, register_friction_law

            @register_friction_law
            @dataclass(frozen=True)
            class Installed(RegularizedFriction):
                name: ClassVar[str] = "installed-law"
            """
        ),
        encoding="utf-8",
    )
    dist = package / "fs_ep_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fs-ep-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[frictionstage.plugins]\nlaws = fs_ep_plugin\n")
    monkeypatch.syspath_prepend(str(package))
    monkeypatch.setattr(plugins, "_ENTRY_POINTS_DONE", False)
    monkeypatch.delitem(FRICTION_LAWS, "installed-law", raising=False)
    problem = Problem.from_preset("thesis").with_values({"model.friction": "installed-law"})
    assert problem.model.friction_class.__module__ == "fs_ep_plugin"
    FRICTION_LAWS.pop("installed-law", None)


def test_an_exported_fmu_carries_its_plugin_files(plugin_problem, tmp_path):
    import zipfile

    pytest.importorskip("pythonfmu")
    from frictionstage.fmu import export_fmu

    fmu = export_fmu(plugin_problem, tmp_path / "stage.fmu")
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path / "x")
    resources = tmp_path / "x" / "resources"
    assert (resources / "plugins" / "stage_plugins.py").read_bytes() == PLUGIN.read_bytes()
    text = (resources / "problem.toml").read_text(encoding="utf-8")
    assert str(PLUGIN) not in text and "plugins/stage_plugins.py" in text
    # the FMU's problem, read where the FMU unpacked it, is the exported one
    code = (
        "import sys; from frictionstage import Problem; "
        f"p = Problem.from_toml({str(resources / 'problem.toml')!r}); "
        "print(p.model.friction_name, p.drive.kind, p.plugins[0])"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(frictionstage.__file__).resolve().parents[1]))
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert run.returncode == 0, run.stderr
    name, kind, where = run.stdout.split()
    assert (name, kind) == ("stribeck", "ramped")
    assert Path(where) == (resources / "plugins" / "stage_plugins.py").resolve()
