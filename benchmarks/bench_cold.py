"""The first result on empty caches, against a baseline revision, the two processes at once.

Run ``python benchmarks/bench_cold.py --baseline REV [--pairs N]`` from the project folder
(REV: a git revision, checked out into a temporary worktree; about a minute a pair).  Each
pair starts two ``frictionstage simulate`` processes of the thesis's combined case
(directions (75, 135, 15) deg, 1 ms) at the same moment, one for this checkout and one for
the baseline, each on empty numba and project caches of its own; each process reports its
own CPU time (user + system), and the pair's ratio (this / baseline) is kept.  The order in
which the two are started alternates.  On a shared machine whose speed drifts by tens of
percent within a minute, two compiles that run side by side (one per core: numba compiles
on one thread) see the same speed, so their ratio drifts much less than either number or
than the ratio of two runs one after the other.  Prints every pair, the medians and the
range of the ratios.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from revision import ROOT, checked_out, child_env, ratio_line

#: The CLI, then its own CPU time on the last line of standard output.
CLI = (
    "import resource, sys; from frictionstage.cli import main; rc = main(); "
    "r = resource.getrusage(resource.RUSAGE_SELF); print('cpu', r.ru_utime + r.ru_stime); "
    "sys.exit(rc)"
)
FLAGS = ["simulate", "--directions", "75", "135", "15", "--duration", "1e-3", "--no-progress"]


def _start(src: Path, work: Path) -> subprocess.Popen:
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    env = child_env(PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(work / "numba"),
               XDG_CACHE_HOME=str(work / "xdg"))  # fmt: skip
    env.pop("FRICTIONSTAGE_NO_COMPILE_NOTE", None)
    return subprocess.Popen([sys.executable, "-c", CLI, *FLAGS, "--out", str(work / "out")],
                            env=env, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip


def _cpu(proc: subprocess.Popen) -> float:
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(err[-2000:])
    return float(out.split("cpu")[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare with")
    ap.add_argument("--pairs", type=int, default=4, help="pairs of concurrent cold runs")
    args = ap.parse_args()
    base_cpu, this_cpu, ratios = [], [], []
    with tempfile.TemporaryDirectory(prefix="bench-cold-") as tmp:
        tmp = Path(tmp)
        with checked_out(args.baseline, tmp / "baseline") as wt:
            for k in range(args.pairs):
                order = [("base", wt / "src"), ("this", ROOT / "src")]
                if k % 2:
                    order.reverse()
                procs = {name: _start(src, tmp / name) for name, src in order}
                cpu = {name: _cpu(p) for name, p in procs.items()}
                base_cpu.append(cpu["base"])
                this_cpu.append(cpu["this"])
                ratios.append(cpu["this"] / cpu["base"])
                print(f"pair {k + 1}: baseline {cpu['base']:.2f} s, this {cpu['this']:.2f} s, "
                      f"ratio {ratios[-1]:.3f}", flush=True)  # fmt: skip
    print("cold: the combined case's first result, CPU of the whole process [s]")
    print(f"  baseline {args.baseline}: median {statistics.median(base_cpu):.2f}")
    print(f"  this checkout: median {statistics.median(this_cpu):.2f}")
    print(ratio_line(ratios, "pairs"))


if __name__ == "__main__":
    main()
