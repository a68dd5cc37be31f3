"""The compiled right-hand sides against the plain transcription of d77.m."""

import numpy as np
import pytest

from frictionstage import EllipticalDrive, Problem
from frictionstage.engine.layout import P_J31, StateLayout
from frictionstage.engine.model import rhs_reference
from frictionstage.stepping import Stepper


def _rhs(stepper, t, y, mode):
    out = np.zeros_like(y)
    stepper._core.evaluate_rhs(
        t, y, np.asarray(mode, dtype=np.int64), stepper._P, stepper._FP, stepper._DP, out,
        stepper._ws.rw,
    )  # fmt: skip
    return out


def _scale(n):
    lay = StateLayout(n)
    s = np.empty(lay.n_physical)
    s[0:3] = 1e-3
    s[lay.fcz : lay.fcz + n] = 100.0
    s[lay.element_slice("v")] = 0.1
    s[lay.element_slice("fcm")] = 1e3
    s[lay.element_slice("z")] = 1e-5
    s[lay.x : lay.x + 3] = 1e-5
    return s


@pytest.mark.parametrize("mode", [(0, 0, 0), (1, 1, 1), (1, 0, 1)])
def test_compiled_rhs_matches_plain_transcription(thesis, mode):
    rng = np.random.default_rng(3)
    drive = EllipticalDrive((75, 135, 15))
    stepper = Stepper(Problem(parameters=thesis, drive=drive))
    coeffs = drive.coefficients(thesis)
    lay = stepper.layout
    for _ in range(5):
        y = np.zeros(lay.n_total)
        y[: lay.n_physical] = rng.normal(size=lay.n_physical) * _scale(3)
        t = rng.uniform(0, 3e-3)
        fast = _rhs(stepper, t, y, mode)
        ref = rhs_reference(t, y[: lay.n_physical], thesis, coeffs, np.array(mode))
        np.testing.assert_allclose(
            fast[: lay.n_physical], ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max()
        )


@pytest.mark.slow  # compiles the 4- and 5-actuator general cores
@pytest.mark.parametrize("angles", [(0, 90, 180, 270), (10, 100, 170, 250, 300)])
def test_rhs_for_more_actuators_matches_plain_transcription(thesis, angles):
    """N actuators: the compiled model (fast and general paths) against d77.m generalised."""
    rng = np.random.default_rng(5)
    params = thesis.replace(actuator_angles_deg=angles)
    n = len(angles)
    drive = EllipticalDrive(tuple(rng.uniform(0, 360, n)))
    coeffs = drive.coefficients(params)
    fast = Stepper(Problem(parameters=params, drive=drive))
    # the general right-hand side: the algebraic normal contact equals the Fcz state where
    # Fcz = kz (za - gap), which the states below are made to satisfy
    general = Stepper(
        Problem(parameters=params, drive=drive).with_values({"model.normal_contact": "algebraic"})
    )
    assert fast._config.fast and not general._config.fast
    lay = fast.layout
    j3 = fast._P[P_J31 : P_J31 + 3]
    for _ in range(4):
        mode = rng.integers(0, 2, n)
        y = np.zeros(lay.n_total)
        y[: lay.n_physical] = rng.normal(size=lay.n_physical) * _scale(n)
        for j in range(n):
            za = j3 @ y[lay.element_slice("z", j)]
            y[lay.fcz + j] = params.contact_stiffness * (za - params.gap)
        t = rng.uniform(0, 3e-3)
        ref = rhs_reference(t, y[: lay.n_physical], params, coeffs, mode)
        for stepper in (fast, general):
            got = _rhs(stepper, t, y, mode)[: lay.n_physical]
            np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-12 * np.abs(ref).max())


def test_zero_slip_is_finite(thesis):
    # Tip and stage at the same velocity: the friction direction is 0/0.
    stepper = Stepper(Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))))
    y = np.zeros(stepper.layout.n_total)
    y[3:6] = 50.0
    out = _rhs(stepper, 0.0, y, (1, 1, 1))
    assert np.all(np.isfinite(out))
    assert out[0] == 0.0 and out[1] == 0.0


def test_contact_switch_inside_rhs_matches_mode(thesis):
    coeffs = EllipticalDrive((75, 135, 15)).coefficients(thesis)
    lay = StateLayout(3)
    y = np.zeros(lay.n_physical)
    y[lay.element_slice("z")] = 2 * thesis.gap  # every tip above the gap: in contact
    y[lay.element_slice("v")] = 0.05
    y[lay.fcz : lay.fcz + 3] = 10.0
    np.testing.assert_allclose(
        rhs_reference(1e-4, y, thesis, coeffs, None),
        rhs_reference(1e-4, y, thesis, coeffs, np.ones(3)),
    )
