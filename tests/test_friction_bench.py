"""Tests of frictionstage.friction_bench: a contact's cone and slip margins, the creep of the
regularized law, and the 1-DOF benches against hand solutions.

Expected values come from the equations written out in the comments, not from the code under
test.
"""

import math

import numpy as np
import pytest

from frictionstage.friction import (
    LuGreFriction,
    RegularizedFriction,
    StickSlipFriction,
    ThesisFriction,
)
from frictionstage.friction_bench import (
    applied_force_bench,
    cone_margin,
    creep_velocity,
    in_cone,
    mass_spring_bench,
    presliding_bench,
    slip_margin,
)
from frictionstage.params import ParameterError


@pytest.mark.parametrize("rv", [0.0, 0.3])
def test_regularized_creep_by_integration(rv):
    # A unit mass loaded by F = 0.5 N on a contact with mu Fz = 1 N: it cannot stick.
    law = RegularizedFriction(mu=0.2, Rv=rv, v_reg=1e-6)
    res = applied_force_bench(
        law, lambda t: 0.5, 2e-4, normal_force=5.0, method="Radau", rtol=1e-10, atol=1e-16
    )
    if rv == 0.0:
        # mu Fz v / sqrt(v^2 + v_reg^2) = F  =>  v = v_reg F / sqrt((mu Fz)^2 - F^2)
        expected = 1e-6 * 0.5 / math.sqrt(1.0 - 0.25)
        assert creep_velocity(law, 0.5, 5.0) == pytest.approx(expected, rel=1e-14)
    else:
        expected = creep_velocity(law, 0.5, 5.0)
        v = expected  # the root must satisfy the force balance it solves
        assert 1.0 * v / math.hypot(v, 1e-6) + rv * v == pytest.approx(0.5, rel=1e-12)
    # Friction is on the mass, so the mass creeps towards +x at the creep speed.
    assert res.velocity[-1] == pytest.approx(expected, rel=1e-6)
    assert res.friction_force[-1] == pytest.approx(-0.5, rel=1e-6)


def test_creep_velocity_limits():
    law = RegularizedFriction(mu=0.2, Rv=0.0, v_reg=1e-6)
    assert creep_velocity(law, 1.0, 5.0) == math.inf  # load at the Coulomb limit
    assert creep_velocity(law, 0.0, 5.0) == 0.0
    assert creep_velocity(law, -0.5, 5.0) == creep_velocity(law, 0.5, 5.0)
    with pytest.raises(ParameterError, match="regularized"):
        creep_velocity(ThesisFriction(), 0.5, 5.0)


def test_coulomb_stick_slip_period_matches_hand_solution():
    # mu_k Fz = 1 N, mu_s Fz = 1.5 N, Rv = 0, m = 1 kg, k = 2 N/m, v_p = 0.1 m/s.
    # Slip from rest at spring force Fs: u = F - Fc obeys u'' = -w^2 u, w = sqrt(k/m),
    # u(0) = Fs - Fc, u'(0) = k v_p; it stops when u' = k v_p again, at w t = pi + 2 phi
    # with tan(phi) = k v_p / (w (Fs - Fc)), where F = 2 Fc - Fs. Stick then lasts
    # (Fs - (2 Fc - Fs)) / (k v_p).
    law = StickSlipFriction(mu_k=0.2, mu_s=0.3, Rv=0.0)
    w = math.sqrt(2.0)
    phi = math.atan(0.2 / (w * 0.5))
    period = (math.pi + 2 * phi) / w + (1.5 - 0.5) / 0.2
    res = mass_spring_bench(law, 1.0, 2.0, 0.1, duration=30.0, normal_force=5.0)
    moving = res.velocity > 0
    onsets = res.t[1:][moving[1:] & ~moving[:-1]]
    assert onsets[0] == pytest.approx(1.5 / 0.2, rel=1e-6)
    np.testing.assert_allclose(np.diff(onsets), period, rtol=1e-5)
    stuck = res.velocity == 0
    np.testing.assert_allclose(res.friction_force[stuck], -res.applied_force[stuck])
    assert np.all(np.abs(res.applied_force[stuck]) <= 1.5 * (1 + 1e-9))
    assert res.applied_force[res.t > 8].min() == pytest.approx(1.0 - math.hypot(0.5, 0.2 / w),
                                                               rel=1e-3)  # fmt: skip


def test_stuck_contact_does_not_move_below_the_cone():
    law = StickSlipFriction(mu_k=0.2, mu_s=0.3, Rv=1.0)
    res = presliding_bench(law, 1.4, period=2.0, normal_force=5.0)  # 1.4 N < 1.5 N
    assert np.all(res.position == 0.0) and np.all(res.velocity == 0.0)
    np.testing.assert_allclose(res.friction_force, -res.applied_force)


def test_in_cone_boundary_cases():
    law = StickSlipFriction(mu_k=0.3, mu_s=0.5)
    assert in_cone([1.2, 1.6], 4.0, law)  # |f| = 2 = 0.5 * 4: on the boundary is inside
    assert not in_cone([1.2, 1.6 + 1e-9], 4.0, law)
    assert in_cone([-2.0, 0.0], 4.0, law)
    assert in_cone([0.0, 0.0], 0.0, law)  # no normal force, no load
    assert not in_cone([1e-300, 0.0], 0.0, law)  # no normal force holds nothing
    mask = in_cone(np.array([[0.0, 1.0], [0.0, 3.0], [2.0, 0.0]]), np.array([4.0, 4.0, 3.0]), law)
    np.testing.assert_array_equal(mask, [True, False, False])
    assert cone_margin([0.6, 0.8], 4.0, law) == pytest.approx(1.0)
    assert law.kernels().cone(law.packed(), 0.6, 0.8, 4.0) == pytest.approx(1.0)
    assert law.kernels().slip(law.packed(), 3e-7, 4e-7) == pytest.approx(5e-7 - 1e-7)
    assert slip_margin([3e-7, 4e-7], law) == pytest.approx(5e-7 - 1e-7)
    with pytest.raises(ParameterError, match="cone"):
        in_cone([0.0, 0.0], 1.0, LuGreFriction())


def test_names_moved_to_the_bench_module_warn_and_still_work():
    import frictionstage.friction as friction

    with pytest.warns(DeprecationWarning, match="frictionstage.friction_bench"):
        old = friction.creep_velocity
    assert old is creep_velocity
    with pytest.raises(AttributeError, match="no_such_name"):
        friction.no_such_name  # noqa: B018
