"""Command-line tool: a thin layer over the library that only parses and prints.

Every bad input ends in a one-line message naming the field and the reason, and exit
code 2; output folders are written under a temporary name and renamed into place only when
complete.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from frictionstage.params import (
    PRESET_DRIVES,
    PRESET_MODELS,
    ParameterError,
    StageParameters,
)

EXIT_INPUT = 2
EXIT_FAILURE = 1


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="frictionstage",
        description="Simulate and analyse friction-drive X-Y-theta positioning stages.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="simulate the stage under an elliptical drive")
    sim.add_argument(
        "--directions",
        nargs="+",
        type=float,
        required=True,
        metavar="DEG",
        help="ellipse-plane direction of actuators 1-3 [deg]",
    )
    sim.add_argument(
        "--duration", type=float, required=True, metavar="S", help="simulated time [s]"
    )
    sim.add_argument(
        "--amplitude",
        type=float,
        default=None,
        metavar="V",
        help="drive amplitude [V] (default: the preset's, 150 for the thesis)",
    )
    sim.add_argument(
        "--frequency",
        type=float,
        default=None,
        metavar="HZ",
        help="drive frequency [Hz] (default: the preset's, 1000 for the thesis)",
    )
    sim.add_argument(
        "--ellipse-ratio",
        type=float,
        default=None,
        metavar="R",
        help="horizontal/vertical tip amplitude ratio (default: the preset's, 2)",
    )
    _add_param_args(sim)
    sim.add_argument(
        "--rtol",
        type=float,
        default=None,
        metavar="R",
        help="relative tolerance (default: the converged default)",
    )
    sim.add_argument(
        "--sample-interval",
        type=float,
        default=1e-6,
        metavar="S",
        help="trajectory sample interval [s] (default 1e-6)",
    )
    sim.add_argument(
        "--drive",
        choices=("elliptical", "dc"),
        default="elliptical",
        help="elliptical (equations 80-82) or dc: the fine mode, tips pressed by "
        "--press-voltage and moved sideways by --lateral-amplitude at "
        "--frequency (default 10 Hz)",
    )
    sim.add_argument(
        "--press-voltage",
        type=float,
        default=100.0,
        metavar="V",
        help="dc drive: common DC voltage pressing the tips up [V] (default 100)",
    )
    sim.add_argument(
        "--lateral-amplitude",
        type=float,
        default=10.0,
        metavar="V",
        help="dc drive: voltage amplitude of the lateral tip motion [V] (default 10)",
    )
    sim.add_argument(
        "--external-load",
        nargs=3,
        type=float,
        default=None,
        metavar=("FX", "FY", "TZ"),
        help="constant load on the stage [N, N, N m]",
    )
    sim.add_argument(
        "--friction",
        default=None,
        metavar="LAW",
        help="friction law: thesis, regularized, stick-slip, lugre",
    )
    sim.add_argument("--kinematics", default=None, metavar="K", help="thesis or exact")
    sim.add_argument("--tripod", default=None, metavar="T", help="linear or nonlinear")
    sim.add_argument(
        "--normal-contact", default=None, metavar="C", help="state, algebraic or preload"
    )
    sim.add_argument("--out", required=True, metavar="DIR", help="output folder")
    _add_progress_args(sim)

    bg = sub.add_parser("bondgraph", help="draw a bond graph and write its derived state equations")
    bg.add_argument(
        "--graph",
        default="stage",
        metavar="G",
        help="stage (default), figure7, stage_exact, stage_tip_compliance, or a TOML file",
    )
    bg.add_argument("--out", required=True, metavar="DIR", help="output folder")

    rep = sub.add_parser("reproduce", help="reproduce chapter 4 of the thesis (figures 9-32)")
    rep.add_argument("--out", required=True, metavar="DIR", help="output folder")
    _add_progress_args(rep)

    mv = sub.add_parser("move", help="closed-loop move to a pose on the full hybrid model")
    mv.add_argument(
        "--to",
        nargs=3,
        type=float,
        required=True,
        metavar=("X", "Y", "THETA"),
        help="target pose [m, m, rad]",
    )
    mv.add_argument(
        "--hold-cycles",
        type=int,
        default=20,
        metavar="N",
        help="cycles to hold inside the window (default 20)",
    )
    mv.add_argument(
        "--max-cycles",
        type=int,
        default=400,
        metavar="N",
        help="give up after this many drive cycles (default 400)",
    )
    _add_loop_args(mv)
    _add_param_args(mv)
    mv.add_argument("--out", required=True, metavar="DIR", help="output folder")

    tr = sub.add_parser("track", help="closed-loop tracking of a circle")
    tr.add_argument(
        "--circle",
        nargs=2,
        type=float,
        required=True,
        metavar=("RADIUS", "PERIOD"),
        help="circle radius [m] and period [s]",
    )
    tr.add_argument(
        "--periods",
        type=float,
        default=1.0,
        metavar="N",
        help="number of periods to track (default 1)",
    )
    _add_loop_args(tr)
    _add_param_args(tr)
    tr.add_argument("--out", required=True, metavar="DIR", help="output folder")

    ana = sub.add_parser("analyze", help="controllability analysis of an actuator layout")
    _add_param_args(ana)
    ana.add_argument(
        "--layout",
        nargs="+",
        type=float,
        default=None,
        metavar="DEG",
        help="actuator angles on their circle [deg] (three values), or six "
        "values x1 y1 x2 y2 x3 y3 [m]",
    )
    ana.add_argument(
        "--pose",
        nargs=3,
        type=float,
        default=(0.0, 0.0, 0.0),
        metavar=("X", "Y", "THETA"),
        help="stage pose [m, m, rad]",
    )
    return parser


def _add_param_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default=None, metavar="NAME", help="parameter preset (thesis)")
    p.add_argument("--params", default=None, metavar="FILE.toml", help="parameter file")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override one parameter by name (repeatable)",
    )


def _add_loop_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--sensor-resolution",
        type=float,
        default=1e-10,
        metavar="M",
        help="position sensor resolution [m] (default 1e-10)",
    )
    p.add_argument(
        "--sensor-noise",
        type=float,
        default=0.0,
        metavar="M",
        help="RMS sensor noise on x and y [m] (default 0)",
    )
    p.add_argument(
        "--frequency",
        type=float,
        default=1e3,
        metavar="HZ",
        help="drive frequency [Hz] (default 1000)",
    )
    p.add_argument(
        "--max-amplitude",
        type=float,
        default=150.0,
        metavar="V",
        help="largest drive amplitude [V] (default 150)",
    )


def _add_progress_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--progress", dest="progress", action="store_true", default=None, help="show a progress bar"
    )
    g.add_argument(
        "--no-progress", dest="progress", action="store_false", help="never show a progress bar"
    )


def load_parameters(
    preset: str | None, params_file: str | None, assignments: Sequence[str]
) -> StageParameters:
    """Preset, then parameter file, then ``--set`` overrides."""
    params = StageParameters.preset(preset or "thesis")
    if params_file is not None:
        # the file's values on top of the chosen preset (or of the file's own preset)
        params = StageParameters.from_toml(params_file, base=params if preset else None)
    return params.with_overrides(list(assignments))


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


def load_model_options(args: argparse.Namespace):
    """Model options: the parameter file's ``[model]`` table, then the command-line flags."""
    from frictionstage.modeloptions import ModelOptions

    model = ModelOptions(**PRESET_MODELS.get(args.preset or "thesis", {}))
    if args.params:
        # the file's [model] table on top of the preset's options
        model = ModelOptions.from_toml(args.params, base=model)
    changes = {
        name: getattr(args, name)
        for name in ("friction", "kinematics", "tripod", "normal_contact")
        if getattr(args, name, None) is not None
    }
    return model.replace(**changes) if changes else model


