"""What a compiled model is specialised for (:class:`CoreConfig`), and what it binds.

A configuration of the stage (its parameters, model options and drive) maps to the
:class:`CoreConfig` of the model that runs it (:func:`config_for`): the number of
actuators, the right-hand side (the thesis's or the general one, or external equations),
a vertical degree of freedom, the laws compiled in (the general model's, chosen at run
time by a code appended to their packed parameters: :func:`law_parameters`) and the
drive's kernel.  :func:`bindings` gives the compile-time globals a model's templates are
compiled with (its layout constants, the law switch and the drive kernel).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from frictionstage import friction as _friction
from frictionstage.engine.layout import StateLayout, state_layout
from frictionstage.friction import FRICTION_LAWS, FrictionLaw

__all__ = [
    "CoreConfig",
    "bindings",
    "builtin_laws",
    "config_for",
    "drive_data",
    "free_flight_exact",
    "law_group",
    "law_parameters",
]


@njit
def _no_cone(fp, fx, fy, fz):  # pragma: no cover - compiled
    """Stand-in cone margin of a law without a stick phase (never called)."""
    return 1.0


@njit
def _no_slip(fp, dvx, dvy):  # pragma: no cover - compiled
    """Stand-in slip margin of a law without a stick phase (never called)."""
    return 1.0


def builtin_laws() -> tuple[type[FrictionLaw], ...]:
    """The package's own friction laws, in registration order."""
    return tuple(c for c in FRICTION_LAWS.values() if c.__module__ == _friction.__name__)


def law_group(law: type[FrictionLaw], fast: bool = False) -> tuple[type[FrictionLaw], ...]:
    """The laws compiled into the core that runs ``law``, chosen at run time: for the
    general right-hand side every law of the package (the law's states per contact and its
    stick phase are run-time values there, and its compile costs several seconds); for the
    thesis's (``fast``), and for a user's law, the law alone (its right-hand side compiles
    in about a second, and one law and drive inlined compile in less than a switch over
    all of them)."""
    own = builtin_laws()
    if fast or law not in own:
        return (law,)
    return own


@dataclass(frozen=True)
class CoreConfig:
    """What a compiled core is specialised for: what changes array shapes and control flow.

    The general model's laws, its kinematics, tripod and ``state``/``algebraic`` normal
    contact are chosen at run time (the law by a code appended to its packed parameters,
    the options by slots of the stage's), so they share one model; the thesis's model is
    compiled for its law, and every model for its drive kernel (each inlined).

    Attributes
    ----------
    n_actuators : int
        Number of actuators ``N``.
    laws : tuple of FrictionLaw classes
        The friction laws compiled in (:func:`law_group`); the first stands for their
        shared shape.
    drive_kernel : numba function
        The drive's voltage kernel (``CompiledDrive.kernel``,
        :class:`~frictionstage.drive.CompiledDrive`), inlined into the right-hand side.
    fast : bool
        The thesis's right-hand side (thesis kinematics, linear tripod, ``Fcz`` states, a
        memoryless law without stick).
    vertical : bool
        The stage has a vertical degree of freedom (the ``preload`` normal contact).
    graph : equations or None
        Equations that replace the hand ones (``ModelOptions.external_equations()``, such as
        a bond graph's): an immutable value with a ``name``, ``rhs()``, the compiled
        ``rhs(t, y, mode, e, par, out)``, and ``parameters(params)``, its parameter vector.
        The core knows nothing else of where they come from.
    """

    n_actuators: int
    laws: tuple
    drive_kernel: Any
    fast: bool = True
    vertical: bool = False
    graph: Any = None

    @property
    def law(self) -> type[FrictionLaw]:
        """The law that stands for the group's shape."""
        return self.laws[0]

    @property
    def layout(self) -> StateLayout:
        """The state layout of the group's first law (a group of several laws reads the
        law's states per contact at run time: see :meth:`layout_for`)."""
        return state_layout(self.n_actuators, self.vertical, len(self.law.state_names))

    def layout_for(self, law: Any) -> StateLayout:
        """The state layout of a run of this core with ``law`` (a class or an instance)."""
        cls = law if isinstance(law, type) else type(law)
        return state_layout(self.n_actuators, self.vertical, len(cls.state_names))

    def describe(self) -> str:
        """The configuration in words (for the compile notice)."""
        names = "/".join(c.name for c in self.laws)
        parts = [f"{self.n_actuators} actuators", f"friction law {names}"]
        parts.append(f"drive kernel {getattr(self.drive_kernel, '__name__', 'a drive')}")
        if self.graph is not None:
            parts.append(f"bond graph {self.graph.name}")
        elif self.fast:
            parts.append("the thesis's model")
        else:
            parts.append("the general model")
        if self.vertical:
            parts.append("preloaded stage")
        return ", ".join(parts)

    def tag(self) -> str:
        """A readable name of the configuration (part of the cached functions' names)."""
        drive = getattr(self.drive_kernel, "__name__", "drive")
        flags = "".join(
            (
                ("b" + self.graph.name) if self.graph is not None else ("f" if self.fast else "g"),
                "p" if self.vertical else "",
            )
        )
        law = self.law.name if len(self.laws) == 1 else f"{self.law.name}{len(self.laws)}"
        text = f"n{self.n_actuators}_{law}_{drive}_{flags}"
        return re.sub(r"[^0-9A-Za-z_]", "_", text)


