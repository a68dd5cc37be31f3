"""Cycle rate of the closed loop against the open-loop core, measured in the same run.

Run ``PYTHONPATH=src python benchmarks/bench_loop.py`` (about a minute), ``--long`` to add the
30 cm moves (about two minutes more) and ``--cases`` to add the standard move under each
disturbance.  See benchmarks/README.md for what every number means.

The numbers of a shared machine are noisy: every timing is the best of several repeats, and
the loop's rate is given as a ratio to the core's rate measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from frictionstage import Problem, Stepper
from frictionstage.control.closedloop import PositionSensor, move

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "frictionstage.cli"]
SHORT = (1e-8, 0.0, 0.0)  # 10 nm: start-up and fine approach only
LONG = (2e-3, 0.0, 0.0)  # 2 mm: about 930 more cycles of full drive
FAR = (2e-2, 0.0, 0.0)  # 20 mm: about 9,300 more (the whole process's noise is ~0.1 s)


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numba

    return (
        f"{platform.platform()}; {cpu}; {os.cpu_count()} logical cores; Python "
        f"{platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}"
    )


def best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def core_rate(problem: Problem, cycles: int, repeats: int) -> tuple[float, float]:
    """Open-loop cycles per second at full drive: one call for all cycles, and one call a
    cycle with the directions changed every cycle (the plant's own per-cycle overhead)."""
    n = problem.n_actuators

    def one_call():
        s = Stepper(problem)
        s.set_elliptical([75.0, 135.0, 15.0][:n], 150.0)
        s.advance_cycles(cycles)

    def per_cycle():
        s = Stepper(problem)
        for k in range(cycles):
            s.set_elliptical([75.0 + 1e-3 * (k % 2), 135.0, 15.0][:n], 150.0)
            s.advance_cycles(1)

    return cycles / best(one_call, repeats), cycles / best(per_cycle, max(1, repeats // 2))


def library_rate(problem: Problem, repeats: int) -> dict:
    def cycles(to):
        return move(problem, to).outcome["cycles_run"]

    c_long, c_short = cycles(LONG), cycles(SHORT)
    t_long = best(lambda: move(problem, LONG), repeats)
    t_short = best(lambda: move(problem, SHORT), repeats)
    return {
        "cycles": (c_long, c_short),
        "seconds": (t_long, t_short),
        "rate": (c_long - c_short) / (t_long - t_short),
    }


def cli_run(args: list[str]) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
        out = Path(tmp) / "out"
        t = time.perf_counter()
        r = subprocess.run([*CLI, *args, "--out", str(out)], capture_output=True, text=True)
        wall = time.perf_counter() - t
        if r.returncode != 0:
            raise RuntimeError(f"{' '.join(args)}: {r.stderr.strip()}")
        return wall, json.loads((out / "summary.json").read_text())


def cli_rate(repeats: int, far: tuple[float, float, float] = LONG) -> dict:
    def timed(to):
        args = ["move", "--to", *(repr(v) for v in to)]
        runs = [cli_run(args) for _ in range(repeats)]
        return min(w for w, _ in runs), runs[0][1]["cycles_run"]

    t_long, c_long = timed(far)
    t_short, c_short = timed(SHORT)
    return {
        "cycles": (c_long, c_short),
        "seconds": (t_long, t_short),
        "rate": (c_long - c_short) / (t_long - t_short),
    }


CASES = {
    "nominal": ({}, {}, PositionSensor()),
    "sensor noise 0.2 nm": ({}, {}, PositionSensor(noise_rms=0.2e-9, seed=1)),
    "sensor noise 0.5 nm": ({}, {}, PositionSensor(noise_rms=0.5e-9, seed=1)),
    "friction coefficient +5%": ({"parameters.friction_coefficient": 0.21}, {}, None),
    "transformer modulus -5%": ({"parameters.transformer_modulus": 7.6}, {}, None),
    "contact stiffness -30%": ({"parameters.contact_stiffness": 0.7e7}, {}, None),
    "contact stiffness +30%": ({"parameters.contact_stiffness": 1.3e7}, {}, None),
    "gap +5%": ({"parameters.gap": 1.05e-5}, {}, None),
    "stick-slip plant": ({"model.friction": "stick-slip"}, {}, None),
    "LuGre plant": ({"model.friction": "lugre"}, {}, None),
    "bearing damping 100 kg/s": ({}, {"parameters.bearing_damping": 100.0}, None),
    # the plant only: the model (1e4 kg/s) is re-fitted after the first held drive
    "plant bearings 30 kg/s": ({"parameters.bearing_damping": 30.0}, {}, None),
    "plant bearings 100 kg/s": ({"parameters.bearing_damping": 100.0}, {}, None),
    "plant bearings 100, 0.5 nm": (
        {"parameters.bearing_damping": 100.0},
        {},
        PositionSensor(noise_rms=0.5e-9, seed=1),
    ),
    "plant bearings 1000 kg/s": ({"parameters.bearing_damping": 1000.0}, {}, None),
    "plant rot. damping 1 N m s": ({"parameters.rotational_damping": 1.0}, {}, None),
    "rot. damping 1 N m s": ({}, {"parameters.rotational_damping": 1.0}, None),
    "all four low together": (
        {
            "parameters.friction_coefficient": 0.19,
            "parameters.transformer_modulus": 7.6,
            "parameters.contact_stiffness": 0.7e7,
            "parameters.gap": 1.05e-5,
        },
        {},
        None,
    ),
}


def _fits(s: dict) -> str:
    """The fits the loop took: cycle and field -> value."""
    out = []
    for f in s.get("model_fits") or []:
        if f["taken"]:
            changed = ", ".join(
                f"{k.split('.')[-1]}={c['to']:.4g}" for k, c in f["changed"].items()
            )
            out.append(f"@{f['cycle']} {changed}")
    return "; ".join(out) or "-"


def cases() -> None:
    print("\nThe standard move (100 um, 50 um, 0.5 mrad) under each disturbance")
    print(
        f"{'case':28s} {'settled':>8s} {'cycles':>7s} {'coarse':>7s} {'fine':>5s} {'wall [s]':>9s}"
        "  fitted"
    )
    for name, (plant_only, both, sensor) in CASES.items():
        model = Problem.from_preset("thesis")
        if both:
            model = model.with_values(both)
        plant = model.with_values(plant_only) if plant_only else model
        t = time.perf_counter()
        s = move(plant, (1e-4, 5e-5, 5e-4), model=model, sensor=sensor).summary()
        print(
            f"{name:28s} {str(s['settled']):>8s} {s['settle_cycles']!s:>7s} "
            f"{s['phases']['coarse']:7d} {s['phases']['fine']:5d} {time.perf_counter() - t:9.2f}"
            f"  {_fits(s)}"
        )
    t = time.perf_counter()
    s = move(Problem.from_preset("realistic"), (1e-4, 5e-5, 5e-4)).summary()
    print(
        f"{'realistic preset':28s} {str(s['settled']):>8s} {s['settle_cycles']!s:>7s} "
        f"{s['phases']['coarse']:7d} {s['phases']['fine']:5d} {time.perf_counter() - t:9.2f}"
    )


def long_moves() -> None:
    print("\nThe 30 cm x 30 cm diagonal and 10 mrad (move --to 0.3 0.3 0.01), whole process")
    print(f"{'kinematics':12s} {'settled':>8s} {'cycles':>8s} {'limit':>9s} {'ratio':>6s} "
          f"{'coarse':>8s} {'fine':>5s} {'wall [s]':>9s}")  # fmt: skip
    for kin in ("thesis", "exact"):
        wall, s = cli_run(["move", "--to", "0.3", "0.3", "0.01", "--kinematics", kin])
        print(
            f"{kin:12s} {str(s['settled']):>8s} {s['settle_cycles']:8d} "
            f"{s['drive_limit_cycles']:9.0f} {s['settle_over_drive_limit']:6.4f} "
            f"{s['phases']['coarse']:8d} {s['phases']['fine']:5d} {wall:9.1f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--long", action="store_true", help="add the 30 cm moves")
    ap.add_argument("--cases", action="store_true", help="add the disturbance cases")
    ap.add_argument("--only-cases", action="store_true", help="the disturbance cases alone")
    args = ap.parse_args()
    print(machine())
    if args.only_cases:
        cases()
        return
    problem = Problem.from_preset("thesis")
    move(problem, SHORT)  # load the compiled core and the identification from disk
    one, per = core_rate(problem, 2000, args.repeats)
    lib = library_rate(problem, args.repeats)
    cli = cli_rate(max(5, args.repeats))
    cli_far = cli_rate(max(3, args.repeats), FAR)
    print("\nCycles per second (best of repeats, same run)")
    print(f"{'what':62s} {'cycles/s':>10s} {'ratio':>7s}")
    print(f"{'open-loop core, full drive, one call for 2000 cycles':62s} {one:10.0f} {1.0:7.3f}")
    print(f"{'open-loop core, one call a cycle, directions changed each':62s} {per:10.0f} "
          f"{per / one:7.3f}")  # fmt: skip
    rows = (
        ("move() in one process", lib),
        ("frictionstage move (2 mm), whole process", cli),
        ("frictionstage move (20 mm), whole process", cli_far),
    )
    for label, r in rows:
        (cl, cs), (tl, ts) = r["cycles"], r["seconds"]
        print(f"{label}: ({cl} - {cs}) cycles / ({tl:.3f} - {ts:.3f}) s")
        print(f"{'':62s} {r['rate']:10.0f} {r['rate'] / one:7.3f}")
    if args.cases:
        cases()
    if args.long:
        long_moves()


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src"))
    main()
