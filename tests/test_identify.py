"""Identification: a synthetic round trip (data from hidden values with noise, made with
``simulate``), honest standard errors across seeds, the identifiability check (a parameter
the data are blind to, a product-only pair), validation, profiles, and the channel kinds'
predictions against ``simulate``.  Thesis configuration and a few cycles, so cheap."""

import math

import numpy as np
import pytest

from frictionstage.identify import fit, parse_experiments, predict
from frictionstage.identify.fit import _name_combination
from frictionstage.identify.parameters import free_parameter
from frictionstage.problem import Problem
from identify_data import HIDDEN, pose_experiment, run

FREE3 = ["mu", "kz", "bs"]
TRUE3 = {"friction_coefficient": 0.23, "contact_stiffness": 8.0e6, "bearing_damping": 1.3e4}


def two_experiments(seed, **kw):
    rng = np.random.default_rng(seed)
    return parse_experiments(
        {
            "experiment": [
                pose_experiment("linear", (60, 60, 60), rng, **kw),
                pose_experiment("combined", (75, 135, 15), rng, **kw),
            ]
        }
    )


@pytest.fixture(scope="module")
def round_trip():
    return fit(two_experiments(1), FREE3, scheduler="inline", progress=False)


def test_round_trip_recovers_each_parameter_within_three_sigma(round_trip):
    res = round_trip
    assert res.identifiable and not res.combinations
    assert res.linear and all(d.delta_chi2 is not None for d in res.directions)
    assert all(0.7 < x / 4 < 1.5 for d in res.directions for x in d.delta_chi2)
    for name, true in TRUE3.items():
        e = res.estimate(name)
        assert e.identifiable and e.stderr > 0
        assert abs(e.value - true) < 3 * e.stderr, (name, e.value, e.stderr, true)
        # the fit moved: the start (thesis preset) is far outside the stated error
        assert abs(e.parameter.start - true) > 3 * e.stderr
    assert res.noise_consistent
    assert 0.6 < res.chi2_per_dof < 1.4
    assert res.dof == res.n_data - 3
    d = res.to_dict()
    assert d["verdict"] == "every free parameter is identifiable from these data"
    assert len(d["correlation"]["matrix"]) == 3


def test_stated_sigmas_are_honest_across_seeds():
    """Over several noise draws the errors (estimate - truth) / stderr have unit variance:
    their mean square lies within the 99.9 % band of a chi-square of that many values."""
    z = []
    for seed in range(10, 18):
        res = fit(two_experiments(seed), FREE3, scheduler="inline", progress=False)
        for name, true in TRUE3.items():
            e = res.estimate(name)
            z.append((e.value - true) / e.stderr)
    z = np.asarray(z)
    assert z.size == 24
    assert 0.35 < float(np.mean(z**2)) < 2.1, z
    assert np.all(np.abs(z) < 4.0), z


def test_understated_noise_is_caught_by_chi2():
    """Data ten times noisier than stated: chi2/dof near 100, said so, and the scaled errors
    (stderr_scaled) are the ones that cover the truth."""
    exps = two_experiments(3, noise_scale=10.0)
    res = fit(exps, FREE3, scheduler="inline", progress=False)
    assert not res.noise_consistent
    assert 50 < res.chi2_per_dof < 200
    assert "larger than the stated noise" in res.noise_note()
    for name, true in TRUE3.items():
        e = res.estimate(name)
        assert e.stderr_scaled == pytest.approx(e.stderr * math.sqrt(res.chi2_per_dof))
        assert abs(e.value - true) < 4 * e.stderr_scaled


def test_a_parameter_the_data_are_blind_to_is_flagged_not_estimated():
    res = fit(two_experiments(4), ["mu", "gravity"], scheduler="inline", progress=False)
    g = res.estimate("gravity")
    assert not g.identifiable and g.stderr is None
    assert "does not enter the model" in g.note
    assert res.estimate("mu").identifiable
    entry = next(p for p in res.to_dict()["parameters"] if p["name"] == "gravity")
    assert entry["estimate"] is None and entry["identifiable"] is False
    assert "gravity" in res.verdict() and not res.identifiable
    assert any("gravity: not identifiable" in line for line in res.summary())


