"""Fusion: exact on fields in its span, hydrostatic removal, noise, dead modules, bad input."""

import math

import numpy as np
import pytest

from ll_fusion.core.fusion import InsufficientModules, LateralLineFusion


def synthetic(vehicle, a0, a1, b1, a2=lambda x: 0 * x, b2=lambda x: 0 * x, a3=lambda x: 0 * x):
    x, al = vehicle.module_x, vehicle.module_azimuth
    return (
        a0(x)
        + a1(x) * np.cos(al)
        + b1(x) * np.sin(al)
        + a2(x) * np.cos(2 * al)
        + b2(x) * np.sin(2 * al)
        + a3(x) * np.cos(3 * al)
    )


def exact_wrench(vehicle, a1_coef, b1_coef):
    """Analytic eq. 12 for polynomial a1(x) = sum c_k x^k, b1 likewise (force on the hull)."""
    h = vehicle.length / 2
    mom = lambda c, extra: sum(
        ck * (h ** (k + extra + 1) - (-h) ** (k + extra + 1)) / (k + extra + 1) for k, ck in enumerate(c)
    )
    R = vehicle.radius
    return np.array(
        [
            0.0,
            -math.pi * R * mom(a1_coef, 0),
            -math.pi * R * mom(b1_coef, 0),
            0.0,
            math.pi * R * mom(b1_coef, 1),
            -math.pi * R * mom(a1_coef, 1),
        ]
    )


@pytest.mark.parametrize(
    "fit, a1c",
    [
        ("quadratic", [30.0, -12.0, 40.0]),
        ("quartic", [30.0, -12.0, 40.0, 5.0, -80.0]),
        ("linear", [30.0, -12.0]),
        ("cubic", [1.0, 2.0, 3.0, 4.0]),
    ],
)
def test_exact_on_noise_free_fields_in_its_span(vehicle, fit, a1c):
    f = LateralLineFusion(vehicle, fit)
    b1c = [-5.0, 20.0]
    poly = lambda c: lambda x: sum(ck * x**k for k, ck in enumerate(c))
    # cos(3 alpha) is in the rings' span but aliases into a1 at the port/starboard pairs, so it is left out.
    p = synthetic(
        vehicle, a0=lambda x: 100 + 50 * x, a1=poly(a1c), b1=poly(b1c), a2=lambda x: 7 - 3 * x, b2=lambda x: 2 + x
    )
    r = f.estimate(p + f.hydrostatic)
    np.testing.assert_allclose(r.wrench, exact_wrench(vehicle, a1c, b1c), atol=1e-9)


def test_hydrostatic_head_is_removed_and_would_be_buoyancy(vehicle):
    f = LateralLineFusion(vehicle)
    r = f.estimate(f.hydrostatic.copy())
    np.testing.assert_allclose(r.wrench, 0.0, atol=1e-9)
    # Fed in as if it were dynamic pressure, the head integrates to the buoyancy rho g pi R^2 L = m g (up).
    raw = f.estimate(f.hydrostatic.copy(), hydrostatic=np.zeros(18))
    assert raw.wrench[2] == pytest.approx(vehicle.mass * vehicle.g, rel=1e-9)


def test_tilted_hydrostatic_head(vehicle):
    f = LateralLineFusion(vehicle)
    np.testing.assert_allclose(f.hydrostatic_head(0.0, 0.0), f.hydrostatic)
    pitched = f.hydrostatic_head(0.0, 0.1)  # REP-103: positive pitch about +y (left) is nose down
    ports = vehicle.port_positions()
    bow, stern = ports[:, 0] > 0.3, ports[:, 0] < -0.3
    assert pitched[bow].mean() - pitched[stern].mean() == pytest.approx(
        vehicle.rho * vehicle.g * 0.7 * math.sin(0.1), rel=1e-9
    )  # bow ports deeper by 0.7 m sin(pitch)
    # the head of the tilted vehicle is removed exactly: nothing is left
    r = f.estimate(pitched, hydrostatic=pitched)
    np.testing.assert_allclose(r.wrench, 0.0, atol=1e-9)


def test_the_head_of_a_batch_of_attitudes_is_each_attitudes_head(vehicle):
    """hydrostatic_head of (N,) roll and pitch: (N, n), row i the head of attitude i alone, the
    level rows the level head bit for bit (a batch all level as well as a mixed one)."""
    f = LateralLineFusion(vehicle)
    level = f.hydrostatic_head(np.zeros(3), np.zeros(3))
    assert level.shape == (3, vehicle.n_modules)
    assert all(np.array_equal(row, f.hydrostatic) for row in level)
    roll, pitch = np.array([0.0, 0.1, 0.0]), np.array([0.0, 0.0, -0.05])
    mixed = f.hydrostatic_head(roll, pitch)
    assert mixed.shape == (3, vehicle.n_modules)
    for i in range(3):
        np.testing.assert_allclose(mixed[i], f.hydrostatic_head(roll[i], pitch[i]), rtol=1e-12, atol=1e-9)


