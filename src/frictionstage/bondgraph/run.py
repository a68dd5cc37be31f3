"""Simulate a derived bond-graph model: SciPy's DOP853 with located contact switches.

A small, independent integrator for models the compiled core does not know yet (such as a
modified stage with extra states).  Each switch's guard (``>= 0``: in contact) is a
terminal event; at an event every switch whose guard is zero to rounding is set from the
guard's slope, so simultaneous contacts (the thesis's three tips touch at the same instant)
switch together, and the integration restarts in the new mode.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from frictionstage.bondgraph.codegen import CompiledModel, compile_model
from frictionstage.bondgraph.derive import DerivedModel, derive
from frictionstage.drive import DriveSignal
from frictionstage.params import StageParameters

__all__ = ["GraphRun", "simulate_graph"]

_BY_NAME: dict[str, CompiledModel] = {}


@dataclass
class GraphRun:
    """Result of :func:`simulate_graph`.

    Attributes
    ----------
    t : ndarray
        Sample times [s].
    y : ndarray, shape (len(t), n_states + n_quadratures)
        States (``names``) and energy quadratures [J] at the samples.
    names : tuple of str
    switches : list of (float, tuple of int)
        Switch times and the switches that changed there.
    mode : ndarray
        The mode at the end.
    n_rhs : int
        Right-hand-side evaluations.
    """

    t: np.ndarray
    y: np.ndarray
    names: tuple[str, ...]
    switches: list = field(default_factory=list)
    mode: np.ndarray | None = None
    n_rhs: int = 0
    model: CompiledModel | None = None
    par: np.ndarray | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.y[:, self.names.index(name)]

    def energy(self) -> np.ndarray:
        """Stored energy at the samples [J]."""
        n = self.model.derived.n_states
        return np.array([self.model.energy(row[:n], self.par) for row in self.y])

    def balance_residual(self) -> np.ndarray:
        """``stored change - (delivered - absorbed)`` since the start [J] (zero if it closes)."""
        d = self.model.derived
        e = self.energy()
        net = np.zeros(len(self.t))
        for k, sense in enumerate(d.quadrature_senses):
            col = self.y[:, d.n_states + k] - self.y[0, d.n_states + k]
            net += col if sense == "delivered" else -col
        return (e - e[0]) - net


def _compiled(model: DerivedModel | CompiledModel | str) -> CompiledModel:
    """Compile once: a derived model keeps its compiled functions, a built-in name its model."""
    if isinstance(model, CompiledModel):
        return model
    if not isinstance(model, DerivedModel):
        key = str(model)
        if key not in _BY_NAME:
            _BY_NAME[key] = compile_model(derive(model))
        return _BY_NAME[key]
    compiled = model.__dict__.get("_compiled")
    if compiled is None:
        compiled = compile_model(model)
        model.__dict__["_compiled"] = compiled
    return compiled


class _SwitchedModel:
    """A compiled model in its current contact mode: the right-hand side (counting its
    evaluations), one terminal event per switch's guard, and the switching at an event.

    ``guard_tol`` is the band around zero within which a guard counts as zero to rounding:
    ``1e-7`` of each guard's size at the zero state.
    """

    def __init__(
        self,
        cm: CompiledModel,
        par: np.ndarray,
        coeffs: Any,
        y: np.ndarray,
        initial_mode: np.ndarray | None,
    ) -> None:
        """Start at the state ``y`` in ``initial_mode`` (default: from the guards at ``y``)."""
        self.cm, self.par, self.coeffs = cm, par, coeffs
        n = cm.derived.n_states + cm.derived.n_quadratures
        self.n_sw = len(cm.derived.switch_names)
        self.g = np.zeros(max(self.n_sw, 1))
        cm.guards(0.0, np.zeros(n), par, self.g)
        self.guard_tol = 1e-7 * np.maximum(np.abs(self.g[: self.n_sw]), 1e-12)
        if initial_mode is None:
            cm.guards(0.0, y, par, self.g)
            self.mode = (self.g[: self.n_sw] >= 0).astype(np.int64)
        else:
            self.mode = np.asarray(initial_mode, dtype=np.int64).copy()
        self.out = np.empty(n)
        self.count = 0

    def rhs(self, t: float, yy: np.ndarray) -> np.ndarray:
        """The state's rate in the current mode."""
        self.count += 1
        self.cm.rhs(t, yy, self.mode, self.coeffs.voltages(t), self.par, self.out)
        return self.out.copy()

    def guard_value(self, yy: np.ndarray, j: int) -> float:
        """Switch ``j``'s guard at the state ``yy`` (``>= 0``: in contact)."""
        self.cm.guards(0.0, yy, self.par, self.g)
        return self.g[j]

    def events(self) -> list[Callable[[float, np.ndarray], float]]:
        """Terminal events for :func:`scipy.integrate.solve_ivp`: each guard leaving the
        current mode's side of zero."""

        def make_event(j):
            def ev(_t, yy):
                return self.guard_value(yy, j)

            ev.terminal = True
            ev.direction = -1.0 if self.mode[j] else 1.0
            return ev

        return [make_event(j) for j in range(self.n_sw)]

    def switch(self, t_stop: float, y: np.ndarray, t_events: list[np.ndarray]) -> tuple[int, ...]:
        """Set every switch whose guard is zero to rounding from the guard's slope (one whose
        event fired flips); returns the switches that changed."""
        slope = self.rhs(t_stop, y)
        changed = []
        for j in range(self.n_sw):
            gj = self.guard_value(y, j)
            h = 1e-9
            ahead, behind = self.guard_value(y + h * slope, j), self.guard_value(y - h * slope, j)
            gdot = (ahead - behind) / (2 * h)
            new = int(gj > 0) if abs(gj) > self.guard_tol[j] else int(gdot > 0)
            if t_events[j].size:
                new = 1 - self.mode[j]
            if new != self.mode[j]:
                changed.append(j)
                self.mode[j] = new
        return tuple(changed)


