"""What every figure shares: the resolution (:data:`DPI`), a new figure drawn off screen,
and the engineering unit that fits a quantity (mm, µm or nm; m/s to µm/s; mrad to nrad).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["DPI"]

#: Resolution of the figures [dots per inch].
DPI = 150


_SIZE = (6.4, 4.2)  # [in]


def _new_figure(size: tuple[float, float] = _SIZE) -> Figure:
    fig = Figure(figsize=size, dpi=DPI, layout="tight")
    FigureCanvasAgg(fig)
    return fig


def _scaled(values: np.ndarray, units: Sequence[tuple[float, str]]) -> tuple[float, str]:
    """The engineering unit (scale, name) from ``units`` (largest first) that fits
    ``values``."""
    peak = float(np.nanmax(np.abs(values))) if np.size(values) else 0.0
    for scale, name in units:
        if peak >= 1.0 / scale or (scale, name) == units[-1]:
            return scale, name
    return units[-1]


_LENGTH = ((1e3, "mm"), (1e6, "µm"), (1e9, "nm"))


_SPEED = ((1.0, "m/s"), (1e3, "mm/s"), (1e6, "µm/s"))


_ANGLE = ((1e3, "mrad"), (1e6, "µrad"), (1e9, "nrad"))


_RATE = ((1.0, "rad/s"), (1e3, "mrad/s"), (1e6, "µrad/s"))
