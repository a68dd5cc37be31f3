"""The engine's costs, side by side with a baseline revision, in one run.

Run ``python benchmarks/bench_engine.py --baseline REV`` (REV: a git revision, checked out
into a temporary worktree) from the project folder.  Every number is the CPU time (user +
system) of a whole child process, or measured inside one, for this checkout and for the
baseline, one after the other in the same run; the table gives each and their ratio
(this / baseline).  See benchmarks/README.md.

Measured (the thesis's combined case, directions (75, 135, 15) deg, 1 kHz):

- ``start``: a warm ``frictionstage simulate --duration 1e-3`` process (the compiled core is
  in the disk cache; 1 cycle);
- ``per cycle``: a warm 10 s ``simulate`` at 1 ms samples minus the 1 ms one, per cycle, with
  the steps and right-hand side evaluations per cycle and the final position's distance from
  a run at ``rtol = 1e-12``;
- ``stepper``: from Python, 10,000 cycles as one ``advance_cycles(10000)`` against 10,000
  calls of ``advance_cycles(1)``, and 10,000 calls each preceded by ``set_elliptical``; the
  right-hand side alone in a compiled loop (every tip in contact), and the floor it sets:
  the right-hand side evaluations of a cycle times that cost;
- ``--cold``: on an empty numba cache, the first result of the combined case, then five other
  built-in configurations, each a process of its own (minutes).
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

from revision import ROOT, checked_out, child_env

CLI = "import sys; from frictionstage.cli import main; sys.exit(main())"
COMBINED = ["--directions", "75", "135", "15"]
#: The built-in configurations of the cold measurement, after the combined case.
CONFIGS = {
    "lugre": ["--friction", "lugre"],
    "stick-slip": ["--friction", "stick-slip"],
    "exact kinematics": ["--kinematics", "exact"],
    "four actuators": ["--params", "FOUR", "--directions", "75", "135", "15", "40"],
    "regularized": ["--friction", "regularized"],
}  # fmt: skip

STEPPER = textwrap.dedent(
    """
    import json, sys, time
    from frictionstage import EllipticalDrive, Problem, Stepper
    pb = Problem.from_preset("thesis").replace(drive=EllipticalDrive((75, 135, 15)))
    n = int(sys.argv[1])
    def fresh():
        # a new stepper, its per-cycle entry and its drive update loaded: none of the timed
        # calls below loads anything
        s = Stepper(pb)
        s.advance_cycles(5)
        s.advance_cycles(1)
        s.set_elliptical((75.0, 135.0, 15.0), 150.0)  # the drive's own values: no restart
        return s
    out = {}
    s = fresh(); t = time.process_time(); s.advance_cycles(n)
    out["batched"] = (time.process_time() - t) / n
    rhs_per_cycle = s.statistics["rhs_evaluations"] / (n + 6)
    s = fresh(); t = time.process_time()
    for _ in range(n):
        s.advance_cycles(1)
    out["one per call"] = (time.process_time() - t) / n
    s = fresh(); t = time.process_time()
    for k in range(n):
        s.set_elliptical((75 + 1e-3 * (k % 7), 135, 15), 150.0)
        s.advance_cycles(1)
    out["set_elliptical + one per call"] = (time.process_time() - t) / n
    # the right-hand side alone, in a compiled loop, every tip in contact
    import numpy as np
    from numba import njit
    rhs = s._core.functions["rhs_fast"]
    @njit
    def many(k, t, y, mode, P, FP, DP, f, rw):
        for i in range(k):
            rhs(t + i * 1e-12, y, mode, P, FP, DP, f, rw)
    y = s.full_state.copy(); mode = np.ones(3, dtype=np.int64); f = np.zeros(y.size)
    args = (0.0, y, mode, s._P, s._FP, s._DP, f, s._ws.rw)
    many(10, *args)
    t = time.process_time(); many(1_000_000, *args)
    out["rhs alone"] = (time.process_time() - t) / 1_000_000
    out["rhs floor (rhs per cycle x rhs alone)"] = rhs_per_cycle * out["rhs alone"]
    print(json.dumps(out))
    """
)


def _env(src: Path, cache: Path) -> dict[str, str]:
    env = child_env()
    env["PYTHONPATH"] = str(src)
    env["NUMBA_CACHE_DIR"] = str(cache)
    env.pop("FRICTIONSTAGE_NO_COMPILE_NOTE", None)
    return env


def _cpu(cmd: list[str], env: dict[str, str]) -> tuple[float, str]:
    """CPU seconds (user + system) of one child process, and its standard output."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{r.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, r.stdout


def _simulate(env, out: Path, *flags: str) -> tuple[float, dict]:
    if out.exists():
        shutil.rmtree(out)
    cmd = [sys.executable, "-c", CLI, "simulate", *flags, "--out", str(out), "--no-progress"]
    cpu, _ = _cpu(cmd, env)
    return cpu, json.loads((out / "summary.json").read_text())


