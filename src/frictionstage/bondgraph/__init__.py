"""Bond graphs of friction-drive stages: describe, assign causality, derive, compile, draw.

A stage is described as data (a small TOML file, see :mod:`~frictionstage.bondgraph.graph`):
elements (Se, Sf, I, C, R with linear, nonlinear or Coulomb laws, TF, MTF with a
state-dependent modulus, GY, 0- and 1-junctions, flow detectors for displacement states) and
bonds, some of them switched (the intermittent contacts).  From it:

* :func:`assign_causality` (SCAP) assigns causality, or names the elements of a conflict;
* :func:`derive` gives the state equations symbolically (sympy), solving algebraic loops
  where it can, with the stored energy and the power of every element;
* :func:`generate_rhs_source` / :func:`compile_model` turn them into a numba-compiled
  right-hand side with energy quadratures, the calling convention of the compiled core;
* :func:`draw_graph` draws it (bond numbers, half-arrows, causal strokes) and
  :func:`write_bondgraph_report` writes the figure and the equations (``frictionstage
  bondgraph --out DIR``);
* :func:`simulate_graph` integrates a derived model with located contact switches.

Shipped descriptions (:data:`BUILTIN_GRAPHS`): ``figure7`` (the thesis's Figure 7), ``stage``
(the 3-DOF stage of ``d77.m``), ``stage_exact`` (the true lever arm) and
``stage_tip_compliance`` (a lateral tip compliance in every contact bond).
"""

from frictionstage.bondgraph.bgt import from_bondgraphtools, to_bondgraphtools
from frictionstage.bondgraph.causality import (
    CausalConflictError,
    Causality,
    CausalityError,
    DerivativeCausalityError,
    assign_causality,
)
from frictionstage.bondgraph.codegen import (
    CompiledModel,
    compile_model,
    generate_energy_source,
    generate_guard_source,
    generate_rhs_source,
)
from frictionstage.bondgraph.derive import AlgebraicLoopError, DerivedModel, derive
from frictionstage.bondgraph.draw import draw_graph
from frictionstage.bondgraph.graph import BUILTIN_GRAPHS, BondGraph, load_graph
from frictionstage.bondgraph.report import (
    equations_latex,
    equations_markdown,
    readable_equations,
    write_bondgraph_report,
)
from frictionstage.bondgraph.run import GraphRun, simulate_graph
from frictionstage.bondgraph.symbols import GraphError

__all__ = [
    "BUILTIN_GRAPHS",
    "AlgebraicLoopError",
    "BondGraph",
    "CausalConflictError",
    "Causality",
    "CausalityError",
    "CompiledModel",
    "DerivativeCausalityError",
    "DerivedModel",
    "GraphError",
    "GraphRun",
    "assign_causality",
    "compile_model",
    "derive",
    "draw_graph",
    "equations_latex",
    "equations_markdown",
    "from_bondgraphtools",
    "generate_energy_source",
    "generate_guard_source",
    "generate_rhs_source",
    "load_graph",
    "readable_equations",
    "simulate_graph",
    "to_bondgraphtools",
    "write_bondgraph_report",
]
