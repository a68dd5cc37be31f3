"""The datasheet: the figures a piezo-motor vendor publishes, each with its conditions.

:func:`datasheet` runs the measurements of :mod:`frictionstage.datasheet.measure` on one
problem and gathers them in a :class:`Datasheet`, whose :meth:`Datasheet.to_dict` is
``datasheet.json``: every figure is a mapping with its value(s), unit(s) and a
``conditions`` mapping (drive, load, law, gap, cycles averaged, how it was measured).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from frictionstage.datasheet.holding import (
    HOLDING_LAWS,
    _holding_entry,
)
from frictionstage.datasheet.measure import (
    AXES,
    HELD_MASS_FACTOR,
    axis_directions,
    element_currents,
    element_voltage_peaks,
    held_force,
    nominal_drive,
    steady_motion,
)
from frictionstage.datasheet.runners import (
    _map_mixed,
    _Runner,
    _Serial,
    _Taker,
)
from frictionstage.params import ParameterError
from frictionstage.problem import Problem
from frictionstage.progress import progress_meter

__all__ = ["Datasheet", "datasheet", "DEFAULTS"]

#: The stall is refined until the velocity there is below this fraction of the no-load one.
STALL_TOLERANCE = 1e-6

#: Below this anisotropy the layout is called isotropic (the speeds agree to the
#: integration's tolerance).
ISOTROPIC = 1e-6


#: The default sizes of the datasheet's sweeps (a few CPU seconds for the thesis stage
#: once its core is compiled).
DEFAULTS: dict[str, Any] = {
    "amplitude_fractions": (0.5, 0.625, 0.75, 0.875, 1.0),
    "frequency_fractions": (0.25, 0.5, 0.75, 1.0, 1.25, 1.5),
    "directions": 24,
    "loads": 9,
    "threshold_margins": (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5),
    "settle_cycles": 10,
    "measure_cycles": 10,
    "working_fraction": 0.3,
    "incremental_steps": (0.5e-9, 1e-9, 2e-9, 5e-9, 10e-9, 20e-9, 50e-9),
    "incremental_repeats": 5,
    "sensor_noise": 1e-9,
}

#: A step is placed when every one of a series lands within this fraction of its size.
STEP_TOLERANCE = 0.25


@dataclass(frozen=True)
class Datasheet:
    """The figures of one stage (see :func:`datasheet`).

    Attributes
    ----------
    problem : Problem
        The problem the figures are computed from.
    figures : dict
        The figures by name, JSON-ready, each with ``conditions``.
    computed_on : str
        Where the runs went (the scheduler and its workers); the figures do not depend on it.
    """

    problem: Problem
    figures: dict[str, Any] = field(default_factory=dict)
    computed_on: str = ""

    def to_dict(self) -> dict[str, Any]:
        """``datasheet.json``: the problem's description and every figure."""
        pb = self.problem
        return {
            "title": "frictionstage datasheet",
            "problem": {
                "preset": pb.preset,
                "n_actuators": pb.n_actuators,
                "parameters": pb.parameters.to_dict(),
                "model": pb.model.describe(pb.parameters),
                "drive": nominal_drive(pb).to_dict(),
            },
            "figures": self.figures,
            "computed_on": self.computed_on,
        }


def _conditions(problem: Problem, **extra: Any) -> dict[str, Any]:
    drive = nominal_drive(problem)
    out = {
        "preset": problem.preset,
        "friction": problem.model.friction_name,
        "normal_contact": problem.model.normal_contact,
        "gap_m": problem.parameters.gap,
        "drive": "elliptical, all actuators steered to one direction",
        "amplitude_V": drive.amplitudes[0],
        "frequency_Hz": drive.frequencies[0],
        "ellipse_ratio": drive.ellipse_ratios[0],
        "external_load": [0.0, 0.0, 0.0],
        "start": "from rest",
    }
    out.update(extra)
    return out


def _cycles(m) -> dict[str, Any]:
    return {
        "settle_cycles": m.settle_cycles,
        "measure_cycles": m.measure_cycles,
        "converged": m.converged,
    }


