"""Numbers in a bond-graph description that may be written as arithmetic: an element's
drawing position (``pos``) and the graph's equation numbers, evaluated over a small safe
subset of Python expressions (no names, no calls).
"""

from __future__ import annotations

import ast

from frictionstage.bondgraph.symbols import GraphError


def _position(value: object, where: str) -> tuple[float, float] | None:
    """An element's ``pos``: two numbers (each as :func:`_number` reads it), or None."""
    if value is None:
        return None
    try:
        x, y = value  # type: ignore[misc]
        return _number(x), _number(y)
    except (TypeError, ValueError, SyntaxError):
        raise GraphError(f"{where}: pos must be two numbers, got {value!r}") from None


_SAFE = (
    ast.Expression,
    ast.BinOp,
    ast.UnaryOp,
    ast.Constant,
    ast.IfExp,
    ast.Compare,
    ast.Add,
    ast.Sub,
    ast.Mult,
    ast.Div,
    ast.Pow,
    ast.USub,
    ast.UAdd,
    ast.Eq,
    ast.NotEq,
    ast.Lt,
    ast.Gt,
    ast.LtE,
    ast.GtE,
    ast.Mod,
    ast.Dict,
    ast.Subscript,
    ast.Load,
)


def _number(value: object) -> float:
    """A layout coordinate: a number, or arithmetic (``a if cond else b``, ``{...}[key]``)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    tree = ast.parse(str(value), mode="eval")
    if not all(isinstance(n, _SAFE) for n in ast.walk(tree)):
        raise ValueError(value)
    return float(eval(compile(tree, "<pos>", "eval"), {"__builtins__": {}}, {}))  # noqa: S307
