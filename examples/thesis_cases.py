"""Simulate the thesis's three cases and print where each ends up.

python examples/thesis_cases.py
"""

from frictionstage import Problem, simulate, summary

thesis = Problem.from_preset("thesis")
for name, directions in {
    "linear": (60, 60, 60),
    "rotation": (90, 210, 330),
    "combined": (75, 135, 15),
}.items():
    problem = thesis.with_values({"drive.directions_deg": list(directions)})
    result = summary(simulate(problem, 3e-3))
    final = result["final"]
    print(
        f"{name:9s} x = {final['x_m'] * 1e6:8.4f} um, y = {final['y_m'] * 1e6:8.4f} um, "
        f"theta = {final['theta_rad'] * 1e6:8.3f} urad, "
        f"direction {result['direction_deg']:.6f} deg"
    )
