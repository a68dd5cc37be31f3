"""The generator of :mod:`frictionstage.engine.dop853sums`: DOP853's sums as straight-line code.

The arithmetic of a DOP853 step (the stage inputs, the new solution, the error estimates
and the dense output's coefficients) written as loops over the Butcher tableau compiles,
under numba, to code that reads the tableau and its sparsity pattern at run time and makes
one pass over the states per non-zero coefficient.  Written out, every coefficient a literal
and each stage's sum one expression, it is one pass over the states per stage
(``benchmarks/bench_rk.py`` times both).  The sums are written in the tableau's order (``y +
h a0 K0 + h a3 K3 + ...``); the stage inputs are compiled with reassociation allowed, as the
loops they replace were, so their rounding may differ from that order's.

Run ``python src/frictionstage/engine/dop853gen.py`` to write the module again; the test suite
checks that the file in the tree is what this module writes, and that the step made of it
is SciPy's.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.integrate._ivp import dop853_coefficients as _dop

# SciPy's DOP853 tableau, as frictionstage.engine.dop853 takes it (this module imports
# nothing of the package, so that it runs while the generated module is missing or stale)
_A = np.asarray(_dop.A, dtype=np.float64)
_B = np.asarray(_dop.B, dtype=np.float64)
_E3 = np.asarray(_dop.E3, dtype=np.float64)
_E5 = np.asarray(_dop.E5, dtype=np.float64)
_D = np.asarray(_dop.D, dtype=np.float64)
_NS = _dop.N_STAGES
_NEXT = _dop.N_STAGES_EXTENDED
_IPOW = _dop.INTERPOLATOR_POWER

__all__ = ["generate", "TARGET"]

#: The generated module.
TARGET = Path(__file__).with_name("dop853sums.py")

_WIDTH = 96


def _num(value: float) -> str:
    return repr(float(value))


def _sum(head: str, terms: list[str], indent: str) -> list[str]:
    """``head(t0 + t1 + ...)`` wrapped to the line width (summed left to right, as written)."""
    lines = []
    line = f"{indent}{head}({terms[0]}"
    for term in terms[1:]:
        if len(line) + len(term) + 3 > _WIDTH:
            lines.append(line)
            line = f"{indent}    + {term}"
        else:
            line += f" + {term}"
    lines.append(line + ")")
    return lines


def _stage_branches() -> list[str]:
    """The body of ``stage_sum``: one branch per stage."""
    i = "    "
    out = []
    stages = [*range(1, _NS), *range(_NS + 1, _NEXT)]
    for pos, s in enumerate(stages):
        cols = [m for m in range(s) if _A[s, m] != 0.0]
        out.append(f"{i}{'if' if pos == 0 else 'elif'} s == {s}:")
        for m in cols:
            out.append(f"{i}    a{m} = h * {_num(_A[s, m])}")
        terms = ["y[k]", *(f"a{m} * K[{m}, k]" for m in cols)]
        out.append(f"{i}    for k in range(below):")
        out += _sum("tmp[k] = ", terms, i + "        ")
        out.append(f"{i}    for k in (pair, pair + 1):")
        out += _sum("tmp[k] = ", terms, i + "        ")
    return out


_HEADER = '''"""DOP853's sums, written out (generated: do not edit).

Written by :mod:`frictionstage.engine.dop853gen` from SciPy's DOP853 tableau (Hairer,
Norsett, Wanner); ``python src/frictionstage/engine/dop853gen.py`` writes it again.
Templates for numba, compiled with the loop (:mod:`frictionstage.engine.core`) and called
by the step in :mod:`frictionstage.engine.dop853`.
"""

from __future__ import annotations

__all__ = ["stage_sum", "new_solution", "dense_rows"]
'''


def _functions() -> list[str]:
    i = "    "
    b_cols = [m for m in range(_NS) if _B[m] != 0.0]
    e5_cols = [m for m in range(_E5.shape[0]) if _E5[m] != 0.0]
    e3_cols = [m for m in range(_E3.shape[0]) if _E3[m] != 0.0]
    assert max(e5_cols + e3_cols) < _NS  # the estimates need no stage past the step's
    out = [
        "",
        "",
        "# Long on purpose: one written-out branch per stage, each one pass over the states with",
        "# the stage's coefficients as literals (the module docstring).",
        "def stage_sum(s, y, K, h, tmp, offsets):  # pragma: no cover - compiled",
        f'{i}"""The input of stage ``s``, ``tmp = y + h sum_m A[s, m] K[m]``, for the states',
        f"{i}below ``offsets[0]`` and the two from ``offsets[1]``; the others' entries of ``tmp``",
        f"{i}are left as they are.  The thesis model's right-hand side reads the velocities,",
        f"{i}contact and element forces below ``i_z`` and the stage position x, y at ``i_x``:",
        f'{i}``(i_z, i_x)``; every state is ``(n, n - 2)``."""',
        f"{i}below, pair = offsets",
        *_stage_branches(),
        "",
        "",
        "def new_solution(y, K, h, ynew, e5, e3):  # pragma: no cover - compiled",
        f'{i}"""The step\'s solution ``ynew = y + h sum_m B[m] K[m]`` and its 5th- and',
        f'{i}3rd-order error estimates ``e5``, ``e3`` (without the factor h), in one pass."""',
    ]
    for m in b_cols:
        out.append(f"{i}b{m} = h * {_num(_B[m])}")
    out.append(f"{i}for k in range(y.shape[0]):")
    out += _sum("ynew[k] = ", ["y[k]", *(f"b{m} * K[{m}, k]" for m in b_cols)], i + "    ")
    out += _sum("e5[k] = ", [f"{_num(_E5[m])} * K[{m}, k]" for m in e5_cols], i + "    ")
    out += _sum("e3[k] = ", [f"{_num(_E3[m])} * K[{m}, k]" for m in e3_cols], i + "    ")
    out += [
        "",
        "",
        "def dense_rows(y, K, h, ynew, F):  # pragma: no cover - compiled",
        f'{i}"""The coefficients ``F`` of the {_IPOW}th-order dense output of the step from',
        f"{i}``y`` to ``ynew`` with all {_NEXT} stages in ``K`` (as SciPy's",
        f'{i}``Dop853DenseOutput``)."""',
        f"{i}for k in range(y.shape[0]):",
        f"{i}    dy = ynew[k] - y[k]",
        f"{i}    F[0, k] = dy",
        f"{i}    F[1, k] = h * K[0, k] - dy",
        f"{i}    F[2, k] = 2.0 * dy - h * (K[{_NS}, k] + K[0, k])",
    ]
    for r in range(_IPOW - 3):
        cols = [m for m in range(_NEXT) if _D[r, m] != 0.0]
        terms = [f"{_num(_D[r, m])} * K[{m}, k]" for m in cols]
        out += _sum(f"F[{3 + r}, k] = h * ", terms, i + "    ")
    return out


def generate() -> str:
    """The text of :mod:`frictionstage.engine.dop853sums`."""
    return _HEADER + "\n".join(_functions()) + "\n"


def main() -> int:
    TARGET.write_text(generate())
    print(f"wrote {TARGET}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
