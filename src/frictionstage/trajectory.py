"""A run's labelled trajectory and what is read off it: the columns and their units, the
energy terms (:class:`EnergyBalance`) and solver statistics (:class:`SolverStatistics`),
the sampled variables (tip positions, contact forces, element voltages), the slips and
friction forces, and a stored run read back (:func:`problem_of`, :func:`to_netcdf`,
:func:`to_mat`).  :mod:`frictionstage.simulate` re-exports every name here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from frictionstage.drive import DriveSignal
from frictionstage.engine.layout import STATS, EventKind, StateLayout
from frictionstage.engine.model import normal_forces, stored_energy, tip_heights
from frictionstage.modeloptions import ModelOptions
from frictionstage.params import StageParameters
from frictionstage.problem import Problem
from frictionstage.quantities import POSE_QUANTITIES

if TYPE_CHECKING:
    import xarray as xr


__all__ = [
    "ENERGY_TERMS",
    "TRAJECTORY_COLUMNS",
    "Chunk",
    "EnergyBalance",
    "SolverStatistics",
    "contact_slip",
    "contact_slips",
    "element_voltages",
    "energy_balance",
    "energy_balance_of",
    "final_pose",
    "friction_forces",
    "problem_of",
    "sample_variables",
    "solver_statistics_of",
    "tangential_forces",
    "tip_lateral_positions",
    "to_mat",
    "to_netcdf",
    "trajectory_columns",
    "trajectory_units",
]


#: Units of the pose and velocity columns (the per-actuator columns follow, see
#: :func:`trajectory_units`).
_POSE_UNITS = {"time_s": "s", **{q.name: q.unit for q in POSE_QUANTITIES}}

_LONG_NAMES = {q.name: q.long_name for q in POSE_QUANTITIES}

ENERGY_TERMS = (
    "input_work_J",
    "element_damping_J",
    "bearing_damping_J",
    "coulomb_friction_J",
    "viscous_friction_J",
    "dissipated_total_J",
    "stored_change_J",
    "balance_residual_J",
    "lever_arm_mismatch_J",
    "unexplained_residual_J",
)


def trajectory_units(n_actuators: int) -> dict[str, str]:
    """Columns of ``trajectory.csv`` (and the per-sample variables), with units."""
    units = dict(_POSE_UNITS)
    for j in range(n_actuators):
        units[f"contact_force_{j + 1}_N"] = "N"
    for j in range(n_actuators):
        units[f"tip_height_{j + 1}_m"] = "m"
    return units


#: The columns for the thesis's three actuators.
TRAJECTORY_COLUMNS: dict[str, str] = trajectory_units(3)


@dataclass(frozen=True)
class EnergyBalance:
    """Energy bookkeeping of a run [J].

    ``balance_residual = input - dissipated - stored change``.  In the thesis model it
    equals the lever-arm mismatch (equations 58-59 against 66) plus integration error;
    ``unexplained_residual`` is what is left after it.
    """

    input_work_J: float
    element_damping_J: float
    bearing_damping_J: float
    coulomb_friction_J: float
    viscous_friction_J: float
    dissipated_total_J: float
    stored_change_J: float
    balance_residual_J: float
    lever_arm_mismatch_J: float
    unexplained_residual_J: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class SolverStatistics:
    """What the integrator did."""

    steps: int
    rejected_steps: int
    rhs_evaluations: int
    events: int
    dense_outputs: int
    free_flight_phases: int
    rtol: float
    wall_time_s: float
    method: str = "DOP853 with located contact events (compiled)"
    #: CPU time [s] spent loading or compiling the compiled core for this run, before it
    #: started (not part of ``wall_time_s``; about half a minute when it was compiled).
    setup_cpu_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class Chunk:
    """A block of output samples handed to ``on_chunk`` during a run."""

    time: np.ndarray  # (n,)
    state: np.ndarray  # (n, n_states)
    mode: np.ndarray  # (n, N)
    params: StageParameters = field(repr=False)
    model: ModelOptions | None = field(default=None, repr=False)
    _columns: dict | None = field(default=None, repr=False)

    def columns(self) -> dict[str, np.ndarray]:
        """The trajectory columns (see :func:`trajectory_units`) of this chunk."""
        if self._columns is None:
            self._columns = trajectory_columns(
                self.time, self.state, self.mode, self.params, self.model
            )
        return self._columns


def trajectory_columns(
    t: np.ndarray,
    y: np.ndarray,
    mode: np.ndarray,
    params: StageParameters,
    model: ModelOptions | None = None,
) -> dict[str, np.ndarray]:
    """Readable per-sample quantities from raw states."""
    lay = model.layout(params) if model is not None else StateLayout(params.n_actuators)
    za = tip_heights(y, params, model)
    cols = {
        "time_s": t,
        "x_m": y[:, lay.x],
        "y_m": y[:, lay.y],
        "theta_rad": y[:, lay.theta],
        "vx_m_s": y[:, lay.vx],
        "vy_m_s": y[:, lay.vy],
        "omega_rad_s": y[:, lay.omega],
    }
    force = normal_forces(y, mode, params, model)
    for j in range(lay.n_actuators):
        cols[f"contact_force_{j + 1}_N"] = force[:, j]
    for j in range(lay.n_actuators):
        cols[f"tip_height_{j + 1}_m"] = za[:, j]
    return cols


def tip_lateral_positions(y: np.ndarray, params: StageParameters,
                          model: ModelOptions | None = None) -> np.ndarray:  # fmt: skip
    """Lateral tip positions ``(..., N, 2)`` [m] of states ``y`` (``(..., n_states)``):
    each tip's displacement in x and y from its rest position, by the model's tripod."""
    from frictionstage.kinematics import thesis_jacobian, tip_position

    lay = model.layout(params) if model is not None else StateLayout(params.n_actuators)
    n = lay.n_actuators
    y = np.asarray(y, dtype=float)
    z = y[..., lay.element_slice("z")].reshape(y.shape[:-1] + (n, 3))
    if model is not None and model.tripod == "nonlinear":
        rest = tip_position(params.element_positions(), params.tip_length, np.zeros(3))
        return (tip_position(params.element_positions(), params.tip_length, z) - rest)[..., :2]
    jac = thesis_jacobian(params.element_positions(), params.tip_length)
    return z @ jac[:2].T


def sample_variables(
    t: np.ndarray,
    y: np.ndarray,
    mode: np.ndarray,
    params: StageParameters,
    model: ModelOptions | None = None,
    drive: DriveSignal | None = None,
) -> dict[str, tuple]:
    """The per-sample variables of a run's Dataset, as ``name: (dims, values, attrs)``.

    The pose and velocities on ``time``; per actuator on ``(time, actuator)``: the normal
    contact force ``contact_force_N`` and the tip height ``tip_height_m``; the lateral tip
    position ``tip_lateral_m`` and the friction force ``tangential_force_N`` (laws with an
    array form: every law of the package) on ``(time, actuator, xy)``; with a ``drive`` that
    has a harmonic form (every built-in drive but a sampled waveform), the element voltages
    ``element_voltage_V`` on ``(time, actuator, element)`` (for any drive:
    :func:`element_voltages`).  ``trajectory.csv`` spreads the per-actuator ones over
    columns ``contact_force_1_N`` ... (:func:`trajectory_columns`).
    """
    lay = model.layout(params) if model is not None else StateLayout(params.n_actuators)
    index = {"x_m": lay.x, "y_m": lay.y, "theta_rad": lay.theta, "vx_m_s": lay.vx,
             "vy_m_s": lay.vy, "omega_rad_s": lay.omega}  # fmt: skip
    out: dict[str, tuple] = {}
    for name, k in index.items():
        out[name] = ("time", y[:, k], {"units": _POSE_UNITS[name], "long_name": _LONG_NAMES[name]})
    fz = normal_forces(y, mode, params, model)
    out["contact_force_N"] = (
        ("time", "actuator"),
        fz,
        {"units": "N", "long_name": "normal force of each tip on the stage"},
    )
    out["tip_height_m"] = (
        ("time", "actuator"),
        tip_heights(y, params, model),
        {"units": "m", "long_name": "height of each tip above its rest position"},
    )
    out["tip_lateral_m"] = (
        ("time", "actuator", "xy"),
        tip_lateral_positions(y, params, model),
        {"units": "m", "long_name": "lateral displacement of each tip from rest"},
    )
    if model is not None:
        friction = friction_forces(y, mode, params, model, fz)
        if friction is not None:  # a user's law without an array form: tangential_forces(ds)
            out["tangential_force_N"] = (
                ("time", "actuator", "xy"),
                friction,
                {"units": "N", "long_name": "friction force of each tip on the stage "
                 "(NaN while it sticks: the constraint's)"},
            )  # fmt: skip
    if drive is not None and drive.compiled(params).harmonic is not None:
        out["element_voltage_V"] = (
            ("time", "actuator", "element"),
            drive.voltages(params, t),
            {"units": "V", "long_name": "voltage of each piezoelectric element"},
        )
    return out


def element_voltages(ds: xr.Dataset) -> xr.DataArray:
    """The element voltages of a run's samples [V], on (time, actuator, element), from its
    problem's drive (any drive; a run through a schedule: each segment's own)."""
    import json

    import xarray as xr

    pb = problem_of(ds)
    t = ds["time"].values
    if "schedule" in ds.attrs:
        from frictionstage.schedule import DriveSchedule

        plan = DriveSchedule.from_list(json.loads(ds.attrs["schedule"])).plan(pb)
        values = np.empty((t.size, pb.n_actuators, 3))
        # each drive from its start; a sample on a boundary belongs to the drive that starts
        starts = np.concatenate(([0.0], np.cumsum([d for d, _ in plan])[:-1])) + float(t[0])
        which = np.searchsorted(starts, t * (1 + 1e-12) + 1e-18, side="right") - 1
        for k, (_, drive) in enumerate(plan):
            here = which == k
            values[here] = drive.voltages(pb.parameters, t[here])
    else:
        values = pb.drive.voltages(pb.parameters, t)
    return xr.DataArray(
        values,
        dims=("time", "actuator", "element"),
        coords={"time": ds.time, "actuator": ds.actuator, "element": [1, 2, 3]},
        attrs={"units": "V", "long_name": "voltage of each piezoelectric element"},
    )


def energy_balance(
    y0: np.ndarray,
    mode0: np.ndarray,
    y1: np.ndarray,
    mode1: np.ndarray,
    params: StageParameters,
    model: ModelOptions | None = None,
) -> EnergyBalance:
    """Energy bookkeeping between two full states (with quadratures) [J]."""
    lay = model.layout(params) if model is not None else StateLayout(params.n_actuators)
    q = lay.quadratures
    w_in, d_el, d_be, d_co, d_vi, lever = (float(y1[q + k] - y0[q + k]) for k in range(6))
    e0 = float(stored_energy(y0, mode0, params, model))
    e1 = float(stored_energy(y1, mode1, params, model))
    dissipated = d_el + d_be + d_co + d_vi
    residual = w_in - dissipated - (e1 - e0)
    return EnergyBalance(
        w_in, d_el, d_be, d_co, d_vi, dissipated, e1 - e0, residual, lever, residual - lever
    )


# ---------------------------------------------------------------------------- reading back
def energy_balance_of(ds: xr.Dataset) -> EnergyBalance:
    """The :class:`EnergyBalance` of a result."""
    values = ds["energy"].sel(energy_term=list(ENERGY_TERMS)).values
    return EnergyBalance(*(float(v) for v in values))


def solver_statistics_of(ds: xr.Dataset) -> SolverStatistics:
    """The :class:`SolverStatistics` of a result."""
    counts = ds["solver_statistics"].sel(statistic=list(STATS)).values
    return SolverStatistics(
        *(int(v) for v in counts),
        rtol=float(ds.attrs["rtol"]),
        wall_time_s=float(ds["solver_wall_time_s"]),
        method=str(ds.attrs.get("method", SolverStatistics.method)),
        setup_cpu_s=float(ds["solver_setup_cpu_s"]) if "solver_setup_cpu_s" in ds else 0.0,
    )


def final_pose(ds: xr.Dataset) -> dict[str, float]:
    """The final pose and velocities of a result."""
    fs = ds["final_state"]
    return {
        "x_m": float(fs.sel(state="x")),
        "y_m": float(fs.sel(state="y")),
        "theta_rad": float(fs.sel(state="theta")),
        "vx_m_s": float(fs.sel(state="vx")),
        "vy_m_s": float(fs.sel(state="vy")),
        "omega_rad_s": float(fs.sel(state="omega")),
    }


def contact_slips(y: np.ndarray, params: StageParameters, model: ModelOptions) -> np.ndarray:
    """The slip ``dv = v_tip - v_stage`` at each contact [m/s], ``(samples, N, 2)``, from
    full states ``y`` (``(samples, n_states)``; the model's kinematics and tripod)."""
    from frictionstage.kinematics import jacobian_and_height, thesis_jacobian

    lay = model.layout(params)
    n = lay.n_actuators
    v = y[:, lay.element_slice("v")].reshape(-1, n, 3)
    if model.tripod == "nonlinear":
        z = y[:, lay.element_slice("z")].reshape(-1, n, 3)
        jac = jacobian_and_height(params.element_positions(), params.tip_length, z)[0]
        tip = np.einsum("tjrc,tjc->tjr", jac[..., :2, :], v)
    else:
        j0 = thesis_jacobian(params.element_positions(), params.tip_length)[:2]
        tip = v @ j0.T
    pos = params.actuator_positions()[None, :, :]
    if model.kinematics == "exact":
        pos = pos - y[:, None, lay.x : lay.y + 1]
    om = y[:, None, lay.omega]
    stage = np.stack(
        [y[:, None, lay.vx] - pos[..., 1] * om, y[:, None, lay.vy] + pos[..., 0] * om],
        axis=-1,
    )
    return tip - stage


def friction_forces(
    y: np.ndarray,
    mode: np.ndarray,
    params: StageParameters,
    model: ModelOptions,
    fz: np.ndarray | None = None,
) -> np.ndarray | None:
    """The friction force on the stage at each contact [N], ``(samples, N, 2)``, from full
    states and contact modes: the law's force while slipping, 0 off contact, NaN while
    sticking (the force is the constraint's, which the samples do not hold); None for a law
    without an array form (:meth:`~frictionstage.friction_base.FrictionLaw.force_samples`).
    ``fz``: the normal forces of the samples, when the caller has them."""
    law = model.law(params)
    lay = model.layout(params)
    n = lay.n_actuators
    states = None
    if lay.law_states:
        states = y[:, lay.law : lay.law + lay.law_states * n].reshape(-1, n, lay.law_states)
    if fz is None:
        fz = normal_forces(y, mode, params, model)
    force = law.force_samples(contact_slips(y, params, model), fz, states)
    if force is None:
        return None
    force = np.where((mode == 1)[..., None], force, 0.0)
    return np.where((mode == 2)[..., None], np.nan, force)


def _full_states(ds: xr.Dataset, lay: StateLayout) -> np.ndarray:
    full = np.zeros((ds.sizes["time"], lay.n_total))
    full[:, lay.physical_indices()] = ds["states"].values
    return full


def contact_slip(ds: xr.Dataset) -> xr.DataArray:
    """The slip ``dv = v_tip - v_stage`` at each contact [m/s], on (time, actuator, xy),
    from the sampled states (the model's kinematics and tripod)."""
    import xarray as xr

    pb = problem_of(ds)
    params, model = pb.parameters, pb.model
    lay = model.layout(params)
    assert len(ds["state"].values) == len(lay.physical_indices())
    return xr.DataArray(
        contact_slips(_full_states(ds, lay), params, model),
        dims=("time", "actuator", "xy"),
        coords={"time": ds.time, "actuator": ds.actuator, "xy": ["x", "y"]},
        attrs={"units": "m/s", "long_name": "slip at the contact, tip minus stage"},
    )


def tangential_forces(ds: xr.Dataset) -> xr.DataArray:
    """The friction force on the stage at each contact [N], on (time, actuator, xy), from
    the sampled states through the friction law (zero off contact; NaN while a contact
    sticks, where the force is the constraint's); any law (one contact at a time for a law
    without an array form)."""
    import xarray as xr

    pb = problem_of(ds)
    params, model = pb.parameters, pb.model
    law = model.law(params)
    lay = model.layout(params)
    n = lay.n_actuators
    full = _full_states(ds, lay)
    mode = ds["contact"].values
    out = friction_forces(full, mode, params, model)
    if out is None:
        slip = contact_slips(full, params, model)
        fz = normal_forces(full, mode, params, model)
        states = None
        if lay.law_states:
            states = full[:, lay.law : lay.law + lay.law_states * n].reshape(-1, n, lay.law_states)
        out = np.zeros_like(slip)
        for k in range(slip.shape[0]):
            for j in range(n):
                if mode[k, j] == 1:
                    z = None if states is None else states[k, j]
                    out[k, j] = law.force(slip[k, j], fz[k, j], z)[0]
                elif mode[k, j] == 2:
                    out[k, j] = np.nan
    return xr.DataArray(
        out,
        dims=("time", "actuator", "xy"),
        coords={"time": ds.time, "actuator": ds.actuator, "xy": ["x", "y"]},
        attrs={"units": "N", "long_name": "friction force on the stage"},
    )


def problem_of(ds: xr.Dataset) -> Problem:
    """The :class:`Problem` a result was computed from."""
    return Problem.from_toml_string(ds.attrs["problem"])


def to_netcdf(ds: xr.Dataset, path: str | Path) -> None:
    """Write a result to NetCDF (any result of the package writes as it is)."""
    ds.to_netcdf(path, engine="h5netcdf")


def to_mat(ds: xr.Dataset, path: str | Path) -> None:
    """Write a trajectory as a MATLAB ``.mat`` file, for users coming from ``s77.m``.

    Variables: ``t`` (column), ``x`` (one row per sample, the ``d77.m`` states in its
    order, then the model options' own), ``state_names``, the per-sample variables by name
    (``x_m`` ... as columns, ``contact_force_N`` and the other per-actuator ones as one row
    per sample and a column per actuator), ``contact``, the events, ``event_kind_legend``
    (what each ``event_kind`` code means), ``units`` (a struct: each column's unit),
    ``parameters`` (a struct: the stage parameters in SI units) and ``problem_toml`` (the
    whole problem, as ``problem.toml`` holds it).
    """
    from scipy.io import savemat

    out: dict[str, Any] = {
        "t": ds["time"].values[:, None],
        "x": ds["states"].values,
        "state_names": np.array([str(v) for v in ds["state"].values]),
        "contact": ds["contact"].values.astype(np.int8),
        "event_time": ds["event_time"].values[:, None],
        "event_actuator": ds["event_actuator"].values[:, None],
        "event_kind": ds["event_kind"].values[:, None],
    }
    units: dict[str, str] = {"t": "s"}
    for name, var in ds.data_vars.items():
        if var.dims == ("time",):
            out[name] = var.values[:, None]
            units[name] = str(var.attrs.get("units", ""))
        elif var.dims[:1] == ("time",) and name not in ("states", "contact"):
            out[name] = var.values  # one row per sample; actuators (and xy, elements) after
            units[name] = str(var.attrs.get("units", ""))
    out["units"] = units
    out["event_kind_legend"] = np.array([f"{int(k)}: {k.name.lower()}" for k in EventKind])
    if "problem" in ds.attrs:
        problem = problem_of(ds)
        out["parameters"] = {
            k: (np.asarray(v, dtype=float) if isinstance(v, (list, tuple)) else v)
            for k, v in problem.parameters.to_dict().items()
            if v is not None
        }
        out["problem_toml"] = ds.attrs["problem"]
    savemat(str(path), out, do_compression=True)
