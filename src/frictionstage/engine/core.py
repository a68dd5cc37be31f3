"""The compiled engine: the one stepping loop, and the model of each shape.

The right-hand sides and contact functions (:mod:`frictionstage.engine.model`), the
free-flight solution (:mod:`frictionstage.engine.freeflight`), the Runge-Kutta method
(:mod:`frictionstage.engine.dop853`, its sums written out in
:mod:`frictionstage.engine.dop853sums`), the events (:mod:`frictionstage.engine.events`) and
the stepping loop (:mod:`frictionstage.engine.integrate`) are written as plain functions
for numba.

- The loop (:func:`_loop`: ``advance`` with its phases inlined, and the :data:`UNIVERSAL`
  templates it links) is compiled once for every configuration.  Nothing of a shape is a
  compile-time constant in it: the state layout's offsets, the switches and the addresses
  of the shape's kernels reach it as numbers in the
  :data:`~frictionstage.engine.kernels.Shape` of its
  :data:`~frictionstage.engine.integrate.LoopConfig` (every name a shape binds is bound
  to an untypable value in the loop's scope, :data:`SHAPE_NAMES`, so a template that read
  one would not compile).
- The model of one shape (:class:`CoreConfig`: what changes the right-hand side's layout
  and equations) is compiled by :func:`build` with its layout constants, law, drive and
  switches bound as compile-time globals, so that numba folds them: its right-hand side
  and contact gap, which the loop calls by address.  The package's laws (every law on the
  general model, the memoryless ones on the thesis's), its drives and the model options
  that keep the shape are chosen at run time (codes in the packed vectors), and the
  templates that depend on the number of actuators alone (:data:`SHARED`) are compiled
  once per number.
- The general model's event functions (:data:`ON_DEMAND`) are shape-independent and
  compiled the first time a shape needs them.

Everything is cached on disk by numba under a name that carries a hash of every source
file compiled into it (the templates, the law's module, the drive's module), so editing any
of them rebuilds it on its next use: there is no stale cache to wipe.  Stale cache files of
older versions are removed when a new version is written.

The engine allocates nothing: every buffer is made once in Python.  It is therefore
compiled without numba's reference-counted runtime (NRT), whose reference counts on the
arrays passed through the loop's phases cost about a third of the loop's time.  A user's
kernel that creates arrays cannot compile so; the model of such a configuration is built
again with the runtime on its first use (slower, same results).
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numba
from numba import njit

from frictionstage.engine import config as _config
from frictionstage.engine import (
    dop853,
    dop853sums,
    events,
    freeflight,
    integrate,
    kernels,
    layout,
    model,
)
from frictionstage.engine.cachekeys import (
    core_sources,
    modules_hash,
    named_copy,
    prune_stale,
    sources_hash,
)
from frictionstage.engine.config import (
    CoreConfig,
    bindings,
    builtin_laws,
    config_for,
    drive_data,
    free_flight_exact,
    law_group,
    law_parameters,
)
from frictionstage.engine.jitcache import (
    link_only,
    load_without_refresh,
    relaxed_collector,
    signature_of,
)
from frictionstage.engine.layout import StateLayout, state_layout
from frictionstage.friction import FrictionLaw

__all__ = [
    "CoreConfig",
    "builtin_laws",
    "drive_data",
    "free_flight_exact",
    "law_group",
    "law_parameters",
    "Core",
    "build",
    "cache_folder",
    "compile_notice",
    "config_for",
    "source_hash",
    "TEMPLATE_MODULES",
]

#: The modules whose functions are compiled, and the template functions of each.
TEMPLATE_MODULES = {
    freeflight: (
        "free_offsets",
        "free_prepare",
        "tip_gap_free",
        "_int_exp",
        "free_state",
        "_bracket_root",
        "_gaps_from",
        "free_scan",
    ),
    model: (
        "rhs_fast",
        "tripod_state",
        "rhs_general",
        "stick_forces",
        "solve_in_place",
        "contact_gap_fast",
        "contact_gap_general",
        "rhs_bondgraph",
        "rhs_entry",
        "gap_fast_kernel",
        "cone_kernel",
        "slip_kernel",
    ),
    dop853sums: ("stage_sum", "new_solution", "dense_rows"),
    dop853: (
        "dense_eval",
        "dense_scalar",
        "hermite_extremum",
        "_crosses",
        "_crossing",
        "first_root",
        "stage_input",
        "error_norm",
        "dop853_step",
        "dense_coefficients",
    ),
    kernels: ("rhs_call", "gap_call", "cone_call", "slip_call"),
    events: (
        "model_context",
        "reset_law_states",
        "friction_gap",
        "friction_switch",
        "general_value",
        "general_root",
        "contact_candidates",
        "friction_candidates",
        "locate_switches",
        "release_stuck",
        "switch_modes",
    ),
    integrate: (
        "take_samples",
        "_finish",
        "_end_from_step",
        "free_flight_phase",
        "advance",
        "_unflatten",
        "_config_from",
        "advance_flat",
        "evaluate_rhs",
    ),
}

#: The templates compiled per shape of model (:class:`CoreConfig`), with its layout,
#: law, drive and switches bound as compile-time constants: the right-hand sides, the
#: contact functions and the kernels the loop calls by address (:data:`KERNEL_SOURCES`), and
#: ``evaluate_rhs`` (the right-hand side from Python, compiled only when it is called).
MODEL_TEMPLATES = (*TEMPLATE_MODULES[model], "evaluate_rhs")

#: The model templates that depend on the number of actuators alone: compiled once per
#: number and shared by every shape of that number, each cached on disk on its own.
SHARED = ("tripod_state", "solve_in_place", "contact_gap_fast")

#: Templates that depend on nothing of a shape, not even the number of actuators (they take
#: it from their arrays and the loop's :data:`~frictionstage.engine.kernels.Shape`): the
#: free flight's closed form, the dense output, the roots on it and the error norm; those
#: of them the general model's event functions also call are cached on disk on their own,
#: the rest compiled for linking into the loop only (:data:`LINK_ONLY`).
UNIVERSAL = (
    "free_offsets",
    "free_prepare",
    "tip_gap_free",
    "_int_exp",
    "free_state",
    "_bracket_root",
    "_gaps_from",
    "free_scan",
    "dense_eval",
    "dense_scalar",
    "hermite_extremum",
    "_crosses",
    "_crossing",
    "first_root",
    "stage_sum",
    "new_solution",
    "dense_rows",
    "error_norm",
)

#: The :data:`UNIVERSAL` templates only the loop calls (the free flight, the step's sums and
#: its error norm): compiled for linking into it only
#: (:func:`~frictionstage.engine.jitcache.link_only`), not into machine code of their own,
#: nor cached on their own (the loop is).  The others are also called by the general
#: model's event functions (:data:`ON_DEMAND`), compiled later: cached, so that those load
#: them.
LINK_ONLY = (*TEMPLATE_MODULES[freeflight], *TEMPLATE_MODULES[dop853sums], "error_norm")

#: The loop's entry points, compiled once for every shape and cached on disk: the loop
#: (its phases inlined into it, the :data:`UNIVERSAL` templates linked in), and the same
#: loop called on one table of its arrays (which calls it by address).
ENTRY_POINTS = ("advance", "advance_flat")

#: The general model's event functions: shape-independent, called by the loop through the
#: addresses in its shape, so compiled (and cached) only when a shape first needs them:
#: the root finder for the general model, the stick-slip candidates and switch for laws
#: with a stick phase.
ON_DEMAND = {
    "general_root": events.root_signature,
    "friction_candidates": events.candidates_signature,
    "friction_switch": events.switch_signature,
    "release_stuck": events.release_signature,
}

#: The kernels the loop calls by address (the fields of
#: :data:`~frictionstage.engine.kernels.Shape`), and the compiled function each is:
#: ``rhs`` and ``gap`` are the shape's own (:func:`_build`), the others shared.
KERNEL_SOURCES = {
    "rhs": "rhs",
    "gap": "gap",
    "cone": "cone",
    "slip": "slip",
    "root": "general_root",
    "fcand": "friction_candidates",
    "fswitch": "friction_switch",
    "release": "release_stuck",
}


def _kernel_signature(name: str) -> Any:
    """The numba signature of kernel ``name`` (:data:`KERNEL_SOURCES`)."""
    own = {
        "rhs": kernels.RHS_SIG,
        "gap": kernels.GAP_SIG,
        "cone": kernels.CONE_SIG,
        "slip": kernels.SLIP_SIG,
    }
    if name in own:
        return own[name]
    return ON_DEMAND[KERNEL_SOURCES[name]]()


#: Templates inlined into their callers (numba's IR inlining): the loop's phases, which take
#: the workspace tuple, and small helpers called in inner loops.  The others are functions
#: of their own, taking arrays and scalars.  Not ``tip_gap_free``: called from eight places
#: of the free flight's root search, each inlined copy was typed and lowered again (the
#: first compile took 4.6-5.7 s more of CPU, two alternating runs on empty caches), and the
#: calls cost nothing measurable per cycle (``benchmarks/bench_cycle.py``: 0.99).
INLINED = (
    "free_flight_phase",
    "dop853_step",
    "contact_candidates",
    "dense_coefficients",
    "locate_switches",
    "take_samples",
    "switch_modes",
    "_finish",
    "_end_from_step",
    "_unflatten",
    "_config_from",
    "reset_law_states",
    "model_context",
    "stage_input",
    "rhs_call",
    "gap_call",
    "cone_call",
    "slip_call",
    "_crosses",
    "_gaps_from",
    "free_offsets",
)

#: Names a shape binds that the loop and the universal templates must not read (their
#: module values stand for three actuators and the thesis's model): each is bound to a
#: value numba cannot type there, so that a template that reads one fails to compile.
SHAPE_NAMES = (
    "N_ACT", "I_V", "I_FCM", "I_Z", "I_X", "I_Y", "I_THETA", "N_PHYS", "Q_INPUT_WORK",
    "Q_ELEMENT_DAMPING", "Q_BEARING_DAMPING", "Q_COULOMB_FRICTION", "Q_VISCOUS_FRICTION",
    "Q_LEVER_ARM_MISMATCH", "N_CORE", "I_ZS", "I_VZS", "I_LAW", "N_LAW", "N_ALL", "LAW_FORCE",
    "LAW_CONE", "LAW_SLIP", "DRIVE", "STAGE_FAST", "GENERAL", "STICK", "RHS", "GRAPH_RHS",
)  # fmt: skip


class _ShapeBound:
    """What :data:`SHAPE_NAMES` are bound to in the loop's scope (numba cannot type it)."""

    def __repr__(self) -> str:
        return "<bound per shape: not readable by the loop>"