def test_a_batch_without_variances_or_with_its_heads_given_is_each_sample_alone(vehicle):
    """estimate() of two samples at once with the default variances, and with each sample's
    hydrostatic head given: each row's wrench and covariance are its sample's alone."""
    f_b, f_1 = LateralLineFusion(vehicle), LateralLineFusion(vehicle)
    rng = np.random.default_rng(11)
    heads = f_1.hydrostatic_head(np.array([0.05, 0.0]), np.array([-0.02, 0.08]))
    p = heads + rng.normal(0, 40, (2, vehicle.n_modules))
    for kw_b, kw_1 in (({}, lambda i: {}), ({"hydrostatic": heads}, lambda i: {"hydrostatic": heads[i]})):
        rb = f_b.estimate(p, **kw_b)
        assert rb.wrench.shape == (2, 6) and rb.covariance.shape == (2, 6, 6)
        for i in range(2):
            r1 = f_1.estimate(p[i], **kw_1(i))
            np.testing.assert_allclose(rb.wrench[i], r1.wrench, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(rb.covariance[i], r1.covariance, rtol=1e-12, atol=1e-12)


def test_the_head_of_an_attitude_is_the_head_that_attitude_gives(vehicle):
    """estimate(attitude=(roll, pitch)) removes the head hydrostatic_head(roll, pitch) gives, for a
    pure roll, a pure pitch of either sign and both, one sample and a batch (the kernel builds
    the head from the attitude, skipping only the level one)."""
    f = LateralLineFusion(vehicle)
    rng = np.random.default_rng(12)
    attitudes = [(0.0, 0.1), (0.0, -0.1), (0.1, 0.0), (-0.05, 0.08)]
    p = f.hydrostatic + rng.normal(0, 40, (len(attitudes), vehicle.n_modules))
    heads = np.array([f.hydrostatic_head(*a) for a in attitudes])
    for i, a in enumerate(attitudes):
        got = f.estimate(p[i], attitude=a).wrench
        want = f.estimate(p[i], hydrostatic=heads[i]).wrench
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    batch = f.estimate(p, attitude=np.array(attitudes)).wrench
    np.testing.assert_allclose(batch, f.estimate(p, hydrostatic=heads).wrench, rtol=1e-9, atol=1e-9)


def test_a_non_finite_attitude_in_a_batch_is_refused(vehicle):
    f = LateralLineFusion(vehicle)
    p = np.tile(f.hydrostatic, (2, 1))
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError, match="attitude"):
            f.estimate(p, attitude=np.array([[0.0, 0.0], [bad, 0.0]]))


def letter_run(duration=20.0, **sensor):
    """Samples of the letter's scenario (rise_ll) with the given sensor settings."""
    from ll_experiment.loop import run_offline
    from ll_experiment.scenario import Scenario

    return run_offline("rise_ll", Scenario(duration=duration, sensor_overrides=sensor))


def test_close_to_the_truth_on_the_sim_pressure_field(vehicle):
    rec = letter_run(noise_std=0.0, bias_std=0.0, resolution=0.0)
    f = LateralLineFusion(vehicle)
    est = np.array([f.estimate(r).wrench for r in rec["readings"]])
    err = rec["true_wrench"][:, 1] - est[:, 1]
    peak = np.abs(rec["true_wrench"][:, 1]).max()
    assert peak > 5.0
    assert np.abs(err).max() < 0.02 * peak
    # the [39] linear ring-to-ring interpolation is clearly worse on the same field
    lin = LateralLineFusion(vehicle, "linear")
    err_lin = rec["true_wrench"][:, 1] - np.array([lin.estimate(r).wrench[1] for r in rec["readings"]])
    assert np.abs(err_lin).max() > 3 * np.abs(err).max()


def test_degrades_gracefully_with_noise_and_covariance_is_right(vehicle):
    f = LateralLineFusion(vehicle)
    p = f.hydrostatic + synthetic(vehicle, lambda x: 0 * x, lambda x: 40 + 0 * x, lambda x: 0 * x)
    truth = f.estimate(p).wrench
    rng = np.random.default_rng(0)
    stds = []
    for sigma in (0.5, 1.0, 4.0):
        errs = np.array([f.estimate(p + rng.normal(0, sigma, 18)).wrench - truth for _ in range(3000)])
        stds.append(errs[:, 1].std())
        cov = f.estimate(p, variance=np.full(18, sigma**2)).covariance
        assert errs[:, 1].std() == pytest.approx(math.sqrt(cov[1, 1]), rel=0.06)
        assert errs[:, 5].std() == pytest.approx(math.sqrt(cov[5, 5]), rel=0.06)
    assert stds[1] / stds[0] == pytest.approx(2.0, rel=0.1) and stds[2] / stds[1] == pytest.approx(4.0, rel=0.1)
    assert math.isinf(f.estimate(p).covariance[0, 0])  # surge is not sensed