def _zero_crossing(loads: np.ndarray, speeds: np.ndarray) -> float:
    """Linear interpolation of the first sign change of ``speeds`` against ``loads``."""
    sign = np.nonzero((speeds[:-1] > 0.0) & (speeds[1:] <= 0.0))[0]
    if not sign.size:
        return math.nan
    k = int(sign[0])
    f0, f1, v0, v1 = loads[k], loads[k + 1], speeds[k], speeds[k + 1]
    return float(f0 + (f1 - f0) * v0 / (v0 - v1))


class _Curve:
    """The force-velocity (or torque-speed) curve along one axis, measured in rounds so
    that the runs of each round go out together: the held stage, the loads, up to two
    secant runs at the stall, one run at the maximum of the output power."""

    def __init__(self, problem: Problem, axis: str, n_loads: int, settle: int, measure: int):
        self.problem, self.axis, self.n_loads = problem, axis, n_loads
        self.settle, self.measure = settle, measure
        self.index, self.vunit, self.funit = AXES[axis]
        self.directions = axis_directions(problem, axis)
        self.loads: list[float] = []
        self.runs: list[Any] = []
        self.held: Any = None
        self.stall = math.nan
        self.secants = 2
        self.settled = False
        self._pending: list[float] = []  # the loads of load_calls, until their runs are in
        self._vertex = math.nan  # the load of vertex_call's run

    def held_call(self) -> dict[str, Any]:
        return {"problem": self.problem, "axis": self.axis}

    def run_call(self, load: float) -> dict[str, Any]:
        vec = [0.0, 0.0, 0.0]
        vec[self.index] = -load  # against the motion
        return {"problem": self.problem, "directions": self.directions, "load": tuple(vec),
                "settle_cycles": self.settle, "measure_cycles": self.measure}  # fmt: skip

    def load_calls(self, held: Any) -> list[dict[str, Any]]:
        """The runs of the curve's loads, 0 to 1.25 times the held-stage force."""
        self.held = held
        self._pending = list(np.linspace(0.0, 1.25 * abs(held.force), self.n_loads))
        return [self.run_call(f) for f in self._pending]

    def _add(self, load: float, m: Any) -> float:
        self.loads.append(float(load))
        self.runs.append(m)
        return float(m.velocity[self.index])

    def _sorted(self) -> tuple[np.ndarray, np.ndarray]:
        order = np.argsort(self.loads)
        speeds = np.array([m.velocity[self.index] for m in self.runs])
        return np.asarray(self.loads)[order], speeds[order]

    def take_loads(self, runs: list[Any]) -> None:
        for load, m in zip(self._pending, runs, strict=True):
            self._add(load, m)
        self.stall = _zero_crossing(*self._sorted())

    def secant_call(self) -> dict[str, Any] | None:
        """The next run at the interpolated stall, or None when the stall is refined."""
        if self.settled or self.secants == 0 or not math.isfinite(self.stall):
            return None
        return self.run_call(self.stall)

    def take_secant(self, m: Any) -> None:
        self.secants -= 1
        v = self._add(self.stall, m)
        if abs(v) <= STALL_TOLERANCE * abs(self.runs[0].velocity[self.index]):
            self.settled = True
        else:
            self.stall = _zero_crossing(*self._sorted())

    def vertex_call(self) -> dict[str, Any] | None:
        """A run at the maximum of the output power: the vertex of the parabola through the
        best sampled point and its neighbours (None if it does not lie between them)."""
        f, v = self._sorted()
        p_out = f * v
        k = int(np.clip(np.argmax(p_out), 1, len(f) - 2))
        coef = np.polyfit(f[k - 1 : k + 2], p_out[k - 1 : k + 2], 2)
        if coef[0] < 0.0:
            vertex = float(-coef[1] / (2.0 * coef[0]))
            if f[k - 1] < vertex < f[k + 1]:
                self._vertex = vertex
                return self.run_call(vertex)
        return None

    def take_vertex(self, m: Any) -> None:
        self._add(self._vertex, m)

    def figure(self) -> dict[str, Any]:
        order = np.argsort(self.loads)
        runs = [self.runs[i] for i in order]
        f = np.asarray(self.loads)[order]
        v = np.array([m.velocity[self.index] for m in runs])
        p_in = np.array([m.input_power for m in runs])
        p_out = f * v
        efficiency = p_out / p_in
        best = int(np.argmax(p_out))
        held, stall, axis, funit = self.held, self.stall, self.axis, self.funit
        held_diff = (held.force - stall) / stall if math.isfinite(stall) else math.nan
        conditions = _conditions(
            self.problem,
            load=f"constant {'torque' if axis == 'theta' else 'force'} against the motion "
            f"along {axis}, 0 to {f[-1]:.6g} {funit}",
            settle_cycles=self.settle,
            measure_cycles=self.measure,
            converged=all(m.converged for m in runs),
        )
        return {
            "axis": axis,
            "load": f.tolist(),
            "load_unit": funit,
            "velocity": v.tolist(),
            "velocity_unit": self.vunit,
            "output_power_W": p_out.tolist(),
            "input_power_W": p_in.tolist(),
            "efficiency": efficiency.tolist(),
            "no_load_velocity": float(v[0]),
            "stall": stall,
            "stall_method": "zero crossing of the velocity, interpolated linearly between the "
            "bracketing loads and refined by two secant runs",
            "max_output_power_W": float(p_out[best]),
            "load_at_max_power": float(f[best]),
            "velocity_at_max_power": float(v[best]),
            "max_efficiency": float(np.max(efficiency)),
            "efficiency_definition": "load times velocity over the mean electrical input power "
            "(the energy balance's input work, less the load's work it counts, per unit time)",
            "held_stage": {
                "force": held.force,
                "relative_difference_to_stall": held_diff,
                "mean_normal_force_N": held.normal_force,
                "coulomb_part": held.friction_coefficient * held.normal_force,
                "viscous_bound": held.viscous_bound,
                "stage_speed_m_s": held.stage_speed,
                "tip_slip_speed_m_s": held.tip_speed,
                "method": f"stage {HELD_MASS_FACTOR:.0e} times heavier (mass and inertia), at "
                "rest; the tips' friction forces from the law at the sampled slips, averaged "
                f"with the trapezoidal rule over {held.measure_cycles} cycles after "
                f"{held.settle_cycles}, {held.samples_per_cycle} samples per cycle",
            },
            "conditions": conditions,
        }


