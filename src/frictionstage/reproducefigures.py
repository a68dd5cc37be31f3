"""The figures of the reproduction of thesis chapter 4: figures 9-32 of the three cases, as
the thesis draws them (the schematic, the time responses, the XY trajectory and the voltages),
written as ``figNN.png``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from frictionstage.params import StageParameters
from frictionstage.plots import plot_schematic, plot_time_response, plot_voltages, plot_xy
from frictionstage.reproducechecks import _CaseRuns

_CAPTIONS = {
    "schematic": "Schematic view of the stage ({motion})",
    "time_x": "Time response of x velocity v_sx and displacement x_s ({motion})",
    "time_y": "Time response of y velocity v_sy and displacement y_s ({motion})",
    "time_theta": "Time response of angular velocity v_s_theta and angle theta_s ({motion})",
    "xy": "Trajectory of the stage in the XY plane ({motion})",
    "voltages_1": "Voltage inputs of the first actuation system ({motion})",
    "voltages_2": "Voltage inputs of the second actuation system ({motion})",
    "voltages_3": "Voltage inputs of the third actuation system ({motion})",
}


def _write_figures(
    all_runs: dict[str, _CaseRuns],
    params: StageParameters,
    folder: Path,
    say: Callable[[str], None],
) -> dict[str, str]:
    """Write each case's figures into ``folder``; returns file name -> caption, sorted.

    ``say(text)`` is told each file before it is written.
    """
    captions: dict[str, str] = {}
    for r in all_runs.values():
        case = r.case
        motion = case.title
        dirs = ", ".join(f"{d:g}" for d in case.directions_deg)
        label = f"{motion[0].upper()}{motion[1:]} ({dirs} deg)"
        for kind, num in case.figure_numbers.items():
            fname = f"fig{num:02d}.png"
            say(f"writing {fname}")
            if kind == "schematic":
                fig = plot_schematic(params, case.directions_deg, f"Fig. {num}: {label}")
            elif kind.startswith("time_"):
                which = kind.removeprefix("time_")
                fig = plot_time_response(
                    r.ds, which, r.thesis, title=f"Fig. {num}: {which} response, {motion}"
                )
            elif kind == "xy":
                fig = plot_xy(r.ds, r.thesis, title=f"Fig. {num}: XY trajectory, {motion}")
            else:
                j = int(kind.removeprefix("voltages_"))
                fig = plot_voltages(
                    params,
                    r.drive,
                    j,
                    r.ds["time"].values,
                    title=f"Fig. {num}: voltages of actuation system {j}, {motion}",
                )
            fig.savefig(folder / fname)
            fig.clear()
            captions[fname] = f"Fig. {num}: " + _CAPTIONS[kind].format(motion=motion)
    return dict(sorted(captions.items()))