def test_dead_modules(vehicle):
    f = LateralLineFusion(vehicle)
    rec = letter_run(duration=5.0, noise_std=0.0, bias_std=0.0, resolution=0.0)
    k = int(np.argmax(np.abs(rec["true_wrench"][:, 1])))
    truth = rec["true_wrench"][k, 1]
    valid = np.ones(18, bool)
    valid[[2, 14]] = False  # one ring port, one intermediate port
    readings = rec["readings"][k].copy()
    readings[[2, 14]] = np.nan
    r = f.estimate(readings, valid=valid)
    assert r.n_valid == 16
    assert r.wrench[1] == pytest.approx(truth, rel=0.05)
    noise_only = LateralLineFusion(vehicle, model_error=False)  # the noise part of the covariance
    cov_full = noise_only.estimate(rec["readings"][k], variance=np.ones(18)).covariance
    cov_dead = noise_only.estimate(readings, valid=valid, variance=np.ones(18)).covariance
    assert cov_dead[1, 1] > cov_full[1, 1]
    # only one station left that sees a1 -> refused
    valid = np.zeros(18, bool)
    valid[:6] = True
    with pytest.raises(InsufficientModules, match="at least 2"):
        f.estimate(np.zeros(18), valid=valid)


def test_bad_input_is_refused(vehicle):
    f = LateralLineFusion(vehicle)
    with pytest.raises(ValueError, match="expected 18 modules"):
        f.estimate(np.zeros(12))
    bad = np.zeros(18)
    bad[7] = np.nan
    with pytest.raises(ValueError, match=r"non-finite value at module index \[7\]"):
        f.estimate(bad)
    with pytest.raises(ValueError, match="axial_fit"):
        LateralLineFusion(vehicle, "spline")


def test_components_the_valid_modules_do_not_observe_are_unobserved_not_zero(vehicle):
    """One ring left: heave is seen, pitch (its slope along the hull) is not; no ring: neither.
    An unobserved component has infinite variance (the node publishes unobserved_variance), not
    a confident 0 with variance 0."""
    f = LateralLineFusion(vehicle)
    p = f.hydrostatic + 30.0 * np.sin(vehicle.module_azimuth) + 10.0 * np.cos(vehicle.module_azimuth)
    full = f.estimate(p, variance=np.ones(18))
    assert np.isfinite(np.diag(full.covariance)[[1, 2, 4, 5]]).all() and (np.diag(full.covariance)[[2, 4]] > 0).all()
    bow_ring = np.ones(18, bool)
    bow_ring[:6] = False
    one = f.estimate(p, valid=bow_ring, variance=np.ones(18))
    assert np.isinf(one.covariance[4, 4]) and one.wrench[4] == 0.0
    assert np.isfinite(one.covariance[2, 2]) and one.covariance[2, 2] > 0
    no_ring = np.ones(18, bool)
    no_ring[:12] = False
    none = f.estimate(p, valid=no_ring, variance=np.ones(18))
    assert np.isinf(none.covariance[2, 2]) and np.isinf(none.covariance[4, 4])
    assert none.wrench[2] == 0.0 and none.wrench[4] == 0.0
    assert np.isfinite(none.covariance[1, 1]) and np.isinf(none.covariance[0, 0])


def _chi2_quantile(dof: int, q: float) -> float:
    """Wilson-Hilferty: chi-square quantile to 0.1 % at these degrees of freedom."""
    from statistics import NormalDist

    z = NormalDist().inv_cdf(q)
    return dof * (1 - 2 / (9 * dof) + z * math.sqrt(2 / (9 * dof))) ** 3


def true_pressures_of_the_letters_run(vehicle, stride: int):
    """The true port pressures and wrench of the letter's 60 s rise_ll run (every stride-th sample)."""
    from ll_experiment.loop import run_offline
    from ll_experiment.scenario import Scenario
    from ll_sim.core.flow import make_flow
    from ll_sim.core.simulator import Simulator

    sc = Scenario()
    rec = run_offline("rise_ll", sc)
    sim = Simulator(vehicle, make_flow(sc.flow), sc.sim_config())  # the same run: its true pressures
    diffs, truth = [], []
    for k in range(len(rec["t"])):
        s = sim.sample()
        if k % stride == 0:
            diffs.append(s.true_differential)
            truth.append(s.true_wrench)
        if k < len(rec["t"]) - 1:
            sim.set_thrust(rec["thrust"][k])
            sim.step()
    return diffs, truth


def nees_of_noisy_runs(vehicle, diffs, truth, n_runs: int, **fusion_kw):
    """Normalised estimation error squared of the published covariance over the observed components
    (F_y, F_z, M_y, M_z), for n_runs sensor draws (bias and noise seeds) of the same run; one row per
    run, one column per sample."""
    from ll_sensors.core.sensor_model import DifferentialPressureSensors

    f = LateralLineFusion(vehicle, **fusion_kw)
    obs = [1, 2, 4, 5]
    out = np.zeros((n_runs, len(diffs)))
    for i in range(n_runs):
        sensors = DifferentialPressureSensors(vehicle.sensor, 18, seed=1000 + i)
        for k, (d, w) in enumerate(zip(diffs, truth)):
            m = sensors.measure(d)
            r = f.estimate(m.readings, variance=m.variance)
            e = (r.wrench - w)[obs]
            out[i, k] = e @ np.linalg.solve(r.covariance[np.ix_(obs, obs)], e)
    return out