#: numba's error model of every compiled template: NumPy's, where a division by zero gives
#: infinity or NaN (which the loop's finiteness checks see) instead of a test and an
#: exception path at every division.  The first compile costs 3-9 % less CPU (three pairs
#: of concurrent runs on empty caches); the states after 50 cycles of the thesis's, the
#: LuGre and the stick-slip cases are the same to the bit.
ERROR_MODEL = "numpy"
#: The model templates called from Python (the others only from compiled code).
_PYTHON_CALLED = ("evaluate_rhs",)
#: The options of the templates only compiled code calls (directly or by address): no
#: Python or C wrapper is built for them (the first compile costs about 7 % less CPU in
#: four pairs of concurrent runs on empty caches).
_INTERNAL = {"error_model": ERROR_MODEL, "no_cpython_wrapper": True, "no_cfunc_wrapper": True}
#: The options of the entry points Python calls (no C wrapper: compiled code calls them by
#: their native address).
_ENTRY = {"error_model": ERROR_MODEL, "no_cfunc_wrapper": True}

# Reassociation and contraction only: NaN and infinity must still be seen.
_FAST = {"reassoc", "contract", "arcp", "nsz"}
#: fastmath flags of the arithmetic kernels.
FASTMATH = {
    "stage_sum": _FAST,
    # not reassoc: with reassoc and contract together, the error norm's reduction compiled
    # in a process and the same function loaded from numba's cache by the next one round
    # differently (the 3 ms thesis run moved in the 14th digit), so a run and its rerun from
    # problem.toml differed with the cache's state (tests/test_engine_shapes.py)
    "error_norm": {"contract", "arcp", "nsz"},
    "rhs_fast": {"contract", "arcp"},
}


