"""One case of a study against an independent ``simulate`` of the same problem; status codes;
derived outputs."""

import math

import numpy as np
import pytest

from frictionstage import Problem, simulate, summary
from frictionstage.study import CaseStatus, derived_output, run_case
from frictionstage.study.results import DERIVED, resolve_derived

BASE = Problem.from_preset("thesis").with_values({"drive.directions_deg": [75, 135, 15]})
FINAL = ("x_m", "y_m", "theta_rad", "vx_m_s", "vy_m_s", "omega_rad_s")


@pytest.mark.parametrize("law", ["thesis", "lugre"])
def test_case_equals_simulate_bit_for_bit(law):
    duration = 5e-3
    changes = {"model.friction": law, "drive.amplitude": 140.0}
    out = run_case(BASE, changes, duration)
    assert out["status"] == CaseStatus.OK and out["error"] == ""
    problem = BASE.with_values({**changes, "solver.sample_interval": duration})
    ds = simulate(problem, duration, keep_samples=False)
    s = summary(ds)
    for name in FINAL:
        assert out[name] == s["final"][name], name
    assert out["direction_deg"] == s["direction_deg"]
    assert out["contact_periods"] == s["contact_periods"]
    assert out["balance_residual_J"] == s["energy"]["balance_residual_J"]
    assert out["unexplained_residual_J"] == s["energy"]["unexplained_residual_J"]
    assert out["steps"] == s["solver"]["steps"]
    assert out["rhs_evaluations"] == s["solver"]["rhs_evaluations"]
    assert out["events"] == s["solver"]["events"]
    # The default sampling (1 us) splits the closed-form phases: equal to rounding.
    fine = summary(simulate(BASE.with_values(changes), duration, keep_samples=False))
    for name in ("x_m", "y_m"):
        assert out[name] == pytest.approx(fine["final"][name], rel=1e-12)


def test_explicit_sample_interval_is_kept():
    duration = 3e-3
    problem = BASE.with_values({"solver.sample_interval": 1e-5})
    out = run_case(problem, {}, duration, sample_interval_explicit=True)
    ds = simulate(problem, duration, keep_samples=False)
    assert out["x_m"] == float(ds.x_m[-1])
    stats = ds.solver_statistics.sel(statistic="free_flight_phases")
    assert out["free_flight_phases"] == int(stats)


def test_failures_become_status_codes():
    bad_value = run_case(BASE, {"parameters.gap": -1.0}, 1e-3)
    assert bad_value["status"] == CaseStatus.INVALID
    assert bad_value["error"].startswith("gap:") or "gap" in bad_value["error"]
    # (the step limit is checked between calls of the compiled loop: a run long enough)
    failed = run_case(BASE, {"solver.max_steps": 5}, 0.5)
    assert failed["status"] == CaseStatus.SIMULATION_FAILED
    assert "more steps than allowed" in failed["error"]
    # a run whose expected cost is far beyond the limit is refused before it starts
    refused = run_case(BASE, {"solver.max_steps": 5}, 2.0)
    assert refused["status"] == CaseStatus.INVALID
    assert "max_steps" in refused["error"]

    @derived_output("broken", units="m")
    def broken(case):
        raise ZeroDivisionError("on purpose")

    err = run_case(BASE, {}, 1e-3, derived=(broken,))
    assert err["status"] == CaseStatus.ERROR
    assert err["error"] == "ZeroDivisionError: on purpose"

    @derived_output("wordy", units="m")
    def wordy(case):
        raise ValueError("first line\n" + "the friction force flips sign with the slip " * 20)

    long = run_case(BASE, {}, 1e-3, derived=(wordy,))
    assert long["error"].startswith("ValueError: first line\nthe friction")
    assert long["error"].endswith("with the slip ") and len(long["error"]) > 900  # in full
    assert "x_m" not in err  # a failed case keeps no half result


