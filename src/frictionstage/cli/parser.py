"""The command line's parser: every command's flags, their help and the types of their
values (the commands themselves are in the other modules of :mod:`frictionstage.cli`)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from frictionstage.warmup import DEFAULT_SHAPES, SHAPES

EXIT_INPUT = 2
EXIT_FAILURE = 1

# A number, negative or in e-notation too: argparse otherwise takes "-1e-4" for an option.
_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """argparse with negative numbers in e-notation taken as values, and errors in one line."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NUMBER

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _int(text: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if not value.is_integer():
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}")
    return int(value)


def _friction_help() -> str:
    from frictionstage.friction import FRICTION_LAWS

    return "friction law: " + "; ".join(
        f"{name} ({cls.summary})" for name, cls in FRICTION_LAWS.items()
    )


def _drive_choices() -> tuple[str, ...]:
    from frictionstage.drive import DRIVES

    return tuple(DRIVES)


def _drive_help() -> str:
    """Every registered drive kind with its summary and its flags."""
    from frictionstage.drive import DRIVES
    from frictionstage.driveflags import drive_flags

    def flags(cls: type) -> str:
        names = [f"--{fl.name}" for fl in drive_flags(cls)]
        return ": " + ", ".join(names) if names else ": give it in the problem file"

    return "; ".join(f"{kind} ({cls.summary}{flags(cls)})" for kind, cls in DRIVES.items())


def _flag_default(kind: str, fl: Any) -> str:
    """A drive flag's default for its help: the presets' own for the elliptical drive's
    settings that a preset sets, else the drive's."""
    from frictionstage.params import PRESET_DRIVES

    unit = f" {fl.unit}" if fl.unit else ""
    if kind == "elliptical" and all(fl.key in d for d in PRESET_DRIVES.values()):
        each = ", ".join(f"{name} {d[fl.key]:g}{unit}" for name, d in PRESET_DRIVES.items())
        return f" (default: the preset's: {each})"
    if fl.default is None:
        return ""
    value = f"{fl.default:g}" if isinstance(fl.default, float) else str(fl.default)
    return f" (default {value}{unit})"


def _add_drive_flags(
    p: argparse.ArgumentParser,
    kinds: tuple[str, ...] | None = None,
    names: tuple[str, ...] | None = None,
    prefix: str = "",
) -> None:
    """The flags of the registered drives (:func:`~frictionstage.driveflags.drive_flags`:
    the package's and the plugins'), each with every drive that takes it in its help; only
    those of ``kinds`` and ``names`` when given."""
    from frictionstage.drive import DRIVES
    from frictionstage.driveflags import flags_by_name

    drives = {k: c for k, c in DRIVES.items() if kinds is None or k in kinds}
    for name, by_kind in flags_by_name(drives).items():
        if names is not None and name not in names:
            continue
        first = next(iter(by_kind.values()))
        parts = []
        for kind, fl in by_kind.items():
            unit = f" [{fl.unit}]" if fl.unit else ""
            each = " (one per actuator)" if fl.per_actuator else ""
            parts.append(f"{kind} drive: {fl.doc}{unit}{each}{_flag_default(kind, fl)}")
        p.add_argument(
            f"--{name}",
            dest=first.dest,
            nargs="+" if first.per_actuator else None,
            type=_float if first.number and first.choices is None else None,
            choices=first.choices,
            default=None,
            metavar=None if first.choices else first.value_name,
            help=prefix + "; ".join(parts),
        )


def _preset_help() -> str:
    from frictionstage.params import PRESETS

    return "parameter preset: " + "; ".join(p.describe() for p in PRESETS.values())


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="frictionstage",
        description="Simulate and analyse friction-drive X-Y-theta positioning stages.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_simulate_command(sub)
    _add_bondgraph_command(sub)
    _add_reproduce_command(sub)
    _add_move_command(sub)
    _add_track_command(sub)
    _add_analyze_command(sub)
    _add_export_fmu_command(sub)
    _add_datasheet_command(sub)
    _add_warmup_command(sub)
    _add_study_command(sub)
    _add_fit_parser(sub)
    return parser


