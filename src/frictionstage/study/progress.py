"""Progress of a study: a bar on a terminal, a log line every few seconds otherwise, or
what the caller asks for (the contract of :mod:`frictionstage.progress`).

The rate and the ETA come from what the cases measurably cost, never from the time before
the first result (starting the workers, compiling the core: half a minute that a rate over
the whole run would spread over the first cases, predicting a run of 2 min to take 28).
Until a few cases have come in after the first one, the rate is the workers' count over the
mean measured cost of a case (its run in the worker plus the per-case overhead, reported by
the driver through :meth:`Progress.measured`); from then on it is the throughput since the
first result, which also counts what the workers and the driver spend between cases.
"""

from __future__ import annotations

import os
import sys
import time
from typing import IO, Any

__all__ = ["Progress"]

#: Cases per worker after the first result from which the measured throughput sets the rate.
THROUGHPUT_CASES_PER_WORKER = 2


def _eta(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "?"
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


class Progress:
    """Done/total, rate and ETA of a study.

    Parameters
    ----------
    total : int
        Cases in the study.
    done : int
        Cases already finished when this run starts (reused).
    bar : bool or None
        Show a tqdm bar (None: when ``stream`` is a terminal); otherwise a log line every
        ``interval`` seconds.
    interval : float
        Seconds between log lines [s].
    stream : file, optional
        Where to write (default standard error).
    report : callable, optional
        ``report(done, total)`` after every update.
    clock : callable, optional
        Seconds of a monotonic clock (default :func:`time.monotonic`).
    """

    @classmethod
    def from_spec(cls, progress: Any, total: int, done: int = 0, *, interval: float = 5.0):
        """The study's progress for a ``progress=`` argument (:mod:`frictionstage.progress`):
        None (a bar on a terminal, else log lines), True/``"bar"``, ``"log"``,
        False/``"none"`` (nothing but the closing line) or ``report(done, total)``."""
        from frictionstage.progress import PROGRESS_CHOICES, ProgressMeter

        if isinstance(progress, str) and progress not in PROGRESS_CHOICES:
            from frictionstage.params import ParameterError

            raise ParameterError(
                f"progress: unknown choice {progress!r}; valid: {', '.join(PROGRESS_CHOICES)}"
            )
        if progress in (None, "auto"):
            return cls(total, done, interval=interval)
        if progress is True or progress == "bar":
            return cls(total, done, bar=True, interval=interval)
        if progress == "log":
            return cls(total, done, bar=False, interval=interval)
        if progress is False or progress == "none":
            return cls(total, done, bar=False, interval=float("inf"))
        if isinstance(progress, ProgressMeter):
            report = lambda d, t: progress.update(d)  # noqa: E731
        elif callable(progress):
            report = progress
        else:
            from frictionstage.params import ParameterError

            raise ParameterError(f"progress: expected a choice or a callable, got {progress!r}")
        return cls(total, done, bar=False, interval=float("inf"), report=report)

    def __init__(
        self,
        total: int,
        done: int = 0,
        *,
        bar: bool | None = None,
        interval: float = 5.0,
        stream: IO[str] | None = None,
        report: Any = None,
        clock: Any = None,
    ) -> None:
        self._report = report
        self._clock = clock if clock is not None else time.monotonic
        self._first: tuple[float, int] | None = None  # (time, done) at the first result
        self._cost_sum = 0.0
        self._cost_count = 0
        self._workers = 1
        self.total = total
        self.start_done = done
        self.done = done
        self.failed = 0
        self.interval = interval
        self.stream = stream if stream is not None else sys.stderr
        if bar is None:
            bar = bool(getattr(self.stream, "isatty", lambda: False)())
        self._t0 = self._clock()
        self._last_log = self._t0
        self._bar: Any = None
        if bar:
            from tqdm import tqdm

            # a terminal that reports no width (some ptys) would get an empty bar
            try:
                width = os.get_terminal_size(self.stream.fileno()).columns
            except (AttributeError, OSError, ValueError):
                width = 0
            # tqdm's own rate and ETA would count the start-up: the bar shows ours
            self._bar = tqdm(
                total=total, initial=done, unit="case", desc="study", file=self.stream,
                dynamic_ncols=width > 0, ncols=None if width > 0 else 100,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                "[{elapsed}{postfix}]",
            )  # fmt: skip
            self._bar.set_postfix_str(self._status(), refresh=False)

    def measured(self, case_cost_s: float, workers: int) -> None:
        """A case computed in this run cost ``case_cost_s`` of a worker's time [s] (its run
        and the per-case overhead, not the compilation before it); ``workers`` run at once."""
        if case_cost_s >= 0.0:
            self._cost_sum += float(case_cost_s)
            self._cost_count += 1
        self._workers = max(1, int(workers))

    @property
    def rate(self) -> float:
        """Cases per second of this run: the throughput since the first result once a few
        cases came after it, else the workers over the mean measured case cost (0: nothing
        measured yet)."""
        if self._first is not None:
            t_first, done_first = self._first
            after = self.done - done_first
            elapsed = self._clock() - t_first
            if after >= THROUGHPUT_CASES_PER_WORKER * self._workers and elapsed > 0:
                return after / elapsed
        if self._cost_count and self._cost_sum > 0:
            return self._workers / (self._cost_sum / self._cost_count)
        return 0.0

    @property
    def eta_s(self) -> float:
        """Seconds until every case is done (inf: nothing measured yet) [s]."""
        left = self.total - self.done
        if left <= 0:
            return 0.0
        rate = self.rate
        return left / rate if rate > 0 else float("inf")

    def _status(self) -> str:
        failed = f", {self.failed} failed" if self.failed else ""
        return f"{self.rate:.3g} cases/s, ETA {_eta(self.eta_s)}{failed}"

    def line(self) -> str:
        pct = 100.0 * self.done / self.total if self.total else 100.0
        failed = f", {self.failed} failed" if self.failed else ""
        return (
            f"study: {self.done}/{self.total} cases ({pct:.1f}%){failed}, "
            f"{self.rate:.3g} cases/s, ETA {_eta(self.eta_s)}"
        )

    def update(self, finished: int, failed: int = 0) -> None:
        """``finished`` more cases are done, ``failed`` of them failed."""
        self.done += finished
        self.failed += failed
        if finished and self._first is None:
            self._first = (self._clock(), self.done)
        if self._report is not None:
            self._report(self.done, self.total)
        if self._bar is not None:
            if finished:
                self._bar.set_postfix_str(self._status(), refresh=False)
                self._bar.update(finished)
            return
        now = self._clock()
        if now - self._last_log >= self.interval:
            self._last_log = now
            print(self.line(), file=self.stream, flush=True)

    def note(self, message: str) -> None:
        """A line that does not disturb the bar."""
        if self._bar is not None:
            self._bar.write(message, file=self.stream)
        else:
            print(message, file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        else:
            print(self.line(), file=self.stream, flush=True)
