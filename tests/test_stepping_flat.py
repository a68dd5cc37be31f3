"""The per-cycle entry into the loop (one table of the stepper's arrays instead of numba's
dispatch over its tuples): the same run to the last bit, a failed call undone, and the
arrays it reads checked before it reads them."""

import numpy as np
import pytest

from frictionstage import EllipticalDrive, ParameterError, Problem, Stepper
from frictionstage.engine.integrate import flat_config, flat_table

COMBINED = (75.0, 135.0, 15.0)


@pytest.fixture
def problem(thesis):
    return Problem(parameters=thesis, drive=EllipticalDrive(COMBINED))


def _dispatched(problem):
    """A stepper that never takes the table entry (numba's dispatch on every call)."""
    st = Stepper(problem, record_events=True)
    st._flat_call = lambda: None
    return st


def _same(a, b):
    np.testing.assert_array_equal(a.full_state, b.full_state)
    np.testing.assert_array_equal(a.contact, b.contact)
    assert a.statistics == b.statistics
    for x, y in zip(a.event_arrays(), b.event_arrays(), strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(
    "change",
    [
        {},
        {"model.friction": "lugre"},
        {"model.friction": "stick-slip"},
        {
            "parameters.actuator_angles_deg": [0, 90, 180, 270],
            "drive.directions_deg": [*COMBINED, 40.0],
        },
    ],  # fmt: skip
    ids=["thesis", "lugre", "stick-slip", "four actuators"],
)
def test_per_cycle_calls_through_the_table_run_as_the_dispatched_ones(problem, change):
    """Per-cycle calls (and a drive steered before each) give the same states, modes,
    statistics and events, bit for bit, as calls through numba's dispatch."""
    pb = problem.with_values(change)
    fast, slow = Stepper(pb, record_events=True), _dispatched(pb)
    n = len(pb.drive.directions_deg)
    for k in range(12):
        for st in (fast, slow):
            if k >= 6:
                st.set_elliptical([d + 0.5 * k for d in pb.drive.directions_deg], 150.0)
            st.advance_cycles(1)
    assert fast._flat is not None and slow._flat is None
    assert len(fast.contact) == n
    _same(fast, slow)


def test_a_per_cycle_call_that_fails_after_the_loop_ran_is_undone(problem):
    """An error after the compiled call has run (here while its events are booked) leaves
    the stepper as before the call: the next calls run as on a stepper that never failed."""
    st, twin = Stepper(problem, record_events=True), Stepper(problem, record_events=True)
    for _ in range(3):
        for s in (st, twin):
            s.advance_cycles(1)
    assert st._flat is not None

    def fail(*args):
        raise RuntimeError("booking failed")

    st._take_events = fail
    before, t = st.full_state, st.time
    with pytest.raises(RuntimeError, match="booking failed"):
        st.advance_cycles(1)
    del st._take_events
    np.testing.assert_array_equal(st.full_state, before)
    assert st.time == t
    for s in (st, twin):
        s.advance_cycles(4)
    _same(st, twin)


def test_a_per_cycle_call_interrupted_as_it_returns_is_undone(problem):
    """Ctrl-C during the compiled call is raised as the call returns: the stepper is left
    as before the call, and goes on as one never interrupted."""
    st, twin = Stepper(problem), Stepper(problem)
    for _ in range(3):
        for s in (st, twin):
            s.advance_cycles(1)
    flat = st._flat
    assert flat is not None

    def interrupted(*args):
        flat.fn(*args)  # the loop runs to the end of the cycle
        raise KeyboardInterrupt

    st._flat = flat._replace(fn=interrupted)
    before, t = st.full_state, st.time
    with pytest.raises(KeyboardInterrupt):
        st.advance_cycles(1)
    st._flat = flat
    np.testing.assert_array_equal(st.full_state, before)
    assert st.time == t
    for s in (st, twin):
        for _ in range(4):
            s.advance_cycles(1)
    np.testing.assert_array_equal(st.full_state, twin.full_state)
    assert st.statistics == twin.statistics


def test_per_cycle_calls_that_record_no_events_run_as_the_dispatched_ones(problem):
    """Without recorded events a per-cycle call books nothing in Python (the compiled entry
    says so); the run, its statistics and contact counts are those of numba's dispatch."""
    fast, slow = Stepper(problem), Stepper(problem)
    slow._flat_call = lambda: None
    for k in range(12):
        for st in (fast, slow):
            if k >= 6:
                st.set_elliptical((75.0 + 0.5 * k, 135.0, 15.0), 150.0)
            st.advance_cycles(1)
    assert fast._flat is not None and slow._flat is None
    np.testing.assert_array_equal(fast.full_state, slow.full_state)
    np.testing.assert_array_equal(fast.contact_starts, slow.contact_starts)
    assert fast.statistics == slow.statistics


def test_the_table_refuses_arrays_it_would_misread(problem):
    """An array of another kind, or a configuration number of another type, is refused
    before any compiled code reads it (the stepper then goes through numba's dispatch)."""
    st = Stepper(problem)
    st.advance_cycles(1)
    flat_table(st._state, st._end, st._ws, st._out, st._cfg)  # the stepper's own
    wrong = st._ws._replace(ls_i=st._ws.ls_i.astype(np.int32))
    with pytest.raises(ValueError, match="not those"):
        flat_table(st._state, st._end, wrong, st._out, st._cfg)
    flat_config(st._cfg)
    with pytest.raises(ValueError, match="not the types"):
        flat_config(st._cfg._replace(sampling=1))
    with pytest.raises(ValueError, match="C-contiguous"):
        strided = st._state._replace(y=np.zeros(2 * st._y.size)[::2])
        flat_table(strided, st._end, st._ws, st._out, st._cfg)


def test_set_elliptical_takes_any_vector_of_numbers(problem):
    """Directions as a strided view, a column, a tuple or a list, and amplitudes as a
    float, a numpy scalar or a vector, steer the stage alike."""
    runs = []
    strided = np.array([75.0, 0.0, 130.0, 0.0, 20.0, 0.0])[::2]
    for th, amp in [
        (strided, 140.0),
        (np.array([[75.0], [130.0], [20.0]]), np.float64(140.0)),
        ((75.0, 130.0, 20.0), [140.0, 140.0, 140.0]),
        ([75, 130, 20], np.full(3, 140.0)[::1]),
        ((75.0, 130, np.float64(20.0)), (140.0, 140, 140.0)),
        (((75.0,), (130.0,), (20.0,)), ((140.0,), (140.0,), (140.0,))),  # nested tuples
    ]:
        st = Stepper(problem)
        st.advance_cycles(1)
        st.set_elliptical(th, amp)
        st.advance_cycles(2)
        runs.append(st)
    for st in runs[1:]:
        _same(st, runs[0])
    assert runs[0].drive.directions_deg == (75.0, 130.0, 20.0)


def test_a_call_that_fills_the_event_list_goes_on_as_the_dispatched_one(problem):
    """900 cycles in one call (6 events a cycle: the 4,096-event list fills after about 680)
    take the per-cycle entry, which stops short of the end when the list is full; the call
    then goes on and ends where numba's dispatch ends, bit for bit."""
    fast, slow = Stepper(problem, record_events=True), _dispatched(problem)
    for st in (fast, slow):
        for _ in range(3):
            st.advance_cycles(1)
        st.advance_cycles(900)
    assert fast._flat is not None and slow._flat is None
    assert len(fast.event_arrays()[0]) > 4096
    _same(fast, slow)


def test_set_elliptical_refuses_bad_values_and_changes_nothing(problem):
    """Values that are not numbers, of the wrong count, not finite or negative amplitudes
    are refused with the parameter named, and the stepper goes on as one never asked."""
    st, twin = Stepper(problem), Stepper(problem)
    for s in (st, twin):
        s.advance_cycles(2)
    bad = [
        (("a", 130.0, 20.0), 140.0, "must be numbers"),
        ((75.0, None, 20.0), 140.0, "must be finite"),  # numpy reads None as NaN
        ((75.0, 130.0), 140.0, "expected 3 angles, got 2"),
        ([75.0, 130.0, 20.0, 5.0], 140.0, "expected 3 angles, got 4"),
        ((75.0, 130.0, 20.0), (140.0, 140.0), "expected 3 values, got 2"),
        ((75.0, np.inf, 20.0), 140.0, "must be finite"),
        ((75.0, 130.0, 20.0), (140.0, -1.0, 140.0), "amplitudes >= 0"),
    ]
    for th, amp, message in bad:
        with pytest.raises(ParameterError, match=message):
            st.set_elliptical(th, amp)
    for s in (st, twin):
        s.advance_cycles(2)
    _same(st, twin)
    assert st.drive == twin.drive


def test_per_cycle_calls_stop_at_max_steps_as_the_dispatched_ones(problem):
    """Near solver.max_steps the per-cycle entry does not start (its budget would run past
    the limit): the general path caps the budget, and the call that would pass max_steps
    fails and is undone, at the same cycle and state as through numba's dispatch."""
    from frictionstage import SimulationError
    from frictionstage.stepping import STEP_BUDGET

    pb = problem.replace(solver=problem.solver.replace(max_steps=STEP_BUDGET + 200))
    runs = []
    for st in (Stepper(pb, record_events=True), _dispatched(pb)):
        calls = 0
        with pytest.raises(SimulationError, match="steps"):
            while calls < 3000:
                before = st.full_state
                st.advance_cycles(1)
                calls += 1
        np.testing.assert_array_equal(st.full_state, before)  # the failed call undone
        steps = st.statistics["steps"] + st.statistics["rejected_steps"]
        assert steps <= pb.solver.max_steps
        runs.append((st, calls))
    (fast, n_fast), (slow, n_slow) = runs
    assert fast._flat is not None and slow._flat is None
    assert n_fast == n_slow > 200 // 13
    _same(fast, slow)


@pytest.mark.parametrize(
    "module",
    ["frictionstage.drive", "frictionstage.engine.integrate", "frictionstage.engine.kernels"],
)
def test_set_elliptical_compiled_step_is_cached_under_what_it_is_compiled_from(module, monkeypatch):
    """numba keys a cache entry by its own file's time stamp only; the compiled update and
    restart of set_elliptical also compiles in the drive's update, the table's intrinsics
    and the loop's slots, so a change of any of those files gives it another cache name."""
    import importlib
    import inspect

    from frictionstage.engine import cachekeys
    from frictionstage.stepdrive import _steer_name

    before = _steer_name()
    changed = inspect.getsourcefile(importlib.import_module(module))
    real = cachekeys.file_digest
    monkeypatch.setattr(
        cachekeys, "file_digest", lambda p: real(p) + ("x" if str(p) == changed else "")
    )
    assert _steer_name() != before
