"""The FMU's variables and what every part of the FMU shares: the names of its files, its
format, its units and :func:`fmu_variables` (the inputs, outputs and parameters of an
exported problem).  :mod:`frictionstage.fmu` re-exports every name here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from frictionstage.drive import STEERABLE, DriveSignal
from frictionstage.params import ParameterError, StageParameters
from frictionstage.problem import Problem
from frictionstage.quantities import POSE_NAMES, POSE_QUANTITIES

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
OUTPUT_NAMES = POSE_NAMES
_OUTPUT_DOCS = {q.name: (q.long_name, q.unit) for q in POSE_QUANTITIES}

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

__all__ = [
    "FmuError",
    "FmuVariable",
    "fmu_variables",
    "default_experiment",
    "OUTPUT_NAMES",
    "SLAVE_MODULE",
    "SLAVE_CLASS",
    "PROBLEM_FILE",
    "MANIFEST_FILE",
    "SCHEDULE_FILE",
    "FMU_FORMAT",
]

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
    if steerable:
        out += _drive_inputs(drive, n)
    out += _output_variables(n)
    out += _stage_parameters(params)
    if steerable:
        out += _drive_parameters(drive)
    out += _run_variables(problem, schedule, n)
    return tuple(out)


def _drive_inputs(drive: DriveSignal, n: int) -> list[FmuVariable]:
    """The inputs of a steerable drive: the ``n`` directions [deg], then the ``n``
    amplitudes [V], their start values the drive's."""
    out: list[FmuVariable] = []
    for j in range(n):
        out.append(
            FmuVariable(
                f"direction_deg_{j + 1}",
                "input",
                float(drive.directions_deg[j]),
                "deg",
                f"drive direction theta_{j + 1} of actuator {j + 1} (equations 80-82) [deg]",
            )
        )
    for j in range(n):
        out.append(
            FmuVariable(
                f"amplitude_V_{j + 1}",
                "input",
                float(drive.amplitudes[j]),
                "V",
                f"drive voltage amplitude A_{j + 1} of actuator {j + 1}, >= 0 [V]",
            )
        )
    return out


def _output_variables(n: int) -> list[FmuVariable]:
    """The outputs: the pose and velocities, then the ``n`` normal contact forces [N]."""
    out: list[FmuVariable] = []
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
    return out


def _stage_parameters(params: StageParameters) -> list[FmuVariable]:
    """A parameter for every field of ``params`` (one per element or actuator for a
    per-item field), its start value the field's."""
    out: list[FmuVariable] = []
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
    return out


def _drive_parameters(drive: DriveSignal) -> list[FmuVariable]:
    """The steerable drive's settings of :data:`_DRIVE_PARAMETERS` as parameters: one if
    every actuator has the same value, else one per actuator."""
    out: list[FmuVariable] = []
    for name, prop, _, unit, doc in _DRIVE_PARAMETERS:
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
    return out


def _run_variables(problem: Problem, schedule: Any, n: int) -> list[FmuVariable]:
    """The last variables: the parameter ``rtol``, ``follow_schedule`` (with a schedule)
    and the constant ``n_actuators``."""
    out = [
        FmuVariable(
            "rtol",
            "parameter",
            float(problem.solver.rtol),
            "1",
            "relative tolerance of the integrator (absolute tolerances scale with it) [1]",
        )
    ]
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
    return out


def _checked(problem: Problem) -> Problem:
    if not isinstance(problem, Problem):
        raise ParameterError(f"problem: expected a Problem, got {type(problem).__name__}")
    return problem


def default_experiment(problem: Problem, schedule: Any = None) -> tuple[float, float, float]:
    """The FMU's default experiment ``(start [s], stop [s], step [s])``: ten drive periods,
    or the whole schedule, in steps of a tenth of a period."""
    period = problem.period
    stop = 10 * period if schedule is None else schedule.duration(problem)
    return 0.0, float(stop), period / 10
