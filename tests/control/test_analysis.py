"""Tests of frictionstage.control.analysis against thesis section 3.6 and hand derivations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from frictionstage.control import (
    LayoutAnalysis,
    SingularLayoutError,
    allocate_pseudoinverse,
    allocation_matrix,
    analyze_layout,
    format_analysis,
    layout_from_angles,
    state_matrices,
    wrench_map,
)
from frictionstage.params import ParameterError, StageParameters

THESIS = StageParameters.preset("thesis")
# Non-unit mass and inertia, so that a dropped 1/Ms or 1/I shows.
HEAVY = THESIS.replace(
    stage_mass=2.5, stage_inertia=0.02, bearing_damping=40.0, rotational_damping=0.3
)
SAME_POINT = [[0.05, 0.0], [0.05, 0.0], [0.05, 0.0]]


def wrench_by_cross_products(positions, pose, forces):
    """(Fx, Fy, Tz) from equation 71: sum of F_j and of (r_j - r) x F_j, written out."""
    x_s, y_s = pose[0], pose[1]
    fx_total = fy_total = torque = 0.0
    for (a, b), (fx, fy) in zip(positions, forces, strict=True):
        fx_total += fx
        fy_total += fy
        torque += (a - x_s) * fy - (b - y_s) * fx
    return np.array([fx_total, fy_total, torque])


def random_layout(rng):
    return rng.uniform(-0.1, 0.1, size=(3, 2)), (*rng.uniform(-0.05, 0.05, size=2), 0.3)


# ---------------------------------------------------------------------------- matrices
def test_wrench_map_is_equation_75_and_matches_cross_products():
    rng = np.random.default_rng(1)
    for _ in range(10):
        pts, pose = random_layout(rng)
        E = wrench_map(THESIS, pose, pts)
        x_s, y_s = pose[0], pose[1]
        d = [
            -(pts[0, 1] - y_s),
            -(pts[1, 1] - y_s),
            -(pts[2, 1] - y_s),
            pts[0, 0] - x_s,
            pts[1, 0] - x_s,
            pts[2, 0] - x_s,
        ]
        expected = np.array([[1, 1, 1, 0, 0, 0], [0, 0, 0, 1, 1, 1], d], dtype=float)
        np.testing.assert_allclose(E, expected, rtol=0, atol=1e-15)
        forces = rng.normal(size=(3, 2))
        u = np.concatenate([forces[:, 0], forces[:, 1]])
        np.testing.assert_allclose(
            E @ u, wrench_by_cross_products(pts, pose, forces), rtol=0, atol=1e-14
        )


def test_state_matrix_A_is_equation_73():
    A = state_matrices(HEAVY).A
    e1 = -HEAVY.bearing_damping / HEAVY.stage_mass
    e3 = -HEAVY.rotational_damping / HEAVY.stage_inertia
    expected = np.zeros((6, 6))
    expected[0, 1] = expected[2, 3] = expected[4, 5] = 1.0
    expected[1, 1], expected[3, 3], expected[5, 5] = e1, e1, e3
    np.testing.assert_allclose(A, expected, rtol=0, atol=0)


def test_input_matrix_B_has_one_over_mass_and_inertia():
    pose = (0.01, -0.02, 0.0)
    A, B, E, G = state_matrices(HEAVY, pose)
    forces = np.array([[0.3, -0.1], [0.2, 0.5], [-0.4, 0.1]])
    u = np.concatenate([forces[:, 0], forces[:, 1]])
    fx, fy, tz = wrench_by_cross_products(HEAVY.actuator_positions(), pose, forces)
    # Newton's law (equations 67-69) at zero velocity: accelerations F/Ms and T/I.
    expected = np.array(
        [0.0, fx / HEAVY.stage_mass, 0.0, fy / HEAVY.stage_mass, 0.0, tz / HEAVY.stage_inertia]
    )
    np.testing.assert_allclose(B @ u, expected, rtol=1e-12, atol=1e-15)


def test_BG_is_thesis_equation_79_up_to_mass_and_inertia():
    # Equation 79: B G = [e_2, e_4, e_6] (ones) under the thesis's unit-mass B (eq. 74).
    thesis_BG = np.zeros((6, 3))
    thesis_BG[1, 0] = thesis_BG[3, 1] = thesis_BG[5, 2] = 1.0
    rng = np.random.default_rng(2)
    for pts, pose in [(None, (0.0, 0.0, 0.0)), (None, (0.02, 0.01, 0.1)), random_layout(rng)]:
        _, B, E, G = state_matrices(HEAVY, pose, pts)
        thesis_B = np.zeros((6, 6))
        thesis_B[[1, 3, 5]] = E  # equation 74: the nonzero rows are E's rows
        np.testing.assert_allclose(thesis_B @ G, thesis_BG, atol=1e-12)
        scaling = np.array([1 / HEAVY.stage_mass, 1 / HEAVY.stage_mass, 1 / HEAVY.stage_inertia])
        np.testing.assert_allclose(B @ G, thesis_BG * scaling, atol=1e-11)


# ---------------------------------------------------------------------------- allocation G
def test_EG_is_identity_for_thesis_layout_and_random_layouts():
    rng = np.random.default_rng(3)
    cases = [(None, (0.0, 0.0, 0.0)), (None, (0.03, -0.01, 1.0))]
    cases += [random_layout(rng) for _ in range(20)]
    for pts, pose in cases:
        E = wrench_map(THESIS, pose, pts)
        G = allocation_matrix(THESIS, pose, pts)
        np.testing.assert_allclose(E @ G, np.eye(3), atol=1e-12)
        # G = E^T (E E^T)^-1 (equation 77), formed independently.
        np.testing.assert_allclose(G, E.T @ np.linalg.inv(E @ E.T), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(state_matrices(THESIS, pose, pts).G, G, atol=1e-10)


def test_thesis_layout_has_rank_3_and_is_regular():
    result = analyze_layout(THESIS)
    assert isinstance(result, LayoutAnalysis)
    assert result.rank == 3
    assert not result.singular and not result.near_singular and result.regular
    assert result.decoupled
    np.testing.assert_allclose(result.allocation_check, np.eye(3), atol=1e-12)
    # E E^T = diag(3, 3, 3 ra^2) for three actuators evenly on a circle about the origin
    # (sum_j a_j = sum_j b_j = 0, sum_j a_j^2 + b_j^2 = 3 ra^2), so the SI singular values are
    # sqrt(3), sqrt(3), ra sqrt(3) and the condition number is 1 / ra.
    ra = THESIS.actuator_radius
    assert result.condition_number_si == pytest.approx(1.0 / ra)


def test_layout_from_angles_reproduces_the_parameters_layout():
    pts = layout_from_angles(THESIS.actuator_radius, THESIS.actuator_angles_deg)
    np.testing.assert_allclose(pts, THESIS.actuator_positions(), atol=1e-15)
    np.testing.assert_allclose(
        layout_from_angles(2.0, [90, 180, 0]), [[0, 2], [-2, 0], [2, 0]], atol=1e-15
    )
    with pytest.raises(ParameterError, match="radius"):
        layout_from_angles(-1.0, [0, 1, 2])
    with pytest.raises(ParameterError, match="angles_deg"):
        layout_from_angles(1.0, [])
    with pytest.raises(ParameterError, match="radius"):
        layout_from_angles([1.0, 2.0], [0, 1, 2])  # two radii for three actuators
    with pytest.raises(ParameterError, match="angles_deg"):
        layout_from_angles(1.0, [0, np.nan, 2])


# ---------------------------------------------------------------------------- singular layouts
@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (0.05, 0.0, 0.0), (-0.2, 0.3, 1.0)])
def test_all_actuators_at_one_point_is_refused(pose):
    with pytest.raises(SingularLayoutError) as info:
        allocation_matrix(THESIS, pose, SAME_POINT)
    message = str(info.value)
    assert "singular" in message and "one point" in message
    assert "(0.05, 0)" in message  # names the layout
    assert "rank 2" in message
    assert isinstance(info.value, ParameterError)
    with pytest.raises(SingularLayoutError):
        allocate_pseudoinverse([1.0, 0.0, 0.0], THESIS, pose, SAME_POINT)
    result = analyze_layout(THESIS, pose, SAME_POINT)  # analysis reports, does not raise
    assert result.singular and result.rank == 2 and not result.decoupled
    assert result.condition_number == np.inf
    assert "one point" in result.message
    assert not np.allclose(result.allocation_check, np.eye(3), atol=1e-3)


def test_layout_from_equal_angles_is_singular():
    pts = layout_from_angles(0.08, [30.0, 30.0, 30.0])
    assert analyze_layout(THESIS, positions=pts).singular
    assert analyze_layout(THESIS, positions=layout_from_angles(0.0, [0, 120, 240])).singular


def test_collinear_actuators_are_not_singular():
    # Actuators on the x axis: d1 = d2 = d3 (same y) but d4, d5, d6 differ.  A y force at
    # x = a_j gives torque (a_j - x_s) fy_j, so opposite y forces at two different points
    # make a pure torque: E keeps rank 3 even though the actuators lie on one line.
    pts = [[-0.05, 0.0], [0.01, 0.0], [0.08, 0.0]]
    result = analyze_layout(THESIS, (0.0, 0.0, 0.0), pts)
    assert result.rank == 3 and not result.singular and not result.near_singular
    forces = allocate_pseudoinverse([0.0, 0.0, 0.01], THESIS, positions=pts)
    np.testing.assert_allclose(
        wrench_by_cross_products(pts, (0, 0), forces), [0, 0, 0.01], atol=1e-14
    )
    # The same on the y axis, at an offset pose.
    assert analyze_layout(THESIS, (0.02, 0.01, 0.0), [[0, -0.1], [0, 0.0], [0, 0.04]]).rank == 3


def test_near_singular_layout_is_flagged():
    # Three actuators within 1e-9 m of one point: E is rank 3 in exact arithmetic, but a
    # torque of 1 N m needs forces of order 1 / 1e-9 N.
    pts = [[0.05, 0.0], [0.05 + 1e-9, 0.0], [0.05, 1e-9]]
    result = analyze_layout(THESIS, positions=pts)
    assert result.rank == 3 and not result.singular
    assert result.near_singular and not result.regular
    assert result.condition_number > 1e6
    assert "near-singular" in result.message
    allocation_matrix(THESIS, positions=pts)  # still computed: not exactly singular
    # A threshold chosen by the caller flags a moderately clustered layout.
    clustered = [[0.05, 0.0], [0.0501, 0.0], [0.05, 0.0001]]
    assert not analyze_layout(THESIS, positions=clustered).near_singular
    assert analyze_layout(THESIS, positions=clustered, near_singular_threshold=100).near_singular


# ---------------------------------------------------------------------------- rank tests
@pytest.mark.parametrize(
    "params",
    [
        THESIS,
        HEAVY,
        THESIS.replace(bearing_damping=0.0, rotational_damping=0.0),
        THESIS.replace(bearing_damping=1e8),
    ],
    ids=["thesis", "heavy", "undamped", "stiff-damping"],
)
def test_subsystem_ranks_by_ctrb_obsv_and_pbh_agree(params):
    result = analyze_layout(params, (0.01, 0.02, 0.0))
    masses = (params.stage_mass, params.stage_mass, params.stage_inertia)
    dampings = (params.bearing_damping, params.bearing_damping, params.rotational_damping)
    for sub, m, b in zip(result.subsystems, masses, dampings, strict=True):
        e = -b / m
        np.testing.assert_allclose(sub.A, [[0, 1], [0, e]], rtol=1e-12)
        np.testing.assert_allclose(sub.B, [[0], [1 / m]], rtol=1e-9, atol=1e-12)
        # Hand-derived [B, AB] and [C; CA] of a damped double integrator.
        np.testing.assert_allclose(
            sub.controllability.matrix, [[0, 1 / m], [1 / m, e / m]], rtol=1e-9, atol=1e-12
        )
        np.testing.assert_allclose(sub.observability_position.matrix, [[1, 0], [0, 1]])
        np.testing.assert_allclose(sub.observability_velocity.matrix, [[0, 1], [0, e]])
        for test, rank in [
            (sub.controllability, 2),
            (sub.observability_position, 2),
            (sub.observability_velocity, 1),
        ]:
            assert test.rank == rank
            assert test.agree
            assert test.pbh_full == (rank == 2)
    assert result.full_controllability.rank == 6 and result.full_controllability.agree
    assert result.linearised_controllability.rank == 6


def test_velocity_output_leaves_position_unobservable():
    # The thesis says each subsystem is observable with position *or* velocity output.  With
    # C = [0 1], the initial state [1, 0] (a position offset at rest) gives y(t) = 0 for all t,
    # so it cannot be told from [0, 0]: position is not observable.
    result = analyze_layout(THESIS)
    for sub in result.subsystems:
        velocity = sub.observability_velocity
        assert not velocity.full and not velocity.pbh_full
        assert velocity.deficient_modes == pytest.approx([0.0])
        C = np.array([[0.0, 1.0]])
        for t in (1e-5, 1e-3, 1.0):
            assert abs((C @ expm(sub.A * t) @ [1.0, 0.0])[0]) < 1e-12
        assert sub.observability_position.full
    assert "NOT observable" in format_analysis(result)


def test_singular_layout_loses_controllability_of_the_six_state_pair():
    # At the common point the torque row of B(X) is zero: theta (2 states) gets no input.
    at_point = analyze_layout(THESIS, (0.05, 0.0, 0.0), SAME_POINT)
    assert at_point.full_controllability.rank == 4 and at_point.full_controllability.agree
    assert not at_point.subsystems[2].controllability.full
    # Elsewhere B(X) has rank 2, while lambda = 0 has three independent eigenvectors (the
    # positions), so PBH at lambda = 0 caps the rank at 5.
    away = analyze_layout(THESIS, (0.0, 0.0, 0.0), SAME_POINT)
    assert away.full_controllability.rank == 5 and away.full_controllability.agree
    assert away.full_controllability.deficient_modes == pytest.approx([0.0])


# ---------------------------------------------------------------------------- report, inputs
def test_format_analysis_reports_the_findings():
    text = format_analysis(analyze_layout(THESIS))
    for phrase in (
        "rank 3/3",
        "E G - I3",
        "x:",
        "y:",
        "theta:",
        "velocity output",
        "drops Ms",
        "6-state",
    ):
        assert phrase in text
    singular = format_analysis(analyze_layout(THESIS, positions=SAME_POINT))
    assert "SINGULAR" in singular and "one point" in singular
    with pytest.raises(ParameterError, match="result"):
        format_analysis("not an analysis")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"positions": [[0, 0, 0], [1, 1, 1]]}, "positions"),
        ({"positions": [0.0, 1.0]}, "positions"),
        ({"positions": [[0, 0], [1, np.nan], [0, 1]]}, "positions"),
        ({"pose": (0.0, np.inf, 0.0)}, "pose"),
        ({"pose": (0.0,)}, "pose"),
        ({"near_singular_threshold": 0.5}, "near_singular_threshold"),
    ],
)
def test_bad_inputs_are_named(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        analyze_layout(THESIS, **kwargs)


def test_bad_params_type_is_named():
    with pytest.raises(ParameterError, match="params"):
        state_matrices({"stage_mass": 1.0})  # type: ignore[arg-type]


def test_the_former_analysis_module_warns_and_points_to_the_new_one():
    import frictionstage.control.analysis as old
    from frictionstage.control import wrenchmap

    with pytest.warns(DeprecationWarning, match="frictionstage.control.wrenchmap"):
        moved = old.wrench_map
    assert moved is wrenchmap.wrench_map
    with pytest.raises(AttributeError, match="no_such_name"):
        old.no_such_name  # noqa: B018
