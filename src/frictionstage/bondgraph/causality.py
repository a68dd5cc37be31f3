"""Causality assignment: the sequential causality assignment procedure (SCAP).

Every node allows a few causal patterns (for each of its bonds: does this node decide the
effort?).  The procedure, after Karnopp, Margolis and Rosenberg:

1. sources, flow detectors and nonlinear resistors (whose laws are given in resistance
   form) get their only pattern; the consequences are propagated through the junctions and
   transformers (a node whose remaining patterns agree on a bond decides it);
2. each storage element still free gets integral causality, and is propagated;
3. each linear resistor still free gets resistance causality (an arbitrary choice that may
   close an algebraic loop, which the derivation then solves or reports), propagated;
4. anything left (a loop of junctions only) gets the first pattern of its first node.

Conflicts are errors that name the elements: a node left with no pattern
(:class:`CausalConflictError`, e.g. two effort sources on one 0-junction) and a storage
element driven into derivative causality (:class:`DerivativeCausalityError`, e.g. the
electrical capacitance ``Ce`` of Figure 7 across a voltage source).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from frictionstage.bondgraph.graph import BondGraph, Terminal
from frictionstage.bondgraph.symbols import GraphError

__all__ = [
    "Causality",
    "CausalityError",
    "CausalConflictError",
    "DerivativeCausalityError",
    "assign_causality",
]


class CausalityError(GraphError):
    """No valid causality; :attr:`elements` lists the names involved."""

    def __init__(self, message: str, elements: tuple[str, ...]) -> None:
        super().__init__(message)
        self.elements = elements


class CausalConflictError(CausalityError):
    """A node is left with no allowed causal pattern."""


class DerivativeCausalityError(CausalityError):
    """A storage element is forced into derivative causality."""


@dataclass
class Causality:
    """The causality of every bond.

    Attributes
    ----------
    effort_writer : list of str
        Per bond (0-based): ``"tail"`` or ``"head"``, the end that decides the effort (the
        causal stroke is drawn at the other end).
    cause : list of str
        Per bond: the element whose choice (or requirement) decided it.
    arbitrary : list of str
        Resistors whose causality was chosen arbitrarily (step 3).
    """

    effort_writer: list[str]
    cause: list[str]
    arbitrary: list[str] = field(default_factory=list)

    def writes_effort(self, term: Terminal) -> bool:
        return self.effort_writer[term.bond] == term.end

    def stroke_end(self, bond: int) -> str:
        """The end of a bond that carries the causal stroke (receives the effort)."""
        return "head" if self.effort_writer[bond] == "tail" else "tail"


def assign_causality(graph: BondGraph) -> Causality:
    """Assign causality to every bond of ``graph`` by SCAP (see the module docstring).

    Raises
    ------
    CausalConflictError, DerivativeCausalityError
        With the names of the elements involved.
    """
    return _Scap(graph).run()


def _what(graph: BondGraph, name: str) -> str:
    kind = graph.nodes[name].kind
    return f"{kind}-junction {name!r}" if kind in ("0", "1") else f"{kind} {name!r}"


class _Scap:
    def __init__(self, graph: BondGraph) -> None:
        self.g = graph
        n = len(graph.bonds)
        self.writer: list[str | None] = [None] * n
        self.cause: list[str] = [""] * n
        self.via: list[str] = [""] * n
        self.domains = {
            name: list(el.patterns(graph.terminals[name])) for name, el in graph.nodes.items()
        }

    # ---------------------------------------------------------------- propagation
    def _value(self, term: Terminal) -> bool | None:
        w = self.writer[term.bond]
        return None if w is None else (w == term.end)

    def _set(self, term: Terminal, writes: bool, cause: str, via: str, queue: list) -> None:
        end = term.end if writes else ("head" if term.end == "tail" else "tail")
        current = self.writer[term.bond]
        if current is not None:
            return  # already consistent (filtered) or will conflict in the domain check
        self.writer[term.bond] = end
        self.cause[term.bond] = cause
        self.via[term.bond] = via
        b = self.g.bonds[term.bond]
        queue.extend([b.tail, b.head])

    def _propagate(self, queue: list[str], cause: str) -> None:
        while queue:
            name = queue.pop()
            terms = self.g.terminals[name]
            values = [self._value(t) for t in terms]
            dom = [
                p
                for p in self.domains[name]
                if all(v is None or v == pv for v, pv in zip(values, p, strict=True))
            ]
            if not dom:
                self._conflict(name)
            self.domains[name] = dom
            for i, t in enumerate(terms):
                if values[i] is None and all(p[i] == dom[0][i] for p in dom):
                    self._set(t, dom[0][i], cause, name, queue)

    def _choose(self, name: str, pattern: tuple[bool, ...]) -> None:
        terms = self.g.terminals[name]
        queue: list[str] = []
        for t, v in zip(terms, pattern, strict=True):
            if self._value(t) is None:
                self._set(t, v, name, name, queue)
        queue.append(name)
        self._propagate(queue, name)

    # ---------------------------------------------------------------- errors
    def _conflict(self, name: str) -> None:
        el = self.g.nodes[name]
        terms = self.g.terminals[name]
        involved = []
        names = [name]
        for t in terms:
            if self.writer[t.bond] is None:
                continue
            b = self.g.bonds[t.bond]
            cause, via = self.cause[t.bond], self.via[t.bond]
            text = f"bond {b.number} ({b.tail} -> {b.head}) decided by {cause!r}"
            if via and via not in (cause, name):
                text += f" through {_what(self.g, via)}"
                names.append(via)
            involved.append(text)
            names.append(cause)
        causes = tuple(dict.fromkeys(names))
        what = {
            "0": "a 0-junction needs exactly one bond bringing the effort in",
            "1": "a 1-junction needs exactly one bond bringing the flow in",
        }.get(el.kind, "its causal options are exhausted")
        raise CausalConflictError(
            f"causal conflict at {_what(self.g, name)} ({what}): " + "; ".join(involved),
            causes,
        )

    # ---------------------------------------------------------------- the procedure
    def run(self) -> Causality:
        g = self.g
        # 1. required causality
        for name, el in g.nodes.items():
            dom = self.domains[name]
            if el.role in ("source", "detector") or (el.role == "resistor" and len(dom) == 1):
                self._choose(name, dom[0])
        # 2. storage: integral causality preferred
        for name, el in g.nodes.items():
            if el.role != "storage":
                continue
            terms = g.terminals[name]
            if all(self._value(t) is None for t in terms):
                self._choose(name, el.preferred(terms))
        for name, el in g.nodes.items():
            if el.role != "storage":
                continue
            terms = g.terminals[name]
            if tuple(self._value(t) for t in terms) != el.preferred(terms):
                t = terms[0]
                culprit = self.cause[t.bond]
                path = self.via[t.bond]
                who = _what(g, culprit) if culprit in g.nodes else repr(culprit)
                raise DerivativeCausalityError(
                    f"derivative causality on {el.kind} {name!r}: its bond is decided by {who} "
                    f"through {_what(g, path)}; the state of {name!r} would not "
                    f"be independent (remove it, or add a compliance/inertia between them)",
                    tuple(dict.fromkeys((name, culprit, path))),
                )
        # 3. resistors still free
        arbitrary = []
        for name, el in g.nodes.items():
            if el.role != "resistor":
                continue
            terms = g.terminals[name]
            if all(self._value(t) is None for t in terms):
                arbitrary.append(name)
                self._choose(name, el.preferred(terms))
        # 4. whatever is left
        for name in g.nodes:
            terms = g.terminals[name]
            if any(self._value(t) is None for t in terms):
                self._choose(name, self.domains[name][0])
        writer = [w if w is not None else "tail" for w in self.writer]
        return Causality(writer, list(self.cause), arbitrary)
