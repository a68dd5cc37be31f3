"""The other commands: ``analyze``, ``export-fmu``, ``study``, ``datasheet``, ``fit`` and
``warmup``."""

from __future__ import annotations

import argparse
import math
import sys

from frictionstage.cli.parser import EXIT_FAILURE
from frictionstage.cli.problemargs import _drive_from_flags, load_problem_args
from frictionstage.params import ParameterError
from frictionstage.warmup import DEFAULT_SHAPES, SHAPES


def _cmd_analyze(args: argparse.Namespace) -> int:
    import numpy as np

    from frictionstage.control import analyze_layout, format_analysis, layout_from_angles

    problem, _ = load_problem_args(args)
    params = problem.parameters
    positions = None
    if args.layout is not None:
        n = len(args.layout)
        if n == params.n_actuators or (n != 2 * params.n_actuators and n < 6):
            positions = layout_from_angles(params.actuator_radius, args.layout)
        elif n % 2 == 0:
            positions = np.asarray(args.layout, dtype=float).reshape(-1, 2)
        else:
            raise ParameterError(
                f"--layout: expected one angle per actuator [deg] or x y pairs [m], got {n} values"
            )
    if not all(math.isfinite(v) for v in args.pose):
        raise ParameterError(f"--pose: must be finite, got {list(args.pose)}")
    if args.voltages:
        return _analyze_voltages(args, _drive_from_flags(args, problem))
    for flag in ("directions", "amplitude", "frequency"):
        if getattr(args, flag) is not None:
            raise ParameterError(
                f"--{flag}: only with --voltages (the layout analysis has no drive)"
            )
    result = analyze_layout(params, pose=tuple(args.pose), positions=positions)
    print(format_analysis(result))
    return EXIT_FAILURE if result.singular else 0


def _analyze_voltages(args: argparse.Namespace, problem) -> int:
    from frictionstage.control import analyze_voltages, format_voltage_analysis
    from frictionstage.drive import STEERABLE

    if args.layout is not None:
        raise ParameterError("--layout: not with --voltages (it analyses the problem's stage)")
    problem.drive.require(STEERABLE, "--voltages")
    result = analyze_voltages(
        problem.parameters,
        problem.drive,
        horizon=args.horizon,
        cycle_maps=not args.no_cycle_maps,
    )
    print(format_voltage_analysis(result))
    return 0


def _cmd_export_fmu(args: argparse.Namespace) -> int:
    from frictionstage.fmu import export_fmu, fmu_variables, python_environment

    problem, run = load_problem_args(args)
    schedule = run.get("schedule")
    if args.schedule is not None:
        from frictionstage.schedule import load_schedule

        schedule = load_schedule(args.schedule)
    path = export_fmu(problem, args.out, overwrite=args.overwrite, schedule=schedule)
    n = problem.n_actuators
    n_par = sum(v.causality == "parameter" for v in fmu_variables(problem))
    print(
        f"wrote {path}: FMI 2.0 co-simulation, {n} actuators; inputs direction_deg_1..{n}, "
        f"amplitude_V_1..{n}; outputs x_m, y_m, theta_rad, vx_m_s, vy_m_s, omega_rad_s, "
        f"contact_force_1..{n}_N; {n_par} parameters. It runs in the Python that loads it, "
        "which needs frictionstage installed (see docs/fmu.md)"
    )
    env = python_environment()
    if "PATH" in env:  # Windows: the folder of python3.dll first
        env["PATH"] = f"{sys.base_prefix};%PATH%"
    settings = " ".join(f"{k}={v}" for k, v in env.items())
    print(f"outside Python (Simulink, OpenModelica, Dymola) start the tool with {settings}")
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    from frictionstage.study import StudyError, StudyInterrupted, run_study

    try:
        run = run_study(
            args.study_file,
            args.out,
            scheduler=args.scheduler,
            workers=args.workers,
            retries=args.retries,
            worker_timeout=args.worker_timeout,
            task_seconds=args.task_seconds,
            retry_failed=args.retry_failed,
            repair=args.repair,
            progress=args.progress,
            report=not args.no_report,
        )
    except StudyInterrupted as exc:
        print(f"frictionstage study: {exc}", file=sys.stderr)
        return exc.exit_status
    except StudyError as exc:
        print(f"frictionstage study: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    print(
        f"study: {run.cases_total} cases in {str(run.store)!r}: {run.cases_computed_this_run} "
        f"computed in this run, {run.cases_reused} reused, {run.cases_failed} failed "
        f"({run.wall_time_s:.1f} s, {run.scheduler})"
    )
    if run.cases_repaired:
        print(
            f"frictionstage study: note: {run.cases_repaired} cases of damaged chunks were "
            "computed again (--repair)",
            file=sys.stderr,
        )
    if run.report is not None:
        print(f"report: {run.report}")
    if run.cases_failed:
        print(f"frictionstage study: {run.failure_summary()}", file=sys.stderr)
        if not args.allow_failures:
            return EXIT_FAILURE
    return 0


