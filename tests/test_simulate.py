"""Physics and faithfulness of simulate(): against an independent reference, invariants,
symmetry, energy balance, convergence."""

import math

import numpy as np
import pytest

from frictionstage import (
    DEFAULT_RTOL,
    EllipticalDrive,
    ParameterError,
    Problem,
    SolverOptions,
    energy_balance_of,
    simulate,
    solver_statistics_of,
)
from frictionstage.simulate import final_pose as final
from reference import reference_run


def periods(ds):
    return [int(v) for v in ds.contact_periods.values]


def _where(record):
    """The files named by the deprecation warnings among those recorded."""
    return [w.filename for w in record if "is deprecated" in str(w.message)]


@pytest.mark.parametrize("gap", [10e-6, 1e-6])
def test_agrees_with_independent_reference(thesis, case, gap):
    """Trajectories against SciPy DOP853 on the plain d77.m transcription, 3 ms."""
    params = thesis.replace(gap=gap)
    _, drive = case
    t_eval = np.linspace(0, 3e-3, 151)
    _, xr, switches = reference_run(params, drive, 3e-3, t_eval=t_eval)
    ds = simulate(
        Problem(parameters=params, drive=drive, solver=SolverOptions(sample_interval=2e-5)), 3e-3
    )
    st = ds.states.values
    assert st.shape == xr.shape
    # Relative to the largest motion of the run, rotation taken at the actuator radius: the
    # pure cases have components that stay at rounding level.
    ra = params.actuator_radius
    span = max(np.abs(xr[:, 33:35]).max(), ra * np.abs(xr[:, 35]).max())
    vspan = max(np.abs(xr[:, 0:2]).max(), ra * np.abs(xr[:, 2]).max())
    assert np.abs(st[:, 33:35] - xr[:, 33:35]).max() <= 1e-6 * span
    assert ra * np.abs(st[:, 35] - xr[:, 35]).max() <= 1e-6 * span
    assert np.abs(st[:, 0:2] - xr[:, 0:2]).max() <= 5e-6 * vspan
    assert ra * np.abs(st[:, 2] - xr[:, 2]).max() <= 5e-6 * vspan
    # the same contact switches
    n_instants = len(np.unique(np.round(ds.event_time.values, 12)))
    assert n_instants == len(switches)


def test_linear_case_moves_at_60_degrees(thesis):
    ds = simulate(Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))), 3e-3)
    f = final(ds)
    assert abs(float(ds.direction_deg) - 60.0) < 1e-9
    assert abs(f["theta_rad"]) < 1e-15
    assert np.abs(ds.theta_rad.values).max() < 1e-15
    assert f["x_m"] > 1e-6  # it does move


def test_rotation_case_has_no_translation(thesis):
    ds = simulate(Problem(parameters=thesis, drive=EllipticalDrive((90, 210, 330))), 3e-3)
    f = final(ds)
    assert f["theta_rad"] > 1e-5
    assert np.abs(ds.x_m.values).max() < 1e-15
    assert np.abs(ds.y_m.values).max() < 1e-15


def test_all_tips_switch_together(thesis):
    # The vertical subsystem does not depend on the directions: one instant per switch.
    ds = simulate(Problem(parameters=thesis, drive=EllipticalDrive((75, 135, 15))), 3e-3)
    t = ds.event_time.values.reshape(-1, 3)
    assert np.all(np.ptp(t, axis=1) < 1e-13)
    assert periods(ds) == [3, 3, 3]


def test_symmetry_120_degrees(thesis):
    """Rotate every direction by 120 deg and relabel the actuators: the motion rotates."""
    base = (75.0, 135.0, 15.0)
    # actuator j+1 (at angle 120 j + 120) gets actuator j's direction + 120
    rotated = tuple((base[(j - 1) % 3] + 120.0) % 360 for j in range(3))
    a = final(simulate(Problem(parameters=thesis, drive=EllipticalDrive(base)), 3e-3))
    b = final(simulate(Problem(parameters=thesis, drive=EllipticalDrive(rotated)), 3e-3))
    c, s = math.cos(2 * math.pi / 3), math.sin(2 * math.pi / 3)
    xr, yr = c * a["x_m"] - s * a["y_m"], s * a["x_m"] + c * a["y_m"]
    scale = math.hypot(a["x_m"], a["y_m"])
    assert abs(b["x_m"] - xr) < 1e-7 * scale
    assert abs(b["y_m"] - yr) < 1e-7 * scale
    assert b["theta_rad"] == pytest.approx(a["theta_rad"], rel=1e-7)


