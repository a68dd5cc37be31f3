"""A friction law is one unit: Dahl's law, defined in this file alone, registered, and run
through simulate, a batch run and a closed-loop move.

Dahl (1968), scaled by the normal force as LuGre is: a 2-D bristle ``z`` with
``dz/dt = dv - sigma0 |dv| z / mu`` and ``f = Fz sigma0 z``; it is LuGre with no
damping, no viscous term and no Stribeck effect, which gives an independent check.
"""

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
from numba import njit

from frictionstage import (
    FRICTION_LAWS,
    EllipticalDrive,
    FrictionLaw,
    LawKernels,
    Problem,
    energy_balance_of,
    register_friction_law,
    simulate,
)
from frictionstage.friction import _p

DAHL_MU, DAHL_SIGMA0 = 0, 1  # the packed parameters
DAHL_ZX, DAHL_ZY = 0, 1  # the states of a contact


@njit
def _dahl_force(fp, dvx, dvy, fz, fz_rate, y, iz, out):  # pragma: no cover - compiled
    mu = fp[DAHL_MU]
    sigma0 = fp[DAHL_SIGMA0]
    zx = y[iz + DAHL_ZX]
    zy = y[iz + DAHL_ZY]
    speed = math.hypot(dvx, dvy)
    dzx = dvx - sigma0 * speed * zx / mu
    dzy = dvy - sigma0 * speed * zy / mu
    out[iz + DAHL_ZX] = dzx
    out[iz + DAHL_ZY] = dzy
    zz = zx * zx + zy * zy
    stored = 0.5 * fz_rate * sigma0 * zz + fz * sigma0 * (zx * dzx + zy * dzy)
    return fz * sigma0 * zx, fz * sigma0 * zy, stored, 0.0


@register_friction_law
@dataclass(frozen=True)
class DahlFriction(FrictionLaw):
    """Dahl's law scaled by the normal force (a test law)."""

    name: ClassVar[str] = "dahl"
    summary: ClassVar[str] = "Dahl (1968): a bristle with no damping"
    state_names: ClassVar[tuple[str, ...]] = ("dahl_x", "dahl_y")

    mu: float = _p(0.2, "1", "Coulomb coefficient", "positive")
    sigma0: float = _p(1e5, "1/m", "stiffness per unit normal force", "positive")

    @classmethod
    def kernels(cls) -> LawKernels:
        return LawKernels(_dahl_force)

    def packed(self) -> np.ndarray:
        return np.array([self.mu, self.sigma0])

    def stored_energy(self, fz, states):
        z = np.asarray(states)
        return 0.5 * np.asarray(fz) * self.sigma0 * np.sum(z * z, axis=-1)

    @classmethod
    def stage_defaults(cls, stage):
        return {"mu": stage.friction_coefficient}


COMBINED = EllipticalDrive((75, 135, 15))


@pytest.fixture(scope="module")
def dahl_problem(thesis):
    return Problem(parameters=thesis, drive=COMBINED).with_values({"model.friction": "dahl"})


def test_the_law_is_registered_for_the_cli_and_the_docs():
    from frictionstage.cli.parser import _friction_help
    from frictionstage.friction import laws_table

    assert FRICTION_LAWS["dahl"] is DahlFriction
    assert "dahl (Dahl (1968)" in _friction_help()
    assert "`dahl`" in laws_table() and "dahl_x" in laws_table()


@pytest.mark.slow  # compiles the Dahl law's core
def test_simulate_with_dahl_equals_lugre_without_damping(dahl_problem):
    ds = simulate(dahl_problem, 3e-3)
    assert [n for n in ds.state.values if str(n).startswith("dahl_")] == [
        "dahl_x1", "dahl_y1", "dahl_x2", "dahl_y2", "dahl_x3", "dahl_y3",
    ]  # fmt: skip
    e = energy_balance_of(ds)
    assert abs(e.unexplained_residual_J) < 1e-6 * e.input_work_J
    lugre = dahl_problem.with_values(
        {
            "model.friction": {
                "law": "lugre", "mu_c": 0.2, "mu_s": 0.2, "sigma0": 1e5, "sigma1": 0.0,
                "sigma2": 0.0,
            }
        }
    )  # fmt: skip
    ref = simulate(lugre, 3e-3)
    scale = np.abs(ref.states.values).max()
    np.testing.assert_allclose(ds.x_m.values, ref.x_m.values, atol=1e-8 * np.abs(ref.x_m).max())
    np.testing.assert_allclose(
        ds.states.values[:, -6:], ref.states.values[:, -6:], atol=1e-8 * scale
    )


@pytest.mark.slow  # compiles the Dahl law's core
def test_batch_run_with_dahl(dahl_problem):
    from frictionstage.sweep import grid, simulate_batch

    g = grid(dahl_problem, {"model.friction": ["thesis", "dahl"]})
    ds = simulate_batch(g, 2e-3, processes=2)  # the law reaches the worker processes
    assert list(ds["model.friction"].values) == ["thesis", "dahl"]
    assert set(ds.error.values) == {""}
    direct = simulate(dahl_problem, 2e-3, keep_samples=False)
    assert float(ds.x_m[1]) == float(direct.x_m[-1])


@pytest.mark.slow  # compiles the Dahl law's core
def test_closed_loop_move_on_a_dahl_plant(dahl_problem):
    from frictionstage.control import move

    run = move(dahl_problem, (5e-6, 2e-6, 2e-5), hold_cycles=5, max_cycles=150)
    s = run.summary()
    assert run.plant.model.friction == "dahl"
    assert s["settled"], s


@njit
def _dahl_force_allocating(fp, dvx, dvy, fz, fz_rate, y, iz, out):  # pragma: no cover
    # the same law, written with a temporary array: the core is compiled without numba's
    # reference-counted runtime, so this kernel needs the core rebuilt with it
    z = np.empty(2)
    z[0] = y[iz + DAHL_ZX]
    z[1] = y[iz + DAHL_ZY]
    mu = fp[DAHL_MU]
    sigma0 = fp[DAHL_SIGMA0]
    speed = math.hypot(dvx, dvy)
    dzx = dvx - sigma0 * speed * z[0] / mu
    dzy = dvy - sigma0 * speed * z[1] / mu
    out[iz + DAHL_ZX] = dzx
    out[iz + DAHL_ZY] = dzy
    zz = z[0] * z[0] + z[1] * z[1]
    stored = 0.5 * fz_rate * sigma0 * zz + fz * sigma0 * (z[0] * dzx + z[1] * dzy)
    return fz * sigma0 * z[0], fz * sigma0 * z[1], stored, 0.0


@register_friction_law
@dataclass(frozen=True)
class AllocatingDahlFriction(DahlFriction):
    """Dahl's law with a kernel that creates an array (a test law)."""

    name: ClassVar[str] = "dahl-allocating"

    @classmethod
    def kernels(cls) -> LawKernels:
        return LawKernels(_dahl_force_allocating)


@pytest.mark.slow  # compiles a core with the runtime
def test_a_kernel_that_creates_arrays_runs_on_a_core_with_numba_runtime(dahl_problem):
    from frictionstage.stepping import Stepper

    plain = Stepper(dahl_problem)
    allocating = Stepper(dahl_problem.with_values({"model.friction": "dahl-allocating"}))
    assert not plain._core.runtime
    assert allocating._core.runtime
    plain.advance(2e-3)
    allocating.advance(2e-3)
    np.testing.assert_allclose(allocating.state, plain.state, rtol=1e-12, atol=1e-300)