def test_nees_of_the_published_covariance_is_inside_its_95_percent_band(vehicle):
    """Bar-Shalom's test: averaged over N independent sensor draws, NEES at each sample is
    chi-square(4 N) / N; it must lie in the 95 % band at (about) 95 % of the samples and its mean at
    4. With the fit's truncation left out of the covariance (model_error False) it does not: the
    sway force's error is then larger than its variance says."""
    N = 20
    lo, hi = _chi2_quantile(4 * N, 0.025) / N, _chi2_quantile(4 * N, 0.975) / N
    diffs, truth = true_pressures_of_the_letters_run(vehicle, stride=10)
    nees = nees_of_noisy_runs(vehicle, diffs, truth, N)
    avg = nees.mean(axis=0)
    inside = float(np.mean((avg >= lo) & (avg <= hi)))
    assert lo <= nees.mean() <= hi  # neither too confident nor too cautious
    assert 0.85 <= inside <= 1.0
    without = nees_of_noisy_runs(vehicle, diffs, truth, N, model_error=False)
    assert np.mean((without.mean(axis=0) >= lo) & (without.mean(axis=0) <= hi)) < 0.75
    assert without.mean() > nees.mean()


def test_fourier_basis_takes_as_many_independent_modes_as_ports():
    """Six ports: modes 0-2 and cos 3 alpha; four ports at 60, 120, 240, 300 deg: cos 2 alpha is
    -1/2 there (a0 again), so sin 2 alpha takes its place; a port/starboard pair: a0 and a1."""
    from ll_fusion.core.fusion import _fourier_columns

    six = np.radians(np.arange(6) * 60.0)
    B, names = _fourier_columns(six)
    assert names == ["a0", "a1", "b1", "a2", "b2", "a3"] and np.linalg.matrix_rank(B) == 6
    B, names = _fourier_columns(np.radians([60.0, 120.0, 240.0, 300.0]))
    assert names == ["a0", "a1", "b1", "b2"] and np.linalg.matrix_rank(B) == 4
    assert _fourier_columns(np.radians([0.0, 180.0]))[1] == ["a0", "a1"]


@pytest.mark.parametrize("fit, degree", [("linear", 1), ("quadratic", 2), ("cubic", 3), ("quartic", 4)])
def test_each_axial_fit_is_exact_up_to_its_degree_and_not_beyond(vehicle, fit, degree):
    """a1(x) = x^k: eq. 12 analytically. The quadratic, cubic and quartic fits through the five
    stations are exact for k <= their degree and not for k = degree + 1 (the linear fit uses the
    two rings only); the degree used is reported."""
    f = LateralLineFusion(vehicle, fit)
    for k in range(degree + 2):
        if k > 4:
            break
        coef = [0.0] * k + [40.0 / 0.35**k]
        p = f.hydrostatic + synthetic(
            vehicle, lambda x: 0 * x, lambda x, c=coef: np.polyval(c[::-1], x), lambda x: 0 * x
        )
        r = f.estimate(p)
        assert r.degree == degree
        exact = exact_wrench(vehicle, coef, [0.0])
        if k <= degree:
            np.testing.assert_allclose(r.wrench[[1, 5]], exact[[1, 5]], atol=1e-9)
        else:
            assert np.abs(r.wrench[[1, 5]] - exact[[1, 5]]).max() > 1e-3, k


def test_two_stations_give_a_straight_line_and_one_is_refused(vehicle):
    """Only the two rings valid: a1(x) is the straight line through them (degree 1, whatever the
    fit asked for), exact for a linear a1(x); one ring alone is refused."""
    f = LateralLineFusion(vehicle, "quadratic")
    rings = np.zeros(18, bool)
    rings[:12] = True
    coef = [10.0, 30.0]
    p = f.hydrostatic + synthetic(vehicle, lambda x: 0 * x, lambda x: coef[0] + coef[1] * x, lambda x: 0 * x)
    r = f.estimate(np.where(rings, p, np.nan), valid=rings)
    assert r.degree == 1 and r.n_valid == 12
    assert r.model_variance is None  # two stations: no fit of a higher degree to compare with
    np.testing.assert_allclose(r.wrench[[1, 5]], exact_wrench(vehicle, coef, [0.0])[[1, 5]], atol=1e-9)


