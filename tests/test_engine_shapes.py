"""One compiled loop for every model and one compiled model per shape: what shares a model,
what the run-time switches change, the pieces shared by every shape, and what the engine
reports about compiling."""

import json
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from frictionstage import (
    FRICTION_LAWS,
    DCDrive,
    EllipticalDrive,
    HarmonicDrive,
    Problem,
    Stepper,
    simulate,
    summary,
)
from frictionstage.drive import single_harmonic_voltages
from frictionstage.engine import core as core_module
from frictionstage.simulate import simulate_result
from frictionstage.stepping import state_scales

COMBINED = (75.0, 135.0, 15.0)


@pytest.fixture
def problem(thesis):
    return Problem(parameters=thesis, drive=EllipticalDrive(COMBINED))


def _as_harmonic(problem):
    """The problem's elliptical drive as a two-harmonic series (the second zero), which
    runs through the general harmonic kernel."""
    h = problem.drive.compiled(problem.parameters).harmonic
    zeros = np.zeros_like(h.sin_amplitude)
    return HarmonicDrive(
        np.concatenate([h.sin_amplitude, zeros], axis=2).tolist(),
        np.concatenate([h.cos_amplitude, zeros], axis=2).tolist(),
        np.asarray(h.offset).tolist(),
        tuple(np.asarray(h.angular_frequency) / (2.0 * np.pi)),
    )


def _globals_of(name):
    for module, names in core_module.TEMPLATE_MODULES.items():
        if name in names:
            return set(getattr(module, name).__code__.co_names)
    raise KeyError(name)


def test_shared_templates_depend_on_the_actuator_count_alone():
    """A shared template (compiled once per number of actuators for every shape) reads no
    switch of a shape and no layout offset beyond those of the actuator count, directly or
    through what it calls; a universal one (compiled once for every core) reads no offset
    that depends on the actuator count either."""
    from frictionstage.engine import layout

    templates = {n for names in core_module.TEMPLATE_MODULES.values() for n in names}
    per_shape = {"LAW_FORCE", "LAW_CONE", "LAW_SLIP", "DRIVE", "RHS", "GRAPH_RHS", "STICK",
                 "GENERAL", "STAGE_FAST"}  # fmt: skip
    n_only = set(layout.state_layout(3).constants())
    beyond = (set(layout.state_layout(3, vertical=True, law_states=2).constants()) - n_only) | {
        "I_ZS",
        "I_VZS",
        "I_LAW",
        "N_LAW",
        "N_ALL",
    }
    fixed = {"I_VX", "I_VY", "I_OMEGA", "I_FCZ"}  # the same for every number
    shared, universal = set(core_module.SHARED), set(core_module.UNIVERSAL)
    assert not shared & universal
    for name in shared | universal:
        names = _globals_of(name)
        assert not names & per_shape, name
        assert not names & beyond, name
        if name in universal:
            assert not names & (n_only - fixed), name
        for callee in names & templates:
            allowed = universal if name in universal else shared | universal
            assert callee in allowed, f"{name} calls {callee}, which is not shared with it"
    four = layout.state_layout(4)
    assert core_module.freeflight.free_offsets(4) == (
        four.v,
        four.fcm,
        four.z,
        four.x,
        four.quadratures,
        four.n_core,
    )


def test_models_are_shared_by_options_and_laws_and_split_by_drive_kernel(problem):
    """The general model's options and the package's laws share one model; the thesis's
    model is compiled for its law, and every model for its drive's kernel (an elliptical
    and a DC drive, one harmonic each, share one)."""
    fast = Stepper(problem)._core
    reg = problem.with_values({"model.friction": "regularized"})
    regularized = Stepper(reg)._core
    assert regularized is not fast
    assert regularized.config.laws == (FRICTION_LAWS["regularized"],)
    dc = DCDrive((0.0, 0.0, 0.0), lateral_amplitude=20.0, frequency=20.0)
    assert dc.compiled(problem.parameters).kernel is single_harmonic_voltages
    assert Stepper(reg.replace(drive=dc))._core is regularized
    harmonic = _as_harmonic(problem)
    assert harmonic.compiled(problem.parameters).kernel is not single_harmonic_voltages
    assert Stepper(problem.replace(drive=harmonic))._core is not fast
    general = Stepper(problem.with_values({"model.kinematics": "exact"}))._core
    assert general is not fast
    for change in (
        {"model.tripod": "nonlinear"},
        {"model.normal_contact": "algebraic"},
        {"model.friction": "lugre"},
        {"model.friction": "regularized", "model.kinematics": "exact"},
    ):
        assert Stepper(problem.with_values(change))._core is general


