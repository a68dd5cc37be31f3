"""Model options beyond the thesis: each checked against an independent expectation."""

import math

import numpy as np
import pytest

from frictionstage import EllipticalDrive, ParameterError, Problem, SolverOptions, simulate
from frictionstage.drive import DCDrive
from frictionstage.kinematics import jacobian_and_height, thesis_jacobian
from frictionstage.modeloptions import ModelOptions
from frictionstage.simulate import energy_balance_of
from frictionstage.simulate import final_pose as final


def energy(ds):
    return energy_balance_of(ds).as_dict()


COMBINED = EllipticalDrive((75, 135, 15))


def test_default_options_are_the_thesis_model(thesis):
    a = simulate(Problem(parameters=thesis, drive=COMBINED), 2e-3)
    b = simulate(Problem(parameters=thesis, drive=COMBINED, model=ModelOptions()), 2e-3)
    np.testing.assert_array_equal(a.states.values, b.states.values)


def test_general_path_reproduces_the_thesis_model(thesis):
    # The regularized law with v_reg -> 0 is the thesis law; through the general code path.
    from frictionstage.friction import RegularizedFriction

    law = RegularizedFriction(
        mu=thesis.friction_coefficient, Rv=thesis.viscous_friction, v_reg=1e-12
    )
    a = final(simulate(Problem(parameters=thesis, drive=COMBINED), 3e-3))
    b = final(
        simulate(Problem(parameters=thesis, drive=COMBINED, model=ModelOptions(friction=law)), 3e-3)
    )
    for key in ("x_m", "y_m", "theta_rad"):
        assert b[key] == pytest.approx(a[key], rel=1e-7)


def test_algebraic_normal_contact_equals_state_form(thesis):
    """With located events the Fcz state is exactly kz (za - gap) in contact."""
    a = simulate(Problem(parameters=thesis, drive=COMBINED), 3e-3)
    b = simulate(
        Problem(parameters=thesis, drive=COMBINED, model=ModelOptions(normal_contact="algebraic")),
        3e-3,
    )
    fa, fb = final(a), final(b)
    for key in ("x_m", "y_m", "theta_rad"):
        assert fb[key] == pytest.approx(fa[key], rel=1e-8)
    np.testing.assert_allclose(
        b.contact_force_N.values[:, 0],
        a.contact_force_N.values[:, 0],
        atol=1e-6 * a.contact_force_N.values[:, 0].max(),
    )


def test_exact_kinematics_closes_the_energy_balance(thesis):
    """Lever arm r_j - r_s in both velocity and torque: power consistent, residual ~0."""
    # a long, large rotation where the thesis kinematics are visibly inconsistent
    drive = EllipticalDrive((90, 210, 330))
    opts = SolverOptions(sample_interval=1e-3)
    ex = simulate(
        Problem(
            parameters=thesis, drive=drive, model=ModelOptions(kinematics="exact"), solver=opts
        ),
        0.05,
    )
    th = simulate(Problem(parameters=thesis, drive=drive, solver=opts), 0.05)
    e_ex, e_th = energy(ex), energy(th)
    assert abs(e_ex["balance_residual_J"]) < 1e-6 * e_ex["input_work_J"]
    assert e_ex["lever_arm_mismatch_J"] == 0.0
    # the thesis model's residual is its lever-arm mismatch, and it is not small here
    assert abs(e_th["unexplained_residual_J"]) < 1e-6 * e_th["input_work_J"]


def test_exact_kinematics_differs_with_travel(thesis):
    """Off centre, the thesis's fixed lever arms mis-state the stage velocity at each contact
    by omega z x (-r_s).  For the symmetric rotation drive the first-order torques of the
    three contacts cancel (sum of r_j = 0), so the rotation differs by the square of the
    offset."""
    drive = EllipticalDrive((90, 210, 330))
    opts = SolverOptions(sample_interval=1e-3)

    def gap(offset):
        start = np.zeros(36)
        start[33] = offset
        ex = final(
            simulate(
                Problem(
                    parameters=thesis,
                    drive=drive,
                    model=ModelOptions(kinematics="exact"),
                    solver=opts,
                ),
                0.01,
                initial_state=start,
            )
        )
        th = final(
            simulate(
                Problem(parameters=thesis, drive=drive, solver=opts), 0.01, initial_state=start
            )
        )
        return abs(ex["theta_rad"] - th["theta_rad"]) / abs(th["theta_rad"])

    at_centre, one, two = gap(0.0), gap(0.01), gap(0.02)
    assert at_centre < 1e-9
    assert one > 1e-5
    assert two / one == pytest.approx(4.0, rel=0.1)


