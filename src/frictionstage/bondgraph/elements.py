"""Bond-graph elements: what each kind of node is, its causal options and its equations.

Sign conventions (one place for all of them)
--------------------------------------------
A bond's half-arrow points from its *tail* to its *head*: ``e f > 0`` means power flowing
that way.  At a node, a bond is *into* the node when its head is there.

* 1-port elements (Se, Sf, I, C, R, Df) see ``e`` and ``f_el = +f`` if the bond is into
  them, ``-f`` otherwise, so ``e f_el`` is the power they take in.
* 0-junction: all efforts equal, ``sum(+-f) = 0`` (+ for bonds into it); 1-junction: all
  flows equal, ``sum(+-e) = 0``.  Both conserve power identically.
* TF, MTF (ports ``a`` and ``b``, modulus ``M`` of shape ``len(b) x len(a)``):
  ``f_b = M f_a`` and ``e_a = M^T e_b``, the port variables signed in the direction "through
  the element from a to b" (+ for bonds into an a-port and out of a b-port).  Then
  ``e_a . f_a = e_b . f_b`` for any ``M``, also a state-dependent one (MTF).  Scalar TF of the
  thesis, ``F = N e`` and ``i = N v``: ``a`` the mechanical side, ``b`` the electrical,
  ``M = N``.
* GY (scalar, ports a and b): ``e_a = r f_b``, ``e_b = r f_a``, same signs as TF.
* Se sets the bond effort; Sf sets the flow *out of the source* (``f = F`` on a bond
  pointing away from it).  A Df (flow detector) sets a zero effort and integrates the flow
  it sees (a position sensor: no power, one displacement state).

Causality: an element "writes the effort" of a bond when its end of the bond decides the
effort (the other end decides the flow); the causal stroke sits at the other end.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import sympy as sp

# re-exported: _number was defined here (graph.py and older code import it from here)
from frictionstage.bondgraph.numeric import _number as _number
from frictionstage.bondgraph.numeric import _position
from frictionstage.bondgraph.symbols import GraphError, Namespace

__all__ = [
    "ELEMENT_KINDS",
    "Element",
    "StateInfo",
    "make_element",
]

COMMON_KEYS = frozenset({"name", "kind", "tag", "pos", "label", "signals", "doc"})


@dataclass(frozen=True)
class StateInfo:
    """One state of the model, owned by a storage element or a flow integrator.

    Attributes
    ----------
    name : str
        State name (``vx``, ``Fcz1`` ...).
    symbol : sympy.Symbol
    element : str
        The element owning it.
    variable : str
        ``flow`` (co-energy of an I), ``momentum``, ``effort`` (co-energy of a C),
        ``displacement`` or ``integral`` (a Df's integral of its flow, not an energy state).
    scale : float or None
        A typical magnitude (for absolute tolerances), in the state's unit.
    """

    name: str
    symbol: sp.Symbol
    element: str
    variable: str
    scale: float | None


class Element:
    """Base of all node kinds.

    Subclasses define ``kind``, ``role`` (``source``, ``storage``, ``resistor``,
    ``junction``, ``transformer``, ``detector``), the keys they accept, their ports, the
    causal patterns they allow (for each terminal, does this node write the effort?), and
    :meth:`constitute`, which writes their equations through a derivation context.
    """

    kind: ClassVar[str] = ""
    role: ClassVar[str] = ""
    keys: ClassVar[frozenset[str]] = frozenset()
    #: Is this part of the power-continuous junction structure (0, 1, TF, MTF, GY)?
    structure: ClassVar[bool] = False

    def __init__(self, name: str, spec: dict[str, Any], ns: Namespace) -> None:
        self.name = name
        self.where = f"{self.kind} {name!r}"
        unknown = set(spec) - COMMON_KEYS - self.keys
        if unknown:
            valid = ", ".join(sorted((COMMON_KEYS | self.keys) - {"name", "kind"}))
            raise GraphError(f"{self.where}: unknown key(s) {sorted(unknown)}; valid: {valid}")
        self.tag: str | None = spec.get("tag")
        self.doc: str = spec.get("doc", "")
        self.pos: tuple[float, float] | None = _position(spec.get("pos"), self.where)
        self.label_text: str | None = spec.get("label")
        self.signals: dict[str, tuple[sp.Symbol, str]] = {}
        for local, ref in (spec.get("signals") or {}).items():
            if not isinstance(ref, str) or ref[:2] not in ("e:", "f:"):
                raise GraphError(
                    f"{self.where}: signal {local!r} must be 'e:<node>[.port]' or "
                    f"'f:<node>[.port]', got {ref!r}"
                )
            self.signals[local] = (sp.Dummy(local, real=True), ref)
        self.states: list[StateInfo] = []

    # ---------------------------------------------------------------- construction helpers
    def _local(self, extra: dict[str, sp.Expr] | None = None) -> dict[str, sp.Expr]:
        names = {k: v[0] for k, v in self.signals.items()}
        if extra:
            names.update(extra)
        return names

    def _parse(self, ns: Namespace, text: object, what: str, **kw: Any) -> sp.Expr:
        return ns.parse(text, f"{self.where}: {what}", **kw)

    def _state(self, ns: Namespace, spec: dict, variable: str) -> sp.Symbol:
        name = spec.get("state")
        if not name:
            raise GraphError(f"{self.where}: needs a 'state' name")
        sym = ns.claim_state(name, where=self.where)
        scale = spec.get("scale")
        self.states.append(StateInfo(name, sym, self.name, variable, scale))
        return sym

    # ---------------------------------------------------------------- interface
    def ports(self) -> tuple[str, ...] | None:
        """Port names, or None for a junction (any number of bonds, unnamed)."""
        return ("",)

    def patterns(self, terms: list) -> list[tuple[bool, ...]]:
        """Allowed causal patterns over ``terms`` (True: this node writes that effort)."""
        raise NotImplementedError

    def preferred(self, terms: list) -> tuple[bool, ...] | None:
        """The pattern SCAP chooses when it must (integral causality, resistance form)."""
        return None

    def constitute(self, ctx) -> None:
        """Write this node's equations (see :class:`~frictionstage.bondgraph.derive`)."""
        raise NotImplementedError

    def energy(self) -> sp.Expr:
        """Stored energy [J] (storage elements only)."""
        return sp.Integer(0)

    def label(self) -> str:
        """Short label for drawings: ``kind:name`` or the description's ``label``."""
        return self.label_text or f"{self.kind}:{self.name}"

    def parameters_only(self, expr: sp.Expr, ns: Namespace) -> bool:
        return all(ns.kind_of(s) in ("parameter", "constant") for s in expr.free_symbols)


def _sigma_in(ctx, term) -> int:
    """+1 if the bond of ``term`` points into this node, -1 otherwise."""
    return 1 if ctx.into(term) else -1


# ====================================================================================== sources
class EffortSource(Element):
    """Se: imposes an effort, an input (``input = "e_1_1"``) or an expression (modulated)."""

    kind = "Se"
    role = "source"
    keys = frozenset({"input", "effort"})

    def __init__(self, name, spec, ns):
        super().__init__(name, spec, ns)
        self.value = _source_value(self, spec, ns, "effort")

    def patterns(self, terms):
        return [(True,)]

    def constitute(self, ctx):
        term = ctx.terms[0]
        ctx.set_e(term, ctx.resolve(self.value))

    def label(self):
        return self.label_text or f"Se:{self.name}"


class FlowSource(Element):
    """Sf: imposes the flow out of the source, an input or an expression."""

    kind = "Sf"
    role = "source"
    keys = frozenset({"input", "flow"})

    def __init__(self, name, spec, ns):
        super().__init__(name, spec, ns)
        self.value = _source_value(self, spec, ns, "flow")

    def patterns(self, terms):
        return [(False,)]

    def constitute(self, ctx):
        term = ctx.terms[0]
        ctx.set_f(term, -_sigma_in(ctx, term) * ctx.resolve(self.value))


def _source_value(el: Element, spec: dict, ns: Namespace, key: str) -> sp.Expr:
    if ("input" in spec) == (key in spec):
        raise GraphError(f"{el.where}: give exactly one of 'input' (a name) or {key!r}")
    if "input" in spec:
        return ns.add(spec["input"], "input", where=el.where)
    return el._parse(
        ns,
        spec[key],
        key,
        local=el._local(),
        allow=("parameter", "constant", "state", "time", "input"),
    )


class FlowDetector(Element):
    """Df: a flow detector on an activated bond (zero effort); integrates the flow it sees.

    Gives the displacement states that are not energy states: the element elongations
    ``z`` and the stage pose ``(x, y, theta)`` of ``d77.m``.
    """

    kind = "Df"
    role = "detector"
    keys = frozenset({"state", "scale"})

    def __init__(self, name, spec, ns):
        super().__init__(name, spec, ns)
        self.q = self._state(ns, spec, "integral")

    def patterns(self, terms):
        return [(True,)]

    def constitute(self, ctx):
        term = ctx.terms[0]
        ctx.set_e(term, sp.Integer(0))
        ctx.rate(self.q, _sigma_in(ctx, term) * ctx.f(term))

    def label(self):
        return self.label_text or f"Df:{self.states[0].name}"


# ====================================================================================== storage
class Inertia(Element):
    """I: linear (``mass``) with the flow as state (as ``d77.m``) or the momentum; or
    nonlinear with ``flow = "<law in p>"`` and the momentum ``p`` as state."""

    kind = "I"
    role = "storage"
    keys = frozenset({"mass", "flow", "state", "state_variable", "scale"})

    def __init__(self, name, spec, ns):
        super().__init__(name, spec, ns)
        self.p_local = sp.Dummy("p", real=True)
        if ("mass" in spec) == ("flow" in spec):
            raise GraphError(f"{self.where}: give exactly one of 'mass' (linear) or 'flow' (law)")
        variable = spec.get("state_variable", "flow" if "mass" in spec else "momentum")
        if variable not in ("flow", "momentum"):
            raise GraphError(f"{self.where}: state_variable must be 'flow' or 'momentum'")
        if "flow" in spec and variable != "momentum":
            raise GraphError(f"{self.where}: a nonlinear law needs the momentum as state")
        self.variable = variable
        self.x = self._state(ns, spec, variable)
        if "mass" in spec:
            self.mass = self._parse(ns, spec["mass"], "mass", allow=("parameter", "constant"))
            self.law = self.x / self.mass if variable == "momentum" else None
        else:
            self.mass = None
            self.law = self._parse(
                ns,
                spec["flow"],
                "flow",
                local={"p": self.p_local},
                allow=("parameter", "constant"),
            ).xreplace({self.p_local: self.x})

    def patterns(self, terms):
        return [(False,), (True,)]  # integral, derivative

    def preferred(self, terms):
        return (False,)

    def constitute(self, ctx):
        term = ctx.terms[0]
        sig = _sigma_in(ctx, term)
        if self.variable == "flow":
            ctx.set_f(term, sig * self.x)
            ctx.rate(self.x, ctx.e(term) / self.mass)
        else:
            ctx.set_f(term, sig * self.law)
            ctx.rate(self.x, ctx.e(term))

    def energy(self):
        if self.variable == "flow":
            return self.mass * self.x**2 / 2
        p = sp.Dummy("p", real=True)
        return sp.integrate(self.law.xreplace({self.x: p}), (p, 0, self.x))

    def label(self):
        if self.label_text:
            return self.label_text
        return f"I:{self.mass}" if self.mass is not None else f"I:{self.name}"


class Compliance(Element):
    """C: linear (``compliance`` or ``stiffness``) with the effort as state (as ``d77.m``) or
    the displacement; or nonlinear with ``effort = "<law in q>"``."""

    kind = "C"
    role = "storage"
    keys = frozenset({"compliance", "stiffness", "effort", "state", "state_variable", "scale"})

    def __init__(self, name, spec, ns):
        super().__init__(name, spec, ns)
        given = [k for k in ("compliance", "stiffness", "effort") if k in spec]
        if len(given) != 1:
            raise GraphError(
                f"{self.where}: give exactly one of 'compliance', 'stiffness' (linear) or "
                f"'effort' (law), got {given}"
            )
        linear = given[0] != "effort"
        variable = spec.get("state_variable", "effort" if linear else "displacement")
        if variable not in ("effort", "displacement"):
            raise GraphError(f"{self.where}: state_variable must be 'effort' or 'displacement'")
        if not linear and variable != "displacement":
            raise GraphError(f"{self.where}: a nonlinear law needs the displacement as state")
        self.variable = variable
        self.x = self._state(ns, spec, variable)
        allow = ("parameter", "constant")
        if "compliance" in spec:
            self.compliance = self._parse(ns, spec["compliance"], "compliance", allow=allow)
            self.stiffness_text = None
        elif "stiffness" in spec:
            self.compliance = 1 / self._parse(ns, spec["stiffness"], "stiffness", allow=allow)
            self.stiffness_text = str(spec["stiffness"])
        else:
            self.compliance = None
            q = sp.Dummy("q", real=True)
            self.law = self._parse(
                ns, spec["effort"], "effort", local={"q": q}, allow=allow
            ).xreplace({q: self.x})
        if linear:
            self.law = self.x / self.compliance if variable == "displacement" else None

    def patterns(self, terms):
        return [(True,), (False,)]  # integral, derivative

    def preferred(self, terms):
        return (True,)

    def constitute(self, ctx):
        term = ctx.terms[0]
        f_el = _sigma_in(ctx, term) * ctx.f(term)
        if self.variable == "effort":
            ctx.set_e(term, self.x)
            ctx.rate(self.x, f_el / self.compliance)
        else:
            ctx.set_e(term, self.law)
            ctx.rate(self.x, f_el)

    def energy(self):
        if self.variable == "effort":
            return self.compliance * self.x**2 / 2
        q = sp.Dummy("q", real=True)
        return sp.integrate(self.law.xreplace({self.x: q}), (q, 0, self.x))

    def label(self):
        if self.label_text:
            return self.label_text
        if self.compliance is None:
            return f"C:{self.name}"
        if self.stiffness_text:
            return f"C:1/{self.stiffness_text}"
        return f"C:{self.compliance}"


# ====================================================================================== resistors
class Resistor(Element):
    """R: linear (``resistance``, possibly modulated by states or signals), nonlinear
    1-port (``effort = "<law in f>"``), or multiport (``ports``) with ``efforts`` per port
    (laws in ``f_<port>``) or the named law ``coulomb``.

    ``law = "coulomb"``: ``e_k = mu * normal * f_k / |f|`` (0 at ``f = 0``), isotropic over
    its ports (the thesis's Coulomb friction, equations 52-57, with ``normal`` the normal
    force, typically a signal ``e:<C of the contact>``).  It knows the closed-form solution
    of an algebraic loop that puts a linear resistance in series with it (its resolvent),
    which is how a compliant tip with a damper (sticking included) is derived.
    """

    kind = "R"
    role = "resistor"
    keys = frozenset({"resistance", "effort", "efforts", "ports", "law", "mu", "normal"})

    def __init__(self, name, spec, ns):
        super().__init__(name, spec, ns)
        self.port_names = tuple(spec.get("ports", ("",)))
        if not self.port_names or len(set(self.port_names)) != len(self.port_names):
            raise GraphError(f"{self.where}: ports must be distinct names")
        self.flow_locals = {p: sp.Dummy(f"f_{p}" if p else "f", real=True) for p in self.port_names}
        local_names = {(f"f_{p}" if p else "f"): s for p, s in self.flow_locals.items()}
        allow = ("parameter", "constant", "state", "time", "input")
        self.linear = False
        self.coulomb = False
        modes = [k for k in ("resistance", "effort", "efforts", "law") if k in spec]
        if len(modes) != 1:
            raise GraphError(
                f"{self.where}: give exactly one of 'resistance', 'effort', 'efforts' or "
                f"'law', got {modes}"
            )
        mode = modes[0]
        if mode in ("resistance", "effort") and len(self.port_names) != 1:
            raise GraphError(f"{self.where}: {mode!r} is for a 1-port R; use 'efforts' or 'law'")
        if mode == "resistance":
            self.linear = True
            self.resistance = self._parse(
                ns, spec["resistance"], "resistance", local=self._local(), allow=allow
            )
            self.laws = {"": self.resistance * self.flow_locals[""]}
        elif mode == "effort":
            self.laws = {
                "": self._parse(
                    ns, spec["effort"], "effort", local=self._local(local_names), allow=allow
                )
            }
        elif mode == "efforts":
            laws = spec["efforts"]
            if not isinstance(laws, dict) or set(laws) != set(self.port_names):
                raise GraphError(
                    f"{self.where}: 'efforts' needs one law per port {self.port_names}"
                )
            self.laws = {
                p: self._parse(
                    ns,
                    laws[p],
                    f"effort of port {p!r}",
                    local=self._local(local_names),
                    allow=allow,
                )
                for p in self.port_names
            }
        else:
            if spec["law"] != "coulomb":
                raise GraphError(f"{self.where}: unknown law {spec['law']!r}; known: coulomb")
            for key in ("mu", "normal"):
                if key not in spec:
                    raise GraphError(f"{self.where}: the coulomb law needs {key!r}")
            self.coulomb = True
            self.mu = self._parse(ns, spec["mu"], "mu", local=self._local(), allow=allow)
            self.normal = self._parse(
                ns, spec["normal"], "normal", local=self._local(), allow=allow
            )
            self.laws = None

    def ports(self):
        return self.port_names

    def patterns(self, terms):
        if self.linear:
            return [(True,), (False,)]  # resistance, conductance
        return [tuple(True for _ in terms)]

    def preferred(self, terms):
        return tuple(True for _ in terms)

    def constitute(self, ctx):
        terms = ctx.terms
        if self.linear and not ctx.writes_e(terms[0]):
            term = terms[0]
            ctx.set_f(term, _sigma_in(ctx, term) * ctx.e(term) / ctx.resolve(self.resistance))
            return
        flows = {p: _sigma_in(ctx, ctx.port(p)) * ctx.f(ctx.port(p)) for p in self.port_names}
        if self.coulomb:
            efforts = self.coulomb_efforts(ctx, flows)
        else:
            sub = {self.flow_locals[p]: flows[p] for p in self.port_names}
            efforts = {p: ctx.resolve(self.laws[p]).xreplace(sub) for p in self.port_names}
        for p in self.port_names:
            ctx.set_e(ctx.port(p), efforts[p])

    # ---------------------------------------------------------------- the Coulomb law
    def coulomb_efforts(self, ctx, flows: dict[str, sp.Expr]) -> dict[str, sp.Expr]:
        """``mu N f_k / |f|``, 0 at ``|f| = 0`` (the thesis code's 0/0 taken as 0)."""
        speed = ctx.define(
            f"{self.name}_slip",
            sp.sqrt(sum(flows[p] ** 2 for p in self.port_names)),
            role="slip speed",
        )
        mu_n = ctx.resolve(self.mu) * ctx.resolve(self.normal)
        return {
            p: sp.Piecewise((mu_n * flows[p] / speed, speed > 0), (0, True))
            for p in self.port_names
        }

    def resolvent(self, ctx, a: dict[str, sp.Expr], beta: sp.Expr):
        """Solve ``f = a - beta e``, ``e = law(f)`` for this R's flows and efforts.

        For the (set-valued) Coulomb law: slip if ``|a| > beta mu N`` with
        ``f = a (1 - beta mu N / |a|)``, ``e = mu N a / |a|``; otherwise stick, ``f = 0``,
        ``e = a / beta``.  Returns ``(flows, efforts)`` keyed by port.
        """
        if not self.coulomb:
            raise NotImplementedError
        mu_n = ctx.define(
            f"{self.name}_muN",
            ctx.resolve(self.mu) * ctx.resolve(self.normal),
            role="friction limit",
        )
        amag = ctx.define(
            f"{self.name}_drive", sp.sqrt(sum(v**2 for v in a.values())), role="driving slip"
        )
        slip = sp.And(amag > beta * mu_n, amag > 0)
        flows = {p: sp.Piecewise((a[p] * (1 - beta * mu_n / amag), slip), (0, True)) for p in a}
        efforts = {p: sp.Piecewise((mu_n * a[p] / amag, slip), (a[p] / beta, True)) for p in a}
        return flows, efforts

    def label(self):
        if self.label_text:
            return self.label_text
        if self.coulomb:
            return f"R:Coulomb {self.name}"
        if self.linear:
            return f"R:{self.resistance}"
        return f"R:{self.name}"


# ====================================================================================== 2-ports
class Transformer(Element):
    """TF (constant modulus) and MTF (modulus a function of states or signals).

    ``ports_a``/``ports_b`` name the two sides; ``modulus`` is a scalar, a list of rows
    (``len(b)`` rows of ``len(a)`` entries), or the name of a matrix parameter (``"J"``).
    """

    kind = "TF"
    role = "transformer"
    structure = True
    keys = frozenset({"ports_a", "ports_b", "modulus"})

    def __init__(self, name, spec, ns):
        super().__init__(name, spec, ns)
        self.ports_a = tuple(spec.get("ports_a", ("a",)))
        self.ports_b = tuple(spec.get("ports_b", ("b",)))
        allp = self.ports_a + self.ports_b
        if len(set(allp)) != len(allp) or not self.ports_a or not self.ports_b:
            raise GraphError(f"{self.where}: ports_a and ports_b must be distinct, non-empty")
        if "modulus" not in spec:
            raise GraphError(f"{self.where}: needs a 'modulus'")
        allow = (
            ("parameter", "constant")
            if self.kind == "TF"
            else ("parameter", "constant", "state", "time", "input")
        )
        self.modulus = _matrix(
            self, ns, spec["modulus"], len(self.ports_b), len(self.ports_a), allow
        )
        self.modulus_text = spec["modulus"] if isinstance(spec["modulus"], str) else None

    def ports(self):
        return self.ports_a + self.ports_b

    def patterns(self, terms):
        na = len(self.ports_a)
        forward = tuple(i < na for i in range(len(terms)))
        out = [forward]
        if self.modulus.shape[0] == self.modulus.shape[1]:
            out.append(tuple(not v for v in forward))
        return out

    def constitute(self, ctx):
        a_terms = [ctx.port(p) for p in self.ports_a]
        b_terms = [ctx.port(p) for p in self.ports_b]
        sig_a = [_sigma_in(ctx, t) for t in a_terms]
        sig_b = [-_sigma_in(ctx, t) for t in b_terms]
        M = self.modulus.applyfunc(ctx.resolve)
        if ctx.writes_e(a_terms[0]):  # forward: flows in at a, efforts in at b
            f_a = sp.Matrix([s * ctx.f(t) for s, t in zip(sig_a, a_terms, strict=True)])
            f_b = M * f_a
            e_b = sp.Matrix([ctx.e(t) for t in b_terms])
            e_a = M.T * e_b
            for s, t, v in zip(sig_b, b_terms, f_b, strict=True):
                ctx.set_f(t, s * v)
            for t, v in zip(a_terms, e_a, strict=True):
                ctx.set_e(t, v)
        else:
            Minv = M.inv() if M.shape != (1, 1) else sp.Matrix([[1 / M[0, 0]]])
            f_b = sp.Matrix([s * ctx.f(t) for s, t in zip(sig_b, b_terms, strict=True)])
            f_a = Minv * f_b
            e_a = sp.Matrix([ctx.e(t) for t in a_terms])
            e_b = Minv.T * e_a
            for s, t, v in zip(sig_a, a_terms, f_a, strict=True):
                ctx.set_f(t, s * v)
            for t, v in zip(b_terms, e_b, strict=True):
                ctx.set_e(t, v)

    def label(self):
        if self.label_text:
            return self.label_text
        if self.modulus.shape == (1, 1):
            return f"{self.kind}:{self.modulus[0, 0]}"
        return f"{self.kind}:{self.modulus_text or self.name}"


class ModulatedTransformer(Transformer):
    kind = "MTF"


class Gyrator(Element):
    """GY (scalar): ``e_a = r f_b``, ``e_b = r f_a``."""

    kind = "GY"
    role = "transformer"
    structure = True
    keys = frozenset({"modulus"})

    def __init__(self, name, spec, ns):
        super().__init__(name, spec, ns)
        if "modulus" not in spec:
            raise GraphError(f"{self.where}: needs a 'modulus'")
        self.modulus = self._parse(
            ns,
            spec["modulus"],
            "modulus",
            local=self._local(),
            allow=("parameter", "constant", "state", "time", "input"),
        )

    def ports(self):
        return ("a", "b")

    def patterns(self, terms):
        return [(True, True), (False, False)]

    def constitute(self, ctx):
        ta, tb = ctx.port("a"), ctx.port("b")
        sa, sb = _sigma_in(ctx, ta), -_sigma_in(ctx, tb)
        r = ctx.resolve(self.modulus)
        if ctx.writes_e(ta):
            ctx.set_e(ta, r * sb * ctx.f(tb))
            ctx.set_e(tb, r * sa * ctx.f(ta))
        else:
            ctx.set_f(ta, sa * ctx.e(tb) / r)
            ctx.set_f(tb, sb * ctx.e(ta) / r)

    def label(self):
        return self.label_text or f"GY:{self.modulus}"


def _matrix(el, ns, value, rows, cols, allow) -> sp.Matrix:
    if isinstance(value, str) and value in ns.matrices:
        M = ns.matrices[value]
    elif isinstance(value, list):
        if all(isinstance(r, list) for r in value):
            M = sp.Matrix(
                [
                    [el._parse(ns, v, "modulus", local=el._local(), allow=allow) for v in r]
                    for r in value
                ]
            )
        else:
            raise GraphError(
                f"{el.where}: modulus must be a scalar, a list of rows or a matrix name"
            )
    else:
        M = sp.Matrix([[el._parse(ns, value, "modulus", local=el._local(), allow=allow)]])
    if M.shape != (rows, cols):
        raise GraphError(
            f"{el.where}: modulus has shape {M.shape}, but the ports need "
            f"{rows} x {cols} (len(ports_b) x len(ports_a))"
        )
    return M


# ====================================================================================== junctions
class Junction(Element):
    """0- and 1-junctions; ``label`` names the common variable in the equations."""

    role = "junction"
    structure = True
    keys = frozenset({"common"})

    def __init__(self, name, spec, ns):
        super().__init__(name, spec, ns)
        self.common_name: str | None = spec.get("common")

    def ports(self):
        return None

    def label(self):
        return self.label_text or self.kind


class ZeroJunction(Junction):
    """0-junction: common effort; exactly one bond brings the effort in."""

    kind = "0"

    def patterns(self, terms):
        n = len(terms)
        return [tuple(i != k for i in range(n)) for k in range(n)]

    def constitute(self, ctx):
        terms = ctx.terms
        inn = next(t for t in terms if not ctx.writes_e(t))
        e0 = ctx.define(
            self.common_name or f"e_{self.name}", ctx.e(inn), role="common effort", common=True
        )
        total = 0
        for t in terms:
            if t is not inn:
                ctx.set_e(t, e0)
                total += _sigma_in(ctx, t) * ctx.f(t)
        ctx.set_f(inn, -_sigma_in(ctx, inn) * total)


class OneJunction(Junction):
    """1-junction: common flow; exactly one bond brings the flow in."""

    kind = "1"

    def patterns(self, terms):
        n = len(terms)
        return [tuple(i == k for i in range(n)) for k in range(n)]

    def constitute(self, ctx):
        terms = ctx.terms
        inn = next(t for t in terms if ctx.writes_e(t))
        f1 = ctx.define(
            self.common_name or f"f_{self.name}", ctx.f(inn), role="common flow", common=True
        )
        total = 0
        for t in terms:
            if t is not inn:
                ctx.set_f(t, f1)
                total += _sigma_in(ctx, t) * ctx.e(t)
        ctx.set_e(inn, -_sigma_in(ctx, inn) * total)


ELEMENT_KINDS: dict[str, type[Element]] = {
    "Se": EffortSource,
    "Sf": FlowSource,
    "I": Inertia,
    "C": Compliance,
    "R": Resistor,
    "TF": Transformer,
    "MTF": ModulatedTransformer,
    "GY": Gyrator,
    "0": ZeroJunction,
    "1": OneJunction,
    "Df": FlowDetector,
}


def make_element(spec: dict[str, Any], ns: Namespace) -> Element:
    """Build one element from its description (a TOML table)."""
    name = spec.get("name")
    kind = spec.get("kind")
    if not isinstance(name, str) or not name:
        raise GraphError(f"element {spec!r}: needs a 'name'")
    if kind not in ELEMENT_KINDS:
        raise GraphError(
            f"element {name!r}: unknown kind {kind!r}; valid: {', '.join(ELEMENT_KINDS)}"
        )
    return ELEMENT_KINDS[str(kind)](name, spec, ns)
