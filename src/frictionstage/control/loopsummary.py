"""Summaries of a closed-loop run: whether and when the true error settled in the window,
the phases, the worst error while holding, the re-fit of the model, and what ran (the
plant, the model, the sensor, the controller), read from the run's dataset."""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from frictionstage.control.controller import PHASES
from frictionstage.control.loopsetup import Window
from frictionstage.problem import Problem

__all__ = ["loop_summary"]


def _settled_from(errors: np.ndarray, window: Window) -> int | None:
    inside = np.all(np.abs(errors) <= window.as_array()[None, :], axis=1)
    if not inside[-1]:
        return None
    outside = np.nonzero(~inside)[0]
    return int(outside[-1] + 1) if len(outside) else 0


def loop_summary(ds: xr.Dataset, window: Window, hold_cycles: int) -> dict:
    """Final true error, whether and when it settled, the phases, and the worst error while
    holding; the plant, the model, the sensor and the controller."""
    errors = ds.error.values
    start = _settled_from(errors, window)
    settled = start is not None and len(errors) - 1 - start >= hold_cycles
    hold = errors[start:] if start is not None else errors[-1:]
    final = errors[-1]
    phase = ds.phase.values[:-1]
    out = {
        "settled": bool(settled),
        "settle_cycles": int(start) if start is not None else None,
        "hold_cycles": int(len(errors) - 1 - start) if start is not None else 0,
        "cycles_run": int(len(errors) - 1),  # rows: the poses before each cycle and after the last
        "final_error": {
            "x_m": float(final[0]),
            "y_m": float(final[1]),
            "theta_rad": float(final[2]),
        },
        "max_error_while_holding": {
            "x_m": float(np.abs(hold[:, 0]).max()),
            "y_m": float(np.abs(hold[:, 1]).max()),
            "theta_rad": float(np.abs(hold[:, 2]).max()),
        },
        "window": {"x_m": window.x, "y_m": window.y, "theta_rad": window.theta},
        "phases": {name: int(np.count_nonzero(phase == i)) for i, name in enumerate(PHASES)},
        "fault": json.loads(ds.attrs["controller"]).get("fault"),
        "model_refit": _refit_summary(ds),
        **_fit_record(ds),
        "wall_time_s": float(ds.attrs.get("wall_time_s", float("nan"))),
    }
    out.update(_provenance(ds))
    return out


def _refit_summary(ds: xr.Dataset) -> dict | None:
    """The re-fit of the controller's model during the run, if any (without its TOML)."""
    if "model_refit" not in ds.attrs:
        return None
    info = json.loads(ds.attrs["model_refit"])
    info.pop("model", None)
    return info


def _fit_record(ds: xr.Dataset) -> dict:
    """The identification inside the loop: every check of the record against the model
    and every fit (without the fitted models' TOML); empty when it was off."""
    if "model_fits" not in ds.attrs:
        return {}
    fits = json.loads(ds.attrs["model_fits"])
    for f in fits:
        f.pop("model", None)
    return {"model_fits": fits, "model_checks": json.loads(ds.attrs["model_checks"])}


def _provenance(ds: xr.Dataset) -> dict:
    """The plant, the model, the sensor and the controller, from the run's attributes."""
    plant = Problem.from_toml_string(ds.attrs["plant"])
    model = Problem.from_toml_string(ds.attrs["model"])
    plant_d = plant.to_dict()
    model_d = model.to_dict()
    differ = {
        f"{sec}.{k}": {"plant": plant_d[sec][k], "model": model_d[sec].get(k)}
        for sec in ("parameters", "model")
        for k in plant_d[sec]
        if plant_d[sec][k] != model_d[sec].get(k)
    }
    return {
        "plant": {"parameters": plant_d["parameters"], "model": plant_d["model"]},
        "model": {"parameters": model_d["parameters"], "model": model_d["model"]},
        "plant_differs_from_model": differ,
        "sensor": json.loads(ds.attrs["sensor"]),
        "controller": json.loads(ds.attrs["controller"]),
        "drive": {
            "frequency_Hz": ds.attrs["drive_frequency_Hz"],
            "max_amplitude_V": ds.attrs["max_amplitude_V"],
        },
    }
