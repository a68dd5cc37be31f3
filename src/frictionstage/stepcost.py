"""What a run will cost before it runs: the scales of the states (the error norm's
weights) and the model's time scales, and the estimate of its steps and wall time that
refuses an absurd run before it starts (:func:`estimate_cost`).  :mod:`frictionstage.stepping`
re-exports every name here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from frictionstage.params import check_number
from frictionstage.problem import Problem

__all__ = ["state_scales", "time_scales", "estimate_cost", "CostEstimate"]


def state_scales(problem: Problem, layout) -> np.ndarray:
    """Characteristic magnitude of every state, for absolute tolerances."""
    params = problem.parameters
    drive = problem.drive
    comp = drive.compiled(params)  # type: ignore[union-attr]
    if comp.harmonic is not None:
        h = comp.harmonic
        amp = float(
            np.max(
                np.sum(np.abs(h.sin_amplitude) + np.abs(h.cos_amplitude), axis=-1)
                + np.abs(h.offset)
            )
        )
        w = drive.fastest_angular_frequency(params)  # type: ignore[union-attr]
    else:
        # A waveform: its rate sets the velocity scale (the sample rate's Nyquist frequency
        # would loosen the velocities' tolerance with every extra sample).
        t = np.linspace(0.0, drive.period, 4097)  # type: ignore[union-attr]
        e = drive.voltages(params, t)  # type: ignore[union-attr]
        amp = float(np.max(np.abs(e)))
        rate = float(np.max(np.abs(np.diff(e, axis=0)))) / (t[1] - t[0])
        w = rate / amp if amp > 0.0 else 2.0 * math.pi / drive.period  # type: ignore[union-attr]
    z = max(params.transformer_modulus * amp * params.element_compliance, params.gap)
    v = w * z
    radius = float(np.max(params.radii))
    # The stage moves far slower and less than the tips (the bearings and the intermittent
    # contact take most of the motion away), so its states get a thousandth of the tips'
    # scales: their error, not the elements', is what the results are about.
    stage = 1e-3
    n = layout.n_actuators
    scale = np.ones(layout.n_total)
    scale[0:2] = stage * v
    scale[2] = stage * v / radius
    scale[layout.fcz : layout.fcz + n] = params.contact_stiffness * z
    scale[layout.element_slice("v")] = v
    scale[layout.element_slice("fcm")] = z / params.element_compliance
    scale[layout.element_slice("z")] = z
    scale[layout.x : layout.x + 2] = stage * z
    scale[layout.theta] = stage * z / radius
    scale[layout.n_core :] = stage * z  # stage height (and its rate) and law states
    return scale


def time_scales(problem: Problem) -> dict[str, tuple[float, str]]:
    """The model's time scales [s] and the parameters that set them.

    Returns a mapping from a description to ``(seconds, parameters)``; the integrator's
    step cannot be much longer than the shortest of them while a tip is in contact.
    """
    p = problem.parameters
    out: dict[str, tuple[float, str]] = {}
    out["drive period"] = (problem.period, "drive frequency")
    out["element resonance"] = (
        2 * math.pi * math.sqrt(p.element_mass * p.element_compliance),
        "element_mass, element_compliance",
    )
    out["contact on the element"] = (
        2 * math.pi * math.sqrt(p.element_mass / p.contact_stiffness),
        "contact_stiffness, element_mass",
    )
    out["contact on the stage"] = (
        2 * math.pi * math.sqrt(p.stage_mass / p.contact_stiffness),
        "contact_stiffness, stage_mass",
    )
    if p.element_damping > 0:
        out["element damping"] = (
            p.element_mass / p.element_damping,
            "element_mass, element_damping",
        )
    if p.bearing_damping > 0:
        out["bearing damping"] = (p.stage_mass / p.bearing_damping, "stage_mass, bearing_damping")
    if p.rotational_damping > 0:
        out["rotational damping"] = (
            p.stage_inertia / p.rotational_damping,
            "stage_inertia, rotational_damping",
        )
    return out


#: Above this many estimated steps a run is refused; above WARN_STEPS it gets a note.
REFUSE_STEPS = 2e10
WARN_STEPS = 3e7
#: Steps per second of wall time of the compiled core, for the estimate (this machine's
#: order of magnitude: it only has to tell seconds from hours).
STEPS_PER_SECOND = 3e5


@dataclass(frozen=True)
class CostEstimate:
    """The expected cost of a run, from the model's time scales (see :func:`estimate_cost`).

    Attributes
    ----------
    steps : float
        Estimated integration steps.
    seconds : float
        Estimated wall time [s] (order of magnitude).
    fastest : str
        The fastest time scale and the parameters that set it.
    warn, refuse : bool
        Whether the run deserves a note, or is refused as absurdly long.
    """

    steps: float
    seconds: float
    fastest: str
    warn: bool
    refuse: bool

    @property
    def message(self) -> str:
        what = "refused: " if self.refuse else ""
        return (
            f"{what}about {self.steps:.2g} integration steps (~{_duration_text(self.seconds)}); "
            f"the fastest time scale is {self.fastest}"
        )


def _duration_text(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 7200:
        return f"{seconds / 60:.2g} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.2g} h"
    return f"{seconds / 86400:.2g} days"


def estimate_cost(problem: Problem, duration: float) -> CostEstimate:
    """The expected number of steps and wall time of a run of ``duration`` seconds.

    An explicit Runge-Kutta step cannot be much longer than the shortest time scale of the
    model while a tip is in contact (the contact's and the elements' oscillations, the
    dampings); at least eight steps are taken per drive period.  Phases with no tip in
    contact cost nothing when they are solved in closed form.
    """
    duration = check_number("duration", duration, "positive")
    scales = time_scales(problem)
    name, (tau, which) = min(scales.items(), key=lambda kv: kv[1][0])
    period = problem.period
    # about 1.5 steps per unit of the fastest rate (the thesis's stage: 15 steps a cycle)
    per_second = max(8.0 / period, 1.0 / (1.5 * tau / (2 * math.pi)))
    fastest = f"the {name}, {tau:.3g} s (set by {which}; the drive period is {period:.3g} s)"
    h_max = problem.solver.max_step_fraction * period
    if 1.0 / h_max > per_second:  # the solver's step cap, not the model, sets the cost
        per_second = 1.0 / h_max
        fastest = (
            f"the step cap solver.max_step_fraction = {problem.solver.max_step_fraction:.3g} "
            f"of the drive period ({h_max:.3g} s), shorter than the model's fastest time "
            f"scale ({name}, {tau:.3g} s); raise max_step_fraction"
        )
    steps = per_second * duration
    seconds = steps / STEPS_PER_SECOND
    return CostEstimate(steps, seconds, fastest, steps > WARN_STEPS, steps > REFUSE_STEPS)
