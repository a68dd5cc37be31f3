"""The same drive under every registered friction law, and the DC (fine) mode with stick.

python examples/friction_laws.py
"""

from frictionstage import FRICTION_LAWS, DCDrive, Problem, simulate, summary

combined = Problem.from_preset("thesis").with_values({"drive.directions_deg": [75, 135, 15]})
for law in FRICTION_LAWS:
    f = summary(simulate(combined.with_values({"model.friction": law}), 3e-3))["final"]
    print(f"{law:12s} x = {f['x_m']:.4e} m, y = {f['y_m']:.4e} m, theta = {f['theta_rad']:.4e} rad")

# Fine mode: tips pressed into the stage and moved slowly sideways; with stick the stage
# follows the tips with the piezo's own resolution.
fine = combined.with_values({"model.friction": "stick-slip", "solver.sample_interval": 1e-4})
fine = fine.replace(
    drive=DCDrive((0, 0, 0), press_voltage=100.0, lateral_amplitude=20.0, frequency=20.0)
)
result = summary(simulate(fine, 0.0125))
tip = result["tips"]["lateral_change_m"][0][0]
print(f"DC stick mode: tip moved {tip:.4e} m, stage moved {result['final']['x_m']:.4e} m")
