"""Speed and accuracy of the compiled core against a naive SciPy baseline.

Run ``python benchmarks/bench_speed.py`` (a few minutes) or with ``--quick`` (the naive
baseline runs 10 cycles instead of 100 and its cost is scaled; the memory run is 10 s
instead of 100 s).  See benchmarks/README.md for what every number means.

All runs are the thesis's combined case, directions (75, 135, 15) deg, on the thesis
stage.  One drive cycle is 1 ms (1 kHz).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from frictionstage.drive import EllipticalDrive
from frictionstage.engine.model import rhs_reference
from frictionstage.params import StageParameters
from frictionstage.problem import DEFAULT_RTOL, Problem, SolverOptions
from frictionstage.simulate import simulate
from frictionstage.sweep import grid, simulate_batch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from reference import reference_run  # noqa: E402

DIRECTIONS = (75.0, 135.0, 15.0)
CYCLES = 100
PERIOD = 1e-3
T_SHORT = 3e-3  # the thesis's tf
T_LONG = CYCLES * PERIOD

#: Absolute tolerance scales of the naive baseline: atol = rtol * scale, per state group of
#: d77.m (the same magnitudes as tests/reference.py uses).
NAIVE_SCALES = {
    "stage velocities (1-3)": 1e-3,
    "contact forces Fcz (4-6)": 100.0,
    "element velocities (7-15)": 0.1,
    "element forces Fcm (16-24)": 1e3,
    "elongations z and stage pose (25-36)": 1e-5,
}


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
    import scipy

    return (
        f"machine: {platform.platform()}; {cpu}; {os.cpu_count()} logical cores\n"
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"scipy {scipy.__version__}, numba {numba.__version__}"
    )


def pose(x: float, y: float, theta: float) -> np.ndarray:
    return np.array([x, y, theta])


def position_error(a: np.ndarray, b: np.ndarray) -> float:
    """Distance between the (x, y) of two poses [m]."""
    return float(math.hypot(a[0] - b[0], a[1] - b[1]))


def best_time(fn, repeats: int) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def compiled_run(params, drive, options: SolverOptions, repeats: int = 5):
    """Wall time of 100 cycles and the poses at 3 ms and at 100 cycles."""
    sampled = dataclasses.replace(options, sample_interval=PERIOD)
    problem = Problem(parameters=params, drive=drive, solver=sampled)

    def run():
        return simulate(problem, T_LONG, keep_samples=True)

    simulate(problem, 2 * PERIOD)  # load the compiled core
    wall, ds = best_time(run, repeats)
    at = ds.sel(time=[T_SHORT, T_LONG], method="nearest")
    p3 = pose(*(float(at[k][0]) for k in ("x_m", "y_m", "theta_rad")))
    p100 = pose(*(float(at[k][1]) for k in ("x_m", "y_m", "theta_rad")))
    return wall, p3, p100


def naive_run(params, drive, cycles: int):
    """solve_ivp RK45 on the Python d77.m right-hand side, contact decided inside it."""
    coeffs = drive.coefficients(params)
    rtol = 1e-9
    scale = np.empty(36)
    scale[0:3], scale[3:6], scale[6:15], scale[15:24], scale[24:36] = NAIVE_SCALES.values()
    t_end = cycles * PERIOD
    t_eval = [T_SHORT, t_end] if t_end > T_SHORT else [t_end]
    t = time.perf_counter()
    sol = solve_ivp(
        lambda tt, yy: rhs_reference(tt, yy, params, coeffs, None),
        (0.0, t_end),
        np.zeros(36),
        method="RK45",
        rtol=rtol,
        atol=rtol * scale,
        t_eval=t_eval,
    )
    wall = time.perf_counter() - t
    if not sol.success:
        raise RuntimeError(f"naive baseline failed: {sol.message}")
    poses = [pose(*sol.y[33:36, k]) for k in range(len(t_eval))]
    return wall, poses[0], poses[-1], sol.nfev


def subprocess_json(code: str) -> tuple[dict, float]:
    """Run ``code`` in a fresh interpreter; it prints one JSON line. Also the process wall."""
    t = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, cwd=ROOT
    )
    wall = time.perf_counter() - t
    if done.returncode != 0:
        raise RuntimeError(f"subprocess failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1]), wall


def whole_process(duration: float, repeats: int = 3) -> float:
    """Best wall time of the command-line tool simulating ``duration`` seconds of the
    combined case with 1 ms samples (a fresh process each time, compiled core cached)."""
    import tempfile

    best = math.inf
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [
                sys.executable, "-m", "frictionstage.cli", "simulate",
                "--directions", *(f"{d:g}" for d in DIRECTIONS),
                "--duration", f"{duration:g}", "--sample-interval", "1e-3",
                "--out", str(Path(tmp) / "run"),
            ]  # fmt: skip
            t = time.perf_counter()
            done = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=ROOT)
            wall = time.perf_counter() - t
            if done.returncode != 0:
                raise RuntimeError(f"frictionstage simulate failed:\n{done.stderr}")
        best = min(best, wall)
    return best


FIRST_RESULT = """
import time
t = time.perf_counter()
from frictionstage.params import StageParameters
from frictionstage.drive import EllipticalDrive
from frictionstage.problem import Problem
from frictionstage.simulate import simulate
t_import = time.perf_counter() - t
ds = simulate(Problem(parameters=StageParameters.preset("thesis"),
                      drive=EllipticalDrive((75, 135, 15))), 1e-3)
