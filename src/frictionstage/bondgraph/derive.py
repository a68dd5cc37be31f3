"""Symbolic derivation of the state equations of a causal bond graph.

Each node writes, through a :class:`_Context`, the bond variables its causality makes it
decide (an effort or a flow per bond) and the rates of its states.  The result is a set of
assignments ``variable = expression``; ordered by their dependencies they give the state
equations.  A cycle of dependencies is an algebraic loop: a linear one is solved with
sympy; one through a single nonlinear resistor whose law has a closed-form resolvent (the
Coulomb law) is solved with it; anything else is an :class:`AlgebraicLoopError` naming
the elements.

The power into every node is ``+-e f`` at its end of each bond, so the energy balance is
built in: the junction structure's power is identically zero (:attr:`DerivedModel.
structure_power`), and ``dE/dt`` equals the sum of the source and resistor powers.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import sympy as sp
from sympy.utilities.iterables import strongly_connected_components

from frictionstage.bondgraph.causality import (
    Causality,
    CausalityError,
    _what,
    assign_causality,
)
from frictionstage.bondgraph.graph import BondGraph, Terminal, load_graph
from frictionstage.bondgraph.symbols import GraphError
from frictionstage.params import StageParameters

__all__ = ["AlgebraicLoopError", "DerivedModel", "derive"]

_INPUT_NAME = re.compile(r"^e_(\d+)_(\d+)$")


class AlgebraicLoopError(CausalityError):
    """An algebraic loop the derivation cannot solve; :attr:`elements` names its members."""


@dataclass
class DerivedModel:
    """The state equations of a bond graph, symbolic, plus everything to compile them.

    Attributes
    ----------
    name, title : str
    graph : BondGraph
    causality : Causality
    state_names : tuple of str
        Ordered states (for the thesis stage exactly the 36 of ``d77.m``; extra states after).
    states : tuple of sympy.Symbol
    rates : tuple of sympy.Expr
        ``d state / dt``, in states, parameters, inputs, switches and ``t`` only.
    state_info : dict
        Per state name: its :class:`~frictionstage.bondgraph.elements.StateInfo`.
    parameter_names : tuple of str
        Names of the ``par`` vector, in order; values from :meth:`parameter_values`.
    parameter_fields : tuple of str
        Where each comes from: a StageParameters field, ``jacobian[i, k]`` ... or ``value``.
    input_names : tuple of str
        Element voltages ``e_<i>_<j>`` (element ``i`` of actuator ``j``).
    input_index : tuple of (int, int)
        Where each input sits in the core's ``e`` array: ``e[j - 1, i - 1]``.
    switch_names : tuple of str
        ``mode[k]`` of the core switches ``switch_names[k]`` (nonzero: bonds carry power).
    guards : tuple of sympy.Expr or None
        Per switch: on while ``guard >= 0`` (the tip height minus the gap).
    energy : sympy.Expr
        Stored energy [J] (kinetic, springs, contact compliances; mode-independent).
    quadrature_names : tuple of str
    quadrature_rates : tuple of sympy.Expr
        Power per group [W]: delivered (input work) or absorbed (dissipation, the thesis's
        lever-arm mismatch), as ``quadrature_senses`` says; the balance is
        ``dE/dt = sum(delivered) - sum(absorbed)``.
    quadrature_senses : tuple of str
    element_power : dict
        Power into each element [W] (sources negative when delivering).
    structure_power : sympy.Expr
        Power into the junction structure (0, 1, TF, MTF, GY) in the bond variables the other
        elements decide, expanded: identically zero (power continuity by construction).
    assignments : list of (sympy.Symbol, sympy.Expr)
        The intermediate variables in causal order (bond variables, junction commons),
        each in terms of earlier ones, states, parameters and inputs.
    rates_aux, quadrature_rates_aux : tuple of sympy.Expr
        The rates and quadrature powers in terms of those intermediate variables.
    equation_numbers : dict
        Thesis equation numbers of states and labelled variables.
    aux_roles : dict
        Intermediate variables an element defined, with what they are (``slip speed`` ...).
    solved_loops : list of tuple of str
        The elements of each algebraic loop that was solved in closed form.
    labelled : frozenset of sympy.Symbol
        Variables the description names (bond labels, junction ``common`` names).
    """

    name: str
    title: str
    graph: BondGraph
    causality: Causality
    state_names: tuple[str, ...]
    states: tuple[sp.Symbol, ...]
    rates: tuple[sp.Expr, ...]
    state_info: dict
    parameter_names: tuple[str, ...]
    parameter_fields: tuple[str, ...]
    parameter_symbols: tuple[sp.Symbol, ...]
    input_names: tuple[str, ...]
    input_symbols: tuple[sp.Symbol, ...]
    input_index: tuple[tuple[int, int] | None, ...]
    switch_names: tuple[str, ...]
    switch_symbols: tuple[sp.Symbol, ...]
    guards: tuple[sp.Expr | None, ...]
    energy: sp.Expr
    quadrature_names: tuple[str, ...]
    quadrature_rates: tuple[sp.Expr, ...]
    quadrature_senses: tuple[str, ...]
    element_power: dict
    structure_power: sp.Expr
    assignments: list
    rates_aux: tuple[sp.Expr, ...]
    quadrature_rates_aux: tuple[sp.Expr, ...]
    equation_numbers: dict
    aux_roles: dict = field(default_factory=dict)
    solved_loops: list = field(default_factory=list)
    labelled: frozenset = frozenset()

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_quadratures(self) -> int:
        return len(self.quadrature_names)

    def parameter_values(
        self, params: StageParameters | None = None, **overrides: float
    ) -> np.ndarray:
        """The ``par`` vector for a stage (default the thesis preset), with overrides by name."""
        return self.graph.parameter_values(params, **overrides)

    def in_mode(self, expr: sp.Expr, mode: Sequence[int]) -> sp.Expr:
        """``expr`` with the switches set: ``mode[k]`` nonzero switches ``switch_names[k]`` on."""
        sub = {s: sp.Integer(1 if m else 0) for s, m in zip(self.switch_symbols, mode, strict=True)}
        return _idempotent(sp.sympify(expr).xreplace(sub), ())

    def state_index(self, name: str) -> int:
        return self.state_names.index(name)

    def balance_rate(self) -> sp.Expr:
        """``dE/dt - (delivered - absorbed)``: zero when the quadrature groups cover every
        source and resistor (and they do for the shipped graphs)."""
        de = sum(sp.diff(self.energy, x) * r for x, r in zip(self.states, self.rates, strict=True))
        net = 0
        for rate, sense in zip(self.quadrature_rates, self.quadrature_senses, strict=True):
            net += rate if sense == "delivered" else -rate
        return de - net


# ====================================================================================== context
class _Context:
    """What a node sees while it writes its equations (its ends of its bonds)."""

    def __init__(self, d: _Derivation, name: str) -> None:
        self.d = d
        self.name = name
        self.terms: list[Terminal] = d.g.terminals[name]

    def port(self, p: str) -> Terminal:
        for t in self.terms:
            if t.port == p:
                return t
        raise GraphError(f"{self.name!r}: no port {p!r}")

    def into(self, term: Terminal) -> bool:
        return term.end == "head"

    def writes_e(self, term: Terminal) -> bool:
        return self.d.caus.writes_effort(term)

    def e(self, term: Terminal) -> sp.Expr:
        return self.d.effort_at(term)

    def f(self, term: Terminal) -> sp.Expr:
        return self.d.flow_at(term)

    def set_e(self, term: Terminal, expr: sp.Expr) -> None:
        if not self.writes_e(term):
            raise GraphError(f"{self.name!r} tried to write an effort it does not decide")
        self.d.assign(self.d.e_sym[term.bond], expr, self.name)

    def set_f(self, term: Terminal, expr: sp.Expr) -> None:
        if self.writes_e(term):
            raise GraphError(f"{self.name!r} tried to write a flow it does not decide")
        self.d.assign(self.d.f_sym[term.bond], expr, self.name)

    def rate(self, state: sp.Symbol, expr: sp.Expr) -> None:
        self.d.rates[state] = sp.sympify(expr)

    def define(self, name: str, expr: sp.Expr, role: str = "", common: bool = False) -> sp.Symbol:
        sym = self.d.common[self.name] if common else self.d.new_aux(name + self.d.suffix)
        self.d.assign(sym, expr, self.name)
        self.d.aux_roles[sym] = role
        return sym

    def resolve(self, expr: sp.Expr) -> sp.Expr:
        """``expr`` with this node's signal names replaced by the variables they read."""
        el = self.d.g.nodes[self.name]
        if not el.signals:
            return sp.sympify(expr)
        sub = {dummy: self.d.signal(ref) for dummy, ref in el.signals.values()}
        return sp.sympify(expr).xreplace(sub)


