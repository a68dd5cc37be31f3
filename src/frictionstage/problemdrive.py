"""A :class:`~frictionstage.problem.Problem`'s drive as the problem changes: its fields
changed by path (:meth:`~frictionstage.problem.Problem.with_values`), carried over to a stage
with another number of actuators, and whether a waveform file already holds its samples
(:meth:`~frictionstage.problem.Problem.to_toml`).  :mod:`frictionstage.problem` imports
these helpers.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from frictionstage.drive import DriveSignal, SampledDrive, drive_from_mapping
from frictionstage.params import ParameterError


def _holds_samples(path: Path, drive: SampledDrive) -> bool:
    """Whether the waveform file at ``path`` holds exactly ``drive``'s samples."""
    try:
        return SampledDrive.from_csv(path, drive.interpolation).sha256 == drive.sha256
    except ParameterError:
        return False


def _changed_drive(drive: DriveSignal, values: Mapping[str, Any]) -> DriveSignal:
    """``drive`` with some of its :meth:`~DriveSignal.to_dict` fields changed.

    A sampled drive keeps its samples in memory (a new ``interpolation`` is applied to
    them); only a new ``waveform`` reads a file, and it must be an absolute path (a
    relative one has no file to be relative to).
    """
    if isinstance(drive, SampledDrive) and values.get("kind", drive.kind) == drive.kind:
        unknown = [k for k in values if k not in ("kind", "waveform", "interpolation")]
        if unknown:
            raise ParameterError(
                f"{unknown[0]}: not a field of a 'samples' drive; valid: waveform, interpolation"
            )
        interpolation = values.get("interpolation", drive.interpolation)
        if "waveform" in values:
            wave = values["waveform"]
            if not isinstance(wave, str) or not Path(wave).is_absolute():
                raise ParameterError(
                    f"waveform: expected an absolute path (a relative one has no file to be "
                    f"relative to), got {wave!r}"
                )
            return SampledDrive.from_csv(wave, interpolation)
        return SampledDrive(drive.times, drive.samples, interpolation, drive.source)
    table = drive.to_dict()
    table.update(values)
    return drive_from_mapping(table, source="drive")


def _resized_drive(drive: DriveSignal, n: int, reason: str) -> DriveSignal:
    """``drive`` for ``n`` actuators: the same drive when every actuator gets the same
    settings (each per-actuator list has one value repeated), else refused.

    Raises
    ------
    ParameterError
        Naming the drive field that differs between actuators (the drive cannot be
        carried over to another number of actuators), or a sampled drive.
    """
    old = drive.n_actuators
    hint = f"{reason} gives {n} actuators, the drive is for {old}; give the drive too"
    if isinstance(drive, SampledDrive):
        raise ParameterError(f"drive: {hint} (a waveform has columns per actuator)")
    table = drive.to_dict()
    for name, value in table.items():
        if isinstance(value, list) and len(value) == old:
            if any(v != value[0] for v in value[1:]):
                raise ParameterError(f"drive.{name}: {hint} (its {name} differs between actuators)")
            table[name] = [value[0]] * n
    try:
        return drive_from_mapping(table, source="drive")
    except ParameterError as exc:
        raise ParameterError(f"drive: {hint} ({exc})") from None
