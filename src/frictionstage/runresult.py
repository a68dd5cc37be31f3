"""A run's result: :class:`SimulationResult` (what :func:`~frictionstage.simulate.
simulate_result` returns: plain arrays, the problem as an object, the energy balance and the
solver statistics as typed values), its labelled Dataset (``.to_dataset()``, what
:func:`~frictionstage.simulate.simulate` returns) and ``summary.json``'s dict
(``.summary()``, and :func:`summary` of a Dataset), one builder for both so that they cannot
disagree.  :mod:`frictionstage.simulate` re-exports every name here.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from frictionstage.engine.layout import STATS, EventKind, StateLayout, Status
from frictionstage.problem import Problem

if TYPE_CHECKING:
    import xarray as xr

from frictionstage.trajectory import (
    ENERGY_TERMS,
    EnergyBalance,
    SolverStatistics,
    energy_balance_of,
    final_pose,
    problem_of,
    sample_variables,
    solver_statistics_of,
    tip_lateral_positions,
)

__all__ = ["SimulationResult", "summary"]


def _tip_lateral(y_start, final_y, params, model, lay) -> dict:
    """Lateral tip positions at the end and their change over the run, per actuator [m]."""
    end = tip_lateral_positions(final_y, params, model)
    return {"lateral_position_m": end, "lateral_change_m": end - tip_lateral_positions(
        y_start, params, model)}  # fmt: skip


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """What one run computed, as plain arrays and typed values.

    Attributes
    ----------
    problem : Problem
        The problem that was run.
    layout : StateLayout
        Its state layout.
    time : ndarray (n,)
        Sample times [s].
    states : ndarray (n, n_states)
        The full states at the samples (with the energy quadratures).
    modes : ndarray (n, N)
        Contact state per sample and actuator (:class:`~frictionstage.engine.layout.Mode`).
    events : tuple of three ndarrays
        Event times [s], actuators (0-based) and kinds (empty unless kept).
    statistics : SolverStatistics
    energy : EnergyBalance
    contact_periods : ndarray (N,)
        Contact periods per actuator.
    peak_contact_force : ndarray (N,)
        Largest normal contact force per actuator over the samples [N].
    final_state, final_mode : ndarray
        The full state and the contact state at the end.
    duration : float
        Simulated time [s].
    initial_state : ndarray
        The full state at the start.
    """

    problem: Problem
    layout: StateLayout
    time: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    events: tuple[np.ndarray, np.ndarray, np.ndarray]
    statistics: SolverStatistics
    energy: EnergyBalance
    contact_periods: np.ndarray
    peak_contact_force: np.ndarray
    final_state: np.ndarray
    final_mode: np.ndarray
    duration: float
    initial_state: np.ndarray

    @property
    def direction_deg(self) -> float:
        """Direction of the stage's displacement [deg] (NaN if it did not move)."""
        lay = self.layout
        x_end, y_end = float(self.final_state[lay.x]), float(self.final_state[lay.y])
        moved = math.hypot(x_end, y_end) > 0.0 and int(np.sum(self.contact_periods)) > 0
        return math.degrees(math.atan2(y_end, x_end)) if moved else math.nan

    def final_pose(self) -> dict[str, float]:
        """The final pose [m, m, rad] and velocities [m/s, m/s, rad/s]."""
        lay, y = self.layout, self.final_state
        return {
            "x_m": float(y[lay.x]),
            "y_m": float(y[lay.y]),
            "theta_rad": float(y[lay.theta]),
            "vx_m_s": float(y[lay.vx]),
            "vy_m_s": float(y[lay.vy]),
            "omega_rad_s": float(y[lay.omega]),
        }

    def tips(self) -> dict[str, np.ndarray]:
        """Lateral tip positions at the end and their change over the run [m], (N, 2)."""
        pb = self.problem
        return _tip_lateral(self.initial_state, self.final_state, pb.parameters, pb.model,
                            self.layout)  # fmt: skip

    def summary(self) -> dict:
        """The run's key numbers as a JSON-ready dict (what ``summary.json`` holds)."""
        tips = self.tips()
        return _summary_dict(
            final=self.final_pose(),
            tips={k: np.asarray(v).tolist() for k, v in tips.items()},
            direction=self.direction_deg,
            periods=[int(v) for v in self.contact_periods],
            peak_force=[float(v) for v in self.peak_contact_force],
            energy=self.energy,
            statistics=self.statistics,
            status=Status.DONE.message,
            duration=self.duration,
            problem=self.problem,
        )

    def to_dataset(self) -> xr.Dataset:
        """The labelled Dataset that :func:`simulate` returns."""
        import xarray as xr

        pb, lay = self.problem, self.layout
        params, model = pb.parameters, pb.model
        n = lay.n_actuators
        t, y, mode = self.time, self.states, self.modes
        phys = lay.physical_indices()
        names = lay.names(model.friction_class.state_names)
        units = lay.units(model.friction_class.state_units)
        # (a run through a schedule gets each segment's voltages from label_segments)
        data_vars: dict[str, Any] = sample_variables(t, y, mode, params, model, pb.drive)
        mixed = {"units": "see state_unit", "long_name": "raw model states"}
        data_vars["states"] = (("time", "state"), y[:, phys], mixed)
        modes = {"units": "1", "flag_values": [0, 1, 2],
                 "flag_meanings": "free in_contact_slipping in_contact_sticking"}  # fmt: skip
        data_vars["contact"] = (
            ("time", "actuator"),
            mode.astype(np.int8),
            {"long_name": "0 free, 1 in contact (slipping), 2 in contact and sticking", **modes},
        )
        data_vars.update(self._event_variables())
        data_vars.update(self._end_variables(phys, modes))
        data_vars.update(self._solver_variables())
        data_vars.update(self._tip_variables())
        ds = xr.Dataset(
            data_vars,
            coords={
                "time": ("time", t, {"units": "s"}),
                "state": [names[i] for i in phys],
                "state_unit": ("state", [units[i] for i in phys]),
                "actuator": np.arange(1, n + 1),
                "element": ("element", [1, 2, 3], {"long_name": "element of a tripod"}),
                "energy_term": list(ENERGY_TERMS),
                "statistic": list(STATS),
                "xy": ["x", "y"],
            },
        )
        drive, stats = pb.drive, self.statistics
        ds.attrs.update(
            {
                "title": "frictionstage simulation",
                "status": Status.DONE.message,
                "duration_s": self.duration,
                "drive": repr(drive),
                "drive_kind": drive.kind,  # type: ignore[union-attr]
                "drive_period_s": drive.period,  # type: ignore[union-attr]
                "rtol": stats.rtol,
                "method": stats.method,
                "model_friction": model.friction_name,
                "model_kinematics": model.kinematics,
                "model_tripod": model.tripod,
                "model_normal_contact": model.normal_contact,
                "n_actuators": n,
                "problem": pb.to_toml_string(),
            }
        )
        return ds

    def _event_variables(self) -> dict[str, tuple]:
        """The contact events' variables: their times [s], actuators (1-based) and kinds."""
        ev_t, ev_j, ev_k = self.events
        return {
            "event_time": ("event", np.asarray(ev_t, dtype=float), {"units": "s"}),
            "event_actuator": (
                "event",
                np.asarray(ev_j, dtype=np.int64) + 1,
                {"long_name": f"actuator 1-{self.layout.n_actuators}", "units": "1"},
            ),
            "event_kind": (
                "event",
                np.asarray(ev_k, dtype=np.int8),
                {
                    "long_name": ", ".join(f"{int(k)} {k.description}" for k in EventKind),
                    "units": "1",
                    "flag_values": [int(k) for k in EventKind],
                    "flag_meanings": " ".join(k.description.replace(" ", "_") for k in EventKind),
                },
            ),
        }

    def _end_variables(self, phys: Any, modes: dict) -> dict[str, tuple]:
        """What the run ends with: the states (``phys``: the physical ones) and contact
        states (``modes``: their flag attributes), the contact periods and peak forces per
        actuator [N] and the direction of the displacement [deg]."""
        return {
            "final_state": (
                "state",
                self.final_state[phys],
                {"long_name": "state at the end", "units": "see state_unit"},
            ),
            "final_contact": (
                "actuator",
                self.final_mode.astype(np.int8),
                {"long_name": "contact state at the end", **modes},
            ),
            "contact_periods": (
                "actuator",
                self.contact_periods,
                {"long_name": "contact periods per actuator", "units": "1"},
            ),
            "peak_contact_force_N": ("actuator", self.peak_contact_force, {"units": "N"}),
            "direction_deg": (
                (),
                self.direction_deg,
                {"units": "deg", "long_name": "direction of the stage's displacement (NaN: none)"},
            ),
        }

    def _solver_variables(self) -> dict[str, tuple]:
        """The energy balance's terms [J] and the solver's counts and times [s]."""
        e = self.energy.as_dict()
        stats = self.statistics
        s = stats.as_dict()
        return {
            "energy": ("energy_term", [e[k] for k in ENERGY_TERMS], {"units": "J"}),
            "solver_statistics": (
                "statistic",
                [int(s[k]) for k in STATS],
                {"long_name": "solver counts", "units": "1"},
            ),
            "solver_wall_time_s": ((), stats.wall_time_s, {"units": "s"}),
            "solver_setup_cpu_s": (
                (),
                stats.setup_cpu_s,
                {"units": "s", "long_name": "CPU time loading or compiling the core"},
            ),
        }

    def _tip_variables(self) -> dict[str, tuple]:
        """The lateral tip positions at the end and their change over the run [m]."""
        tips = self.tips()
        return {
            "tip_lateral_position_m": (
                ("actuator", "xy"),
                tips["lateral_position_m"],
                {"units": "m", "long_name": "lateral tip position at the end"},
            ),
            "tip_lateral_change_m": (
                ("actuator", "xy"),
                tips["lateral_change_m"],
                {"units": "m", "long_name": "lateral tip displacement over the run"},
            ),
        }