def _add_simulate_command(sub: Any) -> None:
    """The ``simulate`` command and its flags."""

    sim = sub.add_parser("simulate", help="simulate the stage under a drive")
    sim.add_argument(
        "--duration",
        type=_float,
        default=None,
        metavar="S",
        help="simulated time [s] (default: the problem file's [run] duration)",
    )
    sim.add_argument(
        "--schedule",
        type=Path,
        default=None,
        metavar="FILE",
        help="a drive schedule: [[schedule]] segments, each a duration or a number of cycles "
        "with its own drive fields or at rest (docs/drive_schedules.md); sets the duration",
    )
    sim.add_argument(
        "--drive",
        choices=_drive_choices(),
        default=None,
        help=_drive_help(),
    )
    _add_drive_flags(sim)
    _add_model_args(sim)
    _add_param_args(sim)
    _add_solver_flags(sim)
    sim.add_argument(
        "--mat",
        action="store_true",
        help="also write trajectory.mat (MATLAB: the d77.m states in its order, the "
        "parameters as a struct, the units and the event legend)",
    )
    sim.add_argument(
        "--netcdf",
        action="store_true",
        help="also write trajectory.nc, the labelled Dataset (xarray.open_dataset reads it)",
    )
    sim.add_argument(
        "--plot",
        action="store_true",
        help="also draw quicklook.png: pose, velocities and contact forces against time "
        "(about a second of CPU for matplotlib, so not by default)",
    )
    _add_out_args(sim)
    _add_progress_args(sim)


def _add_bondgraph_command(sub: Any) -> None:
    """The ``bondgraph`` command and its flags."""
    bg = sub.add_parser("bondgraph", help="draw a bond graph and write its derived state equations")
    bg.add_argument(
        "--graph",
        default="stage",
        metavar="G",
        help="stage (default), figure7, stage_exact, stage_tip_compliance, or a TOML file",
    )
    _add_out_args(bg)


def _add_reproduce_command(sub: Any) -> None:
    """The ``reproduce`` command and its flags."""
    rep = sub.add_parser("reproduce", help="reproduce chapter 4 of the thesis (figures 9-32)")
    _add_out_args(rep)
    _add_progress_args(rep)


def _add_move_command(sub: Any) -> None:
    """The ``move`` command and its flags."""

    mv = sub.add_parser(
        "move",
        help="closed-loop move to a pose on the full hybrid model",
        description="Closed-loop move on the full hybrid model. The controller has its own "
        "model (--preset, --params, --set) and calibrates on it; the plant is that model "
        "changed by --plant-params, --plant-set and the model-option flags (--friction, "
        "--kinematics, --tripod, --normal-contact, --external-load). Exit status 1 if the "
        "move does not settle.",
    )
    mv.add_argument(
        "--to",
        nargs=3,
        type=_float,
        required=True,
        metavar=("X", "Y", "THETA"),
        help="target pose [m, m, rad]",
    )
    mv.add_argument(
        "--hold-cycles",
        type=_int,
        default=20,
        metavar="N",
        help="cycles to hold inside the window (default 20)",
    )
    mv.add_argument(
        "--max-cycles",
        type=_int,
        default=None,
        metavar="N",
        help="give up after this many drive cycles (default: 1.25 times the drive's own limit "
        "for the travel, plus 400 for the fine approach)",
    )
    _add_loop_args(mv)
    _add_param_args(mv)
    _add_out_args(mv)
    _add_progress_args(mv)


def _add_track_command(sub: Any) -> None:
    """The ``track`` command and its flags."""

    tr = sub.add_parser(
        "track",
        help="closed-loop tracking of a circle",
        description="Closed-loop tracking of a circle on the full hybrid model (plant and "
        "controller's model as for move). Exit status 1 if the peak tracking error exceeds "
        "--max-error (or theta's --max-angle-error).",
    )
    tr.add_argument(
        "--circle",
        nargs=2,
        type=_float,
        required=True,
        metavar=("RADIUS", "PERIOD"),
        help="circle radius [m] and period [s]",
    )
    tr.add_argument(
        "--periods",
        type=_float,
        default=1.0,
        metavar="N",
        help="number of periods to track (default 1)",
    )
    tr.add_argument(
        "--max-error",
        type=_float,
        default=1e-7,
        metavar="M",
        help="largest acceptable x-y tracking error [m] (default 1e-7)",
    )
    tr.add_argument(
        "--max-angle-error",
        type=_float,
        default=1e-6,
        metavar="RAD",
        help="largest acceptable theta tracking error [rad] (default 1e-6)",
    )
    _add_loop_args(tr)
    _add_param_args(tr)
    _add_out_args(tr)
    _add_progress_args(tr)


