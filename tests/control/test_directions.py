"""Push directions for a wrench at fixed amplitude: the null, Newton's solve, the boundary."""

import math

import numpy as np
import pytest

from frictionstage import StageParameters
from frictionstage.control.directions import DirectionAllocator

LAYOUTS = {
    "thesis": (0.0, 120.0, 240.0),
    "skewed": (0.0, 100.0, 230.0),
    "four": (0.0, 90.0, 180.0, 270.0),
    "six": (0.0, 60.0, 120.0, 180.0, 240.0, 300.0),
}


def _allocator(angles):
    p = StageParameters.preset("thesis").replace(actuator_angles_deg=angles)
    return DirectionAllocator(p.actuator_positions(), float(np.mean(p.radii)))


def _reference_wrench(alloc, phi, strengths, centre):
    """The wrench written out from its definition (force, torque about the centre / rho)."""
    f = np.zeros(2)
    t = 0.0
    for (px, py), p, a in zip(alloc.positions, phi, strengths, strict=True):
        u = a * np.array([math.cos(p), math.sin(p)])
        f += u
        t += (px - centre[0]) * u[1] - (py - centre[1]) * u[0]
    return np.array([f[0], f[1], t / alloc.rho])


@pytest.mark.parametrize("name", list(LAYOUTS))
@pytest.mark.parametrize("centre", [(0.0, 0.0), (0.3, -0.2)])
def test_null_is_balanced_about_any_centre(name, centre):
    alloc = _allocator(LAYOUTS[name])
    w = _reference_wrench(alloc, alloc.null, [1.0] * alloc.n, centre)
    assert np.max(np.abs(w)) < 1e-12


@pytest.mark.parametrize("name", list(LAYOUTS))
def test_small_wrenches_are_given_exactly(name):
    alloc = _allocator(LAYOUTS[name])
    rng = np.random.default_rng(1)
    phi = None
    for _ in range(20):
        wanted = rng.uniform(-0.3, 0.3, 3)
        centre = tuple(rng.uniform(-0.2, 0.2, 2))
        a = alloc.allocate(wanted, centre, phi)
        phi = a.directions_rad
        assert not a.saturated and a.scale == 1.0
        assert all(s == 1.0 for s in a.strengths)
        got = _reference_wrench(alloc, a.directions_rad, a.strengths, centre)
        assert np.max(np.abs(got - wanted)) < 1e-9


def test_translation_capacity_of_aligned_tips():
    alloc = _allocator(LAYOUTS["thesis"])
    cap, pushes = alloc.capacity((1.0, 1.0, 0.0), (0.0, 0.0))
    assert cap == pytest.approx(3.0, rel=1e-6)
    for ux, uy in pushes:
        assert math.atan2(uy, ux) == pytest.approx(math.pi / 4, abs=1e-6)


@pytest.mark.parametrize("centre", [(0.0, 0.0), (0.25, 0.1)])
def test_capacity_bounds_every_configuration(centre):
    """No set of push vectors (|u_j| <= 1) reaches further along a direction than the
    capacity, and the capacity's own pushes reach it."""
    alloc = _allocator(LAYOUTS["skewed"])
    rng = np.random.default_rng(7)
    for _ in range(6):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        cap, pushes = alloc.capacity(d, centre)
        strengths = [math.hypot(*u) for u in pushes]
        phi = [math.atan2(u[1], u[0]) for u in pushes]
        reached = _reference_wrench(alloc, phi, strengths, centre)
        assert reached @ d == pytest.approx(cap, rel=1e-5)
        # a wrench beyond the boundary along d is out of reach: its support bound
        for _ in range(300):
            ang = rng.uniform(-np.pi, np.pi, alloc.n)
            mag = rng.uniform(0.0, 1.0, alloc.n)
            w = _reference_wrench(alloc, ang, mag, centre)
            off_axis = w - (w @ d) * d
            if np.linalg.norm(off_axis) < 1e-2 * np.linalg.norm(w):
                assert w @ d <= cap * (1 + 1e-6)


def test_beyond_reach_is_scaled_down_along_its_direction():
    alloc = _allocator(LAYOUTS["thesis"])
    wanted = np.array([140.0, 70.0, 87.0])
    a = alloc.allocate(wanted, (0.0, 0.0), min_strength=0.1)
    assert a.saturated and 0 < a.scale < 1
    got = _reference_wrench(alloc, a.directions_rad, a.strengths, (0.0, 0.0))
    np.testing.assert_allclose(got, a.wrench, atol=1e-9)
    # parallel to what was wanted (a straight path in pose space)
    cos = got @ wanted / (np.linalg.norm(got) * np.linalg.norm(wanted))
    assert cos > 1 - 1e-6


def test_far_from_the_actuators_a_sideways_push_needs_a_counter_torque():
    """With the stage's centre 0.42 m away, a force across the line to the actuators turns
    the stage unless the tips also make a couple: the capacity for it is much smaller."""
    alloc = _allocator(LAYOUTS["thesis"])
    along, _ = alloc.capacity((1.0, 1.0, 0.0), (0.3, 0.3))
    across, _ = alloc.capacity((1.0, -1.0, 0.0), (0.3, 0.3))
    assert along == pytest.approx(3.0, rel=1e-6)
    assert across < 0.3 * along