def test_energy_balance_closes(thesis, case):
    """Input = dissipation + stored change + the model's lever-arm mismatch (eq 58-59 vs 66)."""
    _, drive = case
    ds = simulate(Problem(parameters=thesis, drive=drive), 3e-3)
    e = energy_balance_of(ds).as_dict()
    assert e["input_work_J"] > 1.0
    assert abs(e["unexplained_residual_J"]) < 1e-8 * e["input_work_J"]
    # the mismatch term is of order x_s / r_a of the friction work
    friction = e["coulomb_friction_J"] + e["viscous_friction_J"]
    pose = final(ds)
    ratio = math.hypot(pose["x_m"], pose["y_m"]) / thesis.actuator_radius
    assert abs(e["lever_arm_mismatch_J"]) <= 10 * ratio * friction + 1e-15


def test_exact_free_flight_matches_integration(thesis):
    drive = EllipticalDrive((75, 135, 15))
    opts = dict(rtol=1e-11, sample_interval=1e-4)
    a = simulate(
        Problem(parameters=thesis, drive=drive, solver=SolverOptions(free_flight="exact", **opts)),
        5e-3,
    )
    b = simulate(
        Problem(
            parameters=thesis, drive=drive, solver=SolverOptions(free_flight="integrate", **opts)
        ),
        5e-3,
    )
    scale = np.abs(b.states.values).max(axis=0)
    np.testing.assert_array_less(
        np.abs(a.states.values - b.states.values).max(axis=0), 1e-8 * scale + 1e-300
    )
    ea, eb = energy_balance_of(a).as_dict(), energy_balance_of(b).as_dict()
    assert ea["input_work_J"] == pytest.approx(eb["input_work_J"], rel=1e-8)
    assert ea["element_damping_J"] == pytest.approx(eb["element_damping_J"], rel=1e-8)


@pytest.mark.parametrize("free_flight", ["exact", "integrate"])
def test_grazing_contact_is_found(thesis, free_flight):
    """Tip amplitude 1e-4 above the gap: contacts of a few microseconds inside one step."""
    probe = simulate(
        Problem(
            parameters=thesis,
            drive=EllipticalDrive((75, 135, 15), amplitude=40.0),
            solver=SolverOptions(sample_interval=2e-7),
        ),
        20e-3,
    )
    peak = float(probe.tip_height_m.sel(actuator=1)[probe.time > 10e-3].max())  # steady oscillation
    assert peak < thesis.gap  # linear, no contact at 40 V
    amp = 40.0 * thesis.gap / peak * (1 + 1e-4)
    drive = EllipticalDrive((75, 135, 15), amplitude=amp)
    opts = SolverOptions(sample_interval=1e-3, free_flight=free_flight)
    ds = simulate(Problem(parameters=thesis, drive=drive, solver=opts), 20e-3)
    fine = simulate(
        Problem(
            parameters=thesis,
            drive=drive,
            solver=SolverOptions(
                sample_interval=1e-3,
                max_step_fraction=1 / 2000,
                free_flight="integrate",
                rtol=1e-10,
            ),
        ),
        20e-3,
    )
    n_fine = periods(fine)
    assert min(n_fine) >= 5
    assert periods(ds) == n_fine
    a, b = final(ds), final(fine)
    assert math.hypot(b["x_m"], b["y_m"]) > 1e-12  # a few nanometres or less, not zero
    assert math.hypot(a["x_m"] - b["x_m"], a["y_m"] - b["y_m"]) < 1e-3 * math.hypot(
        b["x_m"], b["y_m"]
    )


