"""Accuracy of G and of the allocations at high condition numbers, N actuators, far poses.

The references are computed in 50-digit arithmetic (mpmath) from the same floating-point
inputs, so they are exact to far below the tolerances checked here.
"""

from __future__ import annotations

import warnings

import mpmath
import numpy as np
import pytest

from frictionstage.control import (
    IllConditionedLayoutError,
    SingularLayoutError,
    allocate_friction_limited,
    allocate_pseudoinverse,
    allocation_matrix,
    analyze_layout,
    format_analysis,
    layout_from_angles,
    stack_forces,
    unstack_forces,
    wrench_map,
)
from frictionstage.params import ParameterError, StageParameters

THESIS = StageParameters.preset("thesis")
RHO = float(np.sqrt(THESIS.stage_inertia / THESIS.stage_mass))
WEIGHT = np.array([1.0, 1.0, 1.0 / RHO])
mpmath.mp.dps = 50


def E_by_hand(pts, pose):
    pts = np.asarray(pts, dtype=float)
    return np.array(
        [
            [1.0] * len(pts) + [0.0] * len(pts),
            [0.0] * len(pts) + [1.0] * len(pts),
            [*(-(pts[:, 1] - pose[0 + 1])), *(pts[:, 0] - pose[0])],
        ]
    )


def exact_E(pts, pose):
    """E in 50 digits from the float inputs (the subtractions done exactly)."""
    rows = [[], [], []]
    n = len(pts)
    for j in range(n):
        rows[0].append(mpmath.mpf(1))
        rows[1].append(mpmath.mpf(0))
        rows[2].append(-(mpmath.mpf(pts[j][1]) - mpmath.mpf(pose[1])))
    for j in range(n):
        rows[0].append(mpmath.mpf(0))
        rows[1].append(mpmath.mpf(1))
        rows[2].append(mpmath.mpf(pts[j][0]) - mpmath.mpf(pose[0]))
    return mpmath.matrix(rows)


def exact_pinv(pts, pose):
    E = exact_E(pts, pose)
    return E.T * mpmath.inverse(E * E.T)


def column_errors(G, G_exact):
    """Error of each column relative to that column's norm."""
    out = []
    for col in range(3):
        exact = np.array([float(G_exact[i, col]) for i in range(G.shape[0])])
        diff = [mpmath.mpf(G[i, col]) - G_exact[i, col] for i in range(G.shape[0])]
        out.append(float(mpmath.norm(mpmath.matrix(diff))) / float(np.linalg.norm(exact)))
    return np.array(out)


def exact_relative_residual(pts, pose, u, w):
    """|W (E u - w)| / |W w| in 50 digits: the true error of floating-point forces."""
    E = exact_E(pts, pose)
    r = E * mpmath.matrix([mpmath.mpf(x) for x in u]) - mpmath.matrix([mpmath.mpf(x) for x in w])
    rw = [r[0], r[1], r[2] / mpmath.mpf(RHO)]
    return float(mpmath.norm(mpmath.matrix(rw))) / float(np.linalg.norm(WEIGHT * w))


def clustered(delta, centre=(0.05, -0.02), n=3):
    """n actuators within delta of a point: condition number about rho / delta."""
    angles = np.arange(n) * 360.0 / n + 10.0
    return np.asarray(centre) + layout_from_angles(delta, angles)


# ---------------------------------------------------------------------------- G
def test_G_is_the_pseudo_inverse_for_random_layouts_of_3_to_6_actuators():
    rng = np.random.default_rng(20)
    for n in (3, 4, 5, 6):
        for _ in range(5):
            pts = rng.uniform(-0.1, 0.1, size=(n, 2))
            pose = (*rng.uniform(-0.05, 0.05, size=2), 0.0)
            G = allocation_matrix(THESIS, pose, pts)
            assert G.shape == (2 * n, 3)
            np.testing.assert_allclose(G, np.linalg.pinv(E_by_hand(pts, pose)), atol=1e-12)


