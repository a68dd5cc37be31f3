"""How long a closed-loop run takes: the drive's own limit on a move [cycles], the cycles a
move may take by default, and the expected wall time of a run [s]."""

from __future__ import annotations

import math
import time

import numpy as np

from frictionstage.control.loopsetup import LoopSettings
from frictionstage.control.reduced import ReducedModel
from frictionstage.drive import EllipticalDrive
from frictionstage.problem import Problem

__all__ = ["ANNOUNCE_SECONDS", "default_max_cycles", "drive_limit", "expected_seconds"]


def drive_limit(reduced: ReducedModel, start: np.ndarray, goal: np.ndarray) -> float:
    """Fewest cycles of full drive from ``start`` to ``goal`` on a straight line [cycles].

    For a stage that stops within the cycle: the wrench a cycle can give along the line's
    direction is the boundary of the reachable set about the centre of the stage there
    (:meth:`DirectionAllocator.capacity`), summed over 16 pieces of the path, with the
    model's steady full-drive translation and rotation per tip impulse: the drive's own
    limit.  For a stage that coasts: the rest-to-rest trapezoid with the reduced model's
    acceleration and steady speed at full drive along the line (a lower bound).
    """
    alloc = reduced.allocator()
    delta = np.asarray(goal, dtype=float) - np.asarray(start, dtype=float)
    if not np.any(delta):
        return 0.0
    if reduced.coasts():
        centre = (float(start[0]), float(start[1]))
        per_a = [delta[i] / reduced.acceleration(i) for i in range(3)]
        per_v = [delta[i] / reduced.axis(i).eventual for i in range(3)]
        cap_a, _ = alloc.capacity(per_a, centre)
        cap_v, _ = alloc.capacity(per_v, centre)
        accel = cap_a / float(np.linalg.norm(per_a))  # progress per cycle^2
        speed = cap_v / float(np.linalg.norm(per_v))  # progress per cycle
        if speed * speed / accel < 1.0:
            return 1.0 / speed + speed / accel
        return 2.0 / math.sqrt(accel)
    n = reduced.n_actuators
    per_t = reduced.step_max / n if reduced.step_max > 0 else reduced.translation.eventual
    per_r = reduced.rotation.eventual * (per_t / reduced.translation.eventual)
    w = np.array([delta[0] / per_t, delta[1] / per_t, delta[2] / per_r])
    total = float(np.linalg.norm(w))
    pieces = 16
    cycles = 0.0
    for i in range(pieces):
        at = np.asarray(start, dtype=float) + (i + 0.5) / pieces * delta
        cap, _ = alloc.capacity(w, (float(at[0]), float(at[1])))
        cycles += total / pieces / cap
    return cycles


def default_max_cycles(reduced: ReducedModel, start: np.ndarray, goal: np.ndarray) -> int:
    """Cycles a move may take by default: 1.25 times the drive's limit plus the fine
    approach (400 cycles, or three settling times of a coasting stage)."""
    limit = drive_limit(reduced, start, goal)
    settle = max(reduced.translation.cycles(1e-2), reduced.rotation.cycles(1e-2))
    return int(math.ceil(1.25 * limit) + max(400, 3 * settle))


def expected_seconds(
    plant: Problem, settings: LoopSettings, cycles: float, *, held: bool = True
) -> float:
    """Expected wall time of ``cycles`` closed-loop cycles on ``plant`` [s].

    For a long run, ten cycles of the plant at full drive are timed on a throwaway stepper
    (a few milliseconds): in one call for a drive held over many cycles (a move's coarse
    phase), one call a cycle with the directions changed each time otherwise (tracking),
    where the controller's own work is counted as half as much again; a short run takes the
    integrator's own estimate (:func:`frictionstage.stepping.estimate_cost`).
    """
    from frictionstage.stepping import Stepper, estimate_cost

    n = plant.n_actuators
    full = plant.replace(
        drive=EllipticalDrive(
            (45.0,) * n,
            amplitude=settings.max_amplitude,
            ellipse_ratio=settings.ellipse_ratio,
            frequency=settings.frequency,
        )
    )
    if cycles < 2_000:
        return estimate_cost(full, max(cycles, 1.0) * settings.period).seconds
    probe = Stepper(full)
    probe.advance_cycles(2)
    t = time.perf_counter()
    if held:
        probe.advance_cycles(10)
        return (time.perf_counter() - t) / 10 * cycles
    for k in range(10):
        probe.set_elliptical([45.0 + (k % 2)] * n, settings.max_amplitude)
        probe.advance_cycles(1)
    return 1.5 * (time.perf_counter() - t) / 10 * cycles


#: A run expected to take longer than this [s] is announced before it starts.
ANNOUNCE_SECONDS = 10.0