def test_no_contact_below_threshold(thesis):
    ds = simulate(
        Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60), amplitude=30.0)), 10e-3
    )
    assert periods(ds) == [0, 0, 0]
    assert final(ds)["x_m"] == 0.0
    # no motion is reported as such, not as a direction of 0 deg
    from frictionstage import summary

    s = summary(ds)
    assert s["direction_deg"] is None and math.isnan(float(ds.direction_deg))
    assert any("no tip reached the stage" in note for note in s["notes"])


def test_long_idle_is_fine(thesis):
    # No drive for a long time: states decay to denormals without breaking the step control.
    ds = simulate(
        Problem(
            parameters=thesis,
            drive=EllipticalDrive((60, 60, 60), amplitude=0.0),
            solver=SolverOptions(sample_interval=0.5),
        ),
        5.0,
        initial_state=np.r_[[1e-3, 0, 0], np.zeros(33)],
    )
    assert np.all(np.isfinite(ds.states.values))
    assert ds.attrs["status"].startswith("The integration reached")


@pytest.mark.slow
def test_convergence_100_cycles(thesis):
    """Default tolerance converged: tightening it 100x moves the 100-cycle pose < 0.1 nm."""
    drive = EllipticalDrive((75, 135, 15))
    opts = dict(sample_interval=1e-3)
    a = final(simulate(Problem(parameters=thesis, drive=drive, solver=SolverOptions(**opts)), 0.1))
    b = final(
        simulate(
            Problem(
                parameters=thesis,
                drive=drive,
                solver=SolverOptions(rtol=DEFAULT_RTOL / 100, **opts),
            ),
            0.1,
        )
    )
    c = final(
        simulate(
            Problem(parameters=thesis, drive=drive, solver=SolverOptions(rtol=1e-13, **opts)), 0.1
        )
    )
    assert math.hypot(a["x_m"] - b["x_m"], a["y_m"] - b["y_m"]) < 1e-10
    assert abs(a["theta_rad"] - b["theta_rad"]) * thesis.actuator_radius < 1e-10
    # and within 1 nm of a tight reference
    assert math.hypot(a["x_m"] - c["x_m"], a["y_m"] - c["y_m"]) < 1e-9


def test_dataset_is_labelled_and_exports(thesis, tmp_path):
    ds = simulate(Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))), 1e-3)
    assert ds.x_m.attrs["units"] == "m"
    assert ds.vx_m_s.attrs["units"] == "m/s"
    assert ds.time.attrs["units"] == "s"
    np.testing.assert_allclose(np.diff(ds.time.values), 1e-6, rtol=1e-9)
    solver = solver_statistics_of(ds)
    assert solver.steps > 0 and solver.rhs_evaluations > solver.steps
    path = tmp_path / "run.nc"
    ds.to_netcdf(path)
    import xarray as xr

    back = xr.open_dataset(path)
    np.testing.assert_array_equal(back.x_m.values, ds.x_m.values)
    # the typed results survive the round trip
    assert energy_balance_of(back) == energy_balance_of(ds)
    assert solver_statistics_of(back) == solver_statistics_of(ds)


def test_mat_export_has_the_d77_states(thesis, tmp_path):
    from scipy.io import loadmat

    from frictionstage import to_mat

    ds = simulate(Problem(parameters=thesis, drive=EllipticalDrive((75, 135, 15))), 2e-3)
    to_mat(ds, tmp_path / "run.mat")
    m = loadmat(tmp_path / "run.mat")
    assert m["x"].shape == (ds.sizes["time"], 36)  # d77.m's 36 states, in its order
    np.testing.assert_array_equal(m["x"][:, 33], ds.x_m.values)
    np.testing.assert_array_equal(m["t"][:, 0], ds.time.values)
    assert [str(n).strip() for n in m["state_names"].ravel()][:3] == ["vx", "vy", "omega"]


