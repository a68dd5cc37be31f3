"""The stage's pose and velocity as every result names them: one name, unit and long name
per quantity (``x_m`` [m] ... ``omega_rad_s`` [rad/s]), for the trajectory's columns,
``summary.json``, the study store, batch runs and the FMU's outputs; and the names that
were renamed so that every quantity has one name (:data:`RENAMED`), still accepted with a
deprecation warning (:func:`current_name`, :class:`RenamedKeys`)."""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Mapping
from typing import Any, NamedTuple

__all__ = [
    "Quantity",
    "POSE_QUANTITIES",
    "POSE_NAMES",
    "RENAMED",
    "RenamedKeys",
    "current_name",
    "with_current_names",
]


class Quantity(NamedTuple):
    """A quantity's name (with its unit, as results name their variables), SI unit and
    long name (with the thesis's symbol)."""

    name: str
    unit: str
    long_name: str


#: The stage's pose and velocity, in the order of the state (x, y, theta, vx, vy, omega).
POSE_QUANTITIES: tuple[Quantity, ...] = (
    Quantity("x_m", "m", "stage x displacement x_s"),
    Quantity("y_m", "m", "stage y displacement y_s"),
    Quantity("theta_rad", "rad", "stage rotation theta_s"),
    Quantity("vx_m_s", "m/s", "stage x velocity v_sx"),
    Quantity("vy_m_s", "m/s", "stage y velocity v_sy"),
    Quantity("omega_rad_s", "rad/s", "stage angular velocity v_s_theta"),
)
#: Their names, in that order.
POSE_NAMES: tuple[str, ...] = tuple(q.name for q in POSE_QUANTITIES)


#: Output names of earlier versions -> the one name of the quantity now (the names of
#: ``summary.json``'s ``solver`` and ``energy`` groups, of :class:`~frictionstage.simulate.
#: SolverStatistics` and :class:`~frictionstage.simulate.EnergyBalance`).  The study store,
#: its report, a study's ``derived`` list and a derived output's ``case.outputs`` accept the
#: old names with a :class:`DeprecationWarning`.
RENAMED: dict[str, str] = {
    "solver_steps": "steps",
    "contact_events": "events",
    "energy_residual_J": "balance_residual_J",
    "unexplained_energy_residual_J": "unexplained_residual_J",
}


def current_name(
    name: str, where: str, renamed: Mapping[str, str] = RENAMED, *, stacklevel: int = 3
) -> str:
    """``name`` as it is called now: a renamed one (see :data:`RENAMED`) with a
    :class:`DeprecationWarning` that says ``where`` it was met, any other unchanged."""
    new = renamed.get(name)
    if new is None:
        return name
    warnings.warn(
        f"frictionstage.{where}: the name {name!r} is deprecated: the quantity is called {new!r}",
        DeprecationWarning,
        stacklevel=stacklevel,
    )
    return new


class RenamedKeys(Mapping[str, Any]):
    """A read-only view of ``data`` that also answers to the old names of
    :data:`RENAMED`, each time with a :class:`DeprecationWarning`.  It iterates over the
    current names only."""

    def __init__(
        self, data: Mapping[str, Any], where: str, renamed: Mapping[str, str] = RENAMED
    ) -> None:
        self._data = data
        self._where = where
        self._renamed = renamed

    def __getitem__(self, name: str) -> Any:
        if name not in self._data and name in self._renamed:
            name = current_name(name, self._where, self._renamed)
        return self._data[name]

    def __contains__(self, name: object) -> bool:
        return name in self._data or (name in self._renamed and self._renamed[name] in self._data)

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __repr__(self) -> str:
        return f"RenamedKeys({dict(self._data)!r})"


def with_current_names(ds: Any, where: str, renamed: Mapping[str, str] = RENAMED) -> Any:
    """The dataset ``ds`` (of an earlier version, say) with its variables of old names
    under their current ones (:data:`RENAMED`), with one deprecation warning naming them;
    ``ds`` itself if it has none."""
    old = {k: v for k, v in renamed.items() if k in ds and v not in ds}
    if not old:
        return ds
    warnings.warn(
        f"frictionstage.{where}: the deprecated names {', '.join(old)} (written by an "
        f"earlier version) are read as {', '.join(old.values())}",
        DeprecationWarning,
        stacklevel=3,
    )
    return ds.rename(old)