def _refine(curves: list[_Curve], runner: Any) -> None:
    """The loads, secant and vertex runs of ``curves`` (held forces known), each round's
    runs of every curve together."""
    calls = [c.load_calls(c.held) for c in curves]
    runs = runner.map(steady_motion, [k for group in calls for k in group])
    for c, group in zip(curves, calls, strict=True):
        c.take_loads(runs[: len(group)])
        runs = runs[len(group) :]
    while True:
        todo = [(c, k) for c in curves if (k := c.secant_call()) is not None]
        if not todo:
            break
        for (c, _), m in zip(todo, runner.map(steady_motion, [k for _, k in todo]), strict=True):
            c.take_secant(m)
    todo = [(c, k) for c in curves if (k := c.vertex_call()) is not None]
    for (c, _), m in zip(todo, runner.map(steady_motion, [k for _, k in todo]), strict=True):
        c.take_vertex(m)


def _force_curve(problem, axis, n_loads, settle, measure, runner=None) -> dict[str, Any]:
    """Force-velocity (or torque-speed) curve, stall, power and efficiency along ``axis``
    (``runner``: a callable tick, or a runner with ``map``; default serial)."""
    runner = runner if hasattr(runner, "map") else _Serial(runner)
    curve = _Curve(problem, axis, n_loads, settle, measure)
    (curve.held,) = runner.map(held_force, [curve.held_call()])
    _refine([curve], runner)
    return curve.figure()


