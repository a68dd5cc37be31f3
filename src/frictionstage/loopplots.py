"""The closed loop's figures: the true pose error against time with the window and the
phases, the path coloured by phase, the drive per actuator, and a tracking run against its
reference (each takes a :class:`~frictionstage.control.looprun.LoopRun`).
:mod:`frictionstage.plots` re-exports them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from frictionstage.plotstyle import (
    _LENGTH,
    _new_figure,
    _scaled,
)

__all__ = ["plot_loop_drive", "plot_loop_error", "plot_loop_path", "plot_track"]

#: The closed loop's phases (``ds.phase``) and the shade each gets in the loop's figures.
_PHASE_SHADES = (("coarse", "#dbe9f6"), ("fine", "#fde9c9"), ("hold", "#dcefd9"))


#: A move longer than this many cycles gets an inset of its final approach.
_INSET_CYCLES = 300


def _phase_spans(ds: xr.Dataset) -> list[tuple[int, int, int]]:
    """Runs of equal phase: (phase code, first cycle index, last cycle index + 1)."""
    if "phase" not in ds:
        return []
    ph = np.asarray(ds.phase.values)
    out, start = [], 0
    for k in range(1, ph.size + 1):
        if k == ph.size or ph[k] != ph[start]:
            out.append((int(ph[start]), start, k))
            start = k
    return out


def _shade_phases(ax: Any, ds: xr.Dataset, t: np.ndarray) -> list[Any]:
    """Shade each phase's cycles on ``ax`` (time axis ``t``); returns legend handles."""
    from matplotlib.patches import Patch

    seen: dict[int, Any] = {}
    for code, i0, i1 in _phase_spans(ds):
        if not 0 <= code < len(_PHASE_SHADES):
            continue
        name, color = _PHASE_SHADES[code]
        right = t[i1] if i1 < t.size else t[-1]
        ax.axvspan(t[i0], right, color=color, lw=0, zorder=0)
        seen.setdefault(code, Patch(color=color, label=f"{name} phase"))
    return [seen[c] for c in sorted(seen)]


def _loop_run(run: Any) -> Any:
    """A closed-loop run (:class:`~frictionstage.control.looprun.LoopRun`), also from the
    dataset that :meth:`~frictionstage.control.looprun.LoopRun.to_dataset` wrote."""
    from frictionstage.control.looprun import LoopRun

    return LoopRun.from_dataset(run) if isinstance(run, xr.Dataset) else run


def _final_approach(window: Any, err: np.ndarray) -> int:
    """The first cycle of the final approach: the last one whose x-y error is above a
    hundred windows."""
    n = err.shape[0]
    limit = 100.0 * window.x
    big = np.flatnonzero(np.hypot(err[:, 0], err[:, 1]) > limit)
    start = int(big[-1]) if big.size else 0
    return max(0, min(start, n - 2))