def test_a_product_only_pair_is_named_and_its_product_estimated():
    """Transformer modulus and drive amplitude enter the model only as N e: each alone is
    not identifiable, their product is named and estimated within its error."""
    exps = two_experiments(5)
    free = [*FREE3, "transformer_modulus", "drive.amplitude"]
    res = fit(exps, free, scheduler="inline", progress=False)
    assert not res.estimate("transformer_modulus").identifiable
    assert not res.estimate("drive.amplitude").identifiable
    assert all(res.estimate(n).identifiable for n in TRUE3)
    assert res.noise_consistent
    (combo,) = res.combinations
    assert combo.kind == "structural"
    assert "enter as a product" in combo.text
    assert set(combo.parameters) == {"parameters.transformer_modulus", "drive.amplitude"}
    assert combo.value == pytest.approx(8.0 * 150.0, abs=3 * combo.stderr)
    assert combo.stderr < 0.05 * combo.value
    # the values written (not estimates) keep the product, each near its start
    n, amp = res.estimate("transformer_modulus").value, res.estimate("drive.amplitude").value
    assert n * amp == pytest.approx(combo.value, rel=1e-6)
    assert abs(math.log(n / 8.0) - math.log(amp / 150.0)) < 1e-3
    assert res.problem.get("drive.amplitude") == pytest.approx(amp)


def test_combination_names():
    problem = Problem.from_preset("thesis")
    a = free_parameter(problem, "kz")
    b = free_parameter(problem, "N")
    c = free_parameter(problem, "mu")
    s = 1 / math.sqrt(2)
    text, involved, determined, exponent = _name_combination(
        np.array([s, s, 0.0]), [a, b, c], "structural", math.inf
    )
    assert "ratio" in text and determined == "contact_stiffness / transformer_modulus"
    assert exponent == pytest.approx(-1.0)
    v = np.array([2.0, -1.0, 0.0]) / math.sqrt(5)
    text, _, determined, exponent = _name_combination(v, [a, b, c], "structural", math.inf)
    assert determined == "contact_stiffness x transformer_modulus^2" and exponent == 2.0
    text, involved, _, _ = _name_combination(np.array([0, 0, 1.0]), [a, b, c], "practical", 3.0)
    assert involved == (2,) and "no better than a factor 20.1" in text


def test_a_direction_the_data_barely_see_is_reported_without_overflow():
    """A standard error of thousands in u (a factor beyond any float) on a direction above
    the rank tolerance: the parameter is not identifiable and the note says how badly,
    instead of the analysis overflowing in exp."""
    from frictionstage.identify.identifiability import _analyse

    problem = Problem.from_preset("thesis")
    free = [free_parameter(problem, "kz"), free_parameter(problem, "mu")]
    jac = np.array([[1e-4, 0.0], [0.0, 1.0], [0.0, 1.0]])  # s = 1.4, 1e-4: above 1e-9 s_max
    u = np.zeros(2)
    estimates, _, directions, combos, _ = _analyse(
        jac, u, free, np.full(2, -50.0), np.full(2, 50.0), 3.0, 3, 1e-9, 2.0, {}
    )
    kz, mu = estimates
    assert mu.identifiable and not kz.identifiable
    assert "a factor over 1e300" in kz.note
    assert any("a factor over 1e300" in c.text for c in combos)
    # with every error accepted, the interval of a factor beyond a float is (0, inf)
    estimates, *_ = _analyse(
        jac, u, free, np.full(2, -50.0), np.full(2, 50.0), 3.0, 3, 1e-9, math.inf, {}
    )
    assert estimates[0].identifiable and estimates[0].interval == (0.0, math.inf)


def test_validation_predicts_a_held_back_experiment_and_catches_a_different_stage():
    rng = np.random.default_rng(6)
    other = {**HIDDEN, "parameters.friction_coefficient": 0.15}
    exps = parse_experiments(
        {
            "experiment": [
                pose_experiment("linear", (60, 60, 60), rng),
                pose_experiment("combined", (75, 135, 15), rng),
                pose_experiment("rotation", (90, 210, 330), rng, validate=True),
                pose_experiment("elsewhere", (90, 210, 330), rng, hidden=other, validate=True),
            ]
        }
    )
    res = fit(exps, FREE3, scheduler="inline", progress=False)
    good, bad = res.validation
    assert good.experiment == "rotation" and good.ok and 0.7 < good.rms_over_sigma < 1.3
    assert bad.experiment == "elsewhere" and not bad.ok and bad.rms_over_sigma > 3
    assert res.settings["experiments_held_back"] == ["rotation", "elsewhere"]
    held = [c for c in res.channels if c.held_back]
    assert {c.experiment for c in held} == {"rotation", "elsewhere"}


