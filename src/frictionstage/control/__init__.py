"""Control of the stage: analysis and allocation (thesis section 3.6), the drive map, and
closed-loop positioning on the full hybrid model.

The names are imported when first used (PEP 562): the closed loop does not pull in the
analysis and its dependencies (python-control, scipy.signal), which take seconds to import.

The analysis of section 3.6: :mod:`~frictionstage.control.wrenchmap` (wrench map, state
matrices, allocation ``G``), :mod:`~frictionstage.control.ranktests`,
:mod:`~frictionstage.control.layoutanalysis`; with the element voltages as inputs, for any
number of actuators: :mod:`~frictionstage.control.linearisation`,
:mod:`~frictionstage.control.operatingpoint`, :mod:`~frictionstage.control.cyclemap`,
:mod:`~frictionstage.control.voltages` and its report
:mod:`~frictionstage.control.voltagereport`.

Force allocation: :mod:`~frictionstage.control.allocation` (least squares) and
:mod:`~frictionstage.control.frictionlimited` (within the friction cones; its solvers in
:mod:`~frictionstage.control.conesolvers` and :mod:`~frictionstage.control.dualnewton`).  The
closed loop: :mod:`~frictionstage.control.closedloop` (``move``, ``track_circle``) over
:mod:`~frictionstage.control.loopsetup`, :mod:`~frictionstage.control.runloop`,
:mod:`~frictionstage.control.loopfit` (the model identified inside the loop),
:mod:`~frictionstage.control.looplimits` and
:mod:`~frictionstage.control.loopsummary`, each run a
:class:`~frictionstage.control.looprun.LoopRun`; the controller in
:mod:`~frictionstage.control.controller` and :mod:`~frictionstage.control.observer`.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Each public name and the module that defines it.
_WHERE: dict[str, str] = {
    "Allocation": "directions",
    "AxisResponse": "reduced",
    "Command": "controller",
    "Controller": "controller",
    "DirectionAllocator": "directions",
    "DriveMap": "drivemap",
    "LoopRun": "looprun",
    "LoopSettings": "loopsetup",
    "PoseController": "controller",
    "PositionSensor": "loopsetup",
    "ReducedModel": "reduced",
    "Window": "loopsetup",
    "drive_limit": "looplimits",
    "fit_record": "loopfit",
    "identify": "reduced",
    "loop_summary": "loopsummary",
    "make_controller": "loopsetup",
    "move": "closedloop",
    "run_closed_loop": "runloop",
    "threshold_amplitude": "drivemap",
    "track_circle": "closedloop",
    "ALLOCATION_METHODS": "frictionlimited",
    "AllocationResult": "frictionlimited",
    "IllConditionedLayoutError": "allocation",
    "allocate_friction_limited": "frictionlimited",
    "allocate_pseudoinverse": "allocation",
    "stack_forces": "allocation",
    "unstack_forces": "allocation",
    "CYCLE_PARAMETRISATIONS": "cyclemap",
    "CycleMapAnalysis": "cyclemap",
    "cycle_map": "cyclemap",
    "LayoutAnalysis": "layoutanalysis",
    "SubsystemAnalysis": "layoutanalysis",
    "analyze_layout": "layoutanalysis",
    "format_analysis": "layoutanalysis",
    "VOLTAGE_INPUTS": "linearisation",
    "VoltageLinearisation": "linearisation",
    "linearise_voltages": "linearisation",
    "OperatingPointAnalysis": "operatingpoint",
    "OutputAuthority": "operatingpoint",
    "analyze_operating_point": "operatingpoint",
    "RankTest": "ranktests",
    "VoltageAnalysis": "voltages",
    "analyze_voltages": "voltages",
    "format_voltage_analysis": "voltagereport",
    "MAX_POSE_DISTANCE": "wrenchmap",
    "NEAR_SINGULAR_CONDITION": "wrenchmap",
    "SINGULAR_RTOL": "wrenchmap",
    "SingularLayoutError": "wrenchmap",
    "StateMatrices": "wrenchmap",
    "allocation_matrix": "wrenchmap",
    "gyration_radius": "wrenchmap",
    "layout_from_angles": "wrenchmap",
    "state_matrices": "wrenchmap",
    "wrench_map": "wrenchmap",
    "voltage_inputs": "linearisation",
    "default_voltage_drive": "voltages",
    "cycle_step": "cyclemap",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