def _template_sources() -> tuple[tuple[Any, ...], tuple[str, str]]:
    """The template modules and the engine's own files, in the order they are hashed."""
    return (layout, *TEMPLATE_MODULES), (__file__, _config.__file__)


def _sources(config: CoreConfig) -> list[str | None]:
    """The source files compiled into a core (None where one cannot be found)."""
    return core_sources(config, *_template_sources())


def source_hash(config: CoreConfig) -> str | None:
    """A hash of every source file compiled into the core (None if one is not on disk,
    e.g. a law defined interactively: that core is then not cached)."""
    return sources_hash(_sources(config))


@dataclass
class Core:
    """A compiled core: the one loop and the kernels of one :class:`CoreConfig`.

    ``advance`` is the loop (compiled once for every shape) and ``evaluate_rhs`` the
    shape's right-hand side, called like the compiled functions; :attr:`shape` is what the
    loop's :data:`~frictionstage.engine.integrate.LoopConfig` carries of this shape (its
    layout, switches and kernel addresses), the kernels compiled or loaded on first use.
    ``runtime`` says whether numba's reference-counted runtime is compiled into the
    kernels (only for kernels that create arrays, see the module docstring).
    """

    config: CoreConfig
    functions: dict[str, Any]
    runtime: bool = False
    #: CPU time [s] spent compiling this core's functions in this process (0 when they
    #: came from numba's disk cache), and spent loading them from that cache.
    compile_s: float = 0.0
    load_s: float = 0.0
    #: what this core has announced compiling (an entry point's name, or "model":
    #: :data:`compile_notice`)
    announced: set = field(default_factory=set)
    _addresses: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.advance = _Entry(self, "advance")
        self.advance_flat = _Entry(self, "advance_flat")
        self.evaluate_rhs = _Entry(self, "evaluate_rhs")

    @property
    def layout(self) -> StateLayout:
        return self.config.layout

    def shape_for(self, layout: StateLayout, law: Any) -> kernels.Shape:
        """The :data:`~frictionstage.engine.kernels.Shape` of a run of this core with
        ``law`` (a class or an instance) and state ``layout``: the kernels it needs loaded
        from numba's cache or compiled (once per process)."""
        cls = law if isinstance(law, type) else type(law)
        config = self.config
        general = not config.fast and config.graph is None
        stick = bool(cls.has_stick)
        # the thesis's model computes its tip gaps in the loop (kernels.gap_call): no kernel
        wanted = ["rhs"] if config.fast else ["rhs", "gap"]
        if stick:
            wanted += ["cone", "slip", "fcand", "fswitch", "release"]
        if general:
            wanted.append("root")
        with _LOCK:
            missing = [k for k in wanted if k not in self._addresses]
            if missing:
                self._addresses.update(self._load_kernels(missing))
        got = self._addresses
        return kernels.Shape(
            rhs=got["rhs"],
            gap=0 if config.fast else got["gap"],
            cone=got.get("cone", 0) if stick else 0,
            slip=got.get("slip", 0) if stick else 0,
            root=got.get("root", 0) if general else 0,
            fcand=got.get("fcand", 0) if stick else 0,
            fswitch=got.get("fswitch", 0) if stick else 0,
            release=got.get("release", 0) if stick else 0,
            fast=bool(config.fast),
            general=general,
            stick=stick,
            i_v=layout.v,
            i_z=layout.z,
            i_x=layout.x,
            n_phys=layout.n_physical,
            n_core=layout.n_core,
            i_law=layout.law,
            n_law=layout.law_states,
        )

    def _load_kernels(self, names: list[str]) -> dict[str, int]:
        """The addresses of the kernels ``names`` (see :data:`KERNEL_SOURCES`)."""
        fn = self.functions
        wanted = {k: fn[KERNEL_SOURCES[k]] for k in names}
        try:
            return self._timed(
                "kernels",
                set(wanted.values()),
                lambda: {
                    k: kernels.jit_address(d, _kernel_signature(k)) for k, d in wanted.items()
                },
            )
        except numba.core.errors.TypingError as exc:
            if self.runtime or not any(s in str(exc) for s in _NEEDS_RUNTIME):
                raise
            self._with_runtime()
            return self._load_kernels(names)

    def _timed(self, what: str, dispatchers: set, work: Callable[[], Any]) -> Any:
        """Run ``work`` (which loads or compiles ``dispatchers``), booking its CPU time as
        compiling if numba compiled one of them and announcing that (:data:`compile_notice`),
        as loading otherwise."""
        for d in dispatchers:
            load_without_refresh(d)
        watch = _CompileWatch(self, what, dispatchers)
        t0 = time.process_time()
        try:
            with numba.core.event.install_listener("numba:compile", watch), relaxed_collector():
                return work()
        finally:
            spent = time.process_time() - t0
            if watch.compiled:
                self.compile_s += spent
            else:
                self.load_s += spent

    def typed_entry(self, name: str, args: tuple) -> Callable[..., Any] | None:
        """The compiled function of entry point ``name`` for the types of ``args``, called
        without numba's dispatch (which types every argument on each call: about 10 us for
        the loop's nested tuples), or None if it is not loaded for those types.

        A caller that keeps it must pass arguments of exactly these types on every call
        (the same arrays, or arrays of the same dtype, dimensions and layout): the function
        reads them as it was compiled to.
        """
        cres = self._overload(name, args)
        return None if cres is None else cres.entry_point

    def _overload(self, name: str, args: tuple) -> Any:
        """The compiled overload of entry point ``name`` for the types of ``args``, or None
        if it is not loaded for those types."""
        try:
            sig = signature_of(args)
        except ValueError:
            return None
        return self.functions[name].overloads.get(sig)

    def flat_entry(self, args: tuple) -> Callable[..., Any]:
        """:func:`~frictionstage.engine.integrate.advance_flat` loaded (or compiled) for
        the types of ``args`` ``(table, t_end, backup)``, called without numba's dispatch
        (as :meth:`typed_entry`)."""
        fn = self.functions["advance_flat"]
        sig = signature_of(args)
        self._timed("advance_flat", {fn}, lambda: fn.compile(sig))
        return fn.overloads[sig].entry_point

    def loop_address(self, args: tuple) -> int | None:
        """The machine address of the loop compiled for the types of ``args`` (as
        :meth:`typed_entry`), which :func:`~frictionstage.engine.integrate.advance_flat`
        calls, or None if it is not loaded for those types."""
        cres = self._overload("advance", args)
        if cres is None:
            return None
        return int(cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name))

    def _with_runtime(self) -> None:
        """Rebuild this core's kernels with numba's runtime (a kernel creates arrays)."""
        self.functions = _build(self.config, runtime=True).functions
        self.runtime = True
        self._addresses.clear()


