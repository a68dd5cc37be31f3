"""The batch API: grids, serial and pooled runs, per-run errors, symmetry through a sweep."""

import math
import warnings

import numpy as np
import pytest

from frictionstage.drive import EllipticalDrive
from frictionstage.params import ParameterError
from frictionstage.problem import Problem, SolverOptions
from frictionstage.simulate import simulate
from frictionstage.sweep import Case, as_grid, grid, simulate_batch

SHORT = 2e-3  # two drive cycles
FINAL = ("x_m", "y_m", "theta_rad", "vx_m_s", "vy_m_s", "omega_rad_s")
COMPARED = (*FINAL, "direction_deg", "contact_periods", "steps", "rhs_evaluations", "error")


def _where(record):
    """The files named by the package's deprecation warnings among those recorded."""
    return [w.filename for w in record if str(w.message).startswith("frictionstage.")]


def _same_runs(a, b):
    """Two batch results with the same numbers and the same run coordinates."""
    for name in COMPARED:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    assert sorted(a.coords) == sorted(b.coords)
    for name in a.coords:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_grid_shape_and_order(thesis):
    g = grid(
        Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))),
        kz=[5e6, 1e7, 2e7],
        directions_deg=[(60, 60, 60), (75, 135, 15)],
    )
    assert g.shape == (3, 2)
    assert len(g) == 6
    # Thesis symbols resolve to field names; the last axis varies fastest.
    assert list(g.axes) == ["contact_stiffness", "directions_deg"]
    assert [c.params.contact_stiffness for c in g] == [5e6, 5e6, 1e7, 1e7, 2e7, 2e7]
    assert g[1].drive.directions_deg == (75.0, 135.0, 15.0)
    assert g[1].values == {"contact_stiffness": 5e6, "directions_deg": (75, 135, 15)}
    # Fields not swept keep the base values.
    assert g[5].params.gap == thesis.gap
    assert g[5].drive.amplitudes == (150.0, 150.0, 150.0)


def test_batch_coordinates_select_and_unstack(thesis, tmp_path):
    g = grid(
        Problem(parameters=thesis, drive=EllipticalDrive((75, 135, 15))),
        amplitude=[100.0, 150.0],
        gap=[1e-5, 2e-5],
    )
    ds = simulate_batch(g, SHORT, processes=1)
    assert ds.sizes == {"run": 4, "actuator": 3}
    np.testing.assert_array_equal(ds.case, np.arange(4))
    np.testing.assert_array_equal(ds.amplitude, [100.0, 100.0, 150.0, 150.0])
    assert ds.amplitude.attrs["units"] == "V"
    assert ds.gap.attrs["units"] == "m"
    one = ds.sel(amplitude=150.0).sel(gap=1e-5)  # each varied coordinate has an index
    direct = simulate(
        Problem(parameters=thesis, drive=EllipticalDrive((75, 135, 15))), SHORT, keep_samples=False
    )
    assert float(one.x_m) == float(direct.x_m[-1])
    assert float(one.theta_rad) == float(direct.theta_rad[-1])
    grid_view = as_grid(ds)
    assert grid_view.x_m.dims == ("amplitude", "gap")
    ds.to_netcdf(tmp_path / "batch.nc", engine="h5netcdf")  # no workaround needed
    import xarray as xr

    back = xr.open_dataset(tmp_path / "batch.nc", engine="h5netcdf")
    np.testing.assert_array_equal(back.x_m.values, ds.x_m.values)
    np.testing.assert_array_equal(back.amplitude.values, ds.amplitude.values)
    assert set(ds.error.values) == {""}
    assert (ds.contact_periods.sel(gap=1e-5) > 0).all()
    assert (ds.contact_periods.sel(amplitude=100.0).sel(gap=2e-5) == 0).all()  # out of reach
    assert (ds.steps.sel(gap=1e-5) > 0).all()  # the others fly free: exact, no steps
    assert "wall_time_s" in ds  # recorded; its size belongs to benchmarks/
    assert np.all(np.isfinite(ds.balance_residual_J))
    expected = math.degrees(math.atan2(float(one.y_m), float(one.x_m)))
    assert float(one.direction_deg) == pytest.approx(expected)


def test_tuple_axis_is_a_label_and_per_actuator_numbers(thesis):
    g = grid(
        Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))),
        directions_deg=[(60, 60, 60), (75, 135, 15)],
    )
    ds = simulate_batch(g, 1e-3, processes=1)
    assert list(ds.directions_deg.values) == ["60,60,60", "75,135,15"]
    np.testing.assert_array_equal(ds.directions_deg_per_actuator.isel(run=1), [75, 135, 15])
    assert float(ds.sel(directions_deg="75,135,15").x_m) == float(ds.x_m[1])


