"""The modified stage (a C and an R in every contact bond): derived, simulated, compared."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from frictionstage.bondgraph import compile_model, derive

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "tip_compliance.py"


@pytest.fixture(scope="module")
def tip_model():
    return derive("stage_tip_compliance")


def test_derived_without_hand_equations(tip_model):
    assert tip_model.state_names[36:] == ("Ftx1", "Fty1", "Ftx2", "Fty2", "Ftx3", "Fty3")
    assert tip_model.quadrature_names[-1] == "tip_damping"
    assert len(tip_model.solved_loops) == 3  # one per contact, through its Coulomb R
    assert all("Rc1" in m or "Rc2" in m or "Rc3" in m for m in tip_model.solved_loops)
    assert tip_model.structure_power == 0


@pytest.mark.slow  # compiles the tip-compliance graph core
def test_the_tip_sticks_below_the_friction_limit_and_slips_above(tip_model, thesis):
    cm = compile_model(tip_model)
    par = tip_model.parameter_values(thesis, k_tip=2e6, b_tip=20.0)
    out = np.empty(tip_model.n_states + tip_model.n_quadratures)
    mode = np.array([1, 0, 0], dtype=np.int64)
    mu, rv, b_tip, ms = thesis.friction_coefficient, thesis.viscous_friction, 20.0, 1.0
    y = np.zeros(tip_model.n_states)
    y[tip_model.state_index("Fcz1")] = 100.0  # friction limit mu Fz = 20 N
    k = tip_model.state_index("Ftx1")
    y[k] = 5.0  # the tip spring pushes 5 N: the contact sticks and passes it on
    cm.rhs(0.0, y, mode, np.zeros((3, 3)), par, out)
    assert out[0] == pytest.approx(5.0 / ms, rel=1e-12)
    assert out[tip_model.n_states + 3] == 0.0  # no Coulomb dissipation while stuck
    y[k] = 50.0  # above the limit: slip, f = mu Fz + Rv dv with dv = (50 - 20)/(b + Rv)
    cm.rhs(0.0, y, mode, np.zeros((3, 3)), par, out)
    dv = (50.0 - mu * 100.0) / (b_tip + rv)
    assert out[0] == pytest.approx((mu * 100.0 + rv * dv) / ms, rel=1e-12)
    # out of contact the tip relaxes: dFt/dt = -k_tip Ft / b_tip
    cm.rhs(0.0, y, np.zeros(3, dtype=np.int64), np.zeros((3, 3)), par, out)
    assert out[k] == pytest.approx(-2e6 * 50.0 / b_tip, rel=1e-12)
    assert out[0] == 0.0


@pytest.mark.slow  # compiles the tip-compliance graph core
def test_example_shows_the_effect_on_the_step():
    r = subprocess.run(
        [sys.executable, str(EXAMPLE), "--cycles", "3", "--stiffness", "2e7", "5e5"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if "um" in ln and "k_tip" in ln]
    rigid = float(r.stdout.split("rigid tip (thesis):")[1].split("um")[0])
    stiff = float(lines[0].split(":")[1].split("um")[0])
    soft = float(lines[1].split(":")[1].split("um")[0])
    assert abs(stiff / rigid - 1) < 1e-3  # a stiff tip is the thesis's rigid one
    assert soft < 0.95 * rigid  # a soft tip loses part of each step
    for ln in lines:  # the energy balance of the derived model closes
        assert abs(float(ln.split("residual")[1].split("J")[0])) < 1e-8
