"""What a drive says of its settings, for the command line and the docs.

A drive (:class:`~frictionstage.drive.DriveSignal`) declares each setting a user may give
as a flag with :func:`setting`, the dataclass field with its unit, its meaning and its
flag's name; :func:`drive_flags` reads them off a drive class, and the command line makes
its drive flags (``--amplitude``, ``--press-voltage``, a plugin drive's own) and their
help from them.  A mapping key of :meth:`~frictionstage.drive.DriveSignal.from_dict` that
is not a field (a file to read the samples from, say) is declared as a
:class:`DriveFlag` in the class's ``extra_flags``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["DriveFlag", "setting", "drive_flags", "flags_by_name"]


@dataclass(frozen=True)
class DriveFlag:
    """One drive setting given on the command line.

    Attributes
    ----------
    name : str
        The flag without its dashes (``"ellipse-ratio"``); its value lands in ``args`` under
        the name with underscores.
    key : str
        The drive's mapping key it sets (a field of the drive, or a key of its
        ``from_dict``).
    unit : str
        The unit of its value (``"V"``, ``"Hz"``, ``"deg"``; ``""`` for a plain number or a
        name).
    doc : str
        What it sets, in a few words.
    default : Any
        The drive's default (None: none, or the preset's).
    per_actuator : bool
        One value per actuator (``nargs="+"``).
    number : bool
        A number (else text).
    choices : tuple of str, optional
        The values it takes, if text from a list.
    metavar : str, optional
        The value's name in the help (default: from the unit).
    """

    name: str
    key: str
    unit: str
    doc: str
    default: Any = None
    per_actuator: bool = False
    number: bool = True
    choices: tuple[str, ...] | None = None
    metavar: str | None = None

    @property
    def dest(self) -> str:
        """The attribute of the parsed arguments that holds its value."""
        return self.name.replace("-", "_")

    @property
    def value_name(self) -> str:
        """The value's name in the help."""
        if self.metavar:
            return self.metavar
        return {"V": "V", "Hz": "HZ", "deg": "DEG", "s": "S", "m": "M"}.get(self.unit, "X")


def setting(
    default: Any = dataclasses.MISSING,
    *,
    unit: str,
    doc: str,
    flag: str | None = None,
    per_actuator: bool = False,
    number: bool = True,
    choices: tuple[str, ...] | None = None,
    metavar: str | None = None,
) -> Any:
    """A drive dataclass field with its unit and meaning; with ``flag``, also a
    command-line flag ``--flag`` of the drive (see :class:`DriveFlag`)."""
    meta = {
        "unit": unit,
        "doc": doc,
        "flag": flag,
        "per_actuator": per_actuator,
        "number": number,
        "choices": choices,
        "metavar": metavar,
    }
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def drive_flags(cls: type) -> tuple[DriveFlag, ...]:
    """The flags a drive class declares: its fields made with :func:`setting` and a
    ``flag``, in field order, then its ``extra_flags``."""
    out = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if not meta.get("flag"):
            continue
        default = None if f.default is dataclasses.MISSING else f.default
        out.append(
            DriveFlag(
                name=meta["flag"],
                key=f.name,
                unit=meta["unit"],
                doc=meta["doc"],
                default=default,
                per_actuator=meta["per_actuator"],
                number=meta["number"],
                choices=meta["choices"],
                metavar=meta["metavar"],
            )
        )
    return (*out, *getattr(cls, "extra_flags", ()))


def flags_by_name(drives: Mapping[str, type]) -> dict[str, dict[str, DriveFlag]]:
    """Every flag of the registered ``drives`` (kind -> class), by flag name, then by the
    kinds that take it (in registration order).

    Raises
    ------
    ValueError
        When two drives give one flag different kinds of values (one a number, the other
        text; one per actuator, the other one value), which one flag cannot parse.
    """
    out: dict[str, dict[str, DriveFlag]] = {}
    for kind, cls in drives.items():
        for fl in drive_flags(cls):
            seen = out.setdefault(fl.name, {})
            for other_kind, other in seen.items():
                if (other.number, other.per_actuator) != (fl.number, fl.per_actuator):
                    raise ValueError(
                        f"drive {kind!r}: flag --{fl.name} takes "
                        f"{_shape(fl)}, but the {other_kind!r} drive's takes {_shape(other)}"
                    )
            seen[kind] = fl
    return out


def _shape(fl: DriveFlag) -> str:
    what = "numbers" if fl.number else "text"
    return f"{what} per actuator" if fl.per_actuator else f"one value ({what})"
