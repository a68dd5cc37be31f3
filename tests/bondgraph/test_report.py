"""The drawing, the equations document and the command line."""

import re

import pytest

from frictionstage.bondgraph import load_graph, write_bondgraph_report
from frictionstage.cli import main


@pytest.fixture(scope="module")
def figure7_report(tmp_path_factory):
    return write_bondgraph_report(tmp_path_factory.mktemp("fig7"), "figure7")


def test_figure_has_every_bond_with_number_arrow_and_stroke(figure7_report):
    g = load_graph("figure7")
    svg = figure7_report["svg"].read_text()
    n = len(g.bonds)
    for kind in ("bond", "halfarrow", "stroke", "bondlabel"):
        ids = set(re.findall(rf'id="{kind}-(\d+)"', svg))
        assert ids == {str(k) for k in range(1, n + 1)}, kind
    assert len(re.findall(r'id="switchlabel-\d+"', svg)) == sum(bool(b.switch) for b in g.bonds)
    for name in ("MTF:J", "R:Rc(Fcz)", "C:1/kz", "Se:e1(t)"):
        assert name in svg
    png = figure7_report["png"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000


def test_equations_carry_the_thesis_numbers(figure7_report):
    md = figure7_report["markdown"].read_text()
    for number in range(8, 25):
        assert f"\\tag{{{number}}}" in md
    assert r"M_s \frac{d v_{sx}}{dt} = - b_s v_{sx} + \sigma_{1} f_{x} \tag{8}" in md
    tex = figure7_report["latex"].read_text()
    assert tex.startswith(r"\documentclass") and r"\end{document}" in tex
    assert "def rhs_figure7(t, y, mode, e, par, out):" in figure7_report["python"].read_text()


def test_cli_writes_the_stage_report(tmp_path, capsys):
    out = tmp_path / "bg"
    assert main(["bondgraph", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "stage_bondgraph.svg" in printed
    md = (out / "stage_equations.md").read_text()
    for number in (25, 26, 27, 28, 31, 39, 40, 48, 49, 51, 52, 57, 58, 62, 63, 65, 66):
        assert f"\\tag{{{number}}}" in md
    svg = (out / "stage_bondgraph.svg").read_text()
    assert len(set(re.findall(r'id="stroke-(\d+)"', svg))) == len(load_graph("stage").bonds)


def test_cli_rejects_an_unknown_graph(tmp_path, capsys):
    assert main(["bondgraph", "--out", str(tmp_path / "x"), "--graph", "nope"]) == 2
    assert "neither a file nor a built-in graph" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_a_toml_file_is_a_graph(tmp_path):
    path = tmp_path / "rc.toml"
    path.write_text(
        'name = "rc"\n[parameters]\nR = 2.0\nC = 1e-3\n'
        '[[node]]\nname = "E"\nkind = "Se"\ninput = "e_1_1"\n'
        '[[node]]\nname = "1"\nkind = "1"\n'
        '[[node]]\nname = "R"\nkind = "R"\nresistance = "R"\n'
        '[[node]]\nname = "C"\nkind = "C"\ncompliance = "C"\nstate = "F"\n'
        '[[bond]]\nfrom = "E"\nto = "1"\n[[bond]]\nfrom = "1"\nto = "R"\n'
        '[[bond]]\nfrom = "1"\nto = "C"\n'
    )
    paths = write_bondgraph_report(tmp_path / "out", path)
    assert "frac{d F}{dt}" in paths["markdown"].read_text()
