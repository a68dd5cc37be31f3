"""The stage's pose and velocity as every result names them: one name, unit and long name
per quantity (``x_m`` [m] ... ``omega_rad_s`` [rad/s]), for the trajectory's columns,
``summary.json``, the study store, batch runs and the FMU's outputs."""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["Quantity", "POSE_QUANTITIES", "POSE_NAMES"]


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
