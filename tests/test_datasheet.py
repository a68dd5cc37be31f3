"""The datasheet's figures against independent measurements and closed forms."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from frictionstage import Problem, energy_balance_of, simulate
from frictionstage.cli import main
from frictionstage.datasheet import held_force, steady_motion
from frictionstage.datasheet.holding import _holding
from frictionstage.datasheet.measure import axis_directions, element_voltage_peaks
from frictionstage.datasheet.sheet import _force_curve
from frictionstage.params import ParameterError

SETTLE, MEASURE = 4, 4


@pytest.fixture(scope="module")
def thesis():
    return Problem.from_preset("thesis")


@pytest.fixture(scope="module")
def curve(thesis):
    return _force_curve(thesis, "x", 5, SETTLE, MEASURE, lambda: None)


def _no_tick():
    return None


def test_no_load_velocity_is_simulates_displacement_per_cycle(thesis):
    """The same run through simulate: the pose at whole cycles from its samples."""
    m = steady_motion(thesis, axis_directions(thesis, 30.0), settle_cycles=SETTLE,
                      measure_cycles=MEASURE)  # fmt: skip
    period = m.period
    pb = thesis.replace(
        drive=thesis.drive.steered(axis_directions(thesis, 30.0), thesis.drive.amplitudes),
        solver=thesis.solver.replace(sample_interval=period / 4),
    )
    ds = simulate(pb, (SETTLE + MEASURE) * period)
    t = ds.time.values
    i, j = (int(np.argmin(np.abs(t - k * period))) for k in (SETTLE, SETTLE + MEASURE))
    for name, k in (("x_m", 0), ("y_m", 1)):
        x = ds[name].values
        expected = (x[j] - x[i]) / (t[j] - t[i])
        assert m.velocity[k] == pytest.approx(expected, rel=1e-7)
    # the direction steered is the direction moved
    assert math.degrees(math.atan2(m.velocity[1], m.velocity[0])) == pytest.approx(30.0, abs=1e-6)
    assert m.converged and m.startup_cycles is not None and 1 <= m.startup_cycles <= SETTLE


def test_power_is_force_times_velocity_by_the_energy_balance(thesis, curve):
    """Over whole steady cycles the stored energy returns: the electrical input the
    datasheet reports, less everything the energy balance dissipates over the same window
    of a run of simulate, is the load's power F v."""
    k = 2
    load, v = curve["load"][k], curve["velocity"][k]
    period = thesis.drive.period
    pb = thesis.replace(model=thesis.model.replace(external_load=(-load, 0.0, 0.0)))
    early, late = (energy_balance_of(simulate(pb, n * period)) for n in (SETTLE, SETTLE + MEASURE))
    window = MEASURE * period
    dissipated = (late.dissipated_total_J - early.dissipated_total_J) / window
    assert abs(late.stored_change_J - early.stored_change_J) < 1e-9 * dissipated * window
    assert curve["input_power_W"][k] - dissipated == pytest.approx(load * v, rel=1e-4)
    assert curve["output_power_W"][k] == pytest.approx(load * v, rel=1e-12)


def test_efficiency_is_at_most_one(curve):
    eff = np.asarray(curve["efficiency"])
    assert np.all(eff <= 1.0)
    assert curve["max_efficiency"] > 0.0
    # positive below the stall, negative beyond it (the load drives the stage back)
    f = np.asarray(curve["load"])
    assert np.all(eff[(f > 0) & (f < curve["stall"] * 0.99)] > 0)
    assert np.all(eff[f > curve["stall"] * 1.01] < 0)


def test_stall_force_is_the_held_stage_force(curve):
    held = curve["held_stage"]
    assert abs(held["force"] - curve["stall"]) <= 0.02 * curve["stall"]
    assert held["stage_speed_m_s"] < 1e-6 * held["tip_slip_speed_m_s"]
    # the velocity at the reported stall is zero (it is a measured root)
    k = int(np.argmin(np.abs(np.asarray(curve["load"]) - curve["stall"])))
    assert abs(curve["velocity"][k]) < 1e-5 * curve["no_load_velocity"]


def test_maximum_power_lies_between_no_load_and_stall(curve):
    p = np.asarray(curve["output_power_W"])
    assert curve["max_output_power_W"] == pytest.approx(p.max())
    assert 0.0 < curve["load_at_max_power"] < curve["stall"]
    # a vendor's rule of thumb: no more than the stall force times the no-load velocity
    assert curve["max_output_power_W"] <= curve["stall"] * curve["no_load_velocity"]


