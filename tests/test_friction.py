"""Tests of the friction laws and their compiled kernel (the LuGre law also on the 1-DOF
benches; the benches and margins themselves are tested in test_friction_bench.py).

Expected values come from the equations written out here (thesis equations 52-57, the 1995
LuGre paper's model in its own parameters) or from hand derivations given in the comments,
not from the code under test.
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from friction_oracle import friction_force_reference
from frictionstage.friction import (
    FRICTION_LAWS,
    LUGRE_1995_EXAMPLE,
    FrictionLaw,
    LuGreFriction,
    RegularizedFriction,
    StickSlipFriction,
    ThesisFriction,
    friction_law,
    friction_law_from_stage,
    laws_table,
)
from frictionstage.friction_bench import (
    applied_force_bench,
    mass_spring_bench,
    presliding_bench,
)
from frictionstage.params import ParameterError, StageParameters

PAPER = dict(LUGRE_1995_EXAMPLE)
SIGMA0, SIGMA1, SIGMA2 = 1e5, math.sqrt(1e5), 0.4  # the 1995 example [N/m, N s/m, N s/m]
FC, FS, VS = 1.0, 1.5, 1e-3  # [N, N, m/s]


def kernel(law, dv, fz, z=(0.0, 0.0)):
    """The law's compiled kernel: force and bristle rate (zeros for memoryless laws)."""
    f, rate = law.force(dv, fz, z if law.n_states else None)
    return f, (rate if law.n_states else np.zeros(2))


def paper_lugre(v, z):
    """The 1995 model, 1-D, in the paper's units: force resisting motion and dz/dt."""
    g = FC + (FS - FC) * math.exp(-((v / VS) ** 2))
    dz = v - SIGMA0 * abs(v) * z / g
    return SIGMA0 * z + SIGMA1 * dz + SIGMA2 * v, dz


def stribeck(v):
    """Steady-state friction of the 1995 example at velocity v [N]."""
    return (FC + (FS - FC) * math.exp(-((v / VS) ** 2))) * math.copysign(1.0, v) + SIGMA2 * v


ALL_LAWS = [
    ThesisFriction(mu=0.3, Rv=2.0),
    RegularizedFriction(mu=0.25, Rv=1.5, v_reg=1e-3),
    StickSlipFriction(mu_k=0.2, mu_s=0.35, Rv=3.0),
    LuGreFriction.from_paper(**PAPER, normal_force=2.0),
]


# ---------------------------------------------------------------------------- kernel
@pytest.mark.parametrize("law", ALL_LAWS, ids=lambda law: law.name)
def test_kernel_matches_numpy_reference(law):
    rng = np.random.default_rng(7 + list(FRICTION_LAWS).index(law.name))
    n = 300
    scale = 10.0 ** rng.uniform(-8, 0, size=(n, 1))
    dv = rng.normal(size=(n, 2)) * scale
    dv[:20] = 0.0  # zero slip: the 0/0 guard
    dv[20:30, 1] = 0.0
    fz = rng.uniform(0.0, 20.0, size=n)
    fz[::7] = 0.0  # lost contact
    z = rng.uniform(-1.0, 1.0, size=(n, 2)) * 1e-5
    ref_f, ref_dz = friction_force_reference(law, dv, fz, z)
    got = np.array([np.r_[kernel(law, d, f, zz)] .ravel() for d, f, zz in
                    zip(dv, fz, z, strict=True)])  # fmt: skip
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got[:, :2], ref_f, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(got[:, 2:], ref_dz, rtol=1e-12, atol=1e-20)
    if law.n_states == 0:
        assert np.all(got[:, 2:] == 0.0)


@pytest.mark.parametrize("law", ALL_LAWS[:3], ids=lambda law: law.name)
def test_kernel_zero_and_denormal_slip(law):
    f, _ = kernel(law, (0.0, 0.0), 5.0)
    assert np.all(f == 0.0)  # Rv * 0, no NaN
    # Long idle: a denormal slip must not overflow mu Fz / |dv|.
    f, _ = kernel(law, (3e-310, -4e-310), 5.0)
    assert np.all(np.isfinite(f))
    assert np.hypot(*f) <= law.packed()[0] * 5.0 * (1 + 1e-12)


def test_reference_broadcasts():
    law = ThesisFriction(mu=0.5, Rv=0.0)
    f, dz = friction_force_reference(law, np.ones((4, 3, 2)), 2.0)
    assert f.shape == dz.shape == (4, 3, 2)
    np.testing.assert_allclose(np.linalg.norm(f, axis=-1), 1.0)


