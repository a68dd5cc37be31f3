"""The hybrid model linearised about one state, contact mode frozen, the element voltages as
inputs.

Issue 9.7, the thesis's open question (end of section 3.6): controllability and observability
of the whole system with the ``3 N`` element voltages as inputs instead of ideal forces.  This
module gives the matrices: ``A = d f / d x`` and ``B = d f / d e`` of the ``6 + 10 N`` states of
``d77.m`` (36 for the thesis's three actuators), by central differences of
:func:`frictionstage.engine.model.rhs_reference`.  Their ranks are taken in
:mod:`~frictionstage.control.operatingpoint`; the per-cycle view is
:mod:`~frictionstage.control.cyclemap`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.control.wrenchmap import _check_params, _frozen
from frictionstage.engine.layout import StateLayout
from frictionstage.params import ParameterError, StageParameters

__all__ = [
    "VOLTAGE_INPUTS",
    "VoltageLinearisation",
    "known_invariants",
    "linearise_voltages",
    "slip_speeds",
    "state_groups",
    "voltage_inputs",
]


def voltage_inputs(n_actuators: int) -> tuple[str, ...]:
    """Names of the ``3 N`` voltage inputs, ``e_ji`` of element ``i`` of actuator ``j``, in
    the order of the columns of :attr:`VoltageLinearisation.B`."""
    return tuple(f"e{j + 1}{i + 1}" for j in range(n_actuators) for i in range(3))


#: Names of the nine voltage inputs of the thesis's three actuators.
VOLTAGE_INPUTS = voltage_inputs(3)


def state_groups(n_actuators: int) -> dict[str, list[int]]:
    """The states of ``d77.m``'s layout by physical group (name -> indices)."""
    lay = StateLayout(n_actuators)
    n = n_actuators

    def span(start: int, count: int) -> list[int]:
        return list(range(start, start + count))

    return {
        "stage velocity": span(lay.vx, 3),
        "normal force Fcz": span(lay.fcz, n),
        "element velocity": span(lay.v, 3 * n),
        "element force Fcm": span(lay.fcm, 3 * n),
        "element elongation z": span(lay.z, 3 * n),
        "stage pose": span(lay.x, 3),
    }


@dataclass(frozen=True, eq=False)
class VoltageLinearisation:
    """The hybrid model linearised about one state, contact mode frozen, voltages as inputs.

    Attributes
    ----------
    time : float
        Time of the operating point [s] (the drive phase).
    mode : tuple of int
        Contact of actuators 1-N (1 in contact, sliding; 0 free).
    state : ndarray, shape (6 + 10 N,)
        The operating state (layout of :mod:`frictionstage.engine.layout`; 36 states for
        ``N = 3``).
    A : ndarray, shape (6 + 10 N, 6 + 10 N)
        ``d f / d x`` [SI units of each state per state per s], central differences.
    B : ndarray, shape (6 + 10 N, 3 N)
        ``d f / d e`` [per V], central differences; rows of the element velocities only.
    scale : ndarray, shape (6 + 10 N,)
        Characteristic size of each state used to make the model dimensionless.
    finite_difference_discrepancy : float
        ``|A_h - A_(h/10)| / |A_h|`` in scaled units: the agreement of two step sizes.
    input_discrepancy : float
        Relative difference of ``B`` from its exact value (``N / ma`` on the element
        velocity rows, equations 25-27): the voltages enter linearly.
    slip_speed : ndarray, shape (N,)
        ``|tip velocity - stage velocity at the tip|`` of each actuator [m/s].
    params : StageParameters
        The stage.
    """

    time: float
    mode: tuple[int, ...]
    state: np.ndarray
    A: np.ndarray
    B: np.ndarray
    scale: np.ndarray
    finite_difference_discrepancy: float
    input_discrepancy: float
    slip_speed: np.ndarray
    params: StageParameters

    @property
    def n_actuators(self) -> int:
        """Number of actuators ``N``."""
        return len(self.mode)

    @property
    def layout(self) -> StateLayout:
        """The state layout of the linearised model."""
        return StateLayout(self.n_actuators)

    @property
    def order(self) -> int:
        """Number of states, ``6 + 10 N``."""
        return self.layout.n_physical


