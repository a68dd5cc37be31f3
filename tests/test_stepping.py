"""The stepping interface: split calls equal one call, drive changes, snapshots."""

import numpy as np
import pytest

from frictionstage import EllipticalDrive, EventKind, ParameterError, Problem, Stepper, simulate
from frictionstage.engine.integrate import LI_FREE_VALID, LI_SCAN_AHEAD, LS_FREE_NEXT
from frictionstage.simulate import final_pose
from frictionstage.stepping import state_scales

COMBINED = (75.0, 135.0, 15.0)


@pytest.fixture
def problem(thesis):
    return Problem(parameters=thesis, drive=EllipticalDrive(COMBINED))


def test_ten_calls_of_1ms_equal_one_call_of_10ms(problem):
    one = Stepper(problem)
    one.advance(10e-3)
    ten = Stepper(problem)
    for _ in range(10):
        ten.advance(1e-3)
    assert ten.time == pytest.approx(one.time, abs=1e-17)  # ten additions round
    # to rounding of each state's own size (its characteristic scale or its value)
    scale = np.maximum(np.abs(one.full_state), state_scales(problem, one.layout))
    np.testing.assert_array_less(np.abs(ten.full_state - one.full_state), 1e-12 * scale)
    np.testing.assert_array_equal(ten.contact_starts, one.contact_starts)


def test_calls_ending_inside_a_contact_phase_change_nothing(problem):
    """Calls that end at odd times (inside contacts, between samples) give the same
    trajectory: the integrator's own steps do not depend on where the calls end."""
    one = Stepper(problem)
    one.advance(3e-3)
    odd = Stepper(problem)
    t = 0.0
    for dt in (0.17e-3, 0.4e-3, 0.0123e-3, 0.9e-3, 0.5e-3, 1.0077e-3):
        odd.advance(dt)
        t += dt
    odd.advance(3e-3 - t)
    np.testing.assert_allclose(odd.pose, one.pose, rtol=1e-11, atol=1e-20)
    np.testing.assert_allclose(odd.velocity, one.velocity, rtol=1e-9, atol=1e-15)


def test_per_cycle_calls_ending_in_free_flight_are_one_call_to_the_bit(problem):
    """The combined drive's cycles end in free flight: thirty calls of a cycle give the
    state, contact modes, events, steps and right-hand sides of one call of thirty cycles,
    bit for bit.  A phase cut by a call's end goes on in the next call from its closed
    form, with the contact start its scan found past the end: no second scan, no extra
    derivative at the cut."""
    per = Stepper(problem, record_events=True)
    for _ in range(30):
        per.advance_cycles(1)
        assert (per.contact == 0).all()  # free
    one = Stepper(problem, record_events=True)
    one.advance_to(per.time)  # thirty additions of the period
    np.testing.assert_array_equal(per.full_state, one.full_state)
    for a, b in zip(per.event_arrays(), one.event_arrays(), strict=True):
        np.testing.assert_array_equal(a, b)
    a, b = dict(per.statistics), dict(one.statistics)
    # the end of every call but the last cuts a phase in two
    assert a.pop("free_flight_phases") == b.pop("free_flight_phases") + 29
    assert a == b
    assert per._ws.ls_i[LI_SCAN_AHEAD] == 1
    # a controller that steers before every call restarts there: no scan past the end
    for k in range(3):
        per.set_elliptical((75.0 + k, 135.0, 15.0), 150.0)
        per.advance_cycles(1)
    assert per._ws.ls_i[LI_SCAN_AHEAD] == 0


def test_a_snapshot_in_a_cut_free_flight_phase_keeps_its_contact_start(problem):
    """A snapshot taken where a call's end cut a free-flight phase holds the contact start
    the phase's scan found past that end (when, and which tip): restored after a drive
    whose phases end with another tip, it replays to the bit."""
    first = problem.replace(drive=EllipticalDrive(COMBINED, phase_deg=(0.0, 30.0, 60.0)))
    other = EllipticalDrive(COMBINED, phase_deg=(60.0, 30.0, 0.0))
    st = Stepper(first)
    st.advance(5.5e-3)
    st.advance(0.1e-3)  # inside the free flight that the first call cut
    ws = st._ws
    assert ws.ls_i[LI_FREE_VALID] == 1 and ws.ls_f[LS_FREE_NEXT] > 0.0
    tips = ws.ff.scan_roots >= 0.0
    snap = st.snapshot()
    st.advance_cycles(3)
    after = st.full_state
    st.set_drive(other)
    st.advance(0.9e-3)  # to half a period again, in free flight
    st.advance(0.1e-3)
    assert ws.ls_i[LI_FREE_VALID] == 1
    assert not np.array_equal(ws.ff.scan_roots >= 0.0, tips)  # another tip starts
    st.restore(snap)
    st.advance_cycles(3)
    np.testing.assert_array_equal(st.full_state, after)


def test_stepper_equals_simulate(problem):
    st = Stepper(problem)
    st.advance_cycles(3)
    f = final_pose(simulate(problem, 3e-3))
    np.testing.assert_allclose(st.pose, [f["x_m"], f["y_m"], f["theta_rad"]], rtol=1e-12)