def test_the_axial_fit_is_weighted_by_each_stations_variance(vehicle):
    """A station whose modules are a million times noisier than the rest counts as if it were not
    there: the weighted fit tends to the fit through the other four stations."""
    f = LateralLineFusion(vehicle, "quadratic", model_error=False)
    p = f.hydrostatic + synthetic(vehicle, lambda x: 0 * x, lambda x: 20 * np.cos(6 * x), lambda x: 0 * x)
    var = np.ones(18)
    var[[14, 15]] = 1e12  # the pair at x = 0
    without = np.ones(18, bool)
    without[[14, 15]] = False
    weighted = f.estimate(p, variance=var).wrench
    dropped = f.estimate(np.where(without, p, np.nan), valid=without).wrench
    equal = f.estimate(p).wrench
    np.testing.assert_allclose(weighted[[1, 5]], dropped[[1, 5]], rtol=1e-6, atol=1e-9)
    assert abs(weighted[1] - equal[1]) > 1e-3  # and it is not the unweighted fit


@pytest.mark.parametrize(
    "fit, coef", [("linear", [5.0, -20.0, 30.0, 400.0]), ("quadratic", [5.0, -20.0, 30.0, 400.0, 3000.0])]
)
def test_the_truncation_estimate_is_the_fits_actual_error_when_the_reference_is_exact(vehicle, fit, coef):
    """a1(x) of the reference fit's degree (two more than this fit's, through all five stations:
    cubic for the linear fit, quartic for the quadratic): the reference is exact, so the model
    variance of F_y and M_z is the square of this fit's actual error (noise-free readings; the
    noise part, here 1e-12 Pa^2 per module, is negligible)."""
    f = LateralLineFusion(vehicle, fit)
    p = f.hydrostatic + synthetic(vehicle, lambda x: 0 * x, lambda x: np.polyval(coef[::-1], x), lambda x: 0 * x)
    r = f.estimate(p, variance=np.full(18, 1e-12))
    err = r.wrench - exact_wrench(vehicle, coef, [0.0])
    assert abs(err[1]) > 1e-3 and abs(err[5]) > 1e-4
    np.testing.assert_allclose(r.model_variance[[1, 5]], err[[1, 5]] ** 2, rtol=1e-6)
    assert r.covariance[1, 1] == pytest.approx(err[1] ** 2, rel=1e-6)
    np.testing.assert_array_equal(r.model_variance[[0, 2, 3, 4]], 0.0)


def test_the_truncation_estimate_takes_the_noises_share_out(vehicle):
    """model variance = (D x)^2 - sum_j D_ij^2 var_j, clipped at 0: the square of the difference d
    between the fit and the reference fit, less what the sensor noise alone puts into it. D is found
    through the public API: with noise-free readings x = e_j (1 Pa at module j, no head) the model
    variance is D_ij^2. With the same variance v on every module (the unweighted fit's D), the model
    variance of readings x is then (D x)^2 - v sum_j D_ij^2."""
    f = LateralLineFusion(vehicle, "linear")
    zero_head, noise_free = np.zeros(18), np.zeros(18)
    D2 = np.array(
        [f.estimate(np.eye(18)[j], variance=noise_free, hydrostatic=zero_head).model_variance for j in range(18)]
    )
    x = synthetic(vehicle, lambda x: 0 * x, lambda x: np.polyval([400.0, 30.0, -20.0, 5.0], x), lambda x: 0 * x)
    d2 = f.estimate(x, variance=noise_free, hydrostatic=zero_head).model_variance
    assert d2[1] > 1e-6 and d2[5] > 1e-8
    v = 0.2 * min(d2[1] / D2[:, 1].sum(), d2[5] / D2[:, 5].sum())
    got = f.estimate(x, variance=np.full(18, v), hydrostatic=zero_head).model_variance
    np.testing.assert_allclose(got[[1, 5]], (d2 - v * D2.sum(0))[[1, 5]], rtol=1e-9)
    # more noise than the difference explains: zero, not a negative variance
    big = f.estimate(x, variance=np.full(18, 100 * v), hydrostatic=zero_head).model_variance
    np.testing.assert_array_equal(big[[1, 5]], 0.0)


def test_weights_are_the_matrix_the_estimate_applies(vehicle):
    f = LateralLineFusion(vehicle)
    rng = np.random.default_rng(3)
    p = f.hydrostatic + rng.normal(0, 30, 18)
    W, degree = f.weights()
    r = f.estimate(p)
    np.testing.assert_allclose(W @ (p - f.hydrostatic), r.wrench, rtol=1e-12, atol=1e-12)
    assert degree == r.degree == 2
    var = np.linspace(0.5, 3.0, 18)
    Wv, _ = f.weights(variance=var)
    np.testing.assert_allclose(Wv @ (p - f.hydrostatic), f.estimate(p, variance=var).wrench, rtol=1e-12, atol=1e-12)


def test_the_head_defaults_to_level_and_follows_any_attitude(vehicle):
    from ll_description.core.frames import up_in_body

    f = LateralLineFusion(vehicle)
    np.testing.assert_array_equal(f.hydrostatic_head(), f.hydrostatic)
    ports, ref = vehicle.port_positions(), vehicle.reference_position()
    for roll, pitch in ((0.0, 1.0), (1.0, 0.0), (-1.0, 0.0), (0.0, -1.0), (0.3, -0.2)):
        expected = vehicle.rho * vehicle.g * ((ref - ports) @ up_in_body(roll, pitch))
        np.testing.assert_allclose(f.hydrostatic_head(roll, pitch), expected, rtol=1e-12)
        assert np.abs(f.hydrostatic_head(roll, pitch) - f.hydrostatic).max() > 10.0