def test_physics_outputs_are_built_in():
    duration = 4e-3
    out = run_case(BASE, {}, duration)
    cycles = duration * BASE.drive.frequency
    assert cycles == pytest.approx(4.0)
    step = math.hypot(out["x_m"], out["y_m"])
    assert out["displacement_m"] == step
    assert out["per_cycle_step_m"] == pytest.approx(step / cycles)
    assert out["speed_m_s"] == pytest.approx(out["per_cycle_step_m"] / BASE.period)
    assert out["per_cycle_rotation_rad"] == pytest.approx(out["theta_rad"] / cycles)
    # the peaks: the drive's voltages over a period, and the contact force of the run
    t = np.linspace(0.0, BASE.period, 4001)
    volts = np.abs(BASE.drive.voltages(BASE.parameters, t)).max()
    assert out["peak_element_voltage_V"] == pytest.approx(volts, rel=1e-4)
    assert out["peak_element_voltage_V"] > 1.5 * BASE.drive.amplitude  # the elements add up
    later = summary(simulate(BASE, duration + BASE.period, keep_samples=False))
    assert len(out["peak_contact_force_N"]) == 3
    peaks = zip(out["peak_contact_force_N"], later["peak_contact_force_N"], strict=True)
    for mine, theirs in peaks:
        assert mine == pytest.approx(theirs, rel=0.02)  # 256 samples per period against 1 us
    # no contact, no force
    apart = run_case(BASE, {"drive.amplitude": 1.0}, duration)
    assert apart["peak_contact_force_N"] == [0.0, 0.0, 0.0]


def test_derived_outputs():
    duration = 4e-3

    @derived_output("x_speed_m_s", units="m/s")
    def x_speed(case):
        return case.outputs["x_m"] / case.duration

    out = run_case(BASE, {}, duration, derived=(x_speed,))
    assert out["x_speed_m_s"] == out["x_m"] / duration
    assert "per_cycle_step_m" not in DERIVED  # built in now
    hook = resolve_derived("study_hooks:slow")
    assert hook.name == "slow"
    with pytest.raises(Exception, match="cannot import"):
        resolve_derived("no_such_module_xyz:f")
    with pytest.raises(Exception, match="has no"):
        resolve_derived("study_hooks:missing")


def test_status_codes_have_messages():
    assert [int(c) for c in CaseStatus] == [-1, 0, 1, 2, 3, 4]
    assert all(c.message for c in CaseStatus)
    assert not CaseStatus.PENDING.finished and CaseStatus.WORKER_LOST.finished
    assert np.int8(CaseStatus.WORKER_LOST) == 4


def test_failure_reasons_group_first_lines():
    from frictionstage.study import StudyRun
    from frictionstage.study.results import failure_reasons

    errors = ["SimulationError: stalled at t = 1 ms\ndetails", "gap: must be > 0", "",
              "SimulationError: stalled at t = 1 ms\nother details"]  # fmt: skip
    reasons = failure_reasons(errors)
    assert reasons == [("SimulationError: stalled at t = 1 ms", 2), ("(no message)", 1),
                       ("gap: must be > 0", 1)]  # fmt: skip
    # the same reason at other times: one line, the numbers that differ elided
    stops = [
        f"stopped at t = {t} s: more steps than allowed; time scale 3.33e-05 s"
        for t in (0.0154, 0.0164, 0.0171)
    ] + ["worker process 12 was killed", "worker process 7 was killed"]
    assert failure_reasons(stops) == [
        ("stopped at t = … s: more steps than allowed; time scale 3.33e-05 s", 3),
        ("worker process … was killed", 2),
    ]
    run = StudyRun("s", 10, 6, 4, 0, 10, 0, 4, 0, 1.0, "local", failure_reasons=tuple(reasons))
    text = run.failure_summary(most=2)
    assert text.splitlines() == [
        "4 of 10 cases failed:",
        "  2 x SimulationError: stalled at t = 1 ms",
        "  1 x (no message)",
        "  and 1 more with 1 other messages",
    ]
    assert StudyRun("s", 1, 1, 0, 0, 1, 0, 0, 0, 1.0, "local").failure_summary() == ""
