"""How precisely must the stage be built?  A tolerance study of the thesis's combined case.

Every stage parameter that the model uses gets a 1 % spread (uniform, latin hypercube, a few
hundred cases) around the thesis's value, all at once: the masses, stiffnesses, dampings,
friction, the piezo elements' compliance and modulus, the gap, the tripods' geometry, and
each actuator's own radius and angular position (the angles by 1 % of their 120 deg pitch,
+-1.2 deg).  The model gives the three tripods the same element properties, so only the
geometry differs from actuator to actuator.  The study reports the spread of the per-cycle
step (the stage's displacement per drive cycle) and of the direction error (the direction of
motion against the nominal stage's), and, from a linear fit over the cases, which parameters
set them: those are the ones to hold tightly.

    python examples/tolerance_study.py [--out tolerance] [--n 256] [--cycles 20]
                                       [--scheduler local] [--workers N]

It writes OUT/tolerance.toml (the study file: ``frictionstage study OUT/tolerance.toml --out
OUT/store`` runs or resumes the same study), OUT/store (the Zarr store, with report.html),
OUT/tolerance.png (the figure) and OUT/tolerance.json (the numbers).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

#: The combined case of the thesis (linear plus rotational motion), section 4.4.
DIRECTIONS_DEG = [75.0, 135.0, 15.0]
#: The relative spread of every parameter (uniform within +-1 %).
SPREAD = 0.01
#: Stage parameters the thesis model leaves unused (listed by the thesis, no effect), and
#: the common actuator radius (each actuator's own radius is varied instead).
UNUSED = ("gravity", "preload", "actuator_radius")


def tolerances() -> dict[str, tuple[float, float]]:
    """Axis name -> (nominal value, half-width of its uniform spread)."""
    from frictionstage import StageParameters

    params = StageParameters.preset("thesis")
    out: dict[str, tuple[float, float]] = {}
    for name in StageParameters.field_names():
        value = getattr(params, name)
        if name not in UNUSED and isinstance(value, float) and value != 0.0:
            out[f"parameters.{name}"] = (value, SPREAD * abs(value))
    for j in range(params.n_actuators):
        out[f"parameters.actuator_radii[{j}]"] = (params.actuator_radius, SPREAD * 0.08)
        pitch = 360.0 / params.n_actuators
        out[f"parameters.actuator_angles_deg[{j}]"] = (
            params.actuator_angles_deg[j],
            SPREAD * pitch,
        )
    for k, angle in enumerate(params.element_angles_deg):
        out[f"parameters.element_angles_deg[{k}]"] = (angle, SPREAD * 120.0)
    return out


def study_text(n: int, cycles: int, seed: int = 1) -> str:
    axes = "\n".join(f'"{name}" = [{v - h!r}, {v + h!r}]' for name, (v, h) in tolerances().items())
    return f"""title = "Tolerance study: every stage parameter +-{SPREAD:.0%}, the combined case"

[problem]
preset = "thesis"
[problem.drive]
kind = "elliptical"
directions_deg = {DIRECTIONS_DEG}

[study]
duration = {cycles * 1e-3}      # {cycles} drive cycles at 1 kHz
sampling = "latin-hypercube"
n = {n}
seed = {seed}
derived = ["per_cycle_step_m", "per_cycle_rotation_rad"]

[axes]
{axes}
"""


def analyse(store: Path, nominal_step: float, nominal_direction: float) -> dict:
    """The spread of the step and of the direction error, and a linear fit of both on the
    parameters' relative deviations (per 1 % of each)."""
    import xarray as xr

    ds = xr.open_zarr(store).load()
    ok = ds.status.values == 0
    step = ds.per_cycle_step_m.values[ok]
    error = (ds.direction_deg.values[ok] - nominal_direction + 180.0) % 360.0 - 180.0
    tol = tolerances()
    names = list(tol)
    # deviations in percent of the spread's half-width (100 %: at the tolerance's edge), so
    # that every coefficient reads "per 1 % of the parameter" (per 1.2 deg for an angle)
    X = np.column_stack([(ds[n].values[ok] - v) / h for n, (v, h) in tol.items()])
    A = np.column_stack([np.ones(len(X)), X])
    step_pct = (step / nominal_step - 1.0) * 100.0
    rotation = ds.per_cycle_rotation_rad.values[ok]
    rotation_pct = (rotation / np.median(rotation) - 1.0) * 100.0
    coef_step = np.linalg.lstsq(A, step_pct, rcond=None)[0][1:]
    coef_dir = np.linalg.lstsq(A, error, rcond=None)[0][1:]
    return {
        "cases": int(ok.sum()),
        "failed": int((~ok).sum()),
        "nominal_step_m": nominal_step,
        "nominal_direction_deg": nominal_direction,
        "step_mean_m": float(step.mean()),
        "step_std_pct": float(step_pct.std(ddof=1)),
        "step_range_90_pct": [float(v) for v in np.percentile(step_pct, [5, 95])],
        "rotation_per_cycle_median_rad": float(np.median(rotation)),
        "rotation_std_pct": float(rotation_pct.std(ddof=1)),
        "direction_error_std_deg": float(error.std(ddof=1)),
        "direction_error_range_90_deg": [float(v) for v in np.percentile(error, [5, 95])],
        # effect of a change by the full tolerance (1 %; 1.2 deg for an angle)
        "step_pct_per_tolerance": dict(zip(names, map(float, coef_step), strict=True)),
        "direction_deg_per_tolerance": dict(zip(names, map(float, coef_dir), strict=True)),
        "samples": {"step_pct": step_pct.tolist(), "direction_error_deg": error.tolist()},
    }


