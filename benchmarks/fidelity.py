"""Where the model options part ways with the thesis model, measured.

    python benchmarks/fidelity.py

Prints four tables: thesis against exact kinematics as the stage travels off centre; the
nonlinear tripod's effect on the tip ellipse and on the motion; the algebraic normal
contact against the thesis's state form; the DC (fine) drive with a sticking law and with
the thesis's law made integrable (regularised).
"""

from __future__ import annotations

import math
import time

import numpy as np

from frictionstage import (
    EllipticalDrive,
    ModelOptions,
    Problem,
    SolverOptions,
    StageParameters,
    energy_balance_of,
    simulate,
)
from frictionstage.drive import DCDrive
from frictionstage.engine.layout import state_layout
from frictionstage.kinematics import thesis_jacobian, tip_position
from frictionstage.simulate import final_pose as final

LAYOUT = state_layout(3)


def elongations(ds, j: int = 1) -> np.ndarray:
    """The sampled elongations z_1j, z_2j, z_3j of actuator j [m], (time, 3)."""
    return ds.states.sel(state=[f"z{i}{j}" for i in (1, 2, 3)]).values


def problem(params, drive, model=None, sample_interval=1e-3) -> Problem:
    return Problem(
        parameters=params,
        drive=drive,
        model=model or ModelOptions(),
        solver=SolverOptions(sample_interval=sample_interval),
    )


def kinematics_table(params: StageParameters) -> None:
    print("\n1. kinematics: thesis (fixed lever arms, eqs 58-59) vs exact (r_j - r_s)")
    print("   combined drive (75, 135, 15) deg, 10 ms, stage started at x0 off centre")
    print(
        f"   {'x0 [m]':>8} | {'|d pose| [m]':>12} | {'d theta / theta':>15} | "
        f"{'thesis energy mismatch / input':>30}"
    )
    drive = EllipticalDrive((75, 135, 15))
    for x0 in (0.0, 1e-3, 1e-2, 5e-2, 1e-1, 2e-1):
        start = np.zeros(LAYOUT.n_physical)
        start[LAYOUT.x] = x0
        th = simulate(problem(params, drive), 0.01, initial_state=start)
        ex = simulate(
            problem(params, drive, ModelOptions(kinematics="exact")), 0.01, initial_state=start
        )
        a, b = final(th), final(ex)
        dpose = math.hypot(a["x_m"] - b["x_m"], a["y_m"] - b["y_m"])
        dth = abs(a["theta_rad"] - b["theta_rad"]) / abs(b["theta_rad"])
        e = energy_balance_of(th)
        print(
            f"   {x0:8.3g} | {dpose:12.3e} | {dth:15.3e} | "
            f"{e.lever_arm_mismatch_J / e.input_work_J:30.3e}"
        )


def tripod_table(params: StageParameters) -> None:
    print("\n2. tripod: linear (constant J of s77.m) vs nonlinear (equations 1-3)")
    drive = EllipticalDrive((75, 135, 15))
    ds = simulate(problem(params, drive, sample_interval=1e-6), 3e-3)
    z = elongations(ds)
    exact = tip_position(params.element_positions(), params.tip_length, z)
    rest = tip_position(params.element_positions(), params.tip_length, np.zeros(3))
    linear = z @ thesis_jacobian(params.element_positions(), params.tip_length).T
    dev = np.abs((exact - rest) - linear).max(axis=0)
    amp = np.abs(linear).max(axis=0)
    print(
        f"   tip ellipse of actuator 1 (same elongations): amplitude x, y, z = "
        f"{amp[0]:.3e}, {amp[1]:.3e}, {amp[2]:.3e} m; exact - linear up to "
        f"{dev[0]:.3e}, {dev[1]:.3e}, {dev[2]:.3e} m"
    )
    for duration in (3e-3, 0.1):
        a = final(simulate(problem(params, drive), duration))
        b = final(simulate(problem(params, drive, ModelOptions(tripod="nonlinear")), duration))
        rel = math.hypot(a["x_m"] - b["x_m"], a["y_m"] - b["y_m"]) / math.hypot(a["x_m"], a["y_m"])
        print(
            f"   after {duration * 1e3:5.0f} ms: pose differs by "
            f"{math.hypot(a['x_m'] - b['x_m'], a['y_m'] - b['y_m']):.3e} m ({rel:.2e} "
            f"relative), theta by {abs(a['theta_rad'] - b['theta_rad']):.3e} rad"
        )


def contact_table(params: StageParameters) -> None:
    print("\n3. normal contact: thesis state form (dFcz/dt = kz v_az) vs algebraic kz (za - gap)")
    for dirs in ((60, 60, 60), (90, 210, 330), (75, 135, 15)):
        drive = EllipticalDrive(dirs)
        a = simulate(problem(params, drive, sample_interval=1e-5), 20e-3)
        algebraic = ModelOptions(normal_contact="algebraic")
        b = simulate(problem(params, drive, algebraic, sample_interval=1e-5), 20e-3)
        df = np.abs(a.contact_force_N.values[:, 0] - b.contact_force_N.values[:, 0]).max()
        fa, fb = final(a), final(b)
        dp = math.hypot(fa["x_m"] - fb["x_m"], fa["y_m"] - fb["y_m"])
        print(
            f"   {str(dirs):16} 20 ms: max |dFz| = {df:.2e} N of "
            f"{a.contact_force_N.values[:, 0].max():.1f} N; final pose differs by {dp:.2e} m, "
            f"theta by {abs(fa['theta_rad'] - fb['theta_rad']):.2e} rad"
        )


def dc_table(params: StageParameters) -> None:
    print("\n4. DC (fine) drive: tips pressed (100 V) and moved laterally (20 V at 20 Hz)")
    drive = DCDrive((0, 0, 0), press_voltage=100.0, lateral_amplitude=20.0, frequency=20.0)
    J = thesis_jacobian(params.element_positions(), params.tip_length)
    for law in ("stick-slip", "lugre", "regularized"):
        t0 = time.perf_counter()
        ds = simulate(problem(params, drive, ModelOptions(friction=law)), 0.025)
        tip = elongations(ds) @ J[0]
        x = ds.x_m.values
        k = 2
        lag = np.abs((x[k:] - x[k]) - (tip[k:] - tip[k])).max()
        print(
            f"   {law:12}: tip travel {np.ptp(tip):.3e} m, stage travel {np.ptp(x):.3e} m, "
            f"largest stage - tip difference {lag:.3e} m ({time.perf_counter() - t0:.1f} s)"
        )


def main() -> None:
    params = StageParameters.preset("thesis")
    kinematics_table(params)
    tripod_table(params)
    contact_table(params)
    dc_table(params)


if __name__ == "__main__":
    main()
