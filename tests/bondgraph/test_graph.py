"""Reading bond-graph descriptions: repetition, extension, parameters, clear errors."""

import pytest

from frictionstage.bondgraph import BUILTIN_GRAPHS, GraphError, load_graph
from frictionstage.params import ParameterError


def _element_graph(**changes):
    data = {
        "name": "element",
        "parameters": {
            "Ma": "element_mass",
            "Cm": "element_compliance",
            "ba": 3000.0,
            "N": "transformer_modulus",
        },
        "node": [
            {"name": "e", "kind": "Se", "input": "e_1_1"},
            {"name": "TF", "kind": "TF", "ports_a": ["mech"], "ports_b": ["elec"], "modulus": "N"},
            {"name": "1", "kind": "1"},
            {"name": "M", "kind": "I", "mass": "Ma", "state": "v"},
            {"name": "C", "kind": "C", "compliance": "Cm", "state": "F"},
            {"name": "R", "kind": "R", "resistance": "ba"},
        ],
        "bond": [
            {"from": "e", "to": "TF.elec"},
            {"from": "TF.mech", "to": "1"},
            {"from": "1", "to": "M"},
            {"from": "1", "to": "C"},
            {"from": "1", "to": "R"},
        ],
    }
    data.update(changes)
    return data


@pytest.mark.parametrize("name", BUILTIN_GRAPHS)
def test_builtin_graphs_load(name):
    g = load_graph(name)
    assert g.nodes and g.bonds
    assert all(b.number == k + 1 for k, b in enumerate(g.bonds))


def test_repetition_builds_the_stage():
    g = load_graph("stage")
    assert sum(el.kind == "I" for el in g.nodes.values()) == 9 + 3  # elements + stage
    assert sum(el.kind == "MTF" for el in g.nodes.values()) == 6  # J_j and T_j
    assert sum(b.switch is not None for b in g.bonds) == 3 * 6
    assert [s.name for s in g.switches] == ["contact1", "contact2", "contact3"]
    assert len(g.bonds) == 121


def test_extends_removes_and_adds():
    base = load_graph("stage")
    tip = load_graph("stage_tip_compliance")
    assert len(tip.nodes) == len(base.nodes) + 6 * 4
    assert len(tip.bonds) == len(base.bonds) - 6 + 6 * 5
    assert "k_tip" in tip.parameter_names() and "k_tip" not in base.parameter_names()


def test_parameter_values_and_overrides(thesis):
    g = load_graph(_element_graph())
    values = dict(zip(g.parameter_names(), g.parameter_values(thesis), strict=True))
    assert values == {"Ma": 0.1, "Cm": 2e-8, "ba": 3000.0, "N": 8.0}
    assert g.parameter_values(thesis, ba=10.0)[2] == 10.0
    with pytest.raises(GraphError, match="unknown parameter"):
        g.parameter_values(thesis, nope=1.0)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"node": [{"name": "x", "kind": "Q"}]}, "unknown kind 'Q'"),
        ({"parameters": {"Ma": "no_such_field"}}, "unknown source 'no_such_field'"),
    ],
)
def test_bad_descriptions_name_the_problem(change, message):
    with pytest.raises(GraphError, match=message):
        load_graph(_element_graph(**change))


def test_unknown_name_in_a_law_names_the_element():
    data = _element_graph()
    data["node"][5] = {"name": "R", "kind": "R", "resistance": "ba*zeta"}
    with pytest.raises(GraphError, match="R 'R'.*unknown name 'zeta'"):
        load_graph(data)


def test_bond_errors_name_the_bond():
    data = _element_graph()
    data["bond"][0] = {"from": "e", "to": "TF.nope"}
    with pytest.raises(GraphError, match="bond 1 .*no port 'nope'"):
        load_graph(data)
    data = _element_graph()
    data["bond"].append({"from": "1", "to": "M"})
    with pytest.raises(GraphError, match="port .* more than one bond"):
        load_graph(data)
    data = _element_graph()
    data["bond"][2]["switch"] = "contact9"
    with pytest.raises(GraphError, match="unknown switch 'contact9'"):
        load_graph(data)


def test_graph_errors_are_parameter_errors():
    # the command line reports them as bad input, in one line
    assert issubclass(GraphError, ParameterError)


def test_sympy_names_are_shadowed():
    # I, N, E and S are sympy objects; here they are plain parameters
    data = _element_graph()
    data["parameters"]["I"] = "stage_inertia"
    data["node"][3]["mass"] = "Ma + 0*I"
    g = load_graph(data)
    assert "I" in g.parameter_names()