# ---------------------------------------------------------------------------- thesis law
def test_thesis_coulomb_magnitude_and_direction():
    law = ThesisFriction(mu=0.2, Rv=10.0)
    rng = np.random.default_rng(1)
    for _ in range(50):
        dv = rng.normal(size=2) * 10.0 ** rng.uniform(-9, 0)
        fz = rng.uniform(0.1, 30.0)
        f, _ = kernel(law, dv, fz)
        coulomb = f - 10.0 * dv  # equations 52-57 minus the viscous term
        assert np.hypot(*coulomb) == pytest.approx(0.2 * fz, rel=1e-12)
        unit = dv / np.hypot(*dv)
        assert np.dot(coulomb, unit) == pytest.approx(0.2 * fz, rel=1e-12)
        assert abs(coulomb[0] * unit[1] - coulomb[1] * unit[0]) < 1e-12 * fz


def test_thesis_equations_52_57_written_out():
    law = ThesisFriction(mu=0.2, Rv=10.0)
    dvx, dvy, fcz = 3e-3, -4e-3, 7.0
    root = math.sqrt(dvx**2 + dvy**2)  # 5e-3
    f, _ = kernel(law, (dvx, dvy), fcz)
    assert f[0] == pytest.approx(0.2 * dvx * fcz / root + 10.0 * dvx, rel=1e-14)
    assert f[1] == pytest.approx(0.2 * dvy * fcz / root + 10.0 * dvy, rel=1e-14)
    f, _ = kernel(law, (dvx, dvy), 0.0)  # no contact force: viscous only
    np.testing.assert_allclose(f, [10.0 * dvx, 10.0 * dvy], rtol=1e-14)


@pytest.mark.parametrize("law", ALL_LAWS[:3], ids=lambda law: law.name)
def test_rotating_dv_rotates_the_force(law):
    rng = np.random.default_rng(3)
    for angle in rng.uniform(0, 2 * np.pi, size=12):
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        dv = rng.normal(size=2) * 1e-3
        f, _ = kernel(law, dv, 4.0)
        f_rot, _ = kernel(law, rot @ dv, 4.0)
        np.testing.assert_allclose(f_rot, rot @ f, rtol=1e-12, atol=1e-15)


# ---------------------------------------------------------------------------- regularized
def test_regularized_tends_to_thesis_law():
    thesis = ThesisFriction(mu=0.2, Rv=10.0)
    rng = np.random.default_rng(5)
    dv = rng.normal(size=(40, 2)) * 1e-2
    fz = rng.uniform(1.0, 10.0, size=40)
    f_thesis, _ = friction_force_reference(thesis, dv, fz)
    errors = []
    for v_reg in (1e-4, 1e-6, 1e-8):
        law = RegularizedFriction(mu=0.2, Rv=10.0, v_reg=v_reg)
        f = np.array([kernel(law, d, z)[0] for d, z in zip(dv, fz, strict=True)])
        err = np.linalg.norm(f - f_thesis, axis=1)
        # 1 - v / sqrt(v^2 + v_reg^2) <= v_reg^2 / (2 v^2)
        bound = 0.2 * fz * v_reg**2 / (2 * np.linalg.norm(dv, axis=1) ** 2)
        assert np.all(err <= bound * (1 + 1e-6) + 1e-15)
        errors.append(err.max())
    assert errors[0] > errors[1] > errors[2]
    # v_reg = 0 is the thesis law exactly.
    law = RegularizedFriction(mu=0.2, Rv=10.0, v_reg=0.0)
    f = np.array([kernel(law, d, z)[0] for d, z in zip(dv, fz, strict=True)])
    np.testing.assert_allclose(f, f_thesis, rtol=1e-14)


# ---------------------------------------------------------------------------- LuGre
@pytest.mark.parametrize("normal_force", [1.0, 2.0, 10.0])
def test_lugre_is_the_1995_model_at_constant_normal_force(normal_force):
    law = LuGreFriction.from_paper(**PAPER, normal_force=normal_force)
    assert law.mu_c == pytest.approx(FC / normal_force)
    assert law.mu_s == pytest.approx(FS / normal_force)
    rng = np.random.default_rng(11)
    for _ in range(40):
        v = rng.normal() * 10.0 ** rng.uniform(-5, -1)
        z = rng.uniform(-1.5, 1.5) * 1e-5
        # Our dv is the surface relative to the body, the paper's v the body relative to the
        # surface: dv = -v, z_ours = -z_paper, and our force (on the body) = -F_paper.
        f, dz = kernel(law, (-v, 0.0), normal_force, (-z, 0.0))
        f_paper, dz_paper = paper_lugre(v, z)
        assert f[0] == pytest.approx(-f_paper, rel=1e-11, abs=1e-13)
        assert dz[0] == pytest.approx(-dz_paper, rel=1e-11, abs=1e-17)
        assert f[1] == dz[1] == 0.0
    assert law.paper_parameters(normal_force) == pytest.approx(PAPER)


