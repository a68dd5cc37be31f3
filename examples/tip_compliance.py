"""A modified stage from its bond graph: a laterally compliant tip at every actuator.

The description ``stage_tip_compliance.toml`` (shipped with frictionstage) takes the thesis's
stage and puts, in each contact bond (x and y of every tip), a spring Ct (stiffness k_tip)
and a damper Rt (b_tip) in parallel.  No equation is written by hand: the bond-graph layer
assigns causality, finds the algebraic loop this closes through the Coulomb friction and
solves it (the tip can now stick), derives the 42 state equations and compiles them.  This
script shows what the compliance does to the step the stage makes per drive cycle.

python examples/tip_compliance.py [--cycles 6] [--directions 60 60 60]
                                  [--stiffness 2e7 2e6 1e6 5e5] [--damping 20]
"""

from __future__ import annotations

import argparse

import numpy as np

from frictionstage import EllipticalDrive, StageParameters
from frictionstage.bondgraph import derive, simulate_graph


def last_cycle_step(run, period: float) -> tuple[float, float, float]:
    """Stage motion over the last drive cycle: dx [um], dy [um], dtheta [urad]."""
    t = run.t
    k1 = int(np.argmin(np.abs(t - t[-1])))
    k0 = int(np.argmin(np.abs(t - (t[-1] - period))))
    return (
        (run["x"][k1] - run["x"][k0]) * 1e6,
        (run["y"][k1] - run["y"][k0]) * 1e6,
        (run["theta"][k1] - run["theta"][k0]) * 1e6,
    )


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=6, help="drive cycles to simulate")
    parser.add_argument("--directions", nargs=3, type=float, default=(60.0, 60.0, 60.0))
    parser.add_argument(
        "--stiffness",
        nargs="+",
        type=float,
        default=[2e7, 2e6, 1e6, 5e5],
        help="lateral tip stiffnesses to try [N/m]",
    )
    parser.add_argument("--damping", type=float, default=20.0, help="lateral tip damping [kg/s]")
    args = parser.parse_args(argv)

    params = StageParameters.preset("thesis")
    drive = EllipticalDrive(tuple(args.directions))
    period = drive.period
    duration = args.cycles * period
    samples = np.arange(args.cycles + 1) * period

    rigid = simulate_graph("stage", params, drive, duration, t_eval=samples)
    sx, sy, sth = last_cycle_step(rigid, period)
    step0 = float(np.hypot(sx, sy))
    print(f"directions {tuple(args.directions)}, {args.cycles} cycles, last-cycle step:")
    print(
        f"  rigid tip (thesis):       {step0:8.4f} um  (dx {sx:+.4f}, dy {sy:+.4f} um, "
        f"dtheta {sth:+.4f} urad)"
    )

    model = derive("stage_tip_compliance")
    extra = ", ".join(model.state_names[36:])
    print(
        f"  derived from the graph: {model.n_states} states (extra: {extra}), "
        f"{len(model.solved_loops)} algebraic loops solved"
    )
    results = [
        {
            "k_tip": float("inf"),
            "step_um": step0,
            "dtheta_urad": sth,
            "balance_J": float(rigid.balance_residual()[-1]),
        }
    ]
    for k_tip in args.stiffness:
        run = simulate_graph(
            model, params, drive, duration, t_eval=samples, k_tip=k_tip, b_tip=args.damping
        )
        dx, dy, dth = last_cycle_step(run, period)
        step = float(np.hypot(dx, dy))
        balance = float(run.balance_residual()[-1])
        tip_loss = float(run["tip_damping"][-1]) * 1e3
        print(
            f"  k_tip = {k_tip:8.2e} N/m:   {step:8.4f} um  ({100 * (step / step0 - 1):+6.2f} %, "
            f"dtheta {dth:+.4f} urad), tip damping {tip_loss:.3f} mJ, "
            f"energy balance residual {balance:.1e} J"
        )
        results.append(
            {
                "k_tip": k_tip,
                "step_um": step,
                "dtheta_urad": dth,
                "balance_J": balance,
                "input_J": float(run["input_work"][-1]),
            }
        )
    return results


if __name__ == "__main__":
    main()
