"""The package's structure in numbers: modules over 800 lines and functions over 100.

Run ``python benchmarks/structure.py`` (a second).  An AST count over ``src/frictionstage``:
a module's lines, and a function's lines without its docstring, the plain-Python functions
and the compiled kernels (the engine's templates, whose length numba's inlining may need:
each says why beside it) listed apart.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "src" / "frictionstage"


def _length(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    length = node.end_lineno - node.lineno + 1
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        if isinstance(body[0].value.value, str):
            length -= body[0].end_lineno - body[0].lineno + 1
    return length


def main(root: Path = ROOT, module_limit: int = 800, function_limit: int = 100) -> None:
    modules, plain, compiled = [], [], []
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        rel = path.relative_to(root)
        modules.append((text.count("\n"), str(rel)))
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = _length(node)
                if n > function_limit:
                    where = f"{rel}:{node.lineno} {node.name}"
                    (compiled if rel.parts[0] == "engine" else plain).append((n, where))
    big = sorted((m for m in modules if m[0] > module_limit), reverse=True)
    print(f"modules: {len(modules)}; over {module_limit} lines: {len(big)}")
    for n, name in big:
        print(f"  {n:5d} {name}")
    for title, rows in (("plain-Python functions", plain), ("compiled kernels", compiled)):
        print(f"{title} over {function_limit} lines (docstrings left out): {len(rows)}")
        for n, where in sorted(rows, reverse=True):
            print(f"  {n:5d} {where}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT)