def test_one_compiled_loop_runs_every_shape(problem):
    """The thesis's model, the general model with each law of the package, a preloaded
    stage and four actuators run through one compiled loop, called with arguments of the
    same types (so numba compiles it once); the general model's laws share one model."""
    changes = [
        {},
        {"model.friction": "lugre"},
        {"model.friction": "stick-slip"},
        {"model.kinematics": "exact"},
        {"model.normal_contact": "preload"},
    ]
    four = {"parameters.actuator_angles_deg": [0, 90, 180, 270],
            "drive.directions_deg": [*COMBINED, 40.0]}  # fmt: skip
    problems = [problem.with_values(c) for c in [*changes, four]]
    # and every kind of drive (their free-flight buffers are the loop's arrays too)
    dc = DCDrive((0.0, 0.0, 0.0), lateral_amplitude=20.0, frequency=20.0)
    problems += [
        problem.with_values({"model.friction": "stick-slip"}).replace(drive=dc),
        problem.replace(drive=_as_harmonic(problem)),
    ]
    steppers = [Stepper(p) for p in problems]
    for s in steppers:
        s.advance(2 * problem.period)
        assert np.all(np.isfinite(s.full_state))
    assert len({s._core.functions["advance"] for s in steppers}) == 1
    types = {
        tuple(numba.typeof(a) for a in (s._state, s._end, 0.0, s._cfg, s._ws, s._out))
        for s in steppers
    }
    assert len(types) == 1
    fast, lugre, stick, exact, preload, n4 = (s._core for s in steppers[:6])
    assert lugre is stick is exact
    assert len({id(fast), id(lugre), id(preload), id(n4)}) == 4
    # the shape the loop reads is the run's: its layout and its law's stick phase
    lugre_states = len(FRICTION_LAWS["lugre"].state_names)
    assert lugre_states > 0
    assert steppers[1]._shape.n_law == lugre_states and not steppers[1]._shape.stick
    assert steppers[2]._shape.n_law == 0 and steppers[2]._shape.stick
    assert steppers[5]._shape.n_phys == 6 + 10 * 4


def test_the_right_hand_side_workspace_views_tile_its_buffer():
    """The named views of the flat right-hand side buffer have their documented shapes,
    cover it and do not overlap (each field marks its elements with its own bit)."""
    from frictionstage.engine import kernels

    @numba.njit
    def mark(w, na):
        v = kernels.rhs_views(w, na)
        for k in range(na):
            v.fx[k] += 1.0
            v.fy[k] += 2.0
            v.fz[k] += 4.0
            v.dvx[k] += 8.0
            v.dvy[k] += 16.0
            v.stored[k] += 32.0
            v.viscous[k] += 64.0
            v.stick_index[k] += 4096.0
            for i in range(3):
                v.volts[k, i] += 128.0
                v.base_acc[3 * k + i] += 2048.0
                for m in range(3):
                    v.jac[k, i, m] += 256.0
            for i in range(2):
                v.lever[k, i] += 512.0
                v.arm[k, i] += 1024.0
                v.stick_rhs[2 * k + i] += 8192.0
        for r in range(2 * na):
            for c in range(2 * na):
                v.stick_matrix[r, c] += 16384.0
        return v.volts.shape, v.jac.shape, v.stick_matrix.shape

    for na in (3, 4, 6):
        w = kernels.make_rhs_work(na)
        volts, jac, matrix = mark(w, na)
        assert volts == (na, 3) and jac == (na, 3, 3) and matrix == (2 * na, 2 * na)
        assert np.all(w > 0)  # every element belongs to a field
        bits = np.log2(w)
        assert np.all(bits == np.round(bits))  # every element marked by exactly one field
        counts = np.bincount(bits.astype(int), minlength=15)
        sizes = [na] * 7 + [3 * na, 9 * na, 2 * na, 2 * na, 3 * na, na, 2 * na, 4 * na * na]
        assert counts.tolist() == sizes