class _Derivation:
    def __init__(self, graph: BondGraph, caus: Causality) -> None:
        self.g = graph
        self.caus = caus
        self.assigned: dict[sp.Symbol, sp.Expr] = {}
        self.owner: dict[sp.Symbol, str] = {}
        self.rates: dict[sp.Symbol, sp.Expr] = {}
        self.aux_roles: dict[sp.Symbol, str] = {}
        self.names: set[str] = set(graph.ns.symbols)
        # while a switched loop is solved case by case: the case's name suffix and switches
        self.suffix = ""
        self.case_sub: dict[sp.Symbol, sp.Expr] = {}
        self.switch_of: list[sp.Symbol | None] = []
        self.e_sym: list[sp.Symbol] = []
        self.f_sym: list[sp.Symbol] = []
        self.labelled: set[sp.Symbol] = set()
        for b in graph.bonds:
            self.e_sym.append(self.new_aux(b.effort_label or f"e{b.number}"))
            self.f_sym.append(self.new_aux(b.flow_label or f"f{b.number}"))
            self.switch_of.append(graph.ns.symbols[b.switch] if b.switch else None)
            if b.effort_label:
                self.labelled.add(self.e_sym[-1])
            if b.flow_label:
                self.labelled.add(self.f_sym[-1])
        self.common: dict[str, sp.Symbol] = {}
        for name, el in graph.nodes.items():
            if el.kind in ("0", "1"):
                default = f"e_{name}" if el.kind == "0" else f"f_{name}"
                self.common[name] = self.new_aux(getattr(el, "common_name", None) or default)
                if getattr(el, "common_name", None):
                    self.labelled.add(self.common[name])

    def new_aux(self, name: str) -> sp.Symbol:
        clean = re.sub(r"\W", "_", name)
        if clean in self.names:
            raise GraphError(f"{self.g.name}: the variable name {clean!r} is used twice")
        self.names.add(clean)
        return sp.Symbol(clean, real=True)

    def assign(self, sym: sp.Symbol, expr: sp.Expr, owner: str) -> None:
        if sym in self.assigned:
            raise GraphError(f"{owner!r}: {sym} is decided twice (by {self.owner[sym]!r} too)")
        self.assigned[sym] = sp.sympify(expr)
        self.owner[sym] = owner

    def effort_at(self, term: Terminal) -> sp.Expr:
        raw = self.e_sym[term.bond]
        if self.caus.writes_effort(term):
            return raw
        s = self.switch_of[term.bond]
        return raw if s is None else s * raw

    def flow_at(self, term: Terminal) -> sp.Expr:
        raw = self.f_sym[term.bond]
        if not self.caus.writes_effort(term):
            return raw
        s = self.switch_of[term.bond]
        return raw if s is None else s * raw

    def signal(self, ref: str) -> sp.Expr:
        what, target = ref[0], ref[2:]
        name, _, port = target.partition(".")
        el = self.g.nodes[name]
        if el.ports() is None:
            return self.common[name]
        terms = self.g.terminals[name]
        term = next(t for t in terms if t.port == (port or terms[0].port))
        return self.effort_at(term) if what == "e" else self.flow_at(term)

    def power_into(self, name: str) -> sp.Expr:
        total = sp.Integer(0)
        for t in self.g.terminals[name]:
            p = self.effort_at(t) * self.flow_at(t)
            total += p if t.end == "head" else -p
        return total


