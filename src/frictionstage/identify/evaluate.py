"""Model evaluations for a fit, run in parallel on the study engine's schedulers.

A fit needs the model's prediction of every experiment at many parameter vectors (the
residuals at a point, and the perturbed points of a finite-difference Jacobian).  Each
(problem, experiment) pair is a case; the cases of one call go out as jobs, about two per
worker, on any scheduler of :mod:`frictionstage.study.schedulers` (``local``: a process
pool started once for the whole fit; ``dask-local`` or a dask address; ``inline``: in this
process).  A case whose worker dies runs again, up to ``retries`` times.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from frictionstage.identify.experiments import Experiment, model_vector
from frictionstage.params import ParameterError
from frictionstage.problem import Problem
from frictionstage.study.schedulers import (
    CaseDone,
    JobDone,
    JobLost,
    Scheduler,
    StudyError,
    make_scheduler,
)

__all__ = ["EvaluationJob", "Evaluator", "evaluate_case"]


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


@dataclass(frozen=True)
class EvaluationJob:
    """Cases ``(index, problem, experiment)`` run one after the other by one worker (the
    job contract of :mod:`frictionstage.study.worker`)."""

    task_id: int
    cases: tuple[tuple[int, Problem, Experiment], ...]

    @property
    def indices(self) -> list[int]:
        return [c[0] for c in self.cases]

    def run(self, emit: Callable[[dict[str, Any]], None] | None = None) -> list[dict]:
        results = []
        for index, problem, experiment in self.cases:
            result = evaluate_case(problem, experiment)
            result["index"] = index
            if emit is not None:
                emit(result)
            results.append(result)
        return results


class Evaluator:
    """Runs batches of cases on a scheduler kept for the whole fit (a context manager).

    Parameters
    ----------
    scheduler : str
        ``local`` (default), ``dask-local``, ``inline`` or a dask scheduler's address.
    workers : int, optional
        Worker processes for ``local`` and ``dask-local`` (default: the CPU count).
    retries : int
        Times a case whose worker died runs again before it counts as failed.
    timeout : float
        Seconds to wait for workers [s].
    on_case : callable, optional
        Called with no argument after each finished case (progress).
    """

    def __init__(
        self,
        scheduler: str = "local",
        workers: int | None = None,
        *,
        retries: int = 2,
        timeout: float = 60.0,
        on_case: Callable[[], None] | None = None,
    ) -> None:
        self.scheduler_name = scheduler
        self.workers = workers
        self.retries = retries
        self.timeout = timeout
        self.on_case = on_case
        self.evaluations = 0
        self.case_seconds = 0.0
        self._scheduler: Scheduler | None = None
        self._next_task = 0

    def __enter__(self) -> Evaluator:
        self._scheduler = make_scheduler(
            self.scheduler_name, self.workers, timeout=self.timeout, retries=self.retries
        )
        self._scheduler.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._scheduler is not None:
            self._scheduler.close(cancel=exc[0] is not None)
            self._scheduler = None

    def describe(self) -> str:
        return self._scheduler.describe() if self._scheduler is not None else self.scheduler_name

    def _submit(self, cases: list[tuple[int, Problem, Experiment]], pending: dict) -> None:
        assert self._scheduler is not None
        n_jobs = max(1, min(len(cases), 2 * max(1, self._scheduler.n_workers())))
        size = math.ceil(len(cases) / n_jobs)
        for start in range(0, len(cases), size):
            job = EvaluationJob(self._next_task, tuple(cases[start : start + size]))
            self._next_task += 1
            pending[job.task_id] = job
            self._scheduler.submit(job)

    def run(self, tasks: Sequence[tuple[Problem, Experiment]]) -> list[dict[str, Any]]:
        """The results of :func:`evaluate_case` for each ``(problem, experiment)``, in order.

        Raises
        ------
        StudyError
            When the scheduler cannot go on (no workers, a lost cluster).
        """
        if self._scheduler is None:
            raise StudyError("the evaluator is not started (use it in a with block)")
        results: dict[int, dict[str, Any]] = {}
        deaths: dict[int, int] = {}
        pending: dict[int, EvaluationJob] = {}
        cases = [(i, p, e) for i, (p, e) in enumerate(tasks)]
        self._submit(cases, pending)
        while len(results) < len(cases):
            for ev in self._scheduler.poll(0.2):
                if isinstance(ev, CaseDone):
                    self._take(ev.result, results)
                elif isinstance(ev, JobDone):
                    for r in ev.results:
                        self._take(r, results)
                    pending.pop(ev.task_id, None)
                elif isinstance(ev, JobLost):
                    job = pending.pop(ev.task_id, None)
                    if job is None:
                        continue
                    again = []
                    for case in job.cases:
                        if case[0] in results:
                            continue
                        if ev.suspect is None or case[0] == ev.suspect:
                            deaths[case[0]] = deaths.get(case[0], 0) + max(1, ev.deaths)
                        if deaths.get(case[0], 0) > self.retries:
                            self._take(
                                {"index": case[0], "status": 3, "case_s": 0.0,
                                 "error": f"{ev.reason}; the worker died running this case"},
                                results,
                            )  # fmt: skip
                        else:
                            again.append(case)
                    if again:
                        self._submit(again, pending)
        return [results[i] for i in range(len(cases))]

    def _take(self, result: dict[str, Any], results: dict[int, dict[str, Any]]) -> None:
        index = result["index"]
        if index in results:
            return
        results[index] = result
        self.evaluations += 1
        self.case_seconds += float(result.get("case_s", 0.0))
        if self.on_case is not None:
            self.on_case()
