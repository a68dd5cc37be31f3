"""Cost of the FMU's doStep over the stepping interface it wraps.

Runs the thesis's combined case (directions 75, 135, 15 deg) for 0.1 s (100 drive cycles)
with constant inputs, in communication steps of 1e-5, 1e-4 and 1e-3 s, three ways:

- ``Stepper.advance(h)`` in a Python loop (what the FMU calls);
- the exported FMU through fmpy's ``FMU2Slave`` in this process (``doStep`` then
  ``getReal`` of the nine outputs, as a master does every step);
- the difference per step: the FMU's overhead (pythonfmu's C++ to Python call, the inputs
  applied with ``set_elliptical``, the outputs refreshed).

It also prints the largest difference of the FMU's final outputs from the Stepper's (they
run the same integration, so it is rounding).  Needs pythonfmu and fmpy (the ``test``
extra)::

    python benchmarks/bench_fmu.py [--duration 0.1]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from frictionstage import EllipticalDrive, Problem, Stepper
from frictionstage.fmu import export_fmu

OUTPUTS = (
    "x_m",
    "y_m",
    "theta_rad",
    "vx_m_s",
    "vy_m_s",
    "omega_rad_s",
    "contact_force_1_N",
    "contact_force_2_N",
    "contact_force_3_N",
)


def stepper_loop(problem: Problem, h: float, n: int) -> tuple[float, np.ndarray]:
    stepper = Stepper(problem)
    start = time.perf_counter()
    for _ in range(n):
        stepper.advance(h)
    elapsed = time.perf_counter() - start
    return elapsed, np.r_[stepper.pose, stepper.velocity, stepper.contact_forces]


def fmu_loop(path: Path, h: float, n: int) -> tuple[float, np.ndarray]:
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    md = fmpy.read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = fmpy.extract(str(path))
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzipped,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="bench",
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    outputs = [vr[name] for name in OUTPUTS]
    t = 0.0
    start = time.perf_counter()
    for _ in range(n):
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        t += h
        values = fmu.getReal(outputs)
    elapsed = time.perf_counter() - start
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(unzipped, ignore_errors=True)
    return elapsed, np.array(values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=0.1, help="simulated time [s]")
    args = parser.parse_args()
    problem = Problem.from_preset("thesis").replace(drive=EllipticalDrive((75, 135, 15)))
    with tempfile.TemporaryDirectory(prefix="bench-fmu-") as folder:
        path = export_fmu(problem, Path(folder) / "stage.fmu")
        stepper_loop(problem, 1e-3, 2)  # load the compiled core before timing
        print(f"thesis combined case, {args.duration:g} s, constant inputs")
        print(
            f"{'step [s]':>9} {'steps':>6} {'Stepper [us/step]':>18} {'FMU [us/step]':>14} "
            f"{'overhead [us/step]':>19} {'max rel. difference':>20}"
        )
        for h in (1e-5, 1e-4, 1e-3):
            n = int(round(args.duration / h))
            direct, expected = min(
                (stepper_loop(problem, h, n) for _ in range(3)), key=lambda r: r[0]
            )
            wrapped, got = min((fmu_loop(path, h, n) for _ in range(3)), key=lambda r: r[0])
            # relative per output (absolute where the Stepper's value is exactly 0)
            scale = np.where(expected != 0, np.abs(expected), 1.0)
            worst = np.max(np.abs(got - expected) / scale)
            print(
                f"{h:9.0e} {n:6d} {1e6 * direct / n:18.1f} {1e6 * wrapped / n:14.1f} "
                f"{1e6 * (wrapped - direct) / n:19.1f} {worst:20.1e}"
            )


if __name__ == "__main__":
    main()
