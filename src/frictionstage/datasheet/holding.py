"""The datasheet's holding force: the load a held stage (the drive off, the tips pressed
into it) carries before it slips, for the laws with a stick phase, found on a staircase of
loads (:data:`HOLDING_STAIRS`) with each step dwelt on until the stage rests or slides.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from frictionstage.datasheet.measure import (
    axis_directions,
    nominal_drive,
)
from frictionstage.datasheet.runners import (
    _Serial,
)
from frictionstage.problem import Problem

__all__ = ["HOLDING_LAWS", "HOLDING_STAIRS"]

#: The load [N] under which the pressed tips' normal force is read (holding figure).
HOLDING_PROBE_LOAD = 1.0


#: The laws with a stick phase (or a presliding state) whose holding force the default
#: datasheet states beside the problem's own law.
HOLDING_LAWS = ("stick-slip", "lugre")


#: The holding check's load stairs, as fractions of the predicted holding force: 5 %
#: stairs, gentle enough that no stair's jump breaks a law with a Stribeck drop away
#: dynamically (LuGre with stairs of 30 % slides at 90 %, with 5 % stairs it holds 95 %).
HOLDING_STAIRS = (0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.05)


#: Each stair lasts at least this long [s] (the elements' ringing after a jump of load
#: decays), then ``HOLDING_CHUNK`` [s] at a time until the stage is at rest (speed below
#: ``HOLDING_REST_SPEED`` [m/s]: held) or ``HOLDING_MAX_DWELL`` [s] have passed (not
#: held: it slides, or a presliding law near its limit relaxes ever more slowly).
HOLDING_MIN_DWELL = 5e-3


HOLDING_CHUNK = 1e-3


HOLDING_REST_SPEED = 1e-9


HOLDING_MAX_DWELL = 0.1


def _can_hold(law) -> bool:
    """A law with a stick phase, or with a presliding state that carries a static force."""
    return bool(law.has_stick or law.state_names)


def _holding(problem: Problem, laws: tuple[str, ...], runner=None) -> dict[str, Any]:
    """Holding force of each law: drive off, and tips pressed by a DC drive (``runner``:
    a callable tick, or a runner with ``map``; default serial)."""
    runner = runner if hasattr(runner, "map") else _Serial(runner)
    calls = [{"problem": problem, "name": name} for name in laws]
    return dict(zip(laws, runner.map(_holding_entry, calls), strict=True))


def _holding_entry(problem: Problem, name: str) -> dict[str, Any]:
    """The holding figure of the law ``name`` (see :func:`_holding`)."""
    from frictionstage.drive import DCDrive

    params = problem.parameters
    press = nominal_drive(problem).amplitudes[0]
    pb = problem.replace(model=problem.model.replace(friction=name))
    law = pb.model.law(params)
    entry: dict[str, Any] = {"friction": name}
    if not _can_hold(law):
        entry.update(
            holds=False,
            holding_force_N=0.0,
            statement=f"the {name} law has no stick phase: its tangential force needs "
            "slip, so under any static load the stage slides (or creeps); it cannot hold",
        )
        return entry
    directions = axis_directions(pb, "x")
    if pb.model.normal_contact == "preload":
        off = _stairs(pb, DCDrive(directions, press_voltage=0.0, lateral_amplitude=0.0), law)
        off["setting"] = "drive off: the preload and the stage's weight press it onto the tips"
        entry["drive_off"] = off
    elif params.gap > 0.0:
        entry["drive_off"] = {
            "holding_force_N": 0.0,
            "statement": f"with the drive off the tips stand {params.gap:.3g} m below the "
            "stage: no contact, nothing holds the stage but its bearings' damping",
        }
    else:
        off = _stairs(pb, DCDrive(directions, press_voltage=0.0, lateral_amplitude=0.0), law)
        off["setting"] = "drive off: the tips touch the stage at zero gap"
        entry["drive_off"] = off
    dc = DCDrive(directions, press_voltage=press, lateral_amplitude=0.0)
    entry["dc_pressed"] = _stairs(pb, dc, law)
    entry["dc_pressed"]["press_voltage_V"] = press
    entry["holds"] = True
    return entry


def _stairs(pb: Problem, drive: Any, law: Any) -> dict[str, Any]:
    """The holding force of the stage under ``drive`` (a DC drive): ``mu_s`` times the
    summed normal force of the tips after 5 ms under a small probe load, checked by load
    stairs along -x that each wait for rest (:data:`HOLDING_STAIRS`)."""
    from frictionstage.stepping import Stepper

    mu_s = float(getattr(law, "mu_s", None) or law.stick_coefficient)
    # tips pressed under a small load (with no tangential force at all the stick
    # phase makes the integrator's steps shrink, a limitation of the engine), then
    # the load applied to the stage at rest in stick, as a static load is
    model = pb.model.replace(external_load=(-HOLDING_PROBE_LOAD, 0.0, 0.0))
    settled = Stepper(pb.replace(drive=drive, model=model))
    settled.advance(5e-3)
    fz = float(np.sum(settled.contact_forces))
    predicted = mu_s * fz

    # the load raised in stairs from rest, each held until the stage is at rest again
    plant = settled
    stairs = []
    for fraction in HOLDING_STAIRS:
        model = pb.model.replace(external_load=(-fraction * predicted, 0.0, 0.0))
        plant = Stepper(pb.replace(drive=drive, model=model), initial_state=plant.state,
                        initial_mode=plant.contact, t0=plant.time)  # fmt: skip
        start, t_start = plant.pose[0], plant.time
        plant.advance(HOLDING_MIN_DWELL)
        while True:
            speed = float(np.hypot(plant.velocity[0], plant.velocity[1]))
            dwell = plant.time - t_start
            if speed < HOLDING_REST_SPEED or dwell >= HOLDING_MAX_DWELL * (1.0 - 1e-9):
                break
            plant.advance(HOLDING_CHUNK)
        stairs.append(
            {
                "fraction": fraction,
                "load_N": fraction * predicted,
                "displacement_m": float(plant.pose[0] - start),
                "end_speed_m_s": speed,
                "dwell_s": dwell,
                "held": bool(speed < HOLDING_REST_SPEED),
            }
        )
    held = [st["fraction"] for st in stairs if st["held"]]
    below = [st for st in stairs if st["fraction"] < 1.0]
    confirmed = bool(all(st["held"] for st in below) and not stairs[-1]["held"])
    out = {
        "holding_force_N": predicted,
        "normal_force_N": fz,
        "static_coefficient": mu_s,
        "stairs": stairs,
        "largest_load_held_N": max(held) * predicted if held else 0.0,
        "presliding_displacement_m": float(sum(st["displacement_m"] for st in below)),
        "confirmed": confirmed,
        "method": "mu_s times the summed normal force of the tips (after 5 ms under a "
        f"{HOLDING_PROBE_LOAD:g} N load), checked by raising a load along -x from that "
        "state in stairs of "
        + ", ".join(f"{100 * f:g}%" for f in HOLDING_STAIRS)
        + f" of it, each lasting at least {1e3 * HOLDING_MIN_DWELL:g} ms and until the stage "
        f"is at rest (below {HOLDING_REST_SPEED:g} m/s), at most "
        f"{1e3 * HOLDING_MAX_DWELL:g} ms: confirmed when every stair up to 95% comes to "
        "rest and the 105% stair does not",
    }
    if not confirmed:
        largest = max(held) if held else None
        out["statement"] = (
            "not confirmed: the stage does not come to rest under a static load below "
            "mu_s times the normal force, or still holds above it; the figure is an upper "
            "bound; the largest stair held was "
            + (f"{100 * largest:g}% of it" if largest is not None else "none of them")
        )
    return out
