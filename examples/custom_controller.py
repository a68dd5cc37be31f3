"""A controller of one's own: a proportional steering law, run on the full hybrid model.

A controller is one class (:class:`frictionstage.control.Controller`): ``reset`` sees the
first sensor reading, ``command`` returns each cycle's drive (a :class:`Command`: ellipse
directions and amplitudes per actuator).  This one steers every tip along the stage velocity
that would close the pose error (equations 58-59, ``directions_for_twist``) with an amplitude
proportional to the error, above the threshold at which the tips reach the stage.

python examples/custom_controller.py
"""

import math

import numpy as np

from frictionstage import Problem, directions_for_twist
from frictionstage.control import Command, Controller, Window, run_closed_loop
from frictionstage.control.drivemap import threshold_amplitude


class ProportionalSteering(Controller):
    """Steer towards the target; amplitude ``A0 + gain |error|``, at most ``A_max`` [V].

    Parameters
    ----------
    problem : Problem
        The stage (its layout sets the directions).
    gain : float
        Amplitude per metre of position error [V/m].
    threshold, max_amplitude : float
        The amplitude at which the tips start to reach the stage, and the largest [V].
    """

    def __init__(self, problem: Problem, gain: float, threshold: float, max_amplitude: float):
        self.params = problem.parameters
        self.n = problem.n_actuators
        self.gain, self.threshold, self.max_amplitude = gain, threshold, max_amplitude

    def reset(self, measured: np.ndarray) -> None:
        self.start = np.asarray(measured, dtype=float).copy()

    def command(self, k: int, measured: np.ndarray, reference: np.ndarray) -> Command:
        target = np.asarray(reference, dtype=float)
        target = target[0] if target.ndim == 2 else target
        error = target - np.asarray(measured, dtype=float)
        # a rotation error counts as the arc it makes at the actuators' radius
        size = math.hypot(error[0], error[1]) + abs(error[2]) * self.params.actuator_radius
        if size < 2e-9:
            return Command((0.0,) * self.n, (0.0,) * self.n, phase=2)  # hold: drive off
        directions, relative = directions_for_twist(self.params, *error)
        amplitude = min(self.threshold + self.gain * size, self.max_amplitude)
        return Command(directions, tuple(amplitude * r for r in relative))

    def describe(self) -> dict:
        return {"controller": "ProportionalSteering", "gain_V_per_m": self.gain}


plant = Problem.from_preset("thesis")
target = (3e-6, -2e-6, 0.0)
threshold = threshold_amplitude(plant.parameters, 1e3)  # [V]: the tips just reach the stage
controller = ProportionalSteering(plant, gain=2e7, threshold=threshold, max_amplitude=150.0)
window = Window(x=20e-9, y=20e-9, theta=1e-6)
run = run_closed_loop(plant, target, 400, controller=controller, window=window, hold_cycles=10)
s = run.summary()  # its outcome: loop_summary(run, 10), whether and when it settled
print(f"settled: {s['settled']} after {s['settle_cycles']} cycles; final error {s['final_error']}")