def _initial_state(d: DerivedModel, initial_state: np.ndarray | None) -> np.ndarray:
    """The states and quadratures at the start: zero, or ``initial_state`` (the states
    only, or with the quadratures)."""
    n = d.n_states + d.n_quadratures
    y = np.zeros(n) if initial_state is None else np.asarray(initial_state, float).copy()
    if y.shape[0] == d.n_states:
        y = np.concatenate([y, np.zeros(d.n_quadratures)])
    return y


def simulate_graph(
    model: DerivedModel | CompiledModel | str,
    params: StageParameters,
    drive: DriveSignal,
    duration: float,
    *,
    rtol: float = 1e-10,
    t_eval: np.ndarray | None = None,
    initial_state: np.ndarray | None = None,
    initial_mode: np.ndarray | None = None,
    max_step: float | None = None,
    **overrides: float,
) -> GraphRun:
    """Integrate a derived model under a drive, locating every contact switch.

    Parameters
    ----------
    model : DerivedModel, CompiledModel or str
        The model (a built-in graph name is derived and compiled once).
    params : StageParameters
    drive : DriveSignal
    duration : float
        Simulated time [s].
    rtol : float
        Relative tolerance; absolute tolerances are ``rtol`` times each state's ``scale``.
    t_eval : ndarray, optional
        Sample times (default: the end only).
    initial_state, initial_mode : ndarray, optional
        Defaults: zero state (as ``s77.m``), mode from the guards at the start.
    max_step : float, optional
        Default: a fiftieth of the drive period.
    **overrides : float
        Parameter values by name (for example ``k_tip=3e5``).
    """
    cm = _compiled(model)
    d = cm.derived
    par = d.parameter_values(params, **overrides)
    coeffs = drive.coefficients(params)
    n = d.n_states + d.n_quadratures
    y = _initial_state(d, initial_state)
    scale = np.array(
        [d.state_info[s].scale or 1.0 for s in d.state_names] + [1e-3] * d.n_quadratures
    )
    atol = rtol * scale
    model_in_mode = _SwitchedModel(cm, par, coeffs, y, initial_mode)
    max_step = max_step or drive.period / 50
    t_eval = np.array([duration]) if t_eval is None else np.asarray(t_eval, float)

    t = 0.0
    ts, ys, switches = [], [], []
    while t < duration:
        sel = t_eval[(t_eval > t) | ((t_eval == t) & (t == 0.0))]
        sol = solve_ivp(
            model_in_mode.rhs,
            (t, duration),
            y,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            max_step=max_step,
            events=model_in_mode.events(),
            dense_output=True,
        )
        if sol.status < 0:
            raise RuntimeError(f"simulate_graph: {sol.message} at t = {sol.t[-1]:.6g} s")
        t_stop = sol.t[-1]
        keep = sel[sel <= t_stop]
        if keep.size:
            ts.append(keep)
            ys.append(sol.sol(keep).T)
        y = sol.y[:, -1].copy()
        if sol.status == 1:
            switches.append((t_stop, model_in_mode.switch(t_stop, y, sol.t_events)))
        t = t_stop
    return GraphRun(
        np.concatenate(ts) if ts else np.empty(0),
        np.concatenate(ys) if ys else np.empty((0, n)),
        d.state_names + d.quadrature_names,
        switches,
        model_in_mode.mode.copy(),
        model_in_mode.count,
        cm,
        par,
    )
