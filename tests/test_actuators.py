"""Any number of actuators, 3 to 6, anywhere on the stage: symmetry, closed forms, energy."""

import math

import numpy as np
import pytest

from frictionstage import (
    EllipticalDrive,
    ParameterError,
    Problem,
    StageParameters,
    energy_balance_of,
    simulate,
)
from frictionstage.simulate import final_pose


def _four(thesis):
    return thesis.replace(actuator_angles_deg=(0, 90, 180, 270))


def test_four_actuators_all_pushing_x_translate_only(thesis):
    params = _four(thesis)
    ds = simulate(Problem(parameters=params, drive=EllipticalDrive((0, 0, 0, 0))), 3e-3)
    f = final_pose(ds)
    assert f["x_m"] > 1e-6
    # the layout is symmetric about the x axis: y and theta stay at rounding level
    assert abs(f["y_m"]) < 1e-12 * f["x_m"]
    assert params.actuator_radius * abs(f["theta_rad"]) < 1e-12 * f["x_m"]
    assert ds.contact_periods.values.tolist() == [3, 3, 3, 3]


def test_four_actuators_tangential_rotate_only(thesis):
    params = _four(thesis)
    tangential = tuple((a + 90.0) % 360 for a in params.actuator_angles_deg)
    ds = simulate(Problem(parameters=params, drive=EllipticalDrive(tangential)), 3e-3)
    f = final_pose(ds)
    assert f["theta_rad"] > 1e-5
    scale = params.actuator_radius * f["theta_rad"]
    assert math.hypot(f["x_m"], f["y_m"]) < 1e-12 * scale


def test_four_equal_actuators_push_like_three_of_them(thesis):
    """All tips push the same way with the same contact history, so each contributes the
    same force: four actuators move the stage as three would if the stage were 3/4 as
    heavy and its bearings 3/4 as stiff (x scales with N / (bearing), not exactly, but the
    per-actuator force history is identical: compare the contact forces)."""
    three = simulate(Problem(parameters=thesis, drive=EllipticalDrive((0, 0, 0))), 2e-3)
    four = simulate(Problem(parameters=_four(thesis), drive=EllipticalDrive((0, 0, 0, 0))), 2e-3)
    # the vertical subsystem of each tip does not depend on the stage: same normal forces
    np.testing.assert_allclose(
        four.contact_force_N.values[:, 0], three.contact_force_N.values[:, 0], rtol=1e-6,
        atol=1e-6 * three.contact_force_N.values[:, 0].max(),
    )  # fmt: skip
    assert float(four.x_m[-1]) > float(three.x_m[-1])  # more push, same bearings


@pytest.mark.slow  # compiles the 5-actuator general core
def test_five_irregular_actuators_close_the_energy_balance(thesis):
    params = thesis.replace(
        actuator_angles_deg=(5, 80, 150, 230, 300), actuator_radii=(0.07, 0.09, 0.08, 0.085, 0.06)
    )
    drive = EllipticalDrive((10, 200, 45, 300, 120), amplitude=(150, 140, 130, 150, 145))
    ds = simulate(Problem(parameters=params, drive=drive), 3e-3)
    periods = ds.contact_periods.values
    assert periods.shape == (5,) and np.all(periods >= 2)
    e = energy_balance_of(ds)
    assert e.input_work_J > 1.0
    assert abs(e.unexplained_residual_J) < 1e-6 * e.input_work_J
    # and with the exact kinematics the balance closes with no lever-arm term at all
    ex = simulate(Problem(parameters=params, drive=drive).with_values(
        {"model.kinematics": "exact"}), 3e-3)  # fmt: skip
    ee = energy_balance_of(ex)
    assert ee.lever_arm_mismatch_J == 0.0
    assert abs(ee.balance_residual_J) < 1e-6 * ee.input_work_J


def test_mirror_symmetry_of_a_six_actuator_stage(thesis):
    """Mirror the layout and the directions about the x axis: y and theta change sign."""
    angles = (0, 50, 130, 180, 230, 310)
    dirs = (20, 100, 170, 250, 300, 10)
    params = thesis.replace(actuator_angles_deg=angles)
    mirrored = thesis.replace(actuator_angles_deg=tuple((-a) % 360 for a in angles))
    opts = {"solver.rtol": 1e-11}
    a = final_pose(simulate(Problem(parameters=params, drive=EllipticalDrive(dirs)).with_values(
        opts), 3e-3))  # fmt: skip
    # the tripods are symmetric about their own x axis only if the element layout is: use
    # elements at 0/120/240, which a mirror about x maps to 0/240/120 (the same set)
    b = final_pose(simulate(Problem(
        parameters=mirrored, drive=EllipticalDrive(tuple((-d) % 360 for d in dirs))
    ).with_values(opts), 3e-3))  # fmt: skip
    scale = math.hypot(a["x_m"], a["y_m"])
    assert b["x_m"] == pytest.approx(a["x_m"], abs=1e-8 * scale)
    assert b["y_m"] == pytest.approx(-a["y_m"], abs=1e-8 * scale)
    assert b["theta_rad"] == pytest.approx(-a["theta_rad"], abs=1e-8 * scale / 0.08)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"actuator_angles_deg": (0, 180)}, "actuator_angles_deg: must be 3 to 6"),
        ({"actuator_angles_deg": tuple(range(0, 360, 50))}, "actuator_angles_deg"),
        ({"actuator_angles_deg": (0, 90, 90, 270)}, "stand at the same place"),
        ({"actuator_angles_deg": (0, 120, 240), "actuator_radii": (0.1, 0.1)}, "actuator_radii"),
        ({"actuator_radii": (0.1, -0.1, 0.1)}, "actuator_radii: must be positive"),
    ],
)
def test_bad_layouts_are_named(changes, match):
    with pytest.raises(ParameterError, match=match):
        StageParameters(**changes)


def test_drive_must_match_the_actuators(thesis):
    with pytest.raises(ParameterError, match="the drive is for 3 actuators, the stage has 4"):
        Problem(parameters=_four(thesis), drive=EllipticalDrive((0, 0, 0)))
