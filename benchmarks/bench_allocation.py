"""Time and accuracy of the friction-limited force allocation, new against old, in one run.

Run ``python benchmarks/bench_allocation.py`` (about half a minute) or with ``--cases N``.
The old method is the three-stage SLSQP allocation as it stood at commit ``075a345``, loaded
from git history into a private module, so both are timed on the same machine in the same
run.  See benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

from frictionstage.control import allocate_friction_limited, stack_forces
from frictionstage.control.allocation import _exact_residual
from frictionstage.params import StageParameters

ROOT = Path(__file__).resolve().parents[1]
OLD_COMMIT = "075a345"
THESIS = StageParameters.preset("thesis")
MU = THESIS.friction_coefficient
RHO = float(np.sqrt(THESIS.stage_inertia / THESIS.stage_mass))
WEIGHT = np.array([1.0, 1.0, 1.0 / RHO])


def load_old():
    """The old analysis and allocation modules from git, or None if git cannot give them."""
    sources = {}
    for name in ("analysis", "allocation"):
        try:
            sources[name] = subprocess.run(
                [
                    "git",
                    "-C",
                    str(ROOT),
                    "show",
                    f"{OLD_COMMIT}:src/frictionstage/control/{name}.py",
                ],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
        except (OSError, subprocess.CalledProcessError):
            return None
    text = sources["allocation"].replace("frictionstage.control.analysis", "old_analysis")
    modules = {}
    for name, source in (("old_analysis", sources["analysis"]), ("old_allocation", text)):
        module = types.ModuleType(name)
        sys.modules[name] = module  # dataclasses look their module up while the class is built
        exec(compile(source, f"{name}.py", "exec"), module.__dict__)
        modules[name] = module
    return modules["old_allocation"]


def cases(n_cases: int, seed: int = 7):
    """Random thesis-layout requests whose minimum-norm forces leave a cone (the solver path):
    about half feasible (built from forces inside the cones), half scaled beyond them."""
    rng = np.random.default_rng(seed)
    pts = THESIS.actuator_positions()
    E = np.array([[1, 1, 1, 0, 0, 0], [0, 0, 0, 1, 1, 1], [*(-pts[:, 1]), *pts[:, 0]]], float)
    out = []
    while len(out) < n_cases:
        fz = rng.uniform(0.5, 20.0, size=3)
        radii = MU * fz
        angle = rng.uniform(0, 2 * np.pi, size=3)
        mag = radii * rng.uniform(0.3, 1.0, size=3)
        forces = mag[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        w = E @ stack_forces(forces) * (1.0 if len(out) % 2 == 0 else rng.uniform(1.2, 3.0))
        u = np.linalg.pinv(E) @ w
        if np.any(np.hypot(u[:3], u[3:]) > radii * (1 + 1e-9)):
            out.append((w, fz))
    return out


def time_method(fn, requests, repeats: int = 1):
    times, results = [], []
    for w, fz in requests:
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = fn(w, fz)
            best = min(best, time.perf_counter() - t0)
        times.append(best)
        results.append(r)
    return np.array(times), results


def relative_residual(r, w) -> float:
    u = stack_forces(r.forces)
    res = _exact_residual(THESIS.actuator_positions(), (0.0, 0.0, 0.0), u, w)
    return float(np.linalg.norm(WEIGHT * res) / np.linalg.norm(WEIGHT * w))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=300)
    args = parser.parse_args()
    print(f"machine: {platform.platform()}, Python {platform.python_version()}")
    requests = cases(args.cases)
    old = load_old()
    methods = {
        "new, auto": lambda w, fz: allocate_friction_limited(w, fz, THESIS),
        "new, clarabel": lambda w, fz: allocate_friction_limited(w, fz, THESIS, method="clarabel"),
        "new, slsqp": lambda w, fz: allocate_friction_limited(w, fz, THESIS, method="slsqp"),
    }
    if old is not None:
        methods = {
            "old (SLSQP, 3 stages)": lambda w, fz: old.allocate_friction_limited(w, fz, THESIS)
        } | methods
    else:
        print(f"old method: not available (git show {OLD_COMMIT} failed); no ratio")
    for fn in methods.values():  # warm up imports and caches
        fn(*requests[0])

    print(f"{len(requests)} requests on the thesis layout, every one with an active cone\n")
    header = (
        f"{'method':<24}{'median [ms]':>12}{'p99 [ms]':>10}{'worst [ms]':>12}"
        f"{'feasible':>10}{'max rel. wrench error (feasible)':>34}"
    )
    print(header)
    print("-" * len(header))
    stats = {}
    for name, fn in methods.items():
        times, results = time_method(fn, requests)
        feasible = [r.feasible for r in results]
        errors = [
            relative_residual(r, w)
            for r, (w, _) in zip(results, requests, strict=True)
            if r.feasible
        ]
        stats[name] = (times, results)
        print(
            f"{name:<24}{1e3 * np.median(times):>12.3f}{1e3 * np.quantile(times, 0.99):>10.3f}"
            f"{1e3 * times.max():>12.3f}{sum(feasible):>10d}{max(errors, default=0.0):>34.2e}"
        )
    if old is not None:
        t_old = stats["old (SLSQP, 3 stages)"][0]
        for name in ("new, auto", "new, clarabel", "new, slsqp"):
            t_new = stats[name][0]
            print(
                f"\nratio old / {name}: median {np.median(t_old) / np.median(t_new):.1f}x, "
                f"worst {t_old.max() / t_new.max():.1f}x",
                end="",
            )
        print()
        agree_flag = sum(
            a.feasible == b.feasible
            for a, b in zip(
                stats["old (SLSQP, 3 stages)"][1], stats["new, clarabel"][1], strict=True
            )
        )
        diffs = [
            float(np.max(np.abs(a.forces - b.forces)))
            for a, b in zip(
                stats["old (SLSQP, 3 stages)"][1], stats["new, clarabel"][1], strict=True
            )
            if a.feasible and b.feasible
        ]
        print(
            f"old and new agree on feasibility in {agree_flag}/{len(requests)} cases; where both "
            f"are feasible their forces differ by at most {max(diffs, default=0.0):.2e} N"
        )
    budget = 1e-4
    for name in ("new, auto",):
        t_new, results = stats[name]
        feas = np.array([r.feasible for r in results])
        print(
            f"\n{name}: feasible requests median {1e3 * np.median(t_new[feas]):.3f} ms, "
            f"infeasible median {1e3 * np.median(t_new[~feas]):.3f} ms; solvers used: "
            + ", ".join(
                f"{s} {sum(r.solver == s for r in results)}"
                for s in sorted({r.solver for r in results})
            )
        )
        print(
            f"at 10,000 allocations per second the budget is {1e3 * budget:.1f} ms per call: "
            f"{np.mean(t_new > budget) * 100:.0f}% of these calls exceed it"
        )
    # The cone-free fast path (G w inside every cone), on the same layout.
    easy = [(w / 50.0, fz) for w, fz in requests[:100]]
    t_easy, r_easy = time_method(lambda w, fz: allocate_friction_limited(w, fz, THESIS), easy)
    assert all(r.solver == "pseudo-inverse" for r in r_easy)
    print(
        f"cone-free requests (the same, scaled by 1/50): median {1e3 * np.median(t_easy):.3f} ms, "
        f"worst {1e3 * t_easy.max():.3f} ms"
    )
    # An ill-conditioned layout: the case.
    pts = 0.05 + np.array([[0.0, 0.0], [1e-9 * 0.7, 0.0], [0.0, 1e-9 * 0.7]])
    w = np.array([0.3, -0.2, 0.01])
    print("\nclustered layout, condition number ~1e8, request (0.3 N, -0.2 N, 0.01 N m):")
    for name, fn in (
        (
            "old",
            (lambda: old.allocate_friction_limited(w, [1e12] * 3, THESIS, positions=pts))
            if old
            else None,
        ),
        ("new", lambda: allocate_friction_limited(w, [1e12] * 3, THESIS, positions=pts)),
    ):
        if fn is None:
            continue
        try:
            r = fn()
        except Exception as exc:  # the old code could raise LinAlgError here
            print(f"  {name}: raised {type(exc).__name__}: {exc}")
            continue
        res = _exact_residual(pts, (0.0, 0.0, 0.0), stack_forces(r.forces), w)
        err = float(np.linalg.norm(WEIGHT * res) / np.linalg.norm(WEIGHT * w))
        print(f"  {name}: feasible={r.feasible}, true relative wrench error {err:.3g}")


if __name__ == "__main__":
    main()