def test_lugre_no_singularity_at_zero_normal_force():
    law = LuGreFriction.from_paper(**PAPER, normal_force=1.0)
    f, dz = kernel(law, (0.02, -0.01), 0.0, (1e-5, 2e-6))
    np.testing.assert_allclose(f, [0.4 * 0.02, 0.4 * -0.01], rtol=1e-14)  # sigma2 dv only
    f, dz = kernel(law, (0.0, 0.0), 3.0, (1e-6, 0.0))
    np.testing.assert_allclose(f, [3.0 * 1e5 * 1e-6, 0.0], rtol=1e-14)  # pure bristle spring
    np.testing.assert_array_equal(dz, [0.0, 0.0])


@pytest.mark.parametrize("speed", [1e-5, 1e-4, 1e-3, 3e-3, 1e-2, 1e-1])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_lugre_steady_state_is_the_stribeck_curve(speed, sign):
    fn = 2.0
    law = LuGreFriction.from_paper(**PAPER, normal_force=fn)
    angle = 0.3
    unit = np.array([math.cos(angle), math.sin(angle)]) * sign
    dv = speed * unit

    def bristle(t, z):
        return kernel(law, dv, fn, z)[1]

    # The bristle relaxes at the rate sigma0 |v| / g(v) >= 1e5 * 1e-5 / 1.5 per second.
    rate = SIGMA0 * speed / FS
    sol = solve_ivp(bristle, (0.0, 40.0 / rate), [0.0, 0.0], method="LSODA",
                    rtol=1e-11, atol=1e-20)  # fmt: skip
    f, _ = kernel(law, dv, fn, sol.y[:, -1])
    expected = stribeck(speed)  # magnitude, along dv
    np.testing.assert_allclose(f, expected * unit, rtol=1e-6, atol=1e-6 * expected)
    assert law.steady_state_force(sign * speed, fn) == pytest.approx(sign * expected, rel=1e-14)


@pytest.mark.parametrize("normal_force", [1.0, 10.0])
def test_lugre_presliding_stiffness_and_small_hysteresis(normal_force):
    law = LuGreFriction.from_paper(**PAPER, normal_force=normal_force)
    amp, period = 0.02, 10.0  # 2 % of Fc, slow against the 20 ms contact period
    res = presliding_bench(law, amp, period=period, normal_force=normal_force)
    assert 0.999 * amp < np.abs(res.applied_force).max() <= amp
    x_peak = np.interp(period / 4, res.t, res.position)
    x_half = np.interp(period / 2, res.t, res.position)  # force back to 0
    # Pre-sliding is a spring of stiffness sigma0 = 1e5 N/m.
    assert amp / x_peak == pytest.approx(SIGMA0, rel=0.03)
    # Quasi-static LuGre: dz/dx = 1 -/+ sigma0 z / Fs on loading / unloading, so a force
    # ramp to A and back leaves x = (Fs / sigma0) (-ln(1 - a^2)) with a = A / Fs: a
    # residual of about a * x_peak = 1.3 % -- nearly reversible, but not exactly.
    a = amp / FS
    assert 0.5 * a < x_half / x_peak < 2.0 * a
    # The loop closes after the full cycle 0 -> A -> 0 -> -A -> 0.
    assert abs(res.position[-1]) < 0.01 * x_peak
    assert np.abs(res.velocity).max() < 1e-3 * VS  # never slides


def breakaway_force(law, rate):
    """Applied force at which the velocity first exceeds vs under F = rate * t."""
    duration = 1.8 / rate
    res = applied_force_bench(law, lambda t: rate * t, duration, max_step=duration / 400)
    first = np.argmax(res.velocity > VS)
    assert res.velocity[first] > VS
    return res.applied_force[first]


def test_lugre_breakaway_between_fc_and_fs():
    law = LuGreFriction.from_paper(**PAPER, normal_force=1.0)
    slow = breakaway_force(law, 0.1)  # N/s
    fast = breakaway_force(law, 1.0)
    assert FC < slow <= FS
    assert slow > 0.99 * FS  # a slow ramp breaks away close to the static force
    assert FC < fast < slow  # the break-away force falls as the force rate rises


