"""Controllability and observability of the whole stage with the element voltages as inputs.

The thesis leaves this open at the end of section 3.6 (issue 9.7).  :func:`analyze_voltages`
answers it two ways, for any number of actuators: the hybrid model linearised about states of
a simulated trajectory, one per contact pattern
(:mod:`~frictionstage.control.linearisation`, :mod:`~frictionstage.control.operatingpoint`),
and the per-cycle map from the drive settings to the pose change
(:mod:`~frictionstage.control.cyclemap`).  The report with the findings is
:mod:`~frictionstage.control.voltagereport`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.control.cyclemap import CYCLE_PARAMETRISATIONS, CycleMapAnalysis, cycle_map
from frictionstage.control.linearisation import linearise_voltages, slip_speeds
from frictionstage.control.operatingpoint import OperatingPointAnalysis, analyze_operating_point
from frictionstage.control.wrenchmap import _check_params
from frictionstage.params import ParameterError, StageParameters

__all__ = ["VoltageAnalysis", "analyze_voltages", "default_voltage_drive"]

_COUNT_WORDS = {2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}


@dataclass(frozen=True, eq=False)
class VoltageAnalysis:
    """Controllability and observability with the element voltages as inputs (issue 9.7).

    Attributes
    ----------
    drive : EllipticalDrive
        The nominal drive.
    operating_points : tuple of OperatingPointAnalysis
        The linearised hybrid model at points of a simulated trajectory: free flight, all
        tips in contact, and (from a drive with staggered phases) subsets of the tips.
    cycle_maps : tuple of CycleMapAnalysis
        The per-cycle map at the nominal drive, in both parametrisations.
    below_threshold : CycleMapAnalysis or None
        The per-cycle map at half the threshold amplitude (the tips never reach the stage).
    horizon : float
        Horizon of the Gramians [drive periods].
    """

    drive: Any
    operating_points: tuple[OperatingPointAnalysis, ...]
    cycle_maps: tuple[CycleMapAnalysis, ...]
    below_threshold: CycleMapAnalysis | None
    horizon: float

    @property
    def n_actuators(self) -> int:
        """Number of actuators ``N``."""
        return int(self.drive.n_actuators)


def _pattern_label(pattern: tuple[int, ...]) -> str:
    """What a contact pattern is, in words (``"tips 1 and 3 in contact, sliding"``)."""
    on = [j + 1 for j, m in enumerate(pattern) if m]
    if not on:
        return "free flight (no tip in contact)"
    if len(on) == len(pattern):
        return f"all {_COUNT_WORDS.get(len(on), str(len(on)))} tips in contact, sliding"
    if len(on) == 1:
        return f"tip {on[0]} alone in contact, sliding"
    names = ", ".join(str(j) for j in on[:-1])
    return f"tips {names} and {on[-1]} in contact, sliding"


def _contact_runs(t: np.ndarray, contact: np.ndarray, start: float) -> dict:
    """The sample indices after ``start`` of each contact pattern with no tip sticking,
    split into runs of consecutive samples (pattern -> list of runs)."""
    runs: dict[tuple[int, ...], list[list[int]]] = {}
    for k in range(len(t)):
        if t[k] < start or 2 in contact[k]:
            continue
        bucket = runs.setdefault(tuple(int(v != 0) for v in contact[k]), [])
        if bucket and bucket[-1][-1] == k - 1:
            bucket[-1].append(k)
        else:
            bucket.append([k])
    return runs


def _pick_points(params: StageParameters, drive: Any, periods: float = 2.0) -> dict:
    """One state per contact pattern from the last simulated period, away from switches and
    from zero slip (where the thesis friction law is not differentiable)."""
    from frictionstage.problem import Problem, SolverOptions
    from frictionstage.simulate import simulate

    period = drive.period
    problem = Problem(
        parameters=params,
        drive=drive,
        solver=SolverOptions(rtol=1e-10, sample_interval=period / 400),
    )
    ds = simulate(problem, periods * period)
    t = ds.time.values
    X = ds.states.values
    chosen = {}
    for pat, segments in _contact_runs(t, ds.contact.values, (periods - 1) * period).items():
        candidates = [k for seg in segments for k in seg[3:-3]] or [
            k for seg in segments for k in seg
        ]
        on = [j for j, m in enumerate(pat) if m]

        def score(k: int, on: list[int] = on) -> float:
            return float(min(slip_speeds(params, X[k])[on])) if on else 1.0

        best = max(candidates, key=score)
        chosen[pat] = (float(t[best]), X[best].copy())
    return chosen


def default_voltage_drive(params: StageParameters) -> Any:
    """The nominal drive of :func:`analyze_voltages`: for three actuators the thesis's
    combined case (directions 75, 135, 15 deg); for others the directions that push the stage
    obliquely while turning it (:func:`~frictionstage.drive.directions_for_twist` with
    ``(vx, vy) = (0.5, 0.25) r_a omega``, a twist that no actuator on the circle ``r_a``
    stands still under), at the default amplitude."""
    from frictionstage.drive import EllipticalDrive, directions_for_twist

    if params.n_actuators == 3:
        return EllipticalDrive((75.0, 135.0, 15.0))
    directions, _ = directions_for_twist(params, 0.5, 0.25, 1.0 / params.actuator_radius)
    return EllipticalDrive(directions)


def _operating_points(
    params: StageParameters, drive: Any, subsets: bool, horizon: float
) -> tuple[OperatingPointAnalysis, ...]:
    """The linearised model at one state per contact pattern: of the nominal drive, and with
    ``subsets`` of the same drive with phases staggered evenly over the actuators."""
    n = drive.n_actuators
    points = dict(_pick_points(params, drive))
    if subsets:
        staggered = dataclasses.replace(drive, phase_deg=tuple(360.0 * j / n for j in range(n)))
        for pat, point in _pick_points(params, staggered).items():
            if 0 < sum(pat) < n:
                points.setdefault(pat, (*point, staggered))
    order = sorted(points, key=lambda p: (-sum(p) if sum(p) else -10, p))
    analyses = []
    for pat in order:
        time, state, *which = points[pat]
        source = which[0] if which else drive
        lin = linearise_voltages(params, source, time, state, pat)
        analyses.append(analyze_operating_point(lin, _pattern_label(pat), horizon=horizon))
    return tuple(analyses)


def analyze_voltages(
    params: StageParameters | None = None,
    drive: Any = None,
    *,
    horizon: float = 0.25,
    subsets: bool = True,
    cycle_maps: bool = True,
) -> VoltageAnalysis:
    """Controllability and observability of the whole stage with the ``3 N`` voltages as
    inputs.

    The thesis leaves this open at the end of section 3.6.  Here it is answered two ways:

    1. the ``6 + 10 N``-state hybrid model is linearised
       (:func:`~frictionstage.control.linearisation.linearise_voltages`) about states of a
       simulated trajectory, one per contact pattern (free flight; all tips in contact; and,
       from the same drive with phases staggered evenly over the actuators, subsets of the
       tips), and the controllable and observable subspaces, the reach on the pose and the
       velocity and the PBH test are computed
       (:func:`~frictionstage.control.operatingpoint.analyze_operating_point`);
    2. the per-cycle map from the drive settings of a cycle to the pose change over it, from
       rest, is differentiated through full-model runs
       (:func:`~frictionstage.control.cyclemap.cycle_map`), with the directions and
       amplitudes and with the element-voltage amplitudes as inputs, and once below the
       threshold amplitude.

    Parameters
    ----------
    params : StageParameters, optional
        The stage, 3 to 6 actuators (default: the thesis preset).
    drive : EllipticalDrive, optional
        The nominal drive (default: :func:`default_voltage_drive`, for three actuators the
        thesis's combined case, directions 75, 135, 15 deg).
    horizon : float
        Horizon of the Gramians [drive periods].
    subsets : bool
        Also analyse subsets of the tips in contact (a second, staggered-phase trajectory).
    cycle_maps : bool
        Compute the per-cycle maps (some ``20 N`` one-period runs, about a second for three
        actuators).

    Returns
    -------
    VoltageAnalysis
        Format it with :func:`~frictionstage.control.voltagereport.format_voltage_analysis`.
    """
    from frictionstage.control.drivemap import threshold_amplitude
    from frictionstage.drive import STEERABLE, DriveSignal

    params = StageParameters.preset("thesis") if params is None else _check_params(params)
    if drive is None:
        drive = default_voltage_drive(params)
    if not isinstance(drive, DriveSignal):
        raise ParameterError(f"drive: expected a DriveSignal, got {type(drive).__name__}")
    drive.require(STEERABLE, "the voltage analysis")
    h = float(horizon)
    if not (math.isfinite(h) and h > 0):
        raise ParameterError(f"horizon: must be a positive number of drive periods, got {horizon}")

    analyses = _operating_points(params, drive, subsets, h)
    maps: tuple[CycleMapAnalysis, ...] = ()
    below = None
    if cycle_maps:
        maps = tuple(cycle_map(params, drive, p) for p in CYCLE_PARAMETRISATIONS)
        frequency = min(drive.frequencies)
        weak = dataclasses.replace(drive, amplitude=0.5 * threshold_amplitude(params, frequency))
        below = cycle_map(params, weak)
    return VoltageAnalysis(drive, analyses, maps, below, h)