def test_per_actuator_quantities_sit_on_actuator_and_element_dimensions(tmp_path):
    """Tidy data: the normal forces, tip heights and lateral tip positions on (time,
    actuator[, xy]), the element voltages on (time, actuator, element).  Each agrees with
    an independent reading: the forces with the raw Fcz states, the last lateral positions
    with the end-of-run variable, the voltages with the drive's own closed form; the .mat
    file carries them as one row per sample and a column per actuator, with the units and
    the parameters."""
    from scipy.io import loadmat

    from frictionstage import to_mat

    pb = Problem.from_preset("thesis").replace(drive=EllipticalDrive((75, 135, 15)))
    ds = simulate(pb, 2e-3)
    assert ds["contact_force_N"].dims == ("time", "actuator")
    assert ds["tip_height_m"].dims == ("time", "actuator")
    assert ds["tip_lateral_m"].dims == ("time", "actuator", "xy")
    assert ds["element_voltage_V"].dims == ("time", "actuator", "element")
    assert ds["element"].values.tolist() == [1, 2, 3]
    for name, unit in (("contact_force_N", "N"), ("tip_height_m", "m"),
                       ("tip_lateral_m", "m"), ("element_voltage_V", "V")):  # fmt: skip
        assert ds[name].attrs["units"] == unit and ds[name].attrs["long_name"]
    fcz = ds["states"].sel(state=["Fcz1", "Fcz2", "Fcz3"]).values
    np.testing.assert_allclose(ds["contact_force_N"].values, np.maximum(fcz, 0.0), atol=1e-9)
    np.testing.assert_allclose(ds["tip_lateral_m"].values[-1], ds["tip_lateral_position_m"].values,
                               rtol=1e-12, atol=1e-20)  # fmt: skip
    t = ds.time.values
    np.testing.assert_allclose(ds["element_voltage_V"].values,
                               pb.drive.voltages(pb.parameters, t), rtol=0, atol=1e-9)  # fmt: skip
    # the elliptical drive of eqs 80-82: the voltages of one actuator are sinusoids at 1 kHz
    v = ds["element_voltage_V"].sel(actuator=2, element=3).values
    period = round(1e-3 / (t[1] - t[0]))
    np.testing.assert_allclose(v[period:], v[:-period], atol=1e-9 * np.abs(v).max())
    to_mat(ds, tmp_path / "run.mat")
    m = loadmat(tmp_path / "run.mat", squeeze_me=True)
    assert m["contact_force_N"].shape == (ds.sizes["time"], 3)
    assert m["element_voltage_V"].shape == (ds.sizes["time"], 3, 3)
    assert str(m["units"]["contact_force_N"]) == "N"
    assert float(m["parameters"]["contact_stiffness"]) == pb.parameters.contact_stiffness
    assert "contact_force_1_N" not in ds  # one variable per quantity


def test_a_schedules_element_voltages_are_each_segments_own():
    from frictionstage.schedule import DriveSchedule, simulate_schedule
    from frictionstage.simulate import element_voltages

    pb = Problem.from_preset("thesis").with_values({"solver.sample_interval": 1e-5})
    schedule = DriveSchedule.from_list(
        [{"cycles": 2, "drive": {"directions_deg": [60, 60, 60]}},
         {"duration": 1e-3, "rest": True},
         {"cycles": 2, "drive": {"directions_deg": [120, 120, 120], "amplitude": 100.0}}]
    )  # fmt: skip
    ds = simulate_schedule(pb, schedule)
    v = ds["element_voltage_V"]
    np.testing.assert_array_equal(v.values, element_voltages(ds).values)
    plan = schedule.plan(pb)
    for k, (_, drive) in enumerate(plan, start=1):
        here = ds["segment"].values == k
        t = ds.time.values[here]
        np.testing.assert_allclose(v.values[here], drive.voltages(pb.parameters, t), atol=1e-9)
    assert np.all(v.values[ds["segment"].values == 2] == 0.0)  # at rest


@pytest.mark.parametrize(
    "duration,match", [(-1.0, "duration"), (0.0, "duration"), (float("nan"), "duration")]
)
def test_bad_duration(thesis, duration, match):
    with pytest.raises(ParameterError, match=match):
        simulate(Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))), duration)


@pytest.mark.parametrize("rtol", [0.0, 1.0, -1e-3, 2.0, float("nan")])
def test_bad_tolerance(rtol):
    with pytest.raises(ParameterError, match="rtol"):
        SolverOptions(rtol=rtol)


