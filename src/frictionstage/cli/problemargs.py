"""The problem a command runs, from its flags: the problem file, ``--preset``, ``--set`` and
the flags that name a field, each field given once (see :mod:`frictionstage.cli`)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from frictionstage.params import ParameterError


# ---------------------------------------------------------------------- building a problem
def _parse_set_value(path: str, text: str) -> Any:
    """A ``--set`` value: a TOML literal (numbers, strings, lists), else the plain text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if "," in text:
            return [_parse_set_value(path, part.strip()) for part in text.split(",")]
        return text


def _set_names(assignments: Sequence[str]) -> list[str]:
    """The field names ``--set`` changes (parameters resolved from thesis symbols)."""
    from frictionstage.params import StageParameters

    out = []
    for item in assignments:
        key = item.partition("=")[0].strip()
        if "." in key:
            out.append(key.rsplit(".", 1)[-1])
        elif key:
            try:
                out.append(StageParameters.resolve_name(key))
            except ParameterError:
                pass
    return out


def _field_of(key: str) -> str:
    """The dotted path a ``--set`` key changes (``kz`` and ``parameters.kz`` are
    ``parameters.contact_stiffness``)."""
    from frictionstage.params import StageParameters

    section, dot, rest = key.partition(".")
    if not dot:
        return f"parameters.{StageParameters.resolve_name(key)}"
    if section == "parameters" and "." not in rest:
        try:
            return f"parameters.{StageParameters.resolve_name(rest)}"
        except ParameterError:
            return key  # with_values names it
    return key


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return float(a) == float(b)
    return a == b


def _given_once(given: dict[str, tuple[str, Any]], path: str, how: str, value: Any) -> None:
    """Record that ``how`` sets ``path`` to ``value``; refused, naming both, when another
    input already set it to something else (one value per field)."""
    if path in given and not _same(given[path][1], value):
        raise ParameterError(f"{given[path][0]} and {how} both set {path}; give one")
    given.setdefault(path, (how, value))


#: Flags (their ``args`` names) that set one problem field each, by dotted path.
_FLAG_FIELDS = {
    "friction": ("--friction", "model.friction"),
}


def _flag_value(value: Any) -> Any:
    """A flag's value as a field takes it (numbers given as a list: a tuple)."""
    return tuple(value) if isinstance(value, list) else value


def _option_flag_fields() -> dict[str, tuple[str, str]]:
    """The model options' flags (``args`` name -> flag, dotted path), from
    :func:`~frictionstage.modeloptions.option_flags`."""
    from frictionstage.modeloptions import option_flags

    return {o.dest: (f"--{o.flag}", f"model.{o.dest}") for o in option_flags()}


def _drive_flag_fields() -> dict[str, tuple[str, str]]:
    """Every registered drive's flags (``args`` name -> flag, dotted path), as
    :mod:`frictionstage.driveflags` declares them."""
    from frictionstage.drive import DRIVES
    from frictionstage.driveflags import flags_by_name

    out = {}
    for name, by_kind in flags_by_name(DRIVES).items():
        fl = next(iter(by_kind.values()))
        out[fl.dest] = (f"--{name}", f"drive.{fl.key}")
    return out


def _check_one_value(args: argparse.Namespace) -> None:
    """Every field takes one value: two ``--set`` of one field (by name, symbol or path), or
    a ``--set`` and the flag of that field, with different values are refused, naming both."""
    given: dict[str, tuple[str, Any]] = {}
    for item in args.set:
        if "=" not in item:
            raise ParameterError(f"--set {item!r}: expected NAME=VALUE")
        key, _, text = item.partition("=")
        key = key.strip()
        _given_once(given, _field_of(key), f"--set {item.strip()}", _parse_set_value(key, text))
    if getattr(args, "command", None) not in ("simulate", "export-fmu", "analyze"):
        return  # the loop commands' flags change the plant, not the model
    from frictionstage.problem import solver_flags

    solver = {d: (f"--{flag}", f"solver.{d}") for d, flag, *_ in solver_flags()}
    every = {**_FLAG_FIELDS, **_option_flag_fields(), **solver, **_drive_flag_fields()}
    for name, (flag, path) in every.items():
        value = getattr(args, name, None)
        if value is not None and path in given:
            shown = " ".join(map(str, value)) if isinstance(value, list) else value
            _given_once(given, path, f"{flag} {shown}", value)


def _overrides(problem, assignments: Sequence[str]):
    """``--set`` on top of a problem: parameters by name or symbol, others by path."""
    import os

    from frictionstage.params import StageParameters

    names: list[str] = []
    paths: dict[str, Any] = {}
    for item in assignments:
        if "=" not in item:
            raise ParameterError(f"--set {item!r}: expected NAME=VALUE")
        key, _, text = item.partition("=")
        key = key.strip()
        if "." in key:
            paths[key] = _parse_set_value(key, text.strip())
            if key == "drive.waveform" and isinstance(paths[key], str):
                paths[key] = os.path.abspath(paths[key])  # a command-line path: this folder
        else:
            StageParameters.resolve_name(key)  # names the field when unknown
            names.append(item)
    if names:
        problem = problem.replace(parameters=problem.parameters.with_overrides(names))
    if paths:
        problem = problem.with_values(paths)
    return problem


