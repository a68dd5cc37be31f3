"""Make the synthetic measurements of ``experiments.toml`` from a hidden stage.

The "real" stage differs from the thesis preset the fit starts from: its friction
coefficient, contact stiffness, bearing damping, rotational damping and transformer
modulus are those of ``HIDDEN``.  Each experiment is run with ``frictionstage.simulate``
(the public run, independent of the fit's own prediction code), sampled, and given
Gaussian noise of the standard deviation that ``experiments.toml`` states::

    python examples/identification/make_data.py          # writes the CSV files here
    python examples/identification/make_data.py DIR 7    # into DIR, noise seed 7
    frictionstage fit examples/identification/experiments.toml \\
        --free mu --free kz --free bs --free b_theta --free N --out fit-example
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from frictionstage import Problem, simulate

HERE = Path(__file__).resolve().parent

#: The stage the measurements come from (the fit starts from the thesis preset).
HIDDEN = {
    "parameters.friction_coefficient": 0.23,
    "parameters.contact_stiffness": 8.0e6,
    "parameters.bearing_damping": 1.3e4,
    "parameters.rotational_damping": 80.0,
    "parameters.transformer_modulus": 7.4,
}
#: Noise standard deviations, as experiments.toml states them.
SIGMA = {"x_m": 2e-9, "y_m": 2e-9, "theta_rad": 2e-8, "dx_m": 1e-9, "dy_m": 1e-9,
         "vx_m_s": 2e-6, "vy_m_s": 2e-6}  # fmt: skip


def run(changes: dict, duration: float, interval: float):
    problem = Problem.from_preset("thesis").with_values(
        {**HIDDEN, **changes, "solver.sample_interval": interval}
    )
    return problem, simulate(problem, duration)


def write(folder: Path, name: str, columns: dict[str, np.ndarray]) -> None:
    with open(folder / name, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(columns))
        for row in zip(*columns.values(), strict=True):
            w.writerow([f"{v:.12g}" for v in row])


def noisy(rng: np.random.Generator, column: str, values: np.ndarray) -> np.ndarray:
    return values + rng.normal(0.0, SIGMA[column], np.shape(values))


def main(folder: Path = HERE, seed: int = 2026) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    # pose records under the thesis's linear and combined drives, and the held-back rotation
    for name, directions in (("linear", (60, 60, 60)), ("combined", (75, 135, 15)),
                             ("rotation", (90, 210, 330))):  # fmt: skip
        _, ds = run({"drive.directions_deg": list(directions)}, 3e-3, 1e-5)
        t = ds.time.values[1:]  # t = 0 is the start itself
        cols = {"time_s": t}
        for c in ("x_m", "y_m", "theta_rad"):
            cols[c] = noisy(rng, c, ds[c].values[1:])
        write(folder, f"{name}.csv", cols)
    # the step of each of 6 cycles at 100 V along 60 degrees
    problem, ds = run({"drive.directions_deg": [60, 60, 60], "drive.amplitude": 100.0},
                      6e-3, 1e-3)  # fmt: skip
    x, y = ds.x_m.values, ds.y_m.values
    steps = {"cycle": np.arange(1, 7), "dx_m": noisy(rng, "dx_m", np.diff(x)),
             "dy_m": noisy(rng, "dy_m", np.diff(y))}  # fmt: skip
    write(folder, "steps_100V.csv", steps)
    # the mean velocity over two windows against a 5 N load along -x
    _, ds = run({"drive.directions_deg": [0, 0, 0], "model.external_load": [-5.0, 0.0, 0.0]},
                5e-3, 1e-3)  # fmt: skip
    t, x, y = ds.time.values, ds.x_m.values, ds.y_m.values
    windows = [(1, 3), (3, 5)]
    vx = np.array([(x[b] - x[a]) / (t[b] - t[a]) for a, b in windows])
    vy = np.array([(y[b] - y[a]) / (t[b] - t[a]) for a, b in windows])
    velocity = {"t_start_s": np.array([t[a] for a, _ in windows]),
                "t_end_s": np.array([t[b] for _, b in windows]),
                "vx_m_s": noisy(rng, "vx_m_s", vx), "vy_m_s": noisy(rng, "vy_m_s", vy)}  # fmt: skip
    write(folder, "loaded_velocity.csv", velocity)
    print(f"wrote the measurements of experiments.toml into {folder} (seed {seed})")


if __name__ == "__main__":
    main(
        Path(sys.argv[1]) if len(sys.argv) > 1 else HERE,
        int(sys.argv[2]) if len(sys.argv) > 2 else 2026,
    )