def _add_analyze_command(sub: Any) -> None:
    """The ``analyze`` command and its flags."""
    ana = sub.add_parser("analyze", help="controllability analysis of an actuator layout")
    _add_param_args(ana)
    ana.add_argument(
        "--layout",
        nargs="+",
        type=_float,
        default=None,
        metavar="DEG",
        help="actuator angles on their circle [deg] (one per actuator), or x y pairs [m]",
    )
    ana.add_argument(
        "--pose",
        nargs=3,
        type=_float,
        default=(0.0, 0.0, 0.0),
        metavar=("X", "Y", "THETA"),
        help="stage pose [m, m, rad]",
    )
    ana.add_argument(
        "--voltages",
        action="store_true",
        help="the thesis's open question (section 3.6): controllability and observability with "
        "the element voltages as inputs, about in-contact operating points of the hybrid model "
        "and on the per-cycle map, for the problem's elliptical drive",
    )
    _add_drive_flags(
        ana, kinds=("elliptical",), names=("directions", "amplitude", "frequency"),
        prefix="with --voltages: ",
    )  # fmt: skip
    ana.set_defaults(drive=None)
    ana.add_argument(
        "--horizon", type=_float, default=0.25, metavar="PERIODS",
        help="Gramian horizon for --voltages [drive periods] (default 0.25)",
    )  # fmt: skip
    ana.add_argument(
        "--no-cycle-maps", action="store_true",
        help="with --voltages: skip the per-cycle maps (some 70 one-period runs)",
    )  # fmt: skip


def _add_export_fmu_command(sub: Any) -> None:
    """The ``export-fmu`` command and its flags."""
    fmu = sub.add_parser(
        "export-fmu", help="write an FMI 2.0 co-simulation FMU of the stage (needs pythonfmu)"
    )
    _add_param_args(fmu)
    fmu.add_argument("--out", required=True, metavar="FILE.fmu", help="the FMU file to write")
    fmu.add_argument(
        "--schedule", default=None, metavar="FILE.toml",
        help="a drive schedule ([[schedule]] tables) the FMU follows in its default "
        "experiment (default: the problem file's [[run.schedule]]); its parameter "
        "follow_schedule = 0 hands the drive to the inputs",
    )  # fmt: skip
    fmu.add_argument(
        "--overwrite", action="store_true", help="replace an existing file that is not an FMU"
    )


def _add_datasheet_command(sub: Any) -> None:
    """The ``datasheet`` command and its flags."""
    from frictionstage.friction import FRICTION_LAWS

    ds = sub.add_parser(
        "datasheet",
        help="the stage's datasheet: velocity, force, holding, resolution, amplifier",
        description="Compute the figures a piezo-motor vendor publishes from the full hybrid "
        "model, each with its conditions, and write datasheet.json, datasheet.html, the "
        "figures (PNG and SVG) and problem.toml.",
    )
    _add_param_args(ds)
    ds.add_argument(
        "--holding-law", action="append", default=None, choices=tuple(FRICTION_LAWS),
        metavar="LAW", help="a law whose holding force is stated (repeatable; default: the "
        "problem's law, stick-slip and lugre)",
    )  # fmt: skip
    ds.add_argument("--directions", type=int, default=None, metavar="N",
                    help="directions of the polar figure (default 24)")  # fmt: skip
    ds.add_argument("--loads", type=int, default=None, metavar="N",
                    help="loads of the force-velocity curve (default 9)")  # fmt: skip
    ds.add_argument("--measure-cycles", type=int, default=None, metavar="N",
                    help="cycles averaged for every steady figure (default 10)")  # fmt: skip
    ds.add_argument("--settle-cycles", type=int, default=None, metavar="N",
                    help="start-up cycles left out (default 10)")  # fmt: skip
    ds.add_argument("--compare", default=None, metavar="OTHER.toml",
                    help="a second problem file: its datasheet beside this one")  # fmt: skip
    _add_scheduler_args(ds, "the runs go")
    _add_out_args(ds)
    _add_progress_args(ds)


