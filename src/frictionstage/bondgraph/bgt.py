"""Exchange the linear parts of a bond graph with BondGraphTools (optional dependency).

BondGraphTools 0.4.6 (``pip install frictionstage[bondgraph]``) models linear, unswitched
bond graphs: 0, 1, R, C, I, Se, Sf, TF, GY with constant (numeric or symbolic) parameters.
It has no modulated transformer, no switched bond, no modulated or multiport nonlinear
resistor and no flow detector, so only the linear parts of the thesis's graphs go across:
:func:`to_bondgraphtools` exports a set of nodes (bonds to nodes outside it are cut), and
:func:`from_bondgraphtools` reads a BondGraphTools model back as a description this layer
derives.  Its states are the energy variables (``p`` of an I, ``q`` of a C), ours for the
thesis are the co-energy ones (``v = p / M``, ``F = q / C``), which the tests account for.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import sympy as sp

from frictionstage.bondgraph.graph import BondGraph, load_graph
from frictionstage.bondgraph.symbols import GraphError

__all__ = ["from_bondgraphtools", "to_bondgraphtools"]

_EXPORTABLE = {"Se", "Sf", "I", "C", "R", "TF", "GY", "0", "1"}


def _bgt():
    try:
        import BondGraphTools as bgt  # noqa: N813
    except ImportError:  # pragma: no cover - the optional extra
        raise GraphError(
            "BondGraphTools is not installed (pip install 'frictionstage[bondgraph]')"
        ) from None
    return bgt


def to_bondgraphtools(
    graph: BondGraph,
    nodes: Iterable[str] | None = None,
    *,
    name: str | None = None,
    values: dict[str, float] | None = None,
) -> Any:
    """A BondGraphTools model of ``nodes`` of ``graph`` (default: all).

    Parameters are the graph's sympy symbols (so the relations stay symbolic), or numbers
    with ``values`` (parameter name -> value; BondGraphTools' file format keeps numbers
    only).  Sources with an input are left as BondGraphTools control variables.  Bonds to
    nodes outside the set are dropped.

    Raises
    ------
    GraphError
        For a node BondGraphTools cannot represent (MTF, a nonlinear or modulated R, a
        Df, a modulated source), a switched bond inside the set, or a missing package.
    """
    bgt = _bgt()
    sub = {graph.ns.symbols[k]: sp.Float(v) for k, v in (values or {}).items()}

    def num(expr):
        if not sub:
            return expr
        value = sp.sympify(expr).xreplace(sub)
        return float(value) if value.is_number else value  # BondGraphTools wants floats

    chosen = list(graph.nodes) if nodes is None else list(nodes)
    model = bgt.new(name=name or graph.name)
    comps = {}
    for n in chosen:
        el = graph.nodes[n]
        if el.kind not in _EXPORTABLE:
            raise GraphError(f"BondGraphTools has no {el.kind} ({n!r}): export the linear parts")
        if el.kind in ("0", "1"):
            comps[n] = bgt.new(el.kind, name=n)
        elif el.kind == "I":
            if el.mass is None:
                raise GraphError(f"I {n!r}: only linear inertias go to BondGraphTools")
            comps[n] = bgt.new("I", name=n, value=num(el.mass))
        elif el.kind == "C":
            if el.compliance is None:
                raise GraphError(f"C {n!r}: only linear compliances go to BondGraphTools")
            comps[n] = bgt.new("C", name=n, value=num(el.compliance))
        elif el.kind == "R":
            if not el.linear or el.signals or not el.parameters_only(el.resistance, graph.ns):
                raise GraphError(f"R {n!r}: only constant linear resistances go to BondGraphTools")
            comps[n] = bgt.new("R", name=n, value=num(el.resistance))
        elif el.kind in ("Se", "Sf"):
            value = el.value
            is_input = graph.ns.kind_of(value) == "input" if isinstance(value, sp.Symbol) else False
            if not is_input and not el.parameters_only(value, graph.ns):
                raise GraphError(
                    f"{el.kind} {n!r}: a modulated source has no BondGraphTools equivalent"
                )
            comps[n] = bgt.new(el.kind, name=n, value=None if is_input else num(value))
        elif el.kind == "TF":
            comps[n] = bgt.new("TF", name=n, value=num(el.modulus[0, 0]))
        elif el.kind == "GY":
            comps[n] = bgt.new("GY", name=n, value=num(el.modulus))
    bgt.add(model, *comps.values())
    for b in graph.bonds:
        if b.tail not in comps or b.head not in comps:
            continue
        if b.switch:
            raise GraphError(f"bond {b.number}: BondGraphTools has no switched bonds")
        bgt.connect(
            _port(graph, comps, b.tail, b.tail_port, tail=True),
            _port(graph, comps, b.head, b.head_port, tail=False),
        )
    return model


def _port(graph, comps, node, port, *, tail):
    el = graph.nodes[node]
    comp = comps[node]
    if el.kind == "1":
        # power into the junction is +e f on a bond that points into it
        return comp.inverting if tail else comp.non_inverting
    if el.kind == "TF":
        # BondGraphTools TF: e_1 = r e_0, f_0 = -r f_1 (port 0 our b side, 1 our a side)
        return (comp, 0) if port in el.ports_b else (comp, 1)
    if el.kind == "GY":
        return (comp, 0) if port == "a" else (comp, 1)
    return comp


def from_bondgraphtools(model: Any, *, name: str | None = None) -> BondGraph:
    """Read a BondGraphTools model (atomic base components only) as a :class:`BondGraph`.

    I and C get their energy variables as states (``p_<name>``, ``q_<name>``), numeric
    parameters become ``[parameters]`` values, symbolic ones keep their names (a value of
    None becomes a parameter named after the component); control variables of sources
    become inputs ``u_<name>``.
    """
    nodes, bonds, params = [], [], {}
    kinds = {
        "base/0": "0",
        "base/1": "1",
        "base/R": "R",
        "base/C": "C",
        "base/I": "I",
        "base/Se": "Se",
        "base/Sf": "Sf",
        "base/TF": "TF",
        "base/GY": "GY",
    }

    def param(comp, key, value):
        if value is None:
            pname = f"{comp.name}_{key}"
            params[pname] = 1.0
            return pname
        if isinstance(value, sp.Basic) and not value.is_number:
            for s in value.free_symbols:
                params.setdefault(s.name, 1.0)
            return str(value)
        pname = f"{comp.name}_{key}"
        params[pname] = float(value)
        return pname

    index = {}
    for comp in model.components:
        kind = kinds.get(comp.template)
        if kind is None:
            raise GraphError(
                f"BondGraphTools component {comp.name!r} ({comp.template}) "
                f"is not a base component this layer reads"
            )
        spec = {"name": comp.name, "kind": kind}
        p = {
            k: (v["value"] if isinstance(v, dict) else v)
            for k, v in (getattr(comp, "params", None) or {}).items()
        }
        if kind == "I":
            spec.update(
                mass=param(comp, "L", p.get("L")), state=f"p_{comp.name}", state_variable="momentum"
            )
        elif kind == "C":
            spec.update(
                compliance=param(comp, "C", p.get("C")),
                state=f"q_{comp.name}",
                state_variable="displacement",
            )
        elif kind == "R":
            spec.update(resistance=param(comp, "r", p.get("r")))
        elif kind in ("Se", "Sf"):
            key = "e" if kind == "Se" else "f"
            if p.get(key) is None:
                spec["input"] = f"u_{comp.name}"
            else:
                spec["effort" if kind == "Se" else "flow"] = param(comp, key, p.get(key))
        elif kind == "TF":
            spec.update(ports_a=["p1"], ports_b=["p0"], modulus=param(comp, "r", p.get("r")))
        elif kind == "GY":
            spec.update(modulus=param(comp, "r", p.get("r")))
        nodes.append(spec)
        index[comp] = spec
    for tail, head in model.bonds:
        bonds.append({"from": _endpoint(tail, index), "to": _endpoint(head, index)})
    data = {"name": name or model.name, "parameters": params, "node": nodes, "bond": bonds}
    graph = load_graph(data)
    # a 1-junction's inverting ports are the bonds that leave it in our convention
    for b in graph.bonds:
        _check_orientation(model, graph, b)
    return graph


def _endpoint(port, index) -> str:
    comp = port.component
    kind = index[comp]["kind"]
    if kind == "TF":
        return f"{comp.name}.p{port.index}"
    if kind == "GY":
        return f"{comp.name}.{'a' if port.index == 0 else 'b'}"
    return comp.name


def _check_orientation(model, graph, bond) -> None:
    """Our 1-junction signs come from bond directions; BondGraphTools' from its ports."""
    for tail, head in model.bonds:
        for port, end in ((tail, "tail"), (head, "head")):
            comp = port.component
            if comp.template != "base/1" or comp.name not in (bond.tail, bond.head):
                continue
            weight = getattr(port, "weight", 1)
            ours = 1 if end == "head" else -1
            if weight != ours:
                raise GraphError(
                    f"1-junction {comp.name!r}: a {'non-' if weight == 1 else ''}inverting "
                    f"port on the {end} of a bond; reorient the bond in BondGraphTools"
                )
