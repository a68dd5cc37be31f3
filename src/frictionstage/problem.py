"""The problem description: everything a run needs but its duration, as one value.

A :class:`Problem` holds the stage parameters (with the actuator layout), the drive, the
model options and the solver options.  It is immutable and validated, it round-trips
through one TOML file, and every entry point takes it: :func:`frictionstage.simulate`,
batch runs and studies, the stepping interface (:class:`frictionstage.stepping.Stepper`),
the closed loop (as the plant and as the controller's model), the analysis, ``reproduce``
and the command line, which writes the problem it ran into its output folder as
``problem.toml`` so that any run can be repeated from its own output.

The TOML file::

    preset = "thesis"            # the base of every section (default "thesis")

    [parameters]                 # StageParameters fields or thesis symbols
    gap = 1e-6
    actuator_angles_deg = [0, 90, 180, 270]

    [model]                      # ModelOptions
    friction = "lugre"           # or a table: [model.friction] law = "lugre", sigma1 = ...

    [drive]                      # one of frictionstage.drive.DRIVES, by kind
    kind = "elliptical"
    directions_deg = [0, 0, 0, 0]
    amplitude = 150.0

    [solver]                     # SolverOptions
    rtol = 1e-8

A section that is left out takes the preset's values (its drive: an elliptical drive with
the preset's amplitude, frequency and ellipse ratio, every direction 0).  A ``[run]`` table
(``duration``) may accompany the problem for the command line; :func:`load_problem` returns
it beside the problem.

Examples
--------
>>> p = Problem.from_preset("thesis")
>>> p = p.with_values({"drive.amplitude": 120.0, "parameters.gap": 1e-6})
>>> p.drive.amplitudes, p.parameters.gap
((120.0, 120.0, 120.0), 1e-06)
>>> Problem.from_toml_string(p.to_toml_string()) == p
True
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.drive import (
    DriveSignal,
    EllipticalDrive,
    SampledDrive,
    drive_from_mapping,
)
from frictionstage.modeloptions import ModelOptions
from frictionstage.params import (
    PRESET_DRIVES,
    PRESET_MODELS,
    PRESETS,
    ParameterError,
    StageParameters,
    read_toml,
)
from frictionstage.problemdrive import _changed_drive, _holds_samples, _resized_drive

__all__ = ["Problem", "SolverOptions", "DEFAULT_RTOL", "load_problem", "SECTIONS"]

#: Default relative tolerance.  Tightening it 100x moves the pose after 100 cycles by
#: less than 0.1 nm in the thesis's three cases, and a 10 s run (10,000 cycles) of each
#: ends within 1e-9 relative of the converged answer (tests/test_convergence.py,
#: benchmarks/convergence.py).
DEFAULT_RTOL = 1e-8

#: A path to one element of a list field: ``drive.directions_deg[1]``.
_ELEMENT = re.compile(r"^(?P<field>[A-Za-z_][\w.]*)\[(?P<index>\d+)\]$")

#: The sections of a problem file, besides the top-level ``preset``.
SECTIONS = ("parameters", "model", "drive", "solver")


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(f"{name}: must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{name}: must be finite, got {v}")
    return v


def _integer(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            return int(value)
        raise ParameterError(f"{name}: must be a whole number, got {value!r}")
    return int(value)


def solver_flags() -> tuple[tuple[str, str, str, str, str, float], ...]:
    """The solver settings given by a flag: ``(field, flag, metavar, unit, help, default)``
    each, from :class:`SolverOptions`' field metadata."""
    return tuple(
        (
            f.name,
            f.metadata["flag"],
            f.metadata["metavar"],
            f.metadata["unit"],
            f.metadata["doc"],
            f.default,
        )  # fmt: skip
        for f in dataclasses.fields(SolverOptions)
        if f.metadata.get("flag")
    )