def test_variances_are_validated(vehicle):
    f = LateralLineFusion(vehicle)
    p = f.hydrostatic.copy()
    valid = np.ones(18, bool)
    valid[3] = False
    bad = np.ones(18)
    bad[5] = -1.0
    with pytest.raises(ValueError, match=r"variance: not a finite value >= 0 at module index \[5\]"):
        f.estimate(p, valid=valid, variance=bad)
    with pytest.raises(ValueError, match="variance"):
        f.estimate(p, variance=bad)
    ok = np.zeros(18)  # perfect sensors; the dead module's variance may be anything
    ok[3] = np.nan
    r = f.estimate(np.where(valid, p, np.nan), valid=valid, variance=ok)
    assert np.isfinite(r.covariance[1, 1]) and r.covariance[1, 1] >= 0.0
    for n in (17, 19):
        with pytest.raises(ValueError, match="variance: expected 18"):
            f.estimate(p, variance=np.ones(n))
    for bad_tilt in (-0.1, 1.6, 0.5 * math.pi, math.nan):
        with pytest.raises(ValueError, match="tilt_std"):
            LateralLineFusion(vehicle, tilt_std=bad_tilt)


def test_malformed_inputs_are_refused(vehicle):
    f = LateralLineFusion(vehicle)
    with pytest.raises(ValueError, match="expected 18 modules"):
        f.estimate(np.zeros((1, 1, 18)))  # (N, 18) is a batch of N vehicles; more axes are not
    with pytest.raises(ValueError, match="expected 18 modules"):
        f.estimate(np.zeros((18, 1)))
    with pytest.raises(ValueError, match="valid: expected 18 flags"):
        f.estimate(np.zeros((2, 18)), valid=np.ones(18, bool))  # a batch's mask is one row per vehicle
    for bad in (np.zeros(12), np.zeros(19), np.zeros((1, 1, 18)), np.zeros(()) + 1.0):  # with a valid mask too
        with pytest.raises(ValueError, match="expected 18 modules"):
            f.estimate(bad, valid=np.ones(18, bool))
    with pytest.raises(ValueError, match="valid: expected 18 flags"):
        f.estimate(np.zeros(18), valid=np.ones(17, bool))
    with pytest.raises(ValueError, match="valid: expected 18 flags"):
        f.estimate(np.zeros(18), valid=np.ones((18, 1), bool))


def test_the_fallback_tilt_is_10_degrees_by_default_and_0_trusts_level(vehicle):
    """docs/hardware.md: without attitude the head's error for +-10 deg is added; tilt_std 0 adds nothing."""
    B = vehicle.rho * vehicle.g * math.pi * vehicle.radius**2 * vehicle.length
    f = LateralLineFusion(vehicle, model_error=False)
    noise = f.estimate(f.hydrostatic).covariance[1, 1]
    assert f.estimate(f.hydrostatic, attitude=None).covariance[1, 1] - noise == pytest.approx(
        (B * math.sin(math.radians(10.0))) ** 2, rel=1e-9
    )
    zero = LateralLineFusion(vehicle, tilt_std=0.0, model_error=False)
    np.testing.assert_array_equal(
        zero.estimate(zero.hydrostatic, attitude=None).covariance, zero.estimate(zero.hydrostatic).covariance
    )


def test_linear_fit_with_a_ring_dead_takes_the_outermost_stations(vehicle):
    """[39]'s line goes through the two rings; with the bow ring dead it goes through the outermost
    stations left (the stern ring at -0.35 m and the pair at +0.175 m): for a1(x) = c x^2 its
    integral is that of the straight line through a1(-0.35) and a1(0.175)."""
    f = LateralLineFusion(vehicle, "linear")
    c = 200.0
    p = f.hydrostatic + synthetic(vehicle, lambda x: 0 * x, lambda x: c * x**2, lambda x: 0 * x)
    valid = np.ones(18, bool)
    valid[:6] = False  # the bow ring (x = +0.35 m)
    r = f.estimate(np.where(valid, p, np.nan), valid=valid)
    x0, x1 = -0.35, 0.175
    slope = (c * x1**2 - c * x0**2) / (x1 - x0)
    line = [c * x0**2 - slope * x0, slope]  # a1(x) = line[0] + line[1] x
    np.testing.assert_allclose(r.wrench[[1, 5]], exact_wrench(vehicle, line, [0.0])[[1, 5]], atol=1e-9)
    assert r.degree == 1


