"""The model inside the FMU: :class:`StageFmu` (a stepper behind the FMI calls: inputs,
outputs, parameters, steps, states) and its binding to pythonfmu's slave (:func:`attach`).
:mod:`frictionstage.fmu` re-exports every name here.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.drive import STEERABLE, EllipticalDrive
from frictionstage.fmuvariables import (
    _DRIVE_PARAMETERS,
    FMU_FORMAT,
    MANIFEST_FILE,
    OUTPUT_NAMES,
    PROBLEM_FILE,
    SCHEDULE_FILE,
    SLAVE_CLASS,
    FmuError,
    _checked,
    _list_value,
    default_experiment,
    fmu_variables,
)
from frictionstage.params import ParameterError, StageParameters
from frictionstage.problem import Problem
from frictionstage.stepping import Stepper

__all__ = ["StageFmu", "attach", "python_environment"]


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
