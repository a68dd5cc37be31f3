"""Helpers for tests that look inside the compiled core."""


def core_rhs(params, drive, model=None):
    """The compiled core's right-hand side for a stage, drive and model options, as
    ``f(t, y, mode) -> dy/dt`` over the full state (with the quadratures)."""
    import numpy as np

    from frictionstage import ModelOptions, Problem, Stepper

    stepper = Stepper(Problem(parameters=params, drive=drive, model=model or ModelOptions()))

    def f(t, y, mode):
        out = np.zeros(len(y))
        stepper._core.evaluate_rhs(
            float(t), np.asarray(y, dtype=float), np.asarray(mode, dtype=np.int64),
            stepper._P, stepper._FP, stepper._DP, out, stepper._ws.rw,
        )  # fmt: skip
        return out

    return f
