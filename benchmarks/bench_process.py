"""A warm process's cost per drive cycle, against a baseline revision, the two at once.

Run ``python benchmarks/bench_process.py --baseline REV [--pairs N] [--sample-interval S]``
from the project folder (REV: a git revision, checked out into a temporary worktree).  The
measure is the issue's: the CPU time (user + system) of a whole warm ``frictionstage
simulate`` process of the thesis's combined case (directions (75, 135, 15) deg) over 10 s,
minus that of the same over 1 ms, per cycle (1 ms; ``--long`` for another length than
10 s: the difference of two processes whose start-ups alone vary by a tenth of a second is
noisy); ``trajectory.csv`` is sampled every
``S`` seconds (default 1e-3: a row a cycle; ``default`` for the command's own choice).
``--in-process N`` measures each side's difference inside one process instead (the least
CPU time of N runs of the command at each length, after a first short run): the same
per-cycle work, without the noise of two interpreters' start-ups.
Each pair runs this checkout's and the baseline's 10 s processes one after the other, then
their 1 ms processes, the order alternating from pair to pair (``--together``: the two of
each length at the same moment, one a core); each side has a numba cache of its own,
warmed before the first pair (with the compiled CSV formatter where the revision has one, as
``frictionstage warmup`` leaves it, unless ``--no-formatter``).  Prints every pair, the
medians and the range of the ratios (this / baseline).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from bench_cold import CLI, _cpu
from revision import ROOT, checked_out, child_env, ratio_line

FLAGS = ["simulate", "--directions", "75", "135", "15", "--no-progress"]
#: Compiles (or loads) the CSV formatter where the revision has one.
WARM_FORMATTER = (
    "import numpy as np\n"
    "try:\n    from frictionstage import csvtext\nexcept ImportError:\n    csvtext = None\n"
    "if csvtext is not None:\n    csvtext.format_rows(np.ones((1, 1)), compiled=True)\n"
)
#: ``--in-process N``: one process runs the command N times at each length, after one
#: short run; prints the least CPU time of each length.
IN_PROCESS = """
import sys, time
from frictionstage.cli import main
n, long, short, out, rest = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5:]
def run(duration):
    t = time.process_time()
    if main([*rest, "--duration", duration, "--out", out, "--overwrite"]) != 0:
        raise SystemExit("the command failed")
    return time.process_time() - t
run(short)
times = {"long": [], "short": []}
for _ in range(n):
    times["long"].append(run(long))
    times["short"].append(run(short))
print("cpu", min(times["long"]) - min(times["short"]))
"""
SHORT = 1e-3
PERIOD = 1e-3


def _start(src: Path, work: Path, duration: float, interval: str,
           repeats: int = 0) -> subprocess.Popen:  # fmt: skip
    env = child_env(PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(work / "numba"),
               XDG_CACHE_HOME=str(work / "xdg"))  # fmt: skip
    flags = list(FLAGS)
    if interval != "default":
        flags += ["--sample-interval", interval]
    if repeats:  # the difference of the two lengths, measured inside one process
        head = [IN_PROCESS, str(repeats), repr(duration), repr(SHORT), str(work / "out")]
    else:
        head = [CLI]
        flags += ["--duration", repr(duration), "--out", str(work / "out"), "--overwrite"]
    return subprocess.Popen([sys.executable, "-c", *head, *flags], env=env, cwd=work,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip


def _run(sides: list[tuple[str, Path, Path]], duration: float, interval: str,
         together: bool, repeats: int = 0) -> dict:  # fmt: skip
    if together:
        procs = {n: _start(src, work, duration, interval, repeats) for n, src, work in sides}
        return {name: _cpu(p) for name, p in procs.items()}
    return {n: _cpu(_start(src, work, duration, interval, repeats)) for n, src, work in sides}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare with")
    ap.add_argument("--pairs", type=int, default=8, help="pairs of concurrent runs")
    ap.add_argument("--sample-interval", default="1e-3", help="seconds, or 'default'")
    ap.add_argument("--together", action="store_true", help="the two sides at once")
    ap.add_argument("--long", type=float, default=10.0,
                    help="the long run [s] (longer: less of the start-up's noise)")  # fmt: skip
    ap.add_argument("--no-formatter", action="store_true",
                    help="leave the compiled CSV formatter out of the warm-up")  # fmt: skip
    ap.add_argument("--in-process", type=int, default=0, metavar="N",
                    help="each side's difference measured inside one process, the least "
                         "of N runs of each length")  # fmt: skip
    args = ap.parse_args()
    cycles = (args.long - SHORT) / PERIOD
    per = {"base": [], "this": []}
    ratios = []
    with tempfile.TemporaryDirectory(prefix="bench-process-") as tmp:
        tmp = Path(tmp)
        with checked_out(args.baseline, tmp / "baseline") as wt:
            sides = [("base", wt / "src", tmp / "base"), ("this", ROOT / "src", tmp / "this")]
            for _, _, work in sides:
                shutil.rmtree(work, ignore_errors=True)
                work.mkdir(parents=True)
            # warm both caches, and (unless --no-formatter) the CSV formatter where there is
            # one, as `frictionstage warmup` does
            _run(sides, args.long, args.sample_interval, args.together)
            if not args.no_formatter:
                for _, src, work in sides:
                    env = child_env(PYTHONPATH=str(src),
                               NUMBA_CACHE_DIR=str(work / "numba"))  # fmt: skip
                    subprocess.run([sys.executable, "-c", WARM_FORMATTER], env=env,
                                   capture_output=True, check=True)  # fmt: skip
            for k in range(args.pairs):
                order = sides if k % 2 == 0 else sides[::-1]
                if args.in_process:
                    diff = _run(order, args.long, args.sample_interval, args.together,
                                args.in_process)  # fmt: skip
                else:
                    long = _run(order, args.long, args.sample_interval, args.together)
                    short = _run(order, SHORT, args.sample_interval, args.together)
                    diff = {n: long[n] - short[n] for n in long}
                cost = {n: diff[n] / cycles * 1e6 for n in diff}
                for n in cost:
                    per[n].append(cost[n])
                ratios.append(cost["this"] / cost["base"])
                print(f"pair {k + 1}: baseline {cost['base']:.1f} us, this {cost['this']:.1f} "
                      f"us a cycle, ratio {ratios[-1]:.3f}", flush=True)  # fmt: skip
    print(f"warm process, ({args.long:g} s - {SHORT:g} s) / cycles, samples every "
          f"{args.sample_interval} s: CPU per cycle [us]")  # fmt: skip
    print(f"  baseline {args.baseline}: median {statistics.median(per['base']):.1f}")
    print(f"  this checkout: median {statistics.median(per['this']):.1f}")
    print(ratio_line(ratios, "pairs"))


if __name__ == "__main__":
    main()
