"""The drive kernels' sine and cosine (:func:`frictionstage.drivebase.sin_cos`) against
libm, identities and the elliptical drive's closed form."""

import math

import numpy as np
import pytest
from numba import njit

from frictionstage.drivebase import SIN_COS_FAST_LIMIT, sin_cos

#: 2 units of 2**-53 (half an ulp of 1): the bound the docstring states.
BOUND = 2.0 * 2.0**-53


@njit
def _both(x, s, c):
    for i in range(x.shape[0]):
        s[i], c[i] = sin_cos(x[i])


def _eval(x):
    x = np.asarray(x, dtype=float)
    s = np.empty_like(x)
    c = np.empty_like(x)
    _both(x, s, c)
    return s, c


@pytest.mark.parametrize(
    "lo, hi",
    [
        (0.0, 1.0),
        (-4.0, 4.0),
        (0.0, 100.0),
        (0.0, 6.3e4),
        (-SIN_COS_FAST_LIMIT, SIN_COS_FAST_LIMIT),
    ],
)
def test_within_the_bound_of_libm(lo, hi):
    x = np.random.default_rng(7).uniform(lo, hi, 400_000)
    s, c = _eval(x)
    assert np.abs(s - np.sin(x)).max() <= BOUND
    assert np.abs(c - np.cos(x)).max() <= BOUND


def test_near_the_multiples_of_a_quarter_turn():
    """Where the reduction cancels most (x close to k pi/2) and at the quadrant switches."""
    k = np.arange(-200_000, 200_000, 37, dtype=float)
    x = np.concatenate([k * (math.pi / 2) + d for d in (-1e-9, 0.0, 1e-9, math.pi / 4)])
    x = x[np.abs(x) < SIN_COS_FAST_LIMIT]
    s, c = _eval(x)
    assert np.abs(s - np.sin(x)).max() <= BOUND
    assert np.abs(c - np.cos(x)).max() <= BOUND


def test_identities():
    x = np.random.default_rng(8).uniform(-1e5, 1e5, 200_000)
    s, c = _eval(x)
    sn, cn = _eval(-x)
    # odd and even (to the rounding of the reduction of -x)
    assert np.abs(sn + s).max() <= BOUND
    assert np.abs(cn - c).max() <= BOUND
    assert np.abs(s * s + c * c - 1.0).max() <= 4 * 2.0**-53
    assert np.abs(s).max() <= 1.0 and np.abs(c).max() <= 1.0


def test_small_arguments_are_exact_to_the_last_bit():
    x = np.array([1e-300, 1e-20, -1e-12, 2.0**-30])
    s, c = _eval(x)
    np.testing.assert_array_equal(s, x)
    np.testing.assert_array_equal(c, 1.0)
    s0, c0 = _eval([0.0, -0.0])
    assert math.copysign(1.0, s0[0]) == 1.0 and math.copysign(1.0, s0[1]) == -1.0
    np.testing.assert_array_equal(c0, 1.0)


def test_beyond_the_limit_and_non_finite_are_libm():
    x = np.array([SIN_COS_FAST_LIMIT, -2e6, 1e12, 3.3e300])
    s, c = _eval(x)
    np.testing.assert_array_equal(s, np.sin(x))
    np.testing.assert_array_equal(c, np.cos(x))
    s, c = _eval([math.nan, math.inf, -math.inf])
    assert np.isnan(s).all() and np.isnan(c).all()


def test_the_elliptical_drive_is_its_closed_form(thesis):
    """The compiled kernel's voltages over a long run's phases: equations 80-82 with
    NumPy's sine, to the bound times the amplitude."""
    from frictionstage import EllipticalDrive
    from frictionstage.drive import evaluate_kernel

    drive = EllipticalDrive((75.0, 135.0, 15.0))
    comp = drive.compiled(thesis)
    c = drive.coefficients(thesis)
    scale = np.abs(c.sin_amplitude).max() + np.abs(c.cos_amplitude).max()
    for tn in np.random.default_rng(9).uniform(0.0, 20.0, 50):
        got = evaluate_kernel(comp.kernel, comp.data, tn, 3)
        expect = drive.voltages(thesis, np.array([tn]))[0]
        assert np.abs(got - expect).max() <= 4 * BOUND * scale