def test_profile_brackets_the_estimate_at_about_one_sigma(round_trip):
    res = fit(two_experiments(1), FREE3, scheduler="inline", progress=False, profile=["kz"])
    (prof,) = res.profiles
    e = res.estimate("kz")
    lo, hi = prof.interval
    assert lo < e.value < hi
    # a nearly quadratic chi2: delta chi2 = 1 about one standard error either side
    assert (hi - lo) / 2 == pytest.approx(e.stderr, rel=0.3)
    assert float(np.min(prof.chi2)) >= res.chi2 - 1e-6 * res.chi2


def test_steps_and_velocity_channels_match_simulate():
    """The model's per-cycle steps and window velocities are the differences of simulate's
    pose at those times."""
    changes = {"drive.directions_deg": [75, 135, 15]}
    exps = parse_experiments(
        {
            "set": changes,
            "experiment": [
                {
                    "name": "both",
                    "channel": [
                        {
                            "kind": "steps",
                            "cycle": [1, 2, 4],
                            "dx_m": [0, 0, 0],
                            "dtheta_rad": [0, 0, 0],
                            "sigma": {"dx_m": 1e-9, "dtheta_rad": 1e-8},
                        },
                        {
                            "kind": "velocity",
                            "t_start_s": [1e-3],
                            "t_end_s": [3e-3],
                            "vy_m_s": [0.0],
                            "sigma": {"vy_m_s": 1e-6},
                        },
                    ],  # fmt: skip
                }
            ],
        }
    )
    (e,) = exps.experiments
    assert e.duration == pytest.approx(4e-3)
    pred = predict(e.problem, e)
    ds = run(changes, 4e-3, 1e-3)
    x, th, y = ds.x_m.values, ds.theta_rad.values, ds.y_m.values
    scale = float(np.max(np.abs(x)))
    assert np.allclose(pred["steps"]["dx_m"], [x[1] - x[0], x[2] - x[1], x[4] - x[3]],
                       rtol=1e-6, atol=1e-8 * scale)  # fmt: skip
    assert np.allclose(pred["steps"]["dtheta_rad"], [th[1] - th[0], th[2] - th[1], th[4] - th[3]],
                       rtol=1e-6, atol=1e-8 * float(np.max(np.abs(th))))  # fmt: skip
    assert pred["velocity"]["vy_m_s"][0] == pytest.approx((y[3] - y[1]) / 2e-3, rel=1e-6)
    assert set(pred["steps"]) == {"dx_m", "dtheta_rad"}


def test_a_uniform_pose_grid_and_stepping_to_each_time_agree():
    """Dense sampling (uniform grids) and stepping to each time give the same poses."""
    from frictionstage.identify import prediction as ex

    rng = np.random.default_rng(0)
    table = pose_experiment("p", (75, 135, 15), rng, interval=2e-5)  # 150 uniform samples
    (e,) = parse_experiments({"experiment": [table]}).experiments
    problem = e.problem
    times = e.times()
    _, dense = ex._pose_table(problem, times)
    _, stepped = ex._pose_table(problem, times + np.linspace(0, 1e-9, times.size))  # not uniform
    scale = np.max(np.abs(dense), axis=0)
    assert np.all(np.abs(dense - stepped) <= 1e-6 * scale + 1e-12)
    assert np.max(np.abs(dense[:, 0])) > 1e-7  # the stage moved


def test_free_parameter_scaling_and_bounds():
    problem = Problem.from_preset("thesis")
    kz = free_parameter(problem, "kz", 5e6, 2e7)
    assert kz.path == "parameters.contact_stiffness" and kz.scale == "log" and kz.unit == "N/m"
    assert kz.from_u(kz.to_u(7e6)) == pytest.approx(7e6)
    assert kz.u_bounds() == pytest.approx((math.log(0.5), math.log(2.0)))
    load = free_parameter(problem, "model.external_load[0]", -10, 10)
    assert load.scale == "linear" and load.start == 0.0 and load.typical == 20.0
    mu_s = free_parameter(
        problem.with_values({"model.friction": "stick-slip"}), "model.friction.mu_s"
    )
    assert mu_s.start > 0 and mu_s.scale == "log"
    assert free_parameter(problem, "drive.amplitude").unit == "V"


def test_progress_is_reported_in_model_runs_and_an_early_stop_is_said():
    seen = []
    res = fit(
        two_experiments(1), ["mu"], scheduler="inline", max_iterations=1,
        progress=lambda done, total: seen.append((done, total)),
    )  # fmt: skip
    assert seen and [d for d, _ in seen] == list(range(1, len(seen) + 1))
    assert seen[-1][0] == res.evaluations and all(t >= d for d, t in seen)
    assert not res.converged and res.to_dict()["converged"] is False
    assert any("stopped before converging" in line for line in res.summary())