#: Parts of numba's message when a function that needs its runtime is compiled without it.
_NEEDS_RUNTIME = ("Only accept returning of array passed", "NRT", "reference count")


def cache_folder(core: Core) -> str | None:
    """The folder numba caches the compiled loop and kernels in (None: not cached).

    It is ``__pycache__`` beside :mod:`frictionstage.engine.integrate`, or below
    ``NUMBA_CACHE_DIR`` when that is set (or when the package's folder is read-only, numba's
    user-wide cache folder)."""
    cache = getattr(core.functions["rhs"], "_cache", None)
    return getattr(cache, "cache_path", None)


def _default_compile_notice(core: Core, name: str) -> None:
    folder = cache_folder(core)
    where = f"cached in {folder}" if folder else "not cached: a source is not on disk"
    if name == "advance":
        what = (
            "the simulation loop; this happens once for every configuration and takes "
            "about 20 s of CPU"
        )
    elif name == "advance_flat":
        what = (
            "the stepping interface's entry into the loop; this happens once for every "
            "configuration and takes a few seconds of CPU"
        )
    else:
        what = (
            f"the model of {core.config.describe()}; this happens once per configuration "
            "and takes a few seconds of CPU"
        )
    print(
        f"frictionstage: note: compiling {what}; the result is {where}",
        file=sys.stderr,
        flush=True,
    )


