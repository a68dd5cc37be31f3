"""Identification: fit the model to a real stage's measurements (docs/identification.md).

- :mod:`~frictionstage.identify.experiments`: the experiment file, its channels (pose
  samples, per-cycle steps, steady velocities) and the model's prediction of them;
- :mod:`~frictionstage.identify.evaluate`: the model runs, in parallel on the study
  engine's schedulers;
- :mod:`~frictionstage.identify.parameters`: free parameters (dotted paths, bounds, log or
  linear coordinates);
- :mod:`~frictionstage.identify.fit`: :func:`fit`, weighted least squares with standard
  errors, correlations, the identifiability check, profiles and validation;
- :mod:`~frictionstage.identify.identifiability`: what the data say at the optimum (the
  directions they determine, the combinations they do not separate, the estimates);
- :mod:`~frictionstage.identify.results`: :class:`FitResult` and its parts;
- :mod:`~frictionstage.identify.report`: ``fitted.toml``, ``fit.json``, the residual plots
  and ``fit.html`` (:func:`write_fit`).
"""

from frictionstage.identify.experiments import (
    ACCEPTED_UNITS,
    CHANNEL_KINDS,
    Channel,
    Experiment,
    ExperimentSet,
    load_experiments,
    parse_experiments,
)
from frictionstage.identify.fit import FitError, fit
from frictionstage.identify.parameters import FreeParameter, free_parameter, parse_free
from frictionstage.identify.prediction import predict
from frictionstage.identify.results import (
    ChannelFit,
    Combination,
    FitResult,
    ParameterEstimate,
    Profile,
    ValidationResult,
)

__all__ = [
    "ACCEPTED_UNITS",
    "CHANNEL_KINDS",
    "Channel",
    "ChannelFit",
    "Combination",
    "Experiment",
    "ExperimentSet",
    "FitError",
    "FitResult",
    "FreeParameter",
    "ParameterEstimate",
    "Profile",
    "ValidationResult",
    "fit",
    "free_parameter",
    "load_experiments",
    "parse_experiments",
    "parse_free",
    "predict",
    "write_fit",
]


def __getattr__(name: str):
    if name == "write_fit":  # matplotlib only when the outputs are written
        from frictionstage.identify.report import write_fit

        return write_fit
    raise AttributeError(name)
