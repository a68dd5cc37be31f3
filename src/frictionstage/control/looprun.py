"""One closed-loop run as a typed result: what ran (the plant and the model as
:class:`~frictionstage.problem.Problem` objects, the drive, the window, the sensor, the
controller), the per-cycle records as a labelled dataset, the identification inside the
loop, and what the run achieved.  :meth:`LoopRun.summary` is what ``summary.json`` holds;
:meth:`LoopRun.to_dataset` is the run as one netCDF-ready dataset, and
:meth:`LoopRun.from_dataset` reads such a dataset back."""

from __future__ import annotations

import json
import warnings
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import xarray as xr

from frictionstage.control.loopsetup import LoopSettings, PositionSensor, Window
from frictionstage.problem import Problem
from frictionstage.quantities import current_name, with_current_names

__all__ = ["LoopRun"]

#: Record names of earlier versions -> now.
RENAMED_RECORDS = {"direction_deg": "directions_deg"}
#: Where an old record name is met, as its deprecation warning says.
_RECORDS = "control: a closed-loop run's records"


@dataclass(frozen=True, eq=False)
class LoopRun:
    """What one closed-loop run (:func:`~frictionstage.control.run_closed_loop`,
    :func:`~frictionstage.control.move`, :func:`~frictionstage.control.track_circle`)
    computed.

    Attributes
    ----------
    records : xarray.Dataset
        On dimension ``cycle`` (row k: the start of cycle k; the last row: after the last
        cycle): ``true_pose``, ``measured_pose``, ``target_pose`` and ``error`` [m, m, rad]
        on ``axis``, ``directions_deg`` [deg] (the drive's ``directions_deg`` each cycle;
        ``direction_deg`` is the stage's direction of motion in summaries and stores),
        ``amplitude_V`` [V] and ``contact_periods`` per actuator, and the controller's
        ``phase``; coordinate ``time`` [s].
    plant, model : Problem
        The plant that ran and the controller's model of it.
    settings : LoopSettings
        The drive the controller used (frequency [Hz], largest amplitude [V], ellipse
        ratio).
    window : Window
        The target window [m, m, rad].
    sensor : PositionSensor
        The pose sensor.
    controller : dict
        The controller's own description (its kind, gains, phases, and ``fault`` when it
        stopped on one).
    plant_statistics : dict
        The plant's solver statistics over the run.
    step_max_m : float
        The drive's largest step a cycle in the controller's model [m] (0 when unknown).
    wall_time_s : float
        Wall time of the run [s].
    checks, fits : tuple of dict
        The identification inside the loop: every check of the record against the model,
        and every fit (each with the fitted model's TOML under ``"model"``); None when it
        was off.
    outcome : dict
        What the run achieved, as its kind reports it: for a move whether and when it
        settled, for a tracking run its RMS and peak errors and the verdict.
    """

    records: xr.Dataset
    plant: Problem
    model: Problem
    settings: LoopSettings
    window: Window
    sensor: PositionSensor
    controller: dict[str, Any]
    plant_statistics: dict[str, Any]
    step_max_m: float
    wall_time_s: float
    checks: tuple[dict[str, Any], ...] | None = None
    fits: tuple[dict[str, Any], ...] | None = None
    outcome: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------------ derived values
    @property
    def fault(self) -> str | None:
        """Why the controller stopped on a fault, or None."""
        return self.controller.get("fault")

    @property
    def refit(self) -> dict[str, Any] | None:
        """The last fit taken inside the loop (with the fitted model's TOML), or None."""
        taken = [f for f in self.fits or () if f.get("taken")]
        return taken[-1] if taken else None

    @property
    def fitted_model(self) -> Problem | None:
        """The controller's model as re-fitted during the run, or None."""
        fit = self.refit
        return None if fit is None else Problem.from_toml_string(fit["model"])

    def with_outcome(self, **values: Any) -> LoopRun:
        """This run with ``values`` added to (or replacing items of) its outcome."""
        return replace(self, outcome={**self.outcome, **values})

    def refit_summary(self) -> dict[str, Any] | None:
        """:attr:`refit` without its model's TOML."""
        fit = self.refit
        return None if fit is None else {k: v for k, v in fit.items() if k != "model"}

    def fit_record(self) -> dict[str, Any]:
        """Every check and fit of the identification inside the loop (without the fitted
        models' TOML); empty when it was off."""
        if self.fits is None:
            return {}
        fits = [{k: v for k, v in f.items() if k != "model"} for f in self.fits]
        return {"model_fits": fits, "model_checks": list(self.checks or ())}

    def provenance(self) -> dict[str, Any]:
        """The plant, the model (and where they differ), the sensor, the controller and the
        drive [Hz, V]."""
        plant_d = self.plant.to_dict()
        model_d = self.model.to_dict()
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
            "sensor": asdict(self.sensor),
            "controller": self.controller,
            "drive": {
                "frequency_Hz": self.settings.frequency,
                "max_amplitude_V": self.settings.max_amplitude,
            },
        }

    def summary(self) -> dict[str, Any]:
        """The run's key numbers as a JSON-ready dict (what ``summary.json`` holds): its
        outcome, then what ran."""
        return json.loads(json.dumps({**self.outcome, **self.provenance()}, default=float))

    # ------------------------------------------------------------------ files
    def to_dataset(self) -> xr.Dataset:
        """The run as one dataset: :attr:`records`, with what ran and the summary in its
        ``attrs`` (the problems as TOML, the rest as JSON), as written to netCDF."""
        ds = self.records.copy()
        ds.attrs.update(
            {
                "drive_period_s": self.settings.period,
                "drive_frequency_Hz": self.settings.frequency,
                "max_amplitude_V": self.settings.max_amplitude,
                "ellipse_ratio": self.settings.ellipse_ratio,
                "window": json.dumps(asdict(self.window)),
                "sensor": json.dumps(asdict(self.sensor)),
                "controller": json.dumps(self.controller, default=float),
                "plant": self.plant.to_toml_string(),
                "model": self.model.to_toml_string(),
                "plant_statistics": json.dumps(self.plant_statistics, default=float),
                "step_max_m": self.step_max_m,
                "wall_time_s": self.wall_time_s,
                "model_checks": json.dumps(self.checks, default=float),
                "model_fits": json.dumps(self.fits, default=float),
                "outcome": json.dumps(self.outcome, default=float),
                "summary": json.dumps(self.summary()),
            }
        )
        return ds

    @classmethod
    def from_dataset(cls, ds: xr.Dataset) -> LoopRun:
        """The run that :meth:`to_dataset` wrote (read back from a file, say)."""
        a = ds.attrs
        settings = LoopSettings(
            frequency=float(a["drive_frequency_Hz"]),
            max_amplitude=float(a["max_amplitude_V"]),
            ellipse_ratio=float(a["ellipse_ratio"]),
        )
        records = ds.copy()
        records.attrs = {}
        records = with_current_names(records, _RECORDS, RENAMED_RECORDS)
        return cls(
            records=records,
            plant=Problem.from_toml_string(a["plant"]),
            model=Problem.from_toml_string(a["model"]),
            settings=settings,
            window=Window(**json.loads(a["window"])),
            sensor=PositionSensor(**json.loads(a["sensor"])),
            controller=json.loads(a["controller"]),
            plant_statistics=json.loads(a["plant_statistics"]),
            step_max_m=float(a["step_max_m"]),
            wall_time_s=float(a["wall_time_s"]),
            checks=_tuple_or_none(json.loads(a["model_checks"])),
            fits=_tuple_or_none(json.loads(a["model_fits"])),
            outcome=json.loads(a["outcome"]),
        )

    # ------------------------------------------------------------------ the old dataset
    def __getattr__(self, name: str) -> Any:
        # Until 0.3 a closed-loop run returned its dataset: its variables, coordinates and
        # ``attrs`` (with the summary as JSON) are still reached through the run, with a
        # warning.
        if name.startswith("_") or name in ("records",):
            raise AttributeError(name)
        if name in RENAMED_RECORDS:
            return self.records[current_name(name, _RECORDS, RENAMED_RECORDS)]
        dataset = self.to_dataset() if name == "attrs" else self.records
        if not hasattr(dataset, name):
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        warnings.warn(
            f"frictionstage.control: reading .{name} of a closed-loop run as a dataset is "
            f"deprecated: a closed-loop run is a LoopRun now; use .records.{name} (the "
            "per-cycle arrays), .summary() or the run's attributes instead of the dataset's",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(dataset, name)

    def __getitem__(self, name: str) -> xr.DataArray:
        """A per-cycle variable of :attr:`records` (an earlier version's name with a
        deprecation warning)."""
        return self.records[current_name(name, _RECORDS, RENAMED_RECORDS)]


def _tuple_or_none(value: list | None) -> tuple | None:
    return None if value is None else tuple(value)