@pytest.mark.parametrize("delta", [1e-3, 1e-6, 1e-8, 1e-10, 1e-12])
def test_G_stays_accurate_for_clustered_layouts(delta):
    pts = clustered(delta)
    pose = (0.01, 0.003, 0.0)
    cond = analyze_layout(THESIS, pose, pts).condition_number
    assert cond > 0.5 * RHO / delta  # really ill-conditioned
    G = allocation_matrix(THESIS, pose, pts)
    errors = column_errors(G, exact_pinv(pts, pose))
    assert np.all(errors < 1e-13), (cond, errors)


def test_the_old_normal_equations_formula_fails_where_the_new_one_holds():
    # The formula G = solve(E E^T, E)^T squares the condition number: at delta = 1e-8
    # (condition number ~1e7) it loses most digits; the test above would catch it.
    pts = clustered(1e-8)
    pose = (0.01, 0.003, 0.0)
    E = wrench_map(THESIS, pose, pts)
    old = np.linalg.solve(E @ E.T, E).T
    exact = exact_pinv(pts, pose)
    assert np.max(column_errors(old, exact)) > 1e-6
    assert np.max(column_errors(allocation_matrix(THESIS, pose, pts), exact)) < 1e-13


@pytest.mark.parametrize("distance", [1.0, 1e3, 1e6])
def test_G_stays_accurate_at_far_poses(distance):
    pts = THESIS.actuator_positions()
    pose = (distance, -0.3 * distance, 0.0)
    G = allocation_matrix(THESIS, pose, pts)
    errors = column_errors(G, exact_pinv(pts, pose))
    assert np.all(errors < 1e-12), errors


def test_singular_values_closed_form_against_50_digit_svd():
    rng = np.random.default_rng(21)
    cases = [(clustered(1e-7, n=4), (0.02, 0.01, 0.0)), (THESIS.actuator_positions(), (1e6, 0, 0))]
    cases += [(rng.uniform(-0.1, 0.1, size=(5, 2)), (0.03, -0.02, 0.0))]
    for pts, pose in cases:
        result = analyze_layout(THESIS, pose, pts)
        W = mpmath.diag([1, 1, 1 / mpmath.mpf(RHO)])
        exact = sorted(float(s) for s in mpmath.svd_r(W * exact_E(pts, pose), compute_uv=False))
        np.testing.assert_allclose(result.singular_values[::-1], exact, rtol=1e-10)


# ---------------------------------------------------------------------------- residual check
@pytest.mark.parametrize("delta", [1e-4, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-13])
def test_ill_conditioned_allocations_never_claim_a_wrong_wrench(delta):
    # Every outcome is allowed except "feasible" with a wrench that is not reproduced.
    pts = clustered(delta)
    rng = np.random.default_rng(int(-np.log10(delta)))
    tol = 1e-9
    outcomes = []
    for _ in range(6):
        w = rng.normal(size=3) * [1.0, 1.0, 0.05]
        for fz in ([1e12] * 3, [5.0, 1e12, 1e12]):  # fast path, and a cone that binds
            try:
                r = allocate_friction_limited(w, fz, THESIS, (0.01, 0.0, 0.0), pts, tol=tol)
            except SingularLayoutError as exc:
                assert "singular" in str(exc) or "ill-conditioned" in str(exc)
                outcomes.append("raised")
                continue
            if r.feasible:
                u = stack_forces(r.forces)
                assert exact_relative_residual(pts, (0.01, 0.0), u, w) <= 2 * tol, r.message
                outcomes.append("feasible")
            else:
                assert "ill-conditioned" in r.message or "infeasible" in r.message
                outcomes.append("infeasible")
        try:
            u = stack_forces(allocate_pseudoinverse(w, THESIS, (0.01, 0.0, 0.0), pts, tol=tol))
        except IllConditionedLayoutError:
            continue
        assert exact_relative_residual(pts, (0.01, 0.0), u, w) <= 2 * tol
    if delta >= 1e-7:  # moderate condition numbers (< 1e6) are solved, not refused
        assert "feasible" in outcomes
    if delta <= 1e-10:  # forces of ~1/delta cannot cancel to 1e-9 in floats: always flagged
        assert "feasible" not in outcomes


