"""Compile the simulation cores ahead of time, in parallel (``frictionstage warmup``).

A core is compiled once per shape of model (:class:`frictionstage.engine.core.CoreConfig`) and then
cached on disk by numba: the first run of each shape costs tens of seconds of CPU, every
later process loads it in well under a second.  :func:`warm` compiles a list of shapes,
each in a process of its own and several at once, so that an installation (or a test
session, or a machine about to run a study) pays that cost before it computes, on every
core of the machine instead of one after the other.

The shapes are named (:data:`SHAPES`); each is a small problem whose run compiles its core.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

__all__ = ["SHAPES", "WarmResult", "warm", "problem_for"]

#: The package's core shapes by name: (what it covers, changes to the thesis problem).
SHAPES: dict[str, tuple[str, dict]] = {
    "thesis": (
        "3 actuators, the thesis's model: the thesis and regularized laws, every drive",
        {},
    ),
    "general": (
        "3 actuators, exact kinematics, nonlinear tripod or algebraic contact",
        {"model.kinematics": "exact"},
    ),
    "stick-slip": ("3 actuators, the stick-slip law", {"model.friction": "stick-slip"}),
    "lugre": ("3 actuators, the LuGre law", {"model.friction": "lugre"}),
    "preload": ("3 actuators, a preloaded stage", {"model.normal_contact": "preload"}),
    "4 actuators": ("4 actuators, the thesis's model", {"n_actuators": 4}),
    "5 actuators": ("5 actuators, the thesis's model", {"n_actuators": 5}),
    "6 actuators": ("6 actuators, the thesis's model", {"n_actuators": 6}),
    "bond graph": (
        "3 actuators, the equations of the stage's bond graph",
        {"model.equations": "bondgraph"},
    ),  # fmt: skip
}

#: What ``frictionstage warmup`` compiles by default.
DEFAULT_SHAPES = ("thesis", "general", "stick-slip", "lugre", "4 actuators")


@dataclass(frozen=True)
class WarmResult:
    """One shape's warm-up: its name, the CPU time it took [s] (loading or compiling) and
    the error text if it failed (empty otherwise)."""

    name: str
    cpu_s: float
    error: str = ""


def problem_for(name: str):
    """The problem whose run compiles the core of shape ``name`` (:data:`SHAPES`)."""
    from frictionstage.drive import EllipticalDrive
    from frictionstage.params import ParameterError
    from frictionstage.problem import Problem

    if name not in SHAPES:
        raise ParameterError(f"shape: unknown {name!r}; valid: {', '.join(SHAPES)}")
    changes = dict(SHAPES[name][1])
    problem = Problem.from_preset("thesis")
    n = changes.pop("n_actuators", 3)
    if n != 3:
        angles = [360.0 * k / n for k in range(n)]
        problem = problem.with_values({"parameters.actuator_angles_deg": angles})
        problem = problem.replace(drive=EllipticalDrive(tuple([60.0] * n)))
    return problem.with_values(changes) if changes else problem


def _warm_one(name: str) -> WarmResult:
    """Run one period of the shape's problem in this process (compiling its core)."""
    from frictionstage.stepping import Stepper

    t0 = time.process_time()
    try:
        problem = problem_for(name)
        Stepper(problem).advance(problem.period)
    except Exception as exc:  # noqa: BLE001 - reported per shape
        return WarmResult(name, time.process_time() - t0, f"{type(exc).__name__}: {exc}")
    return WarmResult(name, time.process_time() - t0)


def warm(
    names: Iterable[str] = DEFAULT_SHAPES,
    *,
    jobs: int | None = None,
    on_done: Callable[[WarmResult], None] | None = None,
) -> list[WarmResult]:
    """Compile the cores of the shapes ``names``, ``jobs`` processes at a time (default:
    the CPU count), each in a fresh process; returns one :class:`WarmResult` per shape in
    the order they finished (``on_done`` is called with each as it does)."""
    import multiprocessing

    from frictionstage.params import ParameterError

    names = list(dict.fromkeys(names))
    for name in names:
        if name not in SHAPES:
            raise ParameterError(f"shape: unknown {name!r}; valid: {', '.join(SHAPES)}")
    if jobs is None:
        jobs = os.cpu_count() or 1
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise ParameterError(f"jobs: must be a positive whole number, got {jobs!r}")
    out: list[WarmResult] = []
    if not names:
        return out
    # a fresh interpreter per shape: nothing compiled in this process is shared
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(names)), mp_context=ctx,
                             max_tasks_per_child=1) as pool:  # fmt: skip
        futures = [pool.submit(_warm_one, name) for name in names]
        for fut in as_completed(futures):
            result = fut.result()
            out.append(result)
            if on_done is not None:
                on_done(result)
    return out