import json
print(json.dumps({"import_s": t_import, "first_result_s": time.perf_counter() - t}))
"""

MEMORY = """
import json, resource, time
from frictionstage.params import StageParameters
from frictionstage.drive import EllipticalDrive
from frictionstage.problem import Problem, SolverOptions
from frictionstage.simulate import simulate
problem = Problem(parameters=StageParameters.preset("thesis"), drive=EllipticalDrive((75, 135, 15)))
simulate(problem, 1e-3)  # imports and the compiled core loaded: the baseline
def rss_MB():
    # Linux: VmHWM of this process's own memory map.  ru_maxrss of an exec'd child starts at
    # the RSS of the parent it was forked from, and /proc/self/clear_refs does not reset it.
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
base = rss_MB()
try:  # Linux: reset the high-water mark, so that the peak below is the run's own
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    reset = True
except OSError:
    reset = False
samples = [0]
def sink(chunk):
    samples[0] += len(chunk.time)
t = time.perf_counter()
ds = simulate(problem.replace(solver=SolverOptions(sample_interval=1e-3)), {duration},
              keep_samples={keep}, on_chunk=sink)
print(json.dumps({{"base_MB": base, "peak_MB": rss_MB(), "reset": reset,
                  "samples": samples[0], "events": ds.sizes["event"],
                  "wall_s": time.perf_counter() - t}}))
