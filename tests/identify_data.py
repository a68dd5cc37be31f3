"""Synthetic measurements for the identification tests: experiments run with
``frictionstage.simulate`` (not the fit's own prediction code) from hidden values, with
Gaussian noise of the stated sigma, as inline experiment tables."""

from __future__ import annotations

import numpy as np

from frictionstage import Problem, simulate

SIGMA = {"x_m": 2e-9, "y_m": 2e-9, "theta_rad": 2e-8, "dx_m": 1e-9, "dy_m": 1e-9,
         "vx_m_s": 2e-6, "vy_m_s": 2e-6}  # fmt: skip
#: The stage the tests' measurements come from (the fits start at the thesis preset).
HIDDEN = {
    "parameters.friction_coefficient": 0.23,
    "parameters.contact_stiffness": 8.0e6,
    "parameters.bearing_damping": 1.3e4,
}
_RUNS: dict = {}


def run(changes: dict, duration: float, interval: float):
    key = (tuple(sorted((k, str(v)) for k, v in changes.items())), duration, interval)
    if key not in _RUNS:
        problem = Problem.from_preset("thesis").with_values(
            {**changes, "solver.sample_interval": interval}
        )
        _RUNS[key] = simulate(problem, duration)
    return _RUNS[key]


def pose_experiment(
    name: str,
    directions,
    rng: np.random.Generator,
    *,
    hidden: dict | None = None,
    duration: float = 3e-3,
    interval: float = 5e-5,
    noise_scale: float = 1.0,
    stated_scale: float = 1.0,
    validate: bool = False,
) -> dict:
    """An experiment table with one pose channel (inline columns)."""
    hidden = HIDDEN if hidden is None else hidden
    ds = run({**hidden, "drive.directions_deg": list(directions)}, duration, interval)
    channel = {"kind": "pose", "time_s": ds.time.values[1:].tolist()}
    sigma = {}
    for col in ("x_m", "y_m", "theta_rad"):
        values = ds[col].values[1:]
        noise = rng.normal(0.0, noise_scale * SIGMA[col], values.shape)
        channel[col] = (values + noise).tolist()
        sigma[col] = stated_scale * SIGMA[col]
    channel["sigma"] = sigma
    table = {
        "name": name,
        "set": {"drive.directions_deg": list(directions)},
        "duration": duration,
        "channel": [channel],
    }
    if validate:
        table["validate"] = True
    return table
