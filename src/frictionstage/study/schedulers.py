"""Where a study's jobs run: a local process pool of its own, or a dask.distributed cluster.

A scheduler takes :class:`~frictionstage.study.worker.Job` objects (:meth:`Scheduler.submit`)
and reports what happened through :meth:`Scheduler.poll`: a finished case
(:class:`CaseDone`), a finished job (:class:`JobDone`) or a job whose worker died
(:class:`JobLost`, naming the case that was running when the pool knows it).  Retrying is the
driver's business (:mod:`frictionstage.study.run`).

:class:`LocalPool`
    Worker processes started by the study (``spawn``), one job at a time each, every case's
    result sent back as soon as it is known, so a killed worker loses only the case it was
    running, and the pool knows which one that was.  A dead worker is replaced.  The workers
    ignore Ctrl-C (the driver stops them), and die with the driver (``PR_SET_PDEATHSIG`` on
    Linux, and the end of their pipe everywhere), so none is left behind.
:class:`DaskScheduler`
    A ``dask.distributed`` cluster: a ``LocalCluster`` the study starts (``dask-local``) or a
    running scheduler at an address.  A job is one dask task.  The scheduler reruns a task
    whose worker died, up to its ``distributed.scheduler.allowed-failures``; after that the
    task fails with ``KilledWorker`` and the driver splits or fails it.
:class:`InlineScheduler`
    No workers: each job runs in the driver's own process when it polls (``inline``), one
    after the other; for small work whose cost is below a worker's start-up, and for
    debugging (a failure's traceback is the driver's).
"""

from __future__ import annotations

import collections
import contextlib
import logging
import multiprocessing as mp
import os
import signal
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any

from frictionstage.params import ParameterError
from frictionstage.study.worker import Job, run_job

__all__ = [
    "CaseDone",
    "JobDone",
    "JobLost",
    "Scheduler",
    "LocalPool",
    "DaskScheduler",
    "InlineScheduler",
    "StudyError",
    "NoWorkersError",
    "make_scheduler",
    "SCHEDULERS",
]

#: The named schedulers; anything else is taken as the address of a dask scheduler.
SCHEDULERS = ("local", "dask-local", "inline")


class StudyError(RuntimeError):
    """The study cannot go on (the message says why and what to do)."""


class NoWorkersError(StudyError):
    """No worker has been available for longer than the timeout."""


@dataclass(frozen=True)
class CaseDone:
    task_id: int
    result: dict[str, Any]


@dataclass(frozen=True)
class JobDone:
    task_id: int
    results: tuple[dict[str, Any], ...] = ()


@dataclass(frozen=True)
class JobLost:
    """The worker running a job died.

    Attributes
    ----------
    task_id : int
        The job.
    suspect : int or None
        The case that was running (None if the scheduler cannot tell).
    deaths : int
        How many worker deaths this stands for (a dask task fails only after the cluster
        has rerun it ``allowed-failures`` times).
    reason : str
        What happened, in words.
    """

    task_id: int
    suspect: int | None
    deaths: int
    reason: str


Event = CaseDone | JobDone | JobLost


class Scheduler:
    """The contract of a scheduler (see the module docstring).

    A scheduler must implement :meth:`start` (raise :class:`StudyError` when it cannot get
    workers), :meth:`n_workers`, :meth:`submit`, :meth:`poll` (return within about
    ``timeout`` seconds) and :meth:`close` (stop everything it started; with ``cancel``,
    drop the jobs still running, and return the events that were still waiting).
    """

    name = "scheduler"

    def start(self) -> None:
        raise NotImplementedError

    def n_workers(self) -> int:
        raise NotImplementedError

    def submit(self, job: Job) -> None:
        raise NotImplementedError

    def poll(self, timeout: float) -> list[Event]:
        raise NotImplementedError

    def close(self, *, cancel: bool = False) -> list[Event]:
        raise NotImplementedError

    def describe(self) -> str:
        return self.name

    def window(self) -> int:
        """How many jobs to keep submitted (the driver's bound on work in flight)."""
        return max(2, 2 * self.n_workers())


# ---------------------------------------------------------------------------- local pool
def _die_with_parent(parent_pid: int) -> None:
    """Ask Linux to SIGKILL this process when its parent dies (no orphans)."""
    with contextlib.suppress(Exception):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


