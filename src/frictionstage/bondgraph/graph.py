"""A bond graph as data: nodes, bonds, switches, parameters, read from a small TOML file.

Description format (see ``data/figure7.toml`` for a commented example)::

    name = "figure7"
    title = "..."
    extends = "stage.toml"          # optional: start from another description
    state_order = ["vx", ...]       # optional: states first in this order, others after

    [constants]                     # numbers substituted where used
    exact_lever_arm = 0

    [parameters]                    # symbol = StageParameters field, derived quantity, value
    Ms = "stage_mass"
    J = "jacobian"                  # a 3x3 matrix: J11 .. J33
    k_tip = { value = 1e6, unit = "N/m", doc = "lateral tip stiffness" }

    [[node]]                        # one element or junction (see elements.py for kinds)
    for = { j = [1, 2, 3] }         # optional: repeat, with {j} substituted in every string
    name = "Cz{j}"
    kind = "C"
    stiffness = "kz"
    state = "Fcz{j}"

    [[bond]]                        # half-arrow from 'from' to 'to'; "node.port" for ports
    from = "J{j}.z"
    to = "0_z{j}"
    switch = "contact{j}"           # optional: a switched bond (contact)
    effort = "f_z{j}"               # optional: names of the bond's variables in the equations

    [[switch]]                      # switches; mode[k] of the core is the k-th switch
    name = "contact{j}"
    guard = "J31*z1{j} + J32*z2{j} + J33*z3{j} - gap"   # on while guard >= 0

    [[quadrature]]                  # energy groups, in this order
    name = "input_work"
    tags = ["electrical input"]
    sense = "delivered"             # or "absorbed"

    [equation_numbers]              # thesis equation numbers of states and labels
    vx = 25

A switched bond that is off carries no power: each end sees a zero for the variable the
other end decides (the effort receiver sees ``e = 0``, the flow receiver ``f = 0``), so the
causality is the same in every mode.
"""

from __future__ import annotations

import itertools
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from frictionstage.bondgraph.elements import Element, make_element
from frictionstage.bondgraph.numeric import _number
from frictionstage.bondgraph.symbols import GraphError, Namespace
from frictionstage.kinematics import thesis_jacobian
from frictionstage.params import StageParameters

__all__ = [
    "BUILTIN_GRAPHS",
    "Bond",
    "BondGraph",
    "DERIVED_PARAMETERS",
    "ParameterSpec",
    "Switch",
    "Terminal",
    "load_graph",
]

#: Descriptions shipped with the package (``data/<name>.toml``).
BUILTIN_GRAPHS = ("figure7", "stage", "stage_exact", "stage_tip_compliance")

#: Parameters computed from StageParameters: name -> (shape, function).
DERIVED_PARAMETERS: dict[str, tuple[tuple[int, ...], Callable[[StageParameters], Any], str]] = {
    "jacobian": (
        (3, 3),
        lambda p: thesis_jacobian(p.element_positions(), p.tip_length),
        "tripod Jacobian at zero elongation (s77.m)",
    ),
    "actuator_x": ((3,), lambda p: p.actuator_positions()[:, 0], "actuator x positions a_j"),
    "actuator_y": ((3,), lambda p: p.actuator_positions()[:, 1], "actuator y positions b_j"),
}


@dataclass(frozen=True)
class Terminal:
    """One end of a bond at a node: the bond index (0-based), which end, and the port."""

    bond: int
    end: str  # "tail" or "head"
    port: str


@dataclass(frozen=True)
class Bond:
    """A bond, numbered from 1 in description order; the half-arrow points tail -> head."""

    number: int
    tail: str
    tail_port: str
    head: str
    head_port: str
    switch: str | None = None
    effort_label: str | None = None
    flow_label: str | None = None

    def other(self, node: str) -> str:
        return self.head if node == self.tail else self.tail


@dataclass(frozen=True)
class Switch:
    """A contact switch: its bonds carry power while ``guard >= 0`` (decided outside)."""

    name: str
    symbol: sp.Symbol
    guard: sp.Expr | None