def _file_preset(path: str) -> Any:
    """The ``preset`` a (readable, valid) problem file names, or None."""
    text = Path(path).read_bytes().decode("utf-8").removeprefix("\ufeff")
    return tomllib.loads(text).get("preset")


def load_problem_args(args: argparse.Namespace):
    """The problem file, then ``--preset``, then ``--set`` and the other flags.

    Precedence, lowest first: the problem file's values sit on its own ``preset``;
    ``--preset`` replaces that preset (the base the file's sections are applied to, with
    a note when the file named another); ``--set`` and the flags override both.  Every
    field takes one value: two inputs of one field on one level (``--set kz=...`` and
    ``--set contact_stiffness=...``, or ``--set drive.amplitude=...`` and ``--amplitude``)
    with different values are refused, naming both.

    Returns (problem, run table of the file).
    """
    from frictionstage.problem import Problem, load_problem

    _check_one_value(args)
    problem = Problem.from_preset(args.preset or "thesis")
    run: dict[str, Any] = {}
    if args.params is not None:
        # the file's values on top of its own preset, or of --preset when given
        problem, run = load_problem(args.params, preset=args.preset)
        own = _file_preset(args.params) if args.preset else None
        if own not in (None, args.preset):
            print(
                f"frictionstage {args.command}: note: --preset {args.preset} replaces the "
                f"file's preset = {own!r}",
                file=sys.stderr,
            )
    if getattr(args, "plugin", None):
        from frictionstage.plugins import load

        own_plugins = load(args.plugin, source="--plugin")
        problem = problem.replace(plugins=tuple(dict.fromkeys((*problem.plugins, *own_plugins))))
    problem = _overrides(problem, args.set)
    changes = {
        name: _flag_value(getattr(args, name))
        for name in ("friction", *_option_flag_fields())
        if getattr(args, name, None) is not None
    }
    if changes:
        problem = problem.replace(model=problem.model.replace(**changes))
    unused = problem.model.unused_parameters()
    for name in _set_names(args.set):
        if name in unused:
            raise ParameterError(f"--set {name}: {unused[name]}; the change would have no effect")
    return problem, run


def _drive_from_flags(args: argparse.Namespace, problem):
    """The drive of ``simulate``: the problem's, with the drive flags applied; a flag the
    chosen drive does not use is refused, naming it."""
    from frictionstage.drive import DRIVES, drive_from_mapping
    from frictionstage.driveflags import drive_flags
    from frictionstage.params import PRESET_DRIVES

    current = problem.drive
    kind = args.drive or current.kind
    every = _drive_flag_fields()
    own = {fl.dest: fl for fl in drive_flags(DRIVES[kind])} if kind in DRIVES else {}
    given = {name: getattr(args, name) for name in every if getattr(args, name, None) is not None}
    unused = [n for n in given if n not in own]
    if unused:
        settings = ", ".join(f"--{fl.name}" for fl in own.values()) or "none on the command line"
        raise ParameterError(
            f"{every[unused[0]][0]}: not used by the {kind} drive (its settings: {settings})"
        )
    given = {own[name].key: value for name, value in given.items()}
    if kind == "samples" == current.kind and "waveform" not in given:
        # the problem's own samples (e.g. simulate --params OUT/problem.toml), in memory
        return problem.with_values({f"drive.{k}": v for k, v in given.items()})
    if kind == current.kind and kind != "samples":
        table = current.to_dict()
    elif kind == "elliptical":
        preset = PRESET_DRIVES.get(problem.preset or "thesis", PRESET_DRIVES["thesis"])
        table = {"kind": kind, **preset}
    else:  # another kind: its own defaults
        table = {"kind": kind}
    fields = {f.name for f in dataclasses.fields(DRIVES[kind])}
    if "directions_deg" in fields and "directions_deg" not in table:
        table["directions_deg"] = [0.0] * problem.n_actuators
    for key, value in given.items():
        table[key] = list(value) if isinstance(value, list) else value
    if kind == "samples" and "waveform" not in table:
        raise ParameterError("--waveform: the samples drive needs a CSV file of the waveform")
    if kind == current.kind:
        return problem.replace(drive=drive_from_mapping(table, source="drive"))
    try:
        drive = drive_from_mapping(table, source="drive")
    except ParameterError as exc:  # a setting its flags do not give
        raise ParameterError(
            f"--drive {kind}: give the {kind} drive in the problem file ([drive] kind = "
            f"{kind!r} and its fields; {exc})"
        ) from None
    return problem.replace(drive=drive)
