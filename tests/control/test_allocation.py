"""Tests of frictionstage.control.allocation and frictionlimited: pseudo-inverse and friction-cone
allocation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import null_space
from scipy.optimize import minimize_scalar

from frictionstage.control import (
    SingularLayoutError,
    allocate_friction_limited,
    allocate_pseudoinverse,
    stack_forces,
    unstack_forces,
)
from frictionstage.params import ParameterError, StageParameters

THESIS = StageParameters.preset("thesis")
MU = THESIS.friction_coefficient


def wrench_map_by_hand(positions, pose):
    """Equation 75 written out in the test, independently of the package."""
    pts = np.asarray(positions, dtype=float)
    a, b = pts[:, 0], pts[:, 1]
    return np.array(
        [[1, 1, 1, 0, 0, 0], [0, 0, 0, 1, 1, 1], [*(-(b - pose[1])), *(a - pose[0])]], dtype=float
    )


def as_u(forces):
    forces = np.asarray(forces)
    return np.concatenate([forces[:, 0], forces[:, 1]])


def cone_violation(forces, radii):
    return float(np.max(np.hypot(forces[:, 0], forces[:, 1]) - radii))


POSITIONS = THESIS.actuator_positions()
E_THESIS = wrench_map_by_hand(POSITIONS, (0.0, 0.0))


# ---------------------------------------------------------------------------- pseudo-inverse
def test_stack_and_unstack_are_inverse_and_follow_the_thesis_order():
    forces = np.array([[1.0, 4.0], [2.0, 5.0], [3.0, 6.0]])
    np.testing.assert_array_equal(stack_forces(forces), [1, 2, 3, 4, 5, 6])  # fx1..3, fy1..3
    np.testing.assert_array_equal(unstack_forces(stack_forces(forces)), forces)


def test_pseudoinverse_reproduces_the_wrench_with_minimum_norm():
    rng = np.random.default_rng(10)
    for _ in range(10):
        pts = rng.uniform(-0.1, 0.1, size=(3, 2))
        pose = (*rng.uniform(-0.03, 0.03, size=2), 0.0)
        w = rng.normal(size=3) * [1.0, 1.0, 0.05]
        forces = allocate_pseudoinverse(w, THESIS, pose, pts)
        assert forces.shape == (3, 2)
        E = wrench_map_by_hand(pts, pose)
        u = as_u(forces)
        np.testing.assert_allclose(E @ u, w, atol=1e-12)
        # Minimum norm: u is orthogonal to the null space of E, as numpy's lstsq solution is.
        assert np.max(np.abs(null_space(E).T @ u)) < 1e-12
        np.testing.assert_allclose(u, np.linalg.lstsq(E, w, rcond=None)[0], atol=1e-10)


def test_pseudoinverse_pure_force_splits_equally_on_the_thesis_layout():
    # Symmetric layout: each actuator takes a third of Fx, and equal x forces make no torque.
    forces = allocate_pseudoinverse([3.0, 0.0, 0.0], THESIS)
    np.testing.assert_allclose(forces, [[1.0, 0.0]] * 3, atol=1e-14)


# ---------------------------------------------------------------------------- friction cones
def test_inactive_cones_give_the_minimum_norm_solution():
    w = np.array([0.6, -0.3, 0.01])
    fz = np.array([10.0, 12.0, 8.0])
    result = allocate_friction_limited(w, fz, THESIS)
    assert result.feasible and result.iterations == 0 and result.active_cones == ()
    np.testing.assert_allclose(as_u(result.forces), np.linalg.pinv(E_THESIS) @ w, atol=1e-12)
    np.testing.assert_allclose(result.residual, 0.0, atol=1e-12)
    np.testing.assert_allclose(result.cone_radii, MU * fz)


def test_feasible_requests_are_reproduced_inside_the_cones():
    # Wrenches built from forces strictly inside random cones are feasible by construction;
    # scaling them up pushes the minimum-norm solution out of some cones.
    rng = np.random.default_rng(11)
    n_active_seen = 0
    for _ in range(12):
        fz = rng.uniform(0.5, 20.0, size=3)
        radii = MU * fz
        angle = rng.uniform(0, 2 * np.pi, size=3)
        magnitude = radii * rng.uniform(0.0, 0.999, size=3)
        inside = np.column_stack([magnitude * np.cos(angle), magnitude * np.sin(angle)])
        w = E_THESIS @ as_u(inside)
        result = allocate_friction_limited(w, fz, THESIS)
        assert result.feasible, result.message
        np.testing.assert_allclose(E_THESIS @ as_u(result.forces), w, rtol=0, atol=1e-9)
        assert cone_violation(result.forces, radii) <= 1e-9
        # Optimality: no larger than the feasible forces the wrench was built from.
        assert np.sum(result.forces**2) <= np.sum(inside**2) + 1e-12
        n_active_seen += len(result.active_cones) > 0
    assert n_active_seen > 0  # the cases did exercise the cone-constrained solve


def test_one_active_cone_matches_a_one_dimensional_parametrisation():
    # Actuator 1 has a small normal force, so its cone is active at the optimum.  With F_1 on
    # its circle, F_1 = r1 (cos phi, sin phi), the other two actuators take the minimum-norm
    # solution of the remaining 3 equations in 4 unknowns; minimise the total over phi.
    w = np.array([3.0, 1.0, 0.05])
    fz = np.array([2.0, 10.0, 10.0])
    radii = MU * fz
    result = allocate_friction_limited(w, fz, THESIS)
    assert result.feasible and result.active_cones == (1,)

    E1 = E_THESIS[:, [0, 3]]
    E23 = E_THESIS[:, [1, 2, 4, 5]]
    E23_pinv = np.linalg.pinv(E23)

    def total(phi):
        f1 = radii[0] * np.array([np.cos(phi), np.sin(phi)])
        rest = E23_pinv @ (w - E1 @ f1)
        return radii[0] ** 2 + rest @ rest, f1, rest

    grid = np.linspace(-np.pi, np.pi, 721)
    best = grid[np.argmin([total(p)[0] for p in grid])]
    opt = minimize_scalar(
        lambda p: total(p)[0],
        bounds=(best - 0.01, best + 0.01),
        method="bounded",
        options={"xatol": 1e-12},
    )
    value, f1, rest = total(opt.x)
    expected = np.array([f1, [rest[0], rest[2]], [rest[1], rest[3]]])
    assert cone_violation(expected[1:], radii[1:]) < 0  # the other cones really are inactive
    np.testing.assert_allclose(result.forces, expected, atol=1e-6)
    assert np.sum(result.forces**2) == pytest.approx(value, rel=1e-9)
    # And the cone-free minimum norm would have violated cone 1.
    free = np.linalg.pinv(E_THESIS) @ w
    assert np.hypot(free[0], free[3]) > radii[0]


def test_kkt_conditions_hold_with_one_active_cone():
    # At the optimum, F_j = E_j^T m for free actuators and (1 + nu) F_a = E_a^T m for the
    # active one (nu >= 0): six linear equations in the four unknowns (m, nu).
    w = np.array([-1.0, 2.5, -0.04])
    fz = np.array([10.0, 10.0, 1.0])
    result = allocate_friction_limited(w, fz, THESIS)
    assert result.feasible and len(result.active_cones) == 1
    active = result.active_cones[0] - 1
    rows, rhs = [], []
    for j in range(3):
        ej = E_THESIS[:, [j, 3 + j]].T  # 2 x 3
        fj = result.forces[j]
        extra = -fj[:, None] if j == active else np.zeros((2, 1))
        rows.append(np.hstack([ej, extra]))
        rhs.append(fj)
    system, target = np.vstack(rows), np.concatenate(rhs)
    solution, *_ = np.linalg.lstsq(system, target, rcond=None)
    assert np.linalg.norm(system @ solution - target) < 1e-6
    assert solution[-1] >= -1e-9


def test_infeasible_force_returns_the_closest_wrench_in_the_right_direction():
    # Each actuator transmits at most mu Fz = 2 N, so Fx <= 6 N; equal x forces on the thesis
    # layout produce no torque, so (6, 0, 0) N is achievable and is the closest to (100, 0, 0).
    fz = np.array([10.0, 10.0, 10.0])
    result = allocate_friction_limited([100.0, 0.0, 0.0], fz, THESIS)
    assert not result.feasible
    assert "infeasible" in result.message and "closest" in result.message
    achieved = result.achieved_wrench
    assert achieved[0] > 0
    assert achieved[0] == pytest.approx(MU * fz.sum(), rel=1e-8)
    assert abs(achieved[1]) < 1e-8 and abs(achieved[2]) < 1e-9
    np.testing.assert_allclose(result.residual, np.array([100.0, 0, 0]) - achieved, atol=1e-12)
    np.testing.assert_allclose(E_THESIS @ as_u(result.forces), achieved, atol=1e-12)
    assert cone_violation(result.forces, MU * fz) <= 1e-9


def test_infeasible_torque_returns_the_largest_torque():
    # |Tz| <= sum_j |r_j| |F_j| = 3 * ra * mu Fz, reached with forces tangent to the circle.
    fz = np.array([10.0, 10.0, 10.0])
    result = allocate_friction_limited([0.0, 0.0, -5.0], fz, THESIS)
    assert not result.feasible
    bound = 3 * THESIS.actuator_radius * MU * 10.0
    assert result.achieved_wrench[2] == pytest.approx(-bound, rel=1e-7)
    np.testing.assert_allclose(result.achieved_wrench[:2], 0.0, atol=1e-7)
    assert cone_violation(result.forces, MU * fz) <= 1e-9


def test_no_contact_gives_no_force_and_infeasible():
    result = allocate_friction_limited([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], THESIS)
    assert not result.feasible
    np.testing.assert_array_equal(result.forces, 0.0)
    np.testing.assert_array_equal(result.residual, [1.0, 0.0, 0.0])
    zero = allocate_friction_limited([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], THESIS)
    assert zero.feasible
    # mu overrides the parameters' friction coefficient.
    assert not allocate_friction_limited([1.0, 0, 0], [10.0] * 3, THESIS, mu=0.0).feasible


def test_one_actuator_in_contact_is_handled():
    # Only actuator 3 touches: it can make any (fx, fy) within its cone, with the torque that
    # goes with it, so a request equal to such a wrench is feasible.
    fz = np.array([0.0, 0.0, 10.0])
    f3 = np.array([0.5, -0.7])
    forces = np.zeros((3, 2))
    forces[2] = f3
    w = E_THESIS @ as_u(forces)
    result = allocate_friction_limited(w, fz, THESIS)
    assert result.feasible, result.message
    np.testing.assert_allclose(result.forces, forces, atol=1e-9)


def test_singular_layout_is_refused():
    with pytest.raises(SingularLayoutError):
        allocate_friction_limited(
            [1.0, 0, 0], [10.0] * 3, THESIS, positions=[[0.05, 0.0], [0.05, 0.0], [0.05, 0.0]]
        )


@pytest.mark.parametrize(
    ("wrench", "normal_forces", "kwargs", "name"),
    [
        ([np.nan, 0, 0], [1, 1, 1], {}, "wrench"),
        ([1, 0], [1, 1, 1], {}, "wrench"),
        ([1, 0, 0], [1, -1, 1], {}, "normal_forces"),
        ([1, 0, 0], [1, 1], {}, "normal_forces"),
        ([1, 0, 0], [1, np.inf, 1], {}, "normal_forces"),
        ([1, 0, 0], [1, 1, 1], {"mu": -0.1}, "mu"),
        ([1, 0, 0], [1, 1, 1], {"mu": np.nan}, "mu"),
        ([1, 0, 0], [1, 1, 1], {"positions": [[0, 0, 1]]}, "positions"),
        ([1, 0, 0], [1, 1], {"positions": [[0, 0], [1, 0], [0, 1]]}, "normal_forces"),
    ],
)
def test_bad_inputs_are_named(wrench, normal_forces, kwargs, name):
    with pytest.raises(ParameterError, match=name):
        allocate_friction_limited(wrench, normal_forces, THESIS, **kwargs)


def test_pseudoinverse_rejects_a_bad_wrench():
    with pytest.raises(ParameterError, match="wrench"):
        allocate_pseudoinverse([1.0, "x", 0.0], THESIS)
