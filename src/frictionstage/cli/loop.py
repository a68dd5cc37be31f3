"""The closed-loop commands: ``move`` and ``track``, their plant and model, sensor and
outputs."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from frictionstage.cli.parser import EXIT_FAILURE
from frictionstage.cli.problemargs import _flag_value, _overrides, load_problem_args
from frictionstage.params import ParameterError


def _write_table(path: Path, cols: dict) -> None:
    """A CSV file of equal-length numeric columns (``%.15g``, :mod:`frictionstage.csvtext`),
    written in blocks."""
    import numpy as np

    from frictionstage.csvtext import format_rows, use_compiled

    block = np.column_stack([np.asarray(v, dtype=float) for v in cols.values()])
    compiled = use_compiled(block.size)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(cols) + "\n")
        for i in range(0, len(block), 20_000):
            fh.write(format_rows(block[i : i + 20_000], compiled=compiled))


def _loop_outputs(run, tmp: Path, plant, model) -> dict:
    """A closed-loop command's folder: the plant and the model as given (``problem.toml``,
    ``model.toml``), ``summary.json``, the re-fitted model, ``trajectory.csv`` and the
    figures; returns the summary."""
    from frictionstage.plots import plot_loop_drive, plot_loop_error, plot_loop_path

    plant.to_toml(tmp / "problem.toml")
    model.to_toml(tmp / "model.toml")
    summary_dict = run.summary()
    with open(tmp / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(summary_dict, fh, indent=2)
    if run.refit is not None:
        # the controller's model as re-fitted during the run
        (tmp / "fitted_model.toml").write_text(run.refit["model"])
    ds = run.records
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
        cols[f"direction_{j + 1}_deg"] = ds.directions_deg.values[:, j]
        cols[f"amplitude_{j + 1}_V"] = ds.amplitude_V.values[:, j]
    cols["phase"] = ds.phase.values
    _write_table(tmp / "trajectory.csv", cols)
    plot_loop_error(run).savefig(tmp / "error.png")
    plot_loop_drive(run).savefig(tmp / "drive.png")
    plot_loop_path(run).savefig(tmp / "path.png")
    return summary_dict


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


def _plant_options() -> tuple[str, ...]:
    """The model options the plant flags set (``args`` names): the friction law and every
    option of :func:`~frictionstage.modeloptions.option_flags`."""
    from frictionstage.modeloptions import option_flags

    return ("friction", *(o.dest for o in option_flags()))


def _loop_problems(args: argparse.Namespace):
    """The controller's model (preset, ``--params``, ``--set``) and the plant (the model, then
    ``--plant-params``, ``--plant-set`` and the model-option flags)."""
    from frictionstage.problem import load_problem

    options = _plant_options()
    plain = argparse.Namespace(**{**vars(args), **dict.fromkeys(options)})
    model, _ = load_problem_args(plain)
    plant = model
    if args.plant_params is not None:
        plant, _ = load_problem(args.plant_params, base=plant)
    try:
        plant = _overrides(plant, args.plant_set)
    except ParameterError as exc:
        raise ParameterError(f"--plant-set: {exc}") from None
    changes = {
        name: _flag_value(getattr(args, name))
        for name in options
        if getattr(args, name, None) is not None
    }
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
        run = move(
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
        result = _loop_outputs(run, tmp, plant, model)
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
        run = track_circle(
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
        result = _loop_outputs(run, tmp, plant, model)
        plot_track(run).savefig(tmp / "track.png")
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