def _check_options(
    pb: Any,
    working_fraction: float,
    directions: int,
    loads: int,
    scheduler: str | None,
    workers: int | None,
) -> None:
    """Refuse a bad option of :func:`datasheet`, naming it, before any run."""
    if not isinstance(pb, Problem):
        raise ParameterError(f"problem: expected a Problem, got {type(pb).__name__}")
    if not 0.0 < working_fraction < 1.0:
        raise ParameterError(f"working_fraction: must lie in (0, 1), got {working_fraction}")
    if directions < 3:
        raise ParameterError(f"directions: need at least 3, got {directions}")
    if loads < 3:
        raise ParameterError(f"loads: need at least 3, got {loads}")
    if scheduler is None and workers is not None:
        raise ParameterError("workers: needs a scheduler (local or dask-local)")
    pb.model.check(pb.parameters, nominal_drive(pb))


def _holding_law_names(pb: Problem, holding_laws: tuple[str, ...] | None) -> tuple[str, ...]:
    """The laws whose holding force is stated (default: the problem's and
    :data:`HOLDING_LAWS`), each once; an unknown law is refused."""
    laws = tuple(
        dict.fromkeys(holding_laws if holding_laws else (pb.model.friction_name, *HOLDING_LAWS))
    )
    for name in laws:
        pb.model.replace(friction=name).law(pb.parameters)  # a bad law is refused up front
    return laws


def _polar_calls(pb: Problem, n_dirs: int, run_kw: dict[str, Any]) -> list[dict[str, Any]]:
    """The steady runs of the polar figure, one per steered direction."""
    return [
        {"problem": pb, "directions": axis_directions(pb, float(a)), **run_kw}
        for a in _polar_angles(n_dirs)
    ]


def _resolution_calls(
    pb: Problem, amplitudes: list[float], run_kw: dict[str, Any]
) -> list[dict[str, Any]]:
    """The steady runs along x of the resolution figure, one per amplitude [V]."""
    return [
        {"problem": pb, "directions": axis_directions(pb, "x"), "amplitude": a, **run_kw}
        for a in amplitudes
    ]


def _working_point(
    pb: Problem, stall: float, working_fraction: float, run_kw: dict[str, Any], runner: Any
) -> dict[str, Any] | None:
    """The velocity along x at the working load, ``working_fraction`` of the ``stall``
    force [N] (one run on ``runner``); None when the stall was not found."""
    if not math.isfinite(stall):
        return None
    working = working_fraction * stall
    (m,) = runner.map(
        steady_motion,
        [{"problem": pb, "directions": axis_directions(pb, "x"),
          "load": (-working, 0.0, 0.0), **run_kw}],
    )  # fmt: skip
    return {
        "load_N": working,
        "fraction_of_stall": working_fraction,
        "velocity_m_s": float(m.velocity[0]),
        "output_power_W": float(working * m.velocity[0]),
        "conditions": _conditions(pb, external_load=[-working, 0.0, 0.0], **_cycles(m)),
    }


