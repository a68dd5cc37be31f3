"""The drive kernels' sine and cosine against libm's, in one compiled loop each.

Run ``PYTHONPATH=src python benchmarks/bench_sincos.py`` (seconds).  Both loops take the
phases of a long run at 1 kHz (``w t`` up to 6.3e4 rad), sum ``0.3 sin + cos`` so that
neither can be left out, and are timed alternately, seven times each, on process CPU time;
the ratio is of the medians.  :func:`frictionstage.drivebase.sin_cos` is what every
right-hand side evaluation of a harmonic or elliptical drive takes once.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np
from numba import njit

from frictionstage.drivebase import sin_cos


@njit
def _ours(xs):
    acc = 0.0
    for x in xs:
        s, c = sin_cos(x)
        acc += 0.3 * s + c
    return acc


@njit
def _libm(xs):
    acc = 0.0
    for x in xs:
        acc += 0.3 * math.sin(x) + math.cos(x)
    return acc


def main() -> None:
    xs = np.random.default_rng(0).uniform(0.0, 2e3 * math.pi * 10.0, 2_000_000)
    fns = {"sin_cos": _ours, "libm": _libm}
    for fn in fns.values():
        fn(xs[:8])
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(7):
        for name, fn in fns.items():
            t0 = time.process_time()
            fn(xs)
            times[name].append((time.process_time() - t0) / xs.size * 1e9)
    med = {k: statistics.median(v) for k, v in times.items()}
    print("sin and cos of one phase, w t in [0, 6.3e4) rad (ns per pair, CPU)")
    for name in fns:
        runs = " ".join(f"{t:.1f}" for t in times[name])
        print(f"  {name:8s} median {med[name]:6.1f}   runs {runs}")
    print(f"  sin_cos / libm: {med['sin_cos'] / med['libm']:.2f}")
    print(f"  sums equal to {abs(_ours(xs) - _libm(xs)) / xs.size:.1e} per term")


if __name__ == "__main__":
    main()