def test_changing_the_drive_between_calls(problem):
    """Half a run at one drive and half at another equals two simulate calls chained by
    the state (restart at the switch)."""
    st = Stepper(problem)
    st.advance(2e-3)
    st.set_elliptical((60.0, 60.0, 60.0), (140.0, 140.0, 140.0))
    st.advance(2e-3)
    first = simulate(problem, 2e-3, keep_samples=False)
    second = simulate(
        problem.replace(drive=EllipticalDrive((60, 60, 60), amplitude=140.0)),
        2e-3,
        initial_state=first.final_state.values,
        initial_mode=first.final_contact.values,
        t0=2e-3,
        keep_samples=False,
    )
    scale = np.maximum(
        np.abs(second.final_state.values),
        state_scales(problem, st.layout)[st.layout.physical_indices()],
    )
    np.testing.assert_array_less(np.abs(st.state - second.final_state.values), 1e-9 * scale)
    assert st.drive.directions_deg == (60.0, 60.0, 60.0)
    assert st.drive.amplitudes == (140.0, 140.0, 140.0)
    # the same drive again is no change at all (no restart)
    snap = st.snapshot()
    st.set_elliptical((60.0, 60.0, 60.0), (140.0, 140.0, 140.0))
    st.advance(1e-3)
    again = Stepper(problem)
    again.restore(snap)
    again.advance(1e-3)
    np.testing.assert_array_equal(st.full_state, again.full_state)


def test_snapshot_and_restore_replay_exactly(problem):
    st = Stepper(problem)
    st.advance(1.3e-3)
    snap = st.snapshot()
    st.advance(2e-3)
    after = st.full_state
    st.set_elliptical((0.0, 0.0, 0.0), (150.0, 150.0, 150.0))
    st.advance(1e-3)
    st.restore(snap)
    assert st.time == pytest.approx(1.3e-3)
    assert st.drive.directions_deg == COMBINED
    st.advance(2e-3)
    np.testing.assert_array_equal(st.full_state, after)


def test_recorded_events_follow_calls_snapshots_and_simulate(problem):
    """Events are recorded in order, the same whether the run is one call or many, and a
    restore forgets the events after its snapshot; the event list of ``simulate`` is the
    stepper's."""
    one = Stepper(problem, record_events=True)
    one.advance(3e-3)
    many = Stepper(problem, record_events=True)
    for _ in range(6):
        many.advance(0.5e-3)
    t1, j1, k1 = one.event_arrays()
    t6, j6, k6 = many.event_arrays()
    assert t1.size == 18  # each of the three tips touches and lifts off three times
    np.testing.assert_allclose(t6, t1, rtol=1e-12)
    np.testing.assert_array_equal(j6, j1)
    np.testing.assert_array_equal(k6, k1)
    assert np.all(np.diff(t1) >= 0.0) and t1[-1] <= 3e-3
    starts = np.bincount(j1[k1 == int(EventKind.CONTACT_START)], minlength=3)
    np.testing.assert_array_equal(starts, one.contact_starts)
    snap = many.snapshot()
    many.advance(2e-3)
    assert many.event_arrays()[0].size > 18
    many.restore(snap)
    np.testing.assert_array_equal(many.event_arrays()[0], t6)
    assert [e[2] for e in one.events[:2]] == [EventKind(k) for k in k1[:2]]
    ds = simulate(problem, 3e-3)
    np.testing.assert_allclose(ds.event_time.values, t1, rtol=1e-12)
    np.testing.assert_array_equal(ds.event_actuator.values, j1 + 1)


def test_readings(problem):
    st = Stepper(problem)
    st.advance(0.3e-3)  # inside the first contact
    assert st.contact.tolist() == [1, 1, 1]
    forces = st.contact_forces
    assert np.all(forces > 0)
    np.testing.assert_allclose(forces, st.full_state[3:6])
    assert st.state.shape == (36,)
    assert st.statistics["steps"] > 0
    with pytest.raises(ParameterError, match="duration"):
        st.advance(-1.0)
    with pytest.raises(ParameterError, match="cycles"):
        st.advance_cycles(1.5)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="directions"):
        st.set_elliptical((0.0, 0.0), (1.0, 1.0))


def test_an_absurd_call_is_refused_before_it_starts(problem):
    """A billion cycles would run for days: refused at once with the expected cost, as the
    command line refuses it; a call far beyond solver.max_steps is refused naming it.  The
    stepper is unchanged and goes on."""
    st = Stepper(problem)
    st.advance_cycles(1)
    before = st.full_state
    with pytest.raises(ParameterError, match="refused: about .* integration steps"):
        st.advance_cycles(10**9)
    np.testing.assert_array_equal(st.full_state, before)
    assert st.time == pytest.approx(1e-3)
    st.advance_cycles(1)
    few = Stepper(problem.replace(solver=problem.solver.replace(max_steps=1000)))
    with pytest.raises(ParameterError, match="max_steps"):
        few.advance_cycles(100_000)
    few.advance_cycles(10)