def datasheet(
    problem: Problem | None = None,
    *,
    amplitude_fractions: tuple[float, ...] = DEFAULTS["amplitude_fractions"],
    frequency_fractions: tuple[float, ...] = DEFAULTS["frequency_fractions"],
    directions: int = DEFAULTS["directions"],
    loads: int = DEFAULTS["loads"],
    threshold_margins: tuple[float, ...] = DEFAULTS["threshold_margins"],
    settle_cycles: int = DEFAULTS["settle_cycles"],
    measure_cycles: int = DEFAULTS["measure_cycles"],
    working_fraction: float = DEFAULTS["working_fraction"],
    holding_laws: tuple[str, ...] | None = None,
    torque: bool = True,
    incremental_steps: tuple[float, ...] = DEFAULTS["incremental_steps"],
    incremental_repeats: int = DEFAULTS["incremental_repeats"],
    sensor_noise: float = DEFAULTS["sensor_noise"],
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Any = False,
) -> Datasheet:
    """Compute the stage's datasheet from the full hybrid model.

    Every figure is a set of independent runs; they go out in four rounds (everything that
    needs no other result, then the force-velocity loads, the secant runs at the stall,
    the maximum-power and working-load runs), each round's runs together, on the study
    engine's schedulers when ``scheduler`` is given.

    Parameters
    ----------
    problem : Problem, optional
        The stage, model and drive (default: the thesis preset).  Its elliptical drive
        gives the nominal amplitude, frequency and ellipse ratio.
    amplitude_fractions, frequency_fractions : floats
        The sweeps of velocity against amplitude and frequency, as fractions of the
        nominal ones.
    directions : int
        Directions of the polar plot (evenly spaced over 360 deg).
    loads : int
        Loads of the force-velocity curve, 0 to 1.25 times the held-stage force.
    threshold_margins : floats
        Amplitudes of the resolution figure as ``A_th (1 + margin)`` [-].
    settle_cycles, measure_cycles : int
        Start-up cycles left out and cycles averaged, for every steady figure.
    working_fraction : float
        The working load as a fraction of the stall force (vendors quote 20-50%).
    holding_laws : str names, optional
        Laws whose holding force is stated (default: the problem's and
        :data:`HOLDING_LAWS`; each law of another shape compiles a core of its own once).
    torque : bool
        Also the torque-speed curve about z.
    incremental_steps : floats
        Step sizes [m] tried for the minimum incremental motion (empty: not measured).
    incremental_repeats : int
        Steps in each series.
    sensor_noise : float
        RMS noise of the closed loop's position sensor [m].
    scheduler : str, optional
        Where the runs go (:mod:`frictionstage.study.schedulers`): ``local`` (a process
        pool of ``workers``), ``dask-local``, ``inline`` or a dask scheduler's address;
        default None: in this process, one after the other.  The figures do not depend
        on it.
    workers : int, optional
        Worker processes for ``local`` and ``dask-local`` (default: the CPU count).
    progress : optional
        A progress meter (:mod:`frictionstage.progress`) over the runs.
    """
    from frictionstage.control.drivemap import threshold_amplitude

    pb = problem if problem is not None else Problem.from_preset("thesis")
    _check_options(pb, working_fraction, directions, loads, scheduler, workers)
    laws = _holding_law_names(pb, holding_laws)
    drive = nominal_drive(pb)
    amp0, freq0 = drive.amplitudes[0], drive.frequencies[0]
    run_kw = {"settle_cycles": settle_cycles, "measure_cycles": measure_cycles}
    a_th = threshold_amplitude(pb.parameters, freq0)
    curves = [_Curve(pb, "x", loads, settle_cycles, measure_cycles)]
    if torque:
        curves.append(_Curve(pb, "theta", loads, settle_cycles, measure_cycles))

    # the first round: every run that needs no other result
    velocity = _VelocitySweeps(pb, amp0, freq0, amplitude_fractions, frequency_fractions, run_kw)
    steady = velocity.calls()
    polar_calls = _polar_calls(pb, directions, run_kw)
    resolution_amps = [a_th * (1.0 + m) for m in threshold_margins]
    resolution_calls = _resolution_calls(pb, resolution_amps, run_kw)
    steps = tuple(incremental_steps)
    moves = _incremental_calls(pb, steps, incremental_repeats, sensor_noise)
    first = (
        [(steady_motion, k) for k in steady + polar_calls + resolution_calls]
        + [(held_force, c.held_call()) for c in curves]
        + [(_incremental_move, k) for k in moves]
        + [(_holding_entry, {"problem": pb, "name": name}) for name in laws]
        + [(element_currents, {"problem": pb, "directions": axis_directions(pb, "x")})]
    )
    n_runs = len(first) + sum(loads + 3 for _ in curves) + 1
    bar = progress_meter(progress, total=n_runs, unit="run", desc="datasheet")
    done = [0]

    def tick() -> None:
        done[0] += 1
        bar.update(done[0])

    figures: dict[str, Any] = {}
    try:
        with _Runner(pb, scheduler, workers, tick) as runner:
            results = _map_mixed(runner, first)
            take = _Taker(results)
            velocity.take(take(len(steady)))
            polar = take(len(polar_calls))
            resolution = take(len(resolution_calls))
            for c in curves:
                c.held = take(1)[0]
            move_results = take(len(moves))
            holding = dict(zip(laws, take(len(laws)), strict=True))
            (currents,) = take(1)
            _refine(curves, runner)
            x_curve = curves[0].figure()
            working = _working_point(pb, x_curve["stall"], working_fraction, run_kw, runner)
            figures["no_load_velocity"] = velocity.figure()
            figures["direction"] = _polar_figure(pb, _polar_angles(directions), polar, run_kw)
            figures["force_velocity"] = x_curve
            if working is not None:
                figures["working_point"] = working
            if torque:
                figures["torque_speed"] = curves[1].figure()
            figures["resolution"] = _resolution_figure(
                pb, a_th, resolution_amps, resolution, run_kw
            )
            if steps:
                figures["minimum_incremental_motion"] = _incremental_figure(
                    pb, steps, incremental_repeats, sensor_noise, move_results
                )
            figures["holding"] = holding
            figures["amplifier"] = _amplifier(pb, directions, currents)
            computed_on = runner.describe()
    finally:
        bar.close()
    return Datasheet(problem=pb, figures=figures, computed_on=computed_on)