# ====================================================================================== derive
def derive(graph: BondGraph | str, *, algebraic_loops: str = "solve") -> DerivedModel:
    """Assign causality and derive the state equations of a bond graph.

    Parameters
    ----------
    graph : BondGraph or str
        A graph, or anything :func:`~frictionstage.bondgraph.graph.load_graph` reads (a
        built-in name such as ``"stage"`` or a TOML path).
    algebraic_loops : {"solve", "error"}
        Solve algebraic loops (linear ones, or through one Coulomb resistor) or refuse them.

    Raises
    ------
    CausalConflictError, DerivativeCausalityError, AlgebraicLoopError
        With the elements involved.
    """
    if algebraic_loops not in ("solve", "error"):
        raise GraphError("algebraic_loops must be 'solve' or 'error'")
    if not isinstance(graph, BondGraph):
        graph = load_graph(graph)
    caus = assign_causality(graph)
    d = _Derivation(graph, caus)
    for name, el in graph.nodes.items():
        el.constitute(_Context(d, name))
    for k, b in enumerate(graph.bonds):
        for sym in (d.e_sym[k], d.f_sym[k]):
            if sym not in d.assigned:
                raise GraphError(f"bond {b.number} ({b.tail} -> {b.head}): {sym} is not decided")
    original = dict(d.assigned)
    ordered, loops = _order(d, algebraic_loops)
    switches = tuple(s.symbol for s in graph.switches)
    full: dict[sp.Symbol, sp.Expr] = {}
    for sym, expr in ordered:
        full[sym] = _idempotent(expr.xreplace(full), switches)

    def subst(expr: sp.Expr) -> sp.Expr:
        return _idempotent(sp.sympify(expr).xreplace(full), switches)

    state_infos = [s for el in graph.nodes.values() for s in el.states]
    by_name = {s.name: s for s in state_infos}
    names = list(graph.state_order) + [
        s.name for s in state_infos if s.name not in graph.state_order
    ]
    states = tuple(by_name[n].symbol for n in names)
    rates_aux = tuple(d.rates[x] for x in states)
    rates = tuple(subst(r) for r in rates_aux)

    energy = sp.Integer(0)
    element_power: dict[str, sp.Expr] = {}
    structure = sp.Integer(0)
    for name, el in graph.nodes.items():
        if el.role == "storage":
            energy += el.energy()
        p = d.power_into(name)
        if el.structure:
            structure += p
        else:
            element_power[name] = p
    q_names, q_rates_aux, q_senses = [], [], []
    for qname, tags, sense in graph.quadratures:
        total = sp.Integer(0)
        for name, el in graph.nodes.items():
            if el.tag in tags and name in element_power:
                total += element_power[name] if sense == "absorbed" else -element_power[name]
        q_names.append(qname)
        q_rates_aux.append(total)
        q_senses.append(sense)
    inputs = tuple(graph.ns.of_kind("input"))
    index = []
    for s in inputs:
        m = _INPUT_NAME.match(s.name)
        index.append((int(m.group(2)) - 1, int(m.group(1)) - 1) if m else None)
    params = graph.parameters
    return DerivedModel(
        name=graph.name,
        title=graph.title,
        graph=graph,
        causality=caus,
        state_names=tuple(names),
        states=states,
        rates=rates,
        state_info=by_name,
        parameter_names=tuple(p.name for p in params),
        parameter_fields=tuple(p.field for p in params),
        parameter_symbols=tuple(p.symbol for p in params),
        input_names=tuple(s.name for s in inputs),
        input_symbols=inputs,
        input_index=tuple(index),
        switch_names=tuple(s.name for s in graph.switches),
        switch_symbols=switches,
        guards=tuple(s.guard for s in graph.switches),
        energy=energy,
        quadrature_names=tuple(q_names),
        quadrature_rates=tuple(subst(q) for q in q_rates_aux),
        quadrature_senses=tuple(q_senses),
        element_power={k: subst(v) for k, v in element_power.items()},
        structure_power=_structure_power(d, original, structure),
        assignments=ordered,
        rates_aux=rates_aux,
        quadrature_rates_aux=tuple(q_rates_aux),
        equation_numbers=dict(graph.equation_numbers),
        aux_roles=dict(d.aux_roles),
        solved_loops=loops,
        labelled=frozenset(d.labelled),
    )


