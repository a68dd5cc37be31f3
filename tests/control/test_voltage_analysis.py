"""Voltage-input controllability (issue 9.7): the linearised hybrid model and the per-cycle map.

Expected values come from the model's equations (d77.m, thesis equations 25-66) and from
physical arguments stated next to each check, or from a second, independent method.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from frictionstage import EllipticalDrive, Problem, SolverOptions, StageParameters, simulate
from frictionstage.control import (
    analyze_voltages,
    cycle_map,
    format_voltage_analysis,
    linearise_voltages,
)
from frictionstage.control.drivemap import threshold_amplitude
from frictionstage.control.operatingpoint import analyze_operating_point
from frictionstage.params import ParameterError

THESIS = StageParameters.preset("thesis")
COMBINED = EllipticalDrive((75.0, 135.0, 15.0))


@pytest.fixture(scope="module")
def trajectory():
    """Two cycles of the combined case and of the same drive with staggered phases."""
    out = {}
    for name, drive in (
        ("in-phase", COMBINED),
        ("staggered", EllipticalDrive((75.0, 135.0, 15.0), phase_deg=(0.0, 120.0, 240.0))),
    ):
        ds = simulate(
            Problem(
                parameters=THESIS,
                drive=drive,
                solver=SolverOptions(sample_interval=5e-6, rtol=1e-10),
            ),
            2e-3,
        )
        out[name] = (drive, ds.time.values, ds.states.values, ds.contact.values)
    return out


def point(trajectory, name, pattern):
    """A state of the second cycle with this contact pattern, mid-way through its run."""
    drive, t, X, contact = trajectory[name]
    ks = [k for k in range(len(t)) if t[k] > 1e-3 and tuple(int(v) for v in contact[k]) == pattern]
    k = ks[len(ks) // 2]
    return linearise_voltages(THESIS, drive, t[k], X[k], pattern)


@pytest.fixture(scope="module")
def study():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return analyze_voltages(THESIS, COMBINED)


# ---------------------------------------------------------------------------- linearisation
def test_linearisation_follows_the_model_equations(trajectory):
    lin = point(trajectory, "in-phase", (0, 0, 0))
    A, B = lin.A, lin.B
    ma, cm, ba = THESIS.element_mass, THESIS.element_compliance, THESIS.element_damping
    # Equations of d77.m: Fcm' = v / Cm, z' = v, pose' = stage velocity, and in free flight
    # ma v' = -Fcm - ba v + N e.
    for e in range(9):
        assert A[15 + e, 6 + e] == pytest.approx(1 / cm, rel=1e-7)
        assert A[24 + e, 6 + e] == pytest.approx(1.0, rel=1e-7)
        assert A[6 + e, 15 + e] == pytest.approx(-1 / ma, rel=1e-7)
        assert A[6 + e, 6 + e] == pytest.approx(-ba / ma, rel=1e-7)
        assert B[6 + e, e] == pytest.approx(THESIS.transformer_modulus / ma, rel=1e-9)
    for k in range(3):
        assert A[33 + k, k] == pytest.approx(1.0, rel=1e-7)
    # No contact: the stage sees nothing of the actuators.
    assert np.all(A[0:3, 3:33] == 0.0)
    assert lin.finite_difference_discrepancy < 1e-6 and lin.input_discrepancy < 1e-8


def test_in_contact_linearisation_is_converged_in_the_step(trajectory):
    lin = point(trajectory, "in-phase", (1, 1, 1))
    assert np.all(lin.slip_speed > 0.05)  # sliding, away from the 0/0 of zero slip
    assert lin.finite_difference_discrepancy < 1e-6
    # In contact the normal force follows the tip: Fcz_j' = kz za_j' (equation of d77.m).
    assert np.any(lin.A[3, 6:15] != 0.0) and np.all(lin.A[3, 15:] == 0.0)


# ---------------------------------------------------------------------------- ranks
def test_free_flight_is_uncontrollable_and_blind(trajectory):
    result = analyze_operating_point(point(trajectory, "in-phase", (0, 0, 0)))
    # Each element (v, Fcm, z) has the invariant Fcm - z/Cm: two controllable states each.
    assert result.controllable_dimension == 2 * 9
    assert result.pose.rank == 0 and result.velocity.rank == 0
    # With no contact a pose sensor sees the stage's own six states only.
    assert result.observable_with_pose == 6
    assert result.controllable_dimension == result.order - result.pbh_uncontrollable


def test_all_tips_in_contact(trajectory):
    result = analyze_operating_point(point(trajectory, "in-phase", (1, 1, 1)))
    # The 12 invariants of d77.m (Fcm - z/Cm per element, Fcz - kz za per tip) hold ...
    assert result.known_conserved == 12
    # ... and are the only uncontrollable directions, by two methods.
    assert result.controllable_dimension == 36 - 12
    assert result.pbh_uncontrollable == 12
    # ... all at lambda = 0 (to 1e-7 of the drive's 2 pi f, the rounding of the eigenvalues).
    assert all(abs(lam) < 1e-7 * 2 * np.pi * 1e3 for lam in result.uncontrollable_modes)
    # Every pose direction, and directly: three contact points make any planar wrench.
    assert result.pose.rank == 3 and result.pose.instantaneous_rank == 3
    assert result.pose.relative_degree == 2  # e -> element velocity -> stage velocity -> pose
    assert result.velocity.relative_degree == 1
    # The elongations z never enter the frozen-mode dynamics: at least 9 unobservable.
    assert result.observable_with_pose <= 27
    assert result.observable_with_velocity <= result.observable_with_pose - 3


def test_one_tip_acts_directly_on_two_pose_directions_only(trajectory):
    for pattern in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
        result = analyze_operating_point(point(trajectory, "staggered", pattern))
        # A single point force makes a wrench (F, r x F): two independent components.
        assert result.pose.instantaneous_rank == 2, pattern
        assert result.pose.gramian_condition_number > 3.0


def test_two_tips_act_on_every_pose_direction(trajectory):
    for pattern in ((1, 1, 0), (0, 1, 1), (1, 0, 1)):
        result = analyze_operating_point(point(trajectory, "staggered", pattern))
        assert result.pose.instantaneous_rank == 3, pattern
        assert result.controllable_dimension == 36 - result.pbh_uncontrollable


# ---------------------------------------------------------------------------- per-cycle map
def test_cycle_map_has_full_rank_and_a_converged_jacobian():
    result = cycle_map(THESIS, COMBINED, "directions-amplitudes")
    assert result.jacobian.shape == (3, 6)
    assert result.rank == 3 and np.isfinite(result.condition_number)
    assert result.finite_difference_discrepancy < 1e-4
    # One column checked by an independent run: actuator 2's amplitude raised by 1 V.
    base = simulate(
        Problem(parameters=THESIS, drive=COMBINED, solver=SolverOptions(rtol=1e-11)), 1e-3
    )
    bumped = simulate(
        Problem(
            parameters=THESIS,
            drive=EllipticalDrive((75.0, 135.0, 15.0), amplitude=(150.0, 151.0, 150.0)),
            solver=SolverOptions(rtol=1e-11),
        ),
        1e-3,
    )
    one_volt = bumped.final_state.values[33:36] - base.final_state.values[33:36]
    np.testing.assert_allclose(result.jacobian[:, 4], one_volt, rtol=2e-2, atol=1e-12)
    np.testing.assert_allclose(result.nominal_step, base.final_state.values[33:36], rtol=1e-6)


def test_nine_voltage_map():
    result = cycle_map(THESIS, COMBINED, "voltage-amplitudes")
    assert result.jacobian.shape == (3, 9) and result.rank == 3


def test_below_threshold_the_map_is_zero():
    # Below the threshold amplitude the tips never reach the gap: nothing moves the stage.
    weak = EllipticalDrive((75.0, 135.0, 15.0), amplitude=0.5 * threshold_amplitude(THESIS, 1e3))
    result = cycle_map(THESIS, weak)
    assert result.rank == 0
    np.testing.assert_array_equal(result.nominal_step, 0.0)


# ---------------------------------------------------------------------------- report
def test_study_report_states_the_findings(study):
    labels = [p.label for p in study.operating_points]
    assert labels[0].startswith("free flight") and labels[1].startswith("all three")
    assert any("alone" in s for s in labels) and any(" and " in s for s in labels)
    text = format_voltage_analysis(study)
    for phrase in (
        "free flight the stage is uncontrollable",
        "24 of 36 states controllable",
        "do not trust ctrb",
        "single point force",
        "Below the threshold amplitude the map is exactly zero",
        "For the design",
        "Limits:",
    ):
        assert phrase in text, phrase
    # The report's numbers are the result's.
    cm = study.cycle_maps[0]
    assert f"condition number {cm.condition_number:.3g}" in text


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: analyze_voltages(THESIS, "drive"), "drive"),
        (lambda: analyze_voltages(THESIS, COMBINED, horizon=0.0), "horizon"),
        (lambda: linearise_voltages(THESIS, COMBINED, 0.0, np.zeros(5), (1, 1, 1)), "state"),
        (lambda: cycle_map(THESIS, COMBINED, "bogus"), "parametrisation"),
        (lambda: format_voltage_analysis("x"), "result"),
    ],
)
def test_bad_inputs_are_named(call, name):
    with pytest.raises(ParameterError, match=name):
        call()
