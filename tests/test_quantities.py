"""The stage's pose and velocity have one name, unit and long name wherever a result names
them: the trajectory, summary.json, the study store's outputs, batch runs and the FMU."""

from __future__ import annotations

from frictionstage import EllipticalDrive, Problem, simulate_result
from frictionstage.engine.layout import QUADRATURE_NAMES
from frictionstage.fmu import fmu_variables
from frictionstage.quantities import POSE_NAMES, POSE_QUANTITIES
from frictionstage.study.results import OUTPUTS
from frictionstage.sweep import simulate_batch
from frictionstage.trajectory import ENERGY_TERMS, EnergyBalance


def _problem():
    return Problem.from_preset("thesis").replace(drive=EllipticalDrive((60.0, 60.0, 60.0)))


def test_the_names_are_the_state_order_with_si_units():
    assert POSE_NAMES == ("x_m", "y_m", "theta_rad", "vx_m_s", "vy_m_s", "omega_rad_s")
    for q in POSE_QUANTITIES:
        assert q.name.endswith("_" + q.unit.replace("/", "_"))  # the unit is in the name
        assert q.long_name.startswith("stage ")


def test_every_result_names_them_alike():
    result = simulate_result(_problem(), 1e-3)
    ds = result.to_dataset()
    for q in POSE_QUANTITIES:
        assert ds[q.name].attrs["units"] == q.unit
        assert ds[q.name].attrs["long_name"] == q.long_name
    assert tuple(result.summary()["final"])[:6] == POSE_NAMES
    stored = {o.name: o for o in OUTPUTS}
    batch = simulate_batch([_problem()], 1e-3, processes=1)
    fmu = {v.name: v for v in fmu_variables(_problem()) if v.causality == "output"}
    for q in POSE_QUANTITIES:
        assert (stored[q.name].units, stored[q.name].long_name) == (q.unit, f"final {q.long_name}")
        assert batch[q.name].attrs == {"units": q.unit, "long_name": f"final {q.long_name}"}
        assert fmu[q.name].unit == q.unit and q.long_name in fmu[q.name].description


def test_the_energy_quadratures_are_named_as_the_energy_terms_they_integrate():
    """The engine's six quadratures are the energy balance's input work, four dissipations
    and the lever-arm mismatch, under the same names (without the unit)."""
    terms = [f"{name}_J" for name in QUADRATURE_NAMES]
    assert len(terms) == 6 and set(terms) <= set(ENERGY_TERMS)
    assert set(terms) <= set(EnergyBalance.__dataclass_fields__)
    assert terms[0] == "input_work_J" and terms[-1] == "lever_arm_mismatch_J"