@contextlib.contextmanager
def _sigint_ignored():
    """Start a worker with SIGINT ignored: the disposition survives exec, and Python leaves
    an ignored SIGINT alone, so a Ctrl-C to the whole process group never reaches the worker,
    not even while it imports."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _worker_main(conn: Connection, parent_pid: int) -> None:
    """A local pool worker: run the jobs it is sent, reporting each case at once."""
    _die_with_parent(parent_pid)
    # Ctrl-C reaches the whole process group: the driver keeps what is finished and stops
    # the workers itself (SIGINT is ignored from the start, see _sigint_ignored).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import frictionstage.study.results  # noqa: F401 - the imports, before saying ready

    try:
        conn.send(("ready", os.getpid()))
        while True:
            try:
                job = conn.recv()
            except (EOFError, OSError):
                return
            if job is None:
                return
            run_job(job, emit=lambda r, tid=job.task_id: conn.send(("case", tid, r)))
            conn.send(("done", job.task_id))
    except (BrokenPipeError, EOFError, OSError):
        return


def _exit_reason(exitcode: int | None) -> str:
    if exitcode is None:
        return "did not exit"
    if exitcode < 0:
        try:
            return f"was killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"was killed by signal {-exitcode}"
    return f"exited with code {exitcode}"


@dataclass
class _Slot:
    process: Any
    conn: Connection
    started: float
    ready: bool = False
    job: Job | None = None
    reported: int = 0
    pid: int | None = None
    alive: bool = True


@dataclass
class LocalPool(Scheduler):
    """Worker processes of the study's own (see the module docstring).

    Parameters
    ----------
    workers : int
        Number of worker processes.
    start_timeout : float
        Seconds to wait for the first worker to be ready before giving up [s].
    """

    workers: int = 1
    start_timeout: float = 60.0
    name: str = "local"
    _slots: list[_Slot] = field(default_factory=list)
    _queue: collections.deque = field(default_factory=collections.deque)
    _ctx: Any = None
    _failed_starts: int = 0
    _closing: bool = False
    _started_at: float = 0.0
    _last_start_failure: str = ""

    def start(self) -> None:
        self._ctx = mp.get_context("spawn")
        self._started_at = time.monotonic()
        for _ in range(self.workers):
            self._slots.append(self._spawn())

    def _spawn(self) -> _Slot:
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(
            target=_worker_main,
            args=(child, os.getpid()),
            name="frictionstage-study-worker",
            daemon=True,
        )
        with _sigint_ignored():
            proc.start()
        child.close()
        return _Slot(proc, parent, time.monotonic(), pid=proc.pid)

    def describe(self) -> str:
        return f"local process pool, {self.workers} worker{'s' if self.workers != 1 else ''}"

    def n_workers(self) -> int:
        return sum(1 for s in self._slots if s.alive)

    def n_ready(self) -> int:
        return sum(1 for s in self._slots if s.alive and s.ready)

    def submit(self, job: Job) -> None:
        self._queue.append(job)
        self._dispatch()

    def _dispatch(self) -> None:
        for slot in self._slots:
            if not self._queue:
                return
            if slot.alive and slot.ready and slot.job is None:
                job = self._queue.popleft()
                try:
                    slot.conn.send(job)
                except (BrokenPipeError, OSError):
                    self._queue.appendleft(job)
                    continue
                slot.job, slot.reported = job, 0

    def _drain(self, slot: _Slot, events: list[Event]) -> None:
        """Every message the worker has sent, before looking at whether it lives."""
        while True:
            try:
                if not slot.conn.poll():
                    return
                kind, *rest = slot.conn.recv()
            except (EOFError, OSError):
                return
            if kind == "ready":
                slot.ready = True
                self._failed_starts = 0
            elif kind == "case":
                events.append(CaseDone(rest[0], rest[1]))
                slot.reported += 1
            elif kind == "done":
                events.append(JobDone(rest[0]))
                slot.job = None

    def poll(self, timeout: float) -> list[Event]:
        self._dispatch()
        waitables: list[Any] = []
        for s in self._slots:
            if s.alive:
                waitables += [s.conn, s.process.sentinel]
        if waitables:
            wait(waitables, timeout)
        else:
            time.sleep(timeout)
        events: list[Event] = []
        for i, slot in enumerate(self._slots):
            if not slot.alive:
                continue
            self._drain(slot, events)
            if slot.process.is_alive():
                continue
            slot.process.join(0)
            self._drain(slot, events)
            slot.alive = False
            reason = f"worker process {slot.pid} {_exit_reason(slot.process.exitcode)}"
            slot.conn.close()
            if slot.job is not None:
                cases = slot.job.cases
                suspect = cases[slot.reported][0] if slot.reported < len(cases) else None
                events.append(JobLost(slot.job.task_id, suspect, 1, reason))
            elif not slot.ready:
                self._failed_starts += 1
                self._last_start_failure = reason
            if not self._closing:
                if self._failed_starts >= 3 * max(1, self.workers):
                    raise StudyError(
                        f"the local worker processes exit as they start ({reason}); "
                        "run `python -c 'import frictionstage.study.results'` to see why"
                    )
                self._slots[i] = self._spawn()
        if self.n_ready() == 0 and time.monotonic() - self._started_at > self.start_timeout:
            if not any(s.ready for s in self._slots):
                raise NoWorkersError(
                    f"no local worker process became ready within {self.start_timeout:g} s"
                    + (f" (last: {self._last_start_failure})" if self._last_start_failure else "")
                )
        self._dispatch()
        return events

    def close(self, *, cancel: bool = False) -> list[Event]:
        self._closing = True
        events: list[Event] = []
        for slot in self._slots:
            if slot.alive:
                self._drain(slot, events)
        for slot in self._slots:
            if not slot.alive:
                continue
            if slot.job is None or not cancel:
                with contextlib.suppress(OSError):
                    slot.conn.send(None)
        deadline = time.monotonic() + (2.0 if cancel else 30.0)
        for slot in self._slots:
            if not slot.alive:
                continue
            if cancel and slot.job is not None:
                slot.process.terminate()
            slot.process.join(max(0.0, deadline - time.monotonic()))
            if slot.process.is_alive():
                slot.process.kill()
                slot.process.join(2.0)
            with contextlib.suppress(OSError):
                slot.conn.close()
            slot.alive = False
        self._queue.clear()
        return events


# ---------------------------------------------------------------------------- inline
@dataclass
class InlineScheduler(Scheduler):
    """Jobs run in the calling process, one at a time, when :meth:`poll` is called."""

    name: str = "inline"
    _queue: collections.deque = field(default_factory=collections.deque)

    def start(self) -> None:
        return None

    def describe(self) -> str:
        return "inline (in this process)"

    def n_workers(self) -> int:
        return 1

    def window(self) -> int:
        return 1

    def submit(self, job: Job) -> None:
        self._queue.append(job)

    def poll(self, timeout: float) -> list[Event]:
        if not self._queue:
            time.sleep(min(timeout, 0.01))
            return []
        job = self._queue.popleft()
        return [JobDone(job.task_id, tuple(run_job(job)))]

    def close(self, *, cancel: bool = False) -> list[Event]:
        self._queue.clear()
        return []


# ---------------------------------------------------------------------------- dask
def _dask():
    try:
        import dask
        import distributed
    except ImportError:
        raise ParameterError(
            "--scheduler: dask.distributed is not installed; pip install "
            "'frictionstage[distributed]'"
        ) from None
    return dask, distributed


def _ignore_sigint_plugin() -> Any:
    """A dask worker plugin: Ctrl-C in the driver's terminal reaches the LocalCluster's
    workers too (one process group); the driver stops them itself."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class IgnoreSigint(WorkerPlugin):
        name = "frictionstage-ignore-sigint"

        def setup(self, worker: Any) -> None:
            import threading

            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    return IgnoreSigint()