class _VelocitySweeps:
    """Velocity against amplitude and frequency along x, y and theta."""

    def __init__(self, pb, amp0, freq0, amp_fractions, freq_fractions, run_kw) -> None:
        self.pb, self.amp0, self.freq0, self.run_kw = pb, amp0, freq0, run_kw
        self.amp_fractions, self.freq_fractions = tuple(amp_fractions), tuple(freq_fractions)

    def calls(self) -> list[dict[str, Any]]:
        out = []
        for axis in AXES:
            dirs = axis_directions(self.pb, axis)
            for fr in self.amp_fractions:
                out.append({"problem": self.pb, "directions": dirs,
                            "amplitude": self.amp0 * fr, **self.run_kw})  # fmt: skip
            for fr in self.freq_fractions:
                out.append({"problem": self.pb, "directions": dirs,
                            "frequency": self.freq0 * fr, **self.run_kw})  # fmt: skip
        return out

    def take(self, runs: list[Any]) -> None:
        self.runs = runs

    def figure(self) -> dict[str, Any]:
        pb, amp0, freq0 = self.pb, self.amp0, self.freq0
        amp_fractions, freq_fractions = self.amp_fractions, self.freq_fractions
        out: dict[str, Any] = {"axes": {}}
        take = _Taker(self.runs)
        for axis, (index, vunit, _) in AXES.items():
            by_amp = take(len(amp_fractions))
            by_freq = take(len(freq_fractions))
            nominal = by_amp[amp_fractions.index(1.0)] if 1.0 in amp_fractions else None
            entry: dict[str, Any] = {
                "unit": vunit,
                "amplitude_V": [amp0 * fr for fr in amp_fractions],
                "velocity_against_amplitude": [float(m.velocity[index]) for m in by_amp],
                "frequency_Hz": [freq0 * fr for fr in freq_fractions],
                "velocity_against_frequency": [float(m.velocity[index]) for m in by_freq],
                "converged": all(m.converged for m in by_amp + by_freq),
            }
            if nominal is not None:
                entry["no_load_velocity"] = float(nominal.velocity[index])
                entry["step_per_cycle"] = float(nominal.velocity[index] * nominal.period)
                entry["halves_relative_difference"] = nominal.half_difference
                entry["startup_cycles_to_90_percent"] = nominal.startup_cycles
                entry["first_cycle_fraction_of_steady"] = float(
                    nominal.per_cycle[0, index] / (nominal.velocity[index] * nominal.period)
                )
            entry["directions_deg"] = list(axis_directions(pb, axis))
            out["axes"][axis] = entry
        out["conditions"] = _conditions(
            pb,
            **self.run_kw,
            method="pose change over the measuring cycles divided by their duration",
            sweeps="amplitude (at the nominal frequency) and frequency (at the nominal "
            "amplitude) as listed; the no-load figures at the nominal drive",
        )
        return out


