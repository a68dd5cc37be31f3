"""The worker side: a :class:`Job` (a batch of cases) and the function that runs it.

The same :func:`run_job` runs in the local pool's processes and in dask workers.  A job
carries the base problem and, per case, its index, its changes (dotted path -> value) and
its duration, so a worker never needs the study file or the store.

The schedulers run other work too (the model evaluations of ``frictionstage fit``): any
picklable object with ``task_id``, ``cases`` (tuples whose first item is the case index)
and ``run(emit) -> list of result dicts`` (each with ``index``) is a job.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from frictionstage.problem import Problem
from frictionstage.study.results import DerivedOutput, resolve_derived, run_case

__all__ = ["Job", "run_job"]


@dataclass(frozen=True)
class Job:
    """A batch of cases, run one after the other by one worker.

    Attributes
    ----------
    task_id : int
        The driver's number of the job.
    base : Problem
        The study's base problem.
    cases : tuple of (int, dict, float)
        ``(case index, changes by dotted path, duration [s])``, in order.
    sample_interval_explicit : bool
        Keep the problem's sample interval (see :func:`~frictionstage.study.results.run_case`).
    derived : tuple of str
        Derived outputs, by reference (resolved in the worker).
    schedule : DriveSchedule or None
        The study's schedule (each case's ``schedule[k]...`` changes apply to it).
    """

    task_id: int
    base: Problem
    cases: tuple[tuple[int, dict[str, Any], float], ...]
    sample_interval_explicit: bool = False
    derived: tuple[str, ...] = ()
    schedule: Any = None

    @property
    def indices(self) -> list[int]:
        return [c[0] for c in self.cases]

    def run(self, emit: Callable[[dict[str, Any]], None] | None = None) -> list[dict]:
        """Run the cases in order (see :func:`run_job`)."""
        derived = _derived(self.derived)
        results = []
        for index, changes, duration in self.cases:
            result = run_case(
                self.base,
                changes,
                duration,
                sample_interval_explicit=self.sample_interval_explicit,
                derived=derived,
                schedule=self.schedule,
            )
            result["index"] = index
            if emit is not None:
                emit(result)
            results.append(result)
        return results


_DERIVED_CACHE: dict[tuple[str, ...], tuple[DerivedOutput, ...]] = {}


def _derived(refs: tuple[str, ...]) -> tuple[DerivedOutput, ...]:
    if refs not in _DERIVED_CACHE:
        _DERIVED_CACHE[refs] = tuple(resolve_derived(r) for r in refs)
    return _DERIVED_CACHE[refs]


def run_job(job: Any, emit: Callable[[dict[str, Any]], None] | None = None) -> list[dict]:
    """Run the cases of ``job`` (a :class:`Job`, or any job of the module docstring's
    contract) in order; each result (a dict with ``index``) is handed to ``emit`` as soon
    as it is known, and all are returned at the end."""
    return job.run(emit)
