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

The parts: :mod:`frictionstage.fmuvariables` (the variables and the files' names),
:mod:`frictionstage.fmumodel` (the model and its pythonfmu binding) and
:mod:`frictionstage.fmuexport` (writing the file); this module re-exports them.
"""

from __future__ import annotations

from frictionstage.fmuexport import PLUGIN_FOLDER, export_fmu, is_fmu
from frictionstage.fmumodel import StageFmu, attach, python_environment
from frictionstage.fmuvariables import (
    FMU_FORMAT,
    MANIFEST_FILE,
    OUTPUT_NAMES,
    PROBLEM_FILE,
    SCHEDULE_FILE,
    SLAVE_CLASS,
    SLAVE_MODULE,
    FmuError,
    FmuVariable,
    default_experiment,
    fmu_variables,
)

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
    "PLUGIN_FOLDER",
    "FMU_FORMAT",
    "MANIFEST_FILE",
    "PROBLEM_FILE",
    "SCHEDULE_FILE",
    "SLAVE_CLASS",
    "SLAVE_MODULE",
]
