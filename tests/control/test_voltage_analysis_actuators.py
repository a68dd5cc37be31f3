"""The voltage-input analysis on stages of four and five actuators (symmetric layouts).

Expected values come from the model's equations (d77.m generalised to N actuators), from
counts that the physics fixes (the 4 N invariants, the wrench of one or more point forces),
from independent full-model runs and from the symmetry of a layout under a rotation by
360/N deg, not from the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from frictionstage import EllipticalDrive, Problem, SolverOptions, StageParameters, simulate
from frictionstage.control import (
    analyze_operating_point,
    analyze_voltages,
    cycle_map,
    default_voltage_drive,
    format_voltage_analysis,
    linearise_voltages,
    voltage_inputs,
)
from frictionstage.kinematics import thesis_jacobian
from frictionstage.params import ParameterError

THESIS = StageParameters.preset("thesis")
COUNTS = (4, 5)


def symmetric_stage(n: int) -> StageParameters:
    """The thesis's stage with ``n`` actuators evenly spaced on its actuator circle."""
    return THESIS.replace(actuator_angles_deg=tuple(360.0 * k / n for k in range(n)))


def offsets(n: int) -> dict[str, int]:
    """Offsets of the state groups of d77.m for ``n`` actuators, written out from its
    layout (stage velocity, Fcz, element v, Fcm, z, pose)."""
    return {"vel": 0, "fcz": 3, "v": 3 + n, "fcm": 3 + 4 * n, "z": 3 + 7 * n, "pose": 3 + 10 * n}


def pose_step(stage: StageParameters, drive: EllipticalDrive) -> np.ndarray:
    """Pose change over one period from rest, by a plain full-model run."""
    problem = Problem(parameters=stage, drive=drive, solver=SolverOptions(rtol=1e-11))
    pose = offsets(stage.n_actuators)["pose"]
    return simulate(problem, drive.period).final_state.values[pose : pose + 3]


def rotated(drive: EllipticalDrive, n: int) -> EllipticalDrive:
    """The drive turned with the layout by 360/n deg: actuator j+1 gets actuator j's
    direction plus 360/n deg (and its amplitude)."""
    step = 360.0 / n
    dirs = [0.0] * n
    amps = [0.0] * n
    for j in range(n):
        dirs[(j + 1) % n] = (drive.directions_deg[j] + step) % 360.0
        amps[(j + 1) % n] = drive.amplitudes[j]
    return EllipticalDrive(tuple(dirs), amplitude=tuple(amps))


def turn(n: int) -> np.ndarray:
    """The rotation by 360/n deg of a pose change ``(dx, dy, r_a dtheta)``."""
    a = 2 * math.pi / n
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0, 0, 1]])


@pytest.fixture(scope="module", params=COUNTS, ids=lambda n: f"{n} actuators")
def n(request):
    return request.param


@pytest.fixture(scope="module")
def study(n):
    return analyze_voltages(symmetric_stage(n), cycle_maps=False)


@pytest.fixture(scope="module")
def maps(n):
    stage = symmetric_stage(n)
    drive = default_voltage_drive(stage)
    return {
        "drive": drive,
        "directions": cycle_map(stage, drive, "directions-amplitudes"),
        "voltages": cycle_map(stage, drive, "voltage-amplitudes"),
        "rotated": cycle_map(stage, rotated(drive, n), "directions-amplitudes"),
    }


