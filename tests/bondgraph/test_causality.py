"""Causality: SCAP, and conflicts reported with the elements involved."""

import numpy as np
import pytest
import sympy as sp

from frictionstage.bondgraph import (
    AlgebraicLoopError,
    CausalConflictError,
    DerivativeCausalityError,
    assign_causality,
    derive,
    load_graph,
)
from frictionstage.bondgraph.graph import _read


def _graph(nodes, bonds, parameters=None):
    return load_graph(
        {
            "name": "test",
            "parameters": parameters or {"R1": 1.0, "R2": 2.0, "R3": 3.0, "L": 1.0, "C": 1.0},
            "node": nodes,
            "bond": bonds,
        }
    )


def test_thesis_graphs_have_integral_causality_everywhere():
    for name in ("figure7", "stage"):
        g = load_graph(name)
        c = assign_causality(g)
        for k, b in enumerate(g.bonds):
            for end, node in (("tail", b.tail), ("head", b.head)):
                el = g.nodes[node]
                if el.kind == "I":  # integral: the I receives the effort (stroke at the I)
                    assert c.stroke_end(k) == end
                if el.kind == "C":  # integral: the C decides the effort
                    assert c.effort_writer[k] == end


def test_figure7_with_its_electrical_capacitance_is_in_derivative_causality():
    # Figure 7 draws Ce across the voltage source; the thesis's equations leave it out
    data, _ = _read("figure7")
    data["parameters"]["Ce"] = 1e-7
    data["node"].append({"name": "0_e1", "kind": "0"})
    data["node"].append({"name": "Ce1", "kind": "C", "compliance": "Ce", "state": "q_e1"})
    data["bond"] = [b for b in data["bond"] if b.get("from") != "e{i}"]
    data["bond"] += [
        {"for": {"i": [2, 3]}, "from": "e{i}", "to": "TF{i}.elec"},
        {"from": "e1", "to": "0_e1"},
        {"from": "0_e1", "to": "Ce1"},
        {"from": "0_e1", "to": "TF1.elec"},
    ]
    with pytest.raises(DerivativeCausalityError) as err:
        assign_causality(load_graph(data))
    assert err.value.elements[:2] == ("Ce1", "e1")
    assert "derivative causality on C 'Ce1'" in str(err.value)
    assert "Se 'e1'" in str(err.value) and "'0_e1'" in str(err.value)


def test_two_rigidly_coupled_masses_name_both():
    nodes = [
        {"name": "F", "kind": "Se", "effort": 1.0},
        {"name": "1", "kind": "1"},
        {"name": "M1", "kind": "I", "mass": "L", "state": "v1"},
        {"name": "M2", "kind": "I", "mass": "L", "state": "v2"},
    ]
    bonds = [{"from": "F", "to": "1"}, {"from": "1", "to": "M1"}, {"from": "1", "to": "M2"}]
    with pytest.raises(DerivativeCausalityError) as err:
        assign_causality(_graph(nodes, bonds))
    assert set(err.value.elements[:2]) == {"M1", "M2"}


def test_two_effort_sources_on_a_0_junction_conflict():
    nodes = [
        {"name": "E1", "kind": "Se", "effort": 1.0},
        {"name": "E2", "kind": "Se", "effort": 2.0},
        {"name": "0", "kind": "0"},
        {"name": "R", "kind": "R", "resistance": "R1"},
    ]
    bonds = [{"from": "E1", "to": "0"}, {"from": "E2", "to": "0"}, {"from": "0", "to": "R"}]
    with pytest.raises(CausalConflictError) as err:
        assign_causality(_graph(nodes, bonds))
    assert "0-junction '0'" in str(err.value)
    assert {"E1", "E2", "0"} <= set(err.value.elements)


def test_nonlinear_resistor_forced_into_conductance_conflicts():
    nodes = [
        {"name": "E", "kind": "Se", "effort": 1.0},
        {"name": "0", "kind": "0"},
        {"name": "Rn", "kind": "R", "effort": "R1*f**3"},
    ]
    bonds = [{"from": "E", "to": "0"}, {"from": "0", "to": "Rn"}]
    with pytest.raises(CausalConflictError) as err:
        assign_causality(_graph(nodes, bonds))
    assert "Rn" in err.value.elements


def _resistor_ladder(law3="resistance"):
    # Se - 1a(R1) - 0(R2) - 1b(R3, I): R1 and R2 close an algebraic loop
    r2 = {"name": "R2", "kind": "R", "resistance": "R2"}
    if law3 != "resistance":
        r2 = {"name": "R2", "kind": "R", "effort": "R2*f**3"}
    nodes = [
        {"name": "E", "kind": "Se", "input": "u"},
        {"name": "1a", "kind": "1"},
        {"name": "R1", "kind": "R", "resistance": "R1"},
        {"name": "0", "kind": "0"},
        r2,
        {"name": "1b", "kind": "1"},
        {"name": "R3", "kind": "R", "resistance": "R3"},
        {"name": "M", "kind": "I", "mass": "L", "state": "v"},
    ]
    bonds = [
        {"from": "E", "to": "1a"},
        {"from": "1a", "to": "R1"},
        {"from": "1a", "to": "0"},
        {"from": "0", "to": "R2"},
        {"from": "0", "to": "1b"},
        {"from": "1b", "to": "R3"},
        {"from": "1b", "to": "M"},
    ]
    return _graph(nodes, bonds)


def test_linear_algebraic_loop_is_solved():
    d = derive(_resistor_ladder())
    assert d.solved_loops and set(d.solved_loops[0]) >= {"R1", "R2"}
    S = d.graph.ns.symbols
    u, v, R1, R2, R3, L = (S[n] for n in ("u", "v", "R1", "R2", "R3", "L"))
    # by hand: the node voltage e0 = (u/R1 - v) / (1/R1 + 1/R2)
    e0 = (u / R1 - v) / (1 / R1 + 1 / R2)
    assert sp.simplify(d.rates[0] - (e0 - R3 * v) / L) == 0


def test_unsolvable_loops_name_their_elements():
    with pytest.raises(AlgebraicLoopError) as err:
        derive(_resistor_ladder("cubic"))
    assert {"R1", "R2"} <= set(err.value.elements)
    with pytest.raises(AlgebraicLoopError) as err:
        derive("stage_tip_compliance", algebraic_loops="error")
    assert "Rc1" in err.value.elements or "Rc2" in err.value.elements


def test_arbitrary_resistor_choices_are_reported():
    c = assign_causality(_resistor_ladder())
    assert c.arbitrary  # SCAP step 3 was needed
    assert np.all([w in ("tail", "head") for w in c.effort_writer])