def test_serial_and_pool_are_identical(thesis):
    g = grid(
        Problem(parameters=thesis, drive=EllipticalDrive((75, 135, 15))),
        directions_deg=[(60, 60, 60), (90, 210, 330), (75, 135, 15)],
        friction_coefficient=[0.1, 0.2],
    )
    serial = simulate_batch(g, SHORT, processes=1)
    pooled = simulate_batch(g, SHORT, processes=2)
    assert pooled.attrs["processes"] == 2
    for name in (*FINAL, "contact_periods", "steps", "rhs_evaluations", "error"):
        np.testing.assert_array_equal(serial[name].values, pooled[name].values, err_msg=name)


class BrokenDrive(EllipticalDrive):
    """A drive that fails when the run asks for its voltages (top level: it must pickle)."""

    def compiled(self, params):
        raise RuntimeError("broken drive for the test")


@pytest.mark.parametrize("processes", [1, 2])
def test_failed_run_is_reported_and_others_complete(thesis, processes):
    cases = [
        Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))),
        Problem(parameters=thesis, drive=BrokenDrive((60, 60, 60))),
        Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))),
    ]
    ds = simulate_batch(cases, SHORT, processes=processes)
    errors = list(ds.error.values)
    assert errors == ["", "RuntimeError: broken drive for the test", ""]
    assert ds.attrs["failed_runs"] == 1
    assert np.isnan(ds.x_m[1]) and np.all(ds.contact_periods[1] == -1)
    assert int(ds.steps[1]) == -1
    assert float(ds.x_m[0]) > 0 and float(ds.x_m[0]) == float(ds.x_m[2])


def test_solver_failure_is_reported(thesis):
    # A step limit far below what the run needs makes simulate raise in every run.
    g = grid(
        Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))), amplitude=[100.0, 150.0]
    )
    ds = simulate_batch(g, SHORT, processes=1, options=SolverOptions(max_steps=5))
    assert all("more steps than allowed" in e for e in ds.error.values)
    assert np.all(np.isnan(ds.x_m))


def test_a_list_of_problems_labels_what_differs(thesis):
    cases = [
        Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))),
        Problem(parameters=thesis.replace(gap=2e-5), drive=EllipticalDrive((60, 60, 60))),
        Case(Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60), amplitude=120.0))),
    ]
    ds = simulate_batch(cases, 1e-3, processes=1)
    # what differs is labelled by its path in the problem
    assert "parameters.gap" in ds.coords and "drive.amplitude" in ds.coords
    assert "parameters.contact_stiffness" not in ds.coords
    np.testing.assert_array_equal(ds["drive.amplitude"], [150.0, 150.0, 120.0])


def test_bad_axis_name_is_named(thesis):
    with pytest.raises(ParameterError, match="contact_stifness") as info:
        grid(
            Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60))), contact_stifness=[1e7]
        )
    assert "contact_stiffness" in str(info.value)  # the valid names are listed


def test_bad_values_rejected_up_front(thesis):
    drive = EllipticalDrive((60, 60, 60))
    with pytest.raises(ParameterError, match="contact_stiffness"):
        grid(Problem(parameters=thesis, drive=drive), contact_stiffness=[1e7, -1.0])
    with pytest.raises(ParameterError, match="frequency"):
        grid(Problem(parameters=thesis, drive=drive), frequency=[0.0])
    with pytest.raises(ParameterError, match="gap"):
        grid(Problem(parameters=thesis, drive=drive), gap=[])
    with pytest.raises(ParameterError, match="duration"):
        simulate_batch([Problem(parameters=thesis, drive=drive)], -1.0)
    with pytest.raises(ParameterError, match="processes"):
        simulate_batch([Problem(parameters=thesis, drive=drive)], 1e-3, processes=0)
    with pytest.raises(ParameterError, match="backend"):
        simulate_batch([Problem(parameters=thesis, drive=drive)], 1e-3, backend="slurm")
    with pytest.raises(ParameterError, match=r"cases\[1\]"):
        simulate_batch([Problem(parameters=thesis, drive=drive), drive], 1e-3)


def test_dask_missing_gives_install_hint(thesis):
    # Only the error path is tested: dask is an optional dependency, not installed here.
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("dask is installed")
    with pytest.raises(ParameterError, match=r"pip install frictionstage\[distributed\]"):
        simulate_batch(
            [Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60)))], 1e-3, backend="dask"
        )