@dataclass(frozen=True)
class ParameterSpec:
    """Where a parameter's value comes from.

    ``source`` is ``("field", name)`` (a StageParameters field), ``("derived", key, index)``
    or ``("value", number)`` (a default the caller may override).
    """

    name: str
    symbol: sp.Symbol
    source: tuple
    unit: str = ""
    doc: str = ""

    @property
    def field(self) -> str:
        """The StageParameters field or derived quantity, readable (``jacobian[0, 1]``)."""
        kind = self.source[0]
        if kind == "field":
            return self.source[1]
        if kind == "derived":
            idx = ", ".join(str(i) for i in self.source[2])
            return f"{self.source[1]}[{idx}]"
        return "value"


@dataclass
class BondGraph:
    """A bond graph read from a description; see the module docstring for the format."""

    name: str
    title: str
    ns: Namespace
    nodes: dict[str, Element]
    bonds: list[Bond]
    switches: list[Switch]
    parameters: list[ParameterSpec]
    quadratures: list[tuple[str, tuple[str, ...], str]]
    state_order: list[str]
    equation_numbers: dict[str, int]
    latex: dict[str, str] = field(default_factory=dict)
    source: str = ""
    terminals: dict[str, list[Terminal]] = field(default_factory=dict)

    # ------------------------------------------------------------------ queries
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    def parameter_values(
        self, params: StageParameters | None = None, **overrides: float
    ) -> np.ndarray:
        """The parameter vector in :meth:`parameter_names` order.

        Parameters
        ----------
        params : StageParameters, optional
            The stage (default: the thesis preset).
        **overrides : float
            Values by parameter name (for example ``k_tip=3e5``).
        """
        params = params or StageParameters.preset("thesis")
        unknown = set(overrides) - set(self.parameter_names())
        if unknown:
            raise GraphError(
                f"{self.name}: unknown parameter(s) {sorted(unknown)}; "
                f"valid: {', '.join(self.parameter_names())}"
            )
        cache: dict[str, np.ndarray] = {}
        out = np.empty(len(self.parameters))
        for k, p in enumerate(self.parameters):
            if p.name in overrides:
                out[k] = float(overrides[p.name])
                continue
            kind = p.source[0]
            if kind == "field":
                out[k] = float(getattr(params, p.source[1]))
            elif kind == "derived":
                key = p.source[1]
                if key not in cache:
                    cache[key] = np.asarray(DERIVED_PARAMETERS[key][1](params), dtype=float)
                out[k] = cache[key][p.source[2]]
            else:
                out[k] = float(p.source[1])
        return out

    def latex_name(self, name: str) -> str:
        """A name for a drawing: the description's LaTeX as mathtext, else the name."""
        tex = self.latex.get(name)
        return f"${tex}$" if tex else name

    def node_terminals(self, name: str) -> list[Terminal]:
        return self.terminals[name]

    def bond_between(self, tail: str, head: str) -> Bond:
        for b in self.bonds:
            if b.tail == tail and b.head == head:
                return b
        raise GraphError(f"{self.name}: no bond from {tail!r} to {head!r}")


# ====================================================================================== loading
def load_graph(source: str | Path | Mapping[str, Any]) -> BondGraph:
    """Read a bond graph: a built-in name (:data:`BUILTIN_GRAPHS`), a TOML path, or a dict.

    Raises
    ------
    GraphError
        If the description is invalid; the message names the element or bond and why.
    """
    data, origin = _read(source)
    return _build(data, origin)


def _read(source: str | Path | Mapping[str, Any], depth: int = 0) -> tuple[dict, str]:
    if depth > 8:
        raise GraphError("extends: too deeply nested (a cycle?)")
    base_dir: Path | None = None
    if isinstance(source, Mapping):
        data = dict(source)
        origin = str(data.get("name", "<dict>"))
    else:
        text, origin, base_dir = _text_of(source)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise GraphError(f"{origin}: not valid TOML: {exc}") from None
    parent = data.pop("extends", None)
    if parent is None:
        return data, origin
    if not isinstance(parent, str) or not parent:
        raise GraphError(f"{origin}: extends: expected a graph name or file, got {parent!r}")
    if base_dir is not None and (base_dir / parent).is_file():
        # a file named by a file: relative to that file's folder, never the working folder
        parent_src: str | Path = base_dir / parent
    elif Path(parent).stem in BUILTIN_GRAPHS:
        parent_src = Path(parent).stem
    elif base_dir is not None and not Path(parent).is_absolute():
        parent_src = base_dir / parent  # (missing: named as such)
    else:
        parent_src = parent
    base, _ = _read(parent_src, depth + 1)
    return _merge(base, data, origin), origin