def test_nonlinear_tripod_small_but_real(thesis):
    a = final(simulate(Problem(parameters=thesis, drive=COMBINED), 3e-3))
    b = final(
        simulate(
            Problem(parameters=thesis, drive=COMBINED, model=ModelOptions(tripod="nonlinear")), 3e-3
        )
    )
    rel = math.hypot(b["x_m"] - a["x_m"], b["y_m"] - a["y_m"]) / math.hypot(a["x_m"], a["y_m"])
    assert 1e-5 < rel < 1e-2  # second-order in the tilt (z / r ~ 1e-3)
    ds = simulate(
        Problem(parameters=thesis, drive=COMBINED, model=ModelOptions(tripod="nonlinear")), 1e-3
    )
    z = ds.states.values[:, 24:27]
    _, h = jacobian_and_height(thesis.element_positions(), thesis.tip_length, z)
    np.testing.assert_allclose(ds.tip_height_m.values[:, 0], h, rtol=1e-12, atol=1e-18)


def test_preload_stage_rests_then_is_driven(thesis):
    ds = simulate(
        Problem(
            parameters=thesis,
            drive=EllipticalDrive((60, 60, 60), amplitude=0.0),
            model=ModelOptions(normal_contact="preload"),
        ),
        2e-3,
    )
    fz = ds.contact_force_N.values.sum(axis=1)
    load = thesis.stage_mass * thesis.gravity + thesis.preload
    np.testing.assert_allclose(fz, load, rtol=1e-9)  # it starts and stays at rest
    moving = simulate(
        Problem(
            parameters=thesis,
            drive=EllipticalDrive((60, 60, 60)),
            model=ModelOptions(normal_contact="preload"),
        ),
        3e-3,
    )
    f = final(moving)
    assert abs(math.degrees(math.atan2(f["y_m"], f["x_m"])) - 60.0) < 1e-6
    e = energy(moving)
    assert abs(e["unexplained_residual_J"]) < 1e-7 * e["input_work_J"]


@pytest.mark.parametrize("law", ["stick-slip", "lugre"])
def test_below_breakaway_the_stage_stays_put(thesis, law):
    """Tips pressed (DC), a constant load far inside the friction cone: no sliding."""
    drive = DCDrive((0, 0, 0), press_voltage=100.0, lateral_amplitude=0.0)
    opts = SolverOptions(sample_interval=1e-3)
    ds = simulate(
        Problem(
            parameters=thesis,
            drive=drive,
            model=ModelOptions(friction=law, external_load=(5.0, 0.0, 0.0)),
            solver=opts,
        ),
        0.02,
    )
    x = ds.x_m.values
    fz = ds.contact_force_N.values[-1, 0]
    assert 5.0 < 0.2 * 3 * fz  # well below break-away
    # elastic (and pre-sliding) deflection only: it stops, well under a micrometre
    assert abs(x[-1]) < 1e-6
    assert abs(x[-1] - x[-3]) < 0.05 * abs(x[-1]) + 1e-12


def test_the_thesis_law_cannot_hold_a_load(thesis):
    # With no stick state the same load makes the stage slide (here the regularized
    # thesis law, the integrable limit of mu Fz dv/|dv|): creep at v_reg F / sqrt(...)
    drive = DCDrive((0, 0, 0), press_voltage=100.0, lateral_amplitude=0.0)
    ds = simulate(
        Problem(
            parameters=thesis,
            drive=drive,
            model=ModelOptions(friction="regularized", external_load=(5.0, 0.0, 0.0)),
            solver=SolverOptions(sample_interval=1e-3),
        ),
        0.01,
    )
    v = np.diff(ds.x_m.values)[-3:] / 1e-3
    assert np.all(v > 0)