def test_rotating_drive_by_120_degrees_rotates_the_motion(thesis):
    # Actuator j stands at 120 (j - 1) deg and the tripods are three-fold symmetric, so
    # turning every ellipse by +120 deg and handing actuator j the (turned) direction of
    # actuator j - 1 is the same experiment seen turned by 120 deg.
    base = (75.0, 135.0, 15.0)
    turned = tuple((base[(j - 1) % 3] + 120.0) % 360.0 for j in range(3))
    cases = [
        Problem(parameters=thesis, drive=EllipticalDrive(base)),
        Problem(parameters=thesis, drive=EllipticalDrive(turned)),
    ]
    # Tight tolerance: the two runs take different steps, so they agree to the tolerance.
    ds = simulate_batch(cases, 3e-3, processes=1, options=SolverOptions(rtol=1e-11))
    x0, y0 = float(ds.x_m[0]), float(ds.y_m[0])
    c, s = math.cos(math.radians(120.0)), math.sin(math.radians(120.0))
    size = math.hypot(x0, y0)
    assert size > 1e-7
    assert float(ds.x_m[1]) == pytest.approx(c * x0 - s * y0, abs=1e-9 * size)
    assert float(ds.y_m[1]) == pytest.approx(s * x0 + c * y0, abs=1e-9 * size)
    theta = float(ds.theta_rad[0])
    assert float(ds.theta_rad[1]) == pytest.approx(theta, rel=1e-9)
    np.testing.assert_array_equal(ds.contact_periods[0], ds.contact_periods[1])


def test_model_options_and_dotted_paths_are_axes(thesis):
    """Any problem field varies, the friction law included (a batch of one friction law
    against another shows the laws' difference)."""

    base = Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60)))
    g = grid(base, {"model.friction": ["thesis", "stick-slip"], "drive.amplitude": [150.0]})
    assert g.shape == (2, 1)
    assert g[1].problem.model.friction_name == "stick-slip"
    ds = simulate_batch(g, SHORT, processes=1)
    assert list(ds["model.friction"].values) == ["thesis", "stick-slip"]
    direct = simulate(g[1].problem, SHORT, keep_samples=False)
    assert float(ds.x_m[1]) == float(direct.x_m[-1])
    assert float(ds.x_m[0]) != float(ds.x_m[1])


def test_a_batch_run_is_a_study_case(thesis):
    """The batch's numbers are the study engine's for the same case, output for output."""
    from frictionstage.study.results import OUTPUTS, run_case

    problem = Problem(parameters=thesis, drive=EllipticalDrive((75, 135, 15)))
    ds = simulate_batch([problem], SHORT, processes=1)
    case = run_case(problem, {}, SHORT)
    for out in OUTPUTS:
        if out.name in ("attempts", "wall_time_s"):
            continue
        got = ds[out.name].values[0]
        want = np.asarray(case[out.name])
        got = got[: want.size] if want.ndim else got
        np.testing.assert_array_equal(got, want, err_msg=out.name)
        assert ds[out.name].attrs.get("units", "") == out.units


@pytest.mark.slow  # starts a dask cluster on 127.0.0.1
def test_dask_backend_gives_the_serial_numbers(thesis):
    pytest.importorskip("dask.distributed")
    g = grid(
        Problem(parameters=thesis, drive=EllipticalDrive((75, 135, 15))), amplitude=[100.0, 150.0]
    )
    serial = simulate_batch(g, SHORT, processes=1)
    on_dask = simulate_batch(g, SHORT, processes=2, backend="dask")
    assert "dask" in on_dask.attrs["scheduler"]
    for name in (*FINAL, "contact_periods", "steps", "error"):
        np.testing.assert_array_equal(serial[name].values, on_dask[name].values, err_msg=name)


def test_an_output_a_worker_cannot_load_is_left_out_with_a_warning_not_a_crash(thesis):
    """A registered output defined inside a function cannot reach a worker process: the
    pooled batch runs without it and says so; in this process it is computed."""
    from frictionstage.study import results

    def local_output(case):
        return 1.5

    results.register_output("local_output_for_the_test", units="1")(local_output)
    try:
        problem = Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60)))
        with pytest.warns(UserWarning, match="local_output_for_the_test"):
            pooled = simulate_batch([problem, problem], 1e-3, processes=2)
        assert set(pooled.error.values) == {""}
        assert "local_output_for_the_test" not in pooled
        serial = simulate_batch([problem], 1e-3, processes=1)
        assert float(serial["local_output_for_the_test"][0]) == 1.5
    finally:
        results.DERIVED.pop("local_output_for_the_test", None)


def test_a_bad_dask_address_is_named(thesis):
    drive = EllipticalDrive((60, 60, 60))
    for bad in ("", "local", "-x"):
        with pytest.raises(ParameterError, match="address"):
            simulate_batch(
                [Problem(parameters=thesis, drive=drive)], 1e-3, backend="dask", address=bad
            )


