"""Samples of a stepper's calls: the :class:`Sampler` that the compiled loop fills at fixed
times, and the :class:`Recorder` that keeps a stepper's trajectory across its calls as a
labelled dataset.  :mod:`frictionstage.stepping` re-exports both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from frictionstage.params import ParameterError, check_number

if TYPE_CHECKING:
    from frictionstage.stepping import Stepper

__all__ = ["Sampler", "Recorder"]


class Sampler:
    """Samples at ``t0 + k interval`` from the dense output, handed over in chunks.

    Parameters
    ----------
    t0 : float
        Time of sample 0 [s].
    interval : float
        Sample interval [s].
    capacity : int
        Samples per chunk.
    on_chunk : callable
        ``on_chunk(t, y, mode)`` with the chunk's arrays (copies).
    """

    def __init__(
        self,
        t0: float,
        interval: float,
        capacity: int,
        on_chunk: Callable[[np.ndarray, np.ndarray, np.ndarray], None],
    ) -> None:
        self.t0 = float(t0)
        self.interval = float(interval)
        self.capacity = int(capacity)
        self.on_chunk = on_chunk
        self._buffers: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def buffers(self, layout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._buffers is None:
            self._buffers = (
                np.empty(self.capacity),
                np.empty((self.capacity, layout.n_total)),
                np.empty((self.capacity, layout.n_actuators), dtype=np.int64),
            )
        return self._buffers

    def take(self, n: int) -> None:
        t, y, mode = self._buffers  # type: ignore[misc]
        self.on_chunk(t[:n].copy(), y[:n].copy(), mode[:n].copy())


class Recorder(Sampler):
    """The trajectory of a :class:`~frictionstage.stepping.Stepper`'s calls, sampled every
    ``interval`` from its dense output, as a labelled Dataset (:meth:`to_dataset`).

    Sample 0 is the stepper's state when the recorder is made; each call given
    ``sampler=recorder`` adds the samples of its span (calls without it leave a gap).

    Examples
    --------
    >>> from frictionstage import Problem, Stepper
    >>> s = Stepper(Problem.from_preset("thesis"))
    >>> rec = s.recorder(1e-4)
    >>> for _ in range(3):
    ...     s.advance_cycles(1, sampler=rec)
    >>> rec.to_dataset().sizes["time"]
    31
    """

    def __init__(self, stepper: Stepper, interval: float, *, capacity: int = 4096) -> None:
        interval = check_number("interval", interval, "positive")
        if interval < 1e-12 * max(stepper.period, 1e-300):
            raise ParameterError(f"interval: {interval} s is too fine for the drive period")
        super().__init__(stepper.time, interval, capacity, self._keep)
        self._owner = id(stepper)
        self._problem = stepper.problem
        self._parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.next_index = 0
        self._keep(np.array([stepper.time]), stepper._y_end[None, :].copy(),
                   stepper._mode_end[None, :].copy())  # fmt: skip

    def resume(self, stepper: Stepper) -> None:
        """Before a call of ``stepper`` that records: refuse another stepper; after a gap
        (calls that did not record), go on at the first grid time after the stepper's, and
        take its state now if that lies on the grid."""
        if id(stepper) != self._owner:
            raise ParameterError("sampler: this recorder belongs to another stepper")
        k_now = (stepper.time - self.t0) / self.interval
        if self.next_index > k_now + 1e-9:
            return
        k = math.floor(k_now + 1e-9)
        if abs(k_now - k) <= 1e-9 * max(1.0, k_now):
            self.next_index = k
            self._keep(np.array([self.t0 + k * self.interval]), stepper._y_end[None, :].copy(),
                       stepper._mode_end[None, :].copy())  # fmt: skip
        else:
            self.next_index = k + 1

    def _keep(self, t: np.ndarray, y: np.ndarray, mode: np.ndarray) -> None:
        self._parts.append((t, y, mode))
        self.next_index += len(t)

    def to_dataset(self):
        """The samples so far: time [s], pose, velocities, and per actuator the normal
        contact forces, tip heights and lateral tip positions, with units and long names
        (as :func:`frictionstage.simulate.sample_variables`; no element voltages: the drive
        may have changed between calls), the contact states, and the problem
        (``attrs["problem"]``)."""
        import xarray as xr

        from frictionstage.simulate import sample_variables

        t = np.concatenate([p[0] for p in self._parts])
        y = np.concatenate([p[1] for p in self._parts])
        mode = np.concatenate([p[2] for p in self._parts])
        params, model = self._problem.parameters, self._problem.model
        data = sample_variables(t, y, mode, params, model)
        data["contact"] = (
            ("time", "actuator"),
            mode,
            {"long_name": "contact: 0 free, 1 slip, 2 stick", "units": "1"},
        )
        ds = xr.Dataset(
            data,
            coords={
                "time": ("time", t, {"units": "s", "long_name": "time"}),
                "actuator": np.arange(1, params.n_actuators + 1),
                "xy": ["x", "y"],
            },
        )
        ds.attrs["problem"] = self._problem.to_toml_string()
        ds.attrs["sample_interval_s"] = self.interval
        return ds