class DaskScheduler(Scheduler):
    """Jobs as tasks on a dask.distributed cluster (see the module docstring).

    Parameters
    ----------
    address : str or None
        A running scheduler (``tcp://host:8786``), or None to start a ``LocalCluster``.
    workers : int
        Workers of the ``LocalCluster`` (one thread each).
    timeout : float
        Seconds to wait for the scheduler and for a first worker [s].
    allowed_failures : int
        Reruns of a task whose worker died, for the ``LocalCluster`` (a running
        cluster keeps its own setting).
    """

    def __init__(
        self,
        address: str | None,
        workers: int = 1,
        *,
        timeout: float = 60.0,
        allowed_failures: int = 2,
    ) -> None:
        self.address = address
        self.workers = workers
        self.timeout = timeout
        self.allowed_failures = allowed_failures
        self.name = "dask-local" if address is None else address
        self._client: Any = None
        self._cluster: Any = None
        self._futures: dict[Any, Job] = {}
        self._n_workers = 0
        self._n_checked = 0.0

    def describe(self) -> str:
        if self.address is None:
            return f"dask LocalCluster, {self.workers} worker{'s' if self.workers != 1 else ''}"
        return f"dask scheduler at {self.address}, {self.n_workers()} workers"

    def start(self) -> None:
        dask, distributed = _dask()
        if self.address is None:
            # One task at a time per (one-thread) worker: a task queued on a worker that dies
            # is counted as a suspect too, so none waits there (a running cluster: set
            # DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION=1.0 on its scheduler).
            config = {
                "distributed.scheduler.allowed-failures": self.allowed_failures,
                "distributed.scheduler.worker-saturation": 1.0,
            }
            # Workers started now inherit an ignored SIGINT (see _sigint_ignored); the plugin
            # below keeps it so in workers the nannies start again later.
            with dask.config.set(config), _sigint_ignored():
                self._cluster = distributed.LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    scheduler_port=0,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                )
            self._client = distributed.Client(self._cluster, timeout=f"{self.timeout}s")
            self._client.register_plugin(_ignore_sigint_plugin())
        else:
            try:
                self._client = distributed.Client(self.address, timeout=f"{self.timeout}s")
            except (OSError, TimeoutError) as exc:
                raise StudyError(
                    f"cannot reach the dask scheduler at {self.address} within "
                    f"{self.timeout:g} s ({type(exc).__name__}); start one with "
                    f"`dask scheduler` and give its address to --scheduler"
                ) from None
        try:
            self._client.wait_for_workers(1, timeout=self.timeout)
        except (TimeoutError, OSError):
            where = self.address or "the LocalCluster"
            raise NoWorkersError(
                f"no dask worker joined the scheduler at {where} within {self.timeout:g} s; "
                f"start workers with `dask worker {self.address or 'ADDRESS'} --nthreads 1`"
            ) from None

    def n_workers(self) -> int:
        now = time.monotonic()
        if now - self._n_checked > 1.0:
            try:
                self._n_workers = len(self._client.nthreads())
            except Exception:  # noqa: BLE001 - the connection itself is checked in poll
                self._n_workers = 0
            self._n_checked = now
        return self._n_workers

    def window(self) -> int:
        # One job per worker: a worker holds no queued job that its death would count
        # against (dask blames every task a dead worker held, KilledWorker after
        # allowed-failures; a job takes about a second, the round trip milliseconds).
        return max(1, self.n_workers())

    def submit(self, job: Job) -> None:
        fut = self._client.submit(
            run_job, job, pure=False, key=f"frictionstage-study-{job.task_id}-{os.getpid()}"
        )
        self._futures[fut] = job

    def poll(self, timeout: float) -> list[Event]:
        _, distributed = _dask()
        if self._client.status not in ("running", "connecting", "newly-created"):
            raise StudyError(f"lost the connection to the dask scheduler ({self.name})")
        if not self._futures:
            time.sleep(timeout)
            return []
        try:
            done, _ = distributed.wait(
                list(self._futures), timeout=timeout, return_when="FIRST_COMPLETED"
            )
        except TimeoutError:
            return []
        events: list[Event] = []
        for fut in done:
            job = self._futures.pop(fut)
            if fut.status == "finished":
                events.append(JobDone(job.task_id, tuple(fut.result())))
                continue
            if fut.status == "cancelled":
                events.append(JobLost(job.task_id, None, 0, "the task was cancelled"))
                continue
            exc = fut.exception()
            if isinstance(exc, distributed.KilledWorker):
                allowed = int(getattr(exc, "allowed_failures", 0) or 0)
                suspect = job.cases[0][0] if len(job.cases) == 1 else None
                reason = "KilledWorker: the dask workers running it died"
                events.append(JobLost(job.task_id, suspect, allowed + 1, reason))
                continue
            raise StudyError(
                f"a dask task failed outside the cases ({type(exc).__name__}: {exc}); "
                "the workers need frictionstage installed, at the driver's version"
            )
        return events

    def close(self, *, cancel: bool = False) -> list[Event]:
        with contextlib.suppress(Exception):
            if cancel and self._futures and self._client is not None:
                self._client.cancel(list(self._futures), force=True)
        self._futures.clear()
        if self._client is not None:
            with contextlib.suppress(Exception):
                self._client.close(timeout=10)
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close(timeout=20)
        return []


