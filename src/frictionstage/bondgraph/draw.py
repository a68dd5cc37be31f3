"""Draw a bond graph: nodes, bonds with their numbers, half-arrows and causal strokes.

Conventions of the drawing (as in the bond-graph literature and the thesis's Figure 7):

* the half-arrow (a barb on one side) sits at the bond's head: the direction of positive
  power ``e f``;
* the causal stroke is the short bar across the end that *receives* the effort (the other
  end decides it): a stroke at an I means integral causality, at a C's far end likewise;
* dashed bonds are switched (contact) bonds, labelled with their switch ``sigma_j``;
  dotted bonds lead to flow detectors (zero effort, no power);
* the small blue numbers are the bond numbers of the equations (``e12``, ``f12``).

Every bond's artists carry SVG ids (``bond-<n>``, ``halfarrow-<n>``, ``stroke-<n>``,
``bondlabel-<n>``), and every node ``node-<name>``, so a drawing can be checked.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from frictionstage.bondgraph.causality import Causality, assign_causality
from frictionstage.bondgraph.graph import Bond, BondGraph

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["draw_graph", "layout"]

_FONT = 8.5
_CHAR = 0.105  # width of a label character in layout units at the drawing scale
_UNIT_IN = 0.62  # inches per layout unit


def layout(graph: BondGraph) -> dict[str, tuple[float, float]]:
    """Node positions: the description's ``pos``, else a layered layout from the sources."""
    pos = {n: el.pos for n, el in graph.nodes.items() if el.pos is not None}
    missing = [n for n in graph.nodes if n not in pos]
    if not missing:
        return pos  # type: ignore[return-value]
    adj: dict[str, list[str]] = {n: [] for n in graph.nodes}
    for b in graph.bonds:
        adj[b.tail].append(b.head)
        adj[b.head].append(b.tail)
    depth: dict[str, int] = {}
    roots = [n for n, el in graph.nodes.items() if el.role == "source"] or [next(iter(graph.nodes))]
    queue = deque(roots)
    for r in roots:
        depth[r] = 0
    while queue:
        n = queue.popleft()
        for m in adj[n]:
            if m not in depth:
                depth[m] = depth[n] + 1
                queue.append(m)
    for n in graph.nodes:
        depth.setdefault(n, 0)
    rows: dict[int, int] = {}
    for n in graph.nodes:
        if n in pos:
            continue
        k = depth[n]
        pos[n] = (3.2 * k, -1.6 * rows.get(k, 0))
        rows[k] = rows.get(k, 0) + 1
    return pos  # type: ignore[return-value]


def _half_size(label: str) -> tuple[float, float]:
    return 0.5 * _CHAR * len(label) + 0.12, 0.28


def _clip(p: np.ndarray, u: np.ndarray, size: tuple[float, float]) -> np.ndarray:
    """Move from the node centre ``p`` along ``u`` to the edge of its label box."""
    w, h = size
    tx = w / abs(u[0]) if abs(u[0]) > 1e-9 else math.inf
    ty = h / abs(u[1]) if abs(u[1]) > 1e-9 else math.inf
    return p + u * min(tx, ty)


#: Label colour of a node by its role.
_ROLE_COLORS = {
    "junction": "#222222",
    "transformer": "#7a3b00",
    "storage": "#00397a",
    "resistor": "#7a0040",
    "source": "#2f6b00",
    "detector": "#555555",
}
_BARB = 0.32  # half-arrow barb length, layout units
_STROKE = 0.24  # half-length of a causal stroke, layout units


def _draw_nodes(
    ax: Axes, graph: BondGraph, pos: dict[str, np.ndarray], labels: dict[str, str]
) -> None:
    """Each node's label at its position, coloured by its role (SVG id ``node-<name>``)."""
    for name, el in graph.nodes.items():
        color = _ROLE_COLORS[el.role]
        t = ax.text(
            *pos[name],
            labels[name],
            ha="center",
            va="center",
            fontsize=_FONT,
            color=color,
            fontweight="bold" if el.kind in ("0", "1") else "normal",
            zorder=3,
        )
        t.set_gid(f"node-{name}")


