"""DOP853's sums written out (engine/dop853sums.py): the file is what its generator writes, and
a step made of them is SciPy's DOP853 step, its error estimates and its dense output."""

import numpy as np
import pytest
from scipy.integrate import DOP853

from frictionstage.engine import dop853, dop853gen, dop853sums, layout

N = 42  # the thesis model's states


def test_the_module_is_what_the_generator_writes():
    assert dop853gen.TARGET.read_text() == dop853gen.generate(), (
        "engine/dop853sums.py is stale: run python src/frictionstage/engine/dop853gen.py"
    )


def _system(seed=3):
    """A linear, time-varying test system y' = M y + sin(w t) u, stiff enough to use every
    stage's contribution."""
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(N, N)) / np.sqrt(N) * 3e3
    u = rng.normal(size=N)

    def fun(t, y):
        return M @ y + np.sin(6.0e3 * t) * u

    return fun, rng.normal(size=N)


def _step(fun, t, y, h):
    """One step made of the written-out sums, stage by stage as dop853_step takes it."""
    K = np.zeros((dop853._NEXT, N))
    tmp, ynew, e5, e3 = np.zeros(N), np.zeros(N), np.zeros(N), np.zeros(N)
    F = np.zeros((dop853._IPOW, N))
    K[0] = fun(t, y)
    for s in range(1, dop853._NS):
        dop853sums.stage_sum(s, y, K, h, tmp, (N, N - 2))
        K[s] = fun(t + dop853._C[s] * h, tmp)
    dop853sums.new_solution(y, K, h, ynew, e5, e3)
    K[dop853._NS] = fun(t + h, ynew)
    for s in range(dop853._NS + 1, dop853._NEXT):
        dop853sums.stage_sum(s, y, K, h, tmp, (N, N - 2))
        K[s] = fun(t + dop853._C[s] * h, tmp)
    dop853sums.dense_rows(y, K, h, ynew, F)
    return K, ynew, e5, e3, F


def test_a_step_of_the_sums_is_scipys_dop853_step():
    fun, y0 = _system()
    t0, h = 1.0e-4, 2.0e-5
    ref = DOP853(fun, t0, y0, t_bound=1.0, first_step=h, max_step=h, rtol=1e3, atol=1e3)
    ref.step()  # loose tolerances: the one step is accepted as it is
    assert ref.t == pytest.approx(t0 + h, rel=1e-15)
    K, ynew, e5, e3, F = _step(fun, t0, y0, h)
    scale = np.abs(ref.y).max()
    np.testing.assert_allclose(ynew, ref.y, rtol=0, atol=1e-14 * scale)
    # SciPy's own stages and estimates: K's first 13 rows are its K
    np.testing.assert_allclose(K[:13], ref.K, rtol=1e-13, atol=1e-13 * np.abs(ref.K).max())
    for got, weights in ((e5, dop853._E5), (e3, dop853._E3)):
        # cancelling sums: to rounding of their terms' size
        terms = np.abs(ref.K).T @ np.abs(weights)
        assert np.all(np.abs(got - ref.K.T @ weights) <= 1e-14 * terms)
    dense = ref.dense_output()
    np.testing.assert_allclose(F, dense.F, rtol=1e-12, atol=1e-12 * np.abs(dense.F).max())
    # and the dense output at interior points, through the loop's own evaluation
    out = np.zeros(N)
    for x in (0.13, 0.5, 0.91):
        dop853.dense_eval(x, y0, F, out)
        np.testing.assert_allclose(out, dense(t0 + x * h), rtol=0, atol=1e-13 * scale)


@pytest.mark.parametrize("stage", [*range(1, 12), 13, 14, 15])
def test_the_fast_stage_input_is_the_full_one_on_the_states_it_writes(stage):
    lay = layout.state_layout(3)
    rng = np.random.default_rng(stage)
    y, K = rng.normal(size=N), rng.normal(size=(16, N))
    full, fast = np.zeros(N), np.full(N, 7.0)
    dop853sums.stage_sum(stage, y, K, 1e-5, full, (N, N - 2))  # every state
    dop853sums.stage_sum(stage, y, K, 1e-5, fast, (lay.z, lay.x))  # the thesis model's
    written = [*range(lay.z), lay.x, lay.y]
    np.testing.assert_array_equal(fast[written], full[written])
    others = np.setdiff1d(np.arange(N), written)
    assert np.all(fast[others] == 7.0)  # the states the thesis model does not read are left
    # the tableau's own sum, independently
    expect = y + 1e-5 * (dop853._A[stage, :stage] @ K[:stage])
    np.testing.assert_allclose(full, expect, rtol=1e-14, atol=1e-14)