"""


def table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)) + " |"
    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = [
        "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |" for r in rows
    ]
    return "\n".join([line, rule, *body])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="naive baseline for 10 cycles, shorter memory run"
    )
    args = parser.parse_args(argv)
    params = StageParameters.preset("thesis")
    drive = EllipticalDrive(DIRECTIONS)
    print(machine())
    print(f"case: thesis stage, combined drive {DIRECTIONS} deg, 1 kHz; 100 cycles = {T_LONG} s")
    print()

    # ------------------------------------------------------------- accuracy and speed
    tight_opts = SolverOptions(rtol=1e-12)
    wall_tight, ref3, ref100 = compiled_run(params, drive, tight_opts, repeats=2)
    check_opts = SolverOptions(rtol=1e-11)
    _, chk3, chk100 = compiled_run(params, drive, check_opts, repeats=1)
    t_ref = time.perf_counter()
    _, scipy_x, _ = reference_run(params, drive, T_SHORT, rtol=1e-12, t_eval=[T_SHORT])
    wall_scipy_ref = time.perf_counter() - t_ref
    scipy3 = pose(*scipy_x[-1, 33:36])
    tight_vs_scipy = position_error(ref3, scipy3)

    naive_cycles = 10 if args.quick else CYCLES
    wall_naive, naive3, naive_end, naive_nfev = naive_run(params, drive, naive_cycles)
    naive_per_cycle = wall_naive / naive_cycles

    header = [
        "method",
        "error vs tight reference after 3 ms [m]",
        "error after 100 cycles [m]",
        "wall time for 100 cycles [s]",
        "cycles per second",
        "ratio to naive baseline (per-cycle cost, naive / method)",
    ]
    rows: list[list[str]] = []
    naive_label = "naive: solve_ivp RK45, Python d77.m RHS, switch in RHS, rtol 1e-9"
    naive_wall_100 = naive_per_cycle * CYCLES
    rows.append(
        [
            naive_label + (" (10 cycles, scaled)" if args.quick else ""),
            f"{position_error(naive3, ref3):.2e}",
            "n/a (--quick)" if args.quick else f"{position_error(naive_end, ref100):.2e}",
            f"{naive_wall_100:.2f}" + (" *" if args.quick else ""),
            f"{1.0 / naive_per_cycle:.1f}",
            "1",
        ]
    )

    def compiled_row(label: str, options: SolverOptions, *, kept_1us: bool = False):
        wall, p3, p100 = compiled_run(params, drive, options)
        if kept_1us:
            # The same solution (sampling does not change the steps), timed as a user's
            # default call: 1 us samples, all kept in the returned dataset.
            simulate(Problem(parameters=params, drive=drive), 2 * PERIOD)
            problem = Problem(parameters=params, drive=drive, solver=options)
            wall, _ = best_time(lambda: simulate(problem, T_LONG), 3)
        rows.append(
            [
                label,
                f"{position_error(p3, ref3):.2e}",
                f"{position_error(p100, ref100):.2e}",
                f"{wall:.4f}",
                f"{CYCLES / wall:.0f}",
                f"{naive_per_cycle / (wall / CYCLES):.0f}",
            ]
        )

    compiled_row(
        f"compiled DOP853, defaults (rtol {DEFAULT_RTOL:g}, 1 us samples kept)",
        SolverOptions(),
        kept_1us=True,
    )
    compiled_row(
        f"compiled, rtol {DEFAULT_RTOL:g}, 1 ms samples", SolverOptions(sample_interval=1e-3)
    )
    compiled_row("compiled, rtol 1e-9, 1 ms samples", SolverOptions(rtol=1e-9))
    compiled_row(
        f"compiled, rtol {DEFAULT_RTOL:g}, free_flight='integrate'",
        SolverOptions(free_flight="integrate"),
    )
    rows.append(
        [
            "tight reference: compiled, rtol 1e-12",
            f"{tight_vs_scipy:.2e} (vs SciPy ref.)",
            "0 (is the reference)",
            f"{wall_tight:.4f}",
            f"{CYCLES / wall_tight:.0f}",
            f"{naive_per_cycle / (wall_tight / CYCLES):.0f}",
        ]
    )
    print(table(header, rows))
    print()
    if args.quick:
        print(f"* naive baseline ran {naive_cycles} cycles ({wall_naive:.2f} s); scaled to 100")
    print(
        f"naive baseline: {naive_nfev} RHS evaluations for {naive_cycles} cycles; "
        "atol = 1e-9 x (" + ", ".join(f"{k} {v:g}" for k, v in NAIVE_SCALES.items()) + ")"
    )
    print(
        "tight reference is converged: at 3 ms it differs from tests/reference.py "
        f"(SciPy DOP853, rtol 1e-12, located events; {wall_scipy_ref:.1f} s) by "
        f"{tight_vs_scipy:.2e} m in (x, y) and {abs(ref3[2] - scipy3[2]):.2e} rad in theta; "
        f"from the compiled core at rtol 1e-11 by {position_error(ref3, chk3):.2e} m (3 ms) and "
        f"{position_error(ref100, chk100):.2e} m (100 cycles)"
    )
    print(
        f"reference pose after 100 cycles: x = {ref100[0]:.6e} m, y = {ref100[1]:.6e} m, "
        f"theta = {ref100[2]:.6e} rad"
    )
    print()

    # ------------------------------------------------------------- scaling and overheads
    print("linearity in simulated time (sample_interval 1 ms, samples kept):")
    sampled_ms = Problem(parameters=params, drive=drive, solver=SolverOptions(sample_interval=1e-3))
    w1, _ = best_time(lambda: simulate(sampled_ms, 1.0), 3)
    w10, _ = best_time(lambda: simulate(sampled_ms, 10.0), 2)
    verdict = "ok" if w10 / w1 <= 11 else "NOT LINEAR"
    print(
        f"  1 s: {w1:.3f} s wall; 10 s: {w10:.3f} s wall; ratio {w10 / w1:.2f} (<= 11: {verdict})"
    )
    print()

    print(
        "whole process: `frictionstage simulate --directions 75 135 15 --duration D "
        "--sample-interval 1e-3 --out DIR` (best of 3):"
    )
    w_short = whole_process(1e-3)
    w_long = whole_process(10.0)
    cycles = (10.0 - 1e-3) / PERIOD
    rate = cycles / (w_long - w_short)
    print(
        f"  1 ms run {w_short:.2f} s, 10 s run {w_long:.2f} s: {rate:,.0f} cycles/s for the "
        f"difference ({cycles:.0f} cycles), {naive_per_cycle * rate:,.0f} times the naive "
        "baseline's per-cycle rate measured above"
    )
    print()

    print("disk-cache load, fresh process, cache warm (import + first 1 ms simulate):")
    for k in (1, 2):
        out, proc_wall = subprocess_json(FIRST_RESULT)
        print(
            f"  process {k}: import {out['import_s']:.2f} s, time to first result "
            f"{out['first_result_s']:.2f} s (whole process incl. interpreter {proc_wall:.2f} s)"
        )
    print()

    long = 10.0 if args.quick else 100.0
    print("peak memory (RSS) of fresh processes, sample_interval 1 ms:")
    for duration, keep in ((1.0, False), (long, False), (long, True)):
        out, _ = subprocess_json(MEMORY.format(duration=duration, keep=keep))
        how = "kept in the dataset" if keep else "streamed, keep_samples=False"
        during = "peak during the run" if out["reset"] else "peak (not reset)"
        print(
            f"  {duration:>5g} s simulated, {out['samples']:>6d} samples {how}: "
            f"{out['base_MB']:.0f} MB after imports, {during} {out['peak_MB']:.0f} MB "
            f"(+{out['peak_MB'] - out['base_MB']:.0f} MB; {out['events']} contact events "
            f"held), wall {out['wall_s']:.2f} s"
        )
    print()

    print("batch throughput, simulate_batch (pool time includes starting the workers):")
    dirs = [(a, (a + 60.0) % 360.0, (a + 120.0) % 360.0) for a in np.arange(0.0, 360.0, 9.0)]
    sweep = grid(Problem(parameters=params, drive=drive), directions_deg=dirs)
    for duration in (T_SHORT, 1.0):
        label = f"{len(sweep)} runs of {duration * 1e3:g} ms"
        for processes in (1, 2):
            t = time.perf_counter()
            ds = simulate_batch(sweep, duration, processes=processes)
            wall = time.perf_counter() - t
            failed = ds.attrs["failed_runs"]
            mode = "serial" if processes == 1 else f"pool, processes={processes}"
            print(
                f"  {label}, {mode}: {len(sweep) / wall:.1f} runs/s ({wall:.2f} s"
                + (f", {failed} failed" if failed else "")
                + ")"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