#: Called as ``compile_notice(core, what)`` just before numba compiles the loop
#: (``what = "advance"``) or a configuration's model (its kernels, ``"kernels"``, or
#: ``"evaluate_rhs"``), at most once each per core and not when they are loaded from
#: numba's disk cache; the default says so on standard error.  Set it to None to say
#: nothing.
compile_notice: Callable[[Core, str], None] | None = _default_compile_notice


class _CompileWatch(numba.core.event.Listener):
    """Tells :data:`compile_notice` when numba starts compiling a watched dispatcher."""

    def __init__(self, core: Core, name: str, dispatchers: set) -> None:
        self.core = core
        self.name = name
        self.dispatchers = dispatchers
        self.compiled = False

    def on_start(self, event: Any) -> None:
        data = event.data or {}
        if data.get("dispatcher") in self.dispatchers and not self.compiled:
            self.compiled = True
            kind = self.name if self.name in ENTRY_POINTS else "model"
            if compile_notice is not None and kind not in self.core.announced:
                self.core.announced.add(kind)
                compile_notice(self.core, self.name)

    def on_end(self, event: Any) -> None:
        pass


class _Entry:
    """An entry point of a :class:`Core`: the compiled function, rebuilt with numba's
    runtime if it cannot compile without it.  The first call, which loads the function
    from numba's cache or compiles it, is timed (:attr:`Core.compile_s`, :attr:`Core.load_s`)
    and a compile is announced (:data:`compile_notice`)."""

    __slots__ = ("_core", "_name", "_ready")

    def __init__(self, core: Core, name: str) -> None:
        self._core = core
        self._name = name
        self._ready: Any = None  # the dispatcher, once it has been loaded or compiled

    def _call(self, *args: Any) -> Any:
        ready = self._ready
        if ready is not None:
            return ready(*args)
        core = self._core
        fn = core.functions[self._name]
        out = core._timed(self._name, {fn}, lambda: fn(*args))
        self._ready = fn
        return out

    def __call__(self, *args: Any) -> Any:
        core = self._core
        try:
            return self._call(*args)
        except numba.core.errors.TypingError as exc:
            if core.runtime or not any(s in str(exc) for s in _NEEDS_RUNTIME):
                raise
        with _LOCK:
            if not core.runtime:
                core._with_runtime()
        self._ready = None
        return self._call(*args)

    @property
    def signatures(self) -> list:
        return self._core.functions[self._name].signatures