def test_regularized_curve_is_monotonic_and_stall_within_the_coulomb_bounds(thesis):
    pb = thesis.replace(model=thesis.model.replace(friction="regularized"))
    c = _force_curve(pb, "x", 5, SETTLE, MEASURE, _no_tick)
    v = np.asarray(c["velocity"])
    assert np.all(np.diff(v) < 0)
    held = held_force(pb, "x", settle_cycles=SETTLE, measure_cycles=MEASURE)
    coulomb = held.friction_coefficient * held.normal_force
    assert coulomb > 0 and held.viscous_bound > 0
    assert coulomb <= c["stall"] <= coulomb + held.viscous_bound


def test_torque_stall_is_the_held_stage_torque(thesis):
    c = _force_curve(thesis, "theta", 4, SETTLE, MEASURE, _no_tick)
    assert abs(c["held_stage"]["force"] - c["stall"]) <= 0.02 * c["stall"]
    assert c["load_unit"] == "N m" and c["velocity_unit"] == "rad/s"


def test_law_without_stick_says_it_cannot_hold(thesis):
    out = _holding(thesis, ("thesis", "regularized"), _no_tick)
    for name in ("thesis", "regularized"):
        assert out[name]["holds"] is False
        assert "cannot hold" in out[name]["statement"]


def test_peak_element_voltage_of_the_thesis_drive(thesis):
    """Closed form: the voltages are A J0^-1 (-a_r cos(phi) e_dir + sin(phi) e_z); their
    peak is A times the largest norm of the rows of [J0^-1 e_dir, J0^-1 e_z]."""
    from frictionstage.kinematics import thesis_jacobian

    params = thesis.parameters
    jinv = np.linalg.inv(thesis_jacobian(params.element_positions(), params.tip_length))
    amp, ratio, w = 150.0, 2.0, 2 * math.pi * 1e3
    peaks = []
    for deg in (0.0, 45.0, 90.0):
        lateral = ratio * (math.cos(math.radians(deg)) * jinv[:, 0]
                           + math.sin(math.radians(deg)) * jinv[:, 1])  # fmt: skip
        peaks.append(np.max(np.hypot(lateral, jinv[:, 2])) * amp)
        got = element_voltage_peaks(thesis, thesis.drive.steered((deg,) * 3, amp))
        assert got["peak_element_voltage_V"] == pytest.approx(peaks[-1], rel=1e-6)
        assert got["peak_voltage_rate_V_s"] == pytest.approx(peaks[-1] * w, rel=1e-5)
    assert max(peaks) > 2 * amp  # the element sees more than the drive amplitude


def test_element_current_and_reactive_power_of_a_sinusoidal_drive(thesis):
    """Each element voltage of the elliptical drive is a sinusoid V_e sin(w t + p_e):
    a capacitance C0 draws a peak current C0 w max V_e and, per element, an apparent (all
    reactive) power C0 w V_e^2 / 2; the sum over the 3 N elements is the total.  The
    capacitance scales them linearly and moves no voltage."""
    pb = thesis.with_values({"parameters.element_capacitance": 1.5e-6})
    drive = pb.drive.steered((30.0,) * 3, 150.0)
    w = 2 * math.pi * 1e3
    t = np.arange(64) / 64e3
    # a sinusoid's amplitude is sqrt(2) times its rms over a period (exact on 64 samples)
    amplitudes = np.sqrt(2 * np.mean(drive.voltages(pb.parameters, t) ** 2, axis=0))
    got = element_voltage_peaks(pb, drive)
    c0 = 1.5e-6
    assert got["peak_element_current_A"] == pytest.approx(c0 * w * amplitudes.max(), rel=1e-5)
    assert got["element_reactive_power_VA"] == pytest.approx(
        c0 * w * amplitudes.max() ** 2 / 2, rel=1e-5
    )
    assert got["total_reactive_power_VA"] == pytest.approx(
        c0 * w * np.sum(amplitudes**2) / 2, rel=1e-4
    )
    double = element_voltage_peaks(thesis.with_values({"parameters.element_capacitance": 3e-6}),
                                   thesis.drive.steered((30.0,) * 3, 150.0))  # fmt: skip
    assert double["total_reactive_power_VA"] == pytest.approx(2 * got["total_reactive_power_VA"])
    assert double["peak_element_voltage_V"] == got["peak_element_voltage_V"]


