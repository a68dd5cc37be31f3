"""The derived equations as a document, and the report the command line writes.

:func:`readable_equations` keeps the variables the description names (the thesis's
``f_x1``, ``v_ax1``, ``F11`` ...: bond and junction labels) and the friction laws' own
intermediate quantities, and inlines everything else, so the state equations read like the
thesis's: ``M_s dv_sx/dt = -b_s v_sx + sigma_1 f_x1 + ...`` with "where" definitions.  The
switch ``sigma_j`` is 1 while actuator ``j`` is in contact and 0 otherwise; the thesis
prints the contact case.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import sympy as sp

from frictionstage.bondgraph.codegen import generate_rhs_source
from frictionstage.bondgraph.derive import DerivedModel, derive
from frictionstage.bondgraph.graph import BondGraph, load_graph
from frictionstage.bondgraph.symbols import GraphError

__all__ = [
    "Equation",
    "equations_latex",
    "equations_markdown",
    "readable_equations",
    "write_bondgraph_report",
]

#: Intermediate variables kept by name in the document (roles set by the elements).
_KEEP_ROLES = {"slip speed", "loop drive", "loop compliance", "friction limit", "driving slip"}


@dataclass(frozen=True)
class Equation:
    """One displayed equation: ``lhs = rhs`` with its thesis number, if any."""

    name: str
    lhs: sp.Expr
    rhs: sp.Expr
    number: int | None
    kind: str  # "state" or "where"


def _relabel(derived: DerivedModel):
    """Assignments with each labelled variable taking the place of the raw one it aliases."""
    keep = set(derived.labelled) | {s for s, r in derived.aux_roles.items() if r in _KEEP_ROLES}
    canonical: dict[sp.Symbol, sp.Symbol] = {}
    for sym, expr in derived.assignments:
        if sym in keep and isinstance(expr, sp.Symbol) and expr not in keep:
            canonical[expr] = sym
    # a labelled symbol that aliased a raw one now carries the raw one's definition (the
    # alias itself, ``label = label`` after renaming, is dropped)
    defs: dict[sp.Symbol, sp.Expr] = {}
    for sym, expr in derived.assignments:
        sym2 = canonical.get(sym, sym)
        expr2 = expr.xreplace(canonical)
        if expr2 != sym2:
            defs[sym2] = expr2
    return defs, keep, canonical


def readable_equations(derived: DerivedModel, mode: Sequence[int] | None = None) -> list[Equation]:
    """State equations and labelled definitions, in the description's names.

    Parameters
    ----------
    derived : DerivedModel
    mode : sequence of int, optional
        Set the switches (for example all ones: the contact period, as the thesis prints
        it); default: keep them as ``sigma_j``.
    """
    defs, keep, canonical = _relabel(derived)
    order = [s for s, _ in derived.assignments]
    order = [canonical.get(s, s) for s in order]
    inline: dict[sp.Symbol, sp.Expr] = {}
    kept: list[tuple[sp.Symbol, sp.Expr]] = []
    seen = set()
    for sym in order:
        if sym in seen or sym not in defs:
            continue
        seen.add(sym)
        expr = defs[sym].xreplace(inline)
        if mode is not None:
            expr = derived.in_mode(expr, mode)
        if sym in keep:
            kept.append((sym, expr))
        else:
            inline[sym] = expr
    numbers = derived.equation_numbers
    out: list[Equation] = []
    for name, rate in zip(derived.state_names, derived.rates_aux, strict=True):
        rhs = sp.sympify(rate).xreplace(canonical).xreplace(inline)
        if mode is not None:
            rhs = derived.in_mode(rhs, mode)
        coef = _coefficient(derived, name)
        t = derived.graph.ns.symbols["t"]
        lhs = coef * sp.Derivative(sp.Function(name)(t), t)
        out.append(
            Equation(
                name, lhs, sp.expand(coef * rhs) if coef != 1 else rhs, numbers.get(name), "state"
            )
        )
    for sym, expr in kept:
        out.append(Equation(sym.name, sym, expr, numbers.get(sym.name), "where"))
    return out


def _coefficient(derived: DerivedModel, state: str) -> sp.Expr:
    """The thesis's left-hand factor: the mass of an I, the compliance of a C."""
    info = derived.state_info[state]
    el = derived.graph.nodes[info.element]
    if el.kind == "I" and info.variable == "flow":
        return el.mass
    if el.kind == "C" and info.variable == "effort":
        return el.compliance
    return sp.Integer(1)