def test_a_stuck_tip_never_holds_beyond_its_cone():
    """Tips pressed by a DC drive stick under 95 % of mu_s times their normal force; a
    load of 105 % of it breaks them away.  The first two tips to leave the cone shift their
    share onto the third, whose margin jumps below zero without crossing it: it must slip
    too (it cannot hold 47 N with a cone of 31.5 N).  All three then slide at the closed
    form's speed, where bearing and viscous friction take what kinetic friction leaves:
    v = (F - mu_k sum Fz) / (bs + N Rv)."""
    from frictionstage import Stepper

    pb = Problem.from_preset("thesis").with_values({"model.friction": "stick-slip"})
    dc = DCDrive((0.0, 0.0, 0.0), press_voltage=150.0, lateral_amplitude=0.0)
    law = pb.model.law(pb.parameters)

    def stepper(load, start=None):
        q = pb.replace(drive=dc, model=pb.model.replace(external_load=(-load, 0.0, 0.0)))
        if start is None:
            return Stepper(q)
        return Stepper(q, initial_state=start.state, initial_mode=start.contact, t0=start.time)

    plant = stepper(1.0)
    plant.advance(5e-3)
    fz = float(np.sum(plant.contact_forces))
    hold = law.mu_s * fz
    for fraction in (0.5, 0.6, 0.7, 0.8, 0.9, 0.95):  # gentle stairs: it holds each
        plant = stepper(fraction * hold, plant)
        plant.advance(5e-3)
        assert plant.contact.tolist() == [2, 2, 2]
        assert abs(plant.velocity[0]) < 1e-12
    plant = stepper(1.05 * hold, plant)
    plant.advance(5e-3)
    assert plant.contact.tolist() == [1, 1, 1]
    params = pb.parameters
    expected = (1.05 * hold - law.mu_k * fz) / (params.bearing_damping + 3 * law.Rv)
    assert -plant.velocity[0] == pytest.approx(expected, rel=1e-6)


def test_dc_stick_mode_follows_the_tips(thesis):
    """Stick: the stage moves by exactly the tip's (simulated) lateral displacement."""
    drive = DCDrive((0, 0, 0), press_voltage=100.0, lateral_amplitude=20.0, frequency=20.0)
    ds = simulate(
        Problem(
            parameters=thesis,
            drive=drive,
            model=ModelOptions(friction="stick-slip"),
            solver=SolverOptions(sample_interval=1e-3),
        ),
        0.025,
    )
    assert ds.final_contact.values.tolist() == [2, 2, 2]  # sticking
    J = thesis_jacobian(thesis.element_positions(), thesis.tip_length)
    tip = ds.states.values[:, 24:27] @ J[0]
    x = ds.x_m.values
    k = 2  # after the tips have settled into contact
    np.testing.assert_allclose(x[k:] - x[k], tip[k:] - tip[k], atol=1e-11)
    assert np.ptp(x) > 2e-6  # and it does move, by micrometres


def test_lugre_states_reset_each_contact(thesis):
    ds = simulate(
        Problem(parameters=thesis, drive=COMBINED, model=ModelOptions(friction="lugre")), 3e-3
    )
    assert "bristle_x1" in list(ds.state.values)
    assert ds.contact_periods.values.tolist() == [3, 3, 3]


def test_bad_options():
    with pytest.raises(ParameterError, match="friction: unknown law"):
        ModelOptions(friction="sticky")
    with pytest.raises(ParameterError, match="kinematics"):
        ModelOptions(kinematics="approximate")
    with pytest.raises(ParameterError, match="normal_contact"):
        ModelOptions(normal_contact="spring")
    with pytest.raises(ParameterError, match="external_load"):
        ModelOptions(external_load=(1.0, float("nan"), 0.0))


def test_preload_needs_a_load(thesis):
    with pytest.raises(ParameterError, match="preload"):
        simulate(
            Problem(
                parameters=thesis.replace(gravity=0.0, preload=0.0),
                drive=COMBINED,
                model=ModelOptions(normal_contact="preload"),
            ),
            1e-3,
        )


@pytest.mark.parametrize("preset", ["thesis", "realistic"])
@pytest.mark.parametrize(
    "options",
    [
        {"friction": "regularized", "normal_contact": "algebraic"},
        {"friction": "stick-slip", "tripod": "nonlinear"},
        {"friction": "lugre", "kinematics": "exact"},
        {"normal_contact": "preload", "kinematics": "exact"},
    ],
)
def test_options_combine_with_presets(preset, options):
    from frictionstage import StageParameters
    from frictionstage.params import PRESET_DRIVES

    params = StageParameters.preset(preset)
    drive = EllipticalDrive((75, 135, 15), **PRESET_DRIVES[preset])
    ds = simulate(
        Problem(
            parameters=params,
            drive=drive,
            model=ModelOptions(**options),
            solver=SolverOptions(sample_interval=drive.period / 10),
        ),
        5 * drive.period,
    )
    e = energy(ds)
    assert all(np.isfinite(list(final(ds).values())))
    assert sum(ds.contact_periods.values.tolist()) > 0
    assert abs(e["unexplained_residual_J"]) < 1e-6 * e["input_work_J"]