# ---------------------------------------------------------------------------- linearisation
def test_free_flight_linearisation_follows_the_model_equations(n):
    stage = symmetric_stage(n)
    drive = default_voltage_drive(stage)
    order = 6 + 10 * n
    lin = linearise_voltages(stage, drive, 0.0, np.zeros(order), (0,) * n)
    A, B = lin.A, lin.B
    assert A.shape == (order, order) and B.shape == (order, 3 * n)
    o = offsets(n)
    ma, cm, ba = stage.element_mass, stage.element_compliance, stage.element_damping
    # d77.m: Fcm' = v / Cm, z' = v, and in free flight ma v' = -Fcm - ba v + N e.
    for e in range(3 * n):
        assert A[o["fcm"] + e, o["v"] + e] == pytest.approx(1 / cm, rel=1e-7)
        assert A[o["z"] + e, o["v"] + e] == pytest.approx(1.0, rel=1e-7)
        assert A[o["v"] + e, o["fcm"] + e] == pytest.approx(-1 / ma, rel=1e-7)
        assert A[o["v"] + e, o["v"] + e] == pytest.approx(-ba / ma, rel=1e-7)
        assert B[o["v"] + e, e] == pytest.approx(stage.transformer_modulus / ma, rel=1e-9)
    for k in range(3):
        assert A[o["pose"] + k, o["vel"] + k] == pytest.approx(1.0, rel=1e-7)
    assert np.all(A[0:3, 3 : o["pose"]] == 0.0)  # no contact: the stage feels no actuator
    assert lin.input_discrepancy < 1e-8


def test_in_contact_the_normal_force_follows_its_own_tip_only(n):
    stage = symmetric_stage(n)
    drive = default_voltage_drive(stage)
    o = offsets(n)
    jac = thesis_jacobian(stage.element_positions(), stage.tip_length)
    state = np.zeros(6 + 10 * n)
    for j in range(n):  # every tip sliding sideways at 0.1 m/s, pressed with 50 N
        state[o["v"] + 3 * j : o["v"] + 3 * j + 3] = np.linalg.solve(jac, [0.1, 0.0, 0.0])
        state[o["fcz"] + j] = 50.0
    lin = linearise_voltages(stage, drive, 0.0, state, (1,) * n)
    np.testing.assert_allclose(lin.slip_speed, 0.1, rtol=1e-12)
    # Fcz_j' = kz za_j' = kz J3 . v_j: the elements of actuator j and nothing else.
    for j in range(n):
        row = lin.A[o["fcz"] + j]
        own = slice(o["v"] + 3 * j, o["v"] + 3 * j + 3)
        np.testing.assert_allclose(row[own], stage.contact_stiffness * jac[2], rtol=1e-6)
        rest = np.delete(row, np.arange(own.start, own.stop))
        assert np.all(rest == 0.0)
    assert lin.finite_difference_discrepancy < 1e-6


def test_a_stage_and_a_drive_of_different_sizes_are_refused():
    stage = symmetric_stage(4)
    with pytest.raises(ParameterError, match="drive: is for 3 actuators, the stage has 4"):
        linearise_voltages(stage, EllipticalDrive((0.0, 0.0, 0.0)), 0.0, np.zeros(46), (0,) * 4)
    with pytest.raises(ParameterError, match="state: expected 46"):
        linearise_voltages(stage, default_voltage_drive(stage), 0.0, np.zeros(36), (0,) * 4)
    with pytest.raises(ParameterError, match="mode: expected 4"):
        linearise_voltages(stage, default_voltage_drive(stage), 0.0, np.zeros(46), (0,) * 3)


# ---------------------------------------------------------------------------- ranks
def test_free_flight_ranks(study, n):
    free = study.operating_points[0]
    assert free.label.startswith("free flight")
    # Each element (v, Fcm, z) has the invariant Fcm - z/Cm: two controllable states each.
    assert free.controllable_dimension == 2 * 3 * n
    assert free.pose.rank == 0 and free.velocity.rank == 0
    assert free.observable_with_pose == 6  # the stage's own states only


def test_all_tips_in_contact_ranks(study, n):
    words = {4: "four", 5: "five"}
    full = study.operating_points[1]
    assert full.linearisation.mode == (1,) * n
    assert full.label.startswith(f"all {words[n]} tips")
    order = 6 + 10 * n
    assert full.order == order
    # The 4 N invariants (Fcm - z/Cm per element, Fcz - kz za per tip) hold and are the
    # only uncontrollable directions, by the Krylov basis and by PBH alike.
    assert full.known_conserved == 4 * n
    assert full.controllable_dimension == order - 4 * n
    assert full.pbh_uncontrollable == 4 * n
    # Several contact points make any planar wrench: every pose direction, directly.
    assert full.pose.rank == 3 and full.pose.instantaneous_rank == 3
    assert full.pose.relative_degree == 2  # e -> element velocity -> stage velocity -> pose
    assert full.observable_with_pose <= order - 3 * n  # the elongations z are invisible