def _polar_angles(n_dirs: int) -> np.ndarray:
    return np.arange(n_dirs) * (360.0 / n_dirs)


def _polar_figure(pb, angles, runs, run_kw) -> dict:
    speed = [float(math.hypot(m.velocity[0], m.velocity[1])) for m in runs]
    heading = [float(math.degrees(math.atan2(m.velocity[1], m.velocity[0])) % 360.0)
               for m in runs]  # fmt: skip
    spin = [float(m.velocity[2]) for m in runs]
    s = np.asarray(speed)
    worst, best = int(np.argmin(s)), int(np.argmax(s))
    return {
        "steered_direction_deg": angles.tolist(),
        "speed_m_s": speed,
        "motion_direction_deg": heading,
        "angular_velocity_rad_s": spin,
        "max_speed_m_s": float(s[best]),
        "max_direction_deg": float(angles[best]),
        "min_speed_m_s": float(s[worst]),
        "worst_direction_deg": float(angles[worst]),
        "anisotropy": float((s[best] - s[worst]) / s[best]) if s[best] > 0 else math.nan,
        "anisotropy_definition": "(max - min) / max of the speed over the steered directions",
        "isotropic": bool(s[best] > 0 and (s[best] - s[worst]) / s[best] < ISOTROPIC),
        "conditions": _conditions(pb, **run_kw),
    }


def _resolution_figure(pb, a_th, amps, runs, run_kw) -> dict:
    steps = [float(m.velocity[0] * m.period) for m in runs]
    return {
        "threshold_amplitude_V": a_th,
        "threshold_method": "closed form: the amplitude at which the steady free tip "
        "oscillation N A / |km - Ma w^2 + i ba w| reaches the gap",
        "amplitude_V": amps,
        "step_per_cycle_m": steps,
        "smallest_step_m": float(min(s for s in steps if s > 0)) if any(steps) else math.nan,
        "conditions": _conditions(
            pb, **run_kw, axis="x", amplitude_V="A_th (1 + margin) for each margin listed"
        ),
    }


def _amplifier(pb, n_dirs, currents) -> dict:
    """The amplifier's figures: the drive's voltages over every steered direction, and
    the elements' currents in a run of the nominal drive along x (``currents``, an
    :class:`~frictionstage.datasheet.measure.ElementCurrents`)."""
    base = nominal_drive(pb)
    peaks = []
    for a in _polar_angles(n_dirs):
        drive = base.steered(axis_directions(pb, float(a)), base.amplitudes[0])
        peaks.append(element_voltage_peaks(pb, drive))
    rot = element_voltage_peaks(pb, base.steered(axis_directions(pb, "theta"), base.amplitudes[0]))
    peaks.append(rot)
    v = max(p["peak_element_voltage_V"] for p in peaks)
    rate = max(p["peak_voltage_rate_V_s"] for p in peaks)
    c0 = pb.parameters.element_capacitance
    charging = max(p["peak_element_current_A"] for p in peaks)
    return {
        "drive_amplitude_V": base.amplitudes[0],
        "peak_element_voltage_V": v,
        "peak_voltage_rate_V_s": rate,
        "element_capacitance_F": c0,
        "peak_charging_current_A": charging,
        "peak_element_current_A": max(charging, currents.peak_current),
        "element_reactive_power_VA": max(p["element_reactive_power_VA"] for p in peaks),
        "total_reactive_power_VA": max(p["total_reactive_power_VA"] for p in peaks),
        "moving": {
            "peak_element_current_A": currents.peak_current,
            "peak_charging_current_A": currents.peak_charging_current,
            "peak_motional_current_A": currents.peak_motional_current,
            "element_apparent_power_VA": currents.element_apparent_power,
            "total_apparent_power_VA": currents.total_apparent_power,
            "real_power_W": currents.real_power,
            "conditions": _conditions(
                pb,
                settle_cycles=currents.settle_cycles,
                measure_cycles=currents.measure_cycles,
                samples_per_cycle=currents.samples_per_cycle,
                axis="x",
            ),
        },
        "capacitance": f"element capacitance C0 = {c0:.3g} F (parameters.element_capacitance): "
        "an element's current is C0 de/dt + N v, the charging current and the motional "
        "current of its velocity v; the charging figures (reactive power V_rms C0 "
        "(dv/dt)_rms per element and summed over every element) hold for any steered "
        "direction, the moving ones for a run along x from rest (apparent power V_rms "
        "I_rms; real power the mean of e i, the energy balance's electrical input)",
        "method": "element voltages of the drive sampled 4096 times per period, over every "
        "steered direction of the polar figure and the rotation",
        "conditions": _conditions(pb),
    }