def _cmd_datasheet(args: argparse.Namespace) -> int:
    from frictionstage.datasheet import datasheet, write_comparison, write_datasheet
    from frictionstage.outputs import output_folder
    from frictionstage.problem import load_problem

    problem, _ = load_problem_args(args)
    options = {
        name: getattr(args, name)
        for name in ("directions", "loads", "measure_cycles", "settle_cycles")
        if getattr(args, name) is not None
    }
    if args.holding_law:
        options["holding_laws"] = tuple(args.holding_law)
    options["scheduler"], options["workers"] = args.scheduler, args.workers
    other = load_problem(args.compare)[0] if args.compare is not None else None
    sheet = datasheet(problem, progress=args.progress, **options)
    other_sheet = datasheet(other, progress=args.progress, **options) if other else None
    with output_folder(args.out, overwrite=args.overwrite, command="datasheet") as tmp:
        write_datasheet(sheet, tmp)
        if other_sheet is not None:
            write_comparison(sheet, other_sheet, tmp)
    fv = sheet.figures["force_velocity"]
    v0 = sheet.figures["no_load_velocity"]["axes"]["x"]["no_load_velocity"]
    print(
        f"no-load velocity {v0:.6g} m/s, stall force {fv['stall']:.6g} N (held stage "
        f"{fv['held_stage']['force']:.6g} N); wrote {args.out}/datasheet.html, "
        f"{args.out}/datasheet.json"
    )
    return 0


def _cmd_fit(args: argparse.Namespace) -> int:
    from frictionstage.identify import fit
    from frictionstage.identify.report import write_fit
    from frictionstage.outputs import check_output_folder, output_folder

    check_output_folder(args.out, overwrite=args.overwrite)
    starts: dict[str, float] = {}
    for item in args.start:
        name, eq, text = item.partition("=")
        try:
            starts[name.strip()] = float(text)
        except ValueError:
            raise ParameterError(f"--start {item!r}: expected NAME=VALUE (a number)") from None
        if not eq or not name.strip():
            raise ParameterError(f"--start {item!r}: expected NAME=VALUE")
    result = fit(
        args.experiments,
        args.free,
        starts=starts,
        validate=args.validate,
        profile=args.profile,
        profile_points=args.profile_points,
        scheduler=args.scheduler,
        workers=args.workers,
        step=args.step,
        max_iterations=args.max_evaluations,
        progress=args.progress,
    )
    with output_folder(args.out, overwrite=args.overwrite, command="fit") as tmp:
        write_fit(result, tmp, source=args.experiments)
    for line in result.summary():
        print(line)
    print(
        f"{result.evaluations} model runs in {result.wall_time_s:.1f} s ({result.scheduler}); "
        f"wrote {args.out}/fitted.toml, {args.out}/fit.json, {args.out}/fit.html"
    )
    return 0


def _cmd_warmup(args: argparse.Namespace) -> int:
    from frictionstage.warmup import warm

    names = list(SHAPES) if args.all else (args.shape or list(DEFAULT_SHAPES))
    failed = []

    def done(r) -> None:
        if r.error:
            failed.append(r.name)
            print(f"frictionstage warmup: {r.name}: failed: {r.error}", file=sys.stderr)
        else:
            print(f"{r.name}: ready ({r.cpu_s:.1f} s CPU; {SHAPES[r.name][0]})", flush=True)

    warm(names, jobs=args.jobs, on_done=done)
    return EXIT_FAILURE if failed else 0
