"""The derived 3-DOF stage equals the hand model (d77.m): symbolically and numerically."""

import itertools

import numpy as np
import pytest
import sympy as sp
from hand_model import d77_symbolic

from coretools import core_rhs
from frictionstage import EllipticalDrive
from frictionstage.bondgraph import derive
from frictionstage.engine.layout import N_PHYS as N_STATES
from frictionstage.engine.layout import QUADRATURE_NAMES, state_layout
from frictionstage.engine.model import rhs_reference
from frictionstage.modeloptions import ModelOptions

STATE_NAMES = state_layout(3).names()

MODES = list(itertools.product((0, 1), repeat=3))
SCALE = np.r_[[1e-3] * 3, [100.0] * 3, [0.1] * 9, [1e3] * 9, [1e-5] * 9, [1e-5] * 3]


def _branch(expr, k):
    """Each Piecewise replaced by its k-th branch (0: slipping, 1: the 0/0 at zero slip)."""
    return expr.replace(
        lambda e: isinstance(e, sp.Piecewise), lambda e: e.args[min(k, len(e.args) - 1)][0]
    )


def _symbolic_mismatches(derived, mode):
    hand = d77_symbolic(dict(derived.graph.ns.symbols), mode)
    bad = []
    for k, name in enumerate(derived.state_names[:N_STATES]):
        ours = derived.in_mode(derived.rates[k], mode)
        for br in (0, 1):
            if sp.expand(_branch(ours, br) - _branch(hand[k], br)) != 0:
                bad.append((name, br))
    return bad


def test_state_order_is_d77s(stage_model):
    assert stage_model.state_names == STATE_NAMES[:N_STATES]
    # the engine's names of the same quadratures (tests/test_quantities.py: the energy
    # balance's terms)
    assert stage_model.quadrature_names == QUADRATURE_NAMES
    assert stage_model.input_names[:3] == ("e_1_1", "e_2_1", "e_3_1")
    assert stage_model.input_index[3] == (1, 0)  # e_1_2: element 1 of actuator 2


@pytest.mark.parametrize("mode", MODES)
def test_symbolically_equal_to_d77(stage_model, mode):
    assert _symbolic_mismatches(stage_model, mode) == []


def test_symbolic_check_can_fail():
    # the exact lever arm is a different model: its rotation equation must not match d77.m
    exact = derive("stage_exact")
    bad = _symbolic_mismatches(exact, (1, 1, 1))
    assert ("omega", 0) in bad and ("vx", 0) in bad


def test_contact_off_freezes_the_normal_force(stage_model):
    for j in range(3):
        k = stage_model.state_index(f"Fcz{j + 1}")
        mode = [1, 1, 1]
        mode[j] = 0
        assert stage_model.in_mode(stage_model.rates[k], mode) == 0
        assert stage_model.in_mode(stage_model.rates[k], [1, 1, 1]) != 0


@pytest.mark.parametrize("mode", MODES)
def test_compiled_rhs_equals_rhs_reference(stage_model, stage_compiled, thesis, mode):
    rng = np.random.default_rng(sum(m << k for k, m in enumerate(mode)))
    coeffs = EllipticalDrive((75, 135, 15)).coefficients(thesis)
    par = stage_model.parameter_values(thesis)
    m = np.array(mode, dtype=np.int64)
    out = np.empty(stage_model.n_states + stage_model.n_quadratures)
    core_f = core_rhs(thesis, EllipticalDrive((75, 135, 15)))
    for _ in range(10):
        y = rng.normal(size=N_STATES) * SCALE
        t = rng.uniform(0, 3e-3)
        stage_compiled.rhs(t, y, m, coeffs.voltages(t), par, out)
        ref = rhs_reference(t, y, thesis, coeffs, m)
        np.testing.assert_allclose(out[:N_STATES], ref, rtol=1e-12, atol=1e-13 * np.abs(ref).max())
        # the quadratures are frictionstage.engine.model's six, in its order
        core = core_f(t, np.r_[y, np.zeros(6)], m)
        np.testing.assert_allclose(
            out[N_STATES:], core[N_STATES:], rtol=1e-11, atol=1e-12 * np.abs(core[N_STATES:]).max()
        )


