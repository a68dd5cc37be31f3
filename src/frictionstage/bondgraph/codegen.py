"""Python source of compiled right-hand sides from a derived bond-graph model.

The generated functions use scalars, ``math`` and array indexing only (no allocation, no
sympy at run time), so ``numba.njit`` compiles them.  Statements follow the causal order of
the derivation: each bond variable is computed once, where its causality says, and
conditionals (the friction direction's 0/0, stick or slip) are Python conditional
expressions that evaluate only the branch taken.

Interface of the right-hand side (what the compiled core calls)::

    def <name>(t, y, mode, e, par, out):
        t     time [s]
        y     states, in ``derived.state_names`` order (quadratures after them are not read)
        mode  int64 array, one per switch (``derived.switch_names``); nonzero: in contact
        e     (n_actuators, 3) float array of element voltages at t: input ``e_<i>_<j>`` is
              ``e[j - 1, i - 1]``
        par   float64 array in ``derived.parameter_names`` order
        out   receives the state derivatives, then the quadrature rates
              (``derived.quadrature_names``), length ``n_states + n_quadratures``
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from frictionstage.bondgraph.derive import DerivedModel
from frictionstage.bondgraph.symbols import GraphError

__all__ = [
    "CompiledModel",
    "compile_model",
    "generate_energy_source",
    "generate_guard_source",
    "generate_rhs_source",
]


class _Printer(PythonCodePrinter):
    """Python printer with our identifiers for symbols and plain ``math`` calls."""

    def __init__(self, names: dict[sp.Symbol, str]) -> None:
        super().__init__({"fully_qualified_modules": True, "inline": True})
        self.names = names

    def _print_Symbol(self, expr):  # noqa: N802 - sympy's naming
        try:
            return self.names[expr]
        except KeyError:
            raise GraphError(f"code generation: no value for symbol {expr}") from None

    _print_Dummy = _print_Symbol

    def _print_Piecewise(self, expr):  # noqa: N802
        # (a if c1 else (b if c2 else c)): only the branch taken is evaluated
        parts = []
        for value, cond in expr.args:
            parts.append((self._print(value), cond))
        text = parts[-1][0]
        if parts[-1][1] != sp.true:
            text = "math.nan"
            parts_iter = parts
        else:
            parts_iter = parts[:-1]
        for value, cond in reversed(parts_iter):
            text = f"(({value}) if ({self._print(cond)}) else ({text}))"
        return text

    def _print_Float(self, expr):  # noqa: N802
        return repr(float(expr))


def _ident(prefix: str, name: str) -> str:
    return prefix + re.sub(r"\W", "_", name)


def _base_names(derived: DerivedModel) -> dict[sp.Symbol, str]:
    names: dict[sp.Symbol, str] = {sp.Symbol("t", real=True): "t"}
    names[derived.graph.ns.symbols["t"]] = "t"
    for s in derived.states:
        names[s] = _ident("x_", s.name)
    for s in derived.parameter_symbols:
        names[s] = _ident("p_", s.name)
    for s in derived.input_symbols:
        names[s] = _ident("u_", s.name)
    for s in derived.switch_symbols:
        names[s] = _ident("sw_", s.name)
    return names


def _prepare(derived: DerivedModel, outputs: list[sp.Expr]):
    """Inline aliases, keep the assignments the outputs need, in causal order."""
    alias: dict[sp.Symbol, sp.Expr] = {}
    kept: list[tuple[sp.Symbol, sp.Expr]] = []
    for sym, expr in derived.assignments:
        expr = expr.xreplace(alias)
        if expr.is_Atom or (
            expr.is_Mul and len(expr.args) == 2 and expr.args[0] == -1 and expr.args[1].is_Atom
        ):
            alias[sym] = expr
        else:
            kept.append((sym, expr))
    outputs = [sp.sympify(o).xreplace(alias) for o in outputs]
    aux = {s for s, _ in kept}
    needed: set[sp.Symbol] = set()
    for o in outputs:
        needed |= o.free_symbols & aux
    for sym, expr in reversed(kept):
        if sym in needed:
            needed |= expr.free_symbols & aux
    kept = [(s, e) for s, e in kept if s in needed]
    used: set[sp.Symbol] = set()
    for o in outputs:
        used |= o.free_symbols
    for _, e in kept:
        used |= e.free_symbols
    return kept, outputs, used


def _header(derived: DerivedModel, names, used, *, states=True, inputs=True, switches=True):
    lines = []
    for k, s in enumerate(derived.parameter_symbols):
        if s in used:
            lines.append(f"    {names[s]} = par[{k}]")
    if states:
        for k, s in enumerate(derived.states):
            if s in used:
                lines.append(f"    {names[s]} = y[{k}]")
    if inputs:
        for s, idx in zip(derived.input_symbols, derived.input_index, strict=True):
            if s in used:
                if idx is None:
                    raise GraphError(
                        f"code generation: input {s.name!r} is not named e_<i>_<j>, so it has "
                        f"no place in the core's e array"
                    )
                lines.append(f"    {names[s]} = e[{idx[0]}, {idx[1]}]")
    if switches:
        for k, s in enumerate(derived.switch_symbols):
            if s in used:
                lines.append(f"    {names[s]} = 1.0 if mode[{k}] != 0 else 0.0")
    return lines


def generate_rhs_source(derived: DerivedModel, name: str = "rhs") -> str:
    """Source of ``def <name>(t, y, mode, e, par, out)``: state derivatives, then quadratures.

    Parameters
    ----------
    derived : DerivedModel
        From :func:`~frictionstage.bondgraph.derive.derive`.
    name : str
        The function's name (a Python identifier).

    Returns
    -------
    str
        Module source (``import math`` and the function); see the module docstring for the
        calling convention.
    """
    if not name.isidentifier():
        raise GraphError(f"code generation: {name!r} is not a valid function name")
    outputs = list(derived.rates_aux) + list(derived.quadrature_rates_aux)
    kept, outputs, used = _prepare(derived, outputs)
    names = _base_names(derived)
    for sym, _ in kept:
        names[sym] = _ident("b_", sym.name)
    pr = _Printer(names)
    doc = (
        f'    """Right-hand side of the bond graph {derived.name!r} (generated by '
        f"frictionstage.bondgraph; do not edit).\n\n"
        f"    out[0:{derived.n_states}]: d/dt of {', '.join(derived.state_names)};\n"
        f"    out[{derived.n_states}:{derived.n_states + derived.n_quadratures}]: "
        f"{', '.join(derived.quadrature_names)} [W].\n"
        f'    """'
    )
    lines = ["import math", "", "", f"def {name}(t, y, mode, e, par, out):", doc]
    lines += _header(derived, names, used)
    for sym, expr in kept:
        lines.append(f"    {names[sym]} = {pr.doprint(expr)}")
    for k, expr in enumerate(outputs):
        lines.append(f"    out[{k}] = {pr.doprint(expr)}")
    return "\n".join(lines) + "\n"


