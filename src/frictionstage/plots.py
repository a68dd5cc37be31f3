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

The closed loop's figures are in :mod:`frictionstage.loopplots`, what every figure shares
(resolution, engineering units) in :mod:`frictionstage.plotstyle`; this module re-exports
both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import xarray as xr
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
from frictionstage.loopplots import plot_loop_drive, plot_loop_error, plot_loop_path, plot_track
from frictionstage.params import ParameterError, StageParameters
from frictionstage.plotstyle import (
    _ANGLE,
    _LENGTH,
    _RATE,
    _SPEED,
    DPI,
    _new_figure,
    _scaled,
)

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


def _draw_base_frame(ax: Any, stage_radius: float) -> None:
    """The stage outline, the base frame's X and Y axes and the stage centre."""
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


def _draw_actuator(
    ax: Any,
    number: int,
    position: tuple[float, float],
    direction_deg: float,
    half: float,
    tripod_radius: float,
) -> None:
    """Actuator ``number`` at ``position`` [m]: its tripod, ellipse plane (half-length
    ``half`` [m]), drive-direction arrow and number."""
    a, b = position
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
    th = math.radians(direction_deg)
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
        str(number),
        ha="center",
        va="center",
        fontsize=9,
        weight="bold",
        zorder=5,
    )


def _schematic_legend(stage_radius: float, element_radius: float) -> list[Line2D]:
    """Legend entries of the schematic: outline, actuator, ellipse plane, drive direction."""
    return [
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
            label=f"actuation system j (tripod, r = {element_radius:g} m)",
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
    _draw_base_frame(ax, stage_radius)
    half = 0.45 * stage_radius
    tripod_radius = min(params.element_radius, 0.3 * params.actuator_radius)
    for j, (a, b) in enumerate(pos):
        _draw_actuator(ax, j + 1, (a, b), directions[j], half, tripod_radius)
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
    handles = _schematic_legend(stage_radius, params.element_radius)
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