class Checkout:
    """One checkout under measurement: its sources, a work folder and a numba cache."""

    def __init__(self, src: Path, work: Path) -> None:
        work.mkdir(parents=True, exist_ok=True)
        self.work = work
        self.cache = work / "numba-cache"
        self.env = _env(src, self.cache)
        self.four = work / "four.toml"
        self.four.write_text(
            'preset = "thesis"\n[parameters]\nactuator_angles_deg = [0, 90, 180, 270]\n'
        )
        self.res: dict[str, float] = {}

    def run(self, name: str, *flags: str) -> tuple[float, dict]:
        flags = tuple(str(self.four) if a == "FOUR" else a for a in flags)
        return _simulate(self.env, self.work / name, *flags)

    def stepper(self) -> dict[str, float]:
        r = subprocess.run([sys.executable, "-c", STEPPER, "10000"], env=self.env,
                           capture_output=True, text=True, check=True)  # fmt: skip
        return json.loads(r.stdout)


def measure(checkouts: list[Checkout], cold: bool, repeats: int) -> None:
    """Every number for every checkout, each step taken by all of them in turn (so that
    a change of the machine's speed during the run affects every column alike)."""
    short_flags = (*COMBINED, "--duration", "1e-3")
    if cold:
        for c in checkouts:
            shutil.rmtree(c.cache, ignore_errors=True)
        for c in checkouts:
            c.res["cold: combined case, first result [s]"] = c.run("c0", *short_flags)[0]
        for name, flags in CONFIGS.items():
            args = flags if "--directions" in flags else (*COMBINED, *flags)
            for c in checkouts:
                c.res[f"cold: + {name} [s]"] = c.run("c", *args, "--duration", "1e-3")[0]
    long_flags = (*COMBINED, "--duration", "10", "--sample-interval", "1e-3")
    for c in checkouts:
        # warm the cache: the loop and the model, what a long run compiles besides (the CSV
        # formatter), the stepping interface's entry and its drive update
        c.run("w", *short_flags)
        c.run("w", *long_flags)
        c.stepper()
    # Each repeat measures a 1 ms run and a 10 s run back to back (their difference is the
    # per-cycle cost of that moment) and the stepper; the medians over repeats are kept,
    # which a drift of the machine's speed moves less than a minimum of each would.
    summaries = {}
    cycles = 10_000
    samples: dict[int, dict[str, list[float]]] = {id(c): {} for c in checkouts}
    for _ in range(repeats):
        for c in checkouts:
            got = samples[id(c)]
            short = c.run("s", *short_flags)[0]
            cpu_long, summaries[id(c)] = c.run("l", *long_flags)
            got.setdefault("start: 1 ms run, whole process [s]", []).append(short)
            got.setdefault("per cycle: (10 s run - 1 ms run) / cycle [us]", []).append(
                (cpu_long - short) / (cycles - 1) * 1e6
            )
            for k, v in c.stepper().items():
                unit = "us" if k == "rhs alone" else "us/cycle"
                got.setdefault(f"stepper: {k} [{unit}]", []).append(v * 1e6)
    for c in checkouts:
        for k, values in samples[id(c)].items():
            c.res[k] = statistics.median(values)
        solver = summaries[id(c)]["solver"]
        c.res["per cycle: steps"] = solver["steps"] / cycles
        c.res["per cycle: rejected steps"] = solver["rejected_steps"] / cycles
        c.res["per cycle: rhs evaluations"] = solver["rhs_evaluations"] / cycles
        _, tight = c.run("t", *long_flags, "--rtol", "1e-12")
        dx = summaries[id(c)]["final"]["x_m"] - tight["final"]["x_m"]
        dy = summaries[id(c)]["final"]["y_m"] - tight["final"]["y_m"]
        c.res["10 s: |position - rtol 1e-12 run| [m]"] = (dx * dx + dy * dy) ** 0.5


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", help="git revision to compare with (omit: this checkout only)")
    ap.add_argument("--cold", action="store_true", help="also the cold compiles (minutes)")
    ap.add_argument("--repeats", type=int, default=5, help="runs per warm number (the median)")
    ap.add_argument("--json", type=Path, help="also write the numbers here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-engine-") as tmp:
        tmp = Path(tmp)
        checkouts: dict[str, Checkout] = {}
        with checked_out(args.baseline, tmp / "baseline") as wt:
            if wt is not None:
                checkouts[f"baseline {args.baseline}"] = Checkout(wt / "src", tmp / "b")
            checkouts["this checkout"] = Checkout(ROOT / "src", tmp / "h")
            measure(list(checkouts.values()), args.cold, args.repeats)
        columns = {name: c.res for name, c in checkouts.items()}
    names = list(columns)
    keys = list(columns[names[-1]])
    width = max(len(k) for k in keys)
    print(
        f"{'':{width}}  "
        + "  ".join(f"{n:>22}" for n in names)
        + ("  ratio" if len(names) > 1 else "")
    )
    for k in keys:
        vals = [columns[n].get(k) for n in names]
        line = f"{k:{width}}  " + "  ".join(
            f"{v:>22.4g}" if v is not None else f"{'-':>22}" for v in vals
        )
        if len(vals) > 1 and vals[0]:
            line += f"  {vals[1] / vals[0]:.3f}"
        print(line)
    if args.json:
        args.json.write_text(json.dumps(columns, indent=2))


if __name__ == "__main__":
    main()