def test_subsets_of_tips(study, n):
    subsets = [p for p in study.operating_points if 0 < sum(p.linearisation.mode) < n]
    assert subsets  # the staggered drive lifts some tips while others touch
    for p in subsets:
        on = sum(p.linearisation.mode)
        # A single point force makes a wrench (F, r x F): two independent components.
        assert p.pose.instantaneous_rank == (2 if on == 1 else 3), p.label
        assert p.controllable_dimension == p.order - p.pbh_uncontrollable, p.label


def test_report_counts_the_states_of_the_model(study, n):
    text = format_voltage_analysis(study)
    order = 6 + 10 * n
    assert f"{order - 4 * n} of {order} states controllable" in text
    assert f"inputs the {3 * n} element voltages" in text


# ---------------------------------------------------------------------------- per-cycle map
def test_cycle_map_column_against_independent_runs(maps, n):
    stage = symmetric_stage(n)
    drive = maps["drive"]
    result = maps["directions"]
    assert result.jacobian.shape == (3, 2 * n) and result.rank == 3
    assert result.finite_difference_discrepancy < 1e-3
    base = pose_step(stage, drive)
    np.testing.assert_allclose(result.nominal_step, base, rtol=1e-6, atol=1e-15)
    # Actuator 2's amplitude raised by 1 V, against the column d step / d A_2 [per V].
    amps = list(drive.amplitudes)
    amps[1] += 1.0
    bumped = pose_step(stage, EllipticalDrive(drive.directions_deg, amplitude=tuple(amps)))
    column = result.jacobian[:, n + 1]
    np.testing.assert_allclose(column, bumped - base, rtol=2e-2, atol=2e-2 * np.abs(column).max())


def test_amplitude_columns_are_the_sums_of_their_element_columns(maps, n):
    # The elliptical voltages are linear in A_j with no offset: a relative change of A_j is
    # the same relative change of actuator j's three element voltages (chain rule).
    directions, voltages = maps["directions"], maps["voltages"]
    assert voltages.inputs == voltage_inputs(n) and voltages.rank == 3
    per_actuator = voltages.scaled_jacobian.reshape(3, n, 3).sum(axis=2)
    scale = np.abs(directions.scaled_jacobian).max()
    np.testing.assert_allclose(
        directions.scaled_jacobian[:, n:], per_actuator, rtol=0, atol=1e-2 * scale
    )


def test_rotating_the_layout_rotates_the_map(maps, n):
    # Turning the drive with the layout by 360/n deg turns the translation by as much and
    # keeps the rotation; the Jacobian's columns move one actuator on.
    result, turned = maps["directions"], maps["rotated"]
    R = turn(n)
    radius = np.array([1.0, 1.0, THESIS.actuator_radius])
    np.testing.assert_allclose(
        turned.nominal_step * radius,
        R @ (result.nominal_step * radius),
        rtol=0,
        atol=1e-8 * np.abs(result.nominal_step * radius).max(),
    )
    expected = np.empty_like(result.scaled_jacobian)
    for j in range(n):
        expected[:, (j + 1) % n] = R @ result.scaled_jacobian[:, j]
        expected[:, n + (j + 1) % n] = R @ result.scaled_jacobian[:, n + j]
    scale = np.abs(result.scaled_jacobian).max()
    # The runs are the same up to rounding, and so are their finite-difference errors.
    np.testing.assert_allclose(turned.scaled_jacobian, expected, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(turned.singular_values, result.singular_values, rtol=1e-6)


def test_operating_point_order_follows_the_linearisation():
    stage = symmetric_stage(5)
    lin = linearise_voltages(stage, default_voltage_drive(stage), 0.0, np.zeros(56), (0,) * 5)
    result = analyze_operating_point(lin)
    assert result.order == 56 and result.controllable_dimension == 30
