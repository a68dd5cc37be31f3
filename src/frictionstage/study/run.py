"""The driver of a study: batches the cases into jobs, keeps a bounded window of them on a
scheduler, retries the cases of dead workers, writes results as they come, and stops cleanly.

:func:`run_study` is the whole of ``frictionstage study``:

1. open the store (:class:`~frictionstage.study.store.StudyStore`): a new one, or the same
   study's, whose finished cases are reused;
2. start the scheduler (:func:`~frictionstage.study.schedulers.make_scheduler`) and wait for
   a worker, giving up with a clear message after ``worker_timeout`` seconds;
3. form jobs of about ``task_seconds`` of work each (the per-case cost is estimated from the
   model's time scales, then measured), at most two per worker in flight (one on dask), so
   memory and the scheduler's queue stay bounded however many cases there are;
4. write finished cases to the store every two seconds (or every thousand cases), with the
   counts in ``study.json``;
5. when a worker dies, keep what it finished, and run the case it was running again on its
   own, up to ``retries`` more times; a case that kills its worker every time is stored as
   failed (:attr:`~frictionstage.study.results.CaseStatus.WORKER_LOST`) and the study goes on;
6. on Ctrl-C (or SIGTERM), stop the workers, write what is finished, and raise
   :class:`StudyInterrupted`, which says how to resume.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import datetime as _dt
import math
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from frictionstage.outputs import Terminated
from frictionstage.params import ParameterError
from frictionstage.study.parse import load_study
from frictionstage.study.progress import Progress
from frictionstage.study.results import CaseStatus
from frictionstage.study.schedulers import (
    CaseDone,
    JobDone,
    JobLost,
    NoWorkersError,
    Scheduler,
    StudyError,
    make_scheduler,
)
from frictionstage.study.spec import Study
from frictionstage.study.store import StudyStore, describe_damage
from frictionstage.study.worker import Job

__all__ = ["run_study", "StudyRun", "StudyInterrupted", "StudyError", "NoWorkersError"]

#: The largest job [cases], whatever the estimate says.
MAX_BATCH = 10_000
#: Results are written at least this often [s] ...
FLUSH_SECONDS = 2.0
#: ... or when this many are waiting.
FLUSH_CASES = 1_000
#: Up to this many cases, study.json's counts are brought up to date at every write.
LIVE_COUNT_CASES = 200_000
#: Per-case cost of the driver around a case (sending it, taking its result) [s].
CASE_OVERHEAD_S = 1.5e-3


@dataclass(frozen=True)
class StudyRun:
    """What one run of a study did.

    Attributes
    ----------
    store : Path
        The store.
    cases_total, cases_ok, cases_failed, cases_pending : int
        The store's cases by state after this run.
    cases_computed_this_run, cases_reused, cases_failed_this_run : int
        Cases computed now (failed ones included), taken from earlier runs, failed now.
    cases_retried : int
        Cases run again after their worker died.
    wall_time_s : float
        Duration of the run [s].
    scheduler : str
        Where the cases ran.
    report : Path or None
        The report, if written.
    interrupted : str or None
        The signal that stopped the run (``"SIGINT"``, ``"SIGTERM"``), if any.
    cases_repaired : int
        Finished cases of a damaged store set back to pending (``repair=True``) and
        computed again; never counted as reused.
    failure_reasons : tuple of (str, int)
        Why the store's failed cases failed: each distinct first line of their messages
        with its count, the most frequent first (the full messages are in the store).
    """

    store: Path
    cases_total: int
    cases_ok: int
    cases_failed: int
    cases_pending: int
    cases_computed_this_run: int
    cases_reused: int
    cases_failed_this_run: int
    cases_retried: int
    wall_time_s: float
    scheduler: str
    report: Path | None = None
    interrupted: str | None = None
    cases_repaired: int = 0
    failure_reasons: tuple[tuple[str, int], ...] = ()

    @property
    def complete(self) -> bool:
        return self.cases_pending == 0

    def failure_summary(self, most: int = 5) -> str:
        """How many cases failed and why, in a few lines ("" when none did)."""
        if not self.cases_failed:
            return ""
        lines = [f"{self.cases_failed} of {self.cases_total} cases failed:"]
        lines += [f"  {n} x {reason}" for reason, n in self.failure_reasons[:most]]
        rest = self.failure_reasons[most:]
        if rest:
            lines.append(f"  and {sum(n for _, n in rest)} more with {len(rest)} other messages")
        return "\n".join(lines)

    @property
    def resume_hint(self) -> str:
        return (
            f"{self.cases_ok + self.cases_failed} of {self.cases_total} cases are saved in "
            f"{str(self.store)!r}; run the same command again to resume"
        )


class StudyInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped a study; everything finished is in the store.

    Attributes
    ----------
    run : StudyRun
        What the run did before it stopped.
    exit_status : int
        130 for Ctrl-C, 128 + the signal number otherwise.
    """

    def __init__(self, run: StudyRun, exit_status: int) -> None:
        super().__init__(f"interrupted by {run.interrupted}: {run.resume_hint}")
        self.run = run
        self.exit_status = exit_status


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Ctrl-C and SIGTERM are ignored while the study writes what it has and stops."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.getsignal(sig)
        signal.signal(sig, lambda *_: None)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@dataclass