def test_one_ring_gives_heave_from_its_b1_and_unobserved_rows_are_zero(vehicle):
    """One ring valid: b1 is taken as constant along the hull (heave exact for a constant b1, pitch
    unobserved); an unobserved component's row and column are 0 but for its infinite variance."""
    f = LateralLineFusion(vehicle)
    b = 15.0
    p = f.hydrostatic + synthetic(vehicle, lambda x: 0 * x, lambda x: 10.0 + 0 * x, lambda x: b + 0 * x)
    valid = np.ones(18, bool)
    valid[:6] = False
    r = f.estimate(np.where(valid, p, np.nan), valid=valid, variance=np.ones(18))
    assert r.wrench[2] == pytest.approx(-math.pi * vehicle.radius * vehicle.length * b, rel=1e-9)
    for i in (0, 3, 4):
        assert math.isinf(r.covariance[i, i])
        off = np.delete(r.covariance[i], i)
        np.testing.assert_array_equal(off, 0.0)
        np.testing.assert_array_equal(np.delete(r.covariance[:, i], i), 0.0)


def test_results_are_immutable(vehicle):
    fusion = LateralLineFusion(vehicle)
    for _ in range(2):  # the general path, then the one-call path: the same NamedTuple
        r = fusion.estimate(fusion.hydrostatic)
        with pytest.raises(AttributeError):
            r.n_valid = 3


def _general(fusion, *args, **kw):
    """estimate()'s general path, whatever the fast path would do."""
    names = ("valid", "variance", "hydrostatic", "attitude", "unobservable_ok", "covariance")
    call = dict(zip(names, (None, None, None, (0.0, 0.0), False, True)))
    call.update(kw)
    return fusion._estimate(*args, *(call[k] for k in names))


def _same(a, b) -> None:
    assert type(a) is type(b)
    for x, y in zip(a, b):
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert x is not None and y is not None and np.array_equal(x, y, equal_nan=True), (x, y)
        else:
            assert x == y


@pytest.mark.parametrize("model_error", [True, False])
def test_the_one_call_path_is_the_general_path_bit_for_bit(vehicle, model_error):
    """estimate() of one sample in the kernels' types takes one kernel call once its valid set and
    variances are known (_estimate_one); every field equals the general path's, for each valid
    set, variance, attitude (given, level, unknown), with and without the covariance."""
    fusion = LateralLineFusion(vehicle, model_error=model_error)
    rng = np.random.default_rng(5)
    n = vehicle.n_modules
    # all valid; one ring module out; a module of each of three stations out; two stations left
    # with one port each (three a1 stations: no embedded truncation estimate, D)
    dead = [None, np.r_[True, False, np.ones(n - 2, bool)], np.arange(n) % 5 != 3, ~np.isin(np.arange(n), [12, 16])]
    fast_calls = 0
    for k in range(120):
        p = fusion.hydrostatic + rng.normal(0, 40, n)
        valid = dead[k % 4]
        if valid is not None:
            p = np.where(valid, p, np.nan)
        variance = None if k % 2 else np.full(n, 2.0 + k % 4)
        attitude = [(0.0, 0.0), None, (0.1, -0.05), np.array([0.02, 0.03]), None][k % 5]
        for covariance in (True, False):
            kw = dict(valid=valid, variance=variance, attitude=attitude, covariance=covariance)
            before = len(fusion._one)
            got = fusion.estimate(p, **kw)
            fast_calls += len(fusion._one) == before
            _same(got, _general(fusion, p, **kw))
    assert fast_calls > 150  # most calls went through the one kernel call
    assert {entry[3] for entry in fusion._one.values()} == {True, False}  # sets with and without D


def test_the_one_call_path_refuses_what_the_general_path_refuses(vehicle):
    fusion = LateralLineFusion(vehicle)
    n = vehicle.n_modules
    p = fusion.hydrostatic.copy()
    fusion.estimate(p)  # the set is known: the next calls take the one-call path
    fusion.estimate(p, variance=fusion.default_variance.copy())
    bad = p.copy()
    bad[4] = np.nan
    with pytest.raises(ValueError, match="non-finite value at module index"):
        fusion.estimate(bad)
    with pytest.raises(ValueError, match="attitude: roll and pitch must be finite"):
        fusion.estimate(p, attitude=(np.nan, 0.0))
    var = fusion.default_variance.copy()
    var[2] = -1.0
    with pytest.raises(ValueError, match=r"variance: not a finite value >= 0 at module index \[2\]"):
        fusion.estimate(p, variance=var)
    with pytest.raises(ValueError, match=r"variance: not a finite value >= 0 at module index \[2\]"):
        fusion.estimate(p, variance=var)  # refused again: a refused input is not remembered
    assert var.tobytes() not in b"".join(fusion._one)
    with pytest.raises(ValueError, match="readings: expected"):
        fusion.estimate(np.zeros(n - 1))


def _spy_general(fusion, monkeypatch) -> list:
    """Count the calls of estimate()'s general path (fusion._estimate) from here on."""
    calls, real = [], fusion._estimate

    def spy(*a, **kw):
        calls.append(1)
        return real(*a, **kw)

    monkeypatch.setattr(fusion, "_estimate", spy)
    return calls


class _Sub(np.ndarray):
    pass


