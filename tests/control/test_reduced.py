"""The per-cycle reduced model, identified from the full model, against the full model."""

import math

import numpy as np
import pytest

from frictionstage import Problem, Stepper
from frictionstage.control.reduced import AxisResponse, ReducedModel, identify, predict


@pytest.fixture(scope="module")
def thesis_model():
    return identify(Problem.from_preset("thesis"), cache=False)


def test_thesis_stage_stops_within_the_cycle(thesis_model):
    r = thesis_model
    assert not r.coasts()
    assert r.translation.cycles(1e-3) <= 3
    # one tip's impulse is a third of the steady step with every tip aligned (to 2 %,
    # the large push being slightly less linear than the small pulse)
    assert r.translation.eventual == pytest.approx(r.step_max / 3, rel=0.02)
    assert r.drive_off == "rest"


def test_null_directions_do_not_move_the_full_model(thesis_model):
    p = Problem.from_preset("thesis")
    s = Stepper(p)
    s.set_elliptical(thesis_model.null_deg, 150.0)
    s.advance_cycles(5)
    assert np.max(np.abs(s.pose)) < 1e-18


def test_prediction_error_is_small_and_reported(thesis_model):
    v = thesis_model.validation
    for axis in ("x", "y", "theta"):
        assert v[f"relative_rms_{axis}"] < 0.01
    assert "prediction_error" in thesis_model.describe()


def test_prediction_against_an_independent_run(thesis_model):
    """A run of the full model with a sequence of small wrenches, compared with the reduced
    model's convolution (independent of the validation's own sequence)."""
    r = thesis_model
    p = Problem.from_preset("thesis")
    s = Stepper(p)
    s.set_elliptical(r.null_deg, 150.0)
    s.advance_cycles(3)
    alloc = r.allocator()
    wrenches = np.array([[0.05, 0.0, 0.0], [0.0, -0.08, 0.02], [0.0, 0.0, 0.0], [0.1, 0.1, -0.05]])
    moved = []
    for w in wrenches:
        a = alloc.allocate(w, (0.0, 0.0))
        s.set_elliptical([math.degrees(v) for v in a.directions_rad], 150.0)
        before = s.pose
        s.advance_cycles(1)
        moved.append(s.pose - before)
    pred = predict(r, wrenches)
    scale = np.max(np.abs(moved), axis=0)
    assert np.max(np.abs(pred - np.array(moved)) / scale) < 0.02


def test_coasting_stage_has_the_bearing_time_constant():
    p = Problem.from_preset("thesis").with_values({"parameters.bearing_damping": 100.0})
    r = identify(p, cache=False)
    assert r.coasts()
    free = math.exp(-100.0 * 1e-3 / 1.0)  # exp(-b T / M) with the drive off
    assert r.off_translation.decay == pytest.approx(free, rel=1e-3)
    # with the tips dithering against the stage it stops a little sooner
    assert 0.75 * free < r.translation.decay < free
    assert r.drive_off == "coast"


def test_axis_response_tail_and_eventual():
    resp = AxisResponse((1.0, 0.5), 0.5, 0.25)
    assert resp.tap(2) == 0.25 and resp.tap(3) == 0.125
    assert resp.eventual == pytest.approx(1.5 + 0.25 / 0.5)
    assert resp.cycles(1e-6) > 10


def test_round_trip(thesis_model):
    again = ReducedModel.from_dict(thesis_model.to_dict())
    assert again == thesis_model


def test_a_drive_that_never_reaches_the_gap_is_refused():
    from frictionstage import ParameterError

    with pytest.raises(ParameterError, match="max_amplitude.*threshold"):
        identify(Problem.from_preset("thesis"), amplitude=40.0, cache=False)


@pytest.mark.parametrize("gap, low, high", [(1e-5, 0.95, 0.99), (1e-6, 1.05, 1.11)])
def test_start_gain_is_the_first_cycle_from_rest(gap, low, high):
    """The first cycle from rest (the elements still at rest when the drive comes on) pushes
    less far than the warm taps say at the thesis's 10 um gap and farther at 1 um, for a
    small wrench and a large one alike."""
    p = Problem.from_preset("thesis").with_values({"parameters.gap": gap})
    r = identify(p, cache=False)
    assert low < r.start_gain < high
    assert r.describe()["start_gain"] == r.start_gain
    alloc = r.allocator()
    for size in (0.1, 0.44):
        a = alloc.allocate((0.0, size, 0.0), (0.0, 0.0), None)
        s = Stepper(p.replace(drive=p.drive))
        s.set_elliptical([math.degrees(q) for q in a.directions_rad], r.amplitude)
        s.advance_cycles(1)
        assert s.pose[1] == pytest.approx(
            r.start_gain * r.translation.taps[0] * a.wrench[1], rel=0.01
        )