def test_the_issue_case_is_flagged_or_right():
    # The issue's report: condition number 1.2e8, feasible=True with a 13% wrench error.
    pts = clustered(RHO / 1.2e8)
    w = np.array([0.3, -0.2, 0.01])
    r = allocate_friction_limited(w, [1e12] * 3, THESIS, positions=pts)
    assert analyze_layout(THESIS, positions=pts).condition_number > 1e8
    if r.feasible:
        assert exact_relative_residual(pts, (0, 0), stack_forces(r.forces), w) <= 2e-9
    else:
        assert "ill-conditioned" in r.message


def test_extreme_conditioning_is_refused_by_the_pseudo_inverse():
    pts = clustered(1e-13)
    with pytest.raises(IllConditionedLayoutError, match="ill-conditioned.*condition number"):
        allocate_pseudoinverse([0.1, 0.2, 0.01], THESIS, positions=pts)
    # A looser tolerance is the caller's choice.
    allocate_pseudoinverse([0.1, 0.2, 0.01], THESIS, positions=clustered(1e-8), tol=1e-5)


def test_far_pose_allocation_is_checked():
    pts = THESIS.actuator_positions()
    pose = (1e6, 0.0, 0.0)
    # A force along x through the far centre of mass needs no torque about the actuators:
    # well-posed, reproduced exactly.
    r = allocate_friction_limited([1.0, 0.0, 0.0], [10.0] * 3, THESIS, pose)
    assert r.feasible
    assert exact_relative_residual(pts, pose, stack_forces(r.forces), [1.0, 0.0, 0.0]) < 1e-9
    # A force along y with zero torque about a point 1000 km away: a torque of 1e6 N m about
    # the actuators, far beyond the cones: infeasible, never "feasible".
    r = allocate_friction_limited([0.0, 1.0, 0.0], [10.0] * 3, THESIS, pose)
    assert not r.feasible


# ---------------------------------------------------------------------------- solvers agree
def _random_case(rng, n):
    pts = rng.uniform(-0.1, 0.1, size=(n, 2))
    fz = rng.uniform(0.5, 20.0, size=n)
    radii = THESIS.friction_coefficient * fz
    angle = rng.uniform(0, 2 * np.pi, size=n)
    forces = (radii * rng.uniform(0.0, 1.0, size=n))[:, None] * np.column_stack(
        [np.cos(angle), np.sin(angle)]
    )
    pose = (*rng.uniform(-0.02, 0.02, size=2), 0.0)
    w = E_by_hand(pts, pose) @ stack_forces(forces) * rng.choice([0.7, 1.0, 1.5, 3.0])
    return pts, fz, pose, w


def test_clarabel_and_slsqp_agree_on_random_cases():
    rng = np.random.default_rng(22)
    n_solved = n_infeasible = 0
    for i in range(36):
        pts, fz, pose, w = _random_case(rng, 3 + i % 4)
        a = allocate_friction_limited(w, fz, THESIS, pose, pts, method="clarabel")
        b = allocate_friction_limited(w, fz, THESIS, pose, pts, method="slsqp")
        assert a.feasible == b.feasible, (a.message, b.message)
        radii = THESIS.friction_coefficient * fz
        for r in (a, b):
            assert np.all(np.hypot(*r.forces.T) <= radii + 1e-9 * max(radii.max(), 1))
        if a.feasible:
            # The minimum-norm solution is unique.
            np.testing.assert_allclose(a.forces, b.forces, atol=1e-8)
            np.testing.assert_allclose(a.achieved_wrench, w, atol=1e-9)
            n_solved += a.solver == "clarabel"
        else:
            # The closest wrench is unique (its forces need not be).
            np.testing.assert_allclose(a.achieved_wrench, b.achieved_wrench, atol=1e-7)
            n_infeasible += 1
    assert n_solved > 5 and n_infeasible > 5  # both kinds of case were exercised