def steps_only(seed):
    """Six steps at 100 V: 12 numbers, too few to separate friction, contact stiffness and
    bearing damping (the model is strongly nonlinear along what they leave open)."""
    rng = np.random.default_rng(seed)
    changes = {"drive.directions_deg": [60, 60, 60], "drive.amplitude": 100.0}
    ds = run({**HIDDEN, **changes}, 6e-3, 1e-3)
    channel = {"kind": "steps", "cycle": list(range(1, 7)), "sigma": {"dx_m": 1e-9, "dy_m": 1e-9}}
    for col, name in (("dx_m", "x_m"), ("dy_m", "y_m")):
        channel[col] = (np.diff(ds[name].values) + rng.normal(0, 1e-9, 6)).tolist()
    return parse_experiments({"experiment": [{"set": changes, "channel": [channel]}]})


def test_too_little_data_is_never_reported_as_a_reliable_wrong_number():
    """With steps alone every parameter is either not identifiable, or its linearised error
    is marked unreliable, or the truth lies within 3 stated errors: never a confident miss."""
    for seed in (1, 2):
        res = fit(steps_only(seed), FREE3, scheduler="inline", progress=False)
        for name, true in TRUE3.items():
            e = res.estimate(name)
            assert (not e.identifiable) or (not e.reliable) or abs(e.value - true) < 3 * e.stderr
        assert not res.identifiable or not res.linear
        for c in res.combinations:
            if c.value is not None and c.reliable:
                assert c.value == pytest.approx(0.23 * 8.0e6, abs=3 * c.stderr)


def test_a_friction_law_parameter_and_a_validation_file():
    """The law's own mu (model.friction.mu) is the stage's friction coefficient to the thesis
    law: fitting it recovers the hidden 0.23; held-back experiments may come as a set."""
    rng = np.random.default_rng(8)
    held = parse_experiments({"experiment": [pose_experiment("rotation", (90, 210, 330), rng)]})
    res = fit(
        two_experiments(1), ["model.friction.mu", "kz", "bs"], validate=held,
        scheduler="inline", progress=False,
    )  # fmt: skip
    mu = res.estimate("model.friction.mu")
    assert mu.parameter.unit == "1" and mu.identifiable
    assert abs(mu.value - 0.23) < 3 * mu.stderr
    assert res.problem.model.law(res.problem.parameters).to_dict()["mu"] == mu.value
    (v,) = res.validation
    assert v.experiment == "rotation" and v.ok


def test_an_experiment_with_a_drive_schedule_is_predicted_and_fitted():
    """A drive that changes during the experiment ([[experiment.schedule]]): the fit's
    prediction with the hidden stage is the pose that simulate_schedule gives (a separate
    path: one sampled run through the segments), and a fit to noisy data of it recovers the
    hidden stage within three standard errors."""
    from frictionstage.schedule import DriveSchedule, simulate_schedule

    segments = [
        {"cycles": 3, "drive": {"directions_deg": [60.0, 60.0, 60.0]}},
        {"duration": 1e-3, "rest": True},
        {"cycles": 2, "drive": {"directions_deg": [120.0, 120.0, 120.0]}},
    ]
    hidden = Problem.from_preset("thesis").with_values({**HIDDEN, "solver.sample_interval": 5e-5})
    ds = simulate_schedule(hidden, DriveSchedule.from_list(segments))
    t = ds.time.values[1:]
    rng = np.random.default_rng(5)
    sigma = {"x_m": 2e-9, "y_m": 2e-9, "theta_rad": 2e-8}
    channel = {"kind": "pose", "time_s": t.tolist(), "sigma": sigma}
    for col, s in sigma.items():
        channel[col] = (ds[col].values[1:] + rng.normal(0.0, s, t.shape)).tolist()
    exps = parse_experiments({"experiment": [{"name": "there-and-back", "schedule": segments,
                                              "channel": [channel]}]})  # fmt: skip
    (exp,) = exps.experiments
    assert exp.duration == pytest.approx(6e-3)
    pred = predict(hidden, exp)["pose"]
    for col in sigma:
        np.testing.assert_allclose(pred[col], ds[col].values[1:], rtol=1e-9, atol=1e-15)
    res = fit(exps, FREE3, scheduler="inline", progress=False)
    assert res.identifiable
    for name, truth in TRUE3.items():
        e = res.estimate(name)
        assert abs(e.value - truth) < 3 * e.stderr, (name, e.value, e.stderr, truth)