@contextlib.contextmanager
def atomic_folder(out: str | Path) -> Iterator[Path]:
    """A temporary folder beside ``out`` that becomes ``out`` only if the block succeeds."""
    out = Path(out)
    parent = out.resolve().parent
    if not parent.is_dir():
        raise ParameterError(f"--out {str(out)!r}: parent folder does not exist")
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {str(out)!r}: exists and is not a folder")
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ParameterError(f"--out {str(out)!r}: cannot write there ({reason})") from None
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; the result is a normal folder
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        old = parent / f".{out.name}.old-{os.getpid()}"
        out.rename(old)
        tmp.rename(out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(out)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from frictionstage.drive import EllipticalDrive
    from frictionstage.simulate import (
        TRAJECTORY_COLUMNS,
        SimulationOptions,
        simulate,
        summary,
    )

    if len(args.directions) != 3:
        raise ParameterError(
            f"directions: expected three angles in degrees (one per actuator), "
            f"got {len(args.directions)}"
        )
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ParameterError(f"duration: must be positive and finite, got {args.duration}")
    params = load_parameters(args.preset, args.params, args.set)
    model = load_model_options(args)
    preset_drive = PRESET_DRIVES.get(args.preset or "thesis", PRESET_DRIVES["thesis"])

    def setting(name: str) -> float:
        value = getattr(args, name)
        return preset_drive[name] if value is None else value

    if args.drive == "dc":
        from frictionstage.drive import DCDrive

        drive = DCDrive(
            tuple(args.directions),
            press_voltage=args.press_voltage,
            lateral_amplitude=args.lateral_amplitude,
            frequency=args.frequency if args.frequency is not None else 10.0,
        )
    else:
        drive = EllipticalDrive(
            tuple(args.directions),
            amplitude=setting("amplitude"),
            ellipse_ratio=setting("ellipse_ratio"),
            frequency=setting("frequency"),
        )
    if args.external_load is not None:
        model = model.replace(external_load=tuple(args.external_load))
    opts = {"sample_interval": args.sample_interval}
    if args.rtol is not None:
        opts["rtol"] = args.rtol
    options = SimulationOptions(**opts)
    n_samples = args.duration / args.sample_interval
    if n_samples > 5e8:
        raise ParameterError(
            f"sample-interval: {args.sample_interval} s gives {n_samples:.3g} samples over "
            f"{args.duration} s; choose a larger interval"
        )
    if n_samples > 1e7:
        print(
            f"frictionstage simulate: note: {n_samples:.3g} samples at --sample-interval "
            f"{args.sample_interval} s make a trajectory.csv of about "
            f"{n_samples * 200 / 1e9:.0f} GB; a larger interval makes it smaller",
            file=sys.stderr,
        )
    with atomic_folder(args.out) as tmp:
        with TrajectoryWriter(tmp / "trajectory.csv", TRAJECTORY_COLUMNS) as writer:
            ds = simulate(
                params,
                drive,
                args.duration,
                options=options,
                on_chunk=writer.put,
                keep_samples=False,
                progress=args.progress,
                model=model,
            )
        result = summary(ds)
        result["solver"] = {
            k: result["solver"][k]
            for k in (
                "steps",
                "rhs_evaluations",
                "events",
                "rtol",
                "wall_time_s",
                "rejected_steps",
                "free_flight_phases",
                "method",
            )
        }
        with open(tmp / "summary.json", "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)
    final = result["final"]
    print(
        f"x = {final['x_m']:.6e} m, y = {final['y_m']:.6e} m, theta = {final['theta_rad']:.6e} "
        f"rad, direction {result['direction_deg']:.6f} deg; wrote {args.out}/summary.json, "
        f"{args.out}/trajectory.csv"
    )
    return 0


def _cmd_bondgraph(args: argparse.Namespace) -> int:
    from frictionstage.bondgraph import write_bondgraph_report

    with atomic_folder(args.out) as tmp:
        paths = write_bondgraph_report(tmp, graph=args.graph)
    for kind, path in paths.items():
        print(f"{kind}: {Path(args.out) / path.name}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from frictionstage.reproduce import reproduce

    numbers = reproduce(args.out, progress=bool(args.progress))
    print(f"wrote {args.out}/fig09.png ... fig32.png and {args.out}/report.md")
    verdicts = numbers.get("verdicts", {}) if isinstance(numbers, dict) else {}
    failed = [k for k, v in verdicts.items() if not v]
    if failed:
        print(f"claims not confirmed: {', '.join(failed)}", file=sys.stderr)
        return EXIT_FAILURE
    return 0


def _loop_outputs(ds, tmp: Path, summary_dict: dict) -> None:
    import numpy as np

    from frictionstage.plots import plot_loop_drive, plot_loop_error

    with open(tmp / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(summary_dict, fh, indent=2)
    cols = {
        "cycle": ds.cycle.values,
        "time_s": ds.time.values,
    }
    for name, var in (
        ("true", "true_pose"),
        ("measured", "measured_pose"),
        ("target", "target_pose"),
        ("error", "error"),
    ):
        for i, ax in enumerate(("x_m", "y_m", "theta_rad")):
            cols[f"{name}_{ax}"] = ds[var].values[:, i]
    for j in range(3):
        cols[f"direction_{j + 1}_deg"] = ds.direction_deg.values[:, j]
        cols[f"amplitude_{j + 1}_V"] = ds.amplitude_V.values[:, j]
    block = np.column_stack(list(cols.values()))
    np.savetxt(
        tmp / "trajectory.csv",
        block,
        fmt="%.15g",
        delimiter=",",
        header=",".join(cols),
        comments="",
    )
    plot_loop_error(ds).savefig(tmp / "error.png")
    plot_loop_drive(ds).savefig(tmp / "drive.png")


def _sensor(args: argparse.Namespace):
    from frictionstage.control.closedloop import PositionSensor

    return PositionSensor(resolution=args.sensor_resolution, noise_rms=args.sensor_noise)


def _cmd_move(args: argparse.Namespace) -> int:
    from frictionstage.control.closedloop import move

    params = load_parameters(args.preset, args.params, args.set)
    if args.max_cycles < 1:
        raise ParameterError(f"max-cycles: must be at least 1, got {args.max_cycles}")
    with atomic_folder(args.out) as tmp:
        ds = move(
            params,
            tuple(args.to),
            hold_cycles=args.hold_cycles,
            max_cycles=args.max_cycles,
            sensor=_sensor(args),
            frequency=args.frequency,
            max_amplitude=args.max_amplitude,
        )
        result = json.loads(ds.attrs["summary"])
        result["target"] = {"x_m": args.to[0], "y_m": args.to[1], "theta_rad": args.to[2]}
        result["parameters"] = params.to_dict()
        _loop_outputs(ds, tmp, result)
    fe = result["final_error"]
    print(
        f"settled: {result['settled']} after {result['settle_cycles']} cycles; final error "
        f"x {fe['x_m']:.3e} m, y {fe['y_m']:.3e} m, theta {fe['theta_rad']:.3e} rad; "
        f"wrote {args.out}/summary.json"
    )
    return 0 if result["settled"] else EXIT_FAILURE


def _cmd_track(args: argparse.Namespace) -> int:
    from frictionstage.control.closedloop import track_circle

    params = load_parameters(args.preset, args.params, args.set)
    radius, period = args.circle
    with atomic_folder(args.out) as tmp:
        ds = track_circle(
            params,
            radius,
            period,
            n_periods=args.periods,
            sensor=_sensor(args),
            frequency=args.frequency,
            max_amplitude=args.max_amplitude,
        )
        result = json.loads(ds.attrs["summary"])
        result["parameters"] = params.to_dict()
        _loop_outputs(ds, tmp, result)
    print(
        f"RMS tracking error {result['rms_error_m']:.3e} m, peak {result['peak_error_m']:.3e} "
        f"m over {result['cycles']} cycles; wrote {args.out}/summary.json"
    )
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    import numpy as np

    from frictionstage.control import analyze_layout, format_analysis, layout_from_angles

    params = load_parameters(args.preset, args.params, args.set)
    positions = None
    if args.layout is not None:
        if len(args.layout) == 3:
            positions = layout_from_angles(params.actuator_radius, args.layout)
        elif len(args.layout) == 6:
            positions = np.asarray(args.layout, dtype=float).reshape(3, 2)
        else:
            raise ParameterError(
                f"layout: expected three angles [deg] or six coordinates [m], "
                f"got {len(args.layout)} values"
            )
    if not all(math.isfinite(v) for v in args.pose):
        raise ParameterError(f"pose: must be finite, got {list(args.pose)}")
    result = analyze_layout(params, pose=tuple(args.pose), positions=positions)
    print(format_analysis(result))
    return EXIT_FAILURE if result.singular else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``frictionstage`` console script."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    handlers = {
        "simulate": _cmd_simulate,
        "reproduce": _cmd_reproduce,
        "move": _cmd_move,
        "track": _cmd_track,
        "analyze": _cmd_analyze,
        "bondgraph": _cmd_bondgraph,
    }
    try:
        return handlers[args.command](args)
    except ParameterError as exc:
        print(f"frictionstage {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"frictionstage {args.command}: interrupted; no output written", file=sys.stderr)
        return 130
    except Exception as exc:  # a one-line message, never a traceback
        from frictionstage.simulate import SimulationError

        kind = "simulation failed" if isinstance(exc, SimulationError) else "failed"
        print(f"frictionstage {args.command}: {kind}: {exc}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