def figure(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    ax[0].hist(result["samples"]["step_pct"], bins=25, color="#1f77b4")
    ax[0].set_xlabel("per-cycle step, change from nominal [%]")
    ax[0].set_ylabel("cases")
    ax[0].set_title(f"step: std {result['step_std_pct']:.2f} %")
    ax[1].hist(result["samples"]["direction_error_deg"], bins=25, color="#ff7f0e")
    ax[1].set_xlabel("direction error [deg]")
    ax[1].set_title(f"direction: std {result['direction_error_std_deg']:.3f} deg")
    effect = result["step_pct_per_tolerance"]
    names = sorted(effect, key=lambda n: -abs(effect[n]))[:12]
    ys = np.arange(len(names))
    ax[2].barh(ys, [effect[n] for n in names], color="#1f77b4")
    ax[2].set_yticks(ys, [n.removeprefix("parameters.") for n in names], fontsize=8)
    ax[2].invert_yaxis()
    ax[2].set_xlabel("step change for a change by the tolerance [%]")
    ax[2].set_title("which tolerance matters (the largest 12)")
    fig.suptitle(
        f"Thesis stage, combined case {DIRECTIONS_DEG} deg: every parameter +-1 % "
        f"({result['cases']} cases, latin hypercube)"
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    from frictionstage import Problem, simulate
    from frictionstage.study import load_study, run_study

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="tolerance", help="output folder (default: tolerance)")
    ap.add_argument("--n", type=int, default=256, help="number of cases (default 256)")
    ap.add_argument("--cycles", type=int, default=20, help="drive cycles per case (default 20)")
    ap.add_argument("--scheduler", default="local", help="local, dask-local or an address")
    ap.add_argument("--workers", type=int, default=None, help="worker processes")
    args = ap.parse_args(argv)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    study_path = out / "tolerance.toml"
    study_path.write_text(study_text(args.n, args.cycles), encoding="utf-8")
    run = run_study(study_path, out / "store", scheduler=args.scheduler, workers=args.workers)

    study = load_study(study_path)
    nominal = simulate(
        Problem.from_preset("thesis").with_values(
            {"drive.directions_deg": DIRECTIONS_DEG, "solver.sample_interval": study.duration}
        ),
        study.duration,
        keep_samples=False,
    )
    cycles = study.duration * study.problem.drive.frequency
    nominal_step = math.hypot(float(nominal.x_m[-1]), float(nominal.y_m[-1])) / cycles
    result = analyse(out / "store", nominal_step, float(nominal.direction_deg))
    figure(result, out / "tolerance.png")
    (out / "tolerance.json").write_text(
        json.dumps({k: v for k, v in result.items() if k != "samples"}, indent=2) + "\n"
    )
    top = sorted(result["step_pct_per_tolerance"].items(), key=lambda kv: -abs(kv[1]))[:4]
    top_dir = sorted(result["direction_deg_per_tolerance"].items(), key=lambda kv: -abs(kv[1]))[:3]
    print(f"cases: {result['cases']} finished, {result['failed']} failed ({run.wall_time_s:.1f} s)")
    print(f"nominal per-cycle step: {nominal_step * 1e9:.2f} nm, direction "
          f"{result['nominal_direction_deg']:.3f} deg")  # fmt: skip
    lo, hi = result["step_range_90_pct"]
    print(f"per-cycle step spread: std {result['step_std_pct']:.2f} %, 90 % of cases within "
          f"{lo:+.2f} % to {hi:+.2f} %")  # fmt: skip
    print(f"rotation per cycle: {result['rotation_per_cycle_median_rad'] * 1e6:.3f} urad, std "
          f"{result['rotation_std_pct']:.2f} %")  # fmt: skip
    lo, hi = result["direction_error_range_90_deg"]
    print(f"direction error: std {result['direction_error_std_deg']:.4f} deg, 90 % within "
          f"{lo:+.4f} to {hi:+.4f} deg")  # fmt: skip
    print("largest effects on the step [% per tolerance]: "
          + ", ".join(f"{n} {v:+.2f}" for n, v in top))  # fmt: skip
    print("largest effects on the direction [deg per tolerance]: "
          + ", ".join(f"{n} {v:+.4f}" for n, v in top_dir))  # fmt: skip
    print(f"figure: {out / 'tolerance.png'}; report: {out / 'store' / 'report.html'}")
    return result


if __name__ == "__main__":
    main()
