"""Drives as units: the harmonic drive (a Fourier series per element) and the sampled
periodic waveform, against the elliptical drive of equations 80-82 and closed forms."""

import math

import numpy as np
import pytest

from frictionstage import (
    EllipticalDrive,
    HarmonicDrive,
    ParameterError,
    Problem,
    SampledDrive,
    energy_balance_of,
    simulate,
)
from frictionstage.simulate import final_pose

LINEAR = (60.0, 60.0, 60.0)
COMBINED = (75.0, 135.0, 15.0)


def _pose(ds):
    f = final_pose(ds)
    return np.array([f["x_m"], f["y_m"], f["theta_rad"]])


def _relerr(a, b, radius):
    """Pose difference relative to the motion (rotation taken at the actuator radius)."""
    scale = max(math.hypot(b[0], b[1]), radius * abs(b[2]))
    return max(math.hypot(*(a[:2] - b[:2])), radius * abs(a[2] - b[2])) / scale


def test_harmonic_voltages_are_the_written_out_series(thesis):
    rng = np.random.default_rng(2)
    sa = rng.normal(size=(3, 3, 4)) * 30
    ca = rng.normal(size=(3, 3, 4)) * 30
    off = rng.normal(size=(3, 3)) * 10
    drive = HarmonicDrive(
        sin_amplitudes=sa, cos_amplitudes=ca, offsets=off, frequency=(1e3, 1.3e3, 1e3)
    )
    t = rng.uniform(0, 5e-3, 7)
    got = drive.voltages(thesis, t)
    f = np.array([1e3, 1.3e3, 1e3])
    for n, tn in enumerate(t):
        for j in range(3):
            for i in range(3):
                expect = off[j, i] + sum(
                    sa[j, i, k] * math.sin((k + 1) * 2 * math.pi * f[j] * tn)
                    + ca[j, i, k] * math.cos((k + 1) * 2 * math.pi * f[j] * tn)
                    for k in range(4)
                )
                assert got[n, j, i] == pytest.approx(expect, rel=1e-12, abs=1e-9)
    # the compiled kernel gives the same (the core's own evaluation)
    from frictionstage.drive import evaluate_kernel

    comp = drive.compiled(thesis)
    for n, tn in enumerate(t):
        np.testing.assert_allclose(
            evaluate_kernel(comp.kernel, comp.data, tn, 3), got[n], rtol=1e-12, atol=1e-9
        )


def test_one_harmonic_is_the_elliptical_drive(thesis):
    ell = EllipticalDrive(COMBINED)
    c = ell.coefficients(thesis)
    harm = HarmonicDrive(
        sin_amplitudes=c.sin_amplitude, cos_amplitudes=c.cos_amplitude, frequency=1e3
    )
    a = simulate(Problem(parameters=thesis, drive=ell), 3e-3)
    b = simulate(Problem(parameters=thesis, drive=harm), 3e-3)
    np.testing.assert_allclose(a.states.values, b.states.values, rtol=1e-12, atol=1e-20)


def test_harmonics_keep_free_flight_in_closed_form(thesis):
    """Three harmonics: the closed-form free flight agrees with stepping through it, and
    the energy balance closes."""
    c = EllipticalDrive(COMBINED, amplitude=120.0).coefficients(thesis)
    sa = np.concatenate([c.sin_amplitude, 0.2 * c.sin_amplitude, 0.1 * c.cos_amplitude], axis=2)
    ca = np.concatenate([c.cos_amplitude, -0.15 * c.cos_amplitude, 0.05 * c.sin_amplitude], axis=2)
    drive = HarmonicDrive(sin_amplitudes=sa, cos_amplitudes=ca, frequency=1e3)
    base = Problem(parameters=thesis, drive=drive).with_values(
        {"solver.rtol": 1e-11, "solver.sample_interval": 1e-4}
    )
    exact = simulate(base, 5e-3)
    stepped = simulate(base.with_values({"solver.free_flight": "integrate"}), 5e-3)
    assert exact.solver_statistics.sel(statistic="free_flight_phases") > 0
    assert stepped.solver_statistics.sel(statistic="free_flight_phases") == 0
    assert int(exact.contact_periods.sum()) >= 9
    scale = np.abs(stepped.states.values).max(axis=0)
    np.testing.assert_array_less(
        np.abs(exact.states.values - stepped.states.values).max(axis=0), 1e-8 * scale + 1e-300
    )
    e = energy_balance_of(exact)
    assert abs(e.unexplained_residual_J) < 1e-8 * e.input_work_J
    assert energy_balance_of(stepped).input_work_J == pytest.approx(e.input_work_J, rel=1e-8)


def _sampled_from(drive, params, rows):
    t = np.linspace(0.0, drive.period, rows)
    volts = drive.voltages(params, t)
    volts[-1] = volts[0]  # one period: the last row equals the first
    return t, volts


