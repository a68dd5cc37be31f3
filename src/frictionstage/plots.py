"""Figures of thesis chapter 4, as ``s77.m`` plots them.

Every function returns a :class:`matplotlib.figure.Figure` built on the Agg canvas (no
``pyplot`` state, nothing is shown); save it with ``fig.savefig(path)``.  Axes carry units,
lines are black and told apart by line style (solid, dashed, dotted) so the figures read in
grayscale, and the scalings are those of ``s77.m``:

=================== =============================================================
figure              quantities (``s77.m`` scaling)
=================== =============================================================
time response x, y  velocity [mm/s] solid, displacement [um] dashed,
                    normal contact force Fcz / 100 [100 N] dotted; axis 0-3 ms, -5..10
time response theta angular velocity [10 mrad/s] = omega * 1e2 solid, angle [10 urad] =
                    theta * 1e5 dashed, Fcz / 100 dotted
XY trajectory       x, y [um], axis 0..6 um
voltages            e_1j, e_2j, e_3j [V] solid, dashed, dotted; axis 0-3 ms, -600..600 V
=================== =============================================================

``s77.m`` plots ``x(:,4)``, the contact-force state of actuator 1, in every time response; so
do these (in the thesis's cases the three actuators touch and leave together).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from frictionstage.drive import DriveSignal
from frictionstage.engine.layout import I_FCZ as FCZ
from frictionstage.engine.layout import I_OMEGA as OMEGA
from frictionstage.engine.layout import I_THETA as THETA
from frictionstage.engine.layout import I_VX as VX
from frictionstage.engine.layout import I_VY as VY
from frictionstage.engine.layout import I_X as X
from frictionstage.engine.layout import I_Y as Y
from frictionstage.params import ParameterError, StageParameters

__all__ = [
    "DPI",
    "plot_loop_drive",
    "plot_loop_error",
    "plot_loop_path",
    "plot_track",
    "plot_quicklook",
    "plot_schematic",
    "plot_time_response",
    "plot_voltages",
    "plot_xy",
]

#: Resolution of the figures [dots per inch].
DPI = 150
_SIZE = (6.4, 4.2)  # [in]
_FAINT = {"color": "0.55", "alpha": 0.8, "linewidth": 2.6}

# which -> (velocity state, velocity scale, displacement state, displacement scale, labels)
_RESPONSES: dict[str, dict[str, Any]] = {
    "x": {
        "velocity": ("vx_m_s", VX, 1e3, "X comp. of stage velocity $v_{sx}$ [mm/s]"),
        "displacement": ("x_m", X, 1e6, "X comp. of stage displacement $x_s$ [µm]"),
        "ylabel": "$v_{sx}$ [mm/s], $x_s$ [µm], $F_{cz}$ [100 N]",
    },
    "y": {
        "velocity": ("vy_m_s", VY, 1e3, "Y comp. of stage velocity $v_{sy}$ [mm/s]"),
        "displacement": ("y_m", Y, 1e6, "Y comp. of stage displacement $y_s$ [µm]"),
        "ylabel": "$v_{sy}$ [mm/s], $y_s$ [µm], $F_{cz}$ [100 N]",
    },
    "theta": {
        "velocity": (
            "omega_rad_s",
            OMEGA,
            1e2,
            r"Angular velocity of stage $v_{s\theta}$ [10 mrad/s]",
        ),
        "displacement": ("theta_rad", THETA, 1e5, r"Angle of stage $\theta_s$ [10 µrad]"),
        "ylabel": r"$v_{s\theta}$ [10 mrad/s], $\theta_s$ [10 µrad], $F_{cz}$ [100 N]",
    },
}
_FORCE_LABEL = "Normal contact force $F_{cz}$ (actuator 1) [100 N]"
_TIME_LIMITS_MS = (0.0, 3.0)
_RESPONSE_LIMITS = (-5.0, 10.0)
_VOLTAGE_LIMITS = (-600.0, 600.0)
_XY_LIMITS_UM = (0.0, 6.0)


def _new_figure(size: tuple[float, float] = _SIZE) -> Figure:
    fig = Figure(figsize=size, dpi=DPI, layout="tight")
    FigureCanvasAgg(fig)
    return fig


def _fits(values: Sequence[np.ndarray], limits: tuple[float, float]) -> bool:
    lo, hi = limits
    span = hi - lo
    return all(
        np.all(np.isfinite(v)) and np.min(v) >= lo - 1e-3 * span and np.max(v) <= hi
        for v in values
        if np.size(v)
    )


def _unpack_thesis_run(thesis_run: Any) -> tuple[np.ndarray, np.ndarray]:
    t, states = thesis_run
    t = np.asarray(t, dtype=float)
    states = np.asarray(states, dtype=float)
    if states.ndim != 2 or states.shape[0] != t.size or states.shape[1] < 36:
        raise ParameterError(
            f"thesis_run: expected (t, states) with states of shape (n, 36), got "
            f"{t.shape} and {states.shape}"
        )
    return t, states


def plot_schematic(
    params: StageParameters,
    directions_deg: Sequence[float],
    title: str | None = None,
) -> Figure:
    """Top view of the stage with its three actuators and their drive directions (Figs 9, 17, 25).

    Parameters
    ----------
    params : StageParameters
        Gives the actuator positions ``(a_j, b_j)`` [m] and the tripod radius ``r`` [m].
    directions_deg : three floats
        Ellipse-plane direction ``theta_j`` of each actuator [deg]: drawn as a line through the
        actuator (the plane of its elliptical locus) with an arrowhead in the direction the tip
        pushes the stage.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        Axes in metres, equal aspect.
    """
    directions = [float(d) for d in directions_deg]
    if len(directions) != 3:
        raise ParameterError(f"directions_deg: expected three angles, got {len(directions)}")
    fig = _new_figure((5.6, 6.0))
    ax = fig.add_subplot()
    pos = params.actuator_positions()
    stage_radius = max(0.1, 1.25 * params.actuator_radius)
    ax.add_patch(
        Circle((0.0, 0.0), stage_radius, fill=False, edgecolor="k", linewidth=1.4, zorder=1)
    )
    # XY axes of the base frame, through the stage centre.
    reach = 1.22 * stage_radius
    for dx, dy, name in ((1.0, 0.0, "X"), (0.0, 1.0, "Y")):
        ax.annotate(
            "",
            xy=(dx * reach, dy * reach),
            xytext=(0.0, 0.0),
            arrowprops={"arrowstyle": "-|>", "color": "0.35", "linewidth": 0.9},
            zorder=1,
        )
        ax.text(
            dx * reach + 0.006 * (1 - dx),
            dy * reach + 0.006 * (1 - dy),
            name,
            color="0.35",
            ha="left" if dx else "center",
            va="center" if dx else "bottom",
        )
    ax.plot([0.0], [0.0], marker="+", color="k", markersize=10, linestyle="none", zorder=3)
    half = 0.45 * stage_radius
    tripod_radius = min(params.element_radius, 0.3 * params.actuator_radius)
    for j, (a, b) in enumerate(pos):
        ax.add_patch(
            Circle(
                (a, b),
                tripod_radius,
                facecolor="0.85",
                edgecolor="k",
                linewidth=0.9,
                zorder=2,
            )
        )
        th = math.radians(directions[j])
        ux, uy = math.cos(th), math.sin(th)
        ax.plot(
            [a - half * ux, a + half * ux],
            [b - half * uy, b + half * uy],
            color="k",
            linestyle="--",
            linewidth=0.9,
            zorder=3,
        )
        ax.annotate(
            "",
            xy=(a + half * ux, b + half * uy),
            xytext=(a, b),
            arrowprops={
                "arrowstyle": "-|>,head_width=0.35,head_length=0.7",
                "color": "k",
                "linewidth": 1.8,
                "shrinkA": 0,
                "shrinkB": 0,
            },
            zorder=4,
        )
        # The number sits beside the arrow, perpendicular to it, inside the tripod circle.
        side = 0.55 * tripod_radius
        ax.text(
            a - side * uy,
            b + side * ux,
            str(j + 1),
            ha="center",
            va="center",
            fontsize=9,
            weight="bold",
            zorder=5,
        )
    ax.text(
        0.03,
        0.97,
        "\n".join(rf"$\theta_{j + 1}$ = {d:g}°" for j, d in enumerate(directions)),
        transform=ax.transAxes,
        ha="left",
        va="top",
        fontsize=9,
        bbox={"boxstyle": "round,pad=0.3", "facecolor": "white", "edgecolor": "0.6"},
    )
    handles = [
        Line2D(
            [], [], color="k", linewidth=1.4, label=f"stage outline (radius {stage_radius:g} m)"
        ),
        Line2D(
            [],
            [],
            marker="o",
            markersize=9,
            markerfacecolor="0.85",
            markeredgecolor="k",
            linestyle="none",
            label=f"actuation system j (tripod, r = {params.element_radius:g} m)",
        ),
        Line2D([], [], color="k", linestyle="--", linewidth=0.9, label="ellipse plane"),
        Line2D(
            [],
            [],
            color="k",
            linewidth=1.8,
            marker=">",
            markevery=[1],
            label=r"drive direction $\theta_j$",
        ),
    ]
    lim = 1.45 * stage_radius
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.grid(True, linewidth=0.4, alpha=0.5)
    ax.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.13),
        ncols=2,
        fontsize=7.5,
        frameon=False,
    )
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def plot_time_response(
    ds: xr.Dataset,
    which: str,
    thesis_run: Any = None,
    *,
    title: str | None = None,
) -> Figure:
    """Time response of one stage coordinate, as ``s77.m`` plots it (Figs 10-12, 18-20, 26-28).

    Parameters
    ----------
    ds : xarray.Dataset
        A result of :func:`frictionstage.simulate.simulate`.
    which : {"x", "y", "theta"}
        ``"x"``: ``v_sx`` [mm/s] solid and ``x_s`` [um] dashed; ``"y"`` likewise; ``"theta"``:
        angular velocity ``omega * 1e2`` [10 mrad/s] solid and angle ``theta * 1e5`` [10 urad]
        dashed.  Each with the normal contact force of actuator 1, ``Fcz / 100`` [100 N],
        dotted.
    thesis_run : (t, states), optional
        A run with the thesis's own solver settings
        (:func:`frictionstage.scenarios.thesis_solver_run`): times [s] and the 36 states; drawn
        as faint gray lines under the converged ones.  Its ``Fcz`` is the raw state
        ``x(:,4)``, as ``s77.m`` plots it.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        Time axis in ms; limits 0-3 ms and -5..10 as ``s77.m`` when the data fit.
    """
    if which not in _RESPONSES:
        raise ParameterError(f"which: expected one of {', '.join(_RESPONSES)}, got {which!r}")
    spec = _RESPONSES[which]
    vname, vidx, vscale, vlabel = spec["velocity"]
    dname, didx, dscale, dlabel = spec["displacement"]
    t_ms = np.asarray(ds["time"].values) * 1e3
    vel = np.asarray(ds[vname].values) * vscale
    disp = np.asarray(ds[dname].values) * dscale
    force = np.asarray(ds["contact_force_N"].sel(actuator=1).values) / 100.0

    fig = _new_figure()
    ax = fig.add_subplot()
    shown = [vel, disp, force]
    if thesis_run is not None:
        tt, states = _unpack_thesis_run(thesis_run)
        tt_ms = tt * 1e3
        faint = [states[:, vidx] * vscale, states[:, didx] * dscale, states[:, FCZ] / 100.0]
        for values, style in zip(faint, ("-", "--", ":"), strict=True):
            ax.plot(tt_ms, values, linestyle=style, zorder=1, **_FAINT)
        shown += faint
    ax.plot(t_ms, vel, "k-", linewidth=1.2, label=vlabel, zorder=3)
    ax.plot(t_ms, disp, "k--", linewidth=1.2, label=dlabel, zorder=3)
    ax.plot(t_ms, force, "k:", linewidth=1.5, label=_FORCE_LABEL, zorder=3)
    handles, labels = ax.get_legend_handles_labels()
    if thesis_run is not None:
        handles.append(Line2D([], [], **_FAINT))
        labels.append("same, thesis solver settings (ode45 defaults, rtol 1e-3)")
    thesis_limits = _fits(shown, _RESPONSE_LIMITS) and t_ms[-1] <= _TIME_LIMITS_MS[1] * 1.0001
    if thesis_limits:
        ax.set_xlim(*_TIME_LIMITS_MS)
        ax.set_ylim(*_RESPONSE_LIMITS)
    else:
        ax.set_xlim(t_ms[0], t_ms[-1])
    ax.set_xlabel("Time [ms]")
    ax.set_ylabel(spec["ylabel"])
    ax.grid(True, linewidth=0.4, alpha=0.6)
    ax.legend(
        handles,
        labels,
        loc="lower right" if thesis_limits else "best",
        fontsize=7.5,
        framealpha=0.92,
    )
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def plot_xy(
    ds: xr.Dataset,
    thesis_run: Any = None,
    *,
    title: str | None = None,
) -> Figure:
    """Trajectory of the stage in the XY plane (Figs 13, 21, 29).

    Parameters
    ----------
    ds : xarray.Dataset
        A result of :func:`frictionstage.simulate.simulate`.
    thesis_run : (t, states), optional
        A run with the thesis's own solver settings, drawn as a faint gray line.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        Axes in micrometres, equal aspect; limits 0..6 um as ``s77.m`` when the data fit.
    """
    x_um = np.asarray(ds["x_m"]) * 1e6
    y_um = np.asarray(ds["y_m"]) * 1e6
    fig = _new_figure((5.4, 5.0))
    ax = fig.add_subplot()
    shown = [x_um, y_um]
    handles = []
    if thesis_run is not None:
        _, states = _unpack_thesis_run(thesis_run)
        tx, ty = states[:, X] * 1e6, states[:, Y] * 1e6
        (h,) = ax.plot(tx, ty, zorder=1, **_FAINT)
        h.set_label("thesis solver settings (ode45 defaults)")
        handles.append(h)
        shown += [tx, ty]
    (h,) = ax.plot(x_um, y_um, "k-", linewidth=1.3, zorder=3, label="stage trajectory")
    handles.insert(0, h)
    (h,) = ax.plot(
        x_um[-1:],
        y_um[-1:],
        marker="o",
        markersize=5,
        color="k",
        linestyle="none",
        clip_on=False,
        zorder=4,
        label=f"end: ({x_um[-1]:.3g}, {y_um[-1]:.3g}) µm",
    )
    handles.insert(1, h)
    if _fits(shown, _XY_LIMITS_UM):
        ax.set_xlim(*_XY_LIMITS_UM)
        ax.set_ylim(*_XY_LIMITS_UM)
        ax.set_aspect("equal", adjustable="box")
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X component of stage displacement $x_s$ [µm]")
    ax.set_ylabel("Y component of stage displacement $y_s$ [µm]")
    ax.grid(True, linewidth=0.4, alpha=0.6)
    ax.legend(handles=handles, loc="lower right", fontsize=8, framealpha=0.92)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def plot_voltages(
    params: StageParameters,
    drive: DriveSignal,
    actuator: int,
    t: np.ndarray | None = None,
    *,
    title: str | None = None,
) -> Figure:
    """Voltage inputs ``e_1j, e_2j, e_3j`` of actuator ``j`` (Figs 14-16, 22-24, 30-32).

    Parameters
    ----------
    params : StageParameters
        The stage (the element layout enters the voltages of equations 80-82).
    drive : DriveSignal
        The drive.
    actuator : int
        Actuator number ``j`` in 1..3, as in the thesis's ``e_ij``.
    t : ndarray, optional
        Times [s] (default: 0-3 ms in 1 us steps).
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        ``e_1j`` solid, ``e_2j`` dashed, ``e_3j`` dotted [V] over time [ms]; limits 0-3 ms and
        -600..600 V as ``s77.m`` when the data fit.
    """
    if isinstance(actuator, bool) or actuator not in (1, 2, 3):
        raise ParameterError(f"actuator: expected 1, 2 or 3, got {actuator!r}")
    if t is None:
        t = np.linspace(0.0, 3e-3, 3001)
    t = np.asarray(t, dtype=float)
    e = drive.voltages(params, t)[..., actuator - 1, :]  # (n, 3 elements)
    t_ms = t * 1e3
    fig = _new_figure()
    ax = fig.add_subplot()
    for i, (style, width) in enumerate((("-", 1.2), ("--", 1.2), (":", 1.6))):
        ax.plot(
            t_ms,
            e[:, i],
            color="k",
            linestyle=style,
            linewidth=width,
            label=f"$e_{{{i + 1}{actuator}}}$",
        )
    if _fits([e], _VOLTAGE_LIMITS) and t_ms[-1] <= _TIME_LIMITS_MS[1] * 1.0001:
        ax.set_xlim(*_TIME_LIMITS_MS)
        ax.set_ylim(*_VOLTAGE_LIMITS)
    else:
        ax.set_xlim(t_ms[0], t_ms[-1])
    ax.set_xlabel("Time [ms]")
    ax.set_ylabel(f"Voltage inputs of actuation system {actuator} [V]")
    ax.grid(True, linewidth=0.4, alpha=0.6)
    # Coinciding inputs (e_1j = e_2j in the linear case) hide one line under the other.
    scale = max(float(np.max(np.abs(e))), 1e-300)
    same = [
        f"$e_{{{i + 1}{actuator}}} = e_{{{k + 1}{actuator}}}$"
        for i in range(3)
        for k in range(i + 1, 3)
        if float(np.max(np.abs(e[:, i] - e[:, k]))) <= 1e-12 * scale
    ]
    ax.legend(
        loc="upper right",
        fontsize=8,
        framealpha=0.92,
        ncols=3,
        title=f"{', '.join(same)}: lines overlap" if same else None,
        title_fontsize=7.5,
    )
    if title:
        ax.set_title(title, fontsize=10)
    return fig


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
            ds.direction_deg.values[:, j] % 360.0,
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


def _scaled(values: np.ndarray, units: Sequence[tuple[float, str]]) -> tuple[float, str]:
    """The engineering unit (scale, name) from ``units`` (largest first) that fits
    ``values``."""
    peak = float(np.nanmax(np.abs(values))) if np.size(values) else 0.0
    for scale, name in units:
        if peak >= 1.0 / scale or (scale, name) == units[-1]:
            return scale, name
    return units[-1]


_LENGTH = ((1e3, "mm"), (1e6, "µm"), (1e9, "nm"))
_SPEED = ((1.0, "m/s"), (1e3, "mm/s"), (1e6, "µm/s"))
_ANGLE = ((1e3, "mrad"), (1e6, "µrad"), (1e9, "nrad"))
_RATE = ((1.0, "rad/s"), (1e3, "mrad/s"), (1e6, "µrad/s"))


def _translation_and_rotation(ax, t, ds, names, labels, units, ylabels) -> None:
    """x and y on ``ax`` in one length-like unit, and the rotation on a twin axis."""
    scale, unit = _scaled(np.concatenate([ds[names[0]], ds[names[1]]]), units[0])
    r_scale, r_unit = _scaled(ds[names[2]], units[1])
    ax.plot(t, ds[names[0]] * scale, label=labels[0])
    ax.plot(t, ds[names[1]] * scale, label=labels[1])
    ax.set_ylabel(f"{ylabels[0]} [{unit}]")
    twin = ax.twinx()
    twin.plot(t, ds[names[2]] * r_scale, "k:", label=labels[2])
    twin.set_ylabel(f"{ylabels[1]} [{r_unit}]")
    ax.legend(handles=[*ax.get_lines(), *twin.get_lines()], loc="best", fontsize=8)


def plot_quicklook(ds: Any, *, title: str | None = None) -> Figure:
    """A run at a glance: the pose, the velocities and the normal contact forces against
    time, each in an engineering unit that fits it.

    Parameters
    ----------
    ds : xarray.Dataset or mapping
        A result of :func:`frictionstage.simulate.simulate` (``contact_force_N`` on
        ``(time, actuator)``), or the columns of ``trajectory.csv`` (``time_s``, ``x_m``,
        ..., ``contact_force_1_N``, ...) as arrays.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    names = [n for n in ds if n in ("time", "time_s") or str(n).endswith(("_m", "_rad", "_N"))]
    names += [n for n in ("vx_m_s", "vy_m_s", "omega_rad_s") if n in ds]
    ds = {name: np.asarray(getattr(ds[name], "values", ds[name])) for name in names}
    t = ds.get("time", ds.get("time_s"))
    if t is None:
        raise ParameterError("quick look: the run has no time column")
    t_scale, t_unit = _scaled(t, ((1.0, "s"), (1e3, "ms"), (1e6, "µs")))
    fig = _new_figure((7.5, 8.0))
    axes = fig.subplots(3, 1, sharex=True)
    t_shown = t * t_scale
    _translation_and_rotation(
        axes[0],
        t_shown,
        ds,
        ("x_m", "y_m", "theta_rad"),
        ("x", "y", "θ"),
        (_LENGTH, _ANGLE),
        ("position", "rotation θ"),
    )
    _translation_and_rotation(axes[1], t_shown, ds, ("vx_m_s", "vy_m_s", "omega_rad_s"),
                              ("vx", "vy", "ω"), (_SPEED, _RATE),
                              ("velocity", "angular velocity ω"))  # fmt: skip
    ax = axes[2]
    if "contact_force_N" in ds:  # a Dataset: one column per actuator
        forces = list(np.asarray(ds["contact_force_N"]).T)
    else:  # trajectory.csv's columns
        forces = []
        while f"contact_force_{len(forces) + 1}_N" in ds:
            forces.append(ds[f"contact_force_{len(forces) + 1}_N"])
    for j, force in enumerate(forces, start=1):
        ax.plot(t * t_scale, force, label=f"actuator {j}")
    ax.set_ylabel("normal contact force [N]")
    ax.set_xlabel(f"time [{t_unit}]")
    ax.legend(loc="best", fontsize=8, ncol=2)
    for a in axes:
        a.grid(True, alpha=0.3)
    fig.suptitle(title or "stage pose, velocity and contact forces")
    return fig
