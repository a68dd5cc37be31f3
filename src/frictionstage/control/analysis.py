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

from frictionstage.control import _WHERE

#: The modules the former analysis module was split into.
_PARTS = ("wrenchmap", "ranktests", "layoutanalysis", "linearisation", "operatingpoint",
          "cyclemap", "voltages", "voltagereport")  # fmt: skip
#: Names added with the split, which the former module never had.
_NEW = ("voltage_inputs", "default_voltage_drive", "cycle_step")

#: Each former public name and the module that holds it now (from the package's table).
_MOVED: dict[str, str] = {n: m for n, m in _WHERE.items() if m in _PARTS and n not in _NEW}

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
