"""The stage's datasheet: velocity, force, holding, resolution and amplifier
figures computed from the full hybrid model, each with the conditions it holds under.

:func:`datasheet` computes them; :func:`write_datasheet` writes ``datasheet.json``,
``datasheet.html``, the figures as PNG and SVG and ``problem.toml``.

Examples
--------
>>> from frictionstage import Problem
>>> from frictionstage.datasheet import datasheet, write_datasheet
>>> sheet = datasheet(Problem.from_preset("thesis"))          # doctest: +SKIP
>>> sheet.figures["force_velocity"]["stall"]                  # doctest: +SKIP
21.49...
"""

from frictionstage.datasheet.measure import (
    AXES,
    ElementCurrents,
    HeldForce,
    SteadyMotion,
    element_currents,
    held_force,
    steady_motion,
)
from frictionstage.datasheet.page import write_comparison, write_datasheet
from frictionstage.datasheet.sheet import DEFAULTS, Datasheet, datasheet

__all__ = [
    "AXES",
    "DEFAULTS",
    "Datasheet",
    "ElementCurrents",
    "HeldForce",
    "SteadyMotion",
    "datasheet",
    "element_currents",
    "held_force",
    "steady_motion",
    "write_comparison",
    "write_datasheet",
]