def _structure_power(d: _Derivation, original: dict, power: sp.Expr) -> sp.Expr:
    """The junction structure's power in the bond variables its neighbours decide.

    Only the structure's own equations (junction sums, transformer maps), as the nodes
    wrote them, are substituted, so the result is zero as a polynomial identity: power
    continuity by construction.  (The structure alone has no algebraic loop: a loop needs
    a resistor.)
    """
    eqs = {s: e for s, e in original.items() if d.g.nodes[d.owner[s]].structure}
    syms = list(eqs)
    symset = set(syms)
    edges = [(s, dep) for s in syms for dep in eqs[s].free_symbols & symset]
    own: dict = {}
    for comp in strongly_connected_components((syms, edges)):
        for sym in comp:
            own[sym] = eqs[sym].xreplace(own)
    return sp.expand(power.xreplace(own))


def _idempotent(expr: sp.Expr, switches) -> sp.Expr:
    """``s**n -> s`` for the 0/1 switch variables."""
    sw = set(switches)
    if not sw:
        return expr
    return expr.replace(
        lambda e: e.is_Pow and e.base in sw and e.exp.is_Integer and e.exp > 0,
        lambda e: e.base,
    )


# ====================================================================================== ordering
def _order(d: _Derivation, policy: str) -> tuple[list, list]:
    """Assignments in dependency order, with algebraic loops solved."""
    loops: list = []
    ordered = _order_eqs(d, dict(d.assigned), policy, loops)
    switches = tuple(sw.symbol for sw in d.g.switches)
    return [(sym, _idempotent(expr, switches)) for sym, expr in ordered], loops