def _add_warmup_command(sub: Any) -> None:
    """The ``warmup`` command and its flags."""
    wu = sub.add_parser(
        "warmup",
        help="compile the simulation cores ahead of time, several at once",
        description="Compile the cores of the named model shapes (default: "
        + ", ".join(DEFAULT_SHAPES)
        + "), each in a process of its own, --jobs at a time.  A core is compiled once per "
        "shape and cached on disk by numba (where: docs/troubleshooting.md); later "
        "processes load it in well under a second.",
    )
    wu.add_argument(
        "--shape", action="append", default=None, choices=tuple(SHAPES), metavar="NAME",
        help="a shape to compile (repeatable): " + "; ".join(
            f"{name} ({text})" for name, (text, _) in SHAPES.items()
        ),
    )  # fmt: skip
    wu.add_argument("--all", action="store_true", help="every shape")
    wu.add_argument(
        "--jobs", type=_int, default=None, metavar="N",
        help="processes at a time (default: the CPU count)",
    )  # fmt: skip


def _add_study_command(sub: Any) -> None:
    """The ``study`` command and its flags."""
    stu = sub.add_parser(
        "study",
        help="a sweep or Monte Carlo study into a resumable Zarr store, with a report",
        description="Run every case of a study file (a [problem], the [axes], the [study] "
        "sampling) into the Zarr store STORE, written as cases finish; running the same "
        "command again resumes.  See docs/studies.md.",
    )
    stu.add_argument("study_file", metavar="STUDY.toml", help="the study file")
    stu.add_argument("--out", required=True, metavar="STORE", help="the store (a folder)")
    stu.add_argument(
        "--scheduler",
        default="local",
        metavar="WHERE",
        help="local (a process pool, the default), dask-local (a dask LocalCluster), inline "
        "(in this process, no workers) or the address of a running dask scheduler "
        "(tcp://HOST:8786)",
    )
    stu.add_argument(
        "--workers", type=_int, default=None, metavar="N",
        help="worker processes for local and dask-local (default: the CPU count)",
    )  # fmt: skip
    stu.add_argument(
        "--retries", type=_int, default=2, metavar="N",
        help="times a case whose worker died is run again before it fails (default 2)",
    )  # fmt: skip
    stu.add_argument(
        "--worker-timeout", type=_float, default=60.0, metavar="S",
        help="give up after this long without any worker [s] (default 60)",
    )  # fmt: skip
    stu.add_argument(
        "--task-seconds", type=_float, default=1.0, metavar="S",
        help="work per task: cases are batched to about this [s] (default 1)",
    )  # fmt: skip
    stu.add_argument(
        "--retry-failed", action="store_true", help="compute the failed cases of a store again"
    )
    stu.add_argument(
        "--repair",
        action="store_true",
        help="compute the cases of a damaged store's unreadable chunks again (otherwise a "
        "damaged store is refused, naming what is broken)",
    )
    stu.add_argument("--no-report", action="store_true", help="do not write STORE/report.html")
    stu.add_argument(
        "--allow-failures",
        action="store_true",
        help="exit 0 even when cases failed (otherwise 1; the failures are stored either way)",
    )
    _add_progress_args(stu)


def _add_scheduler_args(p: argparse.ArgumentParser, what: str) -> None:
    """``--scheduler`` and ``--workers`` of a command whose runs go to the study engine."""
    from frictionstage.study.schedulers import SCHEDULERS

    p.add_argument(
        "--scheduler", default="local", metavar="WHERE",
        help=f"where {what}: {', '.join(SCHEDULERS)} or the address of a running dask "
        "scheduler (tcp://HOST:8786); default local (a process pool)",
    )  # fmt: skip
    p.add_argument(
        "--workers", type=_int, default=None, metavar="N",
        help="worker processes for local and dask-local (default: the CPU count)",
    )  # fmt: skip


