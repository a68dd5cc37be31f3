"""Snapshots belong to their stepper, a failed call leaves the stepper as it was, and the
cost guards refuse absurd calls up front, naming what makes them absurd."""

import numpy as np
import pytest

from frictionstage import EllipticalDrive, ParameterError, Problem, Stepper, simulate
from frictionstage.drive import DCDrive
from frictionstage.stepping import SimulationError, estimate_cost

COMBINED = (75.0, 135.0, 15.0)


@pytest.fixture
def problem(thesis):
    return Problem(parameters=thesis, drive=EllipticalDrive(COMBINED))


def twin_after(problem, seconds):
    st = Stepper(problem)
    st.advance(seconds)
    return st


def test_a_snapshot_of_another_stage_is_refused_and_changes_nothing(problem):
    other = Stepper(problem.with_values({"parameters.gap": 2e-6}))
    other.advance(1e-3)
    foreign = other.snapshot()
    st = twin_after(problem, 1.3e-3)
    before, t = st.full_state, st.time
    with pytest.raises(ParameterError, match=r"snapshot: .*another problem \(its parameters"):
        st.restore(foreign)
    np.testing.assert_array_equal(st.full_state, before)
    assert st.time == t
    st.advance(1e-3)
    reference = twin_after(problem, 1.3e-3)
    reference.advance(1e-3)
    np.testing.assert_array_equal(st.full_state, reference.full_state)


def test_a_snapshot_of_another_law_and_drive_is_refused_and_changes_nothing(problem):
    lugre = problem.replace(
        model=problem.model.replace(friction="lugre"), drive=DCDrive((0.0, 120.0, 240.0))
    )
    other = Stepper(lugre)
    other.advance(1e-3)
    foreign = other.snapshot()
    st = twin_after(problem, 1e-3)
    before = st.full_state
    with pytest.raises(ParameterError, match=r"snapshot: .*another problem.*model.*layout"):
        st.restore(foreign)
    np.testing.assert_array_equal(st.full_state, before)
    assert st.drive.directions_deg == COMBINED
    st.advance(1e-3)  # goes on as if nothing happened (before, it stalled)
    reference = twin_after(problem, 1e-3)
    reference.advance(1e-3)
    np.testing.assert_array_equal(st.full_state, reference.full_state)


def test_a_snapshot_restores_into_a_stepper_of_an_equal_problem(problem):
    st = twin_after(problem, 1.3e-3)
    snap = st.snapshot()
    st.advance(1e-3)
    again = Stepper(Problem.from_toml_string(problem.to_toml_string()))
    again.restore(snap)
    again.advance(1e-3)
    np.testing.assert_array_equal(again.full_state, st.full_state)


def test_not_a_snapshot_is_refused(problem):
    st = Stepper(problem)
    with pytest.raises(ParameterError, match="snapshot: expected a Snapshot, got dict"):
        st.restore({})


def test_a_failed_advance_leaves_the_stepper_as_it_was(problem):
    st = Stepper(problem.replace(solver=problem.solver.replace(max_steps=40)))
    st.advance(1e-4)
    before, t, stats = st.full_state, st.time, st.statistics
    with pytest.raises(SimulationError, match="integration stopped"):
        st.advance_cycles(5)
    np.testing.assert_array_equal(st.full_state, before)
    assert st.time == t
    assert st.statistics == stats


def test_a_step_cap_that_makes_a_call_absurd_is_blamed_not_the_friction_law(problem):
    capped = problem.replace(solver=problem.solver.replace(max_step_fraction=1e-9))
    cost = estimate_cost(capped, 1e-3)
    assert cost.steps >= 1e-3 / (1e-9 * capped.period)  # no step is longer than the cap
    assert "max_step_fraction" in cost.message
    assert "friction" not in cost.message
    st = Stepper(capped)
    with pytest.raises(ParameterError, match="max_step_fraction") as info:
        st.advance_cycles(1)
    assert "friction" not in str(info.value)
    with pytest.raises(ParameterError, match="max_step_fraction"):
        simulate(capped, 1e-3)


def test_simulate_refuses_absurd_sample_counts_before_it_runs(problem):
    tiny = problem.replace(solver=problem.solver.replace(sample_interval=1e-15))
    with pytest.raises(ParameterError, match=r"solver.sample_interval: .* samples"):
        simulate(tiny, 1e-3)
    many = problem.replace(solver=problem.solver.replace(sample_interval=1e-10))
    with pytest.raises(ParameterError, match=r"GB kept in memory"):
        simulate(many, 1e-2)


def test_steps_held_short_by_the_cap_are_blamed_on_the_cap(problem):
    """A cap far below the model's time scales makes the steps collapse as a friction
    law's sliding mode would; the diagnosis names the setting, not the law."""
    capped = problem.replace(solver=problem.solver.replace(max_step_fraction=1e-6))
    st = Stepper(capped)
    before = st.full_state
    with pytest.raises(SimulationError, match="solver.max_step_fraction = 1e-06") as info:
        st.advance_cycles(1)
    assert "friction law" not in str(info.value)
    np.testing.assert_array_equal(st.full_state, before)
