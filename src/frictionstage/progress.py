"""One progress contract for every long operation: a run, the stepper, the closed loop and
studies.

Each of them takes ``progress=``, one of:

- ``None``: a bar when standard error is a terminal, else nothing (the default of the
  command line's ``--progress auto``);
- ``False`` or ``"none"``: nothing;
- ``True`` or ``"bar"``: a tqdm bar on standard error;
- ``"log"``: a line on standard error every few seconds (for logs and CI);
- a callable ``report(done, total)``: called as the work goes on (``done`` and ``total``
  in the operation's unit: simulated seconds, cycles or cases);
- a :class:`ProgressMeter`.

:func:`progress_meter` turns any of them into a :class:`ProgressMeter`.

Examples
--------
>>> seen = []
>>> meter = progress_meter(lambda done, total: seen.append((done, total)), total=2.0)
>>> meter.update(1.0); meter.update(2.0); meter.close()
>>> seen
[(1.0, 2.0), (2.0, 2.0)]
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import IO, Any

from frictionstage.params import ParameterError

__all__ = [
    "PROGRESS_CHOICES",
    "ProgressMeter",
    "NoProgress",
    "BarProgress",
    "LogProgress",
    "CallbackProgress",
    "progress_meter",
]

#: The names a ``progress=`` may be given by (and the command line's ``--progress``).
PROGRESS_CHOICES = ("auto", "none", "bar", "log")


class ProgressMeter:
    """The contract: :meth:`update` with the work done so far (absolute, in the
    operation's unit), :meth:`note` for a message that does not break a bar, and
    :meth:`close` once at the end.  This base class shows nothing."""

    total: float = 0.0

    def update(self, done: float) -> None:
        """The work done so far [the operation's unit]."""

    def note(self, message: str) -> None:
        """A message for the user (standard error)."""
        print(message, file=sys.stderr, flush=True)

    def close(self) -> None:
        """The operation is over."""


class NoProgress(ProgressMeter):
    """Shows nothing (notes still go to standard error)."""

    def __init__(self, total: float = 0.0) -> None:
        self.total = float(total)


class CallbackProgress(ProgressMeter):
    """Calls ``report(done, total)`` on every update."""

    def __init__(self, report: Callable[[float, float], Any], total: float) -> None:
        self.report = report
        self.total = float(total)

    def update(self, done: float) -> None:
        self.report(done, self.total)


class BarProgress(ProgressMeter):
    """A tqdm bar on ``stream`` (default standard error)."""

    def __init__(
        self, total: float, *, unit: str = "", desc: str = "", stream: IO[str] | None = None
    ) -> None:
        from tqdm import tqdm

        self.total = float(total)
        self._bar = tqdm(
            total=total, unit=unit, unit_scale=True, desc=desc, leave=False,
            file=stream if stream is not None else sys.stderr,
        )  # fmt: skip

    def update(self, done: float) -> None:
        self._bar.update(done - self._bar.n)

    def note(self, message: str) -> None:
        self._bar.write(message, file=sys.stderr)

    def close(self) -> None:
        self._bar.close()


class LogProgress(ProgressMeter):
    """A line ``desc: done/total unit (pct), ETA`` every ``interval`` seconds, and at the
    end."""

    def __init__(
        self,
        total: float,
        *,
        unit: str = "",
        desc: str = "",
        interval: float = 5.0,
        stream: IO[str] | None = None,
    ) -> None:
        self.total = float(total)
        self.unit = unit
        self.desc = desc
        self.interval = float(interval)
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0.0
        self._t0 = time.monotonic()
        self._last = self._t0

    def line(self) -> str:
        elapsed = time.monotonic() - self._t0
        pct = 100.0 * self.done / self.total if self.total else 100.0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = self.total - self.done
        eta = f"{left / rate:.0f} s" if rate > 0 else "?"
        return f"{self.desc}: {self.done:g}/{self.total:g} {self.unit} ({pct:.1f}%), ETA {eta}"

    def update(self, done: float) -> None:
        self.done = float(done)
        now = time.monotonic()
        if now - self._last >= self.interval:
            self._last = now
            print(self.line(), file=self.stream, flush=True)

    def note(self, message: str) -> None:
        print(message, file=self.stream, flush=True)

    def close(self) -> None:
        print(self.line(), file=self.stream, flush=True)


def progress_meter(
    progress: Any,
    *,
    total: float,
    unit: str = "",
    desc: str = "",
    auto: bool | None = None,
) -> ProgressMeter:
    """The :class:`ProgressMeter` for a ``progress=`` argument (see the module docstring).

    Parameters
    ----------
    progress : None, bool, str, callable or ProgressMeter
        What the caller asked for.
    total : float
        The work to do [``unit``].
    unit, desc : str
        The unit of the work (``"s"``, ``"cycle"``, ``"case"``) and the label.
    auto : bool, optional
        What ``None`` means (default: a bar when standard error is a terminal).

    Raises
    ------
    ParameterError
        For anything else, naming the valid choices.
    """
    if isinstance(progress, ProgressMeter):
        if not progress.total:
            progress.total = float(total)
        return progress
    if isinstance(progress, str):
        if progress not in PROGRESS_CHOICES:
            raise ParameterError(
                f"progress: unknown choice {progress!r}; valid: {', '.join(PROGRESS_CHOICES)}, "
                "True/False, a callable report(done, total) or a ProgressMeter"
            )
        progress = {"auto": None, "none": False, "bar": True}.get(progress, progress)
    if progress is None:
        progress = sys.stderr.isatty() if auto is None else auto
    if progress == "log":
        return LogProgress(total, unit=unit, desc=desc)
    if progress is True:
        return BarProgress(total, unit=unit, desc=desc)
    if progress is False:
        return NoProgress(total)
    if callable(progress):
        return CallbackProgress(progress, total)
    raise ParameterError(
        f"progress: expected None, True/False, one of {', '.join(PROGRESS_CHOICES)}, a "
        f"callable report(done, total) or a ProgressMeter, got {progress!r}"
    )