def make_scheduler(
    scheduler: str, workers: int | None, *, timeout: float, retries: int
) -> Scheduler:
    """The scheduler named ``scheduler`` (``local``, ``dask-local``, ``inline`` or a dask
    address).

    Raises
    ------
    ParameterError
        ``--workers`` with a running cluster (its workers are its own), or a bad count.
    """
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise ParameterError(f"--workers: must be at least 1, got {workers}")
    n = workers if workers is not None else (os.cpu_count() or 1)
    if scheduler == "local":
        return LocalPool(workers=n, start_timeout=timeout)
    if scheduler == "inline":
        return InlineScheduler()
    if scheduler == "dask-local":
        _dask()
        return DaskScheduler(None, n, timeout=timeout, allowed_failures=retries)
    if not scheduler or scheduler.startswith("-"):
        raise ParameterError(
            f"--scheduler: expected local, dask-local, inline or a dask scheduler address, got "
            f"{scheduler!r}"
        )
    if workers is not None:
        raise ParameterError(
            f"--workers: the cluster at {scheduler} has its own workers; start more with "
            f"`dask worker {scheduler}`"
        )
    _dask()
    address = scheduler if "://" in scheduler else f"tcp://{scheduler}"
    return DaskScheduler(address, 0, timeout=timeout)