# ---------------------------------------------------------------------------- far pose
@pytest.mark.parametrize("x", [1e6, 1e50, 1e99])
def test_far_pose_diagnosis_is_right_and_warning_free(x):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = analyze_layout(THESIS, (x, 0.0, 0.0))
        text = format_analysis(result)
    assert result.rank == 3 and not result.singular
    assert result.near_singular  # the condition number at this pose is huge ...
    assert result.layout_condition_number < 2  # ... but the layout itself is fine
    assert "one point" not in text and "this pose, not a layout fault" in text
    assert result.full_controllability.rank == 6 and result.full_controllability.agree
    assert result.pose_distance == pytest.approx(x)


def test_absurd_pose_is_refused_with_one_line():
    with pytest.raises(ParameterError, match="pose: .* within 1e\\+100 m"):
        analyze_layout(THESIS, (1e300, 0.0, 0.0))


# ---------------------------------------------------------------------------- N actuators
@pytest.mark.parametrize("n", [4, 5])
def test_layouts_of_n_actuators(n):
    pts = layout_from_angles(0.06, np.arange(n) * 360.0 / n + 7.0)
    result = analyze_layout(THESIS, (0.01, -0.02, 0.0), pts)
    assert result.n_actuators == n and result.rank == 3 and result.regular
    assert result.wrench_map.shape == (3, 2 * n) and result.allocation.shape == (2 * n, 3)
    assert result.input_matrix.shape == (6, 2 * n)
    np.testing.assert_allclose(result.allocation_check, np.eye(3), atol=1e-12)
    assert result.full_controllability.rank == 6
    assert all(s.controllability.full for s in result.subsystems)
    text = format_analysis(result)
    assert f"{n} actuators" in text and f"fy{n}" in text
    # Evenly spread on a circle about the origin: E E^T = diag(n, n, n r^2) at pose 0.
    E = wrench_map(THESIS, (0, 0, 0), pts)
    np.testing.assert_allclose(E @ E.T, np.diag([n, n, n * 0.06**2]), atol=1e-14)
    # Forces: minimum norm, the wrench reproduced, friction respected.
    fz = np.array([0.2] + [5.0] * (n - 1))  # actuator 1 can hardly push
    r = allocate_friction_limited([0.5, -0.2, 0.05], fz, THESIS, positions=pts)
    assert r.forces.shape == (n, 2) and r.cone_radii.shape == (n,)
    assert r.feasible and r.active_cones == (1,), r.message
    assert np.hypot(*r.forces[0]) == pytest.approx(0.2 * THESIS.friction_coefficient)
    np.testing.assert_allclose(E @ stack_forces(r.forces), [0.5, -0.2, 0.05], atol=1e-12)
    np.testing.assert_array_equal(unstack_forces(stack_forces(r.forces)), r.forces)


def test_per_actuator_radii_and_singular_n_layouts():
    pts = layout_from_angles([0.05, 0.07, 0.09, 0.11], [0, 90, 180, 270])
    np.testing.assert_allclose(pts, [[0.05, 0], [0, 0.07], [-0.09, 0], [0, -0.11]], atol=1e-16)
    same = [[0.02, 0.01]] * 4
    result = analyze_layout(THESIS, positions=same)
    assert result.singular and "all 4 actuators stand at one point" in result.message
    with pytest.raises(SingularLayoutError, match="all 4 actuators"):
        allocation_matrix(THESIS, positions=same)
    # Four collinear actuators are regular.
    assert analyze_layout(THESIS, positions=[[x, 0.0] for x in (-0.1, 0, 0.05, 0.1)]).rank == 3
    with pytest.raises(ParameterError, match="normal_forces"):
        allocate_friction_limited([1, 0, 0], [1.0] * 3, THESIS, positions=pts)