_CORES: dict[CoreConfig, Core] = {}
_LOCK = threading.RLock()


def build(config: CoreConfig) -> Core:
    """The compiled core for ``config`` (built once per process, cached on disk)."""
    with _LOCK:
        core = _CORES.get(config)
        if core is None:
            core = _build(config)
            _CORES[config] = core
        return core


def _template_scope() -> dict[str, Any]:
    scope: dict[str, Any] = {}
    for module in TEMPLATE_MODULES:
        for name, value in vars(module).items():
            if name.startswith("__"):
                continue
            scope.setdefault(name, value)
    # numba names the compiled functions' environment after the globals' module: a real
    # one, so that a function loaded from the cache can rebuild it
    scope["__name__"] = integrate.__name__
    return scope


def _shared_hash() -> str:
    """A hash of the sources the loop and the shared templates are compiled from."""
    return modules_hash(*_template_sources())


_LOOPS: dict[bool, dict[str, Any]] = {}


def _loop(runtime: bool = False) -> dict[str, Any]:
    """The loop (``advance`` with its phases inlined) and the :data:`UNIVERSAL`
    templates, once per process for every shape; each cached function is cached on disk,
    so a later process loads them instead of compiling."""
    done = _LOOPS.get(runtime)
    if done is not None:
        return done
    scope = _template_scope()
    bound = _ShapeBound()
    scope.update({name: bound for name in SHAPE_NAMES})
    digest = _shared_hash()
    tag = "loop" + ("_nrt" if runtime else "")
    out: dict[str, Any] = {}
    for module, names in TEMPLATE_MODULES.items():
        for name in names:
            if name in MODEL_TEMPLATES:
                continue
            fn = named_copy(getattr(module, name), f"{name}__{tag}__{digest}", module, scope)
            if name in INLINED:
                jitted = njit(inline="always", _nrt=runtime, error_model=ERROR_MODEL)(fn)
            elif name in ENTRY_POINTS:
                # nogil: a streaming consumer (the CLI's CSV writer) can format while the
                # loop runs
                jitted = njit(cache=True, nogil=True, _nrt=runtime, **_ENTRY)(fn)
            elif name in LINK_ONLY and link_only(fn.__qualname__):
                jitted = njit(fastmath=FASTMATH.get(name, False), _nrt=runtime, **_INTERNAL)(fn)
            elif name in UNIVERSAL or name in ON_DEMAND:
                jitted = njit(
                    cache=True, fastmath=FASTMATH.get(name, False), _nrt=runtime, **_INTERNAL
                )(fn)
            else:
                jitted = njit(fastmath=FASTMATH.get(name, False), _nrt=runtime, **_INTERNAL)(fn)
            out[name] = jitted
            scope[name] = jitted
    cached = (*ENTRY_POINTS, *ON_DEMAND, *(n for n in UNIVERSAL if n not in INLINED))
    _prune_stale(tag, digest, getattr(out["advance"]._cache, "cache_path", None), cached)
    _LOOPS[runtime] = out
    return out


_SHARED_CORES: dict[tuple[int, bool], dict[str, Any]] = {}


