"""Deprecated: the names of the former analysis module, now split by job.

- :mod:`~frictionstage.control.wrenchmap`: wrench map, state matrices, allocation;
- :mod:`~frictionstage.control.ranktests`: Kalman, PBH and Krylov rank tests;
- :mod:`~frictionstage.control.layoutanalysis`: :func:`analyze_layout`, its report;
- :mod:`~frictionstage.control.linearisation`: the hybrid model linearised, voltages as inputs;
- :mod:`~frictionstage.control.operatingpoint`: its ranks at one operating point;
- :mod:`~frictionstage.control.cyclemap`: the per-cycle map;
- :mod:`~frictionstage.control.voltages` and :mod:`~frictionstage.control.voltagereport`: the
  whole voltage-input study and its findings.

Every public name is also in :mod:`frictionstage.control`.  Reading one here warns.
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any

#: Each former public name and the module that holds it now.
_MOVED: dict[str, str] = {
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
}

__all__ = sorted(_MOVED)


def __getattr__(name: str) -> Any:
    module = _MOVED.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    where = f"frictionstage.control.{module}"
    warnings.warn(
        f"frictionstage.control.analysis.{name} is deprecated: import it from "
        f"frictionstage.control or {where}",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(importlib.import_module(where), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_MOVED))
