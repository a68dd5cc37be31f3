"""The stepping interface's cost per call: one ``advance_cycles(1)`` per cycle, and with
``set_elliptical`` before each call, as ratios to a batched cycle measured in the same block.

Run ``python benchmarks/bench_per_call.py [BLOCKS] [CYCLES]`` (default 40 blocks of 1,000
cycles, about a minute).  Three steppers of the thesis's combined case advance in turn, a
block each: batched (one call for the block), one call per cycle, and one call per cycle
with the directions changed before each (a controller's pattern).  The medians of the
per-block ratios are printed: on this shared machine the cost of a cycle drifts by 10-40 %
over a minute, a ratio within one block much less.
"""

from __future__ import annotations

import statistics
import sys
import time

from frictionstage import EllipticalDrive, Problem, Stepper


def main(blocks: int = 40, cycles: int = 1000) -> None:
    pb = Problem.from_preset("thesis").replace(drive=EllipticalDrive((75.0, 135.0, 15.0)))
    batched, per_call, steered = (Stepper(pb) for _ in range(3))
    for st in (batched, per_call, steered):
        for _ in range(5):  # the second call of a stepper loads its per-cycle entry
            st.advance_cycles(1)
    cost: dict[str, list[float]] = {"batched": [], "per call": [], "set_elliptical": []}
    for _ in range(blocks):
        t = time.process_time()
        batched.advance_cycles(cycles)
        cost["batched"].append((time.process_time() - t) / cycles)
        t = time.process_time()
        for _ in range(cycles):
            per_call.advance_cycles(1)
        cost["per call"].append((time.process_time() - t) / cycles)
        t = time.process_time()
        for k in range(cycles):
            steered.set_elliptical((75.0 + 1e-3 * (k % 7), 135.0, 15.0), 150.0)
            steered.advance_cycles(1)
        cost["set_elliptical"].append((time.process_time() - t) / cycles)
    base = cost["batched"]
    print(f"batched cycle: {statistics.median(base) * 1e6:.1f} us (median of {blocks} blocks)")
    for name in ("per call", "set_elliptical"):
        ratios = [c / b for c, b in zip(cost[name], base, strict=True)]
        extra = [(c - b) * 1e6 for c, b in zip(cost[name], base, strict=True)]
        print(
            f"{name}: {statistics.median(ratios):.3f} x a batched cycle "
            f"(+{statistics.median(extra):.2f} us a call)"
        )


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