def plot_loop_error(run: Any, *, title: str | None = None) -> Figure:
    """Closed-loop true pose error against time, log scale (x, y in m; theta in rad), with
    the window it must settle in and the phases shaded; the time in s or ms as the move's
    length asks, and a move of more than :data:`_INSET_CYCLES` cycles gets an inset of its
    final approach in nm (``run``: a :class:`~frictionstage.control.looprun.LoopRun`)."""
    run = _loop_run(run)
    ds = run.records
    fig = _new_figure((7.0, 5.0))
    ax = fig.add_subplot(1, 1, 1)
    t = ds.time.values
    t_scale, t_unit = (1.0, "s") if t[-1] >= 1.0 else (1e3, "ms")
    tt = t * t_scale
    err = np.abs(ds.error.values)
    floor = 1e-15
    handles = _shade_phases(ax, ds, tt)
    ax.semilogy(tt, np.maximum(err[:, 0], floor), "k-", label="|x error| [m]")
    ax.semilogy(tt, np.maximum(err[:, 1], floor), "k--", label="|y error| [m]")
    ax.semilogy(tt, np.maximum(err[:, 2], floor), "k:", label="|theta error| [rad]")
    w = {"x": run.window.x, "theta": run.window.theta}
    ax.axhline(w["x"], color="tab:red", lw=0.9, ls="-", label=f"x, y window {w['x']:.0e} m")
    ax.axhline(
        w["theta"], color="tab:red", lw=0.9, ls="-.",
        label=f"theta window {w['theta']:.0e} rad",
    )  # fmt: skip
    # from three decades under the window to 1 cm (or the largest error): the same
    # scale for every run, so figures compare and cost the same to draw; the decades
    # of rounding below carry nothing
    low = 1e-3 * min(w["x"], w["theta"])
    high = max(1e-2, 3.0 * float(err.max()))
    ax.set_ylim(low, high)
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    # decades only, labelled in plain text: minor labels and mathtext labels cost more than
    # the rest of the figure, and more the fewer decades the data span
    ax.yaxis.set_major_locator(LogLocator(base=10.0, numticks=12))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"1e{round(math.log10(v))}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlim(tt[0], tt[-1])
    ax.set_xlabel(f"Time [{t_unit}]")
    ax.set_ylabel("True pose error [m] / [rad]")
    ax.set_title(title or "Closed-loop pose error (true pose minus target)")
    ax.grid(True, which="major", alpha=0.3)
    if t.size > _INSET_CYCLES:
        k0 = _final_approach(run.window, err)
        ins = ax.inset_axes((0.08, 0.07, 0.42, 0.36))  # under the coarse approach
        ts = (t[k0:] - t[k0]) * 1e3
        near = ds.error.values[k0 + 1 :, :2]
        e_scale, e_unit = _scaled(near if near.size else ds.error.values[-1:, :2], _LENGTH)
        ins.plot(ts, ds.error.values[k0:, 0] * e_scale, "k-", lw=0.9, marker=".", ms=2)
        ins.plot(ts, ds.error.values[k0:, 1] * e_scale, "k--", lw=0.9, marker=".", ms=2)
        for sign in (1.0, -1.0):
            ins.axhline(sign * w["x"] * e_scale, color="tab:red", lw=0.8)
        if near.size:  # the last big step would squash the rest: it runs off the top
            span = max(float(np.max(np.abs(near))), w["x"])
            ins.set_ylim(-1.3 * span * e_scale, 1.3 * span * e_scale)
        ins.set_xlabel(f"ms after {t[k0] * t_scale:.4g} {t_unit}", fontsize=7)
        ins.set_ylabel(f"x, y error [{e_unit}]", fontsize=7)
        ins.tick_params(labelsize=7)
        ins.set_title("final approach", fontsize=7)
        ins.grid(True, alpha=0.3)
    lines, labels = ax.get_legend_handles_labels()
    ax.legend(handles=[*lines, *handles], fontsize=7.5, ncol=3, loc="upper center",
              bbox_to_anchor=(0.5, -0.14), frameon=False)  # fmt: skip
    return fig


def plot_loop_path(run: Any, *, title: str | None = None) -> Figure:
    """The stage's true x-y path of a closed-loop move, coloured by phase, from the start
    (circle) to the target (cross), in the engineering unit that fits it; a move of more
    than :data:`_INSET_CYCLES` cycles gets an inset of its final approach around the target
    in nm."""
    run = _loop_run(run)
    ds = run.records
    pose = np.asarray(ds.true_pose.values)
    target = np.asarray(ds.target_pose.values[-1])
    scale, unit = _scaled(np.concatenate([pose[:, :2].ravel(), target[:2]]), _LENGTH)
    fig = _new_figure((6.0, 5.6))
    ax = fig.add_subplot(1, 1, 1)
    colors = {0: "tab:blue", 1: "tab:orange", 2: "tab:green"}
    drawn = set()
    for code, i0, i1 in _phase_spans(ds) or [(0, 0, pose.shape[0])]:
        seg = pose[i0 : min(i1 + 1, pose.shape[0])]
        name = _PHASE_SHADES[code][0] if 0 <= code < len(_PHASE_SHADES) else str(code)
        ax.plot(seg[:, 0] * scale, seg[:, 1] * scale, "-", color=colors.get(code, "k"),
                lw=1.2, marker=".", ms=2.5,
                label=None if code in drawn else f"{name} phase")  # fmt: skip
        drawn.add(code)
    ax.plot(pose[0, 0] * scale, pose[0, 1] * scale, "o", color="k", mfc="none", label="start")
    ax.plot(target[0] * scale, target[1] * scale, "x", color="tab:red", ms=9, mew=2,
            label="target")  # fmt: skip
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_title(title or "Closed-loop path of the stage (true pose)")
    if pose.shape[0] > _INSET_CYCLES:
        err = np.abs(ds.error.values)
        k0 = _final_approach(run.window, err)
        ins = ax.inset_axes((0.58, 0.08, 0.38, 0.38))
        near = pose[k0 + 1 :, :2] - target[:2]
        n_scale, n_unit = _scaled(near if near.size else pose[-1:, :2] - target[:2], _LENGTH)
        phase = np.asarray(ds.phase.values) if "phase" in ds else np.zeros(pose.shape[0])
        for k in range(k0 + 1, pose.shape[0]):
            a, b = (pose[k - 1, :2] - target[:2]) * n_scale, (pose[k, :2] - target[:2]) * n_scale
            if k == k0 + 1:
                continue  # the last big step: off the inset's scale
            ins.plot([a[0], b[0]], [a[1], b[1]], "-", color=colors.get(int(phase[k]), "k"),
                     lw=0.9, marker=".", ms=3)  # fmt: skip
        ins.plot(0.0, 0.0, "x", color="tab:red", ms=7, mew=1.5)
        ins.set_title(f"final approach [{n_unit} from target]", fontsize=7)
        ins.tick_params(labelsize=7)
        ins.set_aspect("equal", adjustable="datalim")
        ins.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return fig