@dataclass(frozen=True)
class SolverOptions:
    """Solver and output settings, validated at construction.

    Parameters
    ----------
    rtol : float
        Relative tolerance in [1e-14, 1); absolute tolerances are ``rtol`` times a
        characteristic magnitude of each state (elongation amplitude, its velocity, forces).
    sample_interval : float
        Interval of the output samples [s], taken from the dense output (default 1 us).
    max_step_fraction : float
        Largest step as a fraction of the drive period.
    simultaneity : float
        Contact switches closer than this [s] are taken as one instant.
    free_flight : {"exact", "integrate"}
        ``"exact"`` solves the phases with no tip in contact in closed form (they are linear;
        harmonic drives only); ``"integrate"`` steps through them like the rest.
    chunk_samples : int
        Samples held in memory between hand-overs to ``on_chunk`` (bounds memory).
    max_steps : int
        Safety limit on the number of steps of a run.
    """

    rtol: float = field(
        default=DEFAULT_RTOL,
        metadata={"flag": "rtol", "unit": "", "metavar": "R", "doc": "relative tolerance"},
    )
    sample_interval: float = field(
        default=1e-6,
        metadata={
            "flag": "sample-interval", "unit": "s", "metavar": "S",
            "doc": "trajectory sample interval",
        },
    )  # fmt: skip
    max_step_fraction: float = 0.125
    simultaneity: float = 1e-13
    free_flight: str = "exact"
    chunk_samples: int = 2_000
    max_steps: int = 50_000_000

    def __post_init__(self) -> None:
        for name in ("rtol", "sample_interval", "max_step_fraction", "simultaneity"):
            object.__setattr__(self, name, _number(name, getattr(self, name)))
        for name in ("chunk_samples", "max_steps"):
            object.__setattr__(self, name, _integer(name, getattr(self, name)))
        if not 0.0 < self.rtol < 1.0:
            raise ParameterError(f"rtol: must lie in (0, 1), got {self.rtol}")
        if self.rtol < 1e-14:
            raise ParameterError(
                f"rtol: below 1e-14 is beneath double-precision rounding, got {self.rtol}"
            )
        if not self.sample_interval > 0.0:
            raise ParameterError(f"sample_interval: must be positive, got {self.sample_interval}")
        if not 0.0 < self.max_step_fraction <= 1.0:
            raise ParameterError(
                f"max_step_fraction: must lie in (0, 1], got {self.max_step_fraction}"
            )
        if not self.simultaneity >= 0.0:
            raise ParameterError(f"simultaneity: must not be negative, got {self.simultaneity}")
        if self.free_flight not in ("exact", "integrate"):
            raise ParameterError(
                f"free_flight: must be 'exact' or 'integrate', got {self.free_flight!r}"
            )
        if self.chunk_samples < 16:
            raise ParameterError(f"chunk_samples: must be at least 16, got {self.chunk_samples}")
        if self.max_steps < 1:
            raise ParameterError(f"max_steps: must be positive, got {self.max_steps}")

    def replace(self, **changes: Any) -> SolverOptions:
        unknown = [k for k in changes if k not in _SOLVER_FIELDS]
        if unknown:
            raise ParameterError(
                f"solver: unknown option {unknown[0]!r}; valid: {', '.join(_SOLVER_FIELDS)}"
            )
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_mapping(
        cls, data: Mapping[str, Any], source: str = "solver", base: SolverOptions | None = None
    ) -> SolverOptions:
        if not isinstance(data, Mapping):
            raise ParameterError(f"{source}: must be a table, got {data!r}")
        try:
            return (base or cls()).replace(**dict(data))
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None


_SOLVER_FIELDS = tuple(f.name for f in dataclasses.fields(SolverOptions))


def _preset_drive(preset: str, n_actuators: int) -> EllipticalDrive:
    settings = PRESET_DRIVES.get(preset, PRESET_DRIVES["thesis"])
    return EllipticalDrive((0.0,) * n_actuators, **settings)


