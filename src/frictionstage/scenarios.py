"""The thesis's simulated cases (chapter 4) as named data, and its own solver settings.

Chapter 4 of the thesis drives the stage with three sets of ellipse directions
``theta_1, theta_2, theta_3`` (``direction1..3`` in ``s77.m``) for ``tf = 3 ms``:

========== ================ ============ ====================================
name       directions [deg] figures      expected motion (sections 4.2-4.4)
========== ================ ============ ====================================
linear     60, 60, 60       9-16         straight line at 60 deg, no rotation
rotation   90, 210, 330     17-24        rotation about Z, x = y = 0
combined   75, 135, 15      25-32        linear plus rotational
========== ================ ============ ====================================

Each case's figures are, in order: schematic view, time responses of x, y and theta, XY
trajectory, and the voltages of actuators 1, 2 and 3 (:attr:`ThesisCase.figure_numbers`).

:func:`thesis_solver_run` integrates the model as the thesis did: MATLAB ``ode45`` with its
default settings and the contact switch decided inside the right-hand side (``d77.m``).

Examples
--------
>>> case = THESIS_CASES["linear"]
>>> case.directions_deg, case.figure_numbers["xy"]
((60.0, 60.0, 60.0), 13)
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from scipy.integrate import solve_ivp

from frictionstage.drive import DriveSignal, EllipticalDrive
from frictionstage.engine.layout import N_PHYS as N_STATES
from frictionstage.engine.model import rhs_reference
from frictionstage.params import ParameterError, StageParameters

__all__ = [
    "FIGURE_KINDS",
    "THESIS_CASES",
    "THESIS_ODE45",
    "ThesisCase",
    "ThesisSolverResult",
    "thesis_case",
    "thesis_solver_run",
]

#: The eight figures of each case, in the thesis's order.
FIGURE_KINDS: tuple[str, ...] = (
    "schematic",
    "time_x",
    "time_y",
    "time_theta",
    "xy",
    "voltages_1",
    "voltages_2",
    "voltages_3",
)

#: MATLAB ``ode45`` defaults that the thesis's run used (``[t,x]=ode45('d77',[t0 tf],x0)``
#: with no options): relative and absolute tolerance, output refinement, and the largest
#: step as a fraction of the time span.
THESIS_ODE45: Mapping[str, float] = MappingProxyType(
    {"rtol": 1e-3, "atol": 1e-6, "refine": 4, "max_step_fraction": 0.1}
)


@dataclass(frozen=True)
class ThesisCase:
    """One simulated case of thesis chapter 4.

    Attributes
    ----------
    name : str
        Short name (``"linear"``, ``"rotation"``, ``"combined"``).
    title : str
        What the case demonstrates, as the thesis's figure captions say it.
    section : str
        Thesis section that presents it.
    directions_deg : tuple of float
        Ellipse-plane directions ``theta_1..3`` of actuators 1-3 [deg].
    duration : float
        Simulated time ``tf`` [s] (3 ms: three drive cycles at 1 kHz).
    first_figure : int
        Thesis figure number of the case's schematic view; the other seven follow.
    """

    name: str
    title: str
    section: str
    directions_deg: tuple[float, float, float]
    duration: float
    first_figure: int

    @property
    def figure_numbers(self) -> dict[str, int]:
        """Thesis figure number of each figure kind (see :data:`FIGURE_KINDS`)."""
        return {kind: self.first_figure + k for k, kind in enumerate(FIGURE_KINDS)}

    def drive(self, **settings: float) -> EllipticalDrive:
        """The case's drive: equations 80-82 (150 V, ratio 2, 1 kHz unless overridden).

        Parameters
        ----------
        **settings
            Other :class:`~frictionstage.drive.EllipticalDrive` settings (``amplitude`` [V],
            ``ellipse_ratio`` [-], ``frequency`` [Hz], ``phase_deg`` [deg]).
        """
        return EllipticalDrive(directions_deg=self.directions_deg, **settings)


THESIS_CASES: Mapping[str, ThesisCase] = MappingProxyType(
    {
        "linear": ThesisCase(
            "linear",
            "linear motion in the XY plane",
            "4.2",
            (60.0, 60.0, 60.0),
            3e-3,
            9,
        ),
        "rotation": ThesisCase(
            "rotation",
            "rotational motion about Z",
            "4.3",
            (90.0, 210.0, 330.0),
            3e-3,
            17,
        ),
        "combined": ThesisCase(
            "combined",
            "linear plus rotational motion",
            "4.4",
            (75.0, 135.0, 15.0),
            3e-3,
            25,
        ),
    }
)


def thesis_case(name: str) -> ThesisCase:
    """The thesis case called ``name``.

    Raises
    ------
    ParameterError
        If the name is unknown; the message lists the valid names.
    """
    try:
        return THESIS_CASES[name]
    except (KeyError, TypeError):
        valid = ", ".join(THESIS_CASES)
        raise ParameterError(f"case: unknown thesis case {name!r}; valid cases: {valid}") from None


@dataclass(frozen=True)
class ThesisSolverResult:
    """Output of :func:`thesis_solver_run`.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Output times [s]: every solver step refined 4x (``ode45``'s ``Refine = 4``).
    states : ndarray, shape (n, 36)
        The 36 states of ``d77.m`` (layout in :mod:`frictionstage.engine.model`) at ``t``.
    step_times : ndarray, shape (m,)
        The accepted step ends [s] (including the start time).
    rhs_evaluations : int
        Right-hand-side evaluations used.
    """

    t: np.ndarray
    states: np.ndarray
    step_times: np.ndarray
    rhs_evaluations: int

    @property
    def steps(self) -> int:
        """Number of accepted steps."""
        return int(self.step_times.size - 1)

    def __iter__(self) -> Iterator[np.ndarray]:
        """Unpack as ``t, states = thesis_solver_run(...)``."""
        return iter((self.t, self.states))


def thesis_solver_run(
    params: StageParameters,
    drive: DriveSignal,
    duration: float,
    *,
    initial_state: np.ndarray | None = None,
) -> ThesisSolverResult:
    """Integrate the model with the thesis's own solver settings (MATLAB ``ode45`` defaults).

    The thesis ran ``ode45('d77', [0 tf], zeros(36,1))`` with no options.  That is emulated
    here by :func:`scipy.integrate.solve_ivp` with ``method="RK45"`` (the same Dormand-Prince
    5(4) pair as ``ode45``), ``ode45``'s defaults ``RelTol = 1e-3``, ``AbsTol = 1e-6`` and
    ``MaxStep = tf / 10``, the contact switch decided inside the right-hand side
    (:func:`~frictionstage.engine.model.rhs_reference` with ``mode=None``, as ``d77.m`` does: steps
    straddling a switch are not located, which leaves a residual contact force), and the output
    at every step refined 4x from the dense output, as ``ode45``'s ``Refine = 4`` does.

    It is an emulation, not a bit-for-bit copy: SciPy measures the error with an RMS norm
    scaled by ``atol + rtol |y|``, MATLAB with a max norm scaled by ``max(rtol |y|, atol)``,
    and their initial-step and step-size rules differ in detail; the result therefore
    reproduces the thesis's accuracy level, not its exact rounding.

    Parameters
    ----------
    params : StageParameters
        The stage.
    drive : DriveSignal
        The element voltages.
    duration : float
        Simulated time ``tf`` [s], positive.
    initial_state : ndarray of 36 floats, optional
        States at ``t = 0`` (default: zero, as ``s77.m``).

    Returns
    -------
    ThesisSolverResult
        Unpacks as ``t, states``: output times [s], shape (n,), and the 36 states, shape
        (n, 36), in SI units.
    """
    duration = float(duration)
    if not np.isfinite(duration) or duration <= 0.0:
        raise ParameterError(f"duration: must be positive and finite, got {duration}")
    y0 = np.zeros(N_STATES)
    if initial_state is not None:
        y0 = np.asarray(initial_state, dtype=float).copy()
        if y0.shape != (N_STATES,):
            raise ParameterError(f"initial_state: expected {N_STATES} values, got {y0.shape}")
    coeffs = drive.coefficients(params)

    def fun(t: float, x: np.ndarray) -> np.ndarray:
        return rhs_reference(t, x, params, coeffs, mode=None)

    sol = solve_ivp(
        fun,
        (0.0, duration),
        y0,
        method="RK45",
        rtol=THESIS_ODE45["rtol"],
        atol=THESIS_ODE45["atol"],
        max_step=THESIS_ODE45["max_step_fraction"] * duration,
        dense_output=True,
    )
    if sol.status != 0:
        raise RuntimeError(f"thesis solver run failed: {sol.message}")
    steps = np.asarray(sol.t)
    refine = int(THESIS_ODE45["refine"])
    frac = np.arange(1, refine + 1) / refine
    inner = steps[:-1, None] + np.diff(steps)[:, None] * frac[None, :]
    t = np.concatenate([steps[:1], inner.ravel()])
    t[-1] = steps[-1]
    states = np.asarray(sol.sol(t)).T
    # The step ends are the solver's own values, not interpolated ones.
    states[refine::refine] = np.asarray(sol.y).T[1:]
    states[0] = y0
    return ThesisSolverResult(t, states, steps, int(sol.nfev))