def _order_eqs(d: _Derivation, eqs: dict, policy: str, loops: list) -> list:
    syms = list(eqs)
    symset = set(syms)
    edges = [(s, dep) for s in syms for dep in eqs[s].free_symbols & symset]
    ordered: list[tuple[sp.Symbol, sp.Expr]] = []
    for comp in strongly_connected_components((syms, edges)):
        if len(comp) == 1 and comp[0] not in eqs[comp[0]].free_symbols:
            ordered.append((comp[0], eqs[comp[0]]))
            continue
        members = tuple(dict.fromkeys(d.owner[s] for s in comp))
        if policy == "error":
            raise AlgebraicLoopError(
                f"algebraic loop through {_describe(d, members)}; it would need an implicit "
                f"solution (derive with algebraic_loops='solve', or add an I or C to break it)",
                members,
            )
        loops.append(members)
        switches = sorted(
            {x for s in comp for x in eqs[s].free_symbols if d.g.ns.kind_of(x) == "switch"},
            key=lambda x: x.name,
        )
        if not switches:
            ordered.extend(_solve_loop(d, comp, members, eqs))
            continue
        # A switched bond in the loop: solve it for each position of its switches (an open
        # switch may break the loop or change it), and select by the mode.
        cases = []
        suffix, case_sub = d.suffix, d.case_sub
        for values in itertools.product((1, 0), repeat=len(switches)):
            sub = {sw: sp.Integer(v) for sw, v in zip(switches, values, strict=True)}
            ceqs = {s: _idempotent(eqs[s].xreplace(sub), switches) for s in comp}
            d.suffix = suffix + "_" + "".join(str(v) for v in values)
            d.case_sub = {**case_sub, **sub}
            inner: list = []
            full: dict = {}
            for sym, expr in _order_eqs(d, ceqs, policy, inner):
                full[sym] = expr.xreplace(full)
            cond = sp.And(*[sp.Eq(sw, v) for sw, v in sub.items()])
            cases.append((cond, full))
        d.suffix, d.case_sub = suffix, case_sub
        for sym in comp:
            if any(sym not in full for _, full in cases):
                continue  # a resistor's internal variable, replaced by its resolvent
            pieces = [(full[sym], cond) for cond, full in cases[:-1]]
            pieces.append((cases[-1][1][sym], True))
            ordered.append((sym, sp.Piecewise(*pieces)))
    return ordered


def _describe(d: _Derivation, members) -> str:
    return ", ".join(_what(d.g, m) for m in members)