def test_lugre_stick_slip_example():
    # The 1995 paper's example: 1 kg, k = 2 N/m, pulled at 0.1 m/s.
    law = LuGreFriction.from_paper(**PAPER, normal_force=1.0)
    res = mass_spring_bench(law, mass=1.0, stiffness=2.0, pull_velocity=0.1, duration=33.0)
    t, x, v, f = res
    spring = res.applied_force
    np.testing.assert_allclose(spring, 2.0 * (0.1 * t - x), rtol=1e-12)
    fast = v > 10 * VS
    onsets = t[1:][fast[1:] & ~fast[:-1]]
    ends = t[1:][~fast[1:] & fast[:-1]]
    assert onsets.size >= 4  # periodic stick-slip, not steady sliding
    periods = np.diff(onsets)
    assert np.ptp(periods) < 0.02 * periods.mean()
    # First stick: the spring must build ~Fs = 1.5 N at 0.2 N/s, i.e. ~7.5 s.
    assert onsets[0] == pytest.approx(7.5, rel=0.03)
    for start, stop in zip(ends, onsets[1:], strict=False):
        stick = (t > start + 0.5) & (t < stop - 0.5)
        assert np.abs(v[stick]).max() < 0.1 * VS  # stuck
    for start, stop in zip(np.r_[0.0, ends], onsets, strict=False):
        cycle = (t >= start) & (t <= stop + 1.0)
        assert spring[cycle].max() == pytest.approx(FS, rel=0.02)  # breaks away near Fs
    assert spring[t > onsets[0]].min() < FC  # the spring unloads below Fc during slip
    sliding = v > 0.05
    # In fast slip the friction is the Coulomb level plus the viscous part.
    np.testing.assert_allclose(-f[sliding] - SIGMA2 * v[sliding], FC, rtol=1e-3)
    assert np.abs(f).max() < FS * 1.05


# ---------------------------------------------------------------------------- parameters
def test_stick_slip_validation():
    with pytest.raises(ParameterError, match="mu_s"):
        StickSlipFriction(mu_k=0.3, mu_s=0.2)
    for field, value in [("mu_k", -0.1), ("Rv", -1.0), ("v_stick", -1e-7), ("mu_s", -0.5)]:
        with pytest.raises(ParameterError, match=f"^{field}:"):
            StickSlipFriction(**{field: value})
    with pytest.raises(ParameterError, match="^v_stick:.*finite"):
        StickSlipFriction(v_stick=math.nan)
    assert StickSlipFriction(mu_k=0.25).mu_s == pytest.approx(0.3)  # default 1.2 mu_k


@pytest.mark.parametrize(
    ("cls", "field", "value"),
    [
        (ThesisFriction, "mu", -0.2),
        (ThesisFriction, "Rv", math.inf),
        (RegularizedFriction, "v_reg", -1e-6),
        (LuGreFriction, "mu_c", 0.0),
        (LuGreFriction, "sigma0", 0.0),
        (LuGreFriction, "sigma1", -1.0),
        (LuGreFriction, "sigma2", -0.4),
        (LuGreFriction, "v_s", 0.0),
        (LuGreFriction, "mu_s", 0.5),  # below the default mu_c = 1
    ],
)
def test_invalid_values_name_the_field(cls, field, value):
    with pytest.raises(ParameterError, match=f"^{field}:"):
        cls(**{field: value})


def test_laws_are_frozen():
    law = ThesisFriction()
    with pytest.raises(dataclasses.FrozenInstanceError):
        law.mu = 0.5  # type: ignore[misc]


def test_unknown_law_lists_valid_names():
    with pytest.raises(ParameterError) as info:
        friction_law("coulomb")
    for name in ("thesis", "regularized", "stick-slip", "lugre"):
        assert name in str(info.value)
    with pytest.raises(ParameterError, match="v_reg"):
        friction_law("thesis", v_reg=1e-6)  # not a parameter of that law


