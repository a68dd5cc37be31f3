"""Loading numba's disk-cached code without the cost of compiling machinery.

Before numba loads a function from its disk cache it refreshes its target context, which
imports and installs every lowering registry it has (linear algebra, random numbers, typed
containers, ...): about 0.6 s of CPU, a third of a warm command's whole run, spent once per
process on the first cached function it calls.  Loading compiled code needs none of them:
they are for compiling.  :func:`load_without_refresh` makes a dispatcher try its cache
without that refresh (numba's runtime, NRT, is initialised first where the function was
compiled with it: some 30 ms); on a miss numba compiles as usual, and its compiler
refreshes the context itself.  :func:`cached_njit` is ``numba.njit(cache=True)`` with it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import njit

__all__ = ["cached_njit", "load_without_refresh"]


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
