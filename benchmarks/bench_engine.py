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
- ``stepper``: from Python, 2000 cycles as one ``advance_cycles(2000)`` against 2000 calls of
  ``advance_cycles(1)``, and 2000 calls each preceded by ``set_elliptical``;
- ``--cold``: on an empty numba cache, the first result of the combined case, then five other
  built-in configurations, each a process of its own (minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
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
        s = Stepper(pb)
        s.advance_cycles(5)
        return s
    out = {}
    s = fresh(); t = time.process_time(); s.advance_cycles(n)
    out["batched"] = (time.process_time() - t) / n
    s = fresh(); t = time.process_time()
    for _ in range(n):
        s.advance_cycles(1)
    out["one per call"] = (time.process_time() - t) / n
    s = fresh(); t = time.process_time()
    for k in range(n):
        s.set_elliptical((75 + 1e-3 * (k % 7), 135, 15), 150.0)
        s.advance_cycles(1)
    out["set_elliptical + one per call"] = (time.process_time() - t) / n
    print(json.dumps(out))
    """
)


def _env(src: Path, cache: Path) -> dict[str, str]:
    env = dict(os.environ)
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


def measure(src: Path, work: Path, cold: bool, repeats: int) -> dict[str, float]:
    """The numbers of one checkout (its ``src`` folder)."""
    res: dict[str, float] = {}
    cache = work / "numba-cache"
    env = _env(src, cache)
    four = work / "four.toml"
    four.write_text('preset = "thesis"\n[parameters]\nactuator_angles_deg = [0, 90, 180, 270]\n')
    if cold:
        shutil.rmtree(cache, ignore_errors=True)
        cpu, _ = _simulate(env, work / "c0", *COMBINED, "--duration", "1e-3")
        res["cold: combined case, first result [s]"] = cpu
        for name, flags in CONFIGS.items():
            args = flags if "--directions" in flags else [*COMBINED, *flags]
            args = [str(four) if a == "FOUR" else a for a in args]
            cpu, _ = _simulate(env, work / "c", *args, "--duration", "1e-3")
            res[f"cold: + {name} [s]"] = cpu
    _simulate(env, work / "w", *COMBINED, "--duration", "1e-3")  # warm the cache
    short = min(_simulate(env, work / "s", *COMBINED, "--duration", "1e-3")[0]
                for _ in range(repeats))  # fmt: skip
    res["start: 1 ms run, whole process [s]"] = short
    long_flags = [*COMBINED, "--duration", "10", "--sample-interval", "1e-3"]
    runs = [_simulate(env, work / "l", *long_flags) for _ in range(repeats)]
    cpu_long, summ = min(runs, key=lambda r: r[0])
    cycles = 10_000
    res["per cycle: (10 s run - 1 ms run) / cycle [us]"] = (cpu_long - short) / (cycles - 1) * 1e6
    solver = summ["solver"]
    res["per cycle: steps"] = solver["steps"] / cycles
    res["per cycle: rejected steps"] = solver["rejected_steps"] / cycles
    res["per cycle: rhs evaluations"] = solver["rhs_evaluations"] / cycles
    _, tight = _simulate(env, work / "t", *long_flags, "--rtol", "1e-12")
    dx = summ["final"]["x_m"] - tight["final"]["x_m"]
    dy = summ["final"]["y_m"] - tight["final"]["y_m"]
    res["10 s: |position - rtol 1e-12 run| [m]"] = (dx * dx + dy * dy) ** 0.5
    stepper = None
    for _ in range(repeats):
        r = subprocess.run([sys.executable, "-c", STEPPER, "2000"], env=env,
                           capture_output=True, text=True, check=True)  # fmt: skip
        got = json.loads(r.stdout)
        stepper = got if stepper is None else {k: min(v, got[k]) for k, v in stepper.items()}
    for k, v in stepper.items():
        res[f"stepper: {k} [us/cycle]"] = v * 1e6
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", help="git revision to compare with (omit: this checkout only)")
    ap.add_argument("--cold", action="store_true", help="also the cold compiles (minutes)")
    ap.add_argument("--repeats", type=int, default=3, help="runs per warm number (the best)")
    ap.add_argument("--json", type=Path, help="also write the numbers here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-engine-") as tmp:
        tmp = Path(tmp)
        columns = {}
        if args.baseline:
            wt = tmp / "baseline"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(wt),
                            args.baseline], check=True, capture_output=True)  # fmt: skip
            try:
                (tmp / "b").mkdir()
                columns[f"baseline {args.baseline}"] = measure(
                    wt / "src", tmp / "b", args.cold, args.repeats
                )
            finally:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(wt)], capture_output=True)  # fmt: skip
        (tmp / "h").mkdir()
        columns["this checkout"] = measure(ROOT / "src", tmp / "h", args.cold, args.repeats)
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