def test_the_current_case_and_grid_forms_do_not_warn(thesis):
    problem = Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60)))
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        assert Case(problem, {"drive.amplitude": 150.0}).values == {"drive.amplitude": 150.0}
        assert Case(problem, values={"a": 1}).problem == problem
        assert Case(problem).values == {}
        assert len(grid(problem, {"drive.amplitude": [100.0, 150.0]}, gap=[1e-5])) == 2


def test_the_older_case_forms_warn_at_the_caller_and_make_the_same_case(thesis):
    """``Case(params, drive, values)`` and ``Case(problem, drive, values)`` warn, naming the
    current form and the caller's line, and are the case of the Problem form; a batch of
    them runs what the batch of the current cases runs."""
    drive = EllipticalDrive((60, 60, 60), amplitude=120.0)
    problem = Problem(parameters=thesis, drive=drive)
    values = {"drive.amplitude": 120.0}
    new = Case(problem, values)
    legacy = r"sweep\.Case\(params, drive, \.\.\.\) is deprecated: use Case\(Problem\(parameters="
    with pytest.warns(DeprecationWarning, match=legacy) as record:
        old = Case(thesis, drive, values)
    assert _where(record) == [__file__]
    assert old == new and old.problem == problem and old.values == values
    other = Problem(parameters=thesis, drive=EllipticalDrive((75, 135, 15)))
    with pytest.warns(DeprecationWarning, match=r"use Case\(problem\.replace\(drive=") as record:
        replaced = Case(other, drive, values)
    assert _where(record) == [__file__]
    assert replaced == new
    with pytest.warns(DeprecationWarning, match=r"sweep\.Case\(params, drive"):
        with pytest.raises(ParameterError, match="drive: expected a DriveSignal"):
            Case(thesis)
    _same_runs(
        simulate_batch([old, replaced], SHORT, processes=1),
        simulate_batch([new, new], SHORT, processes=1),
    )


def test_the_older_grid_forms_warn_at_the_caller_and_make_the_same_grid(thesis):
    """``grid(params, drive, ...)`` and ``grid(problem, drive, ...)`` warn, naming the
    current form and the caller's line, and build the grid of the Problem form: the same
    cases, axes and paths, and the same batch."""
    drive = EllipticalDrive((75, 135, 15))
    problem = Problem(parameters=thesis, drive=drive)
    new = grid(problem, amplitude=[100.0, 150.0], gap=[1e-5, 2e-5])
    legacy = r"sweep\.grid\(params, drive, \.\.\.\) is deprecated: use grid\(Problem\(parameters="
    with pytest.warns(DeprecationWarning, match=legacy) as record:
        old = grid(thesis, drive, amplitude=[100.0, 150.0], gap=[1e-5, 2e-5])
    assert _where(record) == [__file__]
    assert old == new
    other = Problem(parameters=thesis, drive=EllipticalDrive((60, 60, 60)))
    with pytest.warns(DeprecationWarning, match=r"use grid\(problem\.replace\(drive=") as record:
        replaced = grid(other, drive, amplitude=[100.0, 150.0], gap=[1e-5, 2e-5])
    assert _where(record) == [__file__]
    assert replaced == new and new.shape == (2, 2)
    with pytest.raises(ParameterError, match="base: expected a Problem"):
        grid(thesis, amplitude=[100.0])  # a StageParameters without its drive
    _same_runs(simulate_batch(old, SHORT, processes=1), simulate_batch(new, SHORT, processes=1))


def test_pairs_in_a_batch_warn_once_at_the_caller_and_run_the_problems(thesis):
    """A batch of ``(StageParameters, DriveSignal)`` pairs warns once, naming the current
    form and the caller's line, and gives the numbers and labels of the batch of the same
    problems."""
    pairs = [
        (thesis, EllipticalDrive((60, 60, 60))),
        (thesis.replace(gap=2e-5), EllipticalDrive((75, 135, 15))),
    ]
    problems = [Problem(parameters=p, drive=d) for p, d in pairs]
    legacy = r"simulate_batch with \(StageParameters, DriveSignal\) pairs is deprecated: pass Pr"
    with pytest.warns(DeprecationWarning, match=legacy) as record:
        old = simulate_batch(pairs, SHORT, processes=1)
    assert _where(record) == [__file__]  # once for the batch, at this line
    new = simulate_batch(problems, SHORT, processes=1)
    _same_runs(old, new)
    assert "parameters.gap" in old.coords and "drive.directions_deg" in old.coords
    with pytest.warns(DeprecationWarning, match="pairs is deprecated"):
        with pytest.raises(ParameterError, match=r"cases\[1\]"):
            simulate_batch([pairs[0], (pairs[0][1], thesis)], SHORT, processes=1)
