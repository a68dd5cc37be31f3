"""An FMI 2.0 co-simulation FMU of the stage, for Simulink, OpenModelica, Dymola and others.

:func:`export_fmu` writes a ``.fmu`` file around the stepping interface
(:class:`~frictionstage.stepping.Stepper`), packaged with `pythonfmu
<https://github.com/NTNU-IHB/PythonFMU>`_ (``pip install 'frictionstage[fmu]'``)::

    from frictionstage import Problem
    from frictionstage.fmu import export_fmu

    export_fmu(Problem.from_preset("thesis"), "stage.fmu")

or ``frictionstage export-fmu --out stage.fmu [--preset/--params/--set ...]``.

The FMU's variables (see :func:`fmu_variables`), for ``N`` actuators (fixed at export):

- inputs ``direction_deg_<j>`` [deg] and ``amplitude_V_<j>`` [V], ``j = 1..N``: each
  actuator's elliptical drive (thesis equations 80-82), held over a communication step,
  for a steerable drive (:data:`frictionstage.drive.STEERABLE`); any other drive (a
  plugin's, a sampled waveform, ...) runs as exported, and the FMU has no inputs;
- outputs ``x_m``, ``y_m``, ``theta_rad``, ``vx_m_s``, ``vy_m_s``, ``omega_rad_s`` and
  ``contact_force_<j>_N`` (the normal force of each tip on the stage);
- parameters: every :class:`~frictionstage.params.StageParameters` field under its name
  (``gap``, ``stage_mass``, ...; a list field as ``<name>_<k>``, e.g.
  ``actuator_angles_deg_1``), the drive's ``frequency`` [Hz], ``ellipse_ratio`` and
  ``phase_deg`` (one each, or ``<name>_<j>`` per actuator when the exported drive's values
  differ between actuators; steerable drives) and the solver's ``rtol``; their start values
  are the exported problem's.  The model options (friction law, kinematics, ...) are the
  exported problem's.  Plugins that the problem names by file are copied into the FMU's
  resources; plugins named as modules must be installed where the FMU runs.

The FMU holds Python code, not compiled code: its binary (pythonfmu's) runs the class in
``resources/frictionstage_slave.py`` in the Python interpreter of the process that loads the
binary, and that Python must have frictionstage and its dependencies importable (see
``docs/fmu.md`` for Simulink, OpenModelica and Dymola).  In a Python host (fmpy, ...) it is
the host's own interpreter.

The model logic is :class:`StageFmu`, which does not need pythonfmu; the slave class binds
its variables to pythonfmu's with :func:`attach`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import sys
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.drive import STEERABLE, EllipticalDrive
from frictionstage.params import ParameterError, StageParameters
from frictionstage.problem import Problem
from frictionstage.stepping import Stepper

__all__ = [
    "FmuError",
    "FmuVariable",
    "StageFmu",
    "attach",
    "default_experiment",
    "export_fmu",
    "fmu_variables",
    "is_fmu",
    "python_environment",
    "OUTPUT_NAMES",
]

#: Name of the slave module inside the FMU's resources (it must not shadow ``frictionstage``).
SLAVE_MODULE = "frictionstage_slave"
#: Name of the slave class; pythonfmu makes it the FMU's model name and model identifier.
SLAVE_CLASS = "FrictionStage"
#: The exported problem, in the FMU's resources.
PROBLEM_FILE = "problem.toml"
#: What exported the FMU (frictionstage version, format), in the FMU's resources.
MANIFEST_FILE = "frictionstage_fmu.json"
#: The drive schedule the FMU follows in its default experiment (when exported with one).
SCHEDULE_FILE = "schedule.toml"
#: Version of the FMU's layout of variables and resources.
FMU_FORMAT = 1

#: The pose and velocity outputs, in the order of :attr:`StageFmu.outputs`.
OUTPUT_NAMES = ("x_m", "y_m", "theta_rad", "vx_m_s", "vy_m_s", "omega_rad_s")
_OUTPUT_DOCS = {
    "x_m": ("stage position x", "m"),
    "y_m": ("stage position y", "m"),
    "theta_rad": ("stage rotation theta", "rad"),
    "vx_m_s": ("stage velocity vx", "m/s"),
    "vy_m_s": ("stage velocity vy", "m/s"),
    "omega_rad_s": ("stage angular velocity omega", "rad/s"),
}

#: The elliptical drive's settings that are FMU parameters: (variable, per-actuator
#: property of EllipticalDrive, EllipticalDrive argument, unit, description).
_DRIVE_PARAMETERS = (
    ("frequency", "frequencies", "frequency", "Hz", "drive frequency f"),
    (
        "ellipse_ratio",
        "ellipse_ratios",
        "ellipse_ratio",
        "1",
        "ellipse ratio a_r (horizontal/vertical)",
    ),
    ("phase_deg", "phases_deg", "phase_deg", "deg", "drive phase"),
)

#: Units of frictionstage (StageParameters metadata) in the Modelica unit syntax that
#: Dymola and OpenModelica read from a model description.
_FMI_UNITS = {
    "kg m^2": "kg.m2",
    "N m s": "N.m.s",
    "m/s^2": "m/s2",
    "1": "",
    "-": "",
}


class FmuError(RuntimeError):
    """A call the FMU cannot carry out (the message says which and why)."""


@dataclass(frozen=True)
class FmuVariable:
    """One variable of the FMU.

    Attributes
    ----------
    name : str
        The FMI name.
    causality : {"parameter", "input", "output", "local"}
        FMI causality (``"local"`` is the constant ``n_actuators``).
    start : float or int or None
        Start value (parameters, inputs and the constant; None for outputs).
    unit : str
        SI unit, in frictionstage's notation (``""`` for none).
    description : str
        What it is, with the thesis symbol and the unit.
    kind : {"real", "integer"}
        FMI type.
    """

    name: str
    causality: str
    start: float | int | None
    unit: str
    description: str
    kind: str = "real"

    @property
    def fmi_unit(self) -> str:
        """The unit in the Modelica syntax (``"kg.m2"``), ``""`` for none."""
        return _FMI_UNITS.get(self.unit, self.unit)


def _list_value(params: StageParameters, name: str) -> tuple[float, ...] | None:
    value = getattr(params, name)
    return tuple(value) if isinstance(value, tuple) else None


def fmu_variables(problem: Problem, schedule: Any = None) -> tuple[FmuVariable, ...]:
    """The FMU's variables for ``problem``, in value-reference order.

    Parameters
    ----------
    problem : Problem
        The exported problem (the drive's inputs only for a steerable drive).
    schedule : DriveSchedule, optional
        A schedule the FMU follows: adds the parameter ``follow_schedule`` (1: the
        schedule drives the stage and the drive inputs are not read; 0: the inputs do).

    Returns
    -------
    tuple of FmuVariable
        Inputs, outputs, parameters (their start values the problem's), then the constant
        ``n_actuators``.

    Raises
    ------
    ParameterError
        If ``problem`` is not a Problem.
    """
    drive = _checked(problem).drive
    steerable = drive.supports(STEERABLE)
    params = problem.parameters
    n = params.n_actuators
    out: list[FmuVariable] = []
    for j in range(n if steerable else 0):
        out.append(
            FmuVariable(
                f"direction_deg_{j + 1}",
                "input",
                float(drive.directions_deg[j]),
                "deg",
                f"drive direction theta_{j + 1} of actuator {j + 1} (equations 80-82) [deg]",
            )
        )
    for j in range(n if steerable else 0):
        out.append(
            FmuVariable(
                f"amplitude_V_{j + 1}",
                "input",
                float(drive.amplitudes[j]),
                "V",
                f"drive voltage amplitude A_{j + 1} of actuator {j + 1}, >= 0 [V]",
            )
        )
    for name in OUTPUT_NAMES:
        doc, unit = _OUTPUT_DOCS[name]
        out.append(FmuVariable(name, "output", None, unit, f"{doc} [{unit}]"))
    for j in range(n):
        out.append(
            FmuVariable(
                f"contact_force_{j + 1}_N",
                "output",
                None,
                "N",
                f"normal contact force of actuator {j + 1} on the stage [N]",
            )
        )
    for name, meta in StageParameters.describe().items():
        symbol = f" ({meta['symbol']})" if meta["symbol"] != "-" else ""
        doc = f"{meta['doc']}{symbol} [{meta['unit']}]"
        value = getattr(params, name)
        if value is None:
            continue  # per-actuator radii not set: actuator_radius holds for all
        if isinstance(value, tuple):
            item = "element" if name.startswith("element") else "actuator"
            for k, v in enumerate(value):
                out.append(
                    FmuVariable(
                        f"{name}_{k + 1}",
                        "parameter",
                        float(v),
                        meta["unit"],
                        f"{doc}, {item} {k + 1}",
                    )
                )
        else:
            out.append(FmuVariable(name, "parameter", float(value), meta["unit"], doc))
    for name, prop, _, unit, doc in _DRIVE_PARAMETERS if steerable else ():
        values = getattr(drive, prop)
        if len(set(values)) == 1:
            out.append(FmuVariable(name, "parameter", float(values[0]), unit, f"{doc} [{unit}]"))
        else:
            for j, v in enumerate(values):
                out.append(
                    FmuVariable(
                        f"{name}_{j + 1}",
                        "parameter",
                        float(v),
                        unit,
                        f"{doc} of actuator {j + 1} [{unit}]",
                    )
                )
    out.append(
        FmuVariable(
            "rtol",
            "parameter",
            float(problem.solver.rtol),
            "1",
            "relative tolerance of the integrator (absolute tolerances scale with it) [1]",
        )
    )
    if schedule is not None:
        out.append(
            FmuVariable(
                "follow_schedule",
                "parameter",
                1,
                "",
                "1: the exported drive schedule drives the stage (its segments from the start "
                "time; the last one goes on) and the drive inputs are not read; 0: the inputs "
                "do",
                kind="integer",
            )
        )
    out.append(
        FmuVariable(
            "n_actuators",
            "local",
            n,
            "",
            "number of actuators N (fixed at export: one input pair and force output each)",
            kind="integer",
        )
    )
    return tuple(out)


def _checked(problem: Problem) -> Problem:
    if not isinstance(problem, Problem):
        raise ParameterError(f"problem: expected a Problem, got {type(problem).__name__}")
    return problem


class StageFmu:
    """The FMU's model: its variables' values, initialization and ``doStep``, on a Stepper.

    It follows the FMI 2.0 co-simulation life cycle: set parameters and inputs, call
    :meth:`setup_experiment` (the start time) and :meth:`exit_initialization_mode` (which
    builds the :class:`~frictionstage.problem.Problem` from the parameters and a
    :class:`~frictionstage.stepping.Stepper` on it), then :meth:`do_step` for each
    communication step.  It needs neither pythonfmu nor an FMU, so it is tested directly.

    Parameters
    ----------
    problem : Problem
        The exported problem: the model options, and the start values of the parameters
        and inputs.
    log : callable, optional
        ``log(message)`` for warnings (the slave passes them to the FMU's logger).
    schedule : DriveSchedule, optional
        A drive schedule (:mod:`frictionstage.schedule`) the FMU follows while its parameter
        ``follow_schedule`` is 1: each segment's drive from the start time on, changed at
        the segments' boundaries inside the communication steps; after the last segment its
        drive goes on.  The default experiment then lasts the schedule.

    Notes
    -----
    The inputs are held over a communication step and applied with
    :meth:`~frictionstage.stepping.Stepper.set_elliptical`, which restarts the integrator
    only when they change; the integrator's own steps run on across communication points,
    so with constant inputs the outputs at the communication points are those of one
    :func:`frictionstage.simulate` run (to rounding) whatever the step sizes.
    """

    def __init__(
        self,
        problem: Problem,
        *,
        log: Callable[[str], None] | None = None,
        schedule: Any = None,
    ) -> None:
        _checked(problem)
        if schedule is not None:
            from frictionstage.schedule import DriveSchedule

            if not isinstance(schedule, DriveSchedule):
                raise ParameterError(
                    f"schedule: expected a DriveSchedule, got {type(schedule).__name__}"
                )
            schedule.plan(problem)  # a segment the problem's drive does not take: named
        self.problem = problem
        self.schedule = schedule
        #: The schedule's segments as (start [s], drive), once initialized and following it.
        self._segments: list[tuple[float, Any]] = []
        self.variables = fmu_variables(problem, schedule)
        self.n_actuators = problem.n_actuators
        #: Whether the drive's directions and amplitudes are inputs (a steerable drive).
        self.steerable = problem.drive.supports(STEERABLE)  # type: ignore[union-attr]
        self._log = log or (lambda message: None)
        self._by_name = {v.name: v for v in self.variables}
        self._values: dict[str, float] = {
            v.name: float(v.start) for v in self.variables if v.causality == "parameter"
        }
        n = self.n_actuators
        n_in = n if self.steerable else 0
        self._directions = np.array(
            [self._by_name[f"direction_deg_{j + 1}"].start for j in range(n_in)], dtype=float
        )
        self._amplitudes = np.array(
            [self._by_name[f"amplitude_V_{j + 1}"].start for j in range(n_in)], dtype=float
        )
        self._outputs = np.zeros(len(OUTPUT_NAMES) + n)
        self._output_index = {name: k for k, name in enumerate(self.output_names)}
        self._start_time = 0.0
        self._broken: str | None = None
        # the inputs the plant runs with (set_elliptical costs tens of microseconds even
        # when nothing changes)
        self._applied = (self._directions.copy(), self._amplitudes.copy())
        self.stepper: Stepper | None = None

    # ------------------------------------------------------------------ variables
    @property
    def output_names(self) -> tuple[str, ...]:
        """The outputs, in the order of :attr:`outputs`."""
        return OUTPUT_NAMES + tuple(f"contact_force_{j + 1}_N" for j in range(self.n_actuators))

    @property
    def outputs(self) -> np.ndarray:
        """The outputs at the current communication point (a copy), in the order of
        :attr:`output_names`."""
        return self._outputs.copy()

    @property
    def initialized(self) -> bool:
        """Whether :meth:`exit_initialization_mode` has built the plant."""
        return self.stepper is not None

    def get(self, name: str) -> float | int:
        """The value of the variable ``name``."""
        if name in self._output_index:
            return float(self._outputs[self._output_index[name]])
        if name in self._values:
            return self._values[name]
        kind, j = self._input(name)
        if kind == "direction":
            return float(self._directions[j])
        if kind == "amplitude":
            return float(self._amplitudes[j])
        if name == "n_actuators":
            return self.n_actuators
        raise FmuError(f"{name}: not a variable of this FMU")

    def set(self, name: str, value: float) -> None:
        """Set the parameter or input ``name``.

        Parameters are fixed: after initialization a change is refused with a warning (it
        would need a new plant; reset the FMU instead).
        """
        value = float(value)
        kind, j = self._input(name)
        if kind == "direction":
            self._directions[j] = value
            return
        if kind == "amplitude":
            self._amplitudes[j] = value
            return
        if name in self._values:
            if self.initialized and value != self._values[name]:
                self._log(
                    f"{name}: a parameter is fixed after initialization; the change to "
                    f"{value!r} is ignored (reset the FMU to change it)"
                )
                return
            self._values[name] = value
            return
        raise FmuError(f"{name}: not a parameter or input of this FMU")

    def getter(self, name: str) -> Callable[[], float | int]:
        """A function returning the value of ``name`` (what :meth:`get` returns, without
        looking the name up on every call: a master reads the outputs every step)."""
        if name in self._output_index:
            outputs, k = self._outputs, self._output_index[name]
            return lambda: float(outputs[k])
        kind, j = self._input(name)
        if kind:
            values = self._directions if kind == "direction" else self._amplitudes
            return lambda: float(values[j])
        self.get(name)  # names an unknown variable
        return lambda: self.get(name)

    def _input(self, name: str) -> tuple[str, int]:
        for prefix, kind in (("direction_deg_", "direction"), ("amplitude_V_", "amplitude")):
            if name.startswith(prefix):
                try:
                    j = int(name[len(prefix) :]) - 1
                except ValueError:
                    break
                if 0 <= j < self._directions.size:
                    return kind, j
        return "", -1

    # ------------------------------------------------------------------ life cycle
    def problem_from_values(self) -> Problem:
        """The problem the parameters and inputs describe (validated).

        Raises
        ------
        ParameterError
            Naming the parameter, for a bad value.
        """
        base = self.problem
        values = self._values
        changes: dict[str, Any] = {}
        for name in StageParameters.field_names():
            if name in values:
                changes[name] = values[name]
                continue
            current = _list_value(base.parameters, name)
            if current is not None:
                changes[name] = tuple(values[f"{name}_{k + 1}"] for k in range(len(current)))
        params = base.parameters.replace(**changes)
        solver = base.solver.replace(rtol=values["rtol"])
        if not self.steerable:
            return base.replace(parameters=params, solver=solver)
        drive_args: dict[str, Any] = {}
        n = self.n_actuators
        for name, _, argument, _, _ in _DRIVE_PARAMETERS:
            if name in values:
                drive_args[argument] = values[name]
            else:
                drive_args[argument] = tuple(values[f"{name}_{j + 1}"] for j in range(n))
        drive = EllipticalDrive(
            tuple(self._directions.tolist()),
            amplitude=tuple(self._amplitudes.tolist()),
            **drive_args,
        )
        return base.replace(parameters=params, drive=drive, solver=solver)

    def setup_experiment(self, start_time: float = 0.0) -> None:
        """Record the start time [s] (the drive's phase is taken at absolute time)."""
        start_time = float(start_time)
        if not math.isfinite(start_time):
            raise FmuError(f"start time: must be finite, got {start_time}")
        self._start_time = start_time

    def exit_initialization_mode(self) -> None:
        """Build the problem from the parameters and the plant from the problem (the first
        use of a model configuration in a process compiles the core, about 20 s, unless it
        is cached on disk)."""
        problem = self.problem_from_values()
        self._segments = []
        if self.schedule is not None and int(self._values["follow_schedule"]) != 0:
            start = self._start_time
            for duration, drive in self.schedule.plan(problem):
                self._segments.append((start, drive))
                start += duration
            problem = problem.replace(drive=self._segments[0][1])
        self.stepper = Stepper(problem, t0=self._start_time)
        self._applied = (self._directions.copy(), self._amplitudes.copy())
        self._update_outputs()

    def do_step(self, current_time: float, step_size: float) -> None:
        """Advance from ``current_time`` by ``step_size`` [s] with the current inputs.

        Raises
        ------
        FmuError
            Before initialization, or if ``current_time`` is not where the last step ended
            (to rounding), or for a negative or non-finite step.
        ParameterError
            For a bad input (a negative or non-finite amplitude, a non-finite direction).
        SimulationError
            If the integration fails (the message says where and why).
        """
        stepper = self.stepper
        if stepper is None:
            raise FmuError("doStep before the end of initialization (exitInitializationMode)")
        if self._broken is not None:
            raise FmuError(f"an earlier step failed ({self._broken}); restore a saved FMU state")
        current_time = float(current_time)
        step_size = float(step_size)
        if not (math.isfinite(current_time) and math.isfinite(step_size)) or step_size < 0:
            raise FmuError(
                f"doStep({current_time!r}, {step_size!r}): the step size must be finite and >= 0"
            )
        # The master's clock and ours may part by rounding (it may compute t0 + k h where we
        # add steps), never by more: a jump back needs a saved FMU state.
        now = stepper.time
        if abs(current_time - now) > 1e-12 * abs(now) + 1e-9 * step_size:
            raise FmuError(
                f"doStep at t = {current_time!r} s, but the FMU is at t = {now!r} s: a step "
                "must start where the last one ended (restore a saved FMU state to go back)"
            )
        t_end = current_time + step_size
        if self._segments:  # the schedule drives: its boundaries inside this step
            try:
                for start, drive in self._segments[1:]:
                    if stepper.time < start <= t_end:
                        stepper.advance_to(start)
                        stepper.set_drive(drive)
            except Exception as exc:
                self._broken = str(exc)
                raise
        applied_directions, applied_amplitudes = self._applied
        if (
            self.steerable
            and not self._segments
            and not (
                np.array_equal(self._directions, applied_directions)
                and np.array_equal(self._amplitudes, applied_amplitudes)
            )
        ):
            stepper.set_elliptical(self._directions, self._amplitudes)
            applied_directions[...] = self._directions
            applied_amplitudes[...] = self._amplitudes
        if t_end > stepper.time:
            try:
                stepper.advance_to(t_end)
            except Exception as exc:
                # the integrator may have run past the last communication point
                self._broken = str(exc)
                raise
        self._update_outputs()

    def _update_outputs(self) -> None:
        stepper = self.stepper
        out = self._outputs
        out[0:3] = stepper.pose
        out[3:6] = stepper.velocity
        out[6:] = stepper.contact_forces

    # ------------------------------------------------------------------ FMU state
    def get_state(self) -> dict[str, Any]:
        """Everything needed to come back here (FMI ``fmi2GetFMUstate``), in memory."""
        return {
            "values": dict(self._values),
            "directions": self._directions.copy(),
            "amplitudes": self._amplitudes.copy(),
            "outputs": self._outputs.copy(),
            "start_time": self._start_time,
            "stepper": None if self.stepper is None else self.stepper.snapshot(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Return to a :meth:`get_state` of this FMU (FMI ``fmi2SetFMUstate``)."""
        self._values = dict(state["values"])
        self._directions[...] = state["directions"]
        self._amplitudes[...] = state["amplitudes"]
        self._outputs[...] = state["outputs"]
        self._start_time = state["start_time"]
        self._broken = None
        snapshot = state["stepper"]
        if snapshot is None:
            self.stepper = None
            return
        if self.stepper is None:
            self.stepper = Stepper(self.problem_from_values(), t0=self._start_time)
        self.stepper.restore(snapshot)
        if not self.steerable:
            return
        drive = self.stepper.drive  # the drive of the snapshot: what the inputs were
        self._applied = (
            np.array(drive.directions_deg, dtype=float),
            np.array(drive.amplitudes, dtype=float),
        )


# ---------------------------------------------------------------------- the pythonfmu side
def attach(slave: Any) -> _SlaveBinding:
    """Bind a pythonfmu slave (the class in the FMU's resources) to a :class:`StageFmu`
    made from the problem in its resources, registering the FMU's variables on it.

    Returns the binding, whose methods the slave's FMI methods call.
    """
    return _SlaveBinding(slave)


class _SlaveBinding:
    """The pythonfmu slave's FMI calls, forwarded to a :class:`StageFmu`; a failure is
    logged as an FMI error with its one-line reason and reported as a failed call."""

    def __init__(self, slave: Any) -> None:
        from pythonfmu import Fmi2Causality, Fmi2Variability, Integer, Real
        from pythonfmu.default_experiment import DefaultExperiment
        from pythonfmu.enums import Fmi2Status

        self._slave = slave
        self._status = Fmi2Status
        self._failure: str | None = None
        resources = Path(slave.resources)
        _finalize_python_at_exit(resources)
        self._check_manifest(resources / MANIFEST_FILE)
        problem = Problem.from_toml(resources / PROBLEM_FILE)
        schedule = None
        if (resources / SCHEDULE_FILE).is_file():
            from frictionstage.schedule import load_schedule

            schedule = load_schedule(resources / SCHEDULE_FILE)
        self.model = StageFmu(problem, log=self._warn, schedule=schedule)
        model = self.model
        inputs = (
            "elliptical drive inputs per actuator"
            if model.steerable
            else f"its {problem.drive.kind} drive as exported"
        )
        slave.description = (
            f"frictionstage friction-drive stage, {model.n_actuators} actuators: {inputs}, "
            "stage pose, velocity and contact forces out"
        )
        slave.author = "frictionstage"
        slave.version = _version()
        start, stop, step = default_experiment(problem, schedule)
        slave.default_experiment = DefaultExperiment(
            start_time=start, stop_time=stop, step_size=step
        )
        causality = {
            "parameter": Fmi2Causality.parameter,
            "input": Fmi2Causality.input,
            "output": Fmi2Causality.output,
            "local": Fmi2Causality.local,
        }
        variability = {
            "parameter": Fmi2Variability.fixed,
            "input": Fmi2Variability.continuous,
            "output": Fmi2Variability.continuous,
            "local": Fmi2Variability.constant,
        }
        self._units: dict[str, str] = {}
        for var in model.variables:
            getter = model.getter(var.name)
            setter = _setter(model, var.name) if var.causality in ("parameter", "input") else None
            cls = Integer if var.kind == "integer" else Real
            slave.register_variable(
                cls(
                    var.name,
                    causality=causality[var.causality],
                    variability=variability[var.causality],
                    description=var.description,
                    getter=getter,
                    setter=setter,
                ),
                nested=False,
            )
            if var.fmi_unit and var.kind == "real":
                self._units[var.name] = var.fmi_unit

    # ----------------------------------------------------------------- FMI calls
    # No exception may leave these: pythonfmu 0.7.0 answers one with fmi2Fatal and frees
    # the Python object, and the host crashes when it frees the instance afterwards.  A
    # failure is logged as an FMI error instead; one before the first step fails every
    # step (fmi2Discard) with its reason.
    def setup_experiment(self, start_time: float) -> None:
        self._guard("setupExperiment", self.model.setup_experiment, start_time)

    def exit_initialization_mode(self) -> None:
        self._guard("exitInitializationMode", self.model.exit_initialization_mode)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._failure is not None:
            self._slave.log(f"doStep: {self._failure}", self._status.error)
            return False
        try:
            self.model.do_step(current_time, step_size)
        except Exception as exc:
            self._slave.log(f"doStep: {exc}", self._status.error)
            return False
        return True

    def get_state(self) -> Any:
        return self.model.get_state()

    def set_state(self, state: Any) -> None:
        self._guard("setFMUstate", self.model.set_state, state)

    def to_xml(self, root: Any) -> Any:
        """Complete the model description pythonfmu wrote: initial unknowns and units."""
        from xml.etree.ElementTree import Element, SubElement

        # FMI 2.0 lists the outputs computed at initialization as initial unknowns too;
        # pythonfmu leaves them out.
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs") if structure is not None else None
        if outputs is not None and structure.find("InitialUnknowns") is None:
            initial = Element("InitialUnknowns")
            for unknown in outputs.findall("Unknown"):
                SubElement(initial, "Unknown", {"index": unknown.get("index")})
            structure.insert(list(structure).index(outputs) + 1, initial)
        if not self._units:
            return root
        units = Element("UnitDefinitions")
        for name in sorted(set(self._units.values())):
            SubElement(units, "Unit", {"name": name})
        # the schema's order: CoSimulation, UnitDefinitions, ..., ModelVariables
        after = [k for k, child in enumerate(root) if child.tag == "CoSimulation"]
        root.insert(after[0] + 1 if after else 0, units)
        for sv in root.iter("ScalarVariable"):
            unit = self._units.get(sv.get("name"))
            real = sv.find("Real")
            if unit and real is not None:
                real.set("unit", unit)
        return root

    # ----------------------------------------------------------------- helpers
    def _guard(self, call: str, fn: Callable[..., None], *args: Any) -> None:
        """Run ``fn``; a failure is logged and remembered, never raised (see above)."""
        try:
            fn(*args)
        except Exception as exc:
            self._failure = f"{call} failed: {exc}"
            self._slave.log(self._failure, self._status.error)

    def _warn(self, message: str) -> None:
        self._slave.log(message, self._status.warning)

    def _check_manifest(self, path: Path) -> None:
        try:
            manifest = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return  # the problem file is what matters; its loader names what is wrong
        fmt = manifest.get("format")
        if fmt != FMU_FORMAT:
            raise FmuError(
                f"this FMU has layout {fmt!r}, frictionstage {_version()} runs layout "
                f"{FMU_FORMAT}: export it again with this version"
            )
        exported = manifest.get("frictionstage_version")
        if exported != _version():
            self._warn(
                f"exported with frictionstage {exported}, running with {_version()}: "
                "results may differ"
            )


#: The FMU binaries whose Python shutdown is registered to run at exit (kept loaded).
_EXIT_HOOKS: dict[str, Any] = {}


def _finalize_python_at_exit(resources: Path) -> None:
    """In a host that is not Python, shut down the FMU's Python when the host exits, before
    the shared libraries are unloaded.

    pythonfmu's Linux binary starts Python itself in such a host and shuts it down from its
    own library destructor, which runs while the process's libraries are being unloaded;
    with SciPy's Fortran runtime loaded (numba imports it) the process then aborts at exit
    ("free(): corrupted unsorted chunks") after all results were delivered.  Registering the
    binary's ``finalizePythonInterpreter`` as an exit handler (``__cxa_atexit``) shuts
    Python down first.  It does nothing unless every instance was freed, and nothing in a
    Python host (fmpy), whose interpreter is its own.
    """
    if not sys.platform.startswith("linux") or getattr(sys, "orig_argv", None):
        return  # a Python process: its interpreter is not the FMU's to shut down
    binary = resources.parent / "binaries" / "linux64" / f"{SLAVE_CLASS}.so"
    key = str(binary)
    if key in _EXIT_HOOKS:
        return
    import ctypes

    try:
        # RTLD_NOLOAD: only the copy the host loaded; the handle keeps it loaded until exit
        library = ctypes.CDLL(key, mode=os.RTLD_NOLOAD)
        finalize = ctypes.cast(library.finalizePythonInterpreter, ctypes.c_void_p)
        libc = ctypes.CDLL(None)
        register = libc.__cxa_atexit
        register.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
        register.restype = ctypes.c_int
        if register(finalize, None, None) == 0:
            _EXIT_HOOKS[key] = library
    except (OSError, AttributeError):
        return  # not pythonfmu's binary, or not glibc: leave the shutdown as it is


def python_environment() -> dict[str, str]:
    """Environment variables with which a host that is not Python (Simulink, OpenModelica,
    Dymola) runs the FMU in this Python interpreter, with this frictionstage.

    Returns
    -------
    dict
        ``PYTHONHOME`` (this interpreter's installation), ``PYTHONPATH`` (its
        site-packages, and the folder that holds frictionstage when that is elsewhere, as
        in an editable install or a source checkout), and on Linux ``LD_PRELOAD`` (its
        shared ``libpython``, which pythonfmu's Linux binary needs but does not link; absent
        when this Python is statically linked), on Windows ``PATH`` (the folder of
        ``python3.dll``, prepended).  Set them for the host's process, e.g. in the shell
        that starts it.
    """
    import site
    import sysconfig

    import frictionstage

    paths = [p for p in site.getsitepackages() if Path(p).is_dir()]
    package_root = str(Path(frictionstage.__file__).resolve().parent.parent)
    if package_root not in paths:
        paths.append(package_root)
    env = {"PYTHONHOME": sys.base_prefix, "PYTHONPATH": os.pathsep.join(paths)}
    if sys.platform.startswith("linux"):
        libdir = sysconfig.get_config_var("LIBDIR")
        soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
        if sysconfig.get_config_var("Py_ENABLE_SHARED") and libdir and soname:
            library = Path(libdir) / soname
            if library.is_file():
                env["LD_PRELOAD"] = str(library)
    elif sys.platform == "win32":
        env["PATH"] = os.pathsep.join([sys.base_prefix, os.environ.get("PATH", "")])
    return env


def _setter(model: StageFmu, name: str) -> Callable[[float], None]:
    return lambda value: model.set(name, value)


def _version() -> str:
    from frictionstage import __version__

    return __version__


# ---------------------------------------------------------------------- export
_SLAVE_SCRIPT = '''\
"""The frictionstage stage as an FMI 2.0 co-simulation FMU (written by
frictionstage.fmu.export_fmu; the exported problem is problem.toml beside this file).

This runs in the Python interpreter of the process that loads the FMU's binary; that Python
needs frictionstage and its dependencies importable (see frictionstage's docs/fmu.md).
"""

from pythonfmu import Fmi2Slave

try:
    from frictionstage.fmu import attach
except ImportError as exc:
    import sys

    raise ImportError(
        "this FMU needs the frictionstage package in the Python that runs it "
        f"(Python {{sys.version.split()[0]}}, prefix {{sys.prefix}}, path {{sys.path}}): "
        "install frictionstage there (pip install 'frictionstage[fmu]'), or put the folder "
        "that holds it and its dependencies on PYTHONPATH"
    ) from exc


class {cls}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._binding = attach(self)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._binding.setup_experiment(start_time)

    def exit_initialization_mode(self):
        self._binding.exit_initialization_mode()

    def do_step(self, current_time, step_size):
        return self._binding.do_step(current_time, step_size)

    def to_xml(self, model_options=None):
        return self._binding.to_xml(super().to_xml(model_options or {{}}))

    def _get_fmu_state(self):
        return self._binding.get_state()

    def _set_fmu_state(self, state):
        self._binding.set_state(state)
'''


def is_fmu(path: str | Path) -> bool:
    """Whether ``path`` is a file that looks like an FMU (a zip archive with a
    ``modelDescription.xml``)."""
    path = Path(path)
    if not path.is_file():
        return False
    try:
        with zipfile.ZipFile(path) as archive:
            return "modelDescription.xml" in archive.namelist()
    except (zipfile.BadZipFile, OSError):
        return False


def default_experiment(problem: Problem, schedule: Any = None) -> tuple[float, float, float]:
    """The FMU's default experiment ``(start [s], stop [s], step [s])``: ten drive periods,
    or the whole schedule, in steps of a tenth of a period."""
    period = problem.period
    stop = 10 * period if schedule is None else schedule.duration(problem)
    return 0.0, float(stop), period / 10


def export_fmu(
    problem: Problem, path: str | Path, *, overwrite: bool = False, schedule: Any = None
) -> Path:
    """Write an FMI 2.0 co-simulation FMU of ``problem`` to ``path``.

    Parameters
    ----------
    problem : Problem
        The stage, an elliptical drive (its directions and amplitudes become the inputs'
        start values), the model and solver options.  The number of actuators is fixed in
        the FMU; the stage parameters, the drive's frequency, ellipse ratio and phase and the
        tolerance are FMU parameters with the problem's values as start values.
    path : str or Path
        The FMU file to write, ending in ``.fmu``.  It appears only when complete (written
        under a temporary name beside it, then renamed).  An existing FMU there is
        replaced; any other existing file only with ``overwrite``.
    overwrite : bool
        Replace an existing file that is not an FMU.
    schedule : DriveSchedule, optional
        A drive schedule the FMU follows in its default experiment (see :class:`StageFmu`;
        the parameter ``follow_schedule`` set to 0 hands the drive to the inputs).

    Returns
    -------
    Path
        The FMU written.

    Raises
    ------
    ParameterError
        For a path that does not end in ``.fmu``, is a folder, or is a file other than an
        FMU (without ``overwrite``).
    ImportError
        If pythonfmu is not installed (``pip install 'frictionstage[fmu]'``).
    """
    _checked(problem)
    if schedule is not None:
        StageFmu(problem, schedule=schedule)  # a schedule the FMU cannot run: named now
    target = Path(path)
    if target.suffix.lower() != ".fmu":
        raise ParameterError(f"--out {str(target)!r}: an FMU's file name ends in .fmu")
    if target.is_dir():
        raise ParameterError(f"--out {str(target)!r}: is a folder; give the FMU's file name")
    if target.exists() and not overwrite and not is_fmu(target):
        raise ParameterError(
            f"--out {str(target)!r}: exists and is not an FMU; refusing to replace it "
            "(use --overwrite / overwrite=True)"
        )
    try:
        from pythonfmu.builder import FmuBuilder
    except ImportError:
        raise ImportError(
            "exporting an FMU needs pythonfmu: pip install 'frictionstage[fmu]'"
        ) from None
    parent = target.parent if str(target.parent) else Path(".")
    label = f"--out {str(target)!r}"
    blocked = next((a for a in (parent, *parent.parents) if a.exists() and not a.is_dir()), None)
    if blocked is not None:
        raise ParameterError(f"{label}: {str(blocked)!r} is not a folder")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=parent))
    except OSError as exc:
        raise ParameterError(f"{label}: cannot write there ({exc.strerror})") from None
    try:
        source = work / "source"
        source.mkdir()
        script = source / f"{SLAVE_MODULE}.py"
        script.write_text(_SLAVE_SCRIPT.format(cls=SLAVE_CLASS), encoding="utf-8")
        bundled = _bundle_plugins(problem, source)
        problem.replace(plugins=()).to_toml(source / PROBLEM_FILE)
        if problem.plugins:
            _name_plugins(source / PROBLEM_FILE, bundled)
        manifest = {
            "tool": "frictionstage",
            "frictionstage_version": _version(),
            "format": FMU_FORMAT,
            "n_actuators": problem.n_actuators,
        }
        (source / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2) + "\n", "utf-8")
        if schedule is not None:
            import tomli_w

            text = tomli_w.dumps({"schedule": schedule.to_list()})
            (source / SCHEDULE_FILE).write_text(text, encoding="utf-8")
        built = work / target.name
        with _builder_isolated():
            FmuBuilder.build_FMU(
                script,
                dest=built,
                project_files=[
                    source / PROBLEM_FILE,
                    source / MANIFEST_FILE,
                    *([source / SCHEDULE_FILE] if schedule is not None else []),
                    *([source / PLUGIN_FOLDER] if (source / PLUGIN_FOLDER).is_dir() else []),
                    # a sampled drive's samples, beside the problem file that names them
                    *[f for f in source.glob("*.csv")],
                ],
                canGetAndSetFMUstate=True,
            )
        if not is_fmu(built):  # pragma: no cover - pythonfmu's own failure
            raise FmuError(f"pythonfmu did not write an FMU at {built}")
        os.replace(built, target)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return target


#: Folder of the bundled plugin files in the FMU's resources.
PLUGIN_FOLDER = "plugins"


def _bundle_plugins(problem: Problem, source: Path) -> list[str]:
    """Copy the problem's plugin files into ``source/plugins``; returns the plugins as the
    FMU's problem file names them (files relative to it, modules by name)."""
    out = []
    for spec in problem.plugins:
        path = Path(spec)
        if path.is_absolute():
            folder = source / PLUGIN_FOLDER
            folder.mkdir(exist_ok=True)
            if path.name == "__init__.py":
                shutil.copytree(path.parent, folder / path.parent.name)
                out.append(f"{PLUGIN_FOLDER}/{path.parent.name}/__init__.py")
            else:
                shutil.copy2(path, folder / path.name)
                out.append(f"{PLUGIN_FOLDER}/{path.name}")
        else:
            out.append(spec)
    return out


def _name_plugins(path: Path, plugins: list[str]) -> None:
    """Put ``plugins = [...]`` at the top of a problem file."""
    import tomli_w

    line = tomli_w.dumps({"plugins": plugins})
    path.write_text(line + path.read_text(encoding="utf-8"), encoding="utf-8")


@contextlib.contextmanager
def _builder_isolated():
    """pythonfmu's builder imports the slave script by name and puts its folder on
    ``sys.path`` for good; undo both so the exporting process is left as it was."""
    saved_path = list(sys.path)
    had_module = SLAVE_MODULE in sys.modules
    try:
        yield
    finally:
        sys.path[:] = saved_path
        if not had_module:
            sys.modules.pop(SLAVE_MODULE, None)
