"""Closed loop on the full hybrid plant: drive map, sensor, a small move, tracking."""

import json
import math

import numpy as np
import pytest

from frictionstage import EllipticalDrive, ParameterError, SimulationOptions, simulate
from frictionstage.control.closedloop import PositionSensor, Window, move, track_circle
from frictionstage.control.drivemap import DriveMap, threshold_amplitude


def test_threshold_amplitude_is_where_contact_starts(thesis):
    a_th = threshold_amplitude(thesis, 1e3)
    opts = SimulationOptions(sample_interval=1e-3)

    def contacts(amp):
        ds = simulate(thesis, EllipticalDrive((0, 0, 0), amplitude=amp), 30e-3, options=opts)
        return int(ds.contact_periods.sum())

    # the start transient overshoots, so look only at whether contact persists
    assert contacts(0.99 * a_th) <= 3 * 3
    assert contacts(1.01 * a_th) >= 3 * 25


def test_drive_map_is_monotone_and_inverts(thesis):
    dmap = DriveMap.calibrate(thesis, cache=False, points=12)
    s = np.asarray(dmap.steps)
    assert s[0] == 0.0 and np.all(np.diff(s) >= 0) and s[-1] > 1e-6
    for step in (1e-10, 1e-9, 5e-8, 1e-6):
        a = dmap.amplitude_for_step(step)
        assert dmap.threshold < a <= dmap.max_amplitude
        if step >= dmap.steps[1]:
            assert dmap.step(a) == pytest.approx(step, rel=1e-9)
    # steps in the fine range really are that small on the full model
    a = dmap.amplitude_for_step(5e-9)
    ds = simulate(
        thesis,
        EllipticalDrive((0, 0, 0), amplitude=a),
        6e-3,
        options=SimulationOptions(sample_interval=1e-3),
    )
    step = np.diff(ds.x_m.values)[-1]
    assert 1e-9 < step < 2e-8


def test_sensor_quantises():
    s = PositionSensor(resolution=1e-10, angle_resolution=1e-9)
    m = s.measure(np.array([1.23456e-6, -7.77e-11, 3.3e-9]), np.random.default_rng(0))
    assert m[0] == pytest.approx(1.2346e-6, abs=1e-16)
    assert m[1] == pytest.approx(-1e-10, abs=1e-16)
    assert m[2] == pytest.approx(3e-9, abs=1e-16)
    with pytest.raises(ParameterError, match="resolution"):
        PositionSensor(resolution=0.0)


def test_small_move_converges_and_holds(thesis):
    target = (5e-6, -3e-6, 2e-5)
    ds = move(thesis, target, hold_cycles=5, max_cycles=60)
    s = json.loads(ds.attrs["summary"])
    assert s["settled"], s
    assert abs(s["final_error"]["x_m"]) <= 1e-9
    assert abs(s["final_error"]["y_m"]) <= 1e-9
    assert abs(s["final_error"]["theta_rad"]) <= 1e-7
    # final_error is the true pose minus the target, not the measurement
    true = ds.true_pose.values[-1]
    assert s["final_error"]["x_m"] == pytest.approx(true[0] - target[0], abs=1e-18)
    assert s["max_error_while_holding"]["x_m"] <= 1e-9


def test_move_with_noisy_sensor_still_lands_near(thesis):
    sensor = PositionSensor(noise_rms=0.2e-9, seed=4)
    ds = move(
        thesis,
        (2e-6, 1e-6, 0.0),
        hold_cycles=3,
        max_cycles=80,
        sensor=sensor,
        window=Window(x=3e-9, y=3e-9, theta=1e-7),
    )
    s = json.loads(ds.attrs["summary"])
    assert math.hypot(s["final_error"]["x_m"], s["final_error"]["y_m"]) < 5e-9


def test_track_circle_short(thesis):
    ds = track_circle(thesis, 5e-6, 0.05, n_periods=0.5)
    s = json.loads(ds.attrs["summary"])
    assert s["cycles"] == 25
    assert s["peak_error_m"] < 0.2 * 5e-6  # tracks, not lagging by cycles
    assert s["rms_error_m"] < 5e-8


def test_bad_move_target(thesis):
    with pytest.raises(ParameterError, match="to:"):
        move(thesis, (float("nan"), 0.0, 0.0))


def test_final_error_is_after_the_last_cycle(thesis):
    # Stopped by max_cycles: the last row is the pose the last cycle ended at.
    ds = move(thesis, (5e-5, 0.0, 0.0), hold_cycles=5, max_cycles=3)
    s = json.loads(ds.attrs["summary"])
    assert s["cycles_run"] == 3  # rows: poses before cycles 0-2 and after cycle 2
    moved = ds.true_pose.values[-1, 0]
    assert moved > 1e-6
    assert s["final_error"]["x_m"] == pytest.approx(moved - 5e-5, abs=1e-18)
    assert not s["settled"]


def test_rotation_factor_does_not_depend_on_layout_orientation(thesis):
    a = DriveMap.calibrate(thesis, cache=False, points=6)
    turned = thesis.replace(actuator_angles_deg=(30.0, 150.0, 270.0))
    b = DriveMap.calibrate(turned, cache=False, points=6)
    assert b.rotation_factor == pytest.approx(a.rotation_factor, rel=1e-6)