def _add_fit_parser(sub: Any) -> None:
    from frictionstage.identify.experiments import ACCEPTED_UNITS, CHANNEL_KINDS

    kinds = "; ".join(
        f"{k.name} ({', '.join(k.index)} -> {', '.join(k.values)})" for k in CHANNEL_KINDS.values()
    )
    fit = sub.add_parser(
        "fit",
        help="fit the model's parameters to a stage's measurements (identification)",
        description="Fit free problem fields to the measured channels of an experiment file "
        f"by weighted least squares, channels: {kinds}; units SI only "
        f"({', '.join(ACCEPTED_UNITS)}).  Writes fitted.toml (a problem file every command "
        "takes), fitted-EXPERIMENT.toml, fit.json, residual plots and fit.html into --out.  "
        "See docs/identification.md.",
    )
    fit.add_argument("experiments", metavar="EXPERIMENTS.toml", help="the experiment file")
    fit.add_argument(
        "--free", action="append", required=True, metavar="NAME[=LO:HI[:log|linear]]",
        help="a free parameter: a stage parameter by name or thesis symbol (kz, mu, gap, "
        "bearing_damping) or any problem field by dotted path (model.friction.mu_s, "
        "drive.amplitude); bounds optional; positive quantities are fitted in log scale "
        "unless :linear; repeatable",
    )  # fmt: skip
    fit.add_argument(
        "--start", action="append", default=[], metavar="NAME=VALUE",
        help="start a free parameter here instead of at the experiment file's value",
    )  # fmt: skip
    fit.add_argument(
        "--validate", default=None, metavar="EXPERIMENTS.toml",
        help="held-back experiments, predicted with the fitted values (besides those marked "
        "validate = true)",
    )  # fmt: skip
    fit.add_argument(
        "--profile", action="append", default=[], metavar="NAME",
        help="the chi2 profile of a free parameter, the others refitted (repeatable)",
    )  # fmt: skip
    fit.add_argument(
        "--profile-points", type=_int, default=9, metavar="N",
        help="values of a profile (default 9, over +-3 standard errors)",
    )  # fmt: skip
    _add_scheduler_args(fit, "the model runs")
    fit.add_argument(
        "--max-evaluations", type=_int, default=50, metavar="N",
        help="residual evaluations of the optimiser (default 50; a Jacobian costs two runs "
        "per free parameter and experiment more)",
    )  # fmt: skip
    fit.add_argument(
        "--step", type=_float, default=1e-3, metavar="H",
        help="finite-difference step in the fit's coordinates (default 1e-3: 0.1 %% of a "
        "log-scaled value)",
    )  # fmt: skip
    _add_out_args(fit)
    _add_progress_args(fit)


def _add_model_args(p: argparse.ArgumentParser, plant: bool = False) -> None:
    """The model-option flags: the friction law from the registry, the others (a word from
    a list, or numbers such as the external load's) from
    :class:`~frictionstage.modeloptions.ModelOptions`' field metadata
    (:func:`~frictionstage.modeloptions.option_flags`); for the closed loop (``plant``) they
    change the plant only and are named for it (``--plant-friction``, with ``--friction``
    kept as an alias)."""
    from frictionstage.friction import FRICTION_LAWS
    from frictionstage.modeloptions import option_flags

    def names(name: str) -> tuple[str, ...]:
        return (f"--plant-{name}", f"--{name}") if plant else (f"--{name}",)

    p.add_argument(
        *names("friction"), dest="friction", default=None, metavar="LAW",
        choices=tuple(FRICTION_LAWS),
        help=_friction_help(),
    )  # fmt: skip
    for opt in option_flags():
        if opt.choices is not None:
            p.add_argument(
                *names(opt.flag), dest=opt.dest, default=None, choices=opt.choices, help=opt.doc
            )
        else:
            p.add_argument(
                *names(opt.flag), dest=opt.dest, default=None, nargs=len(opt.metavar or ()),
                type=_float, metavar=opt.metavar, help=opt.doc,
            )  # fmt: skip


