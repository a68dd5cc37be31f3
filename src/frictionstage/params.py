"""Stage parameters: validated, immutable, in SI units, with the thesis's values as a preset.

Every field carries its unit and the thesis symbol in its metadata.  A bad value fails at
construction with a :class:`ParameterError` that names the field and the reason.

Examples
--------
>>> p = StageParameters.preset("thesis")
>>> p.gap
1e-05
>>> p.replace(gap=1e-6).gap
1e-06
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from frictionstage.engine.layout import MAX_ACTUATORS, MIN_ACTUATORS

__all__ = [
    "ParameterError",
    "Rule",
    "POSITIVE",
    "NONNEGATIVE",
    "FINITE",
    "RULES",
    "check_number",
    "StageParameters",
    "PRESETS",
    "Preset",
    "PRESET_DRIVES",
    "PRESET_MODELS",
    "THESIS_CITATION",
    "REALISTIC_CITATION",
]

THESIS_CITATION = (
    "A High Precision Three Degrees of Freedom Friction Drive Stage (thesis), section 4.1 "
    "and appendix code s77.m (5/5/1999)"
)


class ParameterError(ValueError):
    """A parameter, option or input that is invalid; the message names it and says why."""


def read_toml(path: str | Path, where: str) -> tuple[dict[str, Any], str]:
    """The table of a TOML file and its text (a leading byte-order mark skipped).

    Raises
    ------
    ParameterError
        Starting with ``where`` (``"params file 'p.toml'"``): a missing file, a folder, an
        unreadable file, text that is not UTF-8 (with the byte and its offset), or malformed
        TOML (with the parser's line and column).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ParameterError(f"{where}: no such file") from None
    except IsADirectoryError:
        raise ParameterError(f"{where}: is a folder, not a file") from None
    except OSError as exc:
        raise ParameterError(f"{where}: cannot read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as exc:
        raise ParameterError(
            f"{where}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start})"
        ) from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{where}: malformed TOML ({exc})") from None


@dataclass(frozen=True)
class Rule:
    """A validation rule of a number: a validator, ``rule(name, value) -> float``.

    Attributes
    ----------
    name : str
        What it is called in metadata and messages (``"positive"``).
    text : str
        What it asks, for help texts (``"> 0"``).
    """

    name: str
    text: str

    def __call__(self, name: str, value: Any) -> float:
        """``value`` as a float, or a :class:`ParameterError` naming ``name``."""
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ParameterError(f"{name}: must be a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ParameterError(f"{name}: must be finite, got {v}")
        if self is POSITIVE and not v > 0.0:
            raise ParameterError(f"{name}: must be positive, got {v}")
        if self is NONNEGATIVE and v < 0.0:
            raise ParameterError(f"{name}: must not be negative, got {v}")
        return v


#: Finite, > 0.
POSITIVE = Rule("positive", "> 0")
#: Finite, >= 0.
NONNEGATIVE = Rule("nonnegative", ">= 0")
#: Any finite number.
FINITE = Rule("finite", "finite")
#: The number rules by name.
RULES: dict[str, Rule] = {r.name: r for r in (POSITIVE, NONNEGATIVE, FINITE)}
#: Rules of the sequence fields of :class:`StageParameters` (checked by it).
_SEQUENCE_RULES = ("angles", "actuator_angles", "radii")


def as_rule(rule: Rule | str) -> Rule:
    """The :class:`Rule` for ``rule`` (a Rule or its name).

    Raises
    ------
    ValueError
        For an unknown name (a mistake in the code that names it, found when the field
        is defined, not when a value is checked).
    """
    if isinstance(rule, Rule):
        return rule
    try:
        return RULES[rule]
    except (KeyError, TypeError):
        raise ValueError(f"unknown rule {rule!r}; valid: {', '.join(RULES)}") from None


def _p(default: Any, unit: str, symbol: str, doc: str, rule: Rule | str) -> Any:
    """A dataclass field with its unit, thesis symbol, description and validation rule.

    ``rule`` is a :class:`Rule` (:data:`POSITIVE`, :data:`NONNEGATIVE`, :data:`FINITE`,
    or their names) or one of the sequence rules ``"angles"`` (three finite angles in
    degrees), ``"actuator_angles"`` and ``"radii"``.
    """
    checked: Rule | str = rule if rule in _SEQUENCE_RULES else as_rule(rule)
    return field(
        default=default,
        metadata={"unit": unit, "symbol": symbol, "doc": doc, "rule": checked},
    )


@dataclass(frozen=True)
class StageParameters:
    """Physical parameters of an X-Y-theta friction-drive stage on N tripod actuators (SI).

    The defaults are the thesis's values (section 4.1 and ``s77.m``); see
    :meth:`preset` for named sets.  All fields are keyword-only in practice; use
    :meth:`replace` to override single values by name.

    Attributes
    ----------
    stage_mass : float
        Stage mass ``Ms`` [kg].
    stage_inertia : float
        Stage moment of inertia about z, ``I`` [kg m^2].
    element_mass : float
        Mass of one piezoelectric element ``Ma`` [kg].
    element_compliance : float
        Mechanical compliance of one piezoelectric element ``Cm`` [m/N] (stiffness
        ``km = 1/Cm``).
    transformer_modulus : float
        Electromechanical transformer modulus ``N`` [N/V].
    contact_stiffness : float
        Normal stiffness of the friction material ``kz`` [N/m] (``1/Cz``).
    bearing_damping : float
        Viscous resistance of the stage bearings in x and y, ``bs`` [kg/s].
    rotational_damping : float
        Viscous resistance of the bearings in rotation, ``b_theta`` [N m s].
    element_damping : float
        Mechanical resistance of one piezoelectric element ``ba`` [kg/s].
    viscous_friction : float
        Viscous friction resistance at the contact, ``Rv = bx = by`` [kg/s].
    friction_coefficient : float
        Coulomb friction coefficient ``mu`` [-].
    element_radius : float
        Radius of the circle on which the three elements of a tripod stand, ``r`` [m].
    tip_length : float
        Distance from the elements' plane centroid to the tip, ``rp`` [m].
    actuator_radius : float
        Radius of the circle on which the three actuators stand, ``ra`` [m].
    actuator_angles_deg : tuple of float
        Angular positions of the actuators [deg], one per actuator (3 to 6 of them);
        actuator ``j`` is at ``(a_j, b_j) = ra_j (cos, sin)(angle_j)``.
    actuator_radii : tuple of float or None
        Per-actuator radius ``ra_j`` [m] (default: ``actuator_radius`` for all).
    element_angles_deg : tuple of float
        Angular positions of the three elements of each tripod on the circle of radius
        ``r`` [deg].
    gap : float
        Gap between the tip and the stage underside at zero voltage, ``delta`` [m]; contact
        of actuator ``j`` holds while its tip height ``za_j >= gap``.
    gravity : float
        Gravitational acceleration ``g`` [m/s^2] (listed by the thesis, unused by its model).
    preload : float
        Preload force ``fp`` [N] (listed by the thesis, unused by its model).
    element_capacitance : float
        Electrical (clamped) capacitance of one piezoelectric element ``C0`` [F]: what the
        amplifier charges (the model is driven by voltage, so it changes no motion; the
        datasheet's peak current and reactive power use it).  The thesis gives none; the
        default is derived from its ``N`` and ``Cm`` through the coupling factor of a PZT
        stack, ``k33^2 = N^2 Cm / C0`` with ``k33 = 0.7`` (soft PZT, PIC151: 0.69; K.
        Uchino, Piezoelectric Actuators and Ultrasonic Motors, Kluwer 1997, ch. 2):
        ``C0 = 8^2 * 2e-8 / 0.49 = 2.6e-6`` F.
    """

    stage_mass: float = _p(1.0, "kg", "Ms", "stage mass", "positive")
    stage_inertia: float = _p(5e-3, "kg m^2", "I", "stage moment of inertia about z", "positive")
    element_mass: float = _p(0.1, "kg", "Ma", "mass of one piezoelectric element", "positive")
    element_compliance: float = _p(
        2e-8, "m/N", "Cm", "mechanical compliance of one piezoelectric element", "positive"
    )
    transformer_modulus: float = _p(
        8.0, "N/V", "N", "electromechanical transformer modulus", "positive"
    )
    contact_stiffness: float = _p(
        1e7, "N/m", "kz", "normal stiffness of the friction material (1/Cz)", "positive"
    )
    bearing_damping: float = _p(
        1e4, "kg/s", "bs", "viscous resistance of the stage bearings in x and y", "nonnegative"
    )
    rotational_damping: float = _p(
        100.0, "N m s", "b_theta", "viscous resistance of the bearings in rotation", "nonnegative"
    )
    element_damping: float = _p(
        3e3, "kg/s", "ba", "mechanical resistance of one piezoelectric element", "nonnegative"
    )
    viscous_friction: float = _p(
        10.0, "kg/s", "Rv", "viscous friction resistance at the contact (bx = by)", "nonnegative"
    )
    friction_coefficient: float = _p(0.2, "1", "mu", "Coulomb friction coefficient", "nonnegative")
    element_radius: float = _p(
        0.02, "m", "r", "radius of the circle of the three elements of a tripod", "positive"
    )
    tip_length: float = _p(
        0.02, "m", "rp", "distance from the elements' plane to the tip", "positive"
    )
    actuator_radius: float = _p(
        0.08, "m", "ra", "radius of the circle of the three actuators", "positive"
    )
    actuator_angles_deg: tuple[float, ...] = _p(
        (0.0, 120.0, 240.0), "deg", "-", "angular positions of the actuators", "actuator_angles"
    )
    element_angles_deg: tuple[float, float, float] = _p(
        (0.0, 120.0, 240.0), "deg", "-", "angular positions of the elements of a tripod", "angles"
    )
    gap: float = _p(10e-6, "m", "delta", "tip-to-stage gap at zero voltage", "positive")
    gravity: float = _p(9.81, "m/s^2", "g", "gravitational acceleration", "nonnegative")
    preload: float = _p(100.0, "N", "fp", "preload force", "nonnegative")
    actuator_radii: tuple[float, ...] | None = _p(
        None, "m", "-", "per-actuator radius (default: actuator_radius for all)", "radii"
    )
    element_capacitance: float = _p(
        2.6e-6, "F", "C0", "electrical capacitance of one piezoelectric element", "positive"
    )

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            rule = f.metadata["rule"]
            if rule == "angles":
                object.__setattr__(self, f.name, _check_angles(f.name, value, 3, 3))
                continue
            if rule == "actuator_angles":
                object.__setattr__(
                    self, f.name, _check_angles(f.name, value, MIN_ACTUATORS, MAX_ACTUATORS)
                )
                continue
            if rule == "radii":
                if value is not None:
                    radii = _check_angles(f.name, value, 1, MAX_ACTUATORS)
                    for r in radii:
                        check_number(f.name, r, "positive")
                    object.__setattr__(self, f.name, radii)
                continue
            object.__setattr__(self, f.name, check_number(f.name, value, rule))
        if self.actuator_radii is not None and len(self.actuator_radii) != self.n_actuators:
            raise ParameterError(
                f"actuator_radii: needs one radius per actuator ({self.n_actuators}), got "
                f"{len(self.actuator_radii)}"
            )
        _check_tripod_layout(self.element_angles_deg, self.element_radius)
        _check_actuator_layout(self.actuator_positions(), self.actuator_angles_deg)

    # ------------------------------------------------------------------ construction
    @classmethod
    def preset(cls, name: str = "thesis") -> StageParameters:
        """The named parameter set.

        Parameters
        ----------
        name : str
            One of :data:`PRESETS` (``"thesis"`` is the default).

        Raises
        ------
        ParameterError
            If the name is unknown; the message lists the valid names.
        """
        try:
            factory = PRESETS[name]
        except (KeyError, TypeError):
            valid = ", ".join(sorted(PRESETS))
            raise ParameterError(
                f"preset: unknown preset {name!r}; valid presets: {valid}"
            ) from None
        return factory()

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Readable names of all parameters, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def describe(cls) -> dict[str, dict[str, str]]:
        """Unit, thesis symbol and description of every parameter, keyed by name."""
        return {
            f.name: {
                "unit": f.metadata["unit"],
                "symbol": f.metadata["symbol"],
                "doc": f.metadata["doc"],
            }
            for f in dataclasses.fields(cls)
        }

    @classmethod
    def resolve_name(cls, name: str) -> str:
        """The readable field name for ``name`` (a field name or a thesis symbol).

        Raises
        ------
        ParameterError
            If ``name`` is neither; the message lists the valid names.
        """
        names = cls.field_names()
        if name in names:
            return name
        by_symbol = {
            f.metadata["symbol"]: f.name
            for f in dataclasses.fields(cls)
            if f.metadata["symbol"] != "-"
        }
        if name in by_symbol:
            return by_symbol[name]
        raise ParameterError(f"{name}: unknown parameter; valid names: {', '.join(names)}")

    def replace(self, **changes: Any) -> StageParameters:
        """A copy with some values changed (names or thesis symbols), validated again.

        Raises
        ------
        ParameterError
            For an unknown name, a bad value, or a field given twice (by its name and its
            thesis symbol) with different values; the message names both.
        """
        return dataclasses.replace(self, **type(self)._resolved(changes))

    @classmethod
    def _resolved(cls, changes: Mapping[str, Any], how: str = "{key} = {value!r}") -> dict:
        """``changes`` by field name; a field named twice (``kz`` and ``contact_stiffness``)
        with different values is refused, naming both as ``how`` formats them."""
        out: dict[str, Any] = {}
        given: dict[str, str] = {}
        for key, value in changes.items():
            name = cls.resolve_name(str(key))
            if name in out and not _same_value(out[name], value):
                raise ParameterError(
                    f"{given[name]} and {how.format(key=key, value=value)} both set {name}; "
                    "give one"
                )
            out[name] = value
            given[name] = how.format(key=key, value=value)
        return out

    def with_overrides(self, assignments: list[str] | tuple[str, ...]) -> StageParameters:
        """A copy with ``NAME=VALUE`` strings applied (the CLI's ``--set``).

        Angles take comma-separated values, e.g. ``actuator_angles_deg=0,120,240``.
        """
        changes: dict[str, Any] = {}
        given: dict[str, str] = {}
        for item in assignments:
            if "=" not in item:
                raise ParameterError(f"--set {item!r}: expected NAME=VALUE")
            key, _, text = item.partition("=")
            name = self.resolve_name(key.strip())
            value = _parse_value(name, text.strip())
            if name in changes and not _same_value(changes[name], value):
                raise ParameterError(
                    f"--set {given[name]} and --set {item.strip()} both set {name}; give one"
                )
            changes[name] = value
            given[name] = item.strip()
        return self.replace(**changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping of field name to value (angles as lists; unset radii left out)."""
        out: dict[str, Any] = {}
        for name in self.field_names():
            value = getattr(self, name)
            if value is None:
                continue
            out[name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        *,
        base: StageParameters | None = None,
        source: str = "parameters",
    ) -> StageParameters:
        """Parameters from a mapping, on top of ``base`` (default: the thesis preset).

        A key ``preset`` selects the base set; every other key must be a parameter name
        or thesis symbol.
        """
        data = dict(data)
        if "preset" in data:
            base = cls.preset(data.pop("preset"))
        base = base if base is not None else cls()
        data = {k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()}
        try:
            changes = cls._resolved(data)
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None
        try:
            return base.replace(**changes)
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None

    @classmethod
    def from_toml(cls, path: str | Path, *, base: StageParameters | None = None) -> StageParameters:
        """Parameters from a TOML file (on top of ``base``, else of the file's ``preset``).

        The file holds ``NAME = VALUE`` lines at top level or under a ``[parameters]``
        table, and optionally ``preset = "NAME"`` for the base set.  A ``[model]`` table
        (model options) is read by :meth:`frictionstage.modeloptions.ModelOptions.from_toml`.

        Raises
        ------
        ParameterError
            If the file is missing, is not valid TOML, or holds an unknown name or a bad
            value.
        """
        path = Path(path)
        data, _ = read_toml(path, f"params file {str(path)!r}")
        data.pop("model", None)  # model options: see ModelOptions.from_toml
        if "parameters" in data:
            table = data.pop("parameters")
            if not isinstance(table, dict):
                raise ParameterError(f"params file {str(path)!r}: [parameters] must be a table")
            merged = {**{k: v for k, v in data.items() if k == "preset"}, **table}
            extra = [k for k in data if k != "preset"]
            if extra:
                raise ParameterError(
                    f"params file {str(path)!r}: unexpected top-level keys {extra}"
                )
            data = merged
        if base is not None:
            data.pop("preset", None)  # an explicit base (the command line's --preset) wins
        return cls.from_dict(data, base=base, source=f"params file {str(path)!r}")

    def to_toml(self, path: str | Path) -> None:
        """Write all parameters to a TOML file under a ``[parameters]`` table."""
        import tomli_w

        Path(path).write_text(tomli_w.dumps({"parameters": self.to_dict()}), encoding="utf-8")

    # ------------------------------------------------------------------ derived geometry
    @property
    def element_stiffness(self) -> float:
        """Element stiffness ``km = 1/Cm`` [N/m]."""
        return 1.0 / self.element_compliance

    @property
    def n_actuators(self) -> int:
        """Number of actuators ``N``."""
        return len(self.actuator_angles_deg)

    @property
    def radii(self) -> np.ndarray:
        """Radius of each actuator's position ``ra_j`` [m], shape (N,)."""
        if self.actuator_radii is None:
            return np.full(self.n_actuators, self.actuator_radius)
        return np.asarray(self.actuator_radii, dtype=float)

    def actuator_positions(self) -> np.ndarray:
        """Fixed positions ``(a_j, b_j)`` of the actuators, shape (N, 2) [m]."""
        ang = np.deg2rad(np.asarray(self.actuator_angles_deg, dtype=float))
        return self.radii[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])

    def element_positions(self) -> np.ndarray:
        """Positions ``(x_i, y_i)`` of the three elements of a tripod, shape (3, 2) [m]."""
        ang = np.deg2rad(np.asarray(self.element_angles_deg, dtype=float))
        return self.element_radius * np.column_stack([np.cos(ang), np.sin(ang)])


def check_number(name: str, value: Any, rule: Rule | str = FINITE) -> float:
    """``value`` as a float, or a :class:`ParameterError` naming ``name`` and the reason.

    ``rule`` is a :class:`Rule` or its name: ``"finite"``, ``"nonnegative"`` (finite,
    >= 0) or ``"positive"`` (> 0); an unknown name is a ValueError.
    """
    return as_rule(rule)(name, value)


def _check_angles(name: str, value: Any, least: int, most: int) -> tuple[float, ...]:
    """A tuple of ``least`` to ``most`` finite numbers (the message names ``name``)."""
    what = f"{least}" if least == most else f"{least} to {most}"
    if isinstance(value, (str, bytes)):
        raise ParameterError(f"{name}: must be {what} numbers, got {value!r}")
    try:
        items = tuple(value)
    except TypeError:
        raise ParameterError(f"{name}: must be {what} numbers, got {value!r}") from None
    if not least <= len(items) <= most:
        raise ParameterError(f"{name}: must be {what} numbers, got {len(items)}")
    return tuple(check_number(name, v, "finite") for v in items)


def _check_tripod_layout(angles_deg: tuple[float, float, float], radius: float) -> None:
    ang = np.deg2rad(np.asarray(angles_deg))
    # Twice the signed area of the elements' triangle (the denominator of equations 2-3),
    # over radius^2: on the unit circle, so that no radius overflows it.
    x, y = np.cos(ang), np.sin(ang)
    det = (x[1] * y[2] - x[2] * y[1]) - (x[0] * y[2] - x[2] * y[0]) + (x[0] * y[1] - x[1] * y[0])
    if abs(det) < 1e-6:
        raise ParameterError(
            f"element_angles_deg: the three elements of a tripod are collinear or coincide "
            f"({list(angles_deg)}); the tip position (equations 1-3) is undefined"
        )


def _check_actuator_layout(pts: np.ndarray, angles_deg: tuple[float, ...]) -> None:
    scale = float(np.max(np.hypot(pts[:, 0], pts[:, 1])))
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            if np.hypot(*(pts[i] - pts[j])) < 1e-9 * scale:
                raise ParameterError(
                    f"actuator_angles_deg: actuators {i + 1} and {j + 1} stand at the same place "
                    f"({list(angles_deg)})"
                )


def _same_value(a: Any, b: Any) -> bool:
    """Whether two given values of one field agree (lists and tuples alike)."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return False


def _parse_value(name: str, text: str) -> Any:
    if name.endswith("_deg") or name == "actuator_radii":
        parts = [s for s in text.replace(" ", "").split(",") if s]
        try:
            return tuple(float(s) for s in parts)
        except ValueError:
            raise ParameterError(
                f"{name}: expected comma-separated numbers, got {text!r}"
            ) from None
    try:
        return float(text)
    except ValueError:
        raise ParameterError(f"{name}: expected a number, got {text!r}") from None


def _thesis() -> StageParameters:
    """The thesis's stage (section 4.1, ``s77.m``); ``delta = 10e-6`` m as the code sets it."""
    return StageParameters()


REALISTIC_CITATION = (
    "Order-of-magnitude values for a small ultrasonic piezo stage, derived from typical PZT "
    "material data and motor figures in K. Uchino, Piezoelectric Actuators and Ultrasonic "
    "Motors (Kluwer, 1997) and T. Sashida, T. Kenjo, An Introduction to Ultrasonic Motors "
    "(Oxford, 1993); see frictionstage.params._realistic for the derivation of each value"
)


def _realistic() -> StageParameters:
    """A small preloaded ultrasonic stage: light rolling bearings, tens-of-kHz drive.

    Not one product's datasheet: each value is derived from typical material data (see
    :data:`REALISTIC_CITATION`), as follows.

    - Elements: PZT multilayer stacks 5 x 5 x 10 mm.  Density ~7.8 g/cm^3 gives
      ``Ma = 2e-3`` kg; an effective Young's modulus ~50 GPa gives ``km = E A / L =
      1.25e8`` N/m (``Cm = 8e-9`` m/N), a first resonance ``sqrt(km/Ma)/2pi`` ~ 40 kHz;
      ``d33`` ~ 500 pm/V over 100 layers of 0.1 mm gives a free stroke of 5e-8 m/V, hence
      ``N = km * 5e-8`` = 6.25 N/V; a mechanical quality factor ~50 (soft PZT) gives
      ``ba = sqrt(km Ma) / Q`` = 10 kg/s; 100 layers of 0.1 mm, 5 x 5 mm, relative
      permittivity ~1750 give ``C0 = 100 eps A / t = 3.9e-7`` F.
    - Drive (see :data:`PRESET_DRIVES`): 30 kHz, below the element resonance as resonant
      ultrasonic motors are driven, 40 V.
    - Contact: an alumina friction pad, ``kz = 5e7`` N/m; ceramic-on-ceramic friction
      ``mu = 0.3``; small viscous term ``Rv = 1`` kg/s; a preload ``fp = 30`` N, tens of
      newtons as in small ultrasonic motors, used with ``normal_contact="preload"`` (see
      :data:`PRESET_MODELS`); a 1 um clearance at zero voltage and no load.
    - Stage: 0.5 kg, a 10 cm disc (``I = m r^2 / 2 = 6.25e-4`` kg m^2) on rolling bearings
      with low damping ``bs = 20`` kg/s and ``b_theta = bs * (35 mm)^2`` ~ 0.025 N m s.
    - Geometry: elements on a 5 mm circle, an 8 mm tip, actuators on a 35 mm circle.
    """
    return StageParameters(
        stage_mass=0.5,
        stage_inertia=6.25e-4,
        element_mass=2e-3,
        element_compliance=8e-9,
        transformer_modulus=6.25,
        contact_stiffness=5e7,
        bearing_damping=20.0,
        rotational_damping=0.025,
        element_damping=10.0,
        viscous_friction=1.0,
        friction_coefficient=0.3,
        element_radius=5e-3,
        tip_length=8e-3,
        actuator_radius=0.035,
        gap=1e-6,
        gravity=9.81,
        preload=30.0,
        element_capacitance=3.9e-7,
    )


@dataclass(frozen=True)
class Preset:
    """A named set of values: the stage, the drive settings and the model options that go
    together, with where they come from.  Calling it gives its :class:`StageParameters`.

    Attributes
    ----------
    name : str
        The name (``--preset NAME``, ``preset = "NAME"``).
    summary : str
        One line for help texts.
    citation : str
        Where the values come from.
    stage : callable
        Builds the stage parameters.
    drive : mapping
        The elliptical drive's ``amplitude`` [V], ``frequency`` [Hz] and ``ellipse_ratio``.
    model : mapping
        :class:`~frictionstage.modeloptions.ModelOptions` keyword arguments.
    """

    name: str
    summary: str
    citation: str
    stage: Any
    drive: Mapping[str, float]
    model: Mapping[str, Any]

    def __call__(self) -> StageParameters:
        return self.stage()

    def describe(self) -> str:
        """``name: summary (amplitude V, frequency Hz)`` for help texts."""
        d = self.drive
        return f"{self.name}: {self.summary} ({d['amplitude']:g} V, {d['frequency']:g} Hz)"


#: The presets by name: each one object with its stage, drive settings, model and citation.
PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset(
            "thesis",
            "the thesis's stage, section 4.1 and s77.m",
            THESIS_CITATION,
            _thesis,
            {"amplitude": 150.0, "frequency": 1e3, "ellipse_ratio": 2.0},
            {},
        ),
        Preset(
            "realistic",
            "a small preloaded ultrasonic stage from typical PZT data",
            REALISTIC_CITATION,
            _realistic,
            {"amplitude": 40.0, "frequency": 30e3, "ellipse_ratio": 2.0},
            {"normal_contact": "preload"},
        ),
    )
}

#: Drive settings that go with each preset (amplitude [V], frequency [Hz], ellipse ratio):
#: a view of :data:`PRESETS`.
PRESET_DRIVES: dict[str, dict[str, float]] = {n: dict(p.drive) for n, p in PRESETS.items()}

#: Model options that go with each preset (``ModelOptions`` keyword arguments): a view of
#: :data:`PRESETS`.
PRESET_MODELS: dict[str, dict[str, str]] = {n: dict(p.model) for n, p in PRESETS.items()}
