"""The commands that run the model: ``simulate`` (streamed to CSV, with its outputs and
quick look), ``bondgraph`` and ``reproduce``."""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tomllib
from pathlib import Path
from typing import Any

from frictionstage.cli.parser import EXIT_FAILURE
from frictionstage.cli.problemargs import _drive_from_flags, load_problem_args
from frictionstage.params import ParameterError


# ---------------------------------------------------------------------- commands
class TrajectoryWriter:
    """Streams trajectory chunks to a CSV file from a background thread.

    The compiled loop releases the GIL, so formatting one chunk overlaps integrating the
    next; the queue is bounded, so memory stays bounded however long the run.  Numbers are
    written as ``%.15g`` (:mod:`frictionstage.csvtext`), by the compiled formatter when the
    run's ``rows`` (expected) make it pay (:func:`~frictionstage.csvtext.use_compiled`).
    """

    def __init__(self, path: Path, columns, rows: int = 0) -> None:
        import queue
        import threading

        from frictionstage.csvtext import use_compiled

        self._columns = list(columns)
        self._compiled = use_compiled(rows * len(self._columns))
        self._fh = open(path, "w", encoding="utf-8", newline="")
        self._fh.write(",".join(self._columns) + "\n")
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

        from frictionstage.csvtext import format_rows

        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None:
                continue
            try:
                self._fh.write(format_rows(np.column_stack(item), compiled=self._compiled))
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
    from frictionstage.problem import solver_flags
    from frictionstage.stepping import estimate_cost

    problem, run = load_problem_args(args)
    problem = _drive_from_flags(args, problem)
    solver_changes: dict[str, Any] = {
        dest: getattr(args, dest)
        for dest, *_ in solver_flags()
        if getattr(args, dest, None) is not None
    }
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
        columns = trajectory_units(problem.n_actuators)
        with TrajectoryWriter(tmp / "trajectory.csv", columns, rows=int(n_samples) + 1) as w:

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
