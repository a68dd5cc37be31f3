"""Study axes stay lazy (a million-point axis costs nothing up front) and a design that no
store could hold is refused, naming its axes."""

import tracemalloc

import numpy as np
import pytest

from frictionstage.params import ParameterError
from frictionstage.study import parse_study


def study(axes, **st):
    return parse_study({"study": {"duration": 1e-3, **st}, "axes": axes})


def test_a_million_point_axis_costs_nothing_up_front():
    tracemalloc.start()
    s = study({"drive.amplitude": {"start": 100.0, "stop": 150.0, "num": 1_000_000}})
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 2_000_000  # far below the 8 MB (let alone 24 MB of floats) of its values
    assert s.n_cases == 1_000_000
    expected = np.linspace(100.0, 150.0, 1_000_000)
    assert s.case_values(0) == {"drive.amplitude": 100.0}
    assert s.case_values(999_999) == {"drive.amplitude": 150.0}
    np.testing.assert_allclose(
        s.coordinates(500_000, 500_004)["drive.amplitude"], expected[500_000:500_004], rtol=1e-15
    )
    assert s.case_values(123_457)["drive.amplitude"] == pytest.approx(expected[123_457], 1e-15)


def test_a_lazy_log_axis_follows_geomspace():
    s = study({"parameters.gap": {"start": 1e-7, "stop": 1e-5, "num": 20_001, "scale": "log"}})
    expected = np.geomspace(1e-7, 1e-5, 20_001)
    got = s.coordinates(0, 20_001)["parameters.gap"]
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert got[0] == 1e-7 and got[-1] == 1e-5


def test_a_lazy_axis_out_of_range_is_refused_naming_it():
    with pytest.raises(ParameterError, match="drive.amplitude"):
        study({"drive.amplitude": {"start": -50.0, "stop": 150.0, "num": 1_000_000}})


def test_small_axes_keep_their_listed_values_in_the_fingerprint():
    s = study({"drive.amplitude": {"start": 100.0, "stop": 150.0, "num": 5}})
    axis = s.canonical()["groups"][0]["axes"][0]
    assert axis["values"] == list(np.linspace(100.0, 150.0, 5))


def test_a_grid_no_store_could_hold_is_refused_naming_its_axes():
    axes = {
        "drive.amplitude": {"start": 100.0, "stop": 150.0, "num": 1_000_000},
        "parameters.gap": {"start": 1e-7, "stop": 1e-5, "num": 1_000_000},
    }
    with pytest.raises(ParameterError, match=r"1e\+12 cases .*drive.amplitude 1000000 x "):
        study(axes)
    with pytest.raises(ParameterError, match="n: at most"):
        study({"drive.amplitude": [100.0, 150.0]}, sampling="random", n=2**40)
