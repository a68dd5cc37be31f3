"""Studies over drive schedules: every case runs the study's ``[[study.schedule]]`` from
rest, and axes ``schedule[k].FIELD`` vary its segments."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from frictionstage import Problem
from frictionstage.params import ParameterError
from frictionstage.schedule import DriveSchedule, simulate_schedule
from frictionstage.study import parse_study, run_study

SEGMENTS = [
    {"cycles": 3, "drive": {"directions_deg": [60.0, 60.0, 60.0]}},
    {"duration": 1e-3, "rest": True},
    {"cycles": 2, "drive": {"directions_deg": [120.0, 120.0, 120.0]}},
]


def _study(axes):
    return parse_study({"study": {"schedule": SEGMENTS}, "axes": axes})


def test_each_case_is_the_schedules_run(tmp_path):
    """A case equals simulate_schedule of its problem and schedule (sampled only at the end,
    as the study samples), and the axis over a segment's cycles lengthens the run."""
    study = _study({"schedule[0].cycles": [3, 5], "drive.amplitude": [120.0, 150.0]})
    assert study.schedule is not None and study.duration is None
    run_study(study, tmp_path / "s", scheduler="inline", progress=False, report=False)
    ds = xr.open_zarr(tmp_path / "s", chunks=None)
    assert (ds.status.values == 0).all()
    for case in range(study.n_cases):
        values = study.case_values(case)
        schedule = DriveSchedule.from_list(SEGMENTS).with_values(
            {"schedule[0].cycles": values["schedule[0].cycles"]}
        )
        pb = Problem.from_preset("thesis").with_values(
            {"drive.amplitude": values["drive.amplitude"]}
        )
        total = schedule.duration(pb)
        ref = simulate_schedule(pb.with_values({"solver.sample_interval": total}), schedule)
        np.testing.assert_allclose(
            [ds.x_m.values[case], ds.y_m.values[case]],
            [float(ref.x_m[-1]), float(ref.y_m[-1])],
            rtol=1e-9, atol=1e-15,
        )  # fmt: skip
        assert study.split(case, values)[1] == pytest.approx(total)
    # five cycles at 60 deg move further along it than three
    longer = ds.sel(case=ds.case[ds["schedule[0].cycles"] == 5]).y_m.values
    shorter = ds.sel(case=ds.case[ds["schedule[0].cycles"] == 3]).y_m.values
    assert np.all(longer > shorter)


def test_a_rest_segment_moves_nothing_and_a_segments_drive_is_an_axis(tmp_path):
    study = _study({"schedule[2].drive.amplitude": [0.0, 150.0]})
    run_study(study, tmp_path / "s", scheduler="inline", progress=False, report=False)
    ds = xr.open_zarr(tmp_path / "s", chunks=None)
    # with the last segment at 0 V the stage ends where the 60 deg segment and the rest left
    # it; at 150 V the 120 deg push moves it back along x
    x0, x1 = ds.x_m.values
    assert x0 > 0 and x1 < x0


@pytest.mark.parametrize(
    "study,match",
    [
        ({"study": {"schedule": SEGMENTS, "duration": 1e-3}}, "schedule sets the duration"),
        ({"study": {"schedule": SEGMENTS}, "axes": {"duration": [1e-3, 2e-3]}},
         "schedule sets the duration"),
        ({"study": {"duration": 1e-3}, "axes": {"schedule[0].cycles": [1, 2]}},
         "no \\[\\[study.schedule\\]\\]"),
        ({"study": {"schedule": SEGMENTS}, "axes": {"schedule[5].cycles": [1, 2]}},
         "segments 0..2"),
        ({"study": {"schedule": SEGMENTS}, "axes": {"schedule[0].cycles": [0, 2]}},
         "cycles: must be a positive whole number"),
        ({"study": {"schedule": SEGMENTS}, "axes": {"schedule[0].drive.colour": [1, 2]}},
         "colour"),
        ({"study": {"schedule": [{"cycles": 2, "drive": {"amplitude": -5.0}}]}},
         "amplitude"),
    ],
)  # fmt: skip
def test_a_bad_schedule_or_schedule_axis_is_one_line_naming_it(study, match):
    with pytest.raises(ParameterError, match=match):
        parse_study(study)


def test_a_study_without_a_schedule_keeps_its_fingerprint():
    """Stores made before schedules existed still open: the schedule enters the study's
    identity only when there is one."""
    plain = parse_study({"study": {"duration": 1e-3}, "axes": {"drive.amplitude": [1.0, 2.0]}})
    assert "schedule" not in plain.canonical()
    timed = _study({"drive.amplitude": [1.0, 2.0]})
    assert timed.canonical()["schedule"] == DriveSchedule.from_list(SEGMENTS).to_list()
    assert timed.fingerprint != plain.fingerprint
