"""What the engine's disk cache is keyed by: the source files compiled into a core, their
hash, and the removal of entries that older sources wrote.

numba caches each compiled function on disk under its qualified name;
:mod:`frictionstage.engine.core` puts a hash of every source file compiled into the
function into that name (:func:`sources_hash`, :func:`modules_hash`), so that editing any of
them rebuilds the function on its next use, and removes the files of the same function
cached under an older hash (:func:`prune_stale`).
"""

from __future__ import annotations

import hashlib
import inspect
import re
import types
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numba

__all__ = [
    "file_digest",
    "core_sources",
    "sources_hash",
    "modules_hash",
    "prune_stale",
    "named_copy",
]

_FILE_HASHES: dict[tuple[str, float, int], str] = {}


def file_digest(path: str) -> str:
    """The SHA-256 of a file's bytes (remembered while its time stamp and size stay)."""
    p = Path(path)
    st = p.stat()
    key = (str(p), st.st_mtime, st.st_size)
    if key not in _FILE_HASHES:
        _FILE_HASHES[key] = hashlib.sha256(p.read_bytes()).hexdigest()
    return _FILE_HASHES[key]


def _source_file(obj: Any) -> str | None:
    try:
        return inspect.getsourcefile(getattr(obj, "py_func", obj))
    except TypeError:
        return None


def core_sources(config: Any, modules: Sequence[Any], own_files: Sequence[str]) -> list[str | None]:
    """The source files compiled into the core of ``config`` (a
    :class:`~frictionstage.engine.config.CoreConfig`): the template ``modules``, the
    engine's ``own_files``, the friction laws' modules and kernels, the drive's kernels and
    a bond graph's generated right-hand side (None where one cannot be found)."""
    files: list[str | None] = [inspect.getsourcefile(m) for m in modules]
    files += list(own_files)
    extra: list[Any] = []
    if config.graph is not None:
        extra.append(config.graph.rhs())
    drives = (config.drive_kernel,)
    for law in config.laws:
        kernels = law.kernels()
        extra += [kernels.force, kernels.cone, kernels.slip]
        files.append(_source_file(law))
    files += [_source_file(fn) for fn in (*drives, *extra) if fn is not None]
    return files


def sources_hash(files: Iterable[str | None]) -> str | None:
    """A hash of the files (and of numba's version); None if one is not on disk (a law
    defined interactively, say: its core is then not cached)."""
    h = hashlib.sha256(numba.__version__.encode())
    for path in sorted(set(files), key=str):
        if path is None or not Path(path).is_file():
            return None
        h.update(path.encode())
        h.update(file_digest(path).encode())
    return h.hexdigest()[:16]


def modules_hash(modules: Sequence[Any], own_files: Sequence[str]) -> str:
    """A hash of the template ``modules``' sources and the engine's ``own_files`` (and of
    numba's version), in their order: what the loop and the shared templates are compiled
    from."""
    h = hashlib.sha256(numba.__version__.encode())
    for m in modules:
        path = inspect.getsourcefile(m) or ""
        h.update(path.encode())
        h.update(file_digest(path).encode())
    for path in own_files:
        h.update(file_digest(path).encode())
    return h.hexdigest()[:16]


def named_copy(template: Any, qualname: str, module: Any, scope: dict | None = None) -> Any:
    """A copy of the function ``template`` named ``qualname`` (numba caches a function
    under its qualified name: a name holding a hash of its sources keys the cache by them),
    of ``module``, reading its globals from ``scope`` (default: the template's own)."""
    fn = types.FunctionType(template.__code__, template.__globals__ if scope is None else scope,
                            qualname, template.__defaults__)  # fmt: skip
    fn.__qualname__ = qualname
    fn.__module__ = module.__name__
    fn.__doc__ = template.__doc__
    return fn


def prune_stale(
    tag: str, digest: str, cache_path: str | None, names: Sequence[str], modules: Sequence[Any]
) -> None:
    """Remove the numba cache files of the functions ``names`` (of the template
    ``modules``) cached under ``tag`` by other source versions than ``digest``, in the
    folder numba caches into (beside the sources, or below ``NUMBA_CACHE_DIR``)."""
    if not cache_path:
        return
    folder = Path(cache_path)
    if not folder.is_dir():
        return
    stems = "|".join(m.__name__.rsplit(".", 1)[-1] for m in modules)
    which = "|".join(re.escape(n) for n in names)
    pattern = re.compile(rf"^({stems})\.({which})__{re.escape(tag)}__(\w+)-")
    try:
        for path in folder.iterdir():
            m = pattern.match(path.name)
            if m and m.group(3) != digest:
                path.unlink(missing_ok=True)
    except OSError:
        pass  # a read-only install keeps its files; they are never loaded again
