"""Batches of independent calls, run in parallel on the study engine's schedulers.

A study runs cases of one problem; other work (the model evaluations of a fit, the runs
of a datasheet) is a list of independent calls ``fn(**kwargs)``.  :class:`Batch` sends
such a list out as jobs, about two per worker, on any scheduler of
:mod:`frictionstage.study.schedulers` (``local``: a process pool started once for the
batch's whole life; ``dask-local`` or a dask address; ``inline``: in this process), and
gives the results back in order.  A call whose worker dies runs again, up to ``retries``
times.  ``fn`` must be picklable (a module-level function) and so must its arguments
and its result.
"""

from __future__ import annotations

import math
import pickle
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from frictionstage.study.schedulers import (
    CaseDone,
    JobDone,
    JobLost,
    Scheduler,
    StudyError,
    make_scheduler,
)

__all__ = ["Batch", "CallJob", "call_case"]

#: Status of a call's result: it returned, it raised, its worker died too often.
OK, RAISED, LOST = 0, 2, 3


def _portable(exc: BaseException) -> BaseException | None:
    """The exception itself if it survives pickling (to be raised again by the caller)."""
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001 - any exception that does not pickle
        return None
    return exc


def call_case(fn: Callable[..., Any], kwargs: dict[str, Any]) -> dict[str, Any]:
    """``fn(**kwargs)`` as a result dict: ``{"status": 0, "value", "case_s"}``, or
    ``{"status": 2, "error", "exception", "case_s"}`` when it raised (never raises
    itself, but for KeyboardInterrupt and SystemExit)."""
    t0 = time.perf_counter()
    try:
        value = fn(**kwargs)
    except Exception as exc:  # noqa: BLE001 - a call's failure is its result
        return {
            "status": RAISED,
            "error": f"{type(exc).__name__}: {exc}",
            "exception": _portable(exc),
            "case_s": time.perf_counter() - t0,
        }
    return {"status": OK, "value": value, "case_s": time.perf_counter() - t0}


@dataclass(frozen=True)
class CallJob:
    """Calls ``(index, fn, kwargs)`` run one after the other by one worker (the job
    contract of :mod:`frictionstage.study.worker`)."""

    task_id: int
    cases: tuple[tuple[int, Callable[..., Any], dict[str, Any]], ...]

    @property
    def indices(self) -> list[int]:
        return [c[0] for c in self.cases]

    def run(self, emit: Callable[[dict[str, Any]], None] | None = None) -> list[dict]:
        results = []
        for index, fn, kwargs in self.cases:
            result = call_case(fn, kwargs)
            result["index"] = index
            if emit is not None:
                emit(result)
            results.append(result)
        return results


class Batch:
    """Runs lists of calls on a scheduler kept for the batch's whole life (a context
    manager).

    Parameters
    ----------
    scheduler : str
        ``local`` (default), ``dask-local``, ``inline`` or a dask scheduler's address.
    workers : int, optional
        Worker processes for ``local`` and ``dask-local`` (default: the CPU count).
    retries : int
        Times a call whose worker died runs again before it counts as failed.
    timeout : float
        Seconds to wait for workers [s].
    on_case : callable, optional
        Called with no argument after each finished call (progress).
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
        self.calls = 0
        self.case_seconds = 0.0
        self._scheduler: Scheduler | None = None
        self._next_task = 0

    def __enter__(self) -> Batch:
        self._scheduler = make_scheduler(
            self.scheduler_name, self.workers, timeout=self.timeout, retries=self.retries
        )
        self._scheduler.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._scheduler is not None:
            self._scheduler.close(cancel=exc[0] is not None)
            self._scheduler = None

    def n_workers(self) -> int:
        """The scheduler's workers now (0 before the batch is started)."""
        return self._scheduler.n_workers() if self._scheduler is not None else 0

    def describe(self) -> str:
        """The scheduler in words (with its workers once started)."""
        return self._scheduler.describe() if self._scheduler is not None else self.scheduler_name

    def _submit(self, cases: list[tuple[int, Callable, dict]], pending: dict) -> None:
        assert self._scheduler is not None
        n_jobs = max(1, min(len(cases), 2 * max(1, self._scheduler.n_workers())))
        size = math.ceil(len(cases) / n_jobs)
        for start in range(0, len(cases), size):
            job = CallJob(self._next_task, tuple(cases[start : start + size]))
            self._next_task += 1
            pending[job.task_id] = job
            self._scheduler.submit(job)

    def run(self, calls: Sequence[tuple[Callable[..., Any], dict[str, Any]]]) -> list[dict]:
        """The result dict of :func:`call_case` for each ``(fn, kwargs)``, in order (a call
        whose worker died more than ``retries`` times: status 3 and the reason).

        Raises
        ------
        StudyError
            When the scheduler cannot go on (no workers, a lost cluster).
        """
        if self._scheduler is None:
            raise StudyError("the batch is not started (use it in a with block)")
        results: dict[int, dict[str, Any]] = {}
        deaths: dict[int, int] = {}
        pending: dict[int, CallJob] = {}
        cases = [(i, fn, kwargs) for i, (fn, kwargs) in enumerate(calls)]
        if cases:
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
                    self._lost(ev, pending, deaths, results)
        return [results[i] for i in range(len(cases))]

    def _lost(self, ev: JobLost, pending: dict, deaths: dict, results: dict) -> None:
        job = pending.pop(ev.task_id, None)
        if job is None:
            return
        again = []
        for case in job.cases:
            if case[0] in results:
                continue
            if ev.suspect is None or case[0] == ev.suspect:
                deaths[case[0]] = deaths.get(case[0], 0) + max(1, ev.deaths)
            if deaths.get(case[0], 0) > self.retries:
                self._take(
                    {"index": case[0], "status": LOST, "case_s": 0.0,
                     "error": f"{ev.reason}; the worker died running this case"},
                    results,
                )  # fmt: skip
            else:
                again.append(case)
        if again:
            self._submit(again, pending)

    def map(self, fn: Callable[..., Any], kwargs: Sequence[dict[str, Any]]) -> list[Any]:
        """``[fn(**k) for k in kwargs]``, in parallel; the first call that failed raises
        its own exception again (or :class:`StudyError` with its message)."""
        out = []
        for r in self.run([(fn, k) for k in kwargs]):
            if r["status"] != OK:
                if r.get("exception") is not None:
                    raise r["exception"]
                raise StudyError(r["error"])
            out.append(r["value"])
        return out

    def _take(self, result: dict[str, Any], results: dict[int, dict[str, Any]]) -> None:
        index = result["index"]
        if index in results:
            return
        results[index] = result
        self.calls += 1
        self.case_seconds += float(result.get("case_s", 0.0))
        if self.on_case is not None:
            self.on_case()