def slip_speeds(params: StageParameters, x: np.ndarray) -> np.ndarray:
    """``|tip velocity - stage velocity at the tip|`` of each actuator [m/s] at state ``x``
    (the thesis's kinematics: the stage velocity at the fixed point ``(a_j, b_j)``)."""
    from frictionstage.kinematics import thesis_jacobian

    jac = thesis_jacobian(params.element_positions(), params.tip_length)
    pos = params.actuator_positions()
    lay = StateLayout(params.n_actuators)
    out = np.empty(params.n_actuators)
    for j, (a, b) in enumerate(pos):
        va = jac @ x[lay.element_slice("v", j)]
        out[j] = math.hypot(
            va[0] - (x[lay.vx] - b * x[lay.omega]), va[1] - (x[lay.vy] + a * x[lay.omega])
        )
    return out


def _physical_scales(params: StageParameters, amplitude: float, frequency: float) -> np.ndarray:
    """Characteristic sizes from the drive (as the integrator's tolerances use them)."""
    z = max(params.transformer_modulus * amplitude * params.element_compliance, params.gap)
    v = 2 * math.pi * frequency * z
    lay = StateLayout(params.n_actuators)
    scale = np.empty(lay.n_physical)
    scale[lay.vx] = scale[lay.vy] = 1e-3 * v
    scale[lay.omega] = 1e-3 * v / params.actuator_radius
    scale[lay.fcz : lay.fcz + lay.n_actuators] = params.contact_stiffness * z
    scale[lay.element_slice("v")] = v
    scale[lay.element_slice("fcm")] = z / params.element_compliance
    scale[lay.element_slice("z")] = z
    scale[lay.x] = scale[lay.y] = 1e-3 * z
    scale[lay.theta] = 1e-3 * z / params.actuator_radius
    return scale


def _check_operating_point(
    params: StageParameters, drive: Any, state: Any, mode: Sequence[int]
) -> tuple[np.ndarray, np.ndarray]:
    from frictionstage.drive import DriveSignal

    if not isinstance(drive, DriveSignal):
        raise ParameterError(f"drive: expected a DriveSignal, got {type(drive).__name__}")
    n = params.n_actuators
    if drive.n_actuators != n:
        raise ParameterError(f"drive: is for {drive.n_actuators} actuators, the stage has {n}")
    n_states = StateLayout(n).n_physical
    x0 = np.asarray(state, dtype=float).reshape(-1)[:n_states]
    if x0.size != n_states or not np.all(np.isfinite(x0)):
        raise ParameterError(
            f"state: expected {n_states} finite numbers (the states of d77.m for {n} actuators)"
        )
    mode_arr = np.array([1 if m else 0 for m in mode], dtype=np.int64)
    if mode_arr.size != n:
        raise ParameterError(f"mode: expected {n} contact flags, got {mode_arr.size}")
    return x0, mode_arr


def _state_jacobian(f: Any, x0: np.ndarray, scale: np.ndarray, step: float) -> np.ndarray:
    """``d f / d x`` at ``x0`` by central differences, state ``k`` stepped by
    ``step * scale[k]``."""
    n = x0.size
    A = np.empty((n, n))
    for k in range(n):
        h = step * scale[k]
        dx = np.zeros(n)
        dx[k] = h
        A[:, k] = (f(x0 + dx) - f(x0 - dx)) / (2 * h)
    return A