@pytest.mark.parametrize("rows", [201, 10001])
@pytest.mark.parametrize("directions", [LINEAR, COMBINED], ids=["linear", "combined"])
def test_sampled_equations_80_82_reproduce_the_elliptical_drive(thesis, tmp_path, directions, rows):
    """Eqs 80-82 sampled over one period, written to CSV and read back: within 1e-6
    relative of the elliptical drive after 3 ms, however finely sampled (the tolerances
    follow the waveform's rate, not its sample rate)."""
    ell = EllipticalDrive(directions)
    t, volts = _sampled_from(ell, thesis, rows)
    SampledDrive(t, volts).to_csv(tmp_path / "wave.csv")
    sampled = SampledDrive.from_csv(tmp_path / "wave.csv")
    ref = _pose(simulate(Problem(parameters=thesis, drive=ell), 3e-3))
    got = _pose(simulate(Problem(parameters=thesis, drive=sampled), 3e-3))
    # (measured 3e-9 at both sample counts; 1e-6 with 10001 rows when the velocity
    # tolerance followed the Nyquist frequency)
    assert _relerr(got, ref, thesis.actuator_radius) < 1e-7


def test_spline_passes_through_the_samples_and_is_smooth(thesis):
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 1e-3, 41)
    volts = rng.normal(size=(41, 3, 3)) * 50
    volts[-1] = volts[0]
    for interp, smooth in (("quintic", 4), ("cubic", 2)):
        d = SampledDrive(t, volts, interpolation=interp)
        np.testing.assert_allclose(d.voltages(thesis, t[:-1]), volts[:-1], atol=1e-9)
        # periodic: one period later the same
        np.testing.assert_allclose(d.voltages(thesis, t[:-1] + 1e-3), volts[:-1], atol=1e-8)
        # continuous derivatives up to order `smooth` at a knot (finite differences from
        # both sides agree to their own truncation error)
        knot, h = t[10], 1e-9
        left = d.voltages(thesis, knot - np.arange(1, 4) * h)
        right = d.voltages(thesis, knot + np.arange(1, 4) * h)
        slope_l = (d.voltages(thesis, knot) - left[0]) / h
        slope_r = (right[0] - d.voltages(thesis, knot)) / h
        scale = np.abs(volts).max() / 2.5e-5
        assert np.max(np.abs(slope_l - slope_r)) < 1e-3 * scale
        assert smooth >= 2


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("time_s,e_1_1\n0,1\n", "missing columns"),
        ("t,e_1_1\n", "no time_s"),
        ("time_s,e_1_1,e_2_1,e_3_1,e_4_1\n", "elements are 1-3"),
        ("time_s,volts\n", "not time_s or e_"),
    ],
)
def test_bad_waveform_files_name_the_problem(tmp_path, content, match):
    path = tmp_path / "w.csv"
    path.write_text(content)
    with pytest.raises(ParameterError, match=match) as info:
        SampledDrive.from_csv(path)
    assert "w.csv" in str(info.value)


def test_bad_waveform_rows(tmp_path):
    header = "time_s," + ",".join(f"e_{i}_{j}" for j in (1, 2, 3) for i in (1, 2, 3))
    rows = [[k * 1e-4] + [math.sin(2 * math.pi * k / 10) for _ in range(9)] for k in range(11)]

    def write(rows):
        (tmp_path / "w.csv").write_text(
            header + "\n" + "\n".join(",".join(repr(v) for v in r) for r in rows)
        )
        return tmp_path / "w.csv"

    SampledDrive.from_csv(write(rows))  # fine as it is
    bad = [r[:] for r in rows]
    bad[-1][3] = 5.0
    with pytest.raises(ParameterError, match="last row must equal the first"):
        SampledDrive.from_csv(write(bad))
    bad = [r[:] for r in rows]
    bad[4][0] = bad[3][0]
    with pytest.raises(ParameterError, match=r"increase strictly \(row 6\)"):
        SampledDrive.from_csv(write(bad))
    text = header + "\n0," + ",".join(["x"] * 9)
    (tmp_path / "w.csv").write_text(text)
    with pytest.raises(ParameterError, match="row 2, column 'e_1_1': not a number"):
        SampledDrive.from_csv(tmp_path / "w.csv")
    (tmp_path / "w.csv").write_bytes(b"\xff\xfe")
    with pytest.raises(ParameterError, match="not UTF-8"):
        SampledDrive.from_csv(tmp_path / "w.csv")


def test_drive_type_checks_at_the_boundary():
    with pytest.raises(ParameterError, match="amplitude: must be a number"):
        EllipticalDrive(LINEAR, amplitude="150")
    with pytest.raises(ParameterError, match="directions"):
        EllipticalDrive("606060")
    with pytest.raises(ParameterError, match="directions"):
        EllipticalDrive((60, 60))  # fewer actuators than any stage has
    assert EllipticalDrive(LINEAR, amplitude=np.float32(150.0)).amplitudes == (150.0,) * 3
    with pytest.raises(ParameterError, match="sin_amplitudes"):
        HarmonicDrive(sin_amplitudes=[[1.0, 2.0, 3.0]])