def test_exact_variant_equals_the_cores_exact_kinematics(thesis):
    exact = derive("stage_exact")
    from frictionstage.bondgraph import compile_model

    cm = compile_model(exact)
    model = ModelOptions(kinematics="exact")
    coeffs = EllipticalDrive((75, 135, 15)).coefficients(thesis)
    core_f = core_rhs(thesis, EllipticalDrive((75, 135, 15)), model)
    par = exact.parameter_values(thesis)
    rng = np.random.default_rng(7)
    out = np.empty(exact.n_states + exact.n_quadratures)
    for mode in MODES:
        m = np.array(mode, dtype=np.int64)
        for _ in range(4):
            y = rng.normal(size=N_STATES) * SCALE
            y[33:35] = rng.normal(size=2) * 5e-3  # a travel that makes the arm matter
            t = rng.uniform(0, 3e-3)
            cm.rhs(t, y, m, coeffs.voltages(t), par, out)
            core = core_f(t, np.r_[y, np.zeros(6)], m)
            np.testing.assert_allclose(
                out[:N_STATES],
                core[:N_STATES],
                rtol=1e-11,
                atol=1e-12 * np.abs(core[:N_STATES]).max(),
            )
            assert out[N_STATES + 5] == 0.0  # no lever-arm mismatch: power-continuous


def test_zero_slip_is_finite(stage_compiled, stage_model, thesis):
    y = np.zeros(N_STATES)
    y[3:6] = 50.0
    out = np.empty(stage_model.n_states + stage_model.n_quadratures)
    stage_compiled.rhs(
        0.0,
        y,
        np.ones(3, dtype=np.int64),
        np.zeros((3, 3)),
        stage_model.parameter_values(thesis),
        out,
    )
    assert np.all(np.isfinite(out))
    assert out[0] == 0.0 and out[1] == 0.0


def test_parameters_come_from_stage_parameters(stage_model, thesis):
    fields = dict(zip(stage_model.parameter_names, stage_model.parameter_fields, strict=True))
    assert fields["Ms"] == "stage_mass" and fields["kz"] == "contact_stiffness"
    assert fields["J21"] == "jacobian[1, 0]" and fields["b3"] == "actuator_y[2]"
    values = dict(
        zip(stage_model.parameter_names, stage_model.parameter_values(thesis), strict=True)
    )
    assert values["Cm"] == thesis.element_compliance
    assert values["a2"] == pytest.approx(thesis.actuator_positions()[1, 0])
    heavier = stage_model.parameter_values(thesis.replace(stage_mass=2.0))
    assert heavier[stage_model.parameter_names.index("Ms")] == 2.0


def test_figure7_is_equations_8_to_16():
    fig7 = derive("figure7")
    S = fig7.graph.ns.symbols
    n = {k: fig7.equation_numbers[k] for k in fig7.state_names if k in fig7.equation_numbers}
    assert sorted(n.values()) == list(range(8, 17))
    on = [fig7.in_mode(r, [1]) for r in fig7.rates]
    vax = S["J11"] * S["v1"] + S["J12"] * S["v2"] + S["J13"] * S["v3"]
    vaz = S["J31"] * S["v1"] + S["J32"] * S["v2"] + S["J33"] * S["v3"]
    assert sp.expand(on[fig7.state_index("Fcz")] - S["kz"] * vaz) == 0  # eq 10
    fx = _branch(on[fig7.state_index("vsx")], 0) * S["Ms"] + S["bs"] * S["vsx"]  # eq 8
    dvx = vax - S["vsx"]
    dvy = S["J21"] * S["v1"] + S["J22"] * S["v2"] + S["J23"] * S["v3"] - S["vsy"]
    want = S["mu"] * dvx * S["Fcz"] / sp.sqrt(dvx**2 + dvy**2) + S["Rv"] * dvx  # eq 17
    assert sp.simplify(fx - want) == 0
