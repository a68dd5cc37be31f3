"""Progress of a study: a bar on a terminal, a log line every few seconds otherwise, or
what the caller asks for (the contract of :mod:`frictionstage.progress`)."""

from __future__ import annotations

import os
import sys
import time
from typing import IO, Any

__all__ = ["Progress"]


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
    ) -> None:
        self._report = report
        self.total = total
        self.start_done = done
        self.done = done
        self.failed = 0
        self.interval = interval
        self.stream = stream if stream is not None else sys.stderr
        if bar is None:
            bar = bool(getattr(self.stream, "isatty", lambda: False)())
        self._t0 = time.monotonic()
        self._last_log = self._t0
        self._bar: Any = None
        if bar:
            from tqdm import tqdm

            # a terminal that reports no width (some ptys) would get an empty bar
            try:
                width = os.get_terminal_size(self.stream.fileno()).columns
            except (AttributeError, OSError, ValueError):
                width = 0
            self._bar = tqdm(
                total=total, initial=done, unit="case", desc="study", file=self.stream,
                dynamic_ncols=width > 0, ncols=None if width > 0 else 100, smoothing=0.1,
            )  # fmt: skip

    @property
    def rate(self) -> float:
        """Cases per second computed in this run."""
        elapsed = time.monotonic() - self._t0
        return (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0

    def line(self) -> str:
        rate = self.rate
        left = self.total - self.done
        eta = left / rate if rate > 0 else float("inf")
        pct = 100.0 * self.done / self.total if self.total else 100.0
        failed = f", {self.failed} failed" if self.failed else ""
        return (
            f"study: {self.done}/{self.total} cases ({pct:.1f}%){failed}, {rate:.3g} cases/s, "
            f"ETA {_eta(eta) if left else '0 s'}"
        )

    def update(self, finished: int, failed: int = 0) -> None:
        """``finished`` more cases are done, ``failed`` of them failed."""
        self.done += finished
        self.failed += failed
        if self._report is not None:
            self._report(self.done, self.total)
        if self._bar is not None:
            if finished:
                self._bar.update(finished)
                if self.failed:
                    self._bar.set_postfix(failed=self.failed, refresh=False)
            return
        now = time.monotonic()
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