@dataclass(frozen=True)
class Problem:
    """A stage, its drive, the model and the solver: what a run needs but its duration.

    Parameters
    ----------
    parameters : StageParameters
        The stage (with its actuator layout).
    drive : DriveSignal, optional
        The element voltages (default: the preset's elliptical drive, every direction 0).
    model : ModelOptions, optional
        Friction law, kinematics, tripod, normal contact, external load (default: the
        preset's, the thesis model for ``"thesis"``).
    solver : SolverOptions, optional
        Tolerances and sampling.
    preset : str, optional
        The preset the problem was built on (recorded in the TOML file; the parameters
        themselves are always written out in full).
    plugins : tuple of str, optional
        Modules that register the units the problem uses (a user's friction law or drive):
        module names or ``.py`` files, imported when the problem is built and kept in
        canonical form (:func:`frictionstage.plugins.resolve`), so that the problem file it
        writes, and a copy sent to a study worker, import them again.

    Raises
    ------
    ParameterError
        If a part has the wrong type, the drive is for another number of actuators than
        the stage has, or the model and drive do not go together (the message names the
        field).
    """

    parameters: StageParameters = field(default_factory=StageParameters)
    drive: DriveSignal | None = None
    model: ModelOptions = field(default_factory=ModelOptions)
    solver: SolverOptions = field(default_factory=SolverOptions)
    preset: str | None = None
    plugins: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.plugins:
            from frictionstage.plugins import load

            object.__setattr__(self, "plugins", load(self.plugins))
        elif not isinstance(self.plugins, tuple):
            object.__setattr__(self, "plugins", tuple(self.plugins))
        checks = (
            ("parameters", StageParameters),
            ("model", ModelOptions),
            ("solver", SolverOptions),
        )
        for name, cls in checks:
            value = getattr(self, name)
            if not isinstance(value, cls):
                raise ParameterError(f"{name}: expected {cls.__name__}, got {type(value).__name__}")
        if self.preset is not None and self.preset not in PRESETS:
            raise ParameterError(
                f"preset: unknown preset {self.preset!r}; valid presets: {', '.join(PRESETS)}"
            )
        if self.drive is None:
            object.__setattr__(
                self,
                "drive",
                _preset_drive(self.preset or "thesis", self.parameters.n_actuators),
            )
        if not isinstance(self.drive, DriveSignal):
            raise ParameterError(f"drive: expected a DriveSignal, got {type(self.drive).__name__}")
        if self.drive.n_actuators != self.parameters.n_actuators:
            raise ParameterError(
                f"directions: the drive is for {self.drive.n_actuators} actuators, the stage "
                f"has {self.parameters.n_actuators} (actuator_angles_deg)"
            )
        self.model.check(self.parameters, self.drive)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_preset(cls, name: str = "thesis") -> Problem:
        """The named preset's stage, drive and model (see :data:`frictionstage.PRESETS`)."""
        params = StageParameters.preset(name)
        model = ModelOptions(**PRESET_MODELS.get(name, {}))
        return cls(parameters=params, model=model, preset=name)

    def replace(self, **changes: Any) -> Problem:
        """A copy with whole parts replaced (``parameters=``, ``drive=``, ...), validated."""
        parts = (*SECTIONS, "preset", "plugins")
        unknown = [k for k in changes if k not in parts]
        if unknown:
            raise ParameterError(f"problem: unknown part {unknown[0]!r}; valid: {', '.join(parts)}")
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ mappings and TOML
    def to_dict(self) -> dict[str, Any]:
        """The problem as a TOML-ready mapping (the parameters in full)."""
        out: dict[str, Any] = {}
        if self.preset is not None:
            out["preset"] = self.preset
        if self.plugins:
            out["plugins"] = list(self.plugins)
        out["parameters"] = self.parameters.to_dict()
        out["model"] = self.model.to_dict()
        out["drive"] = self.drive.to_dict()  # type: ignore[union-attr]
        out["solver"] = self.solver.to_dict()
        return out

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        *,
        base: Problem | None = None,
        base_dir: str | Path | None = None,
        source: str = "problem",
    ) -> Problem:
        """A problem from a mapping: ``preset`` and the sections :data:`SECTIONS`.

        Each section is applied on top of ``base`` (default: the preset's problem).  For
        compatibility with plain parameter files, top-level ``NAME = VALUE`` entries are
        taken as parameters when there is no ``[parameters]`` section.
        """
        if not isinstance(data, Mapping):
            raise ParameterError(f"{source}: expected a table, got {data!r}")
        data = dict(data)
        data.pop("run", None)  # the command line's run settings: see load_problem
        plugins = _load_plugins(data.pop("plugins", ()), base, base_dir, source)
        preset = data.pop("preset", None)
        if preset is not None and not isinstance(preset, str):
            raise ParameterError(f"{source}: preset: expected a name, got {preset!r}")
        # the preset recorded: the file's own, else the explicit base's, else none
        recorded = preset if preset is not None else (base.preset if base is not None else None)
        if base is None or preset is not None:
            base = cls.from_preset(preset or "thesis")
        param_table = data.pop("parameters", None)
        loose = {k: v for k, v in data.items() if k not in SECTIONS}
        if loose:
            if param_table is not None:
                raise ParameterError(f"{source}: unexpected top-level keys {sorted(loose)}")
            param_table = loose
            for k in loose:
                data.pop(k)
        params = base.parameters
        if param_table is not None:
            if not isinstance(param_table, Mapping):
                raise ParameterError(f"{source}: [parameters] must be a table")
            params = StageParameters.from_dict(
                param_table, base=base.parameters, source=f"{source} [parameters]"
            )
        model = base.model
        if "model" in data:
            model = ModelOptions.from_mapping(
                data["model"], source=f"{source} [model]", base=base.model
            )
        solver = base.solver
        if "solver" in data:
            solver = SolverOptions.from_mapping(
                data["solver"], source=f"{source} [solver]", base=base.solver
            )
        drive = base.drive
        if "drive" in data:
            table = data["drive"]
            if not isinstance(table, Mapping):
                raise ParameterError(f"{source} [drive]: must be a table")
            table = dict(table)
            kind = table.get("kind", "elliptical")
            base_drive = base.drive
            if base_drive is not None and base_drive.kind == kind and kind != "samples":
                merged = base_drive.to_dict()
                merged.update(table)
                if "directions_deg" not in table and kind in ("elliptical", "dc"):
                    merged["directions_deg"] = [0.0] * params.n_actuators
                table = merged
            directory = Path(base_dir) if base_dir is not None else None
            drive = drive_from_mapping(table, directory, source=f"{source} [drive]")
        elif drive is not None and drive.n_actuators != params.n_actuators:
            drive = _resized_drive(
                drive, params.n_actuators, f"{source} [parameters] actuator_angles_deg"
            )
        return cls(
            parameters=params,
            drive=drive,
            model=model,
            solver=solver,
            preset=recorded,
            plugins=plugins,
        )

    def to_toml_string(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.to_dict())

    @classmethod
    def from_toml_string(cls, text: str, **kwargs: Any) -> Problem:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"problem: malformed TOML ({exc})") from None
        return cls.from_dict(data, **kwargs)

    def to_toml(self, path: str | Path, *, run: Mapping[str, Any] | None = None) -> None:
        """Write the problem (and an optional ``[run]`` table) to a TOML file; a sampled
        waveform is written beside it as ``waveform.csv`` and the file names it (relative
        to itself) with its content hash, so the problem reads back from the folder alone.

        Raises
        ------
        ParameterError
            If a ``waveform.csv`` with other samples is already there.
        """
        import tomli_w

        path = Path(path)
        data = self.to_dict()
        if isinstance(self.drive, SampledDrive):
            wave = path.with_name("waveform.csv")
            if wave.exists() and not _holds_samples(wave, self.drive):
                raise ParameterError(
                    f"drive: {str(wave)!r} exists and holds another waveform; write the "
                    "problem to another folder"
                )
            self.drive.to_csv(wave)
            data["drive"]["waveform"] = wave.name
        if run:
            data["run"] = dict(run)
        path.write_text(tomli_w.dumps(data), encoding="utf-8")

    @classmethod
    def from_toml(cls, path: str | Path, *, base: Problem | None = None) -> Problem:
        """The problem in a TOML file (see the module docstring)."""
        return load_problem(path, base=base)[0]

    # ------------------------------------------------------------------ dotted paths
    def with_values(self, values: Mapping[str, Any]) -> Problem:
        """A copy with fields changed by dotted path, validated.

        Paths are ``parameters.NAME`` (a field or thesis symbol), ``model.OPTION`` (and
        ``model.friction.PARAMETER`` for a law parameter), ``drive.FIELD`` and
        ``solver.OPTION``; ``FIELD[k]`` changes element ``k`` (from 0) of a list field
        (``drive.directions_deg[1]``, ``parameters.actuator_angles_deg[2]``), a per-actuator
        field given as one number counting as that number for every actuator.  Sections no
        path touches are kept as they are.

        Raises
        ------
        ParameterError
            Naming the path, for an unknown path or a bad value.
        """
        values = self._with_elements(values)
        by_section: dict[str, dict[str, Any]] = {}
        for path, value in values.items():
            if not isinstance(path, str) or not path:
                raise ParameterError(f"{path!r}: a path must be a dotted name")
            if path == "preset":
                raise ParameterError(
                    "preset: cannot be varied as a path (start from Problem.from_preset)"
                )
            section, _, rest = path.partition(".")
            if section not in SECTIONS or not rest:
                raise ParameterError(
                    f"{path}: unknown path; valid: parameters.NAME, model.OPTION, drive.FIELD, "
                    "solver.OPTION"
                )
            if isinstance(value, np.generic):
                value = value.item()
            elif isinstance(value, np.ndarray):
                value = value.tolist()
            by_section.setdefault(section, {})[rest] = value
        changes: dict[str, Any] = {}
        if "parameters" in by_section:
            table: dict[str, Any] = {}
            for rest, value in by_section["parameters"].items():
                if "." in rest:
                    raise ParameterError(f"parameters.{rest}: unknown path")
                table[rest] = tuple(value) if isinstance(value, list) else value
            try:
                changes["parameters"] = self.parameters.replace(**table)
            except ParameterError as exc:
                raise _at_path("parameters", exc) from None
        if "model" in by_section:
            model_table = self.model.to_dict()
            for rest, value in by_section["model"].items():
                if rest.startswith("friction."):
                    fr = model_table["friction"]
                    if isinstance(fr, str):
                        law = {"law": fr}
                    elif isinstance(fr, Mapping):
                        law = dict(fr)
                    else:
                        raise ParameterError(
                            f"model.friction: expected a law name or a table of the law and "
                            f"its parameters, got {fr!r}"
                        )
                    law[rest.split(".", 1)[1]] = value
                    model_table["friction"] = law
                elif "." in rest:
                    raise ParameterError(f"model.{rest}: unknown path")
                else:
                    model_table[rest] = value
            try:
                changes["model"] = ModelOptions.from_mapping(model_table, source="model")
            except ParameterError as exc:
                raise _at_path("model", exc) from None
        if "solver" in by_section:
            for rest in by_section["solver"]:
                if "." in rest:
                    raise ParameterError(f"solver.{rest}: unknown path")
            try:
                changes["solver"] = SolverOptions.from_mapping(
                    by_section["solver"], source="solver", base=self.solver
                )
            except ParameterError as exc:
                raise _at_path("solver", exc) from None
        if "drive" in by_section:
            for rest in by_section["drive"]:
                if "." in rest:
                    raise ParameterError(f"drive.{rest}: unknown path")
            try:
                changes["drive"] = _changed_drive(self.drive, by_section["drive"])
            except ParameterError as exc:
                raise _at_path("drive", exc) from None
        elif "parameters" in changes and changes["parameters"].n_actuators != self.n_actuators:
            changes["drive"] = _resized_drive(
                self.drive, changes["parameters"].n_actuators, "parameters.actuator_angles_deg"
            )
        return dataclasses.replace(self, **changes)

    def _with_elements(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """``values`` with the element paths ``FIELD[k]`` folded into whole lists."""
        out: dict[str, Any] = {}
        lists: dict[str, list[Any]] = {}
        for path, value in values.items():
            m = _ELEMENT.match(path) if isinstance(path, str) else None
            if m is None:
                out[path] = value
                continue
            field_path, k = m.group("field"), int(m.group("index"))
            if field_path in values:
                raise ParameterError(f"{path}: {field_path} is given whole too")
            seq = lists.get(field_path)
            if seq is None:
                seq = lists[field_path] = self._sequence(field_path, path)
            if not 0 <= k < len(seq):
                raise ParameterError(
                    f"{path}: index {k} out of range; {field_path} has {len(seq)} values "
                    f"(0 to {len(seq) - 1})"
                )
            seq[k] = value.item() if isinstance(value, np.generic) else value
        out.update(lists)
        return out

    def _sequence(self, field_path: str, where: str) -> list[Any]:
        """The list value of ``field_path`` (a number of a per-actuator field: one per
        actuator; per-actuator radii left unset: ``actuator_radius`` for each)."""
        try:
            value = self.get(field_path)
        except ParameterError:
            value = None
            if field_path != "parameters.actuator_radii":
                raise ParameterError(f"{where}: {field_path}: unknown path") from None
        if value is None and field_path in ("parameters.actuator_radii", "parameters.ra"):
            value = [self.parameters.actuator_radius] * self.n_actuators
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not field_path.startswith("drive."):
                raise ParameterError(f"{where}: {field_path} is one number, not a list")
            value = [value] * self.n_actuators
        if not isinstance(value, (list, tuple)):
            raise ParameterError(f"{where}: {field_path} is not a list of values, got {value!r}")
        return list(value)

    def get(self, path: str) -> Any:
        """The value at a dotted path (see :meth:`with_values`; ``FIELD[k]`` is element
        ``k`` of a list field)."""
        m = _ELEMENT.match(path)
        if m is not None:
            seq = self._sequence(m.group("field"), path)
            k = int(m.group("index"))
            if not 0 <= k < len(seq):
                raise ParameterError(f"{path}: index {k} out of range (0 to {len(seq) - 1})")
            return seq[k]
        section, _, rest = path.partition(".")
        if section not in SECTIONS or not rest:
            raise ParameterError(f"{path}: unknown path")
        table = self.to_dict()[section]
        if section == "parameters":
            rest = StageParameters.resolve_name(rest)
        for part in rest.split("."):
            if isinstance(table, Mapping) and part in table:
                table = table[part]
            elif isinstance(table, str) and part != "law":
                raise ParameterError(f"{path}: unknown path")
            else:
                raise ParameterError(f"{path}: unknown path")
        return table

    # ------------------------------------------------------------------ derived
    @property
    def n_actuators(self) -> int:
        return self.parameters.n_actuators

    @property
    def period(self) -> float:
        """The drive period [s]."""
        return self.drive.period  # type: ignore[union-attr]

    def content(self) -> dict[str, Any]:
        """What decides the problem's results, as plain data: :meth:`to_dict` with a file
        the problem names (a sampled drive's waveform) given by its content hash alone.

        Equality, hashing and a study's fingerprint go by it: two problems whose waveforms
        hold the same samples are equal wherever the files are, and an edited file makes
        another problem.
        """
        out = self.to_dict()
        if "sha256" in out["drive"]:
            out["drive"].pop("waveform", None)
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Problem):
            return NotImplemented
        return self.content() == other.content()

    def __hash__(self) -> int:
        return hash(json.dumps(self.content(), sort_keys=True))

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # A copy in another process (a study worker) imports the plugins before it rebuilds
        # the parts, whose classes may live in them.
        import pickle

        state = pickle.dumps({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        return _unpickle_problem, (self.plugins, state)


def _unpickle_problem(plugins: tuple[str, ...], state: bytes) -> Problem:
    import pickle

    if plugins:
        from frictionstage.plugins import load

        load(plugins)
    values = pickle.loads(state)
    problem = object.__new__(Problem)
    for name, value in values.items():
        object.__setattr__(problem, name, value)
    return problem


def _load_plugins(
    value: Any, base: Problem | None, base_dir: str | Path | None, source: str
) -> tuple[str, ...]:
    """Import a file's ``plugins`` (relative files against ``base_dir``) before its
    sections are read; returns the base's plugins and these, canonical."""
    from frictionstage.plugins import load

    own = load(value, base_dir, source=f"{source}: plugins") if value else ()
    inherited = base.plugins if base is not None else ()
    return tuple(dict.fromkeys((*inherited, *own)))


def _at_path(section: str, exc: ParameterError) -> ParameterError:
    """``section: field: reason`` (or ``field: reason``) as ``section.field: reason``."""
    text = str(exc)
    prefix = f"{section}: "
    while text.startswith(prefix):
        text = text[len(prefix) :]
    head, sep, rest = text.partition(": ")
    if sep and " " not in head and "." not in head:
        return ParameterError(f"{section}.{head}: {rest}")
    return ParameterError(f"{section}: {text}")


def load_problem(
    path: str | Path, *, base: Problem | None = None, preset: str | None = None
) -> tuple[Problem, dict[str, Any]]:
    """The problem in a TOML file and its ``[run]`` table (empty if none).

    ``preset`` (the command line's ``--preset``) replaces the file's own ``preset``: the
    file's sections are applied on top of it.  Relative file names in the file (a
    waveform) are read from the file's folder.

    Raises
    ------
    ParameterError
        Naming the file: missing, unreadable, not UTF-8, malformed TOML, or a bad entry
        (the message names the section and field).
    """
    path = Path(path)
    where = f"params file {str(path)!r}"
    data, _ = read_toml(path, where)
    run = data.get("run", {})
    if not isinstance(run, dict):
        raise ParameterError(f"{where}: [run] must be a table")
    unknown_run = [k for k in run if k not in ("duration", "schedule")]
    if unknown_run:
        raise ParameterError(
            f"{where}: [run]: unknown key {unknown_run[0]!r}; valid: duration, schedule"
        )
    if "schedule" in run:
        from frictionstage.schedule import DriveSchedule

        if "duration" in run:
            raise ParameterError(
                f"{where}: [run]: a schedule sets the duration; give duration or schedule"
            )
        run["schedule"] = DriveSchedule.from_list(run["schedule"], f"{where}: [run] schedule")
    if "duration" in run:
        d = run["duration"]
        if (
            isinstance(d, bool)
            or not isinstance(d, (int, float))
            or not (math.isfinite(d) and d > 0)
        ):
            raise ParameterError(
                f"{where}: [run] duration: must be a positive number of seconds, got {d!r}"
            )
    if preset is not None:
        data["preset"] = preset
    problem = Problem.from_dict(data, base=base, base_dir=path.parent, source=where)
    return problem, dict(run)