def _latex_names(derived: DerivedModel) -> dict:
    names = {}
    ns = derived.graph.ns
    for name, tex in derived.graph.latex.items():
        if name in ns.symbols:
            names[ns.symbols[name]] = tex
    for sym in derived.labelled:
        if sym.name in derived.graph.latex:
            names[sym] = derived.graph.latex[sym.name]
    for sym, role in derived.aux_roles.items():
        if role in _KEEP_ROLES and sym.name in derived.graph.latex:
            names[sym] = derived.graph.latex[sym.name]
        elif role == "slip speed":
            node = sym.name.rsplit("_slip", 1)[0]
            names[sym] = rf"\left|\Delta v\right|_{{\mathrm{{{node}}}}}"
    return names


def _tex(expr: sp.Expr, names: dict, derived: DerivedModel) -> str:
    # the state functions x(t) print as the state's own LaTeX name
    fn_names = {}
    for s in derived.states:
        tex = names.get(s) or sp.latex(s)
        fn_names[sp.Function(s.name)] = tex
    text = sp.latex(expr, symbol_names=names, fold_short_frac=False, mul_symbol=None)
    for fn, tex in fn_names.items():
        raw = sp.latex(fn(derived.graph.ns.symbols["t"]))
        text = text.replace(raw, tex)
    return text


def _grouped(eqs: list[Equation]) -> list[list[Equation]]:
    """Where-definitions sharing a thesis number go on one line, as in the thesis."""
    groups: list[list[Equation]] = []
    index: dict[int, int] = {}
    for eq in eqs:
        if eq.number is not None and eq.number in index:
            groups[index[eq.number]].append(eq)
            continue
        if eq.number is not None:
            index[eq.number] = len(groups)
        groups.append([eq])
    return groups


def _lines(derived: DerivedModel, mode) -> tuple[list[str], list[str]]:
    names = _latex_names(derived)
    eqs = readable_equations(derived, mode)
    states = [e for e in eqs if e.kind == "state"]
    where = [e for e in eqs if e.kind == "where"]
    where.sort(key=lambda e: e.number if e.number is not None else math.inf)
    state_lines = []
    for e in states:
        tag = f" \\tag{{{e.number}}}" if e.number is not None else ""
        x = derived.graph.ns.symbols[e.name]
        coef = _coefficient(derived, e.name)
        factor = "" if coef == 1 else sp.latex(coef, symbol_names=names) + " "
        lhs = f"{factor}\\frac{{d {names.get(x, sp.latex(x))}}}{{dt}}"
        state_lines.append(f"{lhs} = {_tex(e.rhs, names, derived)}{tag}")
    where_lines = []
    for group in _grouped(where):
        body = ", \\quad ".join(
            f"{_tex(e.lhs, names, derived)} = {_tex(e.rhs, names, derived)}" for e in group
        )
        tag = f" \\tag{{{group[0].number}}}" if group[0].number is not None else ""
        where_lines.append(body + tag)
    return state_lines, where_lines


def equations_markdown(derived: DerivedModel) -> str:
    """The derived model as Markdown with LaTeX (``$$ ... $$`` blocks, thesis numbers)."""
    g = derived.graph
    names = _latex_names(derived)
    state_lines, where_lines = _lines(derived, None)
    sw = ", ".join(f"${names.get(s, sp.latex(s))}$" for s in derived.switch_symbols)
    out = [
        f"# {derived.title or derived.name}",
        "",
        f"Derived by `frictionstage.bondgraph` from the bond graph `{g.source}` "
        f"({len(g.nodes)} nodes, {len(g.bonds)} bonds): causality by SCAP, equations by "
        f"sympy. No equation below was written by hand. Numbers in parentheses are the "
        f"thesis's where the variable corresponds.",
        "",
    ]
    if derived.switch_symbols:
        out += [
            f"Switches {sw}: 1 while the actuator is in contact (its tip height at or above "
            f"the gap), 0 otherwise; with all of them 1 these are the thesis's equations of "
            f"the contact period. Out of contact the switched bonds carry no power, so the "
            f"contact force's state is frozen, never reset.",
            "",
        ]
    out += ["## State equations", ""]
    for line in state_lines:
        out += ["$$", line, "$$", ""]
    if where_lines:
        out += ["## where", ""]
        for line in where_lines:
            out += ["$$", line, "$$", ""]
    out += [
        "## Stored energy and power",
        "",
        "$$",
        f"E = {sp.latex(derived.energy, symbol_names=names)}",
        "$$",
        "",
        "Power groups (integrated as quadratures, in this order); the balance is "
        "$dE/dt = \\sum \\text{delivered} - \\sum \\text{absorbed}$, and the junction "
        "structure's own power is identically zero.",
        "",
    ]
    for qname, sense, rate in zip(
        derived.quadrature_names, derived.quadrature_senses, derived.quadrature_rates, strict=True
    ):
        n_terms = len(sp.Add.make_args(sp.expand(rate))) if rate != 0 else 0
        out.append(f"- `{qname}` ({sense}): {n_terms} terms")
    out += [
        "",
        "## States",
        "",
        "| # | state | element | variable | thesis eq. |",
        "|---|---|---|---|---|",
    ]
    for k, name in enumerate(derived.state_names):
        info = derived.state_info[name]
        num = derived.equation_numbers.get(name, "")
        out.append(
            f"| {k} | `{name}` | {g.nodes[info.element].kind} `{info.element}` | "
            f"{info.variable} | {num} |"
        )
    out += [
        "",
        "## Bonds",
        "",
        "| bond | from | to | switch | causal stroke at | effort | flow |",
        "|---|---|---|---|---|---|---|",
    ]
    for k, b in enumerate(g.bonds):
        stroke = b.head if derived.causality.stroke_end(k) == "head" else b.tail
        tail = f"{b.tail}.{b.tail_port}" if b.tail_port else b.tail
        head = f"{b.head}.{b.head_port}" if b.head_port else b.head
        out.append(
            f"| {b.number} | `{tail}` | `{head}` | {b.switch or ''} | `{stroke}` | "
            f"`{b.effort_label or f'e{b.number}'}` | `{b.flow_label or f'f{b.number}'}` |"
        )
    if derived.causality.arbitrary:
        out += [
            "",
            "Resistors given resistance causality by choice (SCAP step 3): "
            + ", ".join(f"`{n}`" for n in derived.causality.arbitrary)
            + ".",
        ]
    if derived.solved_loops:
        out += ["", "Algebraic loops solved in closed form:"]
        for members in derived.solved_loops:
            out.append("- " + ", ".join(f"`{m}`" for m in members))
    return "\n".join(out) + "\n"


