"""The model's prediction of an experiment: the problem run with the experiment's drive
(or schedule), read at its channels' samples, cycles or velocity windows
(:func:`predict`), and as one vector in the order of the measurements
(:func:`model_vector`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from frictionstage.identify.experiments import Experiment
from frictionstage.problem import Problem

__all__ = ["predict", "model_vector", "experiment_names"]

#: Grids of at least this many uniformly spaced times are sampled from the dense output in
#: one call instead of stepping to each time.
_DENSE_MIN = 64


def _pose_table(
    problem: Problem, times: np.ndarray, schedule: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    """The pose at each of the sorted ``times`` [s] of a run from rest: (times, (n, 3));
    through the segments of ``schedule`` if given."""
    from frictionstage.stepping import Stepper

    if schedule is not None:
        return times, _scheduled_poses(problem, times, schedule)
    stepper = Stepper(problem)
    poses = np.zeros((len(times), 3))
    positive = times > 0.0
    ts = times[positive]
    if ts.size == 0:
        return times, poses
    dt = float(ts[0]) if ts.size == 1 else float(np.min(np.diff(ts)))
    k = ts / dt
    uniform = ts.size >= _DENSE_MIN and np.all(np.abs(k - np.round(k)) <= 1e-9 * np.maximum(k, 1))
    if uniform:
        rec = stepper.recorder(dt, capacity=min(8192, int(round(k[-1])) + 2))
        stepper.advance_to(float(ts[-1]), sampler=rec)
        ds = rec.to_dataset()
        grid = np.round(np.asarray(ds["time"].values) / dt).astype(np.int64)
        where = np.searchsorted(grid, np.round(k).astype(np.int64))
        table = np.stack([ds["x_m"].values, ds["y_m"].values, ds["theta_rad"].values], axis=1)
        poses[positive] = table[where]
        return times, poses
    out = []
    for t in ts:
        stepper.advance_to(float(t))
        out.append(stepper.pose)
    poses[positive] = np.asarray(out)
    return times, poses


def _scheduled_poses(problem: Problem, times: np.ndarray, schedule: Any) -> np.ndarray:
    """The pose at each of the sorted ``times`` [s] of a run from rest through the
    segments of ``schedule`` (the drive changed at each boundary)."""
    from frictionstage.stepping import Stepper

    plan = schedule.plan(problem)
    stepper = Stepper(problem.replace(drive=plan[0][1]))
    bounds = np.cumsum([d for d, _ in plan])
    poses = np.zeros((len(times), 3))
    segment = 0
    for i, t in enumerate(times):
        if t <= 0.0:
            continue
        while segment < len(plan) - 1 and bounds[segment] < t:
            if bounds[segment] > stepper.time:
                stepper.advance_to(float(bounds[segment]))
            segment += 1
            stepper.set_drive(plan[segment][1])
        if t > stepper.time:
            stepper.advance_to(float(t))
        poses[i] = stepper.pose
    return poses


def predict(problem: Problem, experiment: Experiment) -> dict[str, dict[str, np.ndarray]]:
    """The model's values of every channel of ``experiment`` with ``problem``.

    Returns
    -------
    dict
        ``{channel name: {value column: array}}``, SI units.

    Raises
    ------
    SimulationError
        When the run cannot be integrated.
    """
    times, poses = _pose_table(problem, experiment.times(), experiment.schedule)

    def pose_at(t: np.ndarray) -> np.ndarray:
        idx = np.searchsorted(times, t)
        idx = np.clip(idx, 0, len(times) - 1)
        return poses[idx]

    period = problem.period
    return {c.name: c.model_values(pose_at, period) for c in experiment.channels}


def model_vector(problem: Problem, experiment: Experiment) -> np.ndarray:
    """:func:`predict` flattened in the order of :meth:`Experiment.measured`."""
    pred = predict(problem, experiment)
    return np.concatenate([pred[c.name][col] for c in experiment.channels for col in c.values])


def experiment_names(experiments: Sequence[Experiment]) -> list[str]:
    return [e.name for e in experiments]
