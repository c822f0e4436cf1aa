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


def letter_run(duration=20.0, **sensor):
    """Samples of the letter's scenario (rise_ll) with the given sensor settings."""
    from lltools.experiment import Scenario, run_offline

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
    from ll_sim.core.flow import make_flow
    from ll_sim.core.simulator import Simulator
    from lltools.experiment import Scenario, run_offline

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