def config_for(params, model_options, compiled_drive, solver=None) -> CoreConfig:
    """The :class:`CoreConfig` of a stage, model options and compiled drive (the solver
    options change nothing of it: they are read at run time)."""
    law = model_options.friction_class
    drive = compiled_drive.kernel
    equations = model_options.external_equations()
    if equations is not None:
        return CoreConfig(
            n_actuators=params.n_actuators,
            laws=(law,),
            drive_kernel=drive,
            fast=False,
            graph=equations,
        )
    fast = (
        model_options.kinematics == "thesis"
        and model_options.tripod == "linear"
        and model_options.normal_contact == "state"
        and not law.state_names
        and not law.has_stick
    )
    return CoreConfig(
        n_actuators=params.n_actuators,
        laws=law_group(law, fast),
        drive_kernel=drive,
        fast=fast,
        vertical=model_options.normal_contact == "preload",
    )


def free_flight_exact(model_options, compiled_drive, solver) -> bool:
    """Whether free-flight phases are solved in closed form (a run-time switch of the
    loop): a harmonic drive, the hand equations and a linear tripod, unless the solver
    options ask to integrate them."""
    return bool(
        solver.free_flight == "exact"
        and compiled_drive.harmonic is not None
        and model_options.external_equations() is None
        and model_options.closed_form_free_flight()
    )


def law_parameters(config: CoreConfig, law: FrictionLaw) -> np.ndarray:
    """The packed parameters the core reads for ``law``: the law's own, with the law's
    place in the core's group appended when the group has several."""
    fp = np.ascontiguousarray(law.packed(), dtype=np.float64)
    if len(config.laws) == 1:
        return fp
    return np.append(fp, float(config.laws.index(type(law))))


def drive_data(compiled_drive) -> np.ndarray:
    """The packed data the core reads for a drive (its kernel's, ``compiled_drive.data``)."""
    return np.ascontiguousarray(compiled_drive.data, dtype=np.float64)


def _law_switch(kernels: tuple, args: str) -> Any:
    """A law kernel that calls one of ``kernels`` by the code in the last element of the
    law's packed parameters (its first argument), each inlined into it."""
    vec = args.split(",")[0].strip()
    lines = [f"def law_switch({args}):", f"    code = {vec}[{vec}.shape[0] - 1]"]
    for i in range(len(kernels) - 1):
        lines.append(f"    if code == {float(i)}:")
        lines.append(f"        return K{i}({args})")
    lines.append(f"    return K{len(kernels) - 1}({args})")
    scope = {f"K{i}": _inlined(k) for i, k in enumerate(kernels)}
    exec("\n".join(lines), scope)  # noqa: S102 - our own source, a fixed if-chain
    return njit(inline="always")(scope["law_switch"])


_LAW_ARGS = {
    "force": "fp, dvx, dvy, fz, fz_rate, y, iz, out",
    "cone": "fp, fx, fy, fz",
    "slip": "fp, dvx, dvy",
}


def _law_kernel(config: CoreConfig, which: str) -> Any:
    none = _no_cone if which == "cone" else _no_slip
    found = [getattr(c.kernels(), which) for c in config.laws]
    if all(k is None for k in found):
        return none
    if len(found) == 1:
        return _inlined(found[0])
    return _law_switch(tuple(none if k is None else k for k in found), _LAW_ARGS[which])


def _inlined(kernel: Any) -> Any:
    """A kernel recompiled to be inlined into its caller (its call would cost a reference
    count per array argument and keep LLVM from optimising across it)."""
    py_func = getattr(kernel, "py_func", None)
    if py_func is None:
        return kernel
    return njit(inline="always")(py_func)


def bindings(config: CoreConfig) -> dict[str, Any]:
    """The compile-time globals of ``config``'s model templates: its layout constants,
    the law's and drive's kernels (switches over a group), the right-hand side's switches."""
    lay = config.layout
    values: dict[str, Any] = dict(lay.constants())
    # the law's states start after the stage height (with the preload contact); the right-
    # hand side reads their number per contact from the state vector's length
    values["I_LAW"] = lay.n_core + 2 * lay.vertical
    values.update(
        LAW_FORCE=_law_kernel(config, "force"),
        LAW_CONE=_law_kernel(config, "cone"),
        LAW_SLIP=_law_kernel(config, "slip"),
        DRIVE=_inlined(config.drive_kernel),
        STAGE_FAST=config.fast,
        GENERAL=not config.fast and config.graph is None,
        STICK=any(c.has_stick for c in config.laws),
    )
    return values