def test_the_law_switch_runs_the_law_asked_for(problem):
    """On the shared core, the regularized law is the thesis law where the slip is far
    above v_reg, and differs from it where it is not."""
    x_thesis = float(simulate(problem, 2e-3, keep_samples=False).final_state.sel(state="x"))
    near = problem.with_values({"model.friction": {"law": "regularized", "v_reg": 1e-9}})
    far = problem.with_values({"model.friction": {"law": "regularized", "v_reg": 1.0}})
    x_near = float(simulate(near, 2e-3, keep_samples=False).final_state.sel(state="x"))
    x_far = float(simulate(far, 2e-3, keep_samples=False).final_state.sel(state="x"))
    assert x_near == pytest.approx(x_thesis, rel=1e-3)
    assert abs(x_far - x_thesis) > 0.1 * abs(x_thesis)


def test_the_drive_switch_runs_the_drive_asked_for(problem):
    """The elliptical drive written as a harmonic series runs through the harmonic kernel
    of the shared core and gives the elliptical drive's motion."""
    harmonic = _as_harmonic(problem)
    assert harmonic.n_harmonics == 2
    a = simulate(problem, 2e-3, keep_samples=False).final_state.values
    b = simulate(problem.replace(drive=harmonic), 2e-3, keep_samples=False).final_state.values
    lay = Stepper(problem).layout
    scale = np.maximum(np.abs(a), state_scales(problem, lay)[lay.physical_indices()])
    # The two kernels sum the series in another order (rounding of 1e-16 in the voltages,
    # which the contact times carry into the pose): equal to well within rtol = 1e-8.
    np.testing.assert_array_less(np.abs(a - b), 1e-7 * scale)


def test_a_free_flight_phase_goes_on_across_calls_and_snapshots(problem):
    """A snapshot taken inside a free-flight phase restores that phase: the replay is the
    same to the bit, and one cycle per call takes the steps of one long call."""
    st = Stepper(problem)
    st.advance(0.5e-3)
    while st.contact.any():  # into a phase with every tip off the stage
        st.advance(0.02e-3)
    snap = st.snapshot()
    st.advance(1e-3)
    after = st.full_state
    st.restore(snap)
    st.advance(1e-3)
    np.testing.assert_array_equal(st.full_state, after)

    one = Stepper(problem)
    one.advance_cycles(20)
    many = Stepper(problem)
    for _ in range(20):
        many.advance_cycles(1)
    assert many.statistics["steps"] == one.statistics["steps"]
    assert many.statistics["rejected_steps"] == one.statistics["rejected_steps"]
    scale = np.maximum(np.abs(one.full_state), state_scales(problem, one.layout))
    np.testing.assert_array_less(np.abs(many.full_state - one.full_state), 1e-12 * scale)
    np.testing.assert_array_equal(many.contact_starts, one.contact_starts)


def test_set_elliptical_equals_the_drive_it_stands_for(problem):
    """The compiled set_elliptical writes what the drive object would."""
    directions, amplitudes = (61.0, 150.0, 33.0), (140.0, 120.0, 150.0)
    fast = Stepper(problem)
    fast.advance(1e-3)
    fast.set_elliptical(directions, amplitudes)
    slow = Stepper(problem)
    slow.advance(1e-3)
    slow.set_drive(EllipticalDrive(directions, amplitude=amplitudes))
    np.testing.assert_array_equal(fast._DP, slow._DP)
    np.testing.assert_array_equal(fast._ws.ff.h_sin, slow._ws.ff.h_sin)
    fast.advance(2e-3)
    slow.advance(2e-3)
    np.testing.assert_array_equal(fast.full_state, slow.full_state)
    with pytest.raises(Exception, match="finite"):
        fast.set_elliptical((np.nan, 0.0, 0.0), 150.0)


def test_a_result_summarises_as_its_dataset_does(problem):
    result = simulate_result(problem, 2e-3)
    ds = result.to_dataset()
    assert json.dumps(result.summary(), sort_keys=True) == json.dumps(summary(ds), sort_keys=True)
    direct = simulate(problem, 2e-3)
    np.testing.assert_array_equal(ds.states.values, direct.states.values)
    assert result.statistics.setup_cpu_s >= 0.0
    assert "setup_cpu_s" in result.summary()["solver"]