def _incremental_move(problem: Problem, size: float, k: int, noise: float) -> tuple[bool, float]:
    """One move of a minimum-incremental-motion series: from rest to ``k`` steps of
    ``size`` [m] along x under a sensor of rms ``noise`` [m] (seed ``k``); whether it
    settled and its final error along x [m]."""
    from frictionstage.control import PositionSensor, Window, move

    sensor = PositionSensor(noise_rms=noise, seed=k)
    window = Window(x=size / 8.0, y=size / 8.0)
    run = move(problem, (k * size, 0.0, 0.0), sensor=sensor, window=window, hold_cycles=10)
    return bool(run.outcome["settled"]), float(run.outcome["final_error"]["x_m"])


def _incremental_calls(pb, sizes, repeats, noise) -> list[dict[str, Any]]:
    return [
        {"problem": pb, "size": size, "k": k, "noise": noise}
        for size in sizes
        for k in range(1, repeats + 1)
    ]


def _minimum_incremental_motion(pb, sizes, repeats, noise, runner=None) -> dict:
    """The minimum-incremental-motion figure (``runner``: a callable tick, or a runner
    with ``map``; default serial; see :func:`_incremental_figure`)."""
    runner = runner if hasattr(runner, "map") else _Serial(runner)
    results = runner.map(_incremental_move, _incremental_calls(pb, sizes, repeats, noise))
    return _incremental_figure(pb, sizes, repeats, noise, results)


def _incremental_figure(pb, sizes, repeats, noise, results) -> dict:
    """The smallest step the closed loop places repeatably, measured as vendors do: a
    series of ``repeats`` steps of one size along x, each a closed-loop move
    (:func:`frictionstage.control.move`) with a noisy sensor; the step is placed when
    every achieved step (the difference of consecutive final true poses) lies within
    :data:`STEP_TOLERANCE` of its size and every move settled."""
    from frictionstage.control import PositionSensor

    series = []
    take = _Taker(results)
    for size in sizes:
        runs = take(repeats)
        finals = [0.0] + [k * size + err for k, (_, err) in enumerate(runs, start=1)]
        settled = all(ok for ok, _ in runs)
        steps = np.diff(finals)
        worst = float(np.max(np.abs(steps - size)) / size)
        series.append(
            {
                "step_m": size,
                "achieved_steps_m": steps.tolist(),
                "worst_relative_error": worst,
                "settled": settled,
                "placed": bool(settled and worst <= STEP_TOLERANCE),
            }
        )
    placed = [e["step_m"] for e in series if e["placed"]]
    return {
        "minimum_incremental_motion_m": min(placed) if placed else math.nan,
        "bounded_by_smallest_tried": bool(placed and min(placed) == min(sizes)),
        "series": series,
        "method": f"for each step size, {repeats} closed-loop moves to 1, 2, ... {repeats} "
        "steps along x from rest (frictionstage.control.move, the package's controller, a "
        "window of 1/8 of the step on the true pose, held 10 cycles); placed when every "
        f"achieved step is within {100 * STEP_TOLERANCE:g}% of the step and every move settled",
        "conditions": _conditions(
            pb,
            sensor_noise_rms_m=noise,
            sensor_resolution_m=PositionSensor().resolution,
            drive="closed loop: the controller steers every actuator each cycle",
        ),
    }
