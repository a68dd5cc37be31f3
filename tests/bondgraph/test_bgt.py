"""BondGraphTools interop for the linear parts (skipped without the optional package)."""

import pytest
import sympy as sp

bgt = pytest.importorskip("BondGraphTools")

from frictionstage.bondgraph import (  # noqa: E402
    GraphError,
    derive,
    from_bondgraphtools,
    load_graph,
    to_bondgraphtools,
)

ELEMENT = ["e1", "TF1", "1_v1", "Ma1", "Cm1", "ba1"]


def test_exported_element_has_our_equations():
    g = load_graph("figure7")
    model = to_bondgraphtools(g, ELEMENT, name="element")
    rel = model.constitutive_relations
    S = g.ns.symbols
    x0, x1, dx0, dx1, u0 = sp.symbols("x_0 x_1 dx_0 dx_1 u_0")
    # BondGraphTools' states are p = Ma v and q = Cm Fcm, its input u_0 is e_1_1
    ours = derive("figure7")
    v_rate = ours.in_mode(ours.rates[ours.state_index("v1")], [0])
    f_rate = ours.rates[ours.state_index("Fcm1")]
    sub = {S["v1"]: x0 / S["Ma"], S["Fcm1"]: x1 / S["Cm"], S["e_1_1"]: u0}
    want = [dx0 - S["Ma"] * v_rate.xreplace(sub), dx1 - S["Cm"] * f_rate.xreplace(sub)]
    # the element is cut from the tripod: drop the tip force F1 (zero out of contact)
    assert len(rel) == 2
    for r, w in zip(rel, want, strict=True):
        assert sp.simplify(r - w) == 0


def test_round_trip_through_a_bondgraphtools_file(tmp_path, thesis):
    g = load_graph("figure7")
    values = dict(zip(g.parameter_names(), g.parameter_values(thesis), strict=True))
    model = to_bondgraphtools(g, ELEMENT, name="element", values=values)
    path = tmp_path / "element.bg"
    bgt.save(model, str(path))
    back = derive(from_bondgraphtools(bgt.load(str(path))))
    assert back.state_names == ("p_Ma1", "q_Cm1")
    vals = dict(zip(back.parameter_names, back.parameter_values(thesis), strict=True))
    sub = {back.graph.ns.symbols[k]: v for k, v in vals.items()}
    p, q, u = (back.graph.ns.symbols[n] for n in ("p_Ma1", "q_Cm1", "u_e1"))
    assert sp.expand(back.rates[0].xreplace(sub) - (8 * u - 3e4 * p - 5e7 * q)) == 0
    assert sp.expand(back.rates[1].xreplace(sub) - 10 * p) == 0


def test_what_bondgraphtools_cannot_take_is_named():
    g = load_graph("figure7")
    with pytest.raises(GraphError, match="no MTF .*'J'"):
        to_bondgraphtools(g, ELEMENT + ["J"])
    with pytest.raises(GraphError, match="R 'Rc'"):
        to_bondgraphtools(g, ["Rc", "1_dvx", "1_dvy"])
    with pytest.raises(GraphError, match="switched"):
        to_bondgraphtools(g, ["0_z", "Cz", "1_sz", "vsz", "Msg", "fp"])