@pytest.mark.slow  # 12-21 s: the whole datasheet from the command line
def test_command_line_writes_the_datasheet(tmp_path):
    out = tmp_path / "sheet"
    args = ["datasheet", "--directions", "4", "--loads", "4", "--settle-cycles", "4",
            "--measure-cycles", "4", "--holding-law", "thesis", "--no-progress",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    for name in ("datasheet.json", "datasheet.html", "problem.toml", "force_velocity.png",
                 "force_velocity.svg", "polar_velocity.svg", "resolution.png"):  # fmt: skip
        assert (out / name).is_file(), name
    data = json.loads((out / "datasheet.json").read_text())
    for name, figure in data["figures"].items():
        if name == "holding":
            assert all("statement" in h or "dc_pressed" in h for h in figure.values())
        else:
            assert "conditions" in figure, name
    assert data["figures"]["force_velocity"]["conditions"]["measure_cycles"] == 4
    assert Problem.from_toml(out / "problem.toml") == Problem.from_preset("thesis")
    assert "<svg" not in (out / "datasheet.html").read_text()[:100]
    assert "stall force" in (out / "datasheet.html").read_text()


def test_bad_option_is_one_line_naming_it(capsys):
    with pytest.raises(ParameterError, match="directions"):
        from frictionstage.datasheet import datasheet

        datasheet(directions=2)
    assert main(["datasheet", "--directions", "2", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "directions" in err[0]


def test_stick_slip_holds_mu_s_times_the_pressed_normal_force(thesis):
    """The pressed tips' normal force in closed form: the tip rises by N Cm V, the
    tripod's three elements stand in parallel vertically (3 km) in series with kz."""
    out = _holding(thesis, ("stick-slip",), _no_tick)["stick-slip"]
    params = thesis.parameters
    press = thesis.drive.amplitudes[0]
    km3 = 3.0 / params.element_compliance
    kz = params.contact_stiffness
    rise = params.transformer_modulus * params.element_compliance * press - params.gap
    normal = params.n_actuators * rise * kz * km3 / (kz + km3)
    dc = out["dc_pressed"]
    assert dc["normal_force_N"] == pytest.approx(normal, rel=1e-6)
    law = thesis.model.replace(friction="stick-slip").law(params)
    assert dc["holding_force_N"] == pytest.approx(law.mu_s * normal, rel=1e-6)
    assert dc["confirmed"]  # held at 95%, slides at 105%
    assert out["drive_off"]["holding_force_N"] == 0.0  # the gap: no contact


def test_lugre_holds_by_presliding_up_to_mu_s_times_the_pressed_normal_force(thesis):
    """LuGre has no stick phase but a bristle state: under a static load below mu_s Fz
    the stage comes to rest on deflected bristles.  Raised in gentle stairs the load is
    held up to 95 % and not at 105 %.  At rest the bristles carry the load, sigma0 z = F /
    Fz per tip, and while the stage moves one way dz <= dx (1 - sigma0 z / mu_s): the stage
    must have moved at least (mu_s / sigma0) ln((1 - f0) / (1 - f)) from the load fraction
    f0 of the probe to f (the quasi-static presliding of the law)."""
    from frictionstage.datasheet.holding import HOLDING_PROBE_LOAD

    out = _holding(thesis, ("lugre",), _no_tick)["lugre"]
    dc = out["dc_pressed"]
    law = thesis.model.replace(friction="lugre").law(thesis.parameters)
    assert dc["holding_force_N"] == pytest.approx(law.mu_s * dc["normal_force_N"], rel=1e-9)
    assert dc["confirmed"], dc.get("statement")
    stairs = dc["stairs"]
    assert all(st["held"] for st in stairs if st["fraction"] < 1.0)
    assert not stairs[-1]["held"] and stairs[-1]["fraction"] > 1.0
    assert abs(stairs[-1]["displacement_m"]) > 10 * abs(dc["presliding_displacement_m"])
    f0, f = HOLDING_PROBE_LOAD / dc["holding_force_N"], 0.95
    bound = law.mu_s / law.sigma0 * math.log((1 - f0) / (1 - f))
    assert abs(dc["presliding_displacement_m"]) >= bound


def test_stick_slip_staircase_holds_each_stair_without_presliding(thesis):
    """True stick: every stair below the limit comes to rest at once (the stage moves only
    by the elastic deflection of the tips), and beyond it the stage slides."""
    dc = _holding(thesis, ("stick-slip",), _no_tick)["stick-slip"]["dc_pressed"]
    below = [st for st in dc["stairs"] if st["fraction"] < 1.0]
    assert all(st["held"] and st["end_speed_m_s"] < 1e-12 for st in below)
    # the elastic part is linear in the load: equal stairs, equal displacements
    steps = np.array([st["displacement_m"] for st in below[1:]])
    np.testing.assert_allclose(steps, steps[0], rtol=1e-6)
    assert dc["stairs"][-1]["end_speed_m_s"] > 1e-4


@pytest.mark.slow  # the preloaded stick-slip core is a shape of its own
def test_a_preloaded_stage_holds_with_the_drive_off(thesis):
    """A preloaded stage rests on its tips with the drive off: in static equilibrium the
    tips carry the preload and the stage's weight, so it holds mu_s (preload + Ms g), and
    pressing the tips by a DC voltage only lifts the stage (the same normal force)."""
    pb = thesis.with_values({"model.normal_contact": "preload"})
    out = _holding(pb, ("stick-slip",), _no_tick)["stick-slip"]
    params = pb.parameters
    law = pb.model.replace(friction="stick-slip").law(params)
    weight = params.preload + params.stage_mass * params.gravity
    for key in ("drive_off", "dc_pressed"):
        fig = out[key]
        assert fig["normal_force_N"] == pytest.approx(weight, rel=1e-6)
        assert fig["holding_force_N"] == pytest.approx(law.mu_s * weight, rel=1e-6)
        assert fig["confirmed"], fig.get("statement")


def test_element_currents_carry_the_energy_balances_input_power(thesis):
    """An element's current is C0 de/dt + N v: over whole steady cycles the charging part
    takes no real power, so the mean of e i summed over the elements is the electrical
    input the energy balance integrates (sum N e v).  Without capacitance the current is
    the motional one alone."""
    from frictionstage.datasheet.measure import element_currents

    dirs = axis_directions(thesis, "x")
    cur = element_currents(thesis, dirs, settle_cycles=SETTLE, measure_cycles=2)
    m = steady_motion(thesis, dirs, settle_cycles=SETTLE, measure_cycles=2)
    assert cur.real_power == pytest.approx(m.input_power, rel=1e-6)
    assert cur.peak_motional_current > 0.0
    assert cur.peak_current <= cur.peak_charging_current + cur.peak_motional_current + 1e-12
    assert cur.peak_current > max(cur.peak_charging_current, cur.peak_motional_current)
    bare = element_currents(thesis.with_values({"parameters.element_capacitance": 1e-30}),
                            dirs, settle_cycles=SETTLE, measure_cycles=2)  # fmt: skip
    assert bare.peak_current == pytest.approx(cur.peak_motional_current, rel=1e-9)
    assert bare.real_power == pytest.approx(cur.real_power, rel=1e-6)


def test_polar_figure_of_an_anisotropic_layout_finds_its_worst_direction(thesis):
    """Actuators at 0, 90 and 180 deg: their centroid is off the stage's centre, so a
    push along x turns the stage and one along y does not, and the speed depends on the
    direction.  The model is odd in the lateral quantities (v, omega and the forces change
    sign together), so the speed repeats after 180 deg and the spin changes sign."""
    from frictionstage.datasheet.sheet import _polar_angles, _polar_figure

    pb = thesis.with_values({"parameters.actuator_angles_deg": [0.0, 90.0, 180.0]})
    kw = {"settle_cycles": SETTLE, "measure_cycles": MEASURE}
    angles = _polar_angles(8)
    runs = [steady_motion(pb, axis_directions(pb, float(a)), **kw) for a in angles]
    fig = _polar_figure(pb, angles, runs, kw)
    speed = np.asarray(fig["speed_m_s"])
    spin = np.asarray(fig["angular_velocity_rad_s"])
    np.testing.assert_allclose(speed[:4], speed[4:], rtol=1e-6)
    np.testing.assert_allclose(spin[:4], -spin[4:], rtol=1e-6, atol=1e-12 * abs(spin).max())
    assert not fig["isotropic"] and fig["anisotropy"] > 1e-5  # 2e-4; isotropic: 3e-10
    assert speed[fig["steered_direction_deg"].index(fig["worst_direction_deg"])] == speed.min()
    assert abs(spin[2]) < 1e-6 * abs(spin[0])  # along y: no turn


def test_minimum_incremental_motion_needs_a_step_the_sensor_sees(thesis):
    """20 nm steps are placed under 1 nm of sensor noise; a step of half the sensor's
    0.1 nm resolution is not (the loop cannot see it)."""
    from frictionstage.datasheet.sheet import STEP_TOLERANCE, _minimum_incremental_motion

    out = _minimum_incremental_motion(thesis, (0.05e-9, 20e-9), 3, 1e-9, _no_tick)
    tiny, large = out["series"]
    assert not tiny["placed"]
    assert large["placed"] and large["settled"]
    steps = np.asarray(large["achieved_steps_m"])
    assert np.all(np.abs(steps - 20e-9) <= STEP_TOLERANCE * 20e-9)
    assert out["minimum_incremental_motion_m"] == 20e-9
    assert out["conditions"]["sensor_noise_rms_m"] == 1e-9


SMALL = {
    "amplitude_fractions": (0.75, 1.0),
    "frequency_fractions": (1.0,),
    "directions": 3,
    "loads": 3,
    "threshold_margins": (0.1,),
    "settle_cycles": SETTLE,
    "measure_cycles": MEASURE,
    "holding_laws": ("thesis",),
    "torque": False,
    "incremental_steps": (),
}


def test_comparison_puts_two_designs_side_by_side(thesis, tmp_path):
    """Friction 0.3 against 0.2: the held stage's normal force does not depend on mu, so
    the stall forces differ by 0.1 times it (the viscous part is the same)."""
    from frictionstage.datasheet import datasheet, write_comparison

    other = thesis.with_values({"parameters.friction_coefficient": 0.3})
    a, b = datasheet(thesis, **SMALL), datasheet(other, **SMALL)
    write_comparison(a, b, tmp_path)
    table = json.loads((tmp_path / "comparison.json").read_text())["figures"]
    held = a.figures["force_velocity"]["held_stage"]
    difference = table["stall force"]["other"] - table["stall force"]["this"]
    assert difference == pytest.approx(0.1 * held["mean_normal_force_N"], rel=0.02)
    for name in ("comparison.html", "compare_force_velocity.svg", "other/datasheet.json"):
        assert (tmp_path / name).is_file()


def _differences(a, b, path="") -> list[str]:
    """The paths at which two JSON-like values differ (NaN equals NaN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}.{k}" for k in set(a) ^ set(b)]
        for k in set(a) & set(b):
            out += _differences(a[k], b[k], f"{path}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        pairs = enumerate(zip(a, b, strict=True))
        return [d for i, (u, v) in pairs for d in _differences(u, v, f"{path}[{i}]")]
    same = a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)
    return [] if same else [f"{path}: {a!r} != {b!r}"]


@pytest.mark.parametrize(
    "scheduler",
    ["local", pytest.param("dask-local", marks=pytest.mark.slow)],
)
def test_the_datasheet_on_the_study_engine_is_the_serial_one(thesis, scheduler):
    """The runs go out to worker processes in rounds; every figure is the same, to the
    bit, as computed in this process one run after the other."""
    from frictionstage.datasheet import datasheet

    small = dict(SMALL, incremental_steps=(20e-9,), incremental_repeats=2,
                 holding_laws=("thesis", "stick-slip"), torque=True)  # fmt: skip
    serial = datasheet(thesis, **small)
    spread = datasheet(thesis, **small, scheduler=scheduler, workers=2)
    assert _differences(spread.to_dict()["figures"], serial.to_dict()["figures"]) == []
    assert "2" in spread.computed_on and serial.computed_on.startswith("this process")


def test_datasheet_scheduler_errors_are_one_line(capsys):
    from frictionstage.datasheet import datasheet

    with pytest.raises(ParameterError, match="workers"):
        datasheet(workers=2)
    assert main(["datasheet", "--scheduler", "-x", "--out", "nowhere"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--scheduler" in err[0]
