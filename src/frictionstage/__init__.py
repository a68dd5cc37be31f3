"""frictionstage: model, simulate and control friction-drive positioning stages.

The reference system is the three-actuator X-Y-theta stage of the thesis "A High Precision
Three Degrees of Freedom Friction Drive Stage" (see :data:`THESIS_CITATION`).
"""

from frictionstage.drive import (
    DRIVES,
    DCDrive,
    DriveCoefficients,
    DriveSignal,
    EllipticalDrive,
    HarmonicCoefficients,
    HarmonicDrive,
    SampledDrive,
    directions_for_twist,
)
from frictionstage.engine.layout import EventKind, Mode, Status
from frictionstage.friction import (
    FRICTION_LAWS,
    FrictionLaw,
    LawKernels,
    register_friction_law,
)
from frictionstage.modeloptions import ModelOptions
from frictionstage.params import PRESETS, THESIS_CITATION, ParameterError, StageParameters
from frictionstage.problem import DEFAULT_RTOL, Problem, SolverOptions, load_problem
from frictionstage.simulate import (
    SimulationError,
    SimulationResult,
    energy_balance_of,
    simulate,
    simulate_result,
    solver_statistics_of,
    summary,
    to_mat,
    to_netcdf,
)
from frictionstage.stepping import Recorder, Snapshot, Stepper

__all__ = [
    "DEFAULT_RTOL",
    "DRIVES",
    "FRICTION_LAWS",
    "PRESETS",
    "THESIS_CITATION",
    "DCDrive",
    "DriveCoefficients",
    "DriveSignal",
    "EllipticalDrive",
    "EventKind",
    "FrictionLaw",
    "HarmonicCoefficients",
    "HarmonicDrive",
    "LawKernels",
    "Mode",
    "ModelOptions",
    "ParameterError",
    "Problem",
    "Recorder",
    "SampledDrive",
    "SimulationError",
    "SimulationResult",
    "Snapshot",
    "SolverOptions",
    "StageParameters",
    "Status",
    "Stepper",
    "directions_for_twist",
    "energy_balance_of",
    "load_problem",
    "register_friction_law",
    "simulate",
    "simulate_result",
    "solver_statistics_of",
    "summary",
    "to_mat",
    "to_netcdf",
]

__version__ = "0.2.0"


def __getattr__(name: str):
    # deprecated names, which warn when used (naming the line that reads them)
    if name == "SimulationOptions":
        import warnings

        from frictionstage.simulate import _SIMULATION_OPTIONS_DEPRECATED

        warnings.warn(_SIMULATION_OPTIONS_DEPRECATED, DeprecationWarning, stacklevel=2)
        return SolverOptions
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
