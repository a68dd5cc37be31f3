"""The compiled core: its phases' parts on known polynomials, the one table of named slots,
and a cache that rebuilds when any source compiled into it changes."""

import inspect
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest

from frictionstage.engine import core, dop853, integrate, layout
from frictionstage.friction import FRICTION_LAWS

SRC = Path(core.__file__).resolve().parents[1]
IPOW = 7


def _basis(x):
    """The DOP853 dense-output basis of dop853.dense_scalar: x, x(1-x), x^2(1-x), ..."""
    out = []
    for r in range(IPOW):
        a, b = (r + 2) // 2, (r + 1) // 2  # powers of x and of (1 - x)
        out.append(x**a * (1 - x) ** b)
    return np.array(out)


def _coefficients_for(poly):
    """``(g_old, Fg)`` whose dense output is the polynomial ``poly`` (numpy, highest first,
    degree <= 7) on [0, 1]."""
    xs = np.linspace(0.0, 1.0, 30)
    g0 = np.polyval(poly, 0.0)
    A = np.array([_basis(x) for x in xs])
    Fg, *_ = np.linalg.lstsq(A, np.polyval(poly, xs) - g0, rcond=None)
    assert np.allclose(A @ Fg + g0, np.polyval(poly, xs), atol=1e-12)
    return g0, Fg


def _with_rate(poly):
    return _coefficients_for(poly), _coefficients_for(np.polyder(poly))


@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
def test_first_root_on_known_polynomials(compiled, thesis):
    if compiled:
        from frictionstage import EllipticalDrive, Problem
        from frictionstage.stepping import Stepper

        stepper = Stepper(Problem(parameters=thesis, drive=EllipticalDrive((0, 0, 0))))
        compiled_root = stepper._core.functions["first_root"]

        @numba.njit
        def first_root(g_old, Fg, gd_old, Fgd, upward, nsub):
            # the loop's own compiled function (only compiled code calls it: no wrapper)
            return compiled_root(g_old, Fg, gd_old, Fgd, upward, nsub)
    else:
        first_root = dop853.first_root
    # an upward crossing at 0.3 (and a downward one at 0.8)
    (g0, Fg), (d0, Fd) = _with_rate(np.poly([0.3, 0.8]) * -1.0)
    assert first_root(g0, Fg, d0, Fd, True, 16) == pytest.approx(0.3, abs=1e-14)
    assert first_root(g0, Fg, d0, Fd, False, 16) == pytest.approx(0.8, abs=1e-14)
    # a grazing pair inside one of the 16 sub-intervals: found at its first root
    (g0, Fg), (d0, Fd) = _with_rate(np.poly([0.5010, 0.5015]) * -1.0)
    root = first_root(g0, Fg, d0, Fd, True, 16)
    # (the slope there is 5e-4: the polynomial's representation, good to ~1e-15, places the
    # root to ~1e-12)
    assert root == pytest.approx(0.5010, abs=1e-10)
    assert dop853.dense_scalar(root, g0, Fg) >= 0.0  # on the contact side
    assert dop853.dense_scalar(np.nextafter(root, -1.0) - 1e-15, g0, Fg) < 0.0
    # no crossing at all
    (g0, Fg), (d0, Fd) = _with_rate(np.array([1.0, 0.0, 0.5]))  # x^2 + 0.5 > 0
    assert first_root(g0, Fg, d0, Fd, True, 16) == -1.0
    assert first_root(g0, Fg, d0, Fd, False, 16) == -1.0


def test_solve_in_place_matches_lapack_and_flags_a_singular_system():
    from frictionstage.engine import model

    rng = np.random.default_rng(7)
    for m in (1, 2, 6, 12):
        A = rng.normal(size=(12, 12))
        A[:m, :m] += np.diag(np.full(m, 0.1))  # some need pivoting: no dominant diagonal
        b = rng.normal(size=12)
        expect = np.linalg.solve(A[:m, :m], b[:m])
        A_work, b_work = A.copy(), b.copy()
        model.solve_in_place(A_work, b_work, m)
        assert np.allclose(b_work[:m], expect, rtol=1e-10, atol=1e-12)
        assert np.array_equal(b_work[m:], b[m:])  # the rest of the buffer is untouched
    # a zero first column needs a row swap, and a singular matrix gives NaN
    A = np.array([[0.0, 1.0], [2.0, 0.0]])
    b = np.array([3.0, 4.0])
    model.solve_in_place(A, b, 2)
    assert np.allclose(b, [2.0, 3.0])
    A = np.array([[1.0, 2.0], [2.0, 4.0]])
    b = np.array([1.0, 1.0])
    model.solve_in_place(A, b, 2)
    assert np.isnan(b).all()


