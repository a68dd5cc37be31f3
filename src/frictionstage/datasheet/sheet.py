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

from frictionstage.datasheet.measure import (
    AXES,
    HELD_MASS_FACTOR,
    axis_directions,
    element_voltage_peaks,
    held_force,
    nominal_drive,
    steady_motion,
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

#: The load [N] under which the pressed tips' normal force is read (holding figure).
HOLDING_PROBE_LOAD = 1.0

#: The laws with a stick phase (or a presliding state) whose holding force the default
#: datasheet states beside the problem's own law.
HOLDING_LAWS = ("stick-slip", "lugre")

#: The holding check's load steps, as fractions of the predicted holding force.
HOLDING_STAIRS = (0.5, 0.8, 0.9, 0.95, 1.05)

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
    """

    problem: Problem
    figures: dict[str, Any] = field(default_factory=dict)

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


def _force_curve(problem, axis, n_loads, settle, measure, tick) -> dict[str, Any]:
    """Force-velocity (or torque-speed) curve, stall, power and efficiency along ``axis``."""
    index, vunit, funit = AXES[axis]
    directions = axis_directions(problem, axis)
    held = held_force(problem, axis)
    tick()
    loads = list(np.linspace(0.0, 1.25 * abs(held.force), n_loads))
    speeds, powers_in = [], []

    def run(load: float):
        vec = [0.0, 0.0, 0.0]
        vec[index] = -load  # against the motion
        m = steady_motion(problem, directions, load=tuple(vec), settle_cycles=settle,
                          measure_cycles=measure)  # fmt: skip
        tick()
        return m

    runs = [run(f) for f in loads]
    speeds = [float(m.velocity[index]) for m in runs]
    powers_in = [m.input_power for m in runs]
    converged = all(m.converged for m in runs)
    # refine the zero crossing between the bracketing loads: two secant steps
    stall = _zero_crossing(np.asarray(loads), np.asarray(speeds))

    def add(load: float) -> float:
        m = run(load)
        loads.append(load)
        speeds.append(float(m.velocity[index]))
        powers_in.append(m.input_power)
        return speeds[-1]

    for _ in range(2):
        if not math.isfinite(stall) or abs(add(stall)) <= STALL_TOLERANCE * abs(speeds[0]):
            break
        order = np.argsort(loads)
        stall = _zero_crossing(np.asarray(loads)[order], np.asarray(speeds)[order])
    # the maximum of the output power: the vertex of the parabola through the best
    # sampled point and its neighbours, measured by one more run
    order = np.argsort(loads)
    f = np.asarray(loads)[order]
    p_out = f * np.asarray(speeds)[order]
    k = int(np.clip(np.argmax(p_out), 1, len(f) - 2))
    coef = np.polyfit(f[k - 1 : k + 2], p_out[k - 1 : k + 2], 2)
    if coef[0] < 0.0:
        vertex = float(-coef[1] / (2.0 * coef[0]))
        if f[k - 1] < vertex < f[k + 1]:
            add(vertex)
    order = np.argsort(loads)
    f = np.asarray(loads)[order]
    v = np.asarray(speeds)[order]
    p_in = np.asarray(powers_in)[order]
    p_out = f * v
    efficiency = p_out / p_in
    best = int(np.argmax(p_out))
    no_load = float(v[0])
    held_diff = (held.force - stall) / stall if math.isfinite(stall) else math.nan
    conditions = _conditions(
        problem,
        load=f"constant {'torque' if axis == 'theta' else 'force'} against the motion "
        f"along {axis}, 0 to {f[-1]:.6g} {funit}",
        settle_cycles=settle,
        measure_cycles=measure,
        converged=converged,
    )
    return {
        "axis": axis,
        "load": f.tolist(),
        "load_unit": funit,
        "velocity": v.tolist(),
        "velocity_unit": vunit,
        "output_power_W": p_out.tolist(),
        "input_power_W": p_in.tolist(),
        "efficiency": efficiency.tolist(),
        "no_load_velocity": no_load,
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


def _can_hold(law) -> bool:
    """A law with a stick phase, or with a presliding state that carries a static force."""
    return bool(law.has_stick or law.state_names)


def _holding(problem: Problem, laws: tuple[str, ...], tick) -> dict[str, Any]:
    """Holding force of each law: drive off, and tips pressed by a DC drive."""
    from frictionstage.drive import DCDrive
    from frictionstage.stepping import Stepper

    out: dict[str, Any] = {}
    params = problem.parameters
    drive = nominal_drive(problem)
    press = drive.amplitudes[0]
    for name in laws:
        pb = problem.replace(model=problem.model.replace(friction=name))
        law = pb.model.law(params)
        can_hold = _can_hold(law)
        entry: dict[str, Any] = {"friction": name}
        if not can_hold:
            entry.update(
                holds=False,
                holding_force_N=0.0,
                statement=f"the {name} law has no stick phase: its tangential force needs "
                "slip, so under any static load the stage slides (or creeps); it cannot hold",
            )
            out[name] = entry
            continue
        off_contact = pb.model.normal_contact != "preload" and params.gap > 0.0
        entry["drive_off"] = {
            "holding_force_N": 0.0 if off_contact else None,
            "statement": (
                f"with the drive off the tips stand {params.gap:.3g} m below the stage: no "
                "contact, nothing holds the stage but its bearings' damping"
                if off_contact
                else "not measured with a preloaded stage in this version"
            ),
        }
        mu_s = float(getattr(law, "mu_s", None) or law.stick_coefficient)
        dc = DCDrive(axis_directions(pb, "x"), press_voltage=press, lateral_amplitude=0.0)

        # tips pressed under a small load (with no tangential force at all the stick
        # phase makes the integrator's steps shrink, a limitation of the engine), then
        # the load applied to the stage at rest in stick, as a static load is
        model = pb.model.replace(external_load=(-HOLDING_PROBE_LOAD, 0.0, 0.0))
        settled = Stepper(pb.replace(drive=dc, model=model))
        settled.advance(5e-3)
        tick()
        fz = float(np.sum(settled.contact_forces))
        predicted = mu_s * fz

        # the load raised in steps from rest in stick: a step of load rings the
        # elements (about 6% overshoot with the thesis's damping), so the last step
        # before 105% is small
        plant = settled
        moved = {}
        for fraction in HOLDING_STAIRS:
            model = pb.model.replace(external_load=(-fraction * predicted, 0.0, 0.0))
            plant = Stepper(pb.replace(drive=dc, model=model), initial_state=plant.state,
                            initial_mode=plant.contact, t0=plant.time)  # fmt: skip
            plant.advance(2.5e-3)
            before = plant.pose[0]
            plant.advance(2.5e-3)
            tick()
            moved[fraction] = float(plant.pose[0] - before)
        below, above = moved[HOLDING_STAIRS[-2]], moved[HOLDING_STAIRS[-1]]
        entry["dc_pressed"] = {
            "holding_force_N": predicted,
            "normal_force_N": fz,
            "static_coefficient": mu_s,
            "press_voltage_V": press,
            "displacement_by_step_m": {f"{100 * f:g}%": v for f, v in moved.items()},
            "displacement_at_95_percent_m": below,
            "displacement_at_105_percent_m": above,
            "confirmed": bool(abs(below) < 0.01 * abs(above)),
            "method": "mu_s times the summed normal force of tips pressed by a DC voltage "
            f"of {press:g} V (after 5 ms, under a {HOLDING_PROBE_LOAD:g} N load), checked by "
            "raising a load along -x from that state in steps of 5 ms to "
            + ", ".join(f"{100 * f:g}%" for f in HOLDING_STAIRS)
            + " of it: the stage's displacement over the second half of the 95% step must "
            "be below 1% of that of the 105% step",
        }
        held = [f for f in HOLDING_STAIRS[:-1] if abs(moved[f]) < 0.01 * abs(above)]
        if not entry["dc_pressed"]["confirmed"]:
            largest = max(held) if held else None
            entry["dc_pressed"]["statement"] = (
                "not confirmed: the stage moves under a static load below mu_s times the "
                "normal force (the law drifts); the figure is an upper bound; the largest "
                "step held was "
                + (f"{100 * largest:g}% of it" if largest is not None else "none of them")
            )
        entry["holds"] = True
        out[name] = entry
    return out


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
    progress: Any = False,
) -> Datasheet:
    """Compute the stage's datasheet from the full hybrid model.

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
    progress : optional
        A progress meter (:mod:`frictionstage.progress`) over the runs.
    """
    from frictionstage.control.drivemap import threshold_amplitude

    pb = problem if problem is not None else Problem.from_preset("thesis")
    if not isinstance(pb, Problem):
        raise ParameterError(f"problem: expected a Problem, got {type(pb).__name__}")
    if not 0.0 < working_fraction < 1.0:
        raise ParameterError(f"working_fraction: must lie in (0, 1), got {working_fraction}")
    if directions < 3:
        raise ParameterError(f"directions: need at least 3, got {directions}")
    if loads < 3:
        raise ParameterError(f"loads: need at least 3, got {loads}")
    pb.model.check(pb.parameters, nominal_drive(pb))
    laws = tuple(
        dict.fromkeys(holding_laws if holding_laws else (pb.model.friction_name, *HOLDING_LAWS))
    )
    drive = nominal_drive(pb)
    amp0, freq0 = drive.amplitudes[0], drive.frequencies[0]
    n_runs = (
        3 * (len(amplitude_fractions) + len(frequency_fractions))
        + directions
        + (1 + int(torque)) * (loads + 4)
        + len(threshold_margins)
        + 1
        + len(incremental_steps) * incremental_repeats
        + 2
        * sum(1 for name in laws if _can_hold(pb.model.replace(friction=name).law(pb.parameters)))
    )
    bar = progress_meter(progress, total=n_runs, unit="run", desc="datasheet")
    done = [0]

    def tick() -> None:
        done[0] += 1
        bar.update(done[0])

    run_kw = {"settle_cycles": settle_cycles, "measure_cycles": measure_cycles}
    figures: dict[str, Any] = {}
    try:
        figures["no_load_velocity"] = _velocity_sweeps(
            pb, amp0, freq0, amplitude_fractions, frequency_fractions, run_kw, tick
        )
        figures["direction"] = _polar(pb, directions, run_kw, tick)
        curve = _force_curve(pb, "x", loads, settle_cycles, measure_cycles, tick)
        figures["force_velocity"] = curve
        if math.isfinite(curve["stall"]):
            working = working_fraction * curve["stall"]
            m = steady_motion(pb, axis_directions(pb, "x"), load=(-working, 0.0, 0.0), **run_kw)
            tick()
            figures["working_point"] = {
                "load_N": working,
                "fraction_of_stall": working_fraction,
                "velocity_m_s": float(m.velocity[0]),
                "output_power_W": float(working * m.velocity[0]),
                "conditions": _conditions(pb, external_load=[-working, 0.0, 0.0], **_cycles(m)),
            }
        if torque:
            figures["torque_speed"] = _force_curve(
                pb, "theta", loads, settle_cycles, measure_cycles, tick
            )
        a_th = threshold_amplitude(pb.parameters, freq0)
        figures["resolution"] = _resolution(pb, a_th, threshold_margins, run_kw, tick)
        if incremental_steps:
            figures["minimum_incremental_motion"] = _minimum_incremental_motion(
                pb, tuple(incremental_steps), incremental_repeats, sensor_noise, tick
            )
        figures["holding"] = _holding(pb, laws, tick)
        figures["amplifier"] = _amplifier(pb, directions)
    finally:
        bar.close()
    return Datasheet(problem=pb, figures=figures)


def _velocity_sweeps(pb, amp0, freq0, amp_fractions, freq_fractions, run_kw, tick) -> dict:
    out: dict[str, Any] = {"axes": {}}
    for axis, (index, vunit, _) in AXES.items():
        dirs = axis_directions(pb, axis)
        by_amp = []
        for fr in amp_fractions:
            by_amp.append(steady_motion(pb, dirs, amplitude=amp0 * fr, **run_kw))
            tick()
        by_freq = []
        for fr in freq_fractions:
            by_freq.append(steady_motion(pb, dirs, frequency=freq0 * fr, **run_kw))
            tick()
        nominal = by_amp[list(amp_fractions).index(1.0)] if 1.0 in amp_fractions else None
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
        entry["directions_deg"] = list(dirs)
        out["axes"][axis] = entry
    out["conditions"] = _conditions(
        pb,
        **run_kw,
        method="pose change over the measuring cycles divided by their duration",
        sweeps="amplitude (at the nominal frequency) and frequency (at the nominal amplitude) "
        "as listed; the no-load figures at the nominal drive",
    )
    return out


def _polar(pb, n_dirs, run_kw, tick) -> dict:
    angles = np.arange(n_dirs) * (360.0 / n_dirs)
    speed, heading, spin = [], [], []
    for a in angles:
        m = steady_motion(pb, axis_directions(pb, float(a)), **run_kw)
        tick()
        speed.append(float(math.hypot(m.velocity[0], m.velocity[1])))
        heading.append(float(math.degrees(math.atan2(m.velocity[1], m.velocity[0])) % 360.0))
        spin.append(float(m.velocity[2]))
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


def _resolution(pb, a_th, margins, run_kw, tick) -> dict:
    dirs = axis_directions(pb, "x")
    amps = [a_th * (1.0 + m) for m in margins]
    steps = []
    for a in amps:
        m = steady_motion(pb, dirs, amplitude=a, **run_kw)
        tick()
        steps.append(float(m.velocity[0] * m.period))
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


def _amplifier(pb, n_dirs) -> dict:
    base = nominal_drive(pb)
    peaks = []
    for a in np.arange(n_dirs) * (360.0 / n_dirs):
        drive = base.steered(axis_directions(pb, float(a)), base.amplitudes[0])
        peaks.append(element_voltage_peaks(pb, drive))
    rot = element_voltage_peaks(pb, base.steered(axis_directions(pb, "theta"), base.amplitudes[0]))
    peaks.append(rot)
    v = max(p["peak_element_voltage_V"] for p in peaks)
    rate = max(p["peak_voltage_rate_V_s"] for p in peaks)
    c0 = pb.parameters.element_capacitance
    return {
        "drive_amplitude_V": base.amplitudes[0],
        "peak_element_voltage_V": v,
        "peak_voltage_rate_V_s": rate,
        "element_capacitance_F": c0,
        "peak_element_current_A": max(p["peak_element_current_A"] for p in peaks),
        "element_reactive_power_VA": max(p["element_reactive_power_VA"] for p in peaks),
        "total_reactive_power_VA": max(p["total_reactive_power_VA"] for p in peaks),
        "capacitance": f"element capacitance C0 = {c0:.3g} F (parameters.element_capacitance): "
        "the charging current C0 dv/dt; reactive power V_rms C0 (dv/dt)_rms per element, and "
        "summed over every element; the motional current N v of the elements is not included",
        "method": "element voltages of the drive sampled 4096 times per period, over every "
        "steered direction of the polar figure and the rotation",
        "conditions": _conditions(pb),
    }


def _minimum_incremental_motion(pb, sizes, repeats, noise, tick) -> dict:
    """The smallest step the closed loop places repeatably, measured as vendors do: a
    series of ``repeats`` steps of one size along x, each a closed-loop move
    (:func:`frictionstage.control.move`) with a noisy sensor; the step is placed when
    every achieved step (the difference of consecutive final true poses) lies within
    :data:`STEP_TOLERANCE` of its size and every move settled."""
    import json

    from frictionstage.control import PositionSensor, Window, move

    series = []
    for size in sizes:
        finals = [0.0]
        settled = True
        for k in range(1, repeats + 1):
            sensor = PositionSensor(noise_rms=noise, seed=k)
            window = Window(x=size / 8.0, y=size / 8.0)
            ds = move(pb, (k * size, 0.0, 0.0), sensor=sensor, window=window, hold_cycles=10)
            tick()
            summary = ds.attrs["summary"]
            summary = json.loads(summary) if isinstance(summary, str) else summary
            settled = settled and bool(summary["settled"])
            finals.append(k * size + float(summary["final_error"]["x_m"]))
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
