"""Control of the stage: analysis and allocation (thesis section 3.6), the drive map, and
closed-loop positioning on the full hybrid model.

The names are imported when first used (PEP 562): the closed loop does not pull in the
analysis and its dependencies (python-control, scipy.signal), which take seconds to import.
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
    "LoopSettings": "closedloop",
    "PoseController": "controller",
    "PositionSensor": "closedloop",
    "ReducedModel": "reduced",
    "Window": "closedloop",
    "drive_limit": "closedloop",
    "identify": "reduced",
    "loop_summary": "closedloop",
    "make_controller": "closedloop",
    "move": "closedloop",
    "run_closed_loop": "closedloop",
    "threshold_amplitude": "drivemap",
    "track_circle": "closedloop",
    "ALLOCATION_METHODS": "allocation",
    "CYCLE_PARAMETRISATIONS": "analysis",
    "VoltageAnalysis": "analysis",
    "analyze_voltages": "analysis",
    "cycle_map": "analysis",
    "format_voltage_analysis": "analysis",
    "linearise_voltages": "analysis",
    "MAX_POSE_DISTANCE": "analysis",
    "NEAR_SINGULAR_CONDITION": "analysis",
    "SINGULAR_RTOL": "analysis",
    "AllocationResult": "allocation",
    "IllConditionedLayoutError": "allocation",
    "LayoutAnalysis": "analysis",
    "RankTest": "analysis",
    "SingularLayoutError": "analysis",
    "StateMatrices": "analysis",
    "SubsystemAnalysis": "analysis",
    "allocate_friction_limited": "allocation",
    "allocate_pseudoinverse": "allocation",
    "allocation_matrix": "analysis",
    "analyze_layout": "analysis",
    "format_analysis": "analysis",
    "gyration_radius": "analysis",
    "layout_from_angles": "analysis",
    "stack_forces": "allocation",
    "state_matrices": "analysis",
    "unstack_forces": "allocation",
    "wrench_map": "analysis",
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
