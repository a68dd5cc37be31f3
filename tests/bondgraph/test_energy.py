"""Power continuity by construction, and the energy balance of derived models."""

import numpy as np
import pytest
import sympy as sp

from frictionstage.bondgraph import BUILTIN_GRAPHS, derive


@pytest.mark.parametrize("name", BUILTIN_GRAPHS)
def test_junction_structure_conserves_power_identically(name):
    # power into the 0/1/TF/MTF/GY structure, in the variables the other elements decide
    assert derive(name).structure_power == 0


def test_balance_rate_is_zero_symbolically_for_figure7():
    d = derive("figure7")
    rate = d.balance_rate()
    for mode in ([0], [1]):
        expr = d.in_mode(rate, mode)
        for k in (0, 1):
            branch = expr.replace(
                lambda e: isinstance(e, sp.Piecewise), lambda e, k=k: e.args[k][0]
            )
            assert sp.simplify(sp.expand(branch)) == 0


@pytest.mark.parametrize("name", ["stage", "stage_exact", "stage_tip_compliance"])
def test_balance_rate_is_zero_numerically(name, thesis):
    # dE/dt (from the state equations) equals delivered minus absorbed power, in every mode
    d = derive(name)
    syms = (
        list(d.states) + list(d.parameter_symbols) + list(d.input_symbols) + list(d.switch_symbols)
    )
    de = sum(sp.diff(d.energy, x) * r for x, r in zip(d.states, d.rates, strict=True))
    f_de = sp.lambdify(syms, de, modules="math")
    f_q = [sp.lambdify(syms, q, modules="math") for q in d.quadrature_rates]
    scale = np.array([d.state_info[s.name].scale or 1.0 for s in d.states])
    par = d.parameter_values(thesis)
    rng = np.random.default_rng(11)
    for _ in range(20):
        args = [
            *(rng.normal(size=d.n_states) * scale),
            *par,
            *(rng.normal(size=len(d.input_symbols)) * 300.0),
            *rng.integers(0, 2, size=len(d.switch_symbols)),
        ]
        rates = [float(f(*args)) for f in f_q]
        net = sum(
            r if s == "delivered" else -r for r, s in zip(rates, d.quadrature_senses, strict=True)
        )
        size = abs(float(f_de(*args))) + sum(abs(r) for r in rates)
        assert abs(float(f_de(*args)) - net) <= 1e-12 * size


def test_simulated_energy_balance_closes(thesis):
    from frictionstage import EllipticalDrive
    from frictionstage.bondgraph import simulate_graph

    run = simulate_graph(
        "stage", thesis, EllipticalDrive((75, 135, 15)), 2e-3, t_eval=np.linspace(0, 2e-3, 5)
    )
    residual = run.balance_residual()
    assert run["input_work"][-1] > 1.0  # joules went in
    assert abs(residual[-1]) < 1e-9 * run["input_work"][-1]
    # the lever-arm mismatch is booked, not lost: it is the thesis model's own
    assert run["lever_arm_mismatch"][-1] != 0.0
