"""The one table of named slots: state layout, packed parameters, modes, events, status.

Every index into a packed vector that the compiled engine reads is defined here and nowhere
else.  A shape's model is specialised per number of actuators ``N`` (see
:mod:`frictionstage.engine.core`), and these names are bound in it as compile-time
constants, so a name costs nothing at run time; the one compiled loop reads the offsets it
needs at run time from its :data:`~frictionstage.engine.kernels.Shape`.

State layout for ``N`` actuators (``d77.m``'s for ``N = 3``, 0-based)::

    I_VX, I_VY, I_OMEGA        stage velocities vx, vy, omega                [m/s, m/s, rad/s]
    I_FCZ + j                  normal contact force Fcz of actuator j         [N]
    I_V + 3 j + i              velocity of element i of actuator j            [m/s]
    I_FCM + 3 j + i            compliance force Fcm of element i, actuator j  [N]
    I_Z + 3 j + i              elongation z of element i of actuator j        [m]
    I_X, I_Y, I_THETA          stage pose x, y, theta                         [m, m, rad]

then six energy quadratures (``Q_*``, integrated alongside, not part of the thesis model),
then the model options' own states: the stage height and its rate (``I_ZS``, ``I_VZS``,
with the ``preload`` normal contact) and the friction law's states per contact
(``I_LAW + n_law j + k``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar

__all__ = [
    "Mode",
    "ContactKind",
    "EventFunction",
    "EventKind",
    "Status",
    "StateLayout",
    "state_layout",
    "MIN_ACTUATORS",
    "MAX_ACTUATORS",
    "N_QUADRATURES",
    "QUADRATURE_NAMES",
    "parameter_slots",
    "n_packed",
    "STATS",
]

MIN_ACTUATORS = 3
MAX_ACTUATORS = 6


class Mode(IntEnum):
    """Contact state of one actuator."""

    FREE = 0
    """The tip is off the stage."""
    SLIP = 1
    """In contact and slipping (the friction law gives the tangential force)."""
    STICK = 2
    """In contact and sticking (the tangential force is the constraint force)."""


MODE_FREE = int(Mode.FREE)
MODE_SLIP = int(Mode.SLIP)
MODE_STICK = int(Mode.STICK)


class EventKind(IntEnum):
    """What a located event switched."""

    CONTACT_END = 0
    CONTACT_START = 1
    STICK_START = 2
    SLIP_START = 3

    @property
    def description(self) -> str:
        return _EVENT_TEXT[self]


_EVENT_TEXT = {
    EventKind.CONTACT_END: "contact end",
    EventKind.CONTACT_START: "contact start",
    EventKind.STICK_START: "stick start",
    EventKind.SLIP_START: "slip start",
}

EV_CONTACT_END = int(EventKind.CONTACT_END)
EV_CONTACT_START = int(EventKind.CONTACT_START)
EV_STICK_START = int(EventKind.STICK_START)
EV_SLIP_START = int(EventKind.SLIP_START)


class ContactKind(IntEnum):
    """How the normal contact force is modelled (``ModelOptions.normal_contact``), as the
    compiled model reads it from the packed slot :data:`P_CONTACT_KIND`."""

    STATE = 0
    """``Fcz`` states integrating ``kz v_az`` (the thesis's)."""
    ALGEBRAIC = 1
    """``kz (za - gap)``, no state."""
    PRELOAD = 2
    """``kz (za - z_s - gap)`` on a stage with a vertical degree of freedom."""

    @classmethod
    def of(cls, name: str) -> ContactKind:
        """The kind of a ``normal_contact`` option's name."""
        return cls[name.upper()]


CONTACT_STATE = int(ContactKind.STATE)
CONTACT_ALGEBRAIC = int(ContactKind.ALGEBRAIC)
CONTACT_PRELOAD = int(ContactKind.PRELOAD)


class EventFunction(IntEnum):
    """The event functions the general model's switches are roots of."""

    CONTACT = 0
    """Tip height minus gap (and stage height): a contact starts or ends."""
    STICK_SLIP = 1
    """The friction law's slip or cone margin: a contact sticks or slips."""


EF_CONTACT = int(EventFunction.CONTACT)
EF_STICK_SLIP = int(EventFunction.STICK_SLIP)


class Status(IntEnum):
    """How a call of the compiled loop ended; :attr:`message` says it in words.

    Positive codes hand control back to Python and the run goes on; negative codes end it.
    """

    DONE = 1
    BUFFER_FULL = 2
    EVENTS_FULL = 3
    STEP_BUDGET = 4
    STEP_TOO_SMALL = -1
    NONFINITE = -2
    MAX_STEPS = -3

    @property
    def message(self) -> str:
        return _STATUS_TEXT[self]

    @property
    def ok(self) -> bool:
        return self.value > 0


_STATUS_TEXT = {
    Status.DONE: "The integration reached the end time.",
    Status.BUFFER_FULL: "The sample buffer is full (handed to Python).",
    Status.EVENTS_FULL: "The event buffer is full (handed to Python).",
    Status.STEP_BUDGET: "The step budget of one call is used (handed to Python).",
    Status.STEP_TOO_SMALL: "The step size fell below its minimum: the problem may be ill-posed.",
    Status.NONFINITE: "The state became non-finite (NaN or infinity).",
    Status.MAX_STEPS: "The integration took more steps than allowed.",
}

ST_DONE = int(Status.DONE)
ST_BUFFER_FULL = int(Status.BUFFER_FULL)
ST_EVENTS_FULL = int(Status.EVENTS_FULL)
ST_STEP_BUDGET = int(Status.STEP_BUDGET)
ST_STEP_TOO_SMALL = int(Status.STEP_TOO_SMALL)
ST_NONFINITE = int(Status.NONFINITE)
ST_MAX_STEPS = int(Status.MAX_STEPS)

# ------------------------------------------------------------------------ solver statistics
# The counts a run carries (an int64 array, ``Output.stats`` of frictionstage.engine.integrate).
SS_STEPS, SS_REJECTED, SS_RHS, SS_EVENTS, SS_DENSE, SS_FREE = range(6)
STATS = ("steps", "rejected_steps", "rhs_evaluations", "events", "dense_outputs",
         "free_flight_phases")  # fmt: skip

# ------------------------------------------------------------------------ packed parameters
# The stage parameters the compiled model reads, as one float64 vector (see
# frictionstage.engine.model.pack_parameters).  The actuator positions come last, two per actuator.
P_MS = 0  # stage mass Ms [kg]
P_INERTIA = 1  # stage inertia I [kg m^2]
P_MA = 2  # element mass Ma [kg]
P_CM = 3  # element compliance Cm [m/N]
P_NMOD = 4  # transformer modulus N [N/V]
P_KZ = 5  # contact stiffness kz [N/m]
P_BS = 6  # bearing damping bs [kg/s]
P_BTH = 7  # rotational damping b_theta [N m s]
P_BA = 8  # element damping ba [kg/s]
P_GAP = 9  # gap delta [m]
P_GRAVITY = 10  # g [m/s^2]
P_PRELOAD = 11  # fp [N]
P_BZ = 12  # vertical damping of the stage (preload contact) [kg/s]
P_RP = 13  # tip length rp [m]
P_BAUMGARTE = 14  # stick constraint stabilisation rate [1/s]
P_LOAD_X = 15  # external load on the stage: Fx [N]
P_LOAD_Y = 16  # Fy [N]
P_LOAD_T = 17  # Tz [N m]
P_J = 18  # the constant tripod Jacobian J0, 9 values row-major (tip x, y, z by element)
P_J31 = P_J + 6  # its third row: the tip height per elongation
# The model options that one compiled core takes at run time (1.0 or 0.0; the contact kind
# 0 Fcz states, 1 algebraic, 2 preload), so that they need no core of their own.
P_KIN_EXACT = 27  # stage velocity and torque about the true lever arm r_j - r_s
P_TRIPOD_NONLINEAR = 28  # configuration-dependent Jacobian and exact tip height (eqs 1-3)
P_CONTACT_KIND = 29
# Reciprocals the right-hand side multiplies by (a division at every evaluation costs more).
P_INV_MS = 30  # 1 / Ms [1/kg]
P_INV_INERTIA = 31  # 1 / I [1/(kg m^2)]
P_INV_MA = 32  # 1 / Ma [1/kg]
P_INV_CM = 33  # 1 / Cm [N/m]
P_POS = 34  # actuator positions (a_j, b_j), 2 N values


def n_packed(n_actuators: int) -> int:
    """Length of the packed parameter vector for ``n_actuators`` actuators."""
    return P_POS + 2 * n_actuators


def parameter_slots() -> dict[str, int]:
    """The named slots of the packed parameter vector (name -> index)."""
    return {k: v for k, v in globals().items() if k.startswith("P_") and isinstance(v, int)}


# ------------------------------------------------------------------------ state layout
N_QUADRATURES = 6
# The energy terms they integrate, named as EnergyBalance and the bond graph name them
# (input_work_J ... lever_arm_mismatch_J without the unit): one name per quantity.
QUADRATURE_NAMES = (
    "input_work",
    "element_damping",
    "bearing_damping",
    "coulomb_friction",
    "viscous_friction",
    "lever_arm_mismatch",
)
# The quadratures' places after the first (Q_INPUT_WORK ... Q_LEVER_ARM_MISMATCH below are
# absolute, for N = 3).
(
    QO_INPUT_WORK,
    QO_ELEMENT_DAMPING,
    QO_BEARING_DAMPING,
    QO_COULOMB_FRICTION,
    QO_VISCOUS_FRICTION,
    QO_LEVER_ARM_MISMATCH,
) = range(N_QUADRATURES)


@dataclass(frozen=True)
class StateLayout:
    """Offsets of every state group for one model (see the module docstring).

    Attributes
    ----------
    n_actuators : int
        Number of actuators ``N``.
    vertical : bool
        Whether the stage has a vertical degree of freedom (``preload`` normal contact).
    law_states : int
        States per contact of the friction law (0 for memoryless laws).
    """

    n_actuators: int
    vertical: bool = False
    law_states: int = 0

    #: The stage velocities come first in every layout.
    vx: ClassVar[int] = 0
    vy: ClassVar[int] = 1
    omega: ClassVar[int] = 2

    def velocity_slice(self) -> slice:
        return slice(self.vx, self.omega + 1)

    @property
    def fcz(self) -> int:
        return 3

    @property
    def v(self) -> int:
        return 3 + self.n_actuators

    @property
    def fcm(self) -> int:
        return 3 + 4 * self.n_actuators

    @property
    def z(self) -> int:
        return 3 + 7 * self.n_actuators

    @property
    def x(self) -> int:
        return 3 + 10 * self.n_actuators

    @property
    def y(self) -> int:
        return self.x + 1

    @property
    def theta(self) -> int:
        return self.x + 2

    @property
    def n_physical(self) -> int:
        """States of the thesis model (36 for three actuators)."""
        return 6 + 10 * self.n_actuators

    @property
    def quadratures(self) -> int:
        """Offset of the energy quadratures."""
        return self.n_physical

    @property
    def n_core(self) -> int:
        """Physical states plus quadratures (42 for three actuators)."""
        return self.n_physical + N_QUADRATURES

    @property
    def zs(self) -> int:
        """Offset of the stage height (and its rate after it), or -1."""
        return self.n_core if self.vertical else -1

    @property
    def law(self) -> int:
        """Offset of the friction law's states, or -1."""
        return self.n_core + 2 * self.vertical if self.law_states else -1

    @property
    def n_total(self) -> int:
        """Length of the full state vector."""
        return self.n_core + 2 * self.vertical + self.law_states * self.n_actuators

    @property
    def n_extra(self) -> int:
        """States after the quadratures."""
        return self.n_total - self.n_core

    def pose_slice(self) -> slice:
        return slice(self.x, self.x + 3)

    def element_slice(self, group: str, actuator: int | None = None) -> slice:
        """The states of one element group (``"v"``, ``"fcm"``, ``"z"``), optionally of one
        actuator."""
        start = {"v": self.v, "fcm": self.fcm, "z": self.z}[group]
        if actuator is None:
            return slice(start, start + 3 * self.n_actuators)
        return slice(start + 3 * actuator, start + 3 * actuator + 3)

    def names(self, law_state_names: tuple[str, ...] = ()) -> tuple[str, ...]:
        """Names of all states, in order (``d77.m``'s symbols with 1-based indices)."""
        n = self.n_actuators
        out = ["vx", "vy", "omega"] + [f"Fcz{j + 1}" for j in range(n)]
        for block in ("v", "Fcm", "z"):
            out += [f"{block}{i + 1}{j + 1}" for j in range(n) for i in range(3)]
        out += ["x", "y", "theta", *QUADRATURE_NAMES]
        if self.vertical:
            out += ["z_s", "v_zs"]
        if self.law_states:
            labels = law_state_names or tuple(f"s{k + 1}" for k in range(self.law_states))
            for j in range(n):
                out += [f"{label}{j + 1}" for label in labels]
        return tuple(out)

    def units(self, law_state_units: tuple[str, ...] = ()) -> tuple[str, ...]:
        """The SI unit of every state, in the order of :meth:`names` (a law state whose unit
        the law does not give: ``""``)."""
        n = self.n_actuators
        out = ["m/s", "m/s", "rad/s"] + ["N"] * n + ["m/s"] * (3 * n) + ["N"] * (3 * n)
        out += ["m"] * (3 * n) + ["m", "m", "rad"] + ["J"] * len(QUADRATURE_NAMES)
        if self.vertical:
            out += ["m", "m/s"]
        if self.law_states:
            given = tuple(law_state_units)
            labels = given if len(given) == self.law_states else ("",) * self.law_states
            out += list(labels) * n
        return tuple(out)

    def physical_indices(self) -> list[int]:
        """Indices of the model's states without the quadratures."""
        return list(range(self.n_physical)) + list(range(self.n_core, self.n_total))

    def constants(self) -> dict[str, int]:
        """The compile-time constants of this layout (names used by the compiled code)."""
        return {
            "N_ACT": self.n_actuators,
            "I_VX": self.vx,
            "I_VY": self.vy,
            "I_OMEGA": self.omega,
            "I_FCZ": self.fcz,
            "I_V": self.v,
            "I_FCM": self.fcm,
            "I_Z": self.z,
            "I_X": self.x,
            "I_Y": self.y,
            "I_THETA": self.theta,
            "N_PHYS": self.n_physical,
            "Q_INPUT_WORK": self.quadratures,
            "Q_ELEMENT_DAMPING": self.quadratures + 1,
            "Q_BEARING_DAMPING": self.quadratures + 2,
            "Q_COULOMB_FRICTION": self.quadratures + 3,
            "Q_VISCOUS_FRICTION": self.quadratures + 4,
            "Q_LEVER_ARM_MISMATCH": self.quadratures + 5,
            "N_CORE": self.n_core,
            "I_ZS": self.zs,
            "I_VZS": self.zs + 1 if self.vertical else -1,
            "I_LAW": self.law,
            "N_LAW": self.law_states,
            "N_ALL": self.n_total,
        }


def state_layout(n_actuators: int, vertical: bool = False, law_states: int = 0) -> StateLayout:
    """The :class:`StateLayout` of a model."""
    return StateLayout(int(n_actuators), bool(vertical), int(law_states))


# The layout constants for three actuators (``d77.m``'s layout).  The compiled templates
# refer to these names; the specialisation (frictionstage.engine.core) binds them to each model's
# values (tests check that these equal ``state_layout(3).constants()``).
N_ACT = 3
I_VX, I_VY, I_OMEGA = 0, 1, 2
I_FCZ = 3
I_V = 6
I_FCM = 15
I_Z = 24
I_X, I_Y, I_THETA = 33, 34, 35
N_PHYS = 36
(
    Q_INPUT_WORK,
    Q_ELEMENT_DAMPING,
    Q_BEARING_DAMPING,
    Q_COULOMB_FRICTION,
    Q_VISCOUS_FRICTION,
    Q_LEVER_ARM_MISMATCH,
) = 36, 37, 38, 39, 40, 41
N_CORE = 42
I_ZS = -1
I_VZS = -1
I_LAW = -1
N_LAW = 0
N_ALL = 42
