"""The closed loop's figures: readable units, the limits that apply, the phases, and an
inset of the final approach for long moves."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from frictionstage.control import LoopRun, LoopSettings, PositionSensor, Window
from frictionstage.plots import plot_loop_error, plot_loop_path
from frictionstage.problem import Problem


def _move(cycles: int, period: float = 1e-3) -> LoopRun:
    """A move of ``cycles`` cycles: 2 um a cycle along x to 1 nm, then held."""
    n = cycles + 1
    target = np.array([2e-6 * (cycles - 25), 0.0, 0.0])
    x = np.minimum(2e-6 * np.arange(n), target[0])
    x[-25:] = target[0] + 3e-10 * np.cos(np.arange(25))  # the fine phase and the hold
    pose = np.column_stack([x, np.zeros(n), np.zeros(n)])
    phase = np.zeros(n, dtype=np.int8)
    phase[-25:-20] = 1
    phase[-20:] = 2
    records = xr.Dataset(
        {
            "true_pose": (("cycle", "axis"), pose),
            "target_pose": (("cycle", "axis"), np.tile(target, (n, 1))),
            "error": (("cycle", "axis"), pose - target),
            "phase": ("cycle", phase),
        },
        coords={"cycle": np.arange(n), "time": ("cycle", np.arange(n) * period)},
    )
    pb = Problem.from_preset("thesis")
    return LoopRun(
        records=records,
        plant=pb,
        model=pb,
        settings=LoopSettings(frequency=1.0 / period, max_amplitude=150.0, ellipse_ratio=0.5),
        window=Window(x=1e-9, y=1e-9, theta=1e-7),
        sensor=PositionSensor(),
        controller={},
        plant_statistics={},
        step_max_m=0.0,
        wall_time_s=0.0,
    )


@pytest.mark.parametrize("cycles,unit", [(100, "ms"), (2000, "s")])
def test_the_error_figure_reads_in_the_moves_own_time_unit(cycles, unit):
    fig = plot_loop_error(_move(cycles))
    ax = fig.axes[0]
    assert ax.get_xlabel() == f"Time [{unit}]"
    assert ax.get_xlim()[1] == pytest.approx(cycles * 1e-3 * (1e3 if unit == "ms" else 1.0))
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "x, y window 1e-09 m" in labels  # the limit that applies
    assert {"coarse phase", "fine phase", "hold phase"} <= set(labels)
    # the legend sits under the axes, not over the curves
    assert ax.get_legend().get_bbox_to_anchor().y0 < ax.get_window_extent().y0


def test_a_long_move_gets_an_inset_of_its_final_approach_in_nm():
    short = plot_loop_error(_move(100)).axes[0]
    long = plot_loop_error(_move(2000)).axes[0]
    assert not short.child_axes
    (inset,) = long.child_axes
    assert inset.get_ylabel() == "x, y error [nm]"
    lo, hi = inset.get_ylim()
    assert -10 < lo < -1 and 1 < hi < 10  # the last nanometres, not the whole move


def test_the_path_figure_colours_the_phases_and_zooms_on_the_target():
    fig = plot_loop_path(_move(2000))
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x [mm]"  # 3.95 mm: in mm
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[:3] == ["coarse phase", "fine phase", "hold phase"]
    assert "target" in labels and "start" in labels
    (inset,) = ax.child_axes
    assert "nm from target" in inset.get_title()