def test_hermite_extremum_of_a_known_cubic():
    # g(s) = (s - 0.4)^2 (2 - s) - 0.1 on [0, 1]: a minimum at 0.4, a maximum at 22/15 (outside)
    g = np.poly1d([-1.0, 2.8, -1.76, 0.32 - 0.1])
    dg = g.deriv()
    h = 2.0  # the step: derivatives are per unit time, s = t / h
    has_max, vmax, has_min, vmin = dop853.hermite_extremum(g(0), g(1), dg(0) / h, dg(1) / h, h)
    assert has_min and not has_max
    assert vmin == pytest.approx(g(0.4), abs=1e-12)


def test_error_norm_is_the_dop853_estimate():
    rng = np.random.default_rng(1)
    n = layout.N_ALL
    K = rng.normal(size=(16, n))
    y, ynew = rng.normal(size=n), rng.normal(size=n)
    atol, rtol, h = np.full(n, 1e-6), 1e-8, 1e-4
    e5 = dop853._E5 @ K[: dop853._E5.shape[0]]
    e3 = dop853._E3 @ K[: dop853._E3.shape[0]]
    sc = atol + rtol * np.maximum(np.abs(y), np.abs(ynew))
    keep = np.r_[0 : layout.N_PHYS, layout.N_CORE : n]  # the quadratures are not controlled
    err5 = np.sum((e5 / sc)[keep] ** 2)
    err3 = np.sum((e3 / sc)[keep] ** 2)
    expect = h * err5 / np.sqrt((err5 + 0.01 * err3) * keep.size)
    rk = integrate.RkWork(K, np.zeros(n), ynew, None, None, e5, e3)  # as the step wrote them
    lay = layout.state_layout(3)
    got = dop853.error_norm(h, y, rk, atol, rtol, (lay.n_physical, lay.n_core))
    assert got == pytest.approx(expect, rel=1e-12)


def test_compiled_functions_take_at_most_six_arguments():
    """The loop's functions take its state, buffers and work as named tuples (State, End,
    Output, Step, Workspace ...), not as long lists of arrays; only the right-hand sides keep
    the model's contract ``(t, y, mode, P, FP, DP, out, rw)``."""
    model_contract = {"rhs_fast", "rhs_general", "rhs_bondgraph", "rhs_entry", "evaluate_rhs"}
    for module, names in core.TEMPLATE_MODULES.items():
        for name in names:
            n = len(inspect.signature(getattr(module, name)).parameters)
            limit = 8 if name in model_contract else 6
            assert n <= limit, f"{module.__name__}.{name} takes {n} arguments"


def test_layout_constants_are_the_three_actuator_table():
    values = layout.state_layout(3).constants()
    for name, value in values.items():
        assert getattr(layout, name) == value, name
    lay = layout.state_layout(4, vertical=True, law_states=2)
    assert (lay.n_physical, lay.n_core, lay.zs, lay.law, lay.n_total) == (46, 52, 52, 54, 62)
    assert lay.names(("bx", "by"))[-2:] == ("bx4", "by4")


def test_no_raw_index_into_packed_vectors_in_src():
    """Packed parameter vectors (P, fp, dp) and the compiled model's state vectors are read
    through the named slots of frictionstage.engine.layout (or of the law's and drive's own
    tables), never by a bare number."""
    packed = re.compile(r"\b(P|FP|fp|DP|dp)\[\s*-?\d")
    state = re.compile(r"\b(y|y0|yv|out|ynew|tmp|xdot|x)\[\s*(\.\.\.,\s*)?\d+\s*(\]|\+|:)")
    compiled = {"model.py", "reference.py", "dop853.py", "dop853sums.py", "events.py",
                "integrate.py", "freeflight.py", "stepping.py", "stepreadout.py", "stepdrive.py",
                "stepstart.py", "simulate.py"}  # fmt: skip
    offenders = []
    for path in sorted(SRC.rglob("*.py")):
        if path.name == "layout.py":
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            if packed.search(code) or (path.name in compiled and state.search(code)):
                offenders.append(f"{path.relative_to(SRC)}:{n}: {line.strip()}")
    assert offenders == []


