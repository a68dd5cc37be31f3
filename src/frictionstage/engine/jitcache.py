"""Loading numba's disk-cached code without the cost of compiling machinery.

Before numba loads a function from its disk cache it refreshes its target context, which
imports and installs every lowering registry it has (linear algebra, random numbers, typed
containers, ...): about 0.6 s of CPU, a third of a warm command's whole run, spent once per
process on the first cached function it calls.  Loading compiled code needs none of them:
they are for compiling.  :func:`load_without_refresh` makes a dispatcher try its cache
without that refresh (numba's runtime, NRT, is initialised first where the function was
compiled with it: some 30 ms); on a miss numba compiles as usual, and its compiler
refreshes the context itself.  :func:`cached_njit` is ``numba.njit(cache=True)`` with it.

numba's compiler makes millions of Python objects that live until a compile ends, and
Python's cyclic collector walks them again and again meanwhile (at its default thresholds a
young-generation pass every 700 allocations); :func:`relaxed_collector` raises those
thresholds while the engine compiles or loads.

numba turns every function it compiles into machine code of its own, even one that only
compiled code calls and whose callers inline it (they link its IR into their own modules
and compile it there): :func:`link_only` names functions to compile for linking only.

``numba.typeof`` of the loop's arguments (some sixty arrays in nested named tuples) costs
about a millisecond; every new stepper needs the types of its arguments to find the loop
compiled for them.  :func:`signature_of` keeps the types it found under a key that it
reads off the arguments in microseconds.
"""

from __future__ import annotations

import contextlib
import gc
import threading
from collections.abc import Callable, Iterator
from typing import Any

import numba
import numpy as np
from numba import njit

__all__ = [
    "cached_njit",
    "link_only",
    "load_without_refresh",
    "relaxed_collector",
    "signature_of",
]

#: The collector's thresholds while the engine compiles: a young-generation pass every
#: 50,000 allocations instead of 700 (the first compile of the thesis's case then costs
#: 7 % less CPU: three pairs of concurrent cold runs, 0.925-0.931).
COMPILE_GC_THRESHOLDS = (50_000, 50, 1_000)

_GC_LOCK = threading.Lock()
_gc_state: dict[str, Any] = {"depth": 0, "saved": None}


@contextlib.contextmanager
def relaxed_collector() -> Iterator[None]:
    """Raise Python's cyclic-collector thresholds (:data:`COMPILE_GC_THRESHOLDS`, never
    lowering one) for the duration of the block, and restore them when the last of the
    blocks open in any thread ends."""
    with _GC_LOCK:
        if _gc_state["depth"] == 0:
            saved = gc.get_threshold()
            _gc_state["saved"] = saved
            gc.set_threshold(
                *(max(a, b) for a, b in zip(saved, COMPILE_GC_THRESHOLDS, strict=True))
            )
        _gc_state["depth"] += 1
    try:
        yield
    finally:
        with _GC_LOCK:
            _gc_state["depth"] -= 1
            if _gc_state["depth"] == 0:
                gc.set_threshold(*_gc_state["saved"])


def load_without_refresh(dispatcher: Any) -> Any:
    """Let ``dispatcher`` load its cached code without numba's target-context refresh.

    Left as it is where numba's cache is not the one this was written for (no
    ``_load_overload``), or not cached.  Returns ``dispatcher``.
    """
    cache = getattr(dispatcher, "_cache", None)
    load = getattr(cache, "_load_overload", None)
    guard = getattr(cache, "_guard_against_spurious_io_errors", None)
    if load is None or guard is None or "load_overload" in vars(cache):
        return dispatcher
    runtime = bool(getattr(dispatcher, "targetoptions", {}).get("_nrt", True))

    def load_overload(sig: Any, target_context: Any) -> Any:
        if runtime:
            from numba.core.runtime import rtsys

            rtsys.initialize(target_context)
        with guard():
            return load(sig, target_context)
        return None  # the guard swallowed a spurious I/O error: compile instead

    cache.load_overload = load_overload
    return dispatcher


def cached_njit(*args: Any, **options: Any) -> Callable[..., Any]:
    """``numba.njit(cache=True, **options)``, loading from the cache without the refresh
    (:func:`load_without_refresh`); as a decorator with or without options."""
    if args and callable(args[0]):
        return load_without_refresh(njit(cache=True, **options)(args[0]))

    def decorate(fn: Callable[..., Any]) -> Any:
        return load_without_refresh(njit(*args, cache=True, **options)(fn))

    return decorate