def _text_of(source: str | Path) -> tuple[str, str, Path | None]:
    if isinstance(source, str) and source in BUILTIN_GRAPHS:
        res = resources.files("frictionstage.bondgraph") / "data" / f"{source}.toml"
        return res.read_text(encoding="utf-8"), source, None
    path = Path(source)
    if not path.is_file():
        valid = ", ".join(BUILTIN_GRAPHS)
        what = "a folder, not a file" if path.is_dir() else "neither a file nor a built-in graph"
        raise GraphError(f"graph: {str(source)!r} is {what} ({valid})")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise GraphError(f"graph: {str(source)!r}: not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise GraphError(f"graph: {str(source)!r}: cannot read ({exc.strerror})") from None
    return text.removeprefix("\ufeff"), str(path), path.parent


def _merge(base: dict, child: dict, origin: str) -> dict:
    """``child`` on top of ``base``: tables merge, lists append, bonds may be removed."""
    out = dict(base)
    removed = []
    for spec in child.get("remove_bond", []):
        for item in _expand(spec):
            removed.append((item.get("from"), item.get("to")))
    if removed:
        kept = []
        bonds = [b for spec in base.get("bond", []) for b in _expand(spec)]
        for b in bonds:
            key = (b.get("from"), b.get("to"))
            if key in removed:
                removed.remove(key)
            else:
                kept.append(b)
        if removed:
            raise GraphError(f"{origin}: remove_bond: no such bond(s) {removed}")
        out["bond"] = kept
    for key, value in child.items():
        if key == "remove_bond":
            continue
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            merged = dict(out[key])
            merged.update(value)
            out[key] = merged
        elif isinstance(value, list) and isinstance(out.get(key), list) and key != "state_order":
            out[key] = list(out[key]) + list(value)
        else:
            out[key] = value
    return out


_PLACEHOLDER = re.compile(r"\{([A-Za-z_]\w*)\}")


def _expand(spec: dict) -> list[dict]:
    """Repeat ``spec`` over its ``for`` table, substituting ``{var}`` in all strings."""
    loops = spec.get("for")
    if loops is None:
        return [spec]
    if not isinstance(loops, dict) or not loops:
        raise GraphError(f"{spec.get('name', spec)}: 'for' must be a table of lists")
    names = list(loops)
    out = []
    for values in itertools.product(*(loops[n] for n in names)):
        env = {n: str(v) for n, v in zip(names, values, strict=True)}
        item = _substitute({k: v for k, v in spec.items() if k != "for"}, env)
        out.append(item)
    return out


def _substitute(value: Any, env: dict[str, str]) -> Any:
    if isinstance(value, str):
        return _PLACEHOLDER.sub(lambda m: env.get(m.group(1), m.group(0)), value)
    if isinstance(value, list):
        return [_substitute(v, env) for v in value]
    if isinstance(value, dict):
        return {_substitute(k, env): _substitute(v, env) for k, v in value.items()}
    return value


def _build(data: dict, origin: str) -> BondGraph:
    known = {
        "name",
        "title",
        "constants",
        "parameters",
        "node",
        "bond",
        "switch",
        "quadrature",
        "state_order",
        "equation_numbers",
        "latex",
        "doc",
    }
    unknown = set(data) - known
    if unknown:
        raise GraphError(f"{origin}: unknown top-level key(s) {sorted(unknown)}")
    ns = Namespace()
    for name, value in (data.get("constants") or {}).items():
        ns.add_constant(name, value, where=f"{origin}: constants")
    parameters = _parameters(data.get("parameters") or {}, ns, origin)
    switches_raw = [s for spec in data.get("switch", []) for s in _expand(spec)]
    switch_syms = {}
    for s in switches_raw:
        nm = s.get("name")
        if not isinstance(nm, str):
            raise GraphError(f"{origin}: a switch needs a 'name'")
        switch_syms[nm] = ns.add(nm, "switch", where=f"switch {nm!r}")
    items = [item for spec in data.get("node", []) for item in _expand(spec)]
    if not items:
        raise GraphError(f"{origin}: no elements (a graph needs [[node]] tables and [[bond]]s)")
    for item in items:  # states first: any expression may use any state
        if item.get("kind") in ("I", "C", "Df") and isinstance(item.get("state"), str):
            ns.add(item["state"], "state", where=f"element {item.get('name')!r}")
    nodes: dict[str, Element] = {}
    for item in items:
        el = make_element(item, ns)
        if el.name in nodes:
            raise GraphError(f"{origin}: two nodes named {el.name!r}")
        nodes[el.name] = el
    bonds: list[Bond] = []
    for spec in data.get("bond", []):
        for item in _expand(spec):
            bonds.append(_bond(item, len(bonds) + 1, nodes, switch_syms, origin))
    switches = []
    for s in switches_raw:
        guard = s.get("guard")
        g = (
            ns.parse(
                guard, f"switch {s['name']!r}: guard", allow=("parameter", "constant", "state")
            )
            if guard is not None
            else None
        )
        switches.append(Switch(s["name"], switch_syms[s["name"]], g))
    quadratures = []
    for q in data.get("quadrature", []):
        sense = q.get("sense", "absorbed")
        if sense not in ("delivered", "absorbed"):
            raise GraphError(f"quadrature {q.get('name')!r}: sense must be delivered or absorbed")
        quadratures.append((str(q["name"]), tuple(q.get("tags", ())), sense))
    graph = BondGraph(
        name=str(data.get("name", origin)),
        title=str(data.get("title", "")),
        ns=ns,
        nodes=nodes,
        bonds=bonds,
        switches=switches,
        parameters=parameters,
        quadratures=quadratures,
        state_order=_names_list(data.get("state_order", []), origin),
        equation_numbers={
            k: int(_number(v))
            for k, v in _table(data.get("equation_numbers"), origin, "equation_numbers").items()
        },
        latex=_table(data.get("latex"), origin, "latex"),
        source=origin,
    )
    graph.terminals = _terminals(graph)
    _check_signals(graph)
    states = {s.name for el in nodes.values() for s in el.states}
    missing = [s for s in graph.state_order if s not in states]
    if missing:
        raise GraphError(f"{origin}: state_order names unknown states {missing}")
    return graph


def _names_list(items: list, origin: str) -> list[str]:
    """``state_order``: names, or tables ``{for = {...}, names = [...]}``."""
    out: list[str] = []
    for item in items:
        if isinstance(item, str):
            out.append(item)
        elif isinstance(item, dict):
            for sub in _expand(item):
                out.extend(str(n) for n in sub.get("names", []))
        else:
            raise GraphError(f"{origin}: state_order entries must be names or tables")
    if len(set(out)) != len(out):
        raise GraphError(f"{origin}: state_order names a state twice")
    return out


def _table(value: object, origin: str, key: str) -> dict:
    """A table, or a list of tables each with an optional ``for``, merged."""
    if value is None:
        return {}
    if isinstance(value, dict):
        value = [value]
    if not isinstance(value, list):
        raise GraphError(f"{origin}: {key} must be a table or a list of tables")
    out: dict = {}
    for spec in value:
        for item in _expand(spec):
            out.update(item)
    return out


def _parameters(table: dict, ns: Namespace, origin: str) -> list[ParameterSpec]:
    fields = set(StageParameters.field_names())
    meta = StageParameters.describe()
    out: list[ParameterSpec] = []
    for name, value in table.items():
        where = f"{origin}: parameter {name!r}"
        unit = doc = ""
        if isinstance(value, dict):
            unit = str(value.get("unit", ""))
            doc = str(value.get("doc", ""))
            if "value" in value:
                value = float(value["value"])
            elif "field" in value:
                value = str(value["field"])
            else:
                raise GraphError(f"{where}: a table needs 'value' or 'field'")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out.append(
                ParameterSpec(
                    name, ns.add(name, "parameter", where=where), ("value", float(value)), unit, doc
                )
            )
        elif isinstance(value, str) and value in fields:
            m = meta.get(value, {})
            out.append(
                ParameterSpec(
                    name,
                    ns.add(name, "parameter", where=where),
                    ("field", value),
                    unit or m.get("unit", ""),
                    doc or m.get("doc", ""),
                )
            )
        elif isinstance(value, str) and value in DERIVED_PARAMETERS:
            shape, _, ddoc = DERIVED_PARAMETERS[value]
            syms = []
            for idx in itertools.product(*(range(n) for n in shape)):
                sub = "".join(str(i + 1) for i in idx)
                s = ns.add(f"{name}{sub}", "parameter", where=where)
                syms.append(s)
                out.append(
                    ParameterSpec(f"{name}{sub}", s, ("derived", value, idx), unit, doc or ddoc)
                )
            if len(shape) == 2:
                ns.matrices[name] = sp.Matrix(shape[0], shape[1], syms)
            else:
                ns.matrices[name] = sp.Matrix(syms)
        else:
            valid = ", ".join(sorted(fields | set(DERIVED_PARAMETERS)))
            raise GraphError(f"{where}: unknown source {value!r}; a number, or one of: {valid}")
    return out


def _endpoint(text: object, nodes: dict[str, Element], where: str) -> tuple[str, str]:
    if not isinstance(text, str):
        raise GraphError(f"{where}: endpoint must be 'node' or 'node.port', got {text!r}")
    name, _, port = text.partition(".")
    if name not in nodes:
        raise GraphError(f"{where}: unknown node {name!r}")
    ports = nodes[name].ports()
    if ports is None:
        if port:
            raise GraphError(f"{where}: junction {name!r} has no named ports")
        return name, ""
    if port == "" and len(ports) == 1:
        return name, ports[0]
    if port not in ports:
        raise GraphError(
            f"{where}: {nodes[name].kind} {name!r} has no port {port!r}; ports: {list(ports)}"
        )
    return name, port


def _bond(item: dict, number: int, nodes, switch_syms, origin) -> Bond:
    where = f"bond {number} ({item.get('from')} -> {item.get('to')})"
    unknown = set(item) - {"from", "to", "switch", "effort", "flow", "doc"}
    if unknown:
        raise GraphError(f"{where}: unknown key(s) {sorted(unknown)}")
    tail, tport = _endpoint(item.get("from"), nodes, where)
    head, hport = _endpoint(item.get("to"), nodes, where)
    if tail == head:
        raise GraphError(f"{where}: a bond must join two different nodes")
    sw = item.get("switch")
    if sw is not None and sw not in switch_syms:
        raise GraphError(f"{where}: unknown switch {sw!r}; declare it in a [[switch]] table")
    return Bond(number, tail, tport, head, hport, sw, item.get("effort"), item.get("flow"))


def _terminals(graph: BondGraph) -> dict[str, list[Terminal]]:
    terms: dict[str, list[Terminal]] = {n: [] for n in graph.nodes}
    for k, b in enumerate(graph.bonds):
        terms[b.tail].append(Terminal(k, "tail", b.tail_port))
        terms[b.head].append(Terminal(k, "head", b.head_port))
    for name, el in graph.nodes.items():
        ports = el.ports()
        have = terms[name]
        if ports is None:
            if len(have) < 2:
                raise GraphError(f"junction {name!r}: needs at least two bonds, has {len(have)}")
            continue
        by_port = {}
        for t in have:
            if t.port in by_port:
                raise GraphError(f"{el.kind} {name!r}: port {t.port!r} has more than one bond")
            by_port[t.port] = t
        missing = [p or "(its port)" for p in ports if p not in by_port]
        if missing:
            raise GraphError(f"{el.kind} {name!r}: no bond on port(s) {missing}")
        terms[name] = [by_port[p] for p in ports]
    return terms


def _check_signals(graph: BondGraph) -> None:
    for el in graph.nodes.values():
        for local, (_, ref) in el.signals.items():
            target, _, port = ref[2:].partition(".")
            where = f"{el.kind} {el.name!r}: signal {local!r} = {ref!r}"
            if target not in graph.nodes:
                raise GraphError(f"{where}: unknown node {target!r}")
            node = graph.nodes[target]
            ports = node.ports()
            if ports is None:
                want = "0" if ref[0] == "e" else "1"
                if port or node.kind != want:
                    raise GraphError(
                        f"{where}: a junction signal is the common variable: 'e:' of a "
                        f"0-junction or 'f:' of a 1-junction"
                    )
            elif port and port not in ports:
                raise GraphError(f"{where}: {target!r} has no port {port!r}")
            elif not port and len(ports) != 1:
                raise GraphError(f"{where}: {target!r} has several ports; name one")