class _Task:
    job: Job
    pending: set[int]

    def remaining(self) -> list[int]:
        return [i for i in self.job.indices if i in self.pending]


@dataclass
class _Driver:
    study: Study
    store: StudyStore
    scheduler: Scheduler
    progress: Progress
    todo_count: int
    retries: int
    worker_timeout: float
    task_seconds: float
    retry_failed: bool
    tasks: dict[int, _Task] = field(default_factory=dict)
    retry_queue: collections.deque = field(default_factory=collections.deque)
    deaths: collections.Counter = field(default_factory=collections.Counter)
    buffer: list[dict[str, Any]] = field(default_factory=list)
    computed: int = 0
    failed: int = 0
    retried: int = 0
    submitted_first: int = 0
    next_task: int = 0
    per_case_s: float = 0.01
    _todo: Iterator[int] | None = None
    _exhausted: bool = False
    _last_flush: float = 0.0
    _no_workers_since: float | None = None

    def __post_init__(self) -> None:
        self._todo = self.store.iter_todo(retry_failed=self.retry_failed)
        self._last_flush = time.monotonic()
        self.per_case_s = self._initial_estimate()

    def _initial_estimate(self) -> float:
        from frictionstage.stepping import estimate_cost

        try:
            duration = self.study.duration or self.study.case_problem(0)[1]
            return estimate_cost(self.study.problem, duration).seconds + CASE_OVERHEAD_S
        except Exception:  # noqa: BLE001 - only a first guess
            return 0.01

    # ------------------------------------------------------------------ jobs
    def _batch_size(self) -> int:
        n_workers = max(1, self.scheduler.n_workers())
        left = self.todo_count - self.submitted_first + len(self.retry_queue)
        size = int(self.task_seconds / max(self.per_case_s, 1e-6))
        size = max(1, min(MAX_BATCH, size))
        return max(1, min(size, math.ceil(max(left, 1) / (2 * n_workers))))

    def _next_job(self) -> Job | None:
        indices: list[int] = []
        if self.retry_queue:
            index, alone = self.retry_queue[0]
            if alone:
                self.retry_queue.popleft()
                return self._job([index])
        size = self._batch_size()
        while self.retry_queue and len(indices) < size and not self.retry_queue[0][1]:
            indices.append(self.retry_queue.popleft()[0])
        while len(indices) < size and not self._exhausted:
            index = next(self._todo, None)  # type: ignore[arg-type]
            if index is None:
                self._exhausted = True
                break
            indices.append(index)
            self.submitted_first += 1
        return self._job(indices) if indices else None

    def _job(self, indices: list[int]) -> Job:
        cases = []
        for i in indices:
            changes, duration = self.study.split(i, self.study.case_values(i))
            cases.append((i, changes, duration))
        job = Job(
            task_id=self.next_task,
            base=self.study.problem,
            cases=tuple(cases),
            sample_interval_explicit=self.study.sample_interval_explicit,
            derived=self.study.derived,
            schedule=self.study.schedule,
        )
        self.next_task += 1
        self.tasks[job.task_id] = _Task(job, set(indices))
        return job

    def _more_to_do(self) -> bool:
        return bool(self.retry_queue) or not self._exhausted

    # ------------------------------------------------------------------ results
    def _record(self, result: dict[str, Any], attempts: int | None = None) -> None:
        index = result["index"]
        result["attempts"] = self.deaths.get(index, 0) + 1 if attempts is None else attempts
        self.buffer.append(result)
        self.computed += 1
        bad = result["status"] != CaseStatus.OK
        self.failed += bad
        spent = result.get("case_s", result.get("wall_time_s"))
        if spent is not None:  # measured in the worker, the compilation before it excluded
            cost = float(spent) + CASE_OVERHEAD_S
            if not bad:
                self.per_case_s = 0.8 * self.per_case_s + 0.2 * cost
            self.progress.measured(cost, self.scheduler.n_workers())
        self.progress.update(1, int(bad))

    def _take(self, task_id: int, result: dict[str, Any]) -> None:
        task = self.tasks.get(task_id)
        if task is None or result["index"] not in task.pending:
            return  # a late duplicate (a rerun of a job whose first result arrived)
        task.pending.discard(result["index"])
        self._record(result)

    def handle(self, events: list[Any]) -> None:
        for ev in events:
            if isinstance(ev, CaseDone):
                self._take(ev.task_id, ev.result)
            elif isinstance(ev, JobDone):
                for r in ev.results:
                    self._take(ev.task_id, r)
                task = self.tasks.pop(ev.task_id, None)
                if task is not None and task.pending:  # never expected: run them again
                    self.retry_queue.extend((i, False) for i in task.remaining())
            elif isinstance(ev, JobLost):
                self._lost(ev)

    def _lost(self, ev: JobLost) -> None:
        task = self.tasks.pop(ev.task_id, None)
        if task is None:
            return
        remaining = task.remaining()
        if not remaining:
            return
        if ev.suspect is None:
            # Which case killed the worker is unknown: each runs again on its own.
            alone = ev.deaths > 0
            self.retry_queue.extend((i, alone) for i in remaining)
            self.retried += len(remaining)
            if ev.deaths:
                self.progress.note(
                    f"study: a job of {len(remaining)} cases was lost ({ev.reason}); "
                    "running them again one by one"
                )
            return
        others = [i for i in remaining if i != ev.suspect]
        self.retry_queue.extend((i, False) for i in others)
        self.deaths[ev.suspect] += ev.deaths
        n = self.deaths[ev.suspect]
        if n > self.retries:
            self._record(
                {
                    "index": ev.suspect,
                    "status": int(CaseStatus.WORKER_LOST),
                    "error": f"{ev.reason}; the worker died {_times(n)} running this case",
                },
                attempts=n,
            )
            self.progress.note(f"study: case {ev.suspect} failed: its worker died {_times(n)}")
        else:
            self.retry_queue.appendleft((ev.suspect, True))
            self.retried += 1
            self.progress.note(
                f"study: {ev.reason} while running case {ev.suspect}; running it again "
                f"(retry {n} of {self.retries})"
            )

    def flush(self, *, force: bool = False) -> None:
        now = time.monotonic()
        if not self.buffer:
            self._last_flush = now
            return
        if not force and len(self.buffer) < FLUSH_CASES and now - self._last_flush < FLUSH_SECONDS:
            return
        self.store.write(self.buffer)
        self.buffer = []
        self._last_flush = now
        live: dict[str, int] = {}
        if self.store.n_cases <= LIVE_COUNT_CASES:  # else only at the end: a full pass
            live = {f"cases_{k}": v for k, v in self.store.counts().items()}
        self.store.write_info(
            **live, cases_computed_this_run=self.computed, cases_failed_this_run=self.failed
        )

    # ------------------------------------------------------------------ the loop
    def _watch_workers(self) -> None:
        if self.scheduler.n_workers() > 0:
            self._no_workers_since = None
            return
        now = time.monotonic()
        if self._no_workers_since is None:
            self._no_workers_since = now
        elif now - self._no_workers_since > self.worker_timeout:
            raise NoWorkersError(
                f"no worker has been available for {self.worker_timeout:g} s "
                f"({self.scheduler.describe()})"
            )

    def loop(self) -> None:
        while True:
            window = self.scheduler.window()
            while len(self.tasks) < window and self._more_to_do():
                job = self._next_job()
                if job is None:
                    break
                self.scheduler.submit(job)
            if not self.tasks and not self._more_to_do():
                return
            self.handle(self.scheduler.poll(0.2))
            self.flush()
            self._watch_workers()