def plot_loop_drive(run: Any, *, title: str | None = None) -> Figure:
    """Each actuator's commanded ellipse direction [deg] and amplitude [V] per cycle."""
    run = _loop_run(run)
    ds = run.records
    fig = _new_figure((6.4, 5.2))
    ax1 = fig.add_subplot(2, 1, 1)
    ax2 = fig.add_subplot(2, 1, 2, sharex=ax1)
    t_ms = ds.time.values * 1e3
    styles = ["k-", "k--", "k:", "k-.", "-", "--"]
    for j in range(ds.sizes["actuator"]):
        style = styles[j % len(styles)]
        ax1.plot(
            t_ms,
            ds.directions_deg.values[:, j] % 360.0,
            style,
            drawstyle="steps-post",
            label=f"actuator {j + 1}",
        )
        ax2.plot(
            t_ms,
            ds.amplitude_V.values[:, j],
            style,
            drawstyle="steps-post",
            label=f"actuator {j + 1}",
        )
    ax1.set_ylabel("Direction [deg]")
    ax2.set_ylabel("Amplitude [V]")
    ax2.set_xlabel("Time [ms]")
    ax1.set_title(title or "Drive commands per cycle")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_track(run: Any, *, title: str | None = None) -> Figure:
    """Closed-loop tracking: the path against the reference (in um or mm), and the x-y and
    theta tracking errors against time (log scale) with the acceptance limits."""
    import textwrap

    run = _loop_run(run)
    ds = run.records

    fig = _new_figure((6.4, 7.2))
    ax1 = fig.add_subplot(2, 1, 1)
    ax2 = fig.add_subplot(2, 1, 2)
    ref = ds.target_pose.values
    true = ds.true_pose.values
    extent = float(np.max(np.abs(ref[:, :2]))) if len(ref) else 0.0
    scale, unit = (1e6, "um") if extent < 1e-3 else (1e3, "mm")
    ax1.plot(ref[:, 0] * scale, ref[:, 1] * scale, color="0.6", lw=2.0, label="reference")
    ax1.plot(true[:, 0] * scale, true[:, 1] * scale, "k-", lw=0.8, label="stage (true pose)")
    ax1.set_xlabel(f"x [{unit}]")
    ax1.set_ylabel(f"y [{unit}]")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.grid(True, alpha=0.3)
    ax1.legend(fontsize=8)
    err = ds.error.values
    t_ms = ds.time.values * 1e3
    floor = 1e-15
    xy = np.maximum(np.hypot(err[:, 0], err[:, 1]), floor)
    th = np.maximum(np.abs(err[:, 2]), floor)
    ax2.semilogy(t_ms, xy, "k-", label="x-y error [m]")
    ax2.semilogy(t_ms, th, "k:", label="|theta error| [rad]")
    summary = run.outcome
    if "max_error_m" in summary:
        ax2.axhline(summary["max_error_m"], color="0.5", lw=0.8,
                    label=f"max x-y error {summary['max_error_m']:.0e} m")  # fmt: skip
        ax2.axhline(summary["max_angle_error_rad"], color="0.5", lw=0.8, ls="-.",
                    label=f"max theta error {summary['max_angle_error_rad']:.0e} rad")  # fmt: skip
        low = 1e-4 * summary["max_error_m"]
        high = max(10.0 * summary["max_angle_error_rad"], 3.0 * float(max(xy.max(), th.max())))
        ax2.set_ylim(low, high)
    ax2.set_xlabel("Time [ms]")
    ax2.set_ylabel("Tracking error [m] / [rad]")
    ax2.grid(True, which="major", alpha=0.3)
    ax2.legend(fontsize=8, loc="upper right")
    verdict = summary.get("verdict", "")
    head = title or "Circle tracking"
    if verdict:
        head += "\n" + "\n".join(textwrap.wrap(verdict, 90))
    ax1.set_title(head, fontsize=8)
    fig.tight_layout()
    return fig