def _summary_dict(
    *,
    final: dict[str, float],
    tips: dict[str, list],
    direction: float,
    periods: list[int],
    peak_force: list[float],
    energy: EnergyBalance,
    statistics: SolverStatistics,
    status: str,
    duration: float,
    problem: Problem,
) -> dict:
    """``summary.json``'s dict, from a result's values (one builder for both kinds of
    result, so that they cannot disagree)."""
    model = problem.model
    out: dict[str, Any] = {
        "final": final,
        "tips": tips,
        "direction_deg": None if math.isnan(direction) else direction,
        "contact_periods": periods,
        "peak_contact_force_N": peak_force,
        "energy": energy.as_dict(),
        "solver": statistics.as_dict(),
        "status": status,
        "duration_s": float(duration),
        "drive": repr(problem.drive),
        "model": model.describe(problem.parameters),
        "n_actuators": problem.n_actuators,
    }
    notes = []
    if sum(periods) == 0:
        notes.append(
            "no tip reached the stage (no contact): the stage did not move; the drive "
            "amplitude is below the threshold or the gap is too large"
        )
    out["notes"] = notes
    extra = _registered_outputs(problem, duration, final, direction, periods, energy)
    if extra:
        out["outputs"] = extra
    out["parameters"] = problem.parameters.to_dict()
    lay = model.layout(problem.parameters)
    out["state_count"] = lay.n_physical + lay.n_extra
    return out


