"""How the datasheet's runs go: one after the other, or on a study scheduler's runner
(``map``), with a tick after each, and several kinds of run in one batch.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from frictionstage.problem import Problem

__all__: list[str] = []


class _Serial:
    """Runs calls in this process, one after the other (the runner of a datasheet without
    a scheduler; :class:`~frictionstage.study.batch.Batch` is the parallel one)."""

    def __init__(self, tick: Callable[[], None] | None = None) -> None:
        self.tick = tick

    def map(self, fn: Callable[..., Any], kwargs: list[dict[str, Any]]) -> list[Any]:
        out = []
        for k in kwargs:
            out.append(fn(**k))
            if self.tick is not None:
                self.tick()
        return out

    def describe(self) -> str:
        return "this process, one run after the other"


class _Runner:
    """The runner of a datasheet (a context manager): serial in this process, or a
    :class:`~frictionstage.study.batch.Batch` on a scheduler."""

    def __init__(self, problem: Problem, scheduler: str | None, workers: int | None, tick) -> None:
        self.problem, self.scheduler, self.workers, self.tick = problem, scheduler, workers, tick
        self._batch: Any = None

    def __enter__(self) -> Any:
        if self.scheduler is None:
            return _Serial(self.tick)
        from frictionstage.study.batch import Batch

        if self.scheduler in ("local", "dask-local"):
            # the core compiled (or loaded) here once, not by every worker at the same time
            from frictionstage.study.results import warm_up

            warm_up(self.problem)
        self._batch = Batch(self.scheduler, self.workers, on_case=self.tick)
        return self._batch.__enter__()

    def __exit__(self, *exc: Any) -> None:
        if self._batch is not None:
            self._batch.__exit__(*exc)


def _call(fn: Callable[..., Any], kwargs: dict[str, Any]) -> Any:
    return fn(**kwargs)


def _map_mixed(runner: Any, calls: list[tuple[Callable[..., Any], dict[str, Any]]]) -> list:
    """The results of calls of several functions, as one round of the runner."""
    return runner.map(_call, [{"fn": fn, "kwargs": kw} for fn, kw in calls])


class _Taker:
    """Hands out consecutive slices of a round's results."""

    def __init__(self, results: list[Any]) -> None:
        self.results, self.at = results, 0

    def __call__(self, n: int) -> list[Any]:
        out = self.results[self.at : self.at + n]
        self.at += n
        return out
