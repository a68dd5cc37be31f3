"""Generated right-hand sides: plain Python, numba-compiled, same numbers as the hand model."""

import math

import numpy as np
from numba import njit

from frictionstage import EllipticalDrive
from frictionstage.bondgraph import (
    generate_energy_source,
    generate_guard_source,
    generate_rhs_source,
)
from frictionstage.engine.layout import N_PHYS as N_STATES
from frictionstage.engine.model import rhs_reference, stored_energy, tip_heights


def _exec(source, name):
    ns = {}
    exec(source, ns)  # noqa: S102 - the generated code under test
    return ns[name]


def test_source_is_plain_python_with_the_core_signature(stage_model):
    src = generate_rhs_source(stage_model, "rhs_stage")
    assert "def rhs_stage(t, y, mode, e, par, out):" in src
    assert "sympy" not in src and "np." not in src and "[]" not in src
    assert sum(ln.startswith("    out[") and " = " in ln for ln in src.splitlines()) == 42


def test_exec_then_njit_equals_rhs_reference(stage_model, thesis):
    py = _exec(generate_rhs_source(stage_model, "rhs_stage"), "rhs_stage")
    jit = njit(py)
    coeffs = EllipticalDrive((60, 60, 60)).coefficients(thesis)
    par = stage_model.parameter_values(thesis)
    rng = np.random.default_rng(5)
    scale = np.r_[[1e-3] * 3, [100.0] * 3, [0.1] * 9, [1e3] * 9, [1e-5] * 12]
    a = np.empty(42)
    b = np.empty(42)
    for mode in ((1, 0, 1), (0, 1, 1), (1, 1, 1)):
        m = np.array(mode, dtype=np.int64)
        y = rng.normal(size=N_STATES) * scale
        e = coeffs.voltages(1e-4)
        py(1e-4, y, m, e, par, a)
        jit(1e-4, y, m, e, par, b)
        ref = rhs_reference(1e-4, y, thesis, coeffs, m)
        np.testing.assert_allclose(a[:N_STATES], ref, rtol=1e-12, atol=1e-13 * abs(ref).max())
        np.testing.assert_allclose(b, a, rtol=1e-13, atol=1e-14 * abs(a).max())


def test_guards_are_the_tip_heights_minus_the_gap(stage_model, thesis):
    g = njit(_exec(generate_guard_source(stage_model, "guards"), "guards"))
    rng = np.random.default_rng(2)
    y = rng.normal(size=N_STATES) * 1e-5
    out = np.empty(3)
    g(0.0, y, stage_model.parameter_values(thesis), out)
    np.testing.assert_allclose(out, tip_heights(y, thesis) - thesis.gap, rtol=1e-13)


def test_energy_equals_the_cores_in_contact(stage_model, thesis):
    f = _exec(generate_energy_source(stage_model, "energy"), "energy")
    rng = np.random.default_rng(3)
    scale = np.r_[[1e-3] * 3, [100.0] * 3, [0.1] * 9, [1e3] * 9, [1e-5] * 12]
    y = rng.normal(size=N_STATES) * scale
    ours = f(y, stage_model.parameter_values(thesis))
    core = stored_energy(np.r_[y, np.zeros(6)], np.ones(3), thesis)
    assert math.isclose(ours, float(core), rel_tol=1e-13)