def test_the_one_call_path_is_taken_for_every_known_set_in_the_kernels_types(vehicle, monkeypatch):
    """A sample in the kernels' types (float64 and bool arrays of n, C-contiguous) goes through the
    general path once for its (valid set, variances, unobservable_ok) and then never again: the
    node's per-frame path is the one kernel call (a check that sent it back would only cost speed,
    which no other test sees)."""
    fusion = LateralLineFusion(vehicle)
    n = vehicle.n_modules
    general = _spy_general(fusion, monkeypatch)
    p = fusion.hydrostatic + np.linspace(-30.0, 30.0, n)
    dead = np.arange(n) % 5 != 3
    cases = [
        {},
        dict(attitude=None),
        dict(attitude=(0.1, -0.05)),
        dict(attitude=[0.02, 0.03]),
        dict(attitude=np.array([0.02, 0.03])),
        dict(covariance=False),
        dict(valid=np.ones(n, bool)),
        dict(valid=dead, readings=np.where(dead, p, np.nan)),
        dict(variance=np.full(n, 3.0)),
        dict(valid=dead, variance=np.full(n, 3.0), readings=np.where(dead, p, np.nan), unobservable_ok=True),
        dict(unobservable_ok=True),
    ]
    for kw in cases:
        kw = dict(kw)
        readings = kw.pop("readings", p)
        first = fusion.estimate(readings, **kw)
        before = len(general)
        for _ in range(3):
            _same(fusion.estimate(readings, **kw), first)
        assert len(general) == before, kw  # known: no call of the general path


def test_other_types_and_layouts_take_the_general_path(vehicle, monkeypatch):
    """Anything but the kernels' types goes to the general path at every call, with its results:
    a list, float32, object arrays, a strided view, an ndarray subclass, int flags, a 3-value attitude."""
    fusion = LateralLineFusion(vehicle)
    n = vehicle.n_modules
    p = fusion.hydrostatic + np.linspace(-30.0, 30.0, n)
    var = fusion.default_variance.copy()
    fusion.estimate(p)  # every set below is the default one, known
    fusion.estimate(p, valid=np.ones(n, bool), variance=var)
    want = fusion.estimate(p).wrench
    twice = np.repeat(p, 2)
    cases = [
        dict(readings=list(p)),
        dict(readings=p.astype(np.float32)),
        dict(readings=twice[::2]),
        dict(readings=p.view(_Sub)),
        dict(valid=np.ones(n, np.int8)),
        dict(valid=[True] * n),
        dict(valid=np.repeat(np.ones(n, bool), 2)[::2]),
        dict(variance=var.astype(np.float32)),
        dict(variance=np.repeat(var, 2)[::2]),
        dict(variance=list(var)),
        dict(variance=var.astype(object)),  # 8-byte items too, not float64 (nor castable to it safely)
        dict(readings=p.astype(object)),
        dict(valid=np.ones(n, bool).astype(object)),
    ]
    general = _spy_general(fusion, monkeypatch)
    for kw in cases:
        kw = dict(kw)
        readings = kw.pop("readings", p)
        for k in range(2):
            before = len(general)
            got = fusion.estimate(readings, **kw)
            assert len(general) == before + 1, (kw, k)
            np.testing.assert_allclose(got.wrench, want, rtol=1e-6, atol=1e-6)
    for attitude in ((0.1, 0.0, 0.0), 0.1):
        before = len(general)
        with pytest.raises((ValueError, TypeError)):
            fusion.estimate(p, attitude=attitude)
        assert len(general) == before + 1, attitude


def test_the_one_call_cache_holds_64_sets_then_starts_again(vehicle):
    """The one-call path remembers at most 64 (valid set, variances) entries: the 65th empties it."""
    fusion = LateralLineFusion(vehicle)
    n = vehicle.n_modules
    p = fusion.hydrostatic.copy()
    k0 = len(fusion._one)  # the sets the construction's loading calls remembered
    for k in range(64 - k0):
        fusion.estimate(p, variance=np.full(n, 1.0 + k))
    assert len(fusion._one) == 64
    fusion.estimate(p, variance=np.full(n, 100.0))
    assert len(fusion._one) == 1
    fusion.estimate(p, variance=np.full(n, 1.0))  # forgotten: remembered again
    assert len(fusion._one) == 2


def test_a_bad_variance_names_only_its_module(vehicle):
    """Variances in [0, 1) are valid; the error names the bad module alone (a refused variance is
    never a known set, so the one-call path sends it to the general path's check)."""
    fusion = LateralLineFusion(vehicle)
    n = vehicle.n_modules
    p = fusion.hydrostatic.copy()
    var = np.full(n, 0.5)
    var[3] = 0.0
    fusion.estimate(p, variance=var.copy())  # valid: accepted, and known from here on
    bad = var.copy()
    bad[7] = -1e-9
    with pytest.raises(ValueError, match=r"variance: not a finite value >= 0 at module index \[7\]$"):
        fusion.estimate(p, variance=bad)
    bad[7] = np.inf
    with pytest.raises(ValueError, match=r"variance: not a finite value >= 0 at module index \[7\]$"):
        fusion.estimate(p, variance=bad)
