"""The compiled CSV formatter against CPython's ``%.15g``, on the rows of a real run.

Run ``python benchmarks/bench_csv.py [--rounds 5]`` from the project folder.  It runs
``frictionstage simulate`` of the thesis's combined case (directions (75, 135, 15) deg) over
10 s at 1 ms samples, reads its ``trajectory.csv`` back (10,001 rows of 13 numbers) and
formats those rows with :func:`frictionstage.csvtext.format_rows` both ways, alternating,
``--rounds`` times; it prints the CPU time a row of each (the least of the rounds), their
ratio, and that the two texts are the same.  Then the formatter's load in a fresh process
that has loaded nothing else compiled (what a first call costs there).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from revision import child_env

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

LOAD = (
    "import time; import numpy as np; from frictionstage import csvtext; "
    "t = time.process_time(); csvtext.format_rows(np.ones((1, 1)), compiled=True); "
    "print(time.process_time() - t)"
)


def main() -> None:
    from frictionstage import csvtext

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        subprocess.run([sys.executable, "-m", "frictionstage.cli", "simulate", "--directions",
                        "75", "135", "15", "--duration", "10", "--sample-interval", "1e-3",
                        "--no-progress", "--out", str(out)], check=True, capture_output=True,
                       env=child_env(PYTHONPATH=str(ROOT / "src")))  # fmt: skip
        block = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    csvtext.format_rows(block[:2], compiled=True)  # load (or compile) it first
    best = {True: np.inf, False: np.inf}
    texts = {}
    for _ in range(args.rounds):
        for compiled in (False, True):
            t = time.process_time()
            texts[compiled] = csvtext.format_rows(block, compiled=compiled)
            best[compiled] = min(best[compiled], time.process_time() - t)
    rows = block.shape[0]
    print(f"{rows} rows of {block.shape[1]} numbers, the least of {args.rounds} rounds:")
    print(f"  CPython %.15g: {best[False] / rows * 1e6:.2f} us a row")
    print(f"  compiled:      {best[True] / rows * 1e6:.2f} us a row")
    print(f"  ratio (compiled / CPython): {best[True] / best[False]:.3f}")
    print(f"  the same text: {texts[True] == texts[False]}")
    env = child_env(PYTHONPATH=str(ROOT / "src"))
    load = subprocess.run([sys.executable, "-c", LOAD], capture_output=True, text=True,
                          check=True, env=env)  # fmt: skip
    print(f"  its load in a fresh process: {float(load.stdout) * 1e3:.1f} ms of CPU")


if __name__ == "__main__":
    main()
