"""Studies: sweeps and Monte Carlo over any problem field, resumable, on one machine or many.

``frictionstage study STUDY.toml --out STORE`` (or :func:`run_study`) runs every case of a
study file (:mod:`~frictionstage.study.spec`: a base problem, the axes, the sampling) on a
local process pool or a dask.distributed cluster (:mod:`~frictionstage.study.schedulers`),
writes the results as they finish into a Zarr store that ``xarray.open_zarr(STORE)`` opens
(:mod:`~frictionstage.study.store`), resumes an interrupted study where it stopped, and
writes ``STORE/report.html`` (:mod:`~frictionstage.study.report`).

Examples
--------
>>> from frictionstage.study import parse_study
>>> study = parse_study({
...     "problem": {"drive": {"directions_deg": [60, 60, 60]}},
...     "study": {"duration": 2e-3},
...     "axes": {"drive.amplitude": [100.0, 150.0], "model.friction": ["thesis", "lugre"]},
... })
>>> study.n_cases, study.case_values(3)
(4, {'drive.amplitude': 150.0, 'model.friction': 'lugre'})
"""

from __future__ import annotations

import importlib
from typing import Any

#: Where each public name lives: imported on first use, so that importing one module
#: of the package (a scheduler, a worker) does not import all the others.
_EXPORTS = {
    "DERIVED": "frictionstage.study.results",
    "OUTPUTS": "frictionstage.study.results",
    "SAMPLINGS": "frictionstage.study.spec",
    "SCHEDULERS": "frictionstage.study.schedulers",
    "Axis": "frictionstage.study.spec",
    "CaseResult": "frictionstage.study.results",
    "CaseStatus": "frictionstage.study.results",
    "DerivedOutput": "frictionstage.study.results",
    "Group": "frictionstage.study.spec",
    "NoWorkersError": "frictionstage.study.schedulers",
    "Study": "frictionstage.study.spec",
    "StudyError": "frictionstage.study.schedulers",
    "StudyInterrupted": "frictionstage.study.run",
    "StudyRun": "frictionstage.study.run",
    "StudyStore": "frictionstage.study.store",
    "derived_output": "frictionstage.study.results",
    "load_study": "frictionstage.study.parse",
    "parse_study": "frictionstage.study.parse",
    "read_study_json": "frictionstage.study.store",
    "register_derived": "frictionstage.study.results",
    "register_output": "frictionstage.study.results",
    "render_report": "frictionstage.study.report",
    "run_case": "frictionstage.study.results",
    "run_study": "frictionstage.study.run",
    "write_report": "frictionstage.study.report",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