def _times(n: int) -> str:
    return "once" if n == 1 else f"{n} times"


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def run_study(
    study: Study | str | Path,
    out: str | Path,
    *,
    scheduler: str = "local",
    workers: int | None = None,
    retries: int = 2,
    worker_timeout: float = 60.0,
    task_seconds: float = 1.0,
    retry_failed: bool = False,
    progress: Any = None,
    log_interval: float = 5.0,
    report: bool = True,
    repair: bool = False,
) -> StudyRun:
    """Run a study into a store, resuming the same study's store if there is one.

    On resume every chunk a finished case depends on is read back first
    (:meth:`~frictionstage.study.store.StudyStore.check`); a damaged store is refused,
    naming what is broken, or with ``repair`` its damaged cases are computed again.

    Parameters
    ----------
    study : Study or path
        The study, or its TOML file (see :mod:`frictionstage.study.spec`).
    out : path
        The store (a folder; see :mod:`frictionstage.study.store`).
    scheduler : str
        ``"local"`` (a process pool of the study's own), ``"dask-local"`` (a dask
        ``LocalCluster``) or the address of a running dask scheduler.
    workers : int, optional
        Worker processes for ``local`` and ``dask-local`` (default: the CPU count).
    retries : int
        Times a case whose worker died is run again before it is stored as failed.
    worker_timeout : float
        Seconds without any worker before the study gives up [s].
    task_seconds : float
        Work per job [s] (cases are batched to about this).
    retry_failed : bool
        Compute the failed cases of an earlier run again (otherwise they are reused).
    progress : None, bool, str or callable
        :mod:`frictionstage.progress`: None (a bar when standard error is a terminal,
        otherwise a log line every ``log_interval`` seconds), True/``"bar"``, ``"log"``,
        False/``"none"`` (only the closing line) or ``report(cases_done, cases_total)``.
    log_interval : float
        Seconds between log lines without a terminal [s].
    report : bool
        Write ``report.html`` into the store at the end.
    repair : bool
        Compute the cases of damaged chunks again (otherwise a damaged store is refused).

    Returns
    -------
    StudyRun
        The counts (also in ``STORE/study.json``).

    Raises
    ------
    ParameterError
        A bad study or option, a store that holds another study, or a damaged store
        without ``repair`` (the message names the damaged arrays and cases).
    StudyError
        The scheduler cannot be reached or has no workers (:class:`NoWorkersError`), or the
        workers cannot run the cases; what is finished is saved.
    StudyInterrupted
        Ctrl-C or SIGTERM; what is finished is saved, and the same call resumes.
    """
    if not isinstance(study, Study):
        study = load_study(study)
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ParameterError(f"--retries: must be a whole number >= 0, got {retries!r}")
    for name, value in (("--worker-timeout", worker_timeout), ("--task-seconds", task_seconds)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ParameterError(f"{name}: must be a positive number of seconds, got {value!r}")
    sched = make_scheduler(scheduler, workers, timeout=float(worker_timeout), retries=retries)
    store = StudyStore.open(out, study)
    wall0 = time.monotonic()
    started = _now()
    with store.locked():
        repaired = 0
        damage = [] if store.created else store.check()
        if damage and not repair:
            raise ParameterError(
                f"--out {str(out)!r}: the study store is damaged: {describe_damage(damage)}; "
                "--repair computes the damaged cases again"
            )
        if damage:
            repaired = store.repair(damage)
        recomputed = 0
        if store.content_changed:
            recomputed = store.restart_for_content()
            print(
                f"frictionstage: note: {', '.join(store.content_changed)} changed since "
                f"{out} was written: its {recomputed} finished cases are computed again",
                file=sys.stderr,
            )
        counts = store.counts()
        todo = counts["pending"] + (counts["failed"] if retry_failed else 0)
        reused = counts["ok"] + counts["failed"] - (counts["failed"] if retry_failed else 0)
        store.write_info(
            state="running",
            cases_ok=counts["ok"],
            cases_failed=counts["failed"],
            cases_pending=counts["pending"],
            cases_reused=reused,
            cases_computed_this_run=0,
            cases_failed_this_run=0,
        )
        bar = Progress.from_spec(progress, study.n_cases, reused, interval=log_interval)
        if todo and getattr(sched, "workers", 0):
            sched.workers = max(1, min(sched.workers, todo))  # no idle processes
        driver = _Driver(
            study, store, sched, bar, todo, retries, float(worker_timeout), float(task_seconds),
            retry_failed,
        )  # fmt: skip
        interrupted: str | None = None
        exit_status = 0
        failure: StudyError | None = None
        try:
            if todo:
                sched.start()
                driver.loop()
        except KeyboardInterrupt:
            interrupted, exit_status = "SIGINT", 130
        except Terminated as exc:
            interrupted, exit_status = exc.signal_name, exc.exit_status
        except StudyError as exc:
            failure = exc
        finally:
            with _signals_held():
                try:
                    if todo:
                        driver.handle(sched.close(cancel=bool(interrupted or failure)))
                finally:
                    driver.flush(force=True)
                    bar.close()
        with _signals_held():
            run = _finish(
                store, study, driver, sched, reused, wall0, started, interrupted, failure, report
            )
            if repaired:
                store.write_info(cases_repaired=repaired)
                run = dataclasses.replace(run, cases_repaired=repaired)
    if interrupted:
        raise StudyInterrupted(run, exit_status)
    if failure is not None:
        if driver.computed or reused:
            raise type(failure)(f"{failure}; {run.resume_hint}")
        raise failure
    return run


def _finish(
    store: StudyStore,
    study: Study,
    driver: _Driver,
    sched: Scheduler,
    reused: int,
    wall0: float,
    started: str,
    interrupted: str | None,
    failure: StudyError | None,
    report: bool,
) -> StudyRun:
    counts = store.counts()
    wall = time.monotonic() - wall0
    state = "complete" if counts["pending"] == 0 else ("interrupted" if interrupted else "partial")
    if failure is not None:
        state = "stopped"
    info = store.info
    entry = {
        "started": started,
        "finished": _now(),
        "scheduler": sched.describe(),
        "computed": driver.computed,
        "reused": reused,
        "failed": driver.failed,
        "retried": driver.retried,
        "wall_time_s": round(wall, 3),
        "cases_per_s": round(driver.computed / wall, 3) if wall > 0 else None,
        "state": state,
    }
    if interrupted:
        entry["interrupted_by"] = interrupted
    if failure is not None:
        entry["error"] = str(failure)
    store.write_info(
        state=state,
        cases_ok=counts["ok"],
        cases_failed=counts["failed"],
        cases_pending=counts["pending"],
        cases_computed_this_run=driver.computed,
        cases_reused=reused,
        cases_failed_this_run=driver.failed,
        cases_retried_this_run=driver.retried,
        runs=[*info.get("runs", []), entry],
    )
    report_path = None
    if report:
        from frictionstage.study.report import write_report

        try:
            report_path = write_report(store.path)
        except Exception as exc:  # noqa: BLE001 - the results are safe; say so and go on
            driver.progress.note(f"study: the report could not be written ({exc})")
    store.record_files()
    return StudyRun(
        store=store.path,
        cases_total=study.n_cases,
        cases_ok=counts["ok"],
        cases_failed=counts["failed"],
        cases_pending=counts["pending"],
        cases_computed_this_run=driver.computed,
        cases_reused=reused,
        cases_failed_this_run=driver.failed,
        cases_retried=driver.retried,
        wall_time_s=wall,
        scheduler=sched.describe(),
        report=report_path if report_path is not None else None,
        interrupted=interrupted,
        failure_reasons=tuple(store.failure_reasons()) if counts["failed"] else (),
    )
