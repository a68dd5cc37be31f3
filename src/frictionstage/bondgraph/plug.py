"""The bond-graph stage as a model of the compiled core (``ModelOptions(equations=
"bondgraph")``, ``simulate --model bondgraph``).

The stage's graph (``stage`` or, with ``kinematics="exact"``, ``stage_exact``) is derived
symbolically, its right-hand side generated (:func:`~frictionstage.bondgraph.codegen.
generate_rhs_source`) into a module file in the user's cache folder, named by a hash of the
graph and of the layer's code, and compiled into the core in place of the hand-written
equations of :mod:`frictionstage.engine.model`: the same event location, free flight integrated
numerically like every other phase, and the energy quadratures the graph books.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import inspect
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.params import ParameterError, StageParameters

__all__ = ["GraphEquations", "graph_for", "graph_rhs", "graph_parameters"]


def graph_for(kinematics: str) -> str:
    """The built-in graph of the stage for a kinematics option."""
    return {"thesis": "stage", "exact": "stage_exact"}[kinematics]


def _cache_folder() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "frictionstage"
    return base / "bondgraph"


def _layer_digest(graph: str) -> str:
    from frictionstage import bondgraph

    h = hashlib.sha256()
    folder = Path(inspect.getsourcefile(bondgraph) or "").parent
    for path in sorted(folder.glob("*.py")) + sorted((folder / "data").glob("*.toml")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(graph.encode())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=8)
def _derived(graph: str):
    from frictionstage.bondgraph import derive

    return derive(graph)


@functools.lru_cache(maxsize=8)
def graph_rhs(graph: str) -> Any:
    """The compiled right-hand side ``rhs(t, y, mode, e, par, out)`` of a built-in graph.

    Its source is written once into the cache folder (a real file, so that numba caches
    what is compiled from it and edits of the graph rebuild it).
    """
    from numba import njit

    from frictionstage.bondgraph import generate_rhs_source

    name = f"bondgraph_rhs_{graph}"
    digest = _layer_digest(graph)
    path = _cache_folder() / f"{name}_{digest}.py"
    if not path.exists():
        source = generate_rhs_source(_derived(graph), name)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(source, encoding="utf-8")
        tmp.replace(path)
    spec = importlib.util.spec_from_file_location(f"frictionstage_bondgraph_{digest}", path)
    if spec is None or spec.loader is None:  # pragma: no cover - a broken cache folder
        raise ParameterError(f"model: cannot load the generated bond-graph model {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    sys.modules[spec.name] = module  # importable by name (numba's cache may ask for it)
    return njit(getattr(module, name))


def graph_parameters(graph: str, params: StageParameters) -> np.ndarray:
    """The graph's parameter vector for a stage."""
    return np.ascontiguousarray(_derived(graph).parameter_values(params), dtype=np.float64)


@dataclass(frozen=True)
class GraphEquations:
    """A built-in graph's equations as the compiled core takes them in place of the hand
    ones (see :class:`frictionstage.engine.core.CoreConfig`): a name, the compiled right-hand
    side and the graph's parameter vector for a stage."""

    graph: str

    @property
    def name(self) -> str:
        return self.graph

    def rhs(self) -> Any:
        return graph_rhs(self.graph)

    def parameters(self, params: StageParameters) -> np.ndarray:
        return graph_parameters(self.graph, params)