def _input_jacobian(f: Any, x0: np.ndarray, coeffs: Any, step: float) -> np.ndarray:
    """``d f / d e`` at ``x0`` by central differences, each element's voltage offset by
    ``+- step`` [V]."""
    n_act = coeffs.offset.shape[0]
    B = np.empty((x0.size, 3 * n_act))
    for k in range(3 * n_act):
        delta = np.zeros((n_act, 3))
        delta[k // 3, k % 3] = step
        up = dataclasses.replace(coeffs, offset=coeffs.offset + delta)
        down = dataclasses.replace(coeffs, offset=coeffs.offset - delta)
        B[:, k] = (f(x0, up) - f(x0, down)) / (2 * step)
    return B


def linearise_voltages(
    params: StageParameters,
    drive: Any,
    time: float,
    state: Any,
    mode: Sequence[int],
    *,
    scale: Any = None,
    relative_step: float = 1e-6,
) -> VoltageLinearisation:
    """Linearise the ``6 + 10 N``-state hybrid model about ``state`` with the ``3 N``
    voltages as inputs.

    ``A = d f / d x`` and ``B = d f / d e`` by central differences of
    :func:`frictionstage.engine.model.rhs_reference` with the contact mode frozen; each state is
    stepped by ``relative_step`` times its characteristic size, each voltage by
    ``relative_step`` times the drive amplitude.  ``A`` is computed again with a step ten
    times smaller, and the difference is reported.

    Parameters
    ----------
    params : StageParameters
        The stage, with ``N`` actuators (3 to 6).
    drive : DriveSignal
        A drive with a harmonic form for ``N`` actuators, whose voltages at ``time`` are the
        operating input.
    time : float
        Time of the operating point [s].
    state : array_like, shape (6 + 10 N,)
        The operating state (36 states for ``N = 3``; longer vectors, e.g. with the energy
        quadratures after them, are cut).
    mode : sequence of N int
        Contact of actuators 1-N (nonzero: in contact).
    scale : array_like, shape (6 + 10 N,), optional
        Characteristic state sizes (default: from the drive amplitude and frequency).
    relative_step : float
        Finite-difference step relative to each characteristic size [-].

    Returns
    -------
    VoltageLinearisation
    """
    from frictionstage.engine.model import rhs_reference

    params = _check_params(params)
    x0, mode_arr = _check_operating_point(params, drive, state, mode)
    coeffs = drive.coefficients(params)
    amplitude = float(np.max(np.abs(coeffs.sin_amplitude) + np.abs(coeffs.cos_amplitude)))
    amplitude = max(amplitude, 1.0)
    frequency = float(np.max(coeffs.angular_frequency)) / (2 * math.pi)
    if scale is None:
        scale = _physical_scales(params, amplitude, frequency)
    scale = np.asarray(scale, dtype=float)

    def f(x: np.ndarray, c: Any = coeffs) -> np.ndarray:
        return rhs_reference(time, x, params, c, mode_arr)

    A = _state_jacobian(f, x0, scale, relative_step)
    A_fine = _state_jacobian(f, x0, scale, relative_step / 10)
    A_hat = A * scale[None, :] / scale[:, None]
    A_fine_hat = A_fine * scale[None, :] / scale[:, None]
    discrepancy = float(np.linalg.norm(A_hat - A_fine_hat) / max(np.linalg.norm(A_hat), 1e-300))

    B = _input_jacobian(f, x0, coeffs, relative_step * amplitude)
    lay = StateLayout(params.n_actuators)
    exact = np.zeros_like(B)
    exact[lay.element_slice("v"), :] = (
        np.eye(B.shape[1]) * params.transformer_modulus / params.element_mass
    )
    input_discrepancy = float(np.linalg.norm(B - exact) / np.linalg.norm(exact))
    return VoltageLinearisation(
        time=float(time),
        mode=tuple(int(m) for m in mode_arr),
        state=_frozen(x0),
        A=_frozen(A),
        B=_frozen(B),
        scale=_frozen(scale),
        finite_difference_discrepancy=discrepancy,
        input_discrepancy=input_discrepancy,
        slip_speed=_frozen(slip_speeds(params, x0)),
        params=params,
    )


def known_invariants(lin: VoltageLinearisation) -> np.ndarray:
    """The ``4 N`` invariants of ``d77.m`` as rows of functionals on its states (SI):
    ``Fcm - z / Cm`` for each element (both are integrals of the element velocity), and for
    each actuator ``Fcz - kz za`` in contact or ``Fcz`` when free."""
    from frictionstage.kinematics import thesis_jacobian

    params = lin.params
    jac = thesis_jacobian(params.element_positions(), params.tip_length)
    lay = lin.layout
    rows = []
    for e in range(3 * lin.n_actuators):
        y = np.zeros(lin.order)
        y[lay.fcm + e] = 1.0
        y[lay.z + e] = -1.0 / params.element_compliance
        rows.append(y)
    for j in range(lin.n_actuators):
        y = np.zeros(lin.order)
        y[lay.fcz + j] = 1.0
        if lin.mode[j]:
            y[lay.element_slice("z", j)] = -params.contact_stiffness * jac[2]
        rows.append(y)
    return np.array(rows)
