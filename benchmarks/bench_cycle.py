"""The loop's cost per cycle alone, against a baseline revision, in alternating fresh processes.

Run ``python benchmarks/bench_cycle.py --baseline REV [--triples N]`` from the project folder
(REV: a git revision, checked out into a temporary worktree; about a minute plus a compile
per checkout).  Each measurement is a fresh process that advances the thesis's combined case
(directions (75, 135, 15) deg, 1 kHz, no samples) with ``Stepper.advance`` in four blocks of
0.3 s of simulated time and prints the best block's CPU time per cycle.  The processes run in
triples, baseline - this checkout - baseline, and the ratio of each triple (this checkout
against the mean of the two baseline runs around it) is kept: on a shared machine whose
speed drifts by tens of percent over a minute, the ratio of neighbours drifts much less than
either number.  Prints the medians and the range of the ratios.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from revision import ROOT, checked_out, child_env, ratio_line

BLOCKS = """
import time
from frictionstage import Problem, Stepper
p = Problem.from_preset("thesis").with_values(
    {"drive.directions_deg": [75, 135, 15], "solver.sample_interval": 1.0}
)
Stepper(p).advance(0.01)  # loads (or compiles) the core
best = float("inf")
for _ in range(4):
    s = Stepper(p)
    t = time.process_time()
    s.advance(0.3)
    best = min(best, (time.process_time() - t) / 300)
print(best * 1e6)
"""


def _cycle_us(src: Path, cache: Path) -> float:
    env = child_env(PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(cache))
    r = subprocess.run([sys.executable, "-c", BLOCKS], env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return float(r.stdout.split()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare with")
    ap.add_argument("--triples", type=int, default=10, help="baseline-this-baseline triples")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-cycle-") as tmp:
        tmp = Path(tmp)
        with checked_out(args.baseline, tmp / "baseline") as wt:
            base = (wt / "src", tmp / "cache-baseline")
            this = (ROOT / "src", tmp / "cache-this")
            _cycle_us(*base), _cycle_us(*this)  # compile both first
            a_runs, b_runs, ratios = [], [], []
            for _ in range(args.triples):
                a1, b, a2 = _cycle_us(*base), _cycle_us(*this), _cycle_us(*base)
                a_runs += [a1, a2]
                b_runs.append(b)
                ratios.append(b / (0.5 * (a1 + a2)))
    print("per cycle, the loop alone (best of four 0.3 s blocks a process) [us]")
    print(f"  baseline {args.baseline}: median {statistics.median(a_runs):.1f}, "
          f"best {min(a_runs):.1f}")  # fmt: skip
    print(f"  this checkout: median {statistics.median(b_runs):.1f}, best {min(b_runs):.1f}")
    print(ratio_line(ratios, "triples"))


if __name__ == "__main__":
    main()