#: The qualified names of the functions compiled for linking only (:func:`link_only`).
_LINK_ONLY: set[str] = set()
_LINK_ONLY_LOCK = threading.Lock()
#: Whether numba's code library takes the link-only names (None: not yet tried).
_link_only_installed: bool | None = None


def link_only(qualname: str) -> bool:
    """Have numba compile the function of ``qualname`` for linking into its callers only.

    numba finishes every function it compiles into machine code of its own, although a
    function that only compiled code calls, and that its callers inline, never runs as
    that code: each caller links the function's optimised IR into its own module and
    compiles it there.  A function named here is optimised as usual but not turned into
    machine code or registered with the JIT (it cannot be called from Python, nor cached
    on disk: its callers are).  Returns False, and changes nothing, where numba's code
    library is not the one this was written for.
    """
    global _link_only_installed
    with _LINK_ONLY_LOCK:
        if _link_only_installed is None:
            _link_only_installed = _install_link_only()
        if _link_only_installed:
            _LINK_ONLY.add(qualname)
        return _link_only_installed


def _install_link_only() -> bool:
    try:
        from numba.core import codegen
    except ImportError:  # pragma: no cover - another numba
        return False
    library = getattr(codegen, "JITCodeLibrary", None)
    jit = getattr(codegen, "JITCPUCodegen", None)
    needed = ("_finalize_final_module", "_finalize_dynamic_globals",
              "_verify_declare_only_symbols", "get_pointer_to_function")  # fmt: skip
    if (library is None or jit is None or not hasattr(jit, "set_env")
            or not all(hasattr(library, n) for n in needed)):  # fmt: skip
        return False  # pragma: no cover - another numba
    finalize_final, pointer, set_env = (
        library._finalize_final_module,
        library.get_pointer_to_function,
        jit.set_env,
    )

    def _finalize_final_module(self: Any) -> None:
        if self.name not in _LINK_ONLY:
            return finalize_final(self)
        # what numba does but adding the module to the JIT and emitting its code
        self._finalize_dynamic_globals()
        self._verify_declare_only_symbols()
        self._finalized = True
        return None

    def get_pointer_to_function(self: Any, name: str) -> int:
        if self.name not in _LINK_ONLY:
            return pointer(self, name)
        self._ensure_finalized()
        return 0

    def set_env_if_defined(self: Any, env_name: str, env: Any) -> None:
        # a link-only function's environment is not in the JIT (its callers' copies are)
        if self._engine.get_global_value_address(env_name):
            set_env(self, env_name, env)

    library._finalize_final_module = _finalize_final_module
    library.get_pointer_to_function = get_pointer_to_function
    jit.set_env = set_env_if_defined
    return True


#: The numba types of the argument tuples met so far, by :func:`_type_key`.
_SIGNATURES: dict[Any, tuple] = {}
_SIGNATURES_LOCK = threading.Lock()


def _type_key(value: Any) -> Any:
    """A key that tells apart everything ``numba.typeof`` tells apart for the engine's
    arguments (arrays: dtype, dimensions, contiguity, writability and alignment; tuples:
    their class and members; numbers: their type), or None for anything else."""
    if isinstance(value, np.ndarray):
        f = value.flags
        return (
            value.dtype,
            value.ndim,
            f.c_contiguous,
            f.f_contiguous,
            f.writeable,
            f.aligned,
        )
    if isinstance(value, tuple):
        members = tuple(_type_key(v) for v in value)
        return None if None in members else (type(value), members)
    if type(value) in (bool, float, complex) or isinstance(value, np.generic):
        return type(value)
    if type(value) is int:
        return int if -(2**63) <= value < 2**63 else None
    return None


def signature_of(args: tuple) -> tuple:
    """``tuple(numba.typeof(a) for a in args)``, remembered for arguments of the same
    structure (:func:`_type_key`).

    Raises
    ------
    ValueError
        As ``numba.typeof`` for a value it cannot type.
    """
    key = _type_key(args)
    if key is not None:
        sig = _SIGNATURES.get(key)
        if sig is not None:
            return sig
    sig = tuple(numba.typeof(a) for a in args)
    if key is not None:
        with _SIGNATURES_LOCK:
            _SIGNATURES[key] = sig
    return sig