def test_cache_hash_covers_every_source_compiled_in(thesis):
    from frictionstage import EllipticalDrive, Problem
    from frictionstage.stepping import Stepper

    stepper = Stepper(Problem(parameters=thesis, drive=EllipticalDrive((0, 0, 0))))
    files = {Path(f).name for f in core._sources(stepper._config)}
    for module in (*core.TEMPLATE_MODULES, layout, core):
        assert Path(inspect.getsourcefile(module)).name in files
    from frictionstage.drive import harmonic_voltages, sampled_voltages, single_harmonic_voltages

    assert "friction.py" in files
    for kernel in (harmonic_voltages, sampled_voltages, single_harmonic_voltages):
        assert Path(inspect.getsourcefile(kernel.py_func)).name in files  # drivebase.py
    assert core.source_hash(stepper._config) is not None
    assert FRICTION_LAWS["thesis"].__module__ == "frictionstage.friction"


_LAW_MODULE = """
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from frictionstage import FrictionLaw, LawKernels, register_friction_law
from frictionstage.friction import _p

FACTOR = {factor}


@njit
def _force(fp, dvx, dvy, fz, fz_rate, y, iz, out):
    speed = math.hypot(dvx, dvy)
    fx = fp[1] * dvx
    fy = fp[1] * dvy
    if speed > 0.0:
        fx += fp[0] * fz * dvx / speed
        fy += fp[0] * fz * dvy / speed
    return FACTOR * fx, FACTOR * fy, 0.0, 0.0


@register_friction_law
@dataclass(frozen=True)
class Scaled(FrictionLaw):
    name: ClassVar[str] = "scaled-thesis"
    summary: ClassVar[str] = "the thesis law times a factor (a test law)"
    mu: float = _p(0.2, "1", "Coulomb coefficient")
    Rv: float = _p(10.0, "kg/s", "viscous resistance")

    @classmethod
    def kernels(cls):
        return LawKernels(_force)

    def packed(self):
        return np.array([self.mu, self.Rv])
"""

_RUN = """
import sys
sys.path.insert(0, {folder!r})
import scaled_law  # registers the law
from frictionstage import EllipticalDrive, Problem, simulate
from frictionstage.simulate import final_pose
p = Problem(drive=EllipticalDrive((60, 60, 60))).with_values({{"model.friction": {law!r}}})
if {law!r} == "thesis":
    p = p.with_values({{"parameters.mu": 0.4, "parameters.Rv": 20.0}})
print(repr(final_pose(simulate(p, 2e-3))["x_m"]))
"""


@pytest.mark.slow  # compiles a core in a fresh cache
def test_editing_a_compiled_module_rebuilds_the_core(tmp_path):
    """Edit the law's kernel between runs: the next process uses the new code (no stale
    cache), and going back to the first version gives its result again.  The runs use the
    session's numba cache (the law's module lives in this test's folder, so its cores are
    this test's own): the pieces shared by every core load from it."""

    def run(law="scaled-thesis"):
        script = tmp_path / "run.py"
        script.write_text(_RUN.format(folder=str(tmp_path), law=law))
        r = subprocess.run(
            [sys.executable, str(script)], capture_output=True, text=True, timeout=600
        )
        assert r.returncode == 0, r.stderr
        return float(r.stdout.strip().splitlines()[-1])

    module = tmp_path / "scaled_law.py"
    module.write_text(textwrap.dedent(_LAW_MODULE.format(factor="1.0")))
    compiled = run()
    # A process that compiles a core and one that loads it from the cache may differ in
    # the last bits (docs/troubleshooting.md): loads are compared with loads.
    one = run()
    assert one == pytest.approx(compiled, rel=1e-12)
    module.write_text(textwrap.dedent(_LAW_MODULE.format(factor="2.0")))
    two = run()
    # twice the force is the thesis law with twice mu and Rv: the edit took effect
    assert two != one
    assert two == pytest.approx(run(law="thesis"), rel=1e-12)
    module.write_text(textwrap.dedent(_LAW_MODULE.format(factor="1.0")))
    # compiled again: the edit removed the first version's cache files
    assert run() == pytest.approx(compiled, rel=1e-12)
    assert run() == one