def _add_solver_flags(p: argparse.ArgumentParser) -> None:
    """The solver settings given by a flag, from
    :func:`~frictionstage.problem.solver_flags` (field metadata)."""
    from frictionstage.problem import solver_flags

    for dest, flag, metavar, unit, doc, default in solver_flags():
        shown = f" [{unit}]" if unit else ""
        p.add_argument(
            f"--{flag}", dest=dest, type=_float, default=None, metavar=metavar,
            help=f"{doc}{shown} (default {default:g}{' ' + unit if unit else ''})",
        )  # fmt: skip


def _add_param_args(p: argparse.ArgumentParser) -> None:
    from frictionstage.params import PRESETS

    p.add_argument(
        "--preset", default=None, metavar="NAME", choices=tuple(PRESETS), help=_preset_help()
    )
    p.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="MODULE",
        help="import a module (or a .py file) that registers friction laws, drives or outputs "
        "before anything else; repeatable; recorded in the problem (a problem file names "
        "its own as plugins = [...])",
    )
    p.add_argument(
        "--params",
        default=None,
        metavar="FILE.toml",
        help="problem file: preset, [parameters], [model], [drive], [solver] (--preset replaces "
        "its preset; --set and the other flags override its values)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a parameter by name or thesis symbol, or any problem field by dotted "
        "path (drive.amplitude=120, model.friction=lugre); repeatable",
    )


def _add_out_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into a folder that holds other files (they are kept)",
    )


def _add_loop_args(p: argparse.ArgumentParser) -> None:
    """The closed loop's flags: the plant, the sensor and the drive."""
    plant = p.add_argument_group(
        "plant (the controller's model is --preset/--params/--set; these change the plant only)"
    )
    plant.add_argument(
        "--plant-set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="change the plant only: a parameter by name or thesis symbol, or a problem field "
        "by dotted path (model.friction=lugre); repeatable",
    )
    plant.add_argument(
        "--plant-params",
        default=None,
        metavar="FILE.toml",
        help="problem file applied to the plant only, on top of the model",
    )
    _add_model_args(plant, plant=True)
    sensor = p.add_argument_group("sensor")
    sensor.add_argument(
        "--sensor-resolution",
        type=_float,
        default=1e-10,
        metavar="M",
        help="position sensor resolution [m] (default 1e-10)",
    )
    sensor.add_argument(
        "--angle-resolution",
        type=_float,
        default=1e-9,
        metavar="RAD",
        help="angle sensor resolution [rad] (default 1e-9)",
    )
    sensor.add_argument(
        "--sensor-noise",
        type=_float,
        default=0.0,
        metavar="M_RMS",
        help="RMS sensor noise on x and y [m] (default 0)",
    )
    sensor.add_argument(
        "--angle-noise",
        type=_float,
        default=0.0,
        metavar="RAD_RMS",
        help="RMS sensor noise on theta [rad] (default 0)",
    )
    sensor.add_argument("--seed", type=_int, default=0, metavar="N", help="sensor noise seed")
    p.add_argument(
        "--no-refit",
        action="store_true",
        help="keep the controller's model as given: no identification from the run's record "
        "when the model and the sensor disagree beyond the sensor's noise (a held drive ten "
        "times off the model then stops the drive; see docs)",
    )
    drive = p.add_argument_group("drive")
    drive.add_argument(
        "--frequency",
        type=_float,
        default=None,
        metavar="HZ",
        help="drive frequency [Hz] (default: the model's drive, else its preset's)",
    )
    drive.add_argument(
        "--max-amplitude",
        type=_float,
        default=None,
        metavar="V",
        help="drive amplitude the controller uses [V] (default: the model's drive, else its "
        "preset's)",
    )


def _add_progress_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--progress", dest="progress", action="store_true", default=None, help="show a progress bar"
    )
    g.add_argument(
        "--no-progress", dest="progress", action="store_false", help="never show a progress bar"
    )
    g.add_argument(
        "--log-progress", dest="progress", action="store_const", const="log",
        help="a progress line every few seconds instead of a bar (for logs)",
    )  # fmt: skip