def test_the_compile_notice_comes_once_per_core(monkeypatch):
    """The engine announces a compile (not a load from the cache) of the loop and of a
    core's model at most once each per core, and times it apart from the run."""
    seen = []
    monkeypatch.setattr(core_module, "compile_notice", lambda core, name: seen.append(name))

    @numba.njit
    def advance(x):
        return x + 1.0

    @numba.njit
    def evaluate_rhs(x):
        return x * 2.0

    config = core_module.CoreConfig(3, (FRICTION_LAWS["thesis"],), single_harmonic_voltages)
    core = core_module.Core(config, {"advance": advance, "evaluate_rhs": evaluate_rhs})
    assert core.advance(1.0) == 2.0
    assert core.evaluate_rhs(1.0) == 2.0
    assert core.advance(2.0) == 3.0
    assert core.evaluate_rhs(2.0) == 4.0
    assert seen == ["advance", "evaluate_rhs"]
    assert core.compile_s > 0.0


def test_warmup_command(tmp_path):
    cmd = [sys.executable, "-m", "frictionstage.cli", "warmup"]
    r = subprocess.run([*cmd, "--shape", "thesis", "--jobs", "1"], capture_output=True,
                       text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("thesis: ready")
    r = subprocess.run([*cmd, "--shape", "nosuch"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "nosuch" in r.stderr


def test_the_warm_up_of_a_steerable_shape_readies_set_elliptical(monkeypatch):
    """A controller's per-cycle drive update is compiled (or loaded) with the shape's loop."""
    from frictionstage import stepdrive
    from frictionstage.stepdrive import _steer_compiled
    from frictionstage.warmup import _warm_one

    monkeypatch.setattr(stepdrive, "_STEER_COMPILED", {})  # as in a fresh process
    result = _warm_one("thesis")
    assert not result.error
    assert _steer_compiled().signatures


def test_stale_cache_files_of_shared_templates_are_pruned(tmp_path):
    """Cache files of an older source version of a shared template go; the current ones,
    other templates' and other tags' stay."""
    names = {
        "freeflight.free_scan__all__old0000000000000-415.py311.nbi": False,
        "freeflight.free_scan__all__old0000000000000-415.py311.1.nbc": False,
        "freeflight.free_scan__all__new0000000000000-415.py311.nbi": True,
        "freeflight.free_scan__all_nrt__old0000000000000-415.py311.nbi": True,
        "integrate.advance__n3_thesis2_builtin_drives_f__old0000000000000-908.py311.nbi": True,
    }
    for name in names:
        (tmp_path / name).write_text("")
    core_module._prune_stale("all", "new0000000000000", str(tmp_path), ("free_scan",))
    for name, kept in names.items():
        assert (tmp_path / name).exists() == kept, name


@pytest.mark.slow  # compiles a core in a fresh cache
def test_a_run_is_the_same_bit_for_bit_compiled_or_loaded_from_the_cache(tmp_path):
    """The process that compiles a core and the next one, which loads it from numba's disk
    cache, give the same result to the last bit (a run repeats from its problem.toml
    whatever state the cache is in)."""
    code = (
        "from frictionstage import Problem, simulate\n"
        "p = Problem.from_preset('thesis').with_values("
        "{'drive.directions_deg': [75.0, 135.0, 15.0], 'model.friction': 'stick-slip'})\n"
        "ds = simulate(p, 2e-3)\n"
        "print(*(repr(float(v[-1])) for v in (ds.x_m, ds.vy_m_s, ds.contact_force_N[:, 0])))\n"
        "import sys\n"
        "print('registries', 'numba.np.linalg' in sys.modules)\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    runs = []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=900, env=env)  # fmt: skip
        assert r.returncode == 0, r.stderr
        runs.append(r.stdout.split())
    assert any((tmp_path / "cache").rglob("*.nbi"))  # the second run loaded what the first cached
    # the compiling process installed numba's lowering registries; the loading one did not
    # need them (core._load_without_refresh), and still computed the same
    assert runs[0][-2:] == ["registries", "True"]
    assert runs[1][-2:] == ["registries", "False"]
    assert runs[0][:-2] == runs[1][:-2]
