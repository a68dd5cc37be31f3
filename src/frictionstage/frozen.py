"""Read-only containers, so that a frozen value is frozen all the way down.

A :class:`~frictionstage.problem.Problem` and its parts are frozen dataclasses; the tables
they hold (a friction law's parameters, ``{"law": "lugre", "sigma0": 1e5}``) are kept as
:class:`FrozenDict` and their lists as tuples, so that no one can change a value behind the
validation, and hashing and equality see the values.  :func:`thaw` gives the plain
``dict``/``list`` form back for TOML and JSON.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

__all__ = ["FrozenDict", "freeze", "thaw"]


class FrozenDict(Mapping):
    """A read-only, hashable mapping (its values frozen too, see :func:`freeze`).

    Equal to any mapping with the same items; pickles as itself (to worker processes).
    """

    __slots__ = ("_items",)

    def __init__(self, data: Mapping[Any, Any] | None = None) -> None:
        items = {} if data is None else {k: freeze(v) for k, v in dict(data).items()}
        object.__setattr__(self, "_items", items)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"a FrozenDict cannot be changed (setting {name!r})")

    def __getitem__(self, key: Any) -> Any:
        return self._items[key]

    def __iter__(self) -> Iterator[Any]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Mapping):
            return self._items == dict(other)
        return NotImplemented

    def __hash__(self) -> int:
        return hash(frozenset(self._items.items()))

    def __repr__(self) -> str:
        return f"FrozenDict({self._items!r})"

    def __reduce__(self) -> tuple:
        return (FrozenDict, (thaw(self),))


def freeze(value: Any) -> Any:
    """``value`` made read-only: mappings as :class:`FrozenDict`, lists and tuples as
    tuples, arrays as read-only copies; anything else as it is."""
    if isinstance(value, FrozenDict):
        return value
    if isinstance(value, Mapping):
        return FrozenDict(value)
    if isinstance(value, (list, tuple)):
        return tuple(freeze(v) for v in value)
    if isinstance(value, np.ndarray):
        out = np.array(value)
        out.setflags(write=False)
        return out
    return value


def thaw(value: Any) -> Any:
    """The plain form of a :func:`freeze` d value: mappings as ``dict``, tuples as lists."""
    if isinstance(value, Mapping):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [thaw(v) for v in value]
    return value