def generate_guard_source(derived: DerivedModel, name: str = "guards") -> str:
    """Source of ``def <name>(t, y, par, out)``: ``out[k]`` = guard of switch ``k``
    (in contact while ``>= 0``)."""
    outputs = [g if g is not None else sp.Integer(1) for g in derived.guards]
    names = _base_names(derived)
    used: set[sp.Symbol] = set()
    for o in outputs:
        used |= o.free_symbols
    pr = _Printer(names)
    lines = [
        "import math",
        "",
        "",
        f"def {name}(t, y, par, out):",
        f'    """Contact guards of {derived.name!r}: on while >= 0 (generated)."""',
    ]
    lines += _header(derived, names, used, inputs=False, switches=False)
    for k, expr in enumerate(outputs):
        lines.append(f"    out[{k}] = {pr.doprint(expr)}")
    if not outputs:
        lines.append("    return")
    return "\n".join(lines) + "\n"


def generate_energy_source(derived: DerivedModel, name: str = "energy") -> str:
    """Source of ``def <name>(y, par) -> float``: the stored energy [J]."""
    names = _base_names(derived)
    used = derived.energy.free_symbols
    pr = _Printer(names)
    lines = [
        "import math",
        "",
        "",
        f"def {name}(y, par):",
        f'    """Stored energy of {derived.name!r} [J] (generated)."""',
    ]
    lines += _header(derived, names, used, inputs=False, switches=False)
    lines.append(f"    return {pr.doprint(derived.energy)}")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class CompiledModel:
    """The derived model's functions, compiled (or plain Python with ``jit=False``)."""

    derived: DerivedModel
    rhs: Callable
    guards: Callable
    energy: Callable
    source: str


def _exec(source: str, name: str) -> Callable:
    namespace: dict = {"math": math}
    exec(compile(source, f"<bondgraph {name}>", "exec"), namespace)  # noqa: S102
    return namespace[name]


def compile_model(derived: DerivedModel, *, jit: bool = True) -> CompiledModel:
    """Generate, exec and (by default) ``numba.njit`` the model's functions."""
    base = re.sub(r"\W", "_", derived.name)
    rhs_src = generate_rhs_source(derived, f"rhs_{base}")
    guard_src = generate_guard_source(derived, f"guards_{base}")
    energy_src = generate_energy_source(derived, f"energy_{base}")
    fns = [
        _exec(rhs_src, f"rhs_{base}"),
        _exec(guard_src, f"guards_{base}"),
        _exec(energy_src, f"energy_{base}"),
    ]
    if jit:
        from numba import njit

        fns = [njit(f) for f in fns]
    return CompiledModel(derived, fns[0], fns[1], fns[2], rhs_src)
