"""The arithmetic of one DOP853 step: loops over the tableau against the written-out sums.

Run ``PYTHONPATH=src python benchmarks/bench_rk.py`` (about half a minute, most of it
compiling).  Both versions are compiled here, with the fastmath flags the engine gives its
stage inputs, and run on the thesis model's 42 states; a cheap stand-in replaces the
right-hand side, so the times are the step's own arithmetic: the eleven stage inputs of the
thesis model's states, the new solution, the two error estimates, the three extra stages and
the dense output's coefficients.

The baseline, ``table_*``, is how ``engine/dop853.py`` took a step before the sums were
written out (``engine/dop853sums.py``, made by ``engine/dop853gen.py``): one pass over the
states per non-zero tableau entry, the tableau and its sparsity read at run time.  The two are
timed alternately, several times, on process CPU time; the ratio is of the medians.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from numba import njit

from frictionstage.engine import dop853 as d
from frictionstage.engine.dop853sums import dense_rows, new_solution, stage_sum

_A, _B, _C, _D, _E3, _E5 = d._A, d._B, d._C, d._D, d._E3, d._E5
_NS, _NEXT, _IPOW = d._NS, d._NEXT, d._IPOW
_FAST = {"reassoc", "contract", "arcp", "nsz"}


def _sparsity(matrix):
    rows = matrix.shape[0]
    idx = np.zeros((rows, rows), dtype=np.int64)
    cnt = np.zeros(rows, dtype=np.int64)
    for s in range(rows):
        nz = [m for m in range(min(s, matrix.shape[1])) if matrix[s, m] != 0.0]
        idx[s, : len(nz)] = nz
        cnt[s] = len(nz)
    return idx, cnt


_AIDX, _ACNT = _sparsity(_A)
_BIDX = np.array([s for s in range(_NS) if _B[s] != 0.0], dtype=np.int64)
_E5IDX = np.array([s for s in range(_E5.shape[0]) if _E5[s] != 0.0], dtype=np.int64)
_E3IDX = np.array([s for s in range(_E3.shape[0]) if _E3[s] != 0.0], dtype=np.int64)


@njit(fastmath=_FAST)
def table_stage_input_fast(s, y, K, h, tmp, offsets):
    iz, ix = offsets
    for k in range(iz):
        tmp[k] = y[k]
    tmp[ix] = y[ix]
    tmp[ix + 1] = y[ix + 1]
    for q in range(_ACNT[s]):
        m = _AIDX[s, q]
        c = h * _A[s, m]
        for k in range(iz):
            tmp[k] += c * K[m, k]
        tmp[ix] += c * K[m, ix]
        tmp[ix + 1] += c * K[m, ix + 1]


@njit
def _stand_in_rhs(tmp, out):
    for k in range(tmp.shape[0]):
        out[k] = -1e-3 * tmp[k]


@njit
def table_steps(y, K, h, tmp, ynew, e5, e3, F, offsets, reps):
    n = y.shape[0]
    for _ in range(reps):
        for s in range(1, _NS):
            table_stage_input_fast(s, y, K, h, tmp, offsets)
            _stand_in_rhs(tmp, K[s])
        for k in range(n):
            ynew[k] = y[k]
        for q in range(_BIDX.shape[0]):
            m = _BIDX[q]
            c = h * _B[m]
            for k in range(n):
                ynew[k] += c * K[m, k]
        for k in range(n):
            e5[k] = 0.0
            e3[k] = 0.0
        for q in range(_E5IDX.shape[0]):
            s = _E5IDX[q]
            for k in range(n):
                e5[k] += _E5[s] * K[s, k]
        for q in range(_E3IDX.shape[0]):
            s = _E3IDX[q]
            for k in range(n):
                e3[k] += _E3[s] * K[s, k]
        _stand_in_rhs(ynew, K[_NS])
        for s in range(_NS + 1, _NEXT):
            table_stage_input_fast(s, y, K, h, tmp, offsets)
            _stand_in_rhs(tmp, K[s])
        for k in range(n):
            dy = ynew[k] - y[k]
            F[0, k] = dy
            F[1, k] = h * K[0, k] - dy
            F[2, k] = 2.0 * dy - h * (K[_NS, k] + K[0, k])
            for r in range(_IPOW - 3):
                acc = 0.0
                for s in range(_NEXT):
                    acc += _D[r, s] * K[s, k]
                F[3 + r, k] = h * acc


_stage = njit(fastmath=_FAST)(stage_sum)
_solution = njit(new_solution)
_dense = njit(dense_rows)


@njit
def written_steps(y, K, h, tmp, ynew, e5, e3, F, offsets, reps):
    for _ in range(reps):
        for s in range(1, _NS):
            _stage(s, y, K, h, tmp, offsets)
            _stand_in_rhs(tmp, K[s])
        _solution(y, K, h, ynew, e5, e3)
        _stand_in_rhs(ynew, K[_NS])
        for s in range(_NS + 1, _NEXT):
            _stage(s, y, K, h, tmp, offsets)
            _stand_in_rhs(tmp, K[s])
        _dense(y, K, h, ynew, F)


def main() -> None:
    n, offsets = 42, (24, 33)  # the thesis model: 42 states, i_z = 24, i_x = 33
    rng = np.random.default_rng(0)
    y = rng.normal(size=n)
    args = {}
    for name in ("table", "written"):
        args[name] = (y, rng.normal(size=(_NEXT, n)), 1e-6, np.zeros(n), np.zeros(n),
                      np.zeros(n), np.zeros(n), np.zeros((_IPOW, n)), offsets)  # fmt: skip
    fns = {"table": table_steps, "written": written_steps}
    for name, fn in fns.items():
        fn(*args[name], 1)
    # the same step: equal to rounding
    a, b = args["table"], args["written"]
    k0 = rng.normal(size=(_NEXT, n))
    a[1][:], b[1][:] = k0, k0
    table_steps(*a, 1)
    written_steps(*b, 1)
    diff = max(np.abs(a[4] - b[4]).max(), np.abs(a[7] - b[7]).max() / np.abs(a[7]).max())
    reps = 50_000
    times: dict[str, list[float]] = {"table": [], "written": []}
    for _ in range(7):
        for name, fn in fns.items():
            t0 = time.process_time()
            fn(*args[name], reps)
            times[name].append((time.process_time() - t0) / reps * 1e9)
    med = {k: statistics.median(v) for k, v in times.items()}
    print("DOP853 step arithmetic, 42 states, stand-in right-hand side (ns per step, CPU)")
    for name in fns:
        runs = " ".join(f"{t:.0f}" for t in times[name])
        print(f"  {name:8s} median {med[name]:7.0f}   runs {runs}")
    print(f"  written / table: {med['written'] / med['table']:.2f}")
    print(f"  largest difference of the two steps' results (relative): {diff:.1e}")


if __name__ == "__main__":
    main()
