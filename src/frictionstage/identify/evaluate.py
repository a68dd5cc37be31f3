"""Model evaluations for a fit, run in parallel on the study engine's schedulers.

A fit needs the model's prediction of every experiment at many parameter vectors (the
residuals at a point, and the perturbed points of a finite-difference Jacobian).  Each
(problem, experiment) pair is a case; the cases of one call go out as jobs, about two per
worker, on any scheduler of :mod:`frictionstage.study.schedulers` (``local``: a process
pool started once for the whole fit; ``dask-local`` or a dask address; ``inline``: in this
process).  A case whose worker dies runs again, up to ``retries`` times.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from frictionstage.identify.experiments import Experiment
from frictionstage.identify.prediction import model_vector
from frictionstage.params import ParameterError
from frictionstage.problem import Problem
from frictionstage.study.batch import Batch

__all__ = ["Evaluator", "evaluate_case"]


def evaluate_case(problem: Problem, experiment: Experiment) -> dict[str, Any]:
    """The model's values of one experiment: ``{"values", "status", "error", "case_s"}``
    (``status`` 0 ok, 1 invalid problem, 2 the run failed; never raises for a bad case)."""
    from frictionstage.stepping import SimulationError

    t0 = time.perf_counter()
    try:
        values = model_vector(problem, experiment)
    except ParameterError as exc:
        return {"status": 1, "error": str(exc), "case_s": time.perf_counter() - t0}
    except SimulationError as exc:
        return {"status": 2, "error": str(exc), "case_s": time.perf_counter() - t0}
    if not np.all(np.isfinite(values)):
        return {"status": 2, "error": "the model's values are not finite", "case_s": 0.0}
    return {"status": 0, "error": "", "values": values, "case_s": time.perf_counter() - t0}


class Evaluator(Batch):
    """Runs batches of ``(problem, experiment)`` cases on a scheduler kept for the whole
    fit (a context manager; the parameters of :class:`~frictionstage.study.batch.Batch`)."""

    @property
    def evaluations(self) -> int:
        """Cases evaluated so far."""
        return self.calls

    def run(self, tasks: Sequence[tuple[Problem, Experiment]]) -> list[dict[str, Any]]:  # type: ignore[override]
        """The results of :func:`evaluate_case` for each ``(problem, experiment)``, in order
        (a case whose worker died too often: status 3 and the reason).

        Raises
        ------
        StudyError
            When the scheduler cannot go on (no workers, a lost cluster).
        """
        calls = [(evaluate_case, {"problem": p, "experiment": e}) for p, e in tasks]
        out = []
        for r in super().run(calls):
            if r["status"] == 0:
                out.append(r["value"])
            else:
                out.append({"status": 3 if r["status"] == 3 else 2, "error": r["error"],
                            "case_s": r.get("case_s", 0.0)})  # fmt: skip
        return out
