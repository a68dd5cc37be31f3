"""Compile the simulation cores ahead of time, in parallel (``frictionstage warmup``).

Every configuration runs the same compiled loop; what is compiled per configuration is its
model (the right-hand side and contact functions of one shape,
:class:`frictionstage.engine.core.CoreConfig`), and the general model's event functions
once for every shape that needs them.  numba caches all of it on disk: the first process
compiles the loop (about 15 s of CPU) and a model (a few seconds), every later process loads
them in well under a second.  :func:`warm` compiles a list of shapes, each in a process of
its own: the first alone (it compiles the loop, which the others then load), the rest
several at once, so that an installation (or a test session, or a machine about to run a
study) pays that cost before it computes.

The shapes are named (:data:`SHAPES`); each is a small problem whose run compiles its model.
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
        "3 actuators, the thesis's model: the thesis law, an elliptical or DC drive",
        {},
    ),
    "regularized": (
        "3 actuators, the thesis's model with the regularized law",
        {"model.friction": "regularized"},
    ),
    "harmonic": (
        "3 actuators, the thesis's model with a drive of several harmonics",
        {"drive": "harmonic"},
    ),
    "samples": (
        "3 actuators, the thesis's model with a sampled drive",
        {"drive": "samples"},
    ),
    "general": (
        "3 actuators, the general model: every law of the package, exact kinematics, "
        "nonlinear tripod or algebraic contact, with the stick-slip events",
        {"model.friction": "stick-slip", "model.kinematics": "exact"},
    ),
    "stick-slip": (
        "3 actuators, the stick-slip law (the general model's core)",
        {"model.friction": "stick-slip"},
    ),
    "lugre": ("3 actuators, the LuGre law (the general model's core)", {"model.friction": "lugre"}),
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
DEFAULT_SHAPES = ("thesis", "general", "4 actuators")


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
    drive = changes.pop("drive", None)
    if drive is not None:
        problem = problem.replace(drive=_drive_of_kind(drive))
    if n != 3:
        angles = [360.0 * k / n for k in range(n)]
        problem = problem.with_values({"parameters.actuator_angles_deg": angles})
        problem = problem.replace(drive=EllipticalDrive(tuple([60.0] * n)))
    return problem.with_values(changes) if changes else problem


def _drive_of_kind(kind: str):
    """A drive of ``kind`` for 3 actuators at 1 kHz (what its core is compiled for is its
    kernel, not its values): two harmonics, or one period of a sine in 64 samples."""
    import numpy as np

    from frictionstage.drive import HarmonicDrive
    from frictionstage.sampleddrive import SampledDrive

    if kind == "harmonic":
        sin = [[[60.0, 6.0], [0.0, 0.0], [30.0, 3.0]] for _ in range(3)]
        return HarmonicDrive(sin, frequency=1e3)
    if kind != "samples":
        raise ValueError(f"kind: no warm-up drive of kind {kind!r}")
    t = np.linspace(0.0, 1e-3, 65)
    wave = 60.0 * np.sin(2.0 * np.pi * 1e3 * t)
    wave[-1] = wave[0]
    samples = np.repeat(np.repeat(wave[:, None, None], 3, axis=1), 3, axis=2)
    return SampledDrive(t, samples)


def _warm_one(name: str, loop: bool = True) -> WarmResult:
    """Run two periods of the shape's problem in this process, a call each (compiling the
    loop, its per-cycle entry and the model, a steerable drive's per-cycle update, and the
    CSV formatter,
    :mod:`frictionstage.csvtext`), or with ``loop=False`` compile (or load) its model
    alone."""
    from frictionstage.drive import STEERABLE
    from frictionstage.engine.core import build, config_for
    from frictionstage.stepping import Stepper

    t0 = time.process_time()
    try:
        problem = problem_for(name)
        if loop:
            # two calls of a cycle each: the second takes (and compiles) the per-cycle entry
            stepper = Stepper(problem)
            stepper.advance_cycles(1)
            stepper.advance_cycles(1)
            drive = problem.drive
            if drive.supports(STEERABLE):
                # a controller's per-cycle update (the same values: compiled, no restart)
                stepper.set_elliptical(drive.directions_deg, drive.amplitudes)
            from frictionstage.csvtext import format_rows

            format_rows(stepper.state[None, :], compiled=True)
        else:
            params, model = problem.parameters, problem.model
            config = config_for(params, model, problem.drive.compiled(params), problem.solver)
            law = model.law(params)
            build(config).shape_for(config.layout_for(law), law)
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
    the CPU count), in processes of their own; returns one :class:`WarmResult` per shape in
    the order they finished (``on_done`` is called with each as it does).

    The first shape's process runs it (compiling the loop every shape shares); the others
    compile their models alone meanwhile, so the loop is compiled once."""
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
    # fresh interpreters, none of them this process: each compiles what its shapes need
    # and loads the rest from the disk cache (a worker goes on to the next shape, saving
    # the start of an interpreter, about a second, a shape)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(names)), mp_context=ctx) as pool:
        futures = [pool.submit(_warm_one, name, k == 0) for k, name in enumerate(names)]
        for fut in as_completed(futures):
            result = fut.result()
            out.append(result)
            if on_done is not None:
                on_done(result)
    return out