def equations_latex(derived: DerivedModel) -> str:
    """The derived equations as a standalone LaTeX document (amsmath, thesis numbers)."""
    state_lines, where_lines = _lines(derived, None)
    title = (derived.title or derived.name).replace("_", r"\_")
    out = [
        r"\documentclass{article}",
        r"\usepackage{amsmath}",
        r"\usepackage[margin=1.5cm,landscape]{geometry}",
        r"\allowdisplaybreaks",
        r"\begin{document}",
        rf"\section*{{{title}}}",
        r"Derived from the bond graph by \texttt{frictionstage.bondgraph}; "
        r"$\sigma_j = 1$ in contact, 0 otherwise.",
        r"\subsection*{State equations}",
    ]
    for line in state_lines:
        out += [r"\begin{multline*}", line, r"\end{multline*}"]
    if where_lines:
        out.append(r"\subsection*{where}")
        for line in where_lines:
            out += [r"\begin{multline*}", line, r"\end{multline*}"]
    out.append(r"\end{document}")
    return "\n".join(out) + "\n"


def write_bondgraph_report(out_dir: str | Path, graph: str | Path = "stage") -> dict[str, Path]:
    """Draw a bond graph and write its derived equations.

    Parameters
    ----------
    out_dir : str or Path
        Folder to write into (created if missing).
    graph : str or Path
        ``"stage"``, ``"figure7"``, another built-in name, or a TOML description's path.

    Returns
    -------
    dict
        Paths by kind: ``png``, ``svg`` (the figure, with bond numbers, half-arrows and
        causal strokes), ``markdown``, ``latex`` (the equations), ``python`` (the generated
        right-hand side).
    """
    import matplotlib

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    g: BondGraph = load_graph(graph)
    from frictionstage.bondgraph.draw import draw_graph

    try:
        derived = derive(g)
        fig = draw_graph(g, derived.causality)
    except GraphError:
        raise
    except (ArithmeticError, LookupError, TypeError, ValueError) as exc:
        # a description that reads but does not make a graph (no bonds, a dangling port):
        # its fault, named with the file, not an internal error
        raise GraphError(f"{g.source or g.name}: not a usable bond graph ({exc})") from None
    stem = g.name
    paths = {
        "png": out / f"{stem}_bondgraph.png",
        "svg": out / f"{stem}_bondgraph.svg",
        "markdown": out / f"{stem}_equations.md",
        "latex": out / f"{stem}_equations.tex",
        "python": out / f"{stem}_rhs.py",
    }
    fig.savefig(paths["png"], dpi=110)
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        fig.savefig(paths["svg"])
    paths["markdown"].write_text(equations_markdown(derived), encoding="utf-8")
    paths["latex"].write_text(equations_latex(derived), encoding="utf-8")
    paths["python"].write_text(generate_rhs_source(derived, f"rhs_{stem}"), encoding="utf-8")
    return paths
