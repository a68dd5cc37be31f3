"""A closed-loop move on the full hybrid model, then a parameter sweep.

python examples/closed_loop.py
"""

from frictionstage import Problem
from frictionstage.control import PositionSensor, move
from frictionstage.sweep import grid, simulate_batch

# The controller calibrates on its own model; the plant differs from it (a friction law
# with true stick and a softer contact), and the sensor is noisy.
model = Problem.from_preset("thesis")
plant = model.with_values({"model.friction": "stick-slip", "parameters.contact_stiffness": 8e6})
run = move(
    plant,
    (20e-6, 10e-6, 1e-4),
    model=model,
    hold_cycles=10,
    sensor=PositionSensor(noise_rms=0.2e-9, seed=1),
)
s = run.summary()
if s["settled"]:
    print(
        f"settled: True after {s['settle_cycles']} cycles ({s['phases']['coarse']} coarse, "
        f"{s['phases']['fine']} fine); final error {s['final_error']}"
    )
else:
    print(f"settled: False within {s['cycles_run']} cycles; final error {s['final_error']}")

runs = simulate_batch(
    grid(
        model.with_values({"drive.directions_deg": [60, 60, 60]}),
        {"drive.amplitude": [100.0, 150.0], "parameters.contact_stiffness": [5e6, 1e7]},
    ),
    3e-3,
    processes=1,
)
print(runs[["x_m", "y_m"]].to_dataframe())
