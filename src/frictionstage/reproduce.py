"""Reproduce thesis chapter 4: the three cases, figures 9-32, and a report that checks every claim.

:func:`reproduce` runs the linear, rotation and combined cases of
:data:`frictionstage.scenarios.THESIS_CASES` with the converged default solver, reruns each with
the tolerance tightened 100x and with the thesis's own ``ode45`` settings
(:func:`frictionstage.scenarios.thesis_solver_run`), and writes ``fig09.png`` ... ``fig32.png``
and ``report.md`` into a folder.  The folder is written under a temporary name beside the target
and renamed into place only when complete, so a failed run never leaves a folder that looks
finished.

The numbers and the checks are :mod:`~frictionstage.reproducechecks`, the figures
:mod:`~frictionstage.reproducefigures` and the report :mod:`~frictionstage.reproducereport`.

Examples
--------
>>> numbers = reproduce("chapter4")  # doctest: +SKIP
>>> all(numbers["verdicts"].values())  # doctest: +SKIP
True
"""

from __future__ import annotations

import os
import shlex
import sys
from pathlib import Path
from typing import Any

from frictionstage.drive import STEERABLE
from frictionstage.outputs import check_output_folder, output_folder
from frictionstage.params import ParameterError
from frictionstage.problem import Problem
from frictionstage.reproducechecks import _case_numbers, _CaseRuns, _checks
from frictionstage.reproducefigures import _write_figures
from frictionstage.reproducereport import _report
from frictionstage.scenarios import THESIS_CASES, thesis_solver_run
from frictionstage.simulate import simulate

__all__ = ["SAMPLE_INTERVAL", "reproduce"]

#: Output sample interval of the converged runs [s].
SAMPLE_INTERVAL = 1e-6


def _say(progress: bool, text: str) -> None:
    if progress:
        print(f"reproduce: {text}", file=sys.stderr, flush=True)


def _command(out: Path, command: str | None) -> str:
    if command:
        return command
    if Path(sys.argv[0]).name == "frictionstage":
        return shlex.join(["frictionstage", *sys.argv[1:]])
    return f'python -c "from frictionstage.reproduce import reproduce; reproduce({str(out)!r})"'


def reproduce(
    out_dir: str | os.PathLike[str],
    *,
    progress: bool = False,
    command: str | None = None,
    overwrite: bool = False,
    problem: Problem | None = None,
    flag: str = "out_dir",
) -> dict[str, Any]:
    """Run the thesis's three cases and write figures 9-32 and ``report.md`` into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Output folder, written by :func:`frictionstage.outputs.output_folder`: a new folder
        appears only when complete; an existing one is written into only if it is empty or an
        earlier frictionstage output, and never loses files frictionstage did not write.
    progress : bool
        Print what runs to standard error and show the simulations' progress bars.
    command : str, optional
        The command to name in the report (default: taken from ``sys.argv`` for the CLI, else
        the equivalent Python call).
    overwrite : bool
        Write into an existing folder that holds other files (they are kept).
    problem : Problem, optional
        The base problem (default: the thesis preset): its stage, model and solver
        tolerance; each case sets the drive's directions.  The problems run are written
        into the folder as ``problem_<case>.toml``.
    flag : str
        How messages about the output folder name it (the command line's ``--out``).

    Returns
    -------
    dict
        ``cases`` (per case: final pose [m, rad], direction [deg], per-cycle step, peak contact
        forces [N], contact periods, solver statistics, energy balance [J], convergence and
        thesis-solver differences [m, rad]), ``checks`` (claim, measured, passed), ``verdicts``
        (check id -> bool), ``all_pass``, ``figures`` (file -> caption), ``report`` (path),
        ``out_dir``, ``command`` and ``parameters``.
    """
    out = Path(out_dir)
    check_output_folder(out, overwrite=overwrite, flag=flag)  # before minutes of work
    command = _command(out, command)
    if problem is None:
        problem = Problem.from_preset("thesis")
    if not isinstance(problem, Problem):
        raise ParameterError(f"problem: expected a Problem, got {type(problem).__name__}")
    params = problem.parameters
    all_runs, problems = _run_cases(problem, progress)
    numbers = {name: _case_numbers(r, params) for name, r in all_runs.items()}
    checks = _checks(all_runs, numbers, params)

    with output_folder(out, overwrite=overwrite, command="reproduce", flag=flag) as tmp:
        captions = _write_figures(all_runs, params, tmp, lambda text: _say(progress, text))
        text = _report(numbers, checks, params, command, captions, str(out), SAMPLE_INTERVAL)
        (tmp / "report.md").write_text(text, encoding="utf-8")
        for name, run_problem in problems.items():
            run_problem.to_toml(
                tmp / f"problem_{name}.toml", run={"duration": THESIS_CASES[name].duration}
            )

    verdicts = {c.id: bool(c.passed) for c in checks}
    _say(progress, f"wrote {out} ({sum(verdicts.values())}/{len(verdicts)} checks pass)")
    return {
        "out_dir": str(out),
        "report": str(out / "report.md"),
        "command": command,
        "figures": captions,
        "parameters": params.to_dict(),
        "cases": numbers,
        "checks": [c.as_dict() for c in checks],
        "verdicts": verdicts,
        "all_pass": all(verdicts.values()),
    }


def _run_cases(problem: Problem, progress: bool) -> tuple[dict[str, _CaseRuns], dict[str, Problem]]:
    """Each thesis case on ``problem``: the converged run, the run with the tolerance
    tightened 100x and the run with the thesis's ``ode45`` settings, and the problem run."""
    params = problem.parameters
    options = problem.solver.replace(sample_interval=SAMPLE_INTERVAL)
    tight_options = options.replace(rtol=max(options.rtol / 100, 1e-14))
    all_runs: dict[str, _CaseRuns] = {}
    problems: dict[str, Problem] = {}
    for name, case in THESIS_CASES.items():
        drive = case.drive()
        if problem.drive.supports(STEERABLE) and problem.n_actuators == 3:
            drive = problem.drive.steered(case.directions_deg, problem.drive.amplitudes)
        run_problem = problem.replace(drive=drive, solver=options)
        problems[name] = run_problem
        _say(progress, f"{name}: converged run (rtol {options.rtol:g})")
        ds = simulate(run_problem, case.duration, progress=progress)
        _say(progress, f"{name}: rtol tightened 100x")
        tight = simulate(
            run_problem.replace(solver=tight_options),
            case.duration,
            keep_samples=False,
            progress=progress,
        )
        _say(progress, f"{name}: thesis solver settings (ode45 defaults)")
        thesis = thesis_solver_run(params, drive, case.duration)
        all_runs[name] = _CaseRuns(case, drive, ds, tight, thesis)
    return all_runs, problems