def test_last_sample_kept_when_it_rounds_past_the_end(thesis):
    # 3 * 1e-4 = 3.0000000000000003e-4 > 3e-4: the sample at t_end must still be there
    ds = simulate(
        Problem(
            parameters=thesis,
            drive=EllipticalDrive((60, 60, 60)),
            solver=SolverOptions(sample_interval=1e-4),
        ),
        3e-4,
    )
    assert ds.sizes["time"] == 4
    np.testing.assert_allclose(ds.time.values, [0, 1e-4, 2e-4, 3e-4], rtol=1e-12)


def test_dc_drive_refuses_the_thesis_law(thesis):
    from frictionstage.drive import DCDrive

    with pytest.raises(ParameterError, match="friction: the thesis law has no stick state"):
        simulate(Problem(parameters=thesis, drive=DCDrive((0, 0, 0))), 1e-3)


def test_the_older_simulate_forms_warn_at_the_caller_and_run_the_same_problem(thesis):
    """``simulate(params, drive, duration, options=, model=)``, the same through
    ``simulate_result`` and ``as_problem``, and ``simulate(problem, drive, duration)`` each
    warn (naming what to use instead and the line that called them, not the package's) and
    run exactly what the Problem form runs."""
    from frictionstage import ModelOptions, simulate_result
    from frictionstage.simulate import as_problem, problem_of

    drive = EllipticalDrive((60, 60, 60))
    options = SolverOptions(sample_interval=5e-5)
    model = ModelOptions(vertical_damping=2e4)  # not the default: it must be carried
    problem = Problem(parameters=thesis, drive=drive, model=model, solver=options)
    new = simulate(problem, 2e-4)
    assert new.sizes["time"] == 5  # the options' sample interval

    legacy = r"simulate\(params, drive, duration, \.\.\.\) is deprecated: pass a Problem"
    with pytest.warns(DeprecationWarning, match=legacy) as record:
        old = simulate(thesis, drive, 2e-4, options=options, model=model)
    assert _where(record) == [__file__]
    np.testing.assert_array_equal(old.states.values, new.states.values)
    np.testing.assert_array_equal(old.time.values, new.time.values)
    assert problem_of(old) == problem_of(new)

    with pytest.warns(DeprecationWarning, match=r"simulate_result\(params, drive") as record:
        result = simulate_result(thesis, drive, 2e-4, options=options, model=model)
    assert _where(record) == [__file__]
    np.testing.assert_array_equal(result.to_dataset().states.values, new.states.values)

    with pytest.warns(DeprecationWarning, match=r"as_problem\(params, drive") as record:
        assert as_problem(thesis, drive, options=options, model=model) == problem
    assert _where(record) == [__file__]

    other = problem.replace(drive=EllipticalDrive((75, 135, 15)))
    with pytest.warns(
        DeprecationWarning, match=r"use simulate\(problem\.replace\(drive="
    ) as record:
        replaced = simulate(other, drive, 2e-4)
    assert _where(record) == [__file__]
    np.testing.assert_array_equal(replaced.states.values, new.states.values)


def test_the_older_names_warn_at_the_caller_and_are_their_replacements():
    """``SimulationOptions`` is :class:`SolverOptions`; ``DriveCoefficients(S, C, D, w)`` is
    ``HarmonicCoefficients(D, S, C, w)`` (another argument order)."""
    import frictionstage
    from frictionstage.drive import DriveCoefficients, HarmonicCoefficients

    with pytest.warns(DeprecationWarning, match="use frictionstage.SolverOptions") as record:
        assert frictionstage.SimulationOptions is SolverOptions
    assert _where(record) == [__file__]
    with pytest.warns(DeprecationWarning, match="use frictionstage.SolverOptions") as record:
        from frictionstage.simulate import SimulationOptions
    assert SimulationOptions is SolverOptions
    assert _where(record) == [__file__]

    rng = np.random.default_rng(7)
    s, c, d = (rng.uniform(-50.0, 50.0, (3, 3)) for _ in range(3))
    omega = np.array([6.0e3, 6.2e3, 6.4e3])
    with pytest.warns(DeprecationWarning, match=r"use HarmonicCoefficients\(offset, ") as record:
        coeffs = DriveCoefficients(s, c, d, omega)
    assert _where(record) == [__file__]
    want = HarmonicCoefficients(d, s, c, omega)
    assert isinstance(coeffs, HarmonicCoefficients)
    np.testing.assert_array_equal(coeffs.packed(), want.packed())
    np.testing.assert_array_equal(coeffs.offset, d)
    np.testing.assert_array_equal(coeffs.sin_amplitude[..., 0], s)
    np.testing.assert_array_equal(coeffs.cos_amplitude[..., 0], c)