def _draw_bond(
    ax: Axes,
    graph: BondGraph,
    bond: Bond,
    ends: tuple[np.ndarray, np.ndarray],
    u: np.ndarray,
    stroke_at_head: bool,
) -> None:
    """One bond from ``ends`` (tail, head; on the nodes' label boxes) along the unit vector
    ``u``: its line, half-arrow, causal stroke, number and switch label."""
    a, c = ends
    n = np.array([-u[1], u[0]])
    detector = graph.nodes[bond.head].kind == "Df" or graph.nodes[bond.tail].kind == "Df"
    style = "--" if bond.switch else (":" if detector else "-")
    (line,) = ax.plot([a[0], c[0]], [a[1], c[1]], style, color="black", lw=0.9, zorder=2)
    line.set_gid(f"bond-{bond.number}")
    tip = c
    back = tip - u * _BARB + n * _BARB * 0.55
    (ha,) = ax.plot([tip[0], back[0]], [tip[1], back[1]], "-", color="black", lw=0.9, zorder=2)
    ha.set_gid(f"halfarrow-{bond.number}")
    end = c if stroke_at_head else a
    s0, s1 = end + n * _STROKE, end - n * _STROKE
    (st,) = ax.plot([s0[0], s1[0]], [s0[1], s1[1]], "-", color="#c00000", lw=1.4, zorder=2)
    st.set_gid(f"stroke-{bond.number}")
    mid = 0.5 * (a + c)
    off = -n * 0.24
    tl = ax.text(
        *(mid + off),
        str(bond.number),
        ha="center",
        va="center",
        fontsize=_FONT - 2,
        color="#0050c8",
        zorder=4,
    )
    tl.set_gid(f"bondlabel-{bond.number}")
    if bond.switch:
        sl = ax.text(
            *(mid + n * 0.3),
            graph.latex_name(bond.switch),
            ha="center",
            va="center",
            fontsize=_FONT - 2.5,
            color="#777777",
            zorder=4,
        )
        sl.set_gid(f"switchlabel-{bond.number}")


def _draw_key(ax: Axes, title: str, x0: float, y0: float, y1: float) -> None:
    """The key to the drawing's conventions at the bottom left, the title at the top left."""
    ax.text(
        x0 + 0.2,
        y0 + 0.35,
        "half-arrow: positive power direction; red stroke: the end that receives the effort "
        "(causality); dashed: switched contact bond; dotted: flow detector (displacement "
        "state); blue: bond numbers (e<n>, f<n> in the equations)",
        fontsize=_FONT - 1.5,
        color="#444444",
        ha="left",
        va="bottom",
    )
    ax.text(
        x0 + 0.2,
        y1 - 0.3,
        title,
        fontsize=_FONT + 3,
        ha="left",
        va="top",
    )


def draw_graph(
    graph: BondGraph, causality: Causality | None = None, *, title: str | None = None
) -> Figure:
    """Draw ``graph`` (with its causality; assigned if not given) and return the figure.

    Parameters
    ----------
    graph : BondGraph
    causality : Causality, optional
    title : str, optional
        Default: the graph's title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    causality = causality or assign_causality(graph)
    pos = {k: np.asarray(v, dtype=float) for k, v in layout(graph).items()}
    labels = {n: el.label() for n, el in graph.nodes.items()}
    sizes = {
        n: (0.3, 0.3) if el.kind in ("0", "1") else _half_size(labels[n])
        for n, el in graph.nodes.items()
    }
    xs = np.array([p[0] for p in pos.values()])
    ys = np.array([p[1] for p in pos.values()])
    x0, x1 = xs.min() - 1.5, xs.max() + 2.0
    y0, y1 = ys.min() - 2.2, ys.max() + 1.6
    fig = Figure(figsize=(max(6.0, (x1 - x0) * _UNIT_IN), max(4.0, (y1 - y0) * _UNIT_IN)))
    ax = fig.add_axes((0.01, 0.01, 0.98, 0.98))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_gid("bondgraph")
    _draw_nodes(ax, graph, pos, labels)
    for k, b in enumerate(graph.bonds):
        pa, pb = pos[b.tail], pos[b.head]
        d = pb - pa
        length = float(np.hypot(*d))
        if length < 1e-9:
            continue
        u = d / length
        ends = (_clip(pa, u, sizes[b.tail]), _clip(pb, -u, sizes[b.head]))
        _draw_bond(ax, graph, b, ends, u, causality.stroke_end(k) == "head")
    _draw_key(ax, title if title is not None else graph.title, x0, y0, y1)
    return fig