def test_registry_and_packed_layout():
    assert {"thesis", "regularized", "stick-slip", "lugre"} <= set(FRICTION_LAWS)
    for name, cls in FRICTION_LAWS.items():
        if cls.__module__ != "frictionstage.friction":
            continue  # a law registered by another test
        law = friction_law(name)
        assert isinstance(law, FrictionLaw) and type(law) is cls and law.name == name
        assert law.packed().dtype == np.float64
        assert cls.summary  # the CLI's help and the docs read it
    assert friction_law("lugre").n_states == 2
    assert friction_law("lugre").state_names == ("bristle_x", "bristle_y")
    assert friction_law("thesis").n_states == 0
    assert friction_law("stick-slip").has_stick and not friction_law("lugre").has_stick
    np.testing.assert_array_equal(ThesisFriction(0.2, 10.0).packed(), [0.2, 10])
    np.testing.assert_array_equal(RegularizedFriction(0.2, 10.0, 1e-6).packed(), [0.2, 10, 1e-6])
    np.testing.assert_array_equal(
        StickSlipFriction(0.2, 0.3, 10.0, 1e-7).packed(), [0.2, 0.3, 10, 1e-7]
    )
    np.testing.assert_array_equal(
        LuGreFriction(0.1, 0.15, 1e-3, 1e4, 31.0, 0.4).packed(),
        [0.1, 0.15, 1e-3, 1e4, 31.0, 0.4, 0.0],
    )
    table = laws_table()
    for name in ("thesis", "regularized", "stick-slip", "lugre"):
        assert f"`{name}`" in table
    assert "`sigma1` [s/m]" in table


def test_laws_from_stage_parameters():
    stage = StageParameters.preset("thesis").replace(friction_coefficient=0.3, Rv=7.0)
    thesis = friction_law_from_stage("thesis", stage)
    assert (thesis.mu, thesis.Rv) == (0.3, 7.0)
    reg = friction_law_from_stage("regularized", stage, v_reg=1e-5)
    assert (reg.mu, reg.Rv, reg.v_reg) == (0.3, 7.0, 1e-5)
    ss = friction_law_from_stage("stick-slip", stage)
    assert (ss.mu_k, ss.Rv) == (0.3, 7.0) and ss.mu_s == pytest.approx(0.36)
    lugre = friction_law_from_stage("lugre", stage, sigma0=2e4)
    assert (lugre.mu_c, lugre.sigma2, lugre.sigma0) == (0.3, 7.0, 2e4)
    assert lugre.mu_s == pytest.approx(0.45)
    # the bristle parameters derived from the stage: Mindlin's tangential stiffness per unit
    # of the contact force kz * gap, critical damping of the tip's lateral mass
    derived = friction_law_from_stage("lugre", stage)
    k_t = 2 * 0.7 / 1.7 * stage.contact_stiffness
    assert derived.sigma0 == pytest.approx(k_t / (stage.contact_stiffness * stage.gap))
    assert derived.damping_velocity == derived.v_s
    with pytest.raises(ParameterError, match="valid laws"):
        friction_law_from_stage("no-such-law", stage)


def test_lugre_on_the_stage_stays_near_the_cone(thesis):
    """LuGre with its stage-derived parameters (damping fading with slip, Olsson et al.
    1998): the friction force, less its viscous part, never leaves the cone mu_s Fz, and
    the result does not hinge on sigma1."""
    from frictionstage import EllipticalDrive, Problem, simulate
    from frictionstage.simulate import contact_slip, final_pose, tangential_forces

    pb = Problem(parameters=thesis, drive=EllipticalDrive((75, 135, 15))).with_values(
        {"model.friction": "lugre"}
    )
    ds = simulate(pb, 3e-3)
    law = pb.model.law(thesis)
    f = tangential_forces(ds).values
    dv = contact_slip(ds).values
    fz = ds["contact_force_N"].values
    on = (ds.contact.values == 1) & (fz > 1e-6)
    bristle = np.hypot(f[..., 0], f[..., 1]) - law.sigma2 * np.hypot(dv[..., 0], dv[..., 1])
    assert on.sum() > 100
    assert np.all(bristle[on] <= 1.0001 * law.mu_s * fz[on])
    x = final_pose(ds)["x_m"]
    for factor in (0.1, 10.0):
        other = pb.with_values({"model.friction.sigma1": law.sigma1 * factor})
        assert final_pose(simulate(other, 3e-3))["x_m"] == pytest.approx(x, rel=1e-3)
    # the 1995 paper's constant damping, by contrast, drives the force far out of the cone
    paper = pb.with_values(
        {"model.friction.sigma1": math.sqrt(1e5), "model.friction.damping_velocity": math.inf}
    )
    ds_paper = simulate(paper, 3e-3)
    f_paper = np.hypot(*np.moveaxis(tangential_forces(ds_paper).values, -1, 0))
    fz_paper = ds_paper["contact_force_N"].values
    assert np.nanmax(f_paper / np.maximum(law.mu_s * fz_paper, 1e-12)) > 10
