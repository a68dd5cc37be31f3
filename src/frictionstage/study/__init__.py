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

from frictionstage.study.report import render_report, write_report
from frictionstage.study.results import (
    DERIVED,
    OUTPUTS,
    CaseResult,
    CaseStatus,
    DerivedOutput,
    derived_output,
    register_derived,
    register_output,
    run_case,
)
from frictionstage.study.run import StudyInterrupted, StudyRun, run_study
from frictionstage.study.schedulers import SCHEDULERS, NoWorkersError, StudyError
from frictionstage.study.spec import SAMPLINGS, Axis, Group, Study, load_study, parse_study
from frictionstage.study.store import StudyStore, read_study_json

__all__ = [
    "DERIVED",
    "OUTPUTS",
    "SAMPLINGS",
    "SCHEDULERS",
    "Axis",
    "CaseResult",
    "CaseStatus",
    "DerivedOutput",
    "Group",
    "NoWorkersError",
    "Study",
    "StudyError",
    "StudyInterrupted",
    "StudyRun",
    "StudyStore",
    "derived_output",
    "load_study",
    "parse_study",
    "read_study_json",
    "register_derived",
    "register_output",
    "render_report",
    "run_case",
    "run_study",
    "write_report",
]
