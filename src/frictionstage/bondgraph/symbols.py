"""The names an expression in a bond-graph description may use, and the parser for them.

Every name in a constitutive law, a modulus, a source or a guard is one of: a parameter
(``Ms``, ``J11`` ...), a constant of the description (substituted by its number), a state
(``vx``, ``Fcz1`` ...), an input (``e_1_1`` ...), a switch (``contact1``), the time ``t``, or a
name local to one element (its port flows ``f``/``f_x``, its momentum ``p``, its signals).
Anything else is an error that names the element and the unknown name.  All symbols are
real; sympy's own single-letter meanings (``I``, ``N``, ``E``, ``S``) are shadowed.
"""

from __future__ import annotations

from collections.abc import Mapping

import sympy as sp
from sympy.parsing.sympy_parser import parse_expr, standard_transformations

from frictionstage.params import ParameterError

__all__ = ["GraphError", "Namespace", "FUNCTIONS"]


class GraphError(ParameterError):
    """A bond-graph description that is invalid; the message names the element and why.

    A :class:`~frictionstage.params.ParameterError` (so the command line reports it as a bad
    input, in one line)."""


#: Functions an expression may call.
FUNCTIONS: dict[str, object] = {
    "sqrt": sp.sqrt,
    "sin": sp.sin,
    "cos": sp.cos,
    "tan": sp.tan,
    "tanh": sp.tanh,
    "atan2": sp.atan2,
    "exp": sp.exp,
    "log": sp.log,
    "Abs": sp.Abs,
    "abs": sp.Abs,
    "sign": sp.sign,
    "Min": sp.Min,
    "Max": sp.Max,
    "pi": sp.pi,
}

KINDS = ("parameter", "constant", "state", "input", "switch", "time")


class Namespace:
    """The global names of one bond graph: parameters, constants, states, inputs, switches.

    ``t`` (time) is always defined.  Symbols are created once and shared, so the same name
    is the same sympy object everywhere in a derivation.
    """

    def __init__(self) -> None:
        self.symbols: dict[str, sp.Symbol] = {}
        self.kinds: dict[str, str] = {}
        self.constants: dict[str, sp.Expr] = {}
        #: Matrix parameters by name (``J`` -> the matrix of ``J11`` ... ``J33``).
        self.matrices: dict[str, sp.Matrix] = {}
        self.claimed: set[str] = set()
        self.add("t", "time")

    def add(self, name: str, kind: str, *, where: str = "") -> sp.Symbol:
        """Declare ``name`` as a ``kind``; declaring it twice with another kind is an error."""
        if kind not in KINDS:
            raise GraphError(f"{where}: unknown name kind {kind!r}")
        if not name.isidentifier():
            raise GraphError(f"{where}: {name!r} is not a valid name (letters, digits, _)")
        if name in FUNCTIONS:
            raise GraphError(f"{where}: {name!r} is a function name and cannot be a {kind}")
        known = self.kinds.get(name)
        if known is not None:
            if known != kind or kind in ("state", "switch"):
                raise GraphError(f"{where}: {name!r} is already declared as a {known}")
            return self.symbols[name]
        self.kinds[name] = kind
        sym = sp.Symbol(name, real=True)
        self.symbols[name] = sym
        return sym

    def claim_state(self, name: str, *, where: str = "") -> sp.Symbol:
        """The state ``name`` for the element that owns it (declared beforehand by the loader,
        so that expressions may use states of elements described later)."""
        if name in self.claimed:
            raise GraphError(f"{where}: state {name!r} already belongs to another element")
        self.claimed.add(name)
        if self.kinds.get(name) == "state":
            return self.symbols[name]
        return self.add(name, "state", where=where)

    def add_constant(self, name: str, value: object, *, where: str = "") -> None:
        """A named number of the description, substituted wherever it is used."""
        self.add(name, "constant", where=where)
        try:
            self.constants[name] = (
                sp.nsimplify(value) if isinstance(value, int) else sp.sympify(value)
            )
        except (sp.SympifyError, TypeError):
            raise GraphError(
                f"{where}: constant {name!r} must be a number, got {value!r}"
            ) from None
        if not self.constants[name].is_number:
            raise GraphError(f"{where}: constant {name!r} must be a number, got {value!r}")

    def of_kind(self, kind: str) -> list[sp.Symbol]:
        """The declared symbols of one kind, in declaration order."""
        return [self.symbols[n] for n, k in self.kinds.items() if k == kind]

    def kind_of(self, sym: sp.Symbol) -> str | None:
        """The kind of a global symbol, or None for a local one."""
        name = getattr(sym, "name", None)
        # equality, not identity: sympy's cache may hand back an equal symbol object
        if name is not None and self.symbols.get(name) == sym:
            return self.kinds[name]
        return None

    def parse(
        self,
        text: object,
        where: str,
        *,
        local: Mapping[str, sp.Expr] | None = None,
        allow: tuple[str, ...] = ("parameter", "constant", "state", "input", "switch", "time"),
    ) -> sp.Expr:
        """Parse ``text`` (a string or a number) into a sympy expression.

        Parameters
        ----------
        text : str or number
            The expression, in Python/sympy syntax (``**`` for powers).
        where : str
            Who uses it (for the error message), e.g. ``"R 'Rc1': normal"``.
        local : mapping, optional
            Names local to the element (port flows, signals).
        allow : tuple of str
            Which kinds of global names may appear.

        Raises
        ------
        GraphError
            On a syntax error, an unknown name, or a name of a kind not allowed here.
        """
        if isinstance(text, bool):
            raise GraphError(f"{where}: expected an expression, got {text!r}")
        if isinstance(text, (int, float)):
            return sp.nsimplify(text) if isinstance(text, int) else sp.Float(text)
        if not isinstance(text, str):
            raise GraphError(f"{where}: expected an expression string, got {text!r}")
        names: dict[str, object] = dict(FUNCTIONS)
        names.update(self.symbols)
        if local:
            names.update(local)
        glob = {
            "Integer": sp.Integer,
            "Float": sp.Float,
            "Rational": sp.Rational,
            "Symbol": sp.Symbol,
            "Function": sp.Function,
        }
        try:
            expr = parse_expr(
                text, local_dict=names, global_dict=glob, transformations=standard_transformations
            )
        except Exception as exc:  # sympy raises many types on bad syntax
            raise GraphError(f"{where}: cannot parse {text!r}: {exc}") from None
        expr = sp.sympify(expr)
        local_syms = set(local.values()) if local else set()
        for sym in expr.free_symbols:
            if sym in local_syms:
                continue
            kind = self.kind_of(sym)
            if kind is None:
                raise GraphError(f"{where}: unknown name {sym.name!r} in {text!r}")
            if kind not in allow:
                raise GraphError(f"{where}: {kind} {sym.name!r} is not allowed here ({text!r})")
        if self.constants:
            expr = expr.xreplace(
                {
                    self.symbols[n]: v
                    for n, v in self.constants.items()
                    if self.symbols[n] in expr.free_symbols
                }
            )
        return expr
