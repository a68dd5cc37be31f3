"""Command-line tool: a thin layer over the library that only parses and prints.

Every command builds a :class:`~frictionstage.problem.Problem` the same way, lowest
precedence first: a problem file (``--params FILE.toml``: ``preset``, ``[parameters]``,
``[model]``, ``[drive]``, ``[solver]``), then ``--preset`` (which replaces the file's
``preset``, the base its sections sit on), then ``--set`` and the other flags.  A field
given twice on one level with different values is refused, naming both.  Every command
that writes an output folder writes the problem it ran into it as ``problem.toml``, so a
run can be repeated from its own output (``simulate --params OUT/problem.toml``).  Every
bad input ends in a one-line message naming the field and the reason, and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from frictionstage.params import ParameterError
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
    """Every registered drive kind with its summary, the package's with their flags."""
    from frictionstage.drive import DRIVES

    flags = {
        "elliptical": "--amplitude, --frequency, --ellipse-ratio, --phase, --directions",
        "dc": "--press-voltage, --lateral-amplitude, --frequency, --directions",
        "harmonic": "give it in the problem file",
        "samples": "--waveform FILE.csv, --interpolation",
    }
    return "; ".join(
        f"{kind} ({cls.summary}{': ' + flags[kind] if kind in flags else ''})"
        for kind, cls in DRIVES.items()
    )


def _per_preset(key: str, unit: str) -> str:
    """The value of a preset's drive setting for each preset, for a help text."""
    from frictionstage.params import PRESETS

    return ", ".join(f"{name} {p.drive[key]:g} {unit}" for name, p in PRESETS.items())


def _default_of(cls: type, name: str, unit: str) -> str:
    """A dataclass field's default with its unit, for a help text."""
    import dataclasses

    value = {f.name: f.default for f in dataclasses.fields(cls)}[name]
    return f"{value:g} {unit}"


def _preset_help() -> str:
    from frictionstage.params import PRESETS

    return "parameter preset: " + "; ".join(p.describe() for p in PRESETS.values())


