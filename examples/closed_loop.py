"""A closed-loop move on the full hybrid model, then a parameter sweep.

python examples/closed_loop.py
"""

import json

from frictionstage import Problem
from frictionstage.control import move
from frictionstage.sweep import grid, simulate_batch

thesis = Problem.from_preset("thesis")
ds = move(thesis, (20e-6, 10e-6, 1e-4), hold_cycles=10)
s = json.loads(ds.attrs["summary"])
print(
    "settled:", s["settled"], "after", s["settle_cycles"], "cycles; final error", s["final_error"]
)

runs = simulate_batch(
    grid(
        thesis.with_values({"drive.directions_deg": [60, 60, 60]}),
        {"drive.amplitude": [100.0, 150.0], "parameters.contact_stiffness": [5e6, 1e7]},
    ),
    3e-3,
    processes=1,
)
print(runs[["x_m", "y_m"]].to_dataframe())