def _shared(n_actuators: int, runtime: bool) -> dict[str, Any]:
    """The :data:`SHARED` templates compiled for ``n_actuators``, once per process; each
    is cached on disk, so a later process loads them instead of compiling."""
    key = (n_actuators, runtime)
    done = _SHARED_CORES.get(key)
    if done is not None:
        return done
    scope = _template_scope()
    scope.update(state_layout(n_actuators).constants())
    digest = _shared_hash()
    tag = f"n{n_actuators}" + ("_nrt" if runtime else "")
    out: dict[str, Any] = {}
    for name in SHARED:
        fn = named_copy(getattr(model, name), f"{name}__{tag}__{digest}", model, scope)
        jitted = njit(cache=True, fastmath=FASTMATH.get(name, False), _nrt=runtime, **_INTERNAL)(fn)
        out[name] = jitted
        scope[name] = jitted
    _prune_stale(tag, digest, getattr(out[SHARED[0]]._cache, "cache_path", None), SHARED)
    _SHARED_CORES[key] = out
    return out


#: The cached functions of a shape: its kernels (by the template each is compiled from)
#: and ``evaluate_rhs``.
_KERNEL_TEMPLATES = (
    "rhs_fast",
    "rhs_general",
    "rhs_bondgraph",
    "rhs_entry",
    "gap_fast_kernel",
    "contact_gap_general",
    "cone_kernel",
    "slip_kernel",
    "evaluate_rhs",
)


#: The model templates that call the right-hand side (``RHS``).
_RHS_CALLERS = ("rhs_entry", "evaluate_rhs")


def _build(config: CoreConfig, runtime: bool = False) -> Core:
    for law in config.laws:
        if not (isinstance(law, type) and issubclass(law, FrictionLaw)):
            raise TypeError(f"law: expected a FrictionLaw class, got {law!r}")
    compiled: dict[str, Any] = dict(_loop())
    scope = _template_scope()
    scope.update(bindings(config))
    shared = _shared(config.n_actuators, runtime)
    scope.update(shared)
    compiled.update(shared)
    digest = source_hash(config)
    tag = config.tag() + ("_nrt" if runtime else "")
    if config.graph is not None:
        scope["GRAPH_RHS"] = config.graph.rhs()
        rhs_name = "rhs_bondgraph"
    else:
        rhs_name = "rhs_fast" if config.fast else "rhs_general"
    for name in MODEL_TEMPLATES:
        if name in SHARED:
            continue
        module = integrate if name == "evaluate_rhs" else model
        # Every function gets a name unique to this configuration: numba names a compiled
        # function's symbol by its qualified name and a per-process counter, so two cores
        # cached by different processes could otherwise both define the same symbol with
        # different code, and a process that loads both would call one core's function
        # from the other (wrong results, heap corruption).
        qualname = f"{name}__{tag}__{digest}" if digest else f"{name}__{tag}"
        fn = named_copy(getattr(module, name), qualname, module, scope)
        cache = digest is not None and name in _KERNEL_TEMPLATES
        # the entry and evaluate_rhs inline the right-hand side at numba's IR level (one
        # compile of its body, not one on its own and one more inlined), so they take its
        # fastmath flags
        flags = FASTMATH.get(rhs_name if name in _RHS_CALLERS else name, False)
        options = _ENTRY if name in _PYTHON_CALLED else _INTERNAL
        jitted = njit(cache=cache, fastmath=flags, _nrt=runtime, **options)(fn)
        compiled[name] = jitted
        scope[name] = jitted
        if name == rhs_name:
            scope["RHS"] = njit(
                inline="always", fastmath=flags, _nrt=runtime, error_model=ERROR_MODEL
            )(fn)
    compiled["rhs"] = compiled["rhs_entry"]
    general = not config.fast and config.graph is None
    compiled["gap"] = compiled["contact_gap_general" if general else "gap_fast_kernel"]
    compiled["cone"] = compiled["cone_kernel"]
    compiled["slip"] = compiled["slip_kernel"]
    core = Core(config, compiled, runtime)
    if digest is not None:
        _prune_stale(tag, digest, cache_folder(core), _KERNEL_TEMPLATES)
    return core


def _prune_stale(
    tag: str, digest: str, cache_path: str | None, names: tuple[str, ...] = ENTRY_POINTS
) -> None:
    """Remove numba cache files of ``names`` (default: the entry points) cached under
    ``tag`` by older source versions (:func:`~frictionstage.engine.cachekeys.prune_stale`)."""
    prune_stale(tag, digest, cache_path, names, TEMPLATE_MODULES)