def _build_parser() -> argparse.ArgumentParser:
    from frictionstage.drive import DCDrive
    from frictionstage.friction import FRICTION_LAWS
    from frictionstage.modeloptions import KINEMATICS, NORMAL_CONTACTS, TRIPODS

    parser = _Parser(
        prog="frictionstage",
        description="Simulate and analyse friction-drive X-Y-theta positioning stages.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = sub.add_parser("simulate", help="simulate the stage under a drive")
    sim.add_argument(
        "--directions",
        nargs="+",
        type=_float,
        default=None,
        metavar="DEG",
        help="ellipse-plane direction of each actuator [deg] (one per actuator)",
    )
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
        "--amplitude",
        type=_float,
        default=None,
        metavar="V",
        help="elliptical drive amplitude [V] (default: the preset's: "
        f"{_per_preset('amplitude', 'V')})",
    )
    sim.add_argument(
        "--frequency",
        type=_float,
        default=None,
        metavar="HZ",
        help="drive frequency [Hz] (default: the preset's: "
        f"{_per_preset('frequency', 'Hz')}; dc drive {_default_of(DCDrive, 'frequency', 'Hz')})",
    )
    sim.add_argument(
        "--ellipse-ratio",
        type=_float,
        default=None,
        metavar="R",
        help="elliptical drive: horizontal/vertical tip amplitude ratio",
    )
    sim.add_argument(
        "--phase",
        type=_float,
        default=None,
        metavar="DEG",
        help="elliptical drive: phase of every actuator [deg]",
    )
    sim.add_argument(
        "--drive",
        choices=_drive_choices(),
        default=None,
        help=_drive_help(),
    )
    sim.add_argument(
        "--press-voltage",
        type=_float,
        default=None,
        metavar="V",
        help="dc drive: common DC voltage pressing the tips up [V] (default "
        f"{_default_of(DCDrive, 'press_voltage', 'V')})",
    )
    sim.add_argument(
        "--lateral-amplitude",
        type=_float,
        default=None,
        metavar="V",
        help="dc drive: voltage amplitude of the lateral tip motion [V] (default "
        f"{_default_of(DCDrive, 'lateral_amplitude', 'V')})",
    )
    sim.add_argument(
        "--waveform",
        default=None,
        metavar="FILE.csv",
        help="samples drive: columns time_s, e_<element>_<actuator> [V], one "
        "period from t = 0 to T, the last row equal to the first",
    )
    sim.add_argument(
        "--interpolation",
        default=None,
        choices=("quintic", "cubic"),
        help="samples drive: the periodic spline (default quintic)",
    )
    sim.add_argument(
        "--external-load",
        nargs=3,
        type=_float,
        default=None,
        metavar=("FX", "FY", "TZ"),
        help="constant load on the stage [N, N, N m]",
    )
    _add_model_args(sim, FRICTION_LAWS, KINEMATICS, TRIPODS, NORMAL_CONTACTS)
    _add_param_args(sim)
    sim.add_argument(
        "--rtol",
        type=_float,
        default=None,
        metavar="R",
        help="relative tolerance (default: the converged default)",
    )
    sim.add_argument(
        "--sample-interval",
        type=_float,
        default=None,
        metavar="S",
        help="trajectory sample interval [s] (default 1e-6)",
    )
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

    bg = sub.add_parser("bondgraph", help="draw a bond graph and write its derived state equations")
    bg.add_argument(
        "--graph",
        default="stage",
        metavar="G",
        help="stage (default), figure7, stage_exact, stage_tip_compliance, or a TOML file",
    )
    _add_out_args(bg)

    rep = sub.add_parser("reproduce", help="reproduce chapter 4 of the thesis (figures 9-32)")
    _add_out_args(rep)
    _add_progress_args(rep)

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
    _add_loop_args(mv, FRICTION_LAWS, KINEMATICS, TRIPODS, NORMAL_CONTACTS)
    _add_param_args(mv)
    _add_out_args(mv)
    _add_progress_args(mv)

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
    _add_loop_args(tr, FRICTION_LAWS, KINEMATICS, TRIPODS, NORMAL_CONTACTS)
    _add_param_args(tr)
    _add_out_args(tr)
    _add_progress_args(tr)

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
    ana.add_argument(
        "--directions", nargs="+", type=_float, default=None, metavar="DEG",
        help="with --voltages: the drive's ellipse-plane directions [deg] (one per actuator)",
    )  # fmt: skip
    ana.add_argument(
        "--amplitude", type=_float, default=None, metavar="V",
        help=f"with --voltages: the drive amplitude [V] (default: the preset's: "
        f"{_per_preset('amplitude', 'V')})",
    )  # fmt: skip
    ana.add_argument(
        "--frequency", type=_float, default=None, metavar="HZ",
        help=f"with --voltages: the drive frequency [Hz] (default: the preset's: "
        f"{_per_preset('frequency', 'Hz')})",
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
    _add_fit_parser(sub)
    return parser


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


def _add_model_args(p, laws, kinematics, tripods, contacts, plant: bool = False) -> None:
    """The model-option flags; for the closed loop (``plant``) they change the plant only
    and are named for it (``--plant-friction``, with ``--friction`` kept as an alias)."""

    def names(name: str) -> tuple[str, ...]:
        return (f"--plant-{name}", f"--{name}") if plant else (f"--{name}",)

    p.add_argument(
        *names("friction"), dest="friction", default=None, metavar="LAW", choices=tuple(laws),
        help=_friction_help(),
    )  # fmt: skip
    p.add_argument(
        *names("kinematics"), dest="kinematics", default=None, choices=kinematics,
        help="thesis (eqs 58-59, 66) or exact (true lever arms)",
    )  # fmt: skip
    p.add_argument(
        *names("tripod"), dest="tripod", default=None, choices=tripods,
        help="linear (the constant Jacobian) or nonlinear (equations 1-3)",
    )  # fmt: skip
    p.add_argument(
        *names("normal-contact"), dest="normal_contact", default=None, choices=contacts,
        help="state (Fcz states), algebraic or preload",
    )  # fmt: skip
    p.add_argument(
        *names("model"), dest="equations", default=None, choices=("hand", "bondgraph"),
        help="the equations: hand (the derivation of frictionstage.engine.model, default) or "
        "bondgraph (derived from the stage's bond graph)",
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


def _add_loop_args(p: argparse.ArgumentParser, laws, kinematics, tripods, contacts) -> None:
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
    _add_model_args(plant, laws, kinematics, tripods, contacts, plant=True)
    plant.add_argument(
        "--plant-external-load",
        "--external-load",
        dest="external_load",
        nargs=3,
        type=_float,
        default=None,
        metavar=("FX", "FY", "TZ"),
        help="constant load on the plant [N, N, N m]",
    )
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


# ---------------------------------------------------------------------- building a problem
def _parse_set_value(path: str, text: str) -> Any:
    """A ``--set`` value: a TOML literal (numbers, strings, lists), else the plain text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if "," in text:
            return [_parse_set_value(path, part.strip()) for part in text.split(",")]
        return text


def _set_names(assignments: Sequence[str]) -> list[str]:
    """The field names ``--set`` changes (parameters resolved from thesis symbols)."""
    from frictionstage.params import StageParameters

    out = []
    for item in assignments:
        key = item.partition("=")[0].strip()
        if "." in key:
            out.append(key.rsplit(".", 1)[-1])
        elif key:
            try:
                out.append(StageParameters.resolve_name(key))
            except ParameterError:
                pass
    return out


def _field_of(key: str) -> str:
    """The dotted path a ``--set`` key changes (``kz`` and ``parameters.kz`` are
    ``parameters.contact_stiffness``)."""
    from frictionstage.params import StageParameters

    section, dot, rest = key.partition(".")
    if not dot:
        return f"parameters.{StageParameters.resolve_name(key)}"
    if section == "parameters" and "." not in rest:
        try:
            return f"parameters.{StageParameters.resolve_name(rest)}"
        except ParameterError:
            return key  # with_values names it
    return key


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return float(a) == float(b)
    return a == b


def _given_once(given: dict[str, tuple[str, Any]], path: str, how: str, value: Any) -> None:
    """Record that ``how`` sets ``path`` to ``value``; refused, naming both, when another
    input already set it to something else (one value per field)."""
    if path in given and not _same(given[path][1], value):
        raise ParameterError(f"{given[path][0]} and {how} both set {path}; give one")
    given.setdefault(path, (how, value))


#: Flags (their ``args`` names) that set one problem field each, by dotted path.
_FLAG_FIELDS = {
    "friction": ("--friction", "model.friction"),
    "kinematics": ("--kinematics", "model.kinematics"),
    "tripod": ("--tripod", "model.tripod"),
    "normal_contact": ("--normal-contact", "model.normal_contact"),
    "equations": ("--equations", "model.equations"),
    "external_load": ("--external-load", "model.external_load"),
    "rtol": ("--rtol", "solver.rtol"),
    "sample_interval": ("--sample-interval", "solver.sample_interval"),
    "amplitude": ("--amplitude", "drive.amplitude"),
    "ellipse_ratio": ("--ellipse-ratio", "drive.ellipse_ratio"),
    "phase": ("--phase", "drive.phase_deg"),
    "frequency": ("--frequency", "drive.frequency"),
    "directions": ("--directions", "drive.directions_deg"),
    "press_voltage": ("--press-voltage", "drive.press_voltage"),
    "lateral_amplitude": ("--lateral-amplitude", "drive.lateral_amplitude"),
    "waveform": ("--waveform", "drive.waveform"),
    "interpolation": ("--interpolation", "drive.interpolation"),
}


def _check_one_value(args: argparse.Namespace) -> None:
    """Every field takes one value: two ``--set`` of one field (by name, symbol or path), or
    a ``--set`` and the flag of that field, with different values are refused, naming both."""
    given: dict[str, tuple[str, Any]] = {}
    for item in args.set:
        if "=" not in item:
            raise ParameterError(f"--set {item!r}: expected NAME=VALUE")
        key, _, text = item.partition("=")
        key = key.strip()
        _given_once(given, _field_of(key), f"--set {item.strip()}", _parse_set_value(key, text))
    if getattr(args, "command", None) not in ("simulate", "export-fmu", "analyze"):
        return  # the loop commands' flags change the plant, not the model
    for name, (flag, path) in _FLAG_FIELDS.items():
        value = getattr(args, name, None)
        if value is not None and path in given:
            shown = " ".join(map(str, value)) if isinstance(value, list) else value
            _given_once(given, path, f"{flag} {shown}", value)


def _overrides(problem, assignments: Sequence[str]):
    """``--set`` on top of a problem: parameters by name or symbol, others by path."""
    import os

    from frictionstage.params import StageParameters

    names: list[str] = []
    paths: dict[str, Any] = {}
    for item in assignments:
        if "=" not in item:
            raise ParameterError(f"--set {item!r}: expected NAME=VALUE")
        key, _, text = item.partition("=")
        key = key.strip()
        if "." in key:
            paths[key] = _parse_set_value(key, text.strip())
            if key == "drive.waveform" and isinstance(paths[key], str):
                paths[key] = os.path.abspath(paths[key])  # a command-line path: this folder
        else:
            StageParameters.resolve_name(key)  # names the field when unknown
            names.append(item)
    if names:
        problem = problem.replace(parameters=problem.parameters.with_overrides(names))
    if paths:
        problem = problem.with_values(paths)
    return problem


def _file_preset(path: str) -> Any:
    """The ``preset`` a (readable, valid) problem file names, or None."""
    text = Path(path).read_bytes().decode("utf-8").removeprefix("\ufeff")
    return tomllib.loads(text).get("preset")


def load_problem_args(args: argparse.Namespace):
    """The problem file, then ``--preset``, then ``--set`` and the other flags.

    Precedence, lowest first: the problem file's values sit on its own ``preset``;
    ``--preset`` replaces that preset (the base the file's sections are applied to, with
    a note when the file named another); ``--set`` and the flags override both.  Every
    field takes one value: two inputs of one field on one level (``--set kz=...`` and
    ``--set contact_stiffness=...``, or ``--set drive.amplitude=...`` and ``--amplitude``)
    with different values are refused, naming both.

    Returns (problem, run table of the file).
    """
    from frictionstage.problem import Problem, load_problem

    _check_one_value(args)
    problem = Problem.from_preset(args.preset or "thesis")
    run: dict[str, Any] = {}
    if args.params is not None:
        # the file's values on top of its own preset, or of --preset when given
        problem, run = load_problem(args.params, preset=args.preset)
        own = _file_preset(args.params) if args.preset else None
        if own not in (None, args.preset):
            print(
                f"frictionstage {args.command}: note: --preset {args.preset} replaces the "
                f"file's preset = {own!r}",
                file=sys.stderr,
            )
    if getattr(args, "plugin", None):
        from frictionstage.plugins import load

        own_plugins = load(args.plugin, source="--plugin")
        problem = problem.replace(plugins=tuple(dict.fromkeys((*problem.plugins, *own_plugins))))
    problem = _overrides(problem, args.set)
    changes = {
        name: getattr(args, name)
        for name in ("friction", "kinematics", "tripod", "normal_contact", "equations")
        if getattr(args, name, None) is not None
    }
    if getattr(args, "external_load", None) is not None:
        changes["external_load"] = tuple(args.external_load)
    if changes:
        problem = problem.replace(model=problem.model.replace(**changes))
    unused = problem.model.unused_parameters()
    for name in _set_names(args.set):
        if name in unused:
            raise ParameterError(f"--set {name}: {unused[name]}; the change would have no effect")
    return problem, run


_DRIVE_FLAGS = {
    "amplitude": ("--amplitude", "amplitude"),
    "ellipse_ratio": ("--ellipse-ratio", "ellipse_ratio"),
    "phase": ("--phase", "phase_deg"),
    "press_voltage": ("--press-voltage", "press_voltage"),
    "lateral_amplitude": ("--lateral-amplitude", "lateral_amplitude"),
    "waveform": ("--waveform", "waveform"),
    "interpolation": ("--interpolation", "interpolation"),
}
_FLAGS_OF = {
    "elliptical": ("amplitude", "ellipse_ratio", "phase", "frequency", "directions"),
    "dc": ("press_voltage", "lateral_amplitude", "frequency", "directions"),
    "samples": ("waveform", "interpolation"),
    "harmonic": ("frequency",),
}


def _drive_from_flags(args: argparse.Namespace, problem):
    """The drive of ``simulate``: the problem's, with the drive flags applied; a flag the
    chosen drive does not use is refused, naming it."""
    from frictionstage.drive import drive_from_mapping
    from frictionstage.params import PRESET_DRIVES

    current = problem.drive
    kind = args.drive or current.kind
    given = {
        name: getattr(args, name)
        for name in (*_DRIVE_FLAGS, "frequency", "directions")
        if getattr(args, name, None) is not None
    }
    unused = [n for n in given if n not in _FLAGS_OF.get(kind, ())]
    if unused:
        flag = _DRIVE_FLAGS.get(unused[0], (f"--{unused[0]}", ""))[0]
        raise ParameterError(
            f"{flag}: not used by the {kind} drive (its settings: "
            f"{', '.join('--' + f.replace('_', '-') for f in _FLAGS_OF.get(kind, ()))})"
        )
    if kind == "samples" == current.kind and "waveform" not in given:
        # the problem's own samples (e.g. simulate --params OUT/problem.toml), in memory
        return problem.with_values({f"drive.{k}": v for k, v in given.items()})
    if kind == current.kind and kind != "samples":
        table = current.to_dict()
    elif kind == "elliptical":
        preset = PRESET_DRIVES.get(problem.preset or "thesis", PRESET_DRIVES["thesis"])
        table = {"kind": kind, **preset}
    elif kind == "dc":
        table = {"kind": kind}
    elif kind == "samples":
        table = {"kind": kind}
    else:
        raise ParameterError(
            f"--drive {kind}: give the {kind} drive in the problem file ([drive] kind = "
            f"{kind!r} and its fields)"
        )
    if kind in ("elliptical", "dc") and "directions_deg" not in table:
        table["directions_deg"] = [0.0] * problem.n_actuators
    for name, value in given.items():
        field = "directions_deg" if name == "directions" else _DRIVE_FLAGS.get(name, ("", name))[1]
        table[field] = list(value) if isinstance(value, list) else value
    if kind == "samples" and "waveform" not in table:
        raise ParameterError("--waveform: the samples drive needs a CSV file of the waveform")
    drive = drive_from_mapping(table, source="drive")
    return problem.replace(drive=drive)


# ---------------------------------------------------------------------- commands
class TrajectoryWriter:
    """Streams trajectory chunks to a CSV file from a background thread.

    The compiled loop releases the GIL, so formatting one chunk overlaps integrating the
    next; the queue is bounded, so memory stays bounded however long the run.
    """

    def __init__(self, path: Path, columns) -> None:
        import queue
        import threading

        self._columns = list(columns)
        self._fh = open(path, "w", encoding="utf-8", newline="")
        self._fh.write(",".join(self._columns) + "\n")
        self._row = ",".join(["%.15g"] * len(self._columns)) + "\n"
        self._queue: queue.Queue = queue.Queue(maxsize=4)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def put(self, chunk) -> None:
        """Queue one :class:`~frictionstage.simulate.Chunk` (the ``on_chunk`` callback)."""
        if self._error is not None:
            raise self._error
        cols = chunk.columns()
        self._queue.put([cols[name] for name in self._columns])

    def _run(self) -> None:
        import numpy as np

        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None:
                continue
            try:
                block = np.column_stack(item)
                # one formatting call per chunk (np.savetxt formats row by row)
                self._fh.write((self._row * block.shape[0]) % tuple(block.ravel().tolist()))
            except BaseException as exc:  # reported on the main thread
                self._error = exc

    def __enter__(self) -> TrajectoryWriter:
        return self

    def __exit__(self, *exc) -> None:
        self._queue.put(None)
        self._thread.join()
        self._fh.close()
        if self._error is not None and exc[0] is None:
            raise self._error


#: Samples ``simulate`` writes at most when no sample interval is given (about 200 MB of CSV).
DEFAULT_MAX_SAMPLES = 1_000_000
#: Bytes of trajectory.csv per sample of a three-actuator stage (measured: ~200).
CSV_BYTES_PER_SAMPLE = 200


def _sample_interval_given(args: argparse.Namespace) -> bool:
    """Whether the command line or its problem file chose the sample interval."""
    if getattr(args, "sample_interval", None) is not None:
        return True
    if any("sample_interval" in item.partition("=")[0] for item in (args.set or [])):
        return True
    if args.params is not None:
        try:
            data = tomllib.loads(Path(args.params).read_text(encoding="utf-8-sig"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            return False
        solver = data.get("solver", {})
        return isinstance(solver, dict) and "sample_interval" in solver
    return False


def _nice_interval(at_least: float) -> float:
    """The smallest of 1, 2 and 5 times a power of ten that is at least ``at_least`` [s]."""
    exponent = math.floor(math.log10(at_least))
    for m in (1, 2, 5, 10):
        value = float(f"{m}e{exponent}")
        if value >= at_least * (1 - 1e-12):
            return value
    return float(f"1e{exponent + 1}")


def _size(n_bytes: float) -> str:
    return f"{n_bytes / 1e9:.1f} GB" if n_bytes >= 1e9 else f"{n_bytes / 1e6:.0f} MB"


def _cmd_simulate(args: argparse.Namespace) -> int:
    from frictionstage.outputs import output_folder
    from frictionstage.stepping import estimate_cost

    problem, run = load_problem_args(args)
    problem = _drive_from_flags(args, problem)
    solver_changes: dict[str, Any] = {}
    if args.rtol is not None:
        solver_changes["rtol"] = args.rtol
    if args.sample_interval is not None:
        solver_changes["sample_interval"] = args.sample_interval
    if solver_changes:
        problem = problem.replace(solver=problem.solver.replace(**solver_changes))
    schedule = run.get("schedule")
    if args.schedule is not None:
        from frictionstage.schedule import load_schedule

        schedule = load_schedule(args.schedule)
    if schedule is not None:
        if args.duration is not None:
            raise ParameterError(
                "--duration: the schedule sets the duration; give one or the other"
            )
        args.schedule_plan = schedule
        duration = schedule.duration(problem)
    else:
        args.schedule_plan = None
        duration = args.duration if args.duration is not None else run.get("duration")
    if duration is None:
        raise ParameterError("--duration: missing (give it, or [run] duration in the file)")
    if isinstance(duration, bool) or not isinstance(duration, (int, float)):
        raise ParameterError(f"duration: must be a number of seconds, got {duration!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ParameterError(f"duration: must be positive and finite, got {duration}")
    dt = problem.solver.sample_interval
    n_samples = duration / dt
    if n_samples > DEFAULT_MAX_SAMPLES and not _sample_interval_given(args):
        # the default 1 us interval over a long run would write gigabytes unasked
        dt = _nice_interval(duration / DEFAULT_MAX_SAMPLES)
        problem = problem.replace(solver=problem.solver.replace(sample_interval=dt))
        print(
            f"frictionstage simulate: note: {n_samples:.3g} samples at the default interval "
            f"would make a trajectory.csv of about {_size(n_samples * CSV_BYTES_PER_SAMPLE)}; "
            f"sampling every {dt:g} s instead ({_size(duration / dt * CSV_BYTES_PER_SAMPLE)}); "
            "give --sample-interval for finer samples",
            file=sys.stderr,
        )
        n_samples = duration / dt
    if n_samples > 5e8:
        raise ParameterError(
            f"sample-interval: {dt} s gives {n_samples:.3g} samples over {duration} s; choose "
            "a larger interval"
        )
    if n_samples > 1e7:
        print(
            f"frictionstage simulate: note: {n_samples:.3g} samples at --sample-interval {dt} s "
            f"make a trajectory.csv of about {n_samples * 200 / 1e9:.0f} GB; a larger interval "
            "makes it smaller",
            file=sys.stderr,
        )
    for flag, wanted in (("--mat", args.mat), ("--netcdf", args.netcdf)):
        if wanted and n_samples > 2e7:
            raise ParameterError(
                f"{flag}: {n_samples:.3g} samples do not fit in memory; choose a larger "
                "--sample-interval"
            )
    cost = estimate_cost(problem, duration)
    if cost.refuse:
        raise ParameterError(cost.message)
    if cost.warn:
        print(f"frictionstage simulate: note: {cost.message}", file=sys.stderr)
    kept: dict[str, Any] = {}
    try:
        with output_folder(args.out, overwrite=args.overwrite, command="simulate") as tmp:
            _simulate_into(tmp, args, problem, duration, n_samples, kept)
    except Exception as exc:
        from frictionstage.simulate import SimulationError

        if isinstance(exc, SimulationError) and "partial" in kept:
            _keep_failed_run(args, kept["partial"], exc)
        raise
    finally:
        if "partial" in kept:
            shutil.rmtree(kept["partial"], ignore_errors=True)
    result = kept["result"]
    final = result["final"]
    direction = result["direction_deg"]
    moved = "no motion" if direction is None else f"direction {direction:.6f} deg"
    print(
        f"x = {final['x_m']:.6e} m, y = {final['y_m']:.6e} m, theta = {final['theta_rad']:.6e} "
        f"rad, {moved}; wrote {args.out}/summary.json, {args.out}/trajectory.csv"
        + (f", {args.out}/quicklook.png" if args.plot else "")
    )
    for note in result["notes"]:
        print(f"frictionstage simulate: note: {note}", file=sys.stderr)
    return 0


def _keep_failed_run(args: argparse.Namespace, partial: Path, exc: Exception) -> None:
    """Put what a failed run computed (its problem, the trajectory up to the failure, the
    message) into the folder ``OUT.failed``, with the rules of every output folder; the
    ``--out`` folder itself is left as it was."""
    from frictionstage.outputs import output_folder

    failed = f"{str(args.out).rstrip('/')}.failed"
    (partial / "FAILED.txt").write_text(
        f"frictionstage simulate failed: {exc}\n\nproblem.toml is the problem; "
        "trajectory.csv holds the samples up to the failure.\n",
        encoding="utf-8",
    )
    try:
        with output_folder(failed, overwrite=False, command="simulate") as tmp:
            for item in partial.iterdir():
                shutil.move(str(item), str(tmp / item.name))
    except ParameterError as err:
        print(f"frictionstage simulate: note: the partial results were not kept ({err})",
              file=sys.stderr)  # fmt: skip
        return
    print(f"frictionstage simulate: note: what was computed up to the failure is in {failed}",
          file=sys.stderr)  # fmt: skip


def _simulate_into(
    tmp: Path, args: argparse.Namespace, problem, duration: float, n_samples: float, kept: dict
) -> None:
    """Run ``simulate`` into the staging folder ``tmp``; ``kept["result"]`` gets the
    summary, and on a failed run ``kept["partial"]`` a copy of what was written."""
    import tempfile

    from frictionstage.simulate import SimulationError, simulate_result, to_mat, trajectory_units

    schedule = getattr(args, "schedule_plan", None)
    if schedule is None:
        problem.to_toml(tmp / "problem.toml", run={"duration": duration})
    else:
        problem.to_toml(tmp / "problem.toml", run={"schedule": schedule.to_list()})
    keep = args.mat or args.netcdf
    look = _QuickLook(n_samples) if args.plot else None
    try:
        with TrajectoryWriter(tmp / "trajectory.csv", trajectory_units(problem.n_actuators)) as w:

            def on_chunk(chunk) -> None:
                w.put(chunk)
                if look is not None:
                    look.put(chunk)

            outcome = simulate_result(
                problem,
                None if schedule is not None else duration,
                on_chunk=on_chunk,
                keep_samples=keep,
                progress=args.progress,
                schedule=schedule,
            )
    except SimulationError:
        partial = Path(tempfile.mkdtemp(prefix=".frictionstage-failed-"))
        for item in tmp.iterdir():
            if item.is_file():
                shutil.copy2(item, partial / item.name)
        kept["partial"] = partial
        raise
    if keep:
        ds = outcome.to_dataset()
        if schedule is not None:
            from frictionstage.schedule import label_segments

            ds = label_segments(ds, schedule, problem)
        if args.mat:
            to_mat(ds, tmp / "trajectory.mat")
        if args.netcdf:
            from frictionstage.simulate import to_netcdf

            to_netcdf(ds, tmp / "trajectory.nc")
    if look is not None:
        look.write(tmp / "quicklook.png")
    result = outcome.summary()
    if schedule is not None:
        result["schedule"] = [s.describe() for s in schedule.segments]
    with open(tmp / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(result, fh, indent=2)
    kept["result"] = result


class _QuickLook:
    """Keeps every k-th trajectory sample (at most about :attr:`POINTS`) for quicklook.png."""

    POINTS = 20_000

    def __init__(self, n_samples: float) -> None:
        self.every = max(1, int(math.ceil((n_samples + 1) / self.POINTS)))
        self.parts: list[dict] = []
        self.seen = 0

    def put(self, chunk) -> None:
        cols = chunk.columns()
        n = len(cols["time_s"])
        first = (-self.seen) % self.every
        self.parts.append({k: v[first :: self.every] for k, v in cols.items()})
        self.seen += n

    def write(self, path: Path) -> None:
        import numpy as np

        from frictionstage.plots import DPI, plot_quicklook

        if not self.parts:
            return
        cols = {k: np.concatenate([p[k] for p in self.parts]) for k in self.parts[0]}
        plot_quicklook(cols).savefig(path, dpi=DPI)


def _cmd_bondgraph(args: argparse.Namespace) -> int:
    from frictionstage.bondgraph import write_bondgraph_report
    from frictionstage.outputs import output_folder

    with output_folder(args.out, overwrite=args.overwrite, command="bondgraph") as tmp:
        paths = write_bondgraph_report(tmp, graph=args.graph)
    for kind, path in paths.items():
        print(f"{kind}: {Path(args.out) / path.name}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from frictionstage.reproduce import reproduce

    numbers = reproduce(
        args.out, progress=bool(args.progress), overwrite=args.overwrite, flag="--out"
    )
    print(f"wrote {args.out}/fig09.png ... fig32.png and {args.out}/report.md")
    verdicts = numbers.get("verdicts", {}) if isinstance(numbers, dict) else {}
    failed = [k for k, v in verdicts.items() if not v]
    if failed:
        print(f"claims not confirmed: {', '.join(failed)}", file=sys.stderr)
        return EXIT_FAILURE
    return 0


def _write_table(path: Path, cols: dict) -> None:
    """A CSV file of equal-length numeric columns, written in blocks (fast for long runs)."""
    import numpy as np

    block = np.column_stack([np.asarray(v, dtype=float) for v in cols.values()])
    row = ",".join(["%.15g"] * block.shape[1]) + "\n"
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(cols) + "\n")
        for i in range(0, len(block), 20_000):
            part = block[i : i + 20_000]
            fh.write((row * len(part)) % tuple(part.ravel().tolist()))


def _loop_outputs(ds, tmp: Path, summary_dict: dict) -> None:
    from frictionstage.plots import plot_loop_drive, plot_loop_error, plot_loop_path

    with open(tmp / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(summary_dict, fh, indent=2)
    if "model_refit" in ds.attrs:
        # the controller's model as re-fitted during the run
        (tmp / "fitted_model.toml").write_text(json.loads(ds.attrs["model_refit"])["model"])
    cols = {"cycle": ds.cycle.values, "time_s": ds.time.values}
    for name, var in (
        ("true", "true_pose"),
        ("measured", "measured_pose"),
        ("target", "target_pose"),
        ("error", "error"),
    ):
        for i, ax in enumerate(("x_m", "y_m", "theta_rad")):
            cols[f"{name}_{ax}"] = ds[var].values[:, i]
    for j in range(ds.sizes["actuator"]):
        cols[f"direction_{j + 1}_deg"] = ds.direction_deg.values[:, j]
        cols[f"amplitude_{j + 1}_V"] = ds.amplitude_V.values[:, j]
    cols["phase"] = ds.phase.values
    _write_table(tmp / "trajectory.csv", cols)
    plot_loop_error(ds).savefig(tmp / "error.png")
    plot_loop_drive(ds).savefig(tmp / "drive.png")
    plot_loop_path(ds).savefig(tmp / "path.png")


def _sensor(args: argparse.Namespace):
    from frictionstage.control.loopsetup import PositionSensor

    return PositionSensor(
        resolution=args.sensor_resolution,
        angle_resolution=args.angle_resolution,
        noise_rms=args.sensor_noise,
        angle_noise_rms=args.angle_noise,
        seed=args.seed,
    )


def _loop_settings(args: argparse.Namespace) -> tuple[float | None, float | None]:
    """``--frequency`` and ``--max-amplitude`` (None: the model's drive decides)."""
    for name, value in (("frequency", args.frequency), ("max-amplitude", args.max_amplitude)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ParameterError(f"--{name}: must be positive and finite, got {value}")
    return args.frequency, args.max_amplitude


_PLANT_FLAGS = ("friction", "kinematics", "tripod", "normal_contact", "external_load")


def _loop_problems(args: argparse.Namespace):
    """The controller's model (preset, ``--params``, ``--set``) and the plant (the model, then
    ``--plant-params``, ``--plant-set`` and the model-option flags)."""
    from frictionstage.problem import load_problem

    plain = argparse.Namespace(**{**vars(args), **dict.fromkeys(_PLANT_FLAGS)})
    model, _ = load_problem_args(plain)
    plant = model
    if args.plant_params is not None:
        plant, _ = load_problem(args.plant_params, base=plant)
    try:
        plant = _overrides(plant, args.plant_set)
    except ParameterError as exc:
        raise ParameterError(f"--plant-set: {exc}") from None
    changes = {
        name: getattr(args, name)
        for name in ("friction", "kinematics", "tripod", "normal_contact")
        if getattr(args, name, None) is not None
    }
    if args.external_load is not None:
        changes["external_load"] = tuple(args.external_load)
    if changes:
        plant = plant.replace(model=plant.model.replace(**changes))
    return model, plant


def _note(command: str):
    def note(text: str) -> None:
        print(f"frictionstage {command}: note: {text}", file=sys.stderr)

    return note


def _cmd_move(args: argparse.Namespace) -> int:
    from frictionstage.control.closedloop import move
    from frictionstage.outputs import output_folder

    model, plant = _loop_problems(args)
    frequency, amplitude = _loop_settings(args)
    sensor = _sensor(args)
    with output_folder(args.out, overwrite=args.overwrite, command="move") as tmp:
        ds = move(
            plant,
            tuple(args.to),
            model=model,
            hold_cycles=args.hold_cycles,
            max_cycles=args.max_cycles,
            sensor=sensor,
            frequency=frequency,
            max_amplitude=amplitude,
            progress=args.progress,
            announce=_note("move"),
            refit=not args.no_refit,
        )
        plant.to_toml(tmp / "problem.toml")
        model.to_toml(tmp / "model.toml")
        result = json.loads(ds.attrs["summary"])
        _loop_outputs(ds, tmp, result)
    fe = result["final_error"]
    ph = result["phases"]
    # one word per count: the window's cycles are "in the window", the controller's phases
    # are named as phases
    phases = f"phases: {ph['coarse']} coarse, {ph['fine']} fine, {ph['hold']} hold"
    if result["settled"]:
        head = (
            f"settled after {result['settle_cycles']} cycles, then {result['hold_cycles']} in "
            f"the window ({phases}; the drive's own limit is "
            f"{result['drive_limit_cycles']:.0f} cycles)"
        )
    else:
        head = f"did not settle within {result['cycles_run']} cycles ({phases})"
    print(
        f"{head}; final error x {fe['x_m']:.3e} m, y {fe['y_m']:.3e} m, theta "
        f"{fe['theta_rad']:.3e} rad; wrote {args.out}/summary.json"
    )
    _print_refit("move", result)
    if result.get("fault"):
        print(f"frictionstage move: controller fault: {result['fault']}", file=sys.stderr)
    return 0 if result["settled"] else EXIT_FAILURE


def _print_refit(command: str, result: dict) -> None:
    for fit in result.get("model_fits") or []:
        changed = ", ".join(
            f"{name.split('.')[-1]} {c['from']:.4g} -> {c['to']:.4g}"
            for name, c in fit["changed"].items()
        )
        why = fit["reason"].split(":")[0]
        if fit["taken"]:
            what = (
                f"the controller's model was fitted to the run's record ({changed}; mean "
                f"square residual {fit['chi2_before']:.3g} -> {fit['chi2_after']:.3g} in "
                f"units of the sensor's noise) and re-identified in {fit['seconds']:.2f} s "
                "(fitted_model.toml)"
            )
        else:
            what = (
                f"no candidate parameter explains the run's record (best: {changed or '-'}; "
                f"mean square residual {fit['chi2_before']:.3g} -> {fit['chi2_after']:.3g}); "
                "the model was kept"
            )
        note = f"frictionstage {command}: note: at cycle {fit['cycle']} {why}; {what}"
        print(note, file=sys.stderr)


def _cmd_track(args: argparse.Namespace) -> int:
    from frictionstage.control.closedloop import track_circle
    from frictionstage.outputs import output_folder
    from frictionstage.plots import plot_track

    model, plant = _loop_problems(args)
    radius, period = args.circle
    frequency, amplitude = _loop_settings(args)
    sensor = _sensor(args)
    with output_folder(args.out, overwrite=args.overwrite, command="track") as tmp:
        ds = track_circle(
            plant,
            radius,
            period,
            n_periods=args.periods,
            model=model,
            sensor=sensor,
            frequency=frequency,
            max_amplitude=amplitude,
            max_error=args.max_error,
            max_angle_error=args.max_angle_error,
            progress=args.progress,
            announce=_note("track"),
            refit=not args.no_refit,
        )
        plant.to_toml(tmp / "problem.toml")
        model.to_toml(tmp / "model.toml")
        result = json.loads(ds.attrs["summary"])
        _loop_outputs(ds, tmp, result)
        plot_track(ds).savefig(tmp / "track.png")
    line = (
        f"RMS tracking error {result['rms_error_m']:.3e} m, peak {result['peak_error_m']:.3e} m "
        f"(theta peak {result['peak_theta_error_rad']:.3e} rad) over {result['cycles']} cycles; "
        f"wrote {args.out}/summary.json, {args.out}/track.png"
    )
    print(line)
    _print_refit("track", result)
    if not result["within_max_error"]:
        print(f"frictionstage track: {result['verdict']}", file=sys.stderr)
        return EXIT_FAILURE
    return 0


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


_FILE_FLAGS = ("--params", "--plant-params")


def _preload_plugins(argv: Sequence[str]) -> None:
    """Import the plugins that the command line names before its parser is built, so that
    their laws and drives are choices of its flags: ``--plugin`` values (against the working
    folder) and the ``plugins`` of the problem and study files it names (against each
    file's folder).  A file that cannot be read is left for the command to report."""
    from frictionstage.plugins import load

    files: list[str] = []
    for i, arg in enumerate(argv):
        flag, eq, value = arg.partition("=")
        if flag == "--plugin" or flag in _FILE_FLAGS:
            if not eq:
                if i + 1 >= len(argv):
                    continue
                value = argv[i + 1]
            if flag == "--plugin":
                load([value], source="--plugin")
            else:
                files.append(value)
    if len(argv) > 1 and argv[0] == "study":
        files.extend(a for a in argv[1:2] if not a.startswith("-"))
    for name in files:
        path = Path(name)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8-sig"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            continue
        where = f"{name!r}: plugins"
        for table in (data, data.get("problem")):
            if isinstance(table, dict) and "plugins" in table:
                load(table["plugins"], path.parent, source=where)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``frictionstage`` console script."""
    from frictionstage.outputs import Terminated, install_signal_handlers

    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        _preload_plugins(argv)
    except ParameterError as exc:
        command = next((a for a in argv if not a.startswith("-")), "")
        print(f"frictionstage {command}: error: {exc}".replace("  ", " "), file=sys.stderr)
        return EXIT_INPUT
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (or --help): its one-line message is printed
        return exc.code if isinstance(exc.code, int) else EXIT_INPUT
    handlers = {
        "simulate": _cmd_simulate,
        "reproduce": _cmd_reproduce,
        "move": _cmd_move,
        "track": _cmd_track,
        "analyze": _cmd_analyze,
        "export-fmu": _cmd_export_fmu,
        "bondgraph": _cmd_bondgraph,
        "study": _cmd_study,
        "warmup": _cmd_warmup,
        "datasheet": _cmd_datasheet,
        "fit": _cmd_fit,
    }
    restore = install_signal_handlers()
    try:
        return handlers[args.command](args)
    except ParameterError as exc:
        print(f"frictionstage {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError) as exc:
        # a path given on the command line or in a file that no check caught: still the
        # input's fault, in one line naming the path
        where = f" {str(exc.filename)!r}" if exc.filename else ""
        print(f"frictionstage {args.command}: error:{where} {exc.strerror}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"frictionstage {args.command}: interrupted; no output written", file=sys.stderr)
        return 130
    except Terminated as exc:
        print(f"frictionstage {args.command}: {exc}; no output written", file=sys.stderr)
        return exc.code if isinstance(exc.code, int) else 143
    except Exception as exc:  # a one-line message, never a traceback
        from frictionstage.simulate import SimulationError

        kind = "simulation failed" if isinstance(exc, SimulationError) else "failed"
        print(f"frictionstage {args.command}: {kind}: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    finally:
        restore()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
