"""The per-cycle map: drive settings of one cycle -> pose change over it, from rest.

The map is computed with the full hybrid model (:func:`frictionstage.simulate.simulate` over
one drive period) and differentiated by central differences, with the ``2 N`` directions and
amplitudes of an elliptical drive or the ``3 N`` element-voltage amplitudes as inputs.  It is
the view a per-cycle controller has of the stage (one decision per drive cycle).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.control.linearisation import voltage_inputs
from frictionstage.control.wrenchmap import _check_params, _frozen
from frictionstage.engine.layout import StateLayout
from frictionstage.params import ParameterError, StageParameters

__all__ = ["CYCLE_PARAMETRISATIONS", "CycleMapAnalysis", "cycle_map", "cycle_step"]

#: Parametrisations of one drive cycle for :func:`cycle_map`.
CYCLE_PARAMETRISATIONS = ("directions-amplitudes", "voltage-amplitudes")


def _scaled_element_drive(base: Any, factors: np.ndarray, params: StageParameters) -> Any:
    """A drive whose element voltages are those of ``base`` times ``factors[j, i]``: each
    element keeps its waveform and phase; only its amplitude changes."""
    from frictionstage.drive import HarmonicDrive

    c = base.coefficients(params)
    f = np.asarray(factors, dtype=float)
    return HarmonicDrive(
        sin_amplitudes=c.sin_amplitude * f[..., None],
        cos_amplitudes=c.cos_amplitude * f[..., None],
        offsets=c.offset * f,
        frequency=tuple(c.angular_frequency / (2 * math.pi)),
    )


@dataclass(frozen=True, eq=False)
class CycleMapAnalysis:
    """Jacobian of the per-cycle pose change with respect to the drive settings of a cycle.

    Attributes
    ----------
    parametrisation : str
        ``"directions-amplitudes"`` (``theta_j`` [rad] and ``A_j`` [V] of each actuator) or
        ``"voltage-amplitudes"`` (a factor on each of the ``3 N`` element voltages [-]).
    inputs : tuple of str
        Names of the inputs (``p`` of them: ``2 N`` or ``3 N``).
    nominal_step : ndarray, shape (3,)
        Pose change over the cycle at the nominal drive ``(dx [m], dy [m], dtheta [rad])``.
    jacobian : ndarray, shape (3, p)
        ``d (dx, dy, dtheta) / d input`` in SI per input unit.
    scaled_jacobian : ndarray, shape (3, p)
        Rows ``dx``, ``dy``, ``r_a dtheta`` [m]; columns per radian of direction or per unit
        relative change of an amplitude.
    singular_values : ndarray, shape (3,)
        Of the scaled Jacobian [m].
    rank : int
        Numerical rank (singular values above ``1e-6`` of the largest, well above the
        finite-difference error).
    condition_number : float
        Largest over smallest singular value (``inf`` if rank < 3).
    weakest_direction : ndarray, shape (3,)
        Unit pose change ``(dx, dy, r_a dtheta)`` that the settings move least.
    finite_difference_discrepancy : float
        Relative difference of the Jacobians at two step sizes (ten times apart).
    """

    parametrisation: str
    inputs: tuple[str, ...]
    nominal_step: np.ndarray
    jacobian: np.ndarray
    scaled_jacobian: np.ndarray
    singular_values: np.ndarray
    rank: int
    condition_number: float
    weakest_direction: np.ndarray
    finite_difference_discrepancy: float

    @property
    def n_actuators(self) -> int:
        """Number of actuators ``N``."""
        per_actuator = 2 if self.parametrisation == "directions-amplitudes" else 3
        return len(self.inputs) // per_actuator


def cycle_step(params: StageParameters, drive: Any, rtol: float = 1e-11) -> np.ndarray:
    """Pose change over one drive period from rest ``(dx [m], dy [m], dtheta [rad])``, by the
    full hybrid model at integrator tolerance ``rtol``."""
    from frictionstage.problem import Problem, SolverOptions
    from frictionstage.simulate import simulate

    period = drive.period
    problem = Problem(
        parameters=params,
        drive=drive,
        solver=SolverOptions(rtol=rtol, sample_interval=period),
    )
    ds = simulate(problem, period, keep_samples=False)
    return np.array(ds.final_state.values[StateLayout(params.n_actuators).pose_slice()])


def _settings(
    params: StageParameters, drive: Any, parametrisation: str, rtol: float
) -> tuple[tuple[str, ...], np.ndarray, Callable[[int, float], np.ndarray]]:
    """The inputs of a parametrisation: their names, the unit of each column (SI per unit of
    the scaled column) and ``run(k, h)``, the cycle step with input ``k`` stepped by ``h``."""
    n = drive.n_actuators
    dirs = np.array(drive.directions_deg, dtype=float)
    amps = np.array(drive.amplitudes, dtype=float)
    if parametrisation == "directions-amplitudes":
        inputs = tuple(f"theta{j + 1}" for j in range(n)) + tuple(f"A{j + 1}" for j in range(n))

        def run(k: int, h: float) -> np.ndarray:
            d, a = dirs.copy(), amps.copy()
            if k < n:
                d[k] += math.degrees(h)
            else:
                a[k - n] *= 1.0 + h
            stepped = dataclasses.replace(drive, directions_deg=tuple(d), amplitude=tuple(a))
            return cycle_step(params, stepped, rtol)

        # Columns per radian of direction and per unit relative amplitude change.
        return inputs, np.concatenate([np.ones(n), amps]), run

    def run_voltage(k: int, h: float) -> np.ndarray:
        factors = np.ones((n, 3))
        factors[k // 3, k % 3] += h
        return cycle_step(params, _scaled_element_drive(drive, factors, params), rtol)

    return voltage_inputs(n), np.ones(3 * n), run_voltage


def cycle_map(
    params: StageParameters,
    drive: Any,
    parametrisation: str = "directions-amplitudes",
    *,
    relative_step: float = 1e-2,
    rtol: float = 1e-11,
) -> CycleMapAnalysis:
    """Rank and conditioning of the per-cycle map from drive settings to pose change.

    The map sends the settings of one drive cycle to the change of the pose over that cycle,
    starting from rest, computed with the full hybrid model (:func:`cycle_step`).  Its
    Jacobian is taken by central differences, at ``relative_step`` and at a step ten times
    smaller.

    Parameters
    ----------
    params : StageParameters
        The stage, with ``N`` actuators (3 to 6).
    drive : EllipticalDrive
        The nominal drive, for ``N`` actuators.
    parametrisation : str
        One of :data:`CYCLE_PARAMETRISATIONS`: per actuator direction and amplitude (``2 N``
        inputs), or the ``3 N`` element-voltage amplitudes as factors on the nominal ones.
    relative_step : float
        Step: a fraction of a radian for directions, a relative change for amplitudes [-].
    rtol : float
        Integrator tolerance of the runs [-].

    Returns
    -------
    CycleMapAnalysis
    """
    from frictionstage.drive import STEERABLE, DriveSignal

    params = _check_params(params)
    if not isinstance(drive, DriveSignal):
        raise ParameterError(f"drive: expected a DriveSignal, got {type(drive).__name__}")
    drive.require(STEERABLE, "the per-cycle map (it varies directions and amplitudes)")
    if drive.n_actuators != params.n_actuators:
        raise ParameterError(
            f"drive: is for {drive.n_actuators} actuators, the stage has {params.n_actuators}"
        )
    if parametrisation not in CYCLE_PARAMETRISATIONS:
        raise ParameterError(
            f"parametrisation: expected one of {', '.join(CYCLE_PARAMETRISATIONS)}, got "
            f"{parametrisation!r}"
        )
    nominal = cycle_step(params, drive, rtol)
    inputs, units, run = _settings(params, drive, parametrisation, rtol)

    def jacobian(h: float) -> np.ndarray:
        return np.column_stack([(run(k, h) - run(k, -h)) / (2 * h) for k in range(len(inputs))])

    out_scale = np.array([1.0, 1.0, params.actuator_radius])
    scaled = jacobian(relative_step) * out_scale[:, None]
    scaled_fine = jacobian(relative_step / 10) * out_scale[:, None]
    discrepancy = float(
        np.linalg.norm(scaled - scaled_fine) / max(np.linalg.norm(scaled_fine), 1e-300)
    )
    U, sv, _ = np.linalg.svd(scaled_fine)
    top = float(sv[0]) if sv.size else 0.0
    rank = int(np.sum(sv > 1e-6 * top)) if top > 0 else 0
    weakest = U[:, 2] * np.sign(U[np.argmax(np.abs(U[:, 2])), 2])
    return CycleMapAnalysis(
        parametrisation=parametrisation,
        inputs=inputs,
        nominal_step=_frozen(nominal),
        jacobian=_frozen(scaled_fine / out_scale[:, None] / units[None, :]),
        scaled_jacobian=_frozen(scaled_fine),
        singular_values=_frozen(sv),
        rank=rank,
        condition_number=float(sv[0] / sv[2]) if rank == 3 else float("inf"),
        weakest_direction=_frozen(weakest),
        finite_difference_discrepancy=discrepancy,
    )