def _solve_loop(d: _Derivation, comp: list[sp.Symbol], members: tuple[str, ...], eqs: dict) -> list:
    """Solve one algebraic loop; returns ordered ``(symbol, expression)`` pairs."""
    nonlinear = [
        m
        for m in members
        if d.g.nodes[m].role == "resistor" and not getattr(d.g.nodes[m], "linear", True)
    ]
    if not nonlinear:
        sol = _linear_solve(d, comp, comp, members, eqs)
        return [(s, sol[s]) for s in comp]
    resolvable = [m for m in nonlinear if getattr(d.g.nodes[m], "coulomb", False)]
    if len(nonlinear) > 1 or not resolvable:
        raise AlgebraicLoopError(
            f"algebraic loop through {_describe(d, members)} with the nonlinear resistor(s) "
            f"{nonlinear}: no closed-form solution (use law = 'coulomb', or add an I or C to "
            f"break the loop)",
            members,
        )
    r_name = resolvable[0]
    r_el = d.g.nodes[r_name]
    r_terms = d.g.terminals[r_name]
    tear = [d.e_sym[t.bond] for t in r_terms]
    internal = [s for s in comp if d.owner[s] == r_name and s not in tear]
    unknowns = [s for s in comp if s not in tear and s not in internal]
    sol = _linear_solve(d, comp, unknowns, members, eqs)
    ctx = _Context(d, r_name)
    # the resistor's flows as a + B e: B must be -beta * identity (isotropic)
    flows = []
    switches = tuple(sw.symbol for sw in d.g.switches)
    for t in r_terms:
        sign = 1 if t.end == "head" else -1
        flow = sp.sympify(sign * d.flow_at(t)).xreplace(d.case_sub).xreplace(sol)
        flows.append(_idempotent(flow, switches))
    B = sp.Matrix([[sp.diff(f, e) for e in tear] for f in flows])
    a = [f.xreplace({e: 0 for e in tear}) for f in flows]
    beta = sp.simplify(-B[0, 0])
    off = [
        sp.simplify(B[i, k] + (beta if i == k else 0))
        for i in range(len(tear))
        for k in range(len(tear))
    ]
    rest = [sp.simplify(sum(sp.diff(f, e) * e for e in tear) + 0) for f in flows]
    if any(o != 0 for o in off) or any(
        sp.simplify(fl - ai - ri) != 0 for fl, ai, ri in zip(flows, a, rest, strict=True)
    ):
        raise AlgebraicLoopError(
            f"algebraic loop through {_describe(d, members)}: the flows of {r_name!r} are not "
            f"'a - beta * effort' with a scalar beta (an anisotropic or nonlinear loop)",
            members,
        )
    out = []
    a_syms = {}
    for t, ai in zip(r_terms, a, strict=True):
        sym = d.new_aux(f"{r_name}_a_{t.port or 'f'}{d.suffix}")
        d.owner[sym] = r_name
        d.aux_roles[sym] = "loop drive"
        out.append((sym, ai))
        a_syms[t.port] = sym
    beta_sym = d.new_aux(f"{r_name}_beta{d.suffix}")
    d.owner[beta_sym] = r_name
    d.aux_roles[beta_sym] = "loop compliance"
    out.append((beta_sym, beta))
    before = dict(d.assigned)
    _, efforts = r_el.resolvent(ctx, a_syms, beta_sym)
    for sym in d.assigned:
        if sym not in before:  # the resolvent's own intermediate variables
            out.append((sym, d.assigned[sym].xreplace(d.case_sub)))
    for t, e in zip(r_terms, tear, strict=True):
        out.append((e, efforts[t.port].xreplace(d.case_sub)))
    for s in unknowns:
        out.append((s, sp.sympify(sol[s]).xreplace({})))
    return out


def _linear_solve(d: _Derivation, comp, unknowns, members, eqs: dict) -> dict:
    """Solve the loop equations ``s = expr(s, ...)`` for ``unknowns`` (linear in them)."""
    lin = [s - eqs[s] for s in comp if s in unknowns]
    try:
        A, b = sp.linear_eq_to_matrix(lin, unknowns)
    except (sp.PolynomialError, ValueError):
        A = None
    if A is None or any(A.has(u) for u in unknowns):
        raise AlgebraicLoopError(
            f"algebraic loop through {_describe(d, members)} is nonlinear in its variables; "
            f"no closed-form solution",
            members,
        )
    det = sp.simplify(A.det())
    switches = [s for s in det.free_symbols if d.g.ns.kind_of(s) == "switch"]
    for values in itertools.product((0, 1), repeat=len(switches)):
        if sp.simplify(det.xreplace(dict(zip(switches, values, strict=True)))) == 0:
            raise AlgebraicLoopError(
                f"algebraic loop through {_describe(d, members)} is singular in some contact mode",
                members,
            )
    if det == 0:
        raise AlgebraicLoopError(
            f"algebraic loop through {_describe(d, members)} is singular", members
        )
    x = A.LUsolve(b)
    return {u: sp.cancel(v) for u, v in zip(unknowns, x, strict=True)}