def _registered_outputs(
    problem: Problem,
    duration: float,
    final: dict[str, float],
    direction: float,
    periods: list[int],
    energy: EnergyBalance,
) -> dict[str, dict[str, Any]]:
    """The outputs registered for every run (plugins', by
    :func:`frictionstage.study.register_output`) with their units."""
    results = sys.modules.get("frictionstage.study.results")
    if results is None:  # nothing can have registered one
        return {}
    outputs = results.registered_outputs()
    if not outputs:
        return {}
    values = {
        **final,
        "direction_deg": direction,
        "contact_periods": list(periods),
        "balance_residual_J": energy.balance_residual_J,
        "unexplained_residual_J": energy.unexplained_residual_J,
    }
    case = results.CaseResult(problem, float(duration), values)
    out: dict[str, dict[str, Any]] = {}
    for name, d in outputs.items():
        value = d.function(case)
        value = float(value) if value is not None else math.nan
        out[name] = {
            "value": value if math.isfinite(value) else None,
            "units": d.units,
            "long_name": d.long_name,
        }
    return out


def summary(ds: xr.Dataset) -> dict:
    """The run's key numbers as a JSON-ready dict (what ``summary.json`` holds)."""
    pb = problem_of(ds)
    out = _summary_dict(
        final=final_pose(ds),
        tips={
            "lateral_position_m": ds["tip_lateral_position_m"].values.tolist(),
            "lateral_change_m": ds["tip_lateral_change_m"].values.tolist(),
        },
        direction=float(ds["direction_deg"]),
        periods=[int(v) for v in ds["contact_periods"].values],
        peak_force=[float(v) for v in ds["peak_contact_force_N"].values],
        energy=energy_balance_of(ds),
        statistics=solver_statistics_of(ds),
        status=ds.attrs["status"],
        duration=float(ds.attrs["duration_s"]),
        problem=pb,
    )
    # a Dataset written by an older version keeps the words it was written with
    out["drive"] = ds.attrs["drive"]
    return out