def test_every_variable_of_a_run_carries_its_unit_and_each_raw_state_its_own():
    """Every data variable of a simulation has a ``units`` attribute; the raw states carry
    one unit per state (the ``state_unit`` coordinate), and those units agree with what the
    states are: the pose and velocity states equal the named outputs, the normal force
    states equal the contact forces [N], the LuGre bristle states are displacements."""

    pb = Problem.from_preset("thesis").with_values({"model.friction": "lugre"})
    ds = simulate(pb, 3e-4)
    missing = [v for v in ds.data_vars if "units" not in ds[v].attrs]
    assert missing == []
    unit = dict(zip(ds.state.values.tolist(), ds.state_unit.values.tolist(), strict=True))
    for name, out in (("x", "x_m"), ("theta", "theta_rad"), ("vx", "vx_m_s"),
                      ("omega", "omega_rad_s"), ("Fcz2", ("contact_force_N", 2))):  # fmt: skip
        var = ds[out] if isinstance(out, str) else ds[out[0]].sel(actuator=out[1])
        np.testing.assert_allclose(ds["states"].sel(state=name), var, rtol=0, atol=1e-12)
        assert unit[name] == var.attrs["units"].replace(" ", "")
    assert unit["z11"] == "m" and unit["v23"] == "m/s" and unit["Fcm31"] == "N"
    assert unit["bristle_x1"] == "m" and unit["bristle_y3"] == "m"
    assert ds["contact"].attrs["flag_values"] == [0, 1, 2]
    kinds = ds["event_kind"].attrs["flag_meanings"].split()
    assert len(kinds) == len(ds["event_kind"].attrs["flag_values"])


@pytest.mark.parametrize("law", ["thesis", "regularized", "stick-slip", "lugre"])
def test_the_friction_forces_of_a_run_are_its_laws_kernel_at_each_sample(law):
    """``tangential_force_N`` (the law's array form) equals the compiled kernel called one
    contact at a time on the same samples: zero off contact, NaN while sticking."""
    from frictionstage.simulate import contact_slip, problem_of

    pb = Problem.from_preset("thesis").with_values(
        {"model.friction": law, "drive.directions_deg": [75.0, 135.0, 15.0],
         "solver.sample_interval": 2e-5}
    )  # fmt: skip
    ds = simulate(pb, 3e-3)
    f = ds["tangential_force_N"]
    assert f.dims == ("time", "actuator", "xy") and f.attrs["units"] == "N"
    law_obj = problem_of(ds).model.law(pb.parameters)
    slip = contact_slip(ds).values
    fz = ds["contact_force_N"].values
    mode = ds["contact"].values
    names = list(ds.state.values)
    states = None
    if law_obj.state_names:
        cols = [[names.index(f"{s}{j + 1}") for s in law_obj.state_names] for j in range(3)]
        states = np.stack([ds["states"].values[:, c] for c in cols], axis=1)
    in_contact = 0
    for k in range(0, ds.sizes["time"]):
        for j in range(3):
            if mode[k, j] == 1:
                z = None if states is None else states[k, j]
                expected = law_obj.force(slip[k, j], fz[k, j], z)[0]
                np.testing.assert_allclose(f.values[k, j], expected, rtol=1e-12, atol=1e-12)
                in_contact += 1
            elif mode[k, j] == 2:
                assert np.all(np.isnan(f.values[k, j]))
            else:
                assert np.all(f.values[k, j] == 0.0)
    assert in_contact > 50
