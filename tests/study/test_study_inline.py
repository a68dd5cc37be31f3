"""The inline scheduler: a study's jobs run in the driver's own process, with the same
results as the local pool's workers compute (run_case)."""

import numpy as np
import xarray as xr

from frictionstage.study import parse_study, run_case, run_study


def test_a_study_on_the_inline_scheduler(tmp_path):
    data = {
        "problem": {"drive": {"directions_deg": [60, 60, 60]}},
        "study": {"duration": 2e-3},
        "axes": {"drive.amplitude": [120.0, 150.0]},
    }
    study = parse_study(data)
    run = run_study(study, tmp_path / "s", scheduler="inline", progress=False, report=False)
    assert run.cases_ok == 2 and run.scheduler.startswith("inline")
    ds = xr.open_zarr(tmp_path / "s")
    for i in range(2):
        changes, duration = study.split(i, study.case_values(i))
        expected = run_case(study.problem, changes, duration)
        assert np.asarray(ds.x_m.values).ravel()[i] == expected["x_m"]
