"""Plugins: user modules that register friction laws, drives and outputs, named in data.

A plugin is a Python module that registers units when it is imported
(:func:`frictionstage.friction.register_friction_law`,
:func:`frictionstage.drive.register_drive`, :func:`frictionstage.study.register_output`).
It is named

- in a problem or study file, ``plugins = ["my_laws", "lib/drives.py"]``: a module name, or a
  ``.py`` file resolved against the folder of the file that names it;
- on the command line, ``--plugin NAME`` (resolved against the working folder);
- by an installed package, in the entry-point group ``frictionstage.plugins`` (each entry
  point names a module), loaded the first time a name is not found in a registry.

A :class:`~frictionstage.problem.Problem` keeps its plugins in canonical form
(:func:`resolve`): the module name when Python can import it as it is, else the absolute
path of the file.  Loading a problem imports them first, so a problem file, a pickled
problem sent to a study worker on any scheduler and the ``problem.toml`` that a run writes
into its output all bring their plugins with them.

Examples
--------
>>> from frictionstage.plugins import load
>>> load(["frictionstage.friction"])  # any importable module
('frictionstage.friction',)
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import threading
from collections.abc import Iterable
from pathlib import Path

from frictionstage.params import ParameterError

__all__ = ["ENTRY_POINT_GROUP", "resolve", "load", "load_entry_points", "loaded", "lookup"]

#: The entry-point group of installed plugin packages (each entry point names a module).
ENTRY_POINT_GROUP = "frictionstage.plugins"

_LOCK = threading.RLock()
_LOADED: dict[str, str] = {}  # canonical spec -> module name
_ENTRY_POINTS_DONE = False


def _is_path(spec: str) -> bool:
    return spec.endswith(".py") or "/" in spec or "\\" in spec


def resolve(spec: str, base_dir: str | Path | None = None, *, source: str = "plugins") -> str:
    """The canonical form of a plugin name: an importable module name, or an absolute path.

    Parameters
    ----------
    spec : str
        A module name (``"my_laws"``, ``"pkg.laws"``) or a ``.py`` file.
    base_dir : path, optional
        The folder of the file that names the plugin: a relative file, or a module that
        Python cannot import as it is but that lies in this folder as ``NAME.py``, resolves
        against it (default: the working folder).
    source : str
        Where the name came from, for messages.

    Raises
    ------
    ParameterError
        If the name is not a string, or names neither an importable module nor a file.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ParameterError(f"{source}: a plugin is a module name or a .py file, got {spec!r}")
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    if _is_path(spec):
        path = Path(spec).expanduser()
        if not path.is_absolute():
            path = base / path
        path = path.resolve()
        if not path.is_file():
            raise ParameterError(f"{source}: plugin file {spec!r} not found (looked for {path})")
        return str(path)
    if spec in _LOADED:
        return spec
    try:
        found = importlib.util.find_spec(spec)
    except (ImportError, ValueError):
        found = None
    if found is not None:
        return spec
    if "." not in spec:
        for candidate in (base / f"{spec}.py", base / spec / "__init__.py"):
            if candidate.is_file():
                return str(candidate.resolve())
    raise ParameterError(
        f"{source}: cannot import plugin {spec!r} (not an installed module, and no {spec}.py "
        f"in {base})"
    )


def _same_file(a: Path, b: Path) -> bool:
    """The same file, or a copy of it (a plugin bundled into an FMU, say)."""
    try:
        return a.resolve() == b.resolve() or a.read_bytes() == b.read_bytes()
    except OSError:
        return False


def _import_file(path: str, source: str) -> str:
    file = Path(path)
    name = file.parent.name if file.name == "__init__.py" else file.stem
    existing = sys.modules.get(name)
    if existing is not None:
        origin = getattr(existing, "__file__", None)
        if origin is not None and _same_file(Path(origin), file):
            return name
        raise ParameterError(
            f"{source}: plugin {path} would be imported as {name!r}, which is already the "
            f"module {origin or name}; rename the file"
        )
    spec = importlib.util.spec_from_file_location(
        name,
        file,
        submodule_search_locations=[str(file.parent)] if file.name == "__init__.py" else None,
    )
    if spec is None or spec.loader is None:
        raise ParameterError(f"{source}: cannot import plugin file {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except ParameterError as exc:
        del sys.modules[name]
        raise ParameterError(f"{source}: plugin {path}: {exc}") from None
    except Exception as exc:
        del sys.modules[name]
        raise ParameterError(
            f"{source}: plugin {path} failed to import ({type(exc).__name__}: {exc})"
        ) from None
    return name


def _import_module(name: str, source: str) -> str:
    try:
        importlib.import_module(name)
    except ParameterError as exc:
        raise ParameterError(f"{source}: plugin {name!r}: {exc}") from None
    except Exception as exc:
        raise ParameterError(
            f"{source}: plugin {name!r} failed to import ({type(exc).__name__}: {exc})"
        ) from None
    return name


def load(
    specs: Iterable[str], base_dir: str | Path | None = None, *, source: str = "plugins"
) -> tuple[str, ...]:
    """Import plugins (once each per process); returns their canonical forms.

    Raises
    ------
    ParameterError
        If ``specs`` is not a list of names, a plugin cannot be found or fails to import
        (the message names it and gives the reason), or a unit it registers breaks its
        registry's contract.
    """
    if isinstance(specs, (str, bytes)):
        raise ParameterError(f"{source}: expected a list of module names or files, got {specs!r}")
    try:
        items = list(specs)
    except TypeError:
        raise ParameterError(
            f"{source}: expected a list of module names or files, got {specs!r}"
        ) from None
    out: list[str] = []
    with _LOCK:
        for spec in items:
            canonical = resolve(spec, base_dir, source=source)
            if canonical not in _LOADED:
                if _is_path(canonical):
                    _LOADED[canonical] = _import_file(canonical, source)
                else:
                    _LOADED[canonical] = _import_module(canonical, source)
            if canonical not in out:
                out.append(canonical)
    return tuple(out)


def loaded() -> dict[str, str]:
    """The plugins imported so far: canonical form -> module name."""
    with _LOCK:
        return dict(_LOADED)


def load_entry_points() -> bool:
    """Import the modules of the ``frictionstage.plugins`` entry points (once per process).

    Returns whether this call loaded them (False when they were loaded before).  A registry
    calls this when a name is not found, so installed plugins cost nothing until needed.

    Raises
    ------
    ParameterError
        If an entry point's module fails to import (naming it).
    """
    global _ENTRY_POINTS_DONE
    with _LOCK:
        if _ENTRY_POINTS_DONE:
            return False
        _ENTRY_POINTS_DONE = True
        from importlib.metadata import entry_points

        for ep in entry_points(group=ENTRY_POINT_GROUP):
            module = ep.value.partition(":")[0]
            if module not in _LOADED:
                _LOADED[module] = _import_module(module, f"entry point {ep.name!r}")
        return True


def lookup(registry: dict, name: object) -> object | None:
    """``registry[name]``, after loading the entry-point plugins if it is not there yet;
    None if it is not found either way."""
    try:
        found = registry.get(name)  # type: ignore[call-overload]
    except TypeError:  # an unhashable name
        return None
    if found is None and isinstance(name, str) and load_entry_points():
        found = registry.get(name)
    return found
