"""Control laws: regressors, signs, and convergence with no background flow and no noise."""

import math

import numpy as np
import pytest

from ll_control.core.controllers import (
    BASELINE_PARAMETERS,
    PdGains,
    RiseGains,
    baseline_regressor,
    desired_body_velocity,
    make_controller,
    rigid_body_regressor,
)
from ll_control.core.trajectory import Reference, SineSway
from ll_experiment.loop import run_offline
from ll_experiment.scenario import Scenario

QUIET = dict(noise_std=0.0, bias_std=0.0, resolution=0.0)


def test_regressors_reproduce_the_model():
    rng = np.random.default_rng(0)
    m, Iz, Xu, Yv, Nr = 16.0, 2.27, 0.52, 1.97, 0.0021
    for _ in range(20):
        nu, nud = rng.normal(size=3), rng.normal(size=3)
        u, v, _ = nu
        M_rb, C_rb = np.diag([m, m, Iz]), np.array([[0, 0, -m * v], [0, 0, m * u], [m * v, -m * u, 0]])
        np.testing.assert_allclose(rigid_body_regressor(nu, nud) @ [m, Iz], M_rb @ nud + C_rb @ nu, atol=1e-12)
        theta = np.array([m, Iz, Xu, Yv, Nr, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
        np.testing.assert_allclose(
            baseline_regressor(nu, nud) @ theta, _oracle_baseline_model(theta, nu, nud), atol=1e-12
        )
    assert len(BASELINE_PARAMETERS) == 11


def test_desired_body_velocity_matches_finite_difference():
    # a reference moving in x and y and turning (the letter's moves in x only)
    rot = Reference(np.array([0.2, -0.1, 0.3]), np.array([0.3, -0.2, 0.4]), np.array([0.1, 0.05, -0.02]))
    nu, nud = desired_body_velocity(rot)
    h = 1e-6
    shift = lambda dt: Reference(rot.eta + dt * rot.eta_dot, rot.eta_dot + dt * rot.eta_ddot, rot.eta_ddot)
    num = (desired_body_velocity(shift(h))[0] - desired_body_velocity(shift(-h))[0]) / (2 * h)
    np.testing.assert_allclose(nud, num, atol=1e-6)


def test_feedback_pushes_towards_the_reference(vehicle):
    ref = Reference(np.array([1.0, 0.0, math.pi / 2]), np.zeros(3), np.zeros(3))
    eta, nu = np.array([0.0, 0.0, math.pi / 2]), np.zeros(3)
    for name in ("rise_ll", "rise_baseline", "pd_ll"):
        c = make_controller(name, vehicle, 0.01)
        tau = c.update(ref, eta, nu, np.zeros(3)).tau
        # the target is east; heading north, east is starboard (-y of base_link)
        assert tau[1] < 0 and abs(tau[0]) < 1e-9


def test_lateral_line_wrench_is_cancelled_and_baseline_ignores_it(vehicle):
    ref = Reference(np.array([0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    ll = np.array([0.0, 5.0, 0.3])
    for name, sign in (("rise_ll", -1.0), ("pd_ll", -1.0)):
        c = make_controller(name, vehicle, 0.01)
        np.testing.assert_allclose(c.update(ref, np.zeros(3), np.zeros(3), ll).tau, sign * ll)
    c = make_controller("rise_baseline", vehicle, 0.01)
    np.testing.assert_allclose(c.update(ref, np.zeros(3), np.zeros(3), None).tau, 0.0)
    with pytest.raises(ValueError, match="needs the lateral-line"):
        make_controller("rise_ll", vehicle, 0.01).update(ref, np.zeros(3), np.zeros(3), None)


def test_invalid_settings_are_refused(vehicle):
    with pytest.raises(ValueError, match="unknown controller 'mpc'"):
        make_controller("mpc", vehicle, 0.01)
    from ll_control.core.controllers import ControllerSettings

    with pytest.raises(ValueError, match="K_s"):
        make_controller("rise_ll", vehicle, 0.01, ControllerSettings(rise=RiseGains(K_s=-1.0)))
    with pytest.raises(ValueError, match="K_p"):
        make_controller("pd_ll", vehicle, 0.01, ControllerSettings(pd=PdGains(K_p=(1.0, float("nan"), 1.0))))
    with pytest.raises(ValueError, match="half_period"):
        SineSway(half_period=0.0)


def test_pd_is_pd_ll_without_the_lateral_line(vehicle):
    """pd and pd_ll differ by the lateral-line wrench exactly, and only pd_ll needs it."""
    pd, pd_ll = make_controller("pd", vehicle, 0.01), make_controller("pd_ll", vehicle, 0.01)
    assert not pd.uses_lateral_line and pd_ll.uses_lateral_line
    ref, eta, nu, w = (
        SineSway()(1.3),
        np.array([0.2, 0.05, 1.4]),
        np.array([0.1, -0.2, 0.05]),
        np.array([1.0, -4.0, 0.3]),
    )
    np.testing.assert_array_equal(pd.update(ref, eta, nu, None).tau - w, pd_ll.update(ref, eta, nu, w).tau)
    with pytest.raises(ValueError, match="lateral-line wrench"):
        pd_ll.update(ref, eta, nu, None)


def test_the_default_gains_are_the_letters_and_the_readmes(vehicle):
    """RISE: K_s = 25, alpha = beta = Gamma = 1 (letter Sec. IV); PD: critically damped at
    0.5 rad/s on the rigid body (docs/decisions.md); the baseline's drag is linearised at the peak speed of
    eta_d (pi/10 m/s)."""
    from ll_control.core.controllers import ControllerSettings, pd_gains_for_bandwidth

    assert RiseGains() == RiseGains(K_s=25.0, alpha=1.0, beta=1.0, Gamma=1.0)
    np.testing.assert_allclose(PdGains().K_p, pd_gains_for_bandwidth(vehicle, 0.5).K_p, rtol=1e-3)
    np.testing.assert_allclose(PdGains().K_d, pd_gains_for_bandwidth(vehicle, 0.5).K_d, rtol=1e-3)
    m, Iz, w = vehicle.mass, vehicle.inertia_z, 1.3
    g = pd_gains_for_bandwidth(vehicle, w, zeta=0.7)
    np.testing.assert_allclose(g.K_p, [m * w**2, m * w**2, Iz * w**2])
    np.testing.assert_allclose(g.K_d, [2 * 0.7 * m * w, 2 * 0.7 * m * w, 2 * 0.7 * Iz * w])
    traj = SineSway()
    peak = max(abs(traj(t).eta_dot[0]) for t in np.linspace(0, 20, 2001))
    assert ControllerSettings().nominal_speed == pytest.approx(peak, rel=1e-9)


def test_gains_and_periods_are_validated(vehicle):
    from ll_control.core.controllers import pd_gains_for_bandwidth

    for dt in (0.0, -0.01, math.nan):
        with pytest.raises(ValueError, match="control period"):
            make_controller("rise_ll", vehicle, dt)
    PdGains(K_p=(0.0, 0.0, 0.0), K_d=(0.0, 0.0, 0.0)).validate()  # zero gains are allowed
    for bad in ((-1.0, 4.0, 0.5), (4.0, math.inf, 0.5), (4.0, 4.0), (4.0, 4.0, 0.5, 1.0)):
        with pytest.raises(ValueError, match=r"pd_kp \(pd.K_p\)"):
            make_controller(
                "pd_ll",
                vehicle,
                0.01,
                __import__("ll_control.core.controllers", fromlist=["x"]).ControllerSettings(pd=PdGains(K_p=bad)),
            )
    for w, z in ((0.0, 1.0), (-1.0, 1.0), (1.0, 0.0), (1.0, -0.5)):
        with pytest.raises(ValueError, match="omega_n and zeta"):
            pd_gains_for_bandwidth(vehicle, w, z)


def test_pd_needs_no_lateral_line_and_pd_ll_needs_it(vehicle):
    from ll_control.core.controllers import CONTROLLERS

    assert not CONTROLLERS["pd"].uses_lateral_line and CONTROLLERS["pd_ll"].uses_lateral_line
    ref = Reference(np.array([0.5, 0.0, math.pi / 2]), np.zeros(3), np.zeros(3))
    eta, nu = np.array([0.0, 0.0, math.pi / 2]), np.zeros(3)
    pd = make_controller("pd", vehicle, 0.01)
    np.testing.assert_array_equal(pd.update(ref, eta, nu, None).tau, pd.update(ref, eta, nu, np.ones(3)).tau)
    with pytest.raises(ValueError, match="lateral-line wrench"):
        make_controller("pd_ll", vehicle, 0.01).update(ref, eta, nu, None)


def test_the_baselines_a_priori_model(vehicle):
    """theta0: the letter's inertia and added mass, zero linear damping, and the textbook quadratic
    drag: surge 1/2 rho C_x pi R^2, sway the cross-flow drag k 1/2 rho D L C_D(Re), yaw its strip
    integral k 1/2 rho D C_D int |x|^3 dx (numerically here), C_D at Re = U D / nu (White)."""
    from ll_control.core.controllers import ControllerSettings, nominal_damping
    from ll_description.core.physics import white_drag_coefficient

    U = 0.25
    Re = U * vehicle.diameter / vehicle.nu_water
    k = vehicle.crossflow_drag_factor * 0.5 * vehicle.rho * vehicle.diameter * float(white_drag_coefficient(Re))
    x = np.linspace(-vehicle.length / 2, vehicle.length / 2, 200001)
    strip = float(np.trapezoid(np.abs(x) ** 3, x))
    expected = [
        0.5 * vehicle.rho * vehicle.surge_drag_coefficient * math.pi * vehicle.radius**2,
        k * vehicle.length,
        k * strip,
    ]
    np.testing.assert_allclose(nominal_damping(vehicle, U), expected, rtol=1e-6)
    for bad in (0.0, -0.1, math.nan):
        with pytest.raises(ValueError, match="nominal_speed"):
            nominal_damping(vehicle, bad)
    b = make_controller("rise_baseline", vehicle, 0.01)
    s = ControllerSettings()
    np.testing.assert_array_equal(
        b.theta[:5], [vehicle.mass, vehicle.inertia_z, vehicle.X_udot, vehicle.Y_vdot, vehicle.N_rdot]
    )
    np.testing.assert_array_equal(b.theta[5:8], 0.0)
    np.testing.assert_array_equal(b.theta[8:], nominal_damping(vehicle, s.nominal_speed))
    zero = make_controller("rise_baseline", vehicle, 0.01, ControllerSettings(baseline_nominal_damping=False))
    np.testing.assert_array_equal(zero.theta[8:], 0.0)


def test_rise_gains_are_validated():
    for bad in (
        {"beta": -1.0},
        {"Gamma": -0.1},
        {"K_s": 0.0},
        {"alpha": 0.0},
        {"K_s": -3.0},
        {"alpha": math.nan},
        {"beta": math.inf},
    ):
        with pytest.raises(ValueError, match="RISE gain"):
            RiseGains(**bad).validate()
    RiseGains(K_s=0.5, alpha=0.5, beta=0.0, Gamma=0.0).validate()  # beta, Gamma may be 0; K_s, alpha small


def test_two_rise_steps_are_eq_8_and_9(vehicle):
    """tau = Y theta + J^T (K_s s + integral) - tau_ll (eq. 7/8), then the integral grows by
    dt (K_s s + beta sgn s) and theta by dt Gamma Y^T J^T s (eq. 9, forward Euler); PD's output s is 0."""
    from ll_control.core.controllers import ControllerSettings, tracking_error
    from ll_description.core.frames import J

    g = RiseGains(K_s=20.0, alpha=2.0, beta=3.0, Gamma=0.5)
    dt = 0.02
    c = make_controller("rise_ll", vehicle, dt, ControllerSettings(rise=g))
    ref = Reference(np.array([0.3, -0.2, 1.2]), np.array([0.1, 0.05, 0.02]), np.array([0.01, -0.02, 0.0]))
    eta, nu, tau_ll = np.array([0.25, -0.1, 1.0]), np.array([0.05, -0.02, 0.01]), np.array([1.0, -2.0, 0.3])
    theta, integral = np.array([vehicle.mass, vehicle.inertia_z]), np.zeros(3)
    Y = rigid_body_regressor(*desired_body_velocity(ref))
    for _ in range(2):
        e, e_dot = tracking_error(ref, eta, nu)
        s = e_dot + g.alpha * e
        Jt = J(float(eta[2])).T
        out = c.update(ref, eta, nu, tau_ll)
        np.testing.assert_allclose(out.tau, Y @ theta + Jt @ (g.K_s * s + integral) - tau_ll, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.s, s, rtol=1e-12)
        integral = integral + dt * (g.K_s * s + g.beta * np.sign(s))
        theta = theta + dt * g.Gamma * (Y.T @ (Jt @ s))
        np.testing.assert_allclose(c.integral, integral, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(c.theta, theta, rtol=1e-12)
    pd = make_controller("pd", vehicle, dt).update(ref, eta, nu, None)
    np.testing.assert_array_equal(pd.s, np.zeros(3))


def _R(psi):
    """The oracle's rotation body -> world (eq. 1b), written out."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _oracle_error(ref, eta, nu):
    e = ref.eta - eta
    e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
    return e, ref.eta_dot - _R(eta[2]) @ nu


def _oracle_baseline_model(theta, nu, nud):
    """(M_RB + M_A) nu_dot + (C_RB + C_A)(nu) nu + D_l nu + D_q |nu| nu (eq. 3) from its matrices."""
    m, Iz, Xu, Yv, Nr, Xl, Yl, Nl, Xq, Yq, Nq = theta
    u, v, r = nu
    M = np.diag([m + Xu, m + Yv, Iz + Nr])
    C_RB = np.array([[0, 0, -m * v], [0, 0, m * u], [m * v, -m * u, 0]])
    C_A = np.array([[0, 0, -Yv * v], [0, 0, Xu * u], [Yv * v, -Xu * u, 0]])
    return M @ nud + (C_RB + C_A) @ nu + np.array([Xl, Yl, Nl]) * nu + np.array([Xq, Yq, Nq]) * np.abs(nu) * nu


def _oracle_Y(theta_size, nu, nud):
    """The regressor as the model's derivative in theta (the model is linear in theta); the rigid
    body's theta = [m, I_z] is the first two of eq. 3's with the rest zero."""
    pad = np.zeros(11 - theta_size)
    return np.column_stack(
        [_oracle_baseline_model(np.r_[np.eye(theta_size)[q], pad], nu, nud) for q in range(theta_size)]
    )


def _random_reference(rng):
    return Reference(rng.uniform(-2, 2, 3), rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.3, 0.3, 3))


@pytest.mark.parametrize("name", ["pd", "pd_ll"])
def test_pd_is_its_equation_at_any_heading_with_a_gain_per_axis(vehicle, name):
    """tau = J(psi)^T (K_p e + K_d e_dot) [- tau_ll], e_dot = eta_d_dot - J(psi) nu, at random
    headings, references and states, every gain different (the letter's run heads north with
    equal gains in x and y, where index and sign errors cancel), against the oracle above."""
    from ll_control.core.controllers import ControllerSettings

    rng = np.random.default_rng(11)
    for _ in range(30):
        Kp, Kd = tuple(rng.uniform(0.5, 9.0, 3)), tuple(rng.uniform(0.5, 9.0, 3))
        c = make_controller(name, vehicle, 0.01, ControllerSettings(pd=PdGains(K_p=Kp, K_d=Kd)))
        ref, eta, nu = _random_reference(rng), rng.uniform(-3, 3, 3), rng.uniform(-0.5, 0.5, 3)
        tau_ll = rng.normal(size=3)
        e, e_dot = _oracle_error(ref, eta, nu)
        want = _R(eta[2]).T @ (np.array(Kp) * e + np.array(Kd) * e_dot) - (tau_ll if name == "pd_ll" else 0.0)
        out = c.update(ref, eta, nu, tau_ll)
        np.testing.assert_allclose(out.tau, want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.eta_tilde, e, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(out.s, np.zeros(3))


@pytest.mark.parametrize("name", ["rise_ll", "rise_baseline"])
def test_rise_is_eq_8_and_9_at_any_heading_step_after_step(vehicle, name):
    """Eq. 8-9 against the oracle over five periods of a moving reference at random headings,
    random gains and a random theta_hat: s = e_dot + alpha e, tau = Y(nu_d, nu_d_dot) theta +
    J^T (K_s s + int) [- tau_ll], int += dt (K_s s + beta sgn s), theta += dt Gamma Y^T J^T s;
    nu_d = J(psi_d)^T eta_d_dot, nu_d_dot = J(psi_d)^T eta_d_ddot + d/dt(J(psi_d)^T) eta_d_dot;
    Y from eq. 3's matrices (rise_baseline: all eleven parameters)."""
    from ll_control.core.controllers import ControllerSettings

    rng = np.random.default_rng(5)
    for _ in range(6):
        g = RiseGains(*rng.uniform([5.0, 0.5, 0.5, 0.2], [40.0, 3.0, 4.0, 2.0]))
        dt = rng.uniform(0.005, 0.05)
        c = make_controller(name, vehicle, dt, ControllerSettings(rise=g))
        c.theta = rng.uniform(0.5, 20.0, c.theta.size)
        theta, integral = c.theta.copy(), np.zeros(3)
        for _ in range(5):
            ref, eta, nu = _random_reference(rng), rng.uniform(-3, 3, 3), rng.normal(0, 0.4, 3)
            tau_ll = rng.normal(size=3)
            e, e_dot = _oracle_error(ref, eta, nu)
            s = e_dot + g.alpha * e
            psi_d, r_d = ref.eta[2], ref.eta_dot[2]
            c_d, s_d = math.cos(psi_d), math.sin(psi_d)
            dRt = r_d * np.array([[-s_d, c_d, 0.0], [-c_d, -s_d, 0.0], [0.0, 0.0, 0.0]])
            nu_d = _R(psi_d).T @ ref.eta_dot
            nu_d_dot = _R(psi_d).T @ ref.eta_ddot + dRt @ ref.eta_dot
            Y = _oracle_Y(theta.size, nu_d, nu_d_dot)
            Jt = _R(eta[2]).T
            want = Y @ theta + Jt @ (g.K_s * s + integral) - (tau_ll if name == "rise_ll" else 0.0)
            out = c.update(ref, eta, nu, tau_ll)
            np.testing.assert_allclose(out.tau, want, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(out.s, s, rtol=1e-12, atol=1e-12)
            integral = integral + dt * (g.K_s * s + g.beta * np.sign(s))
            theta = theta + dt * g.Gamma * (Y.T @ (Jt @ s))
            np.testing.assert_allclose(c.integral, integral, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(c.theta, theta, rtol=1e-12, atol=1e-12)


def test_the_laws_functions_take_a_batch_row_by_row(vehicle):
    """desired_body_velocity, tracking_error, the regressors and a law's update on (N, 3) rows are
    each row alone, the batch's shape kept (N = 5)."""
    from ll_control.core.controllers import tracking_error

    rng = np.random.default_rng(3)
    N = 5
    refs = [_random_reference(rng) for _ in range(N)]
    batch = Reference(*(np.array([getattr(r, f) for r in refs]) for f in Reference._fields))
    eta, nu, tau_ll = rng.uniform(-3, 3, (N, 3)), rng.normal(0, 0.4, (N, 3)), rng.normal(size=(N, 3))
    nd, ndd = desired_body_velocity(batch)
    e, e_dot = tracking_error(batch, eta, nu)
    assert nd.shape == ndd.shape == e.shape == e_dot.shape == (N, 3)
    Yr, Yb = rigid_body_regressor(nd, ndd), baseline_regressor(nd, ndd)
    assert Yr.shape == (N, 3, 2) and Yb.shape == (N, 3, 11)
    for i in range(N):
        one_nd, one_ndd = desired_body_velocity(refs[i])
        assert one_nd.shape == (3,)
        np.testing.assert_array_equal(nd[i], one_nd)
        np.testing.assert_array_equal(ndd[i], one_ndd)
        for got, want in zip((e[i], e_dot[i]), tracking_error(refs[i], eta[i], nu[i])):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(Yr[i], rigid_body_regressor(one_nd, one_ndd))
        np.testing.assert_array_equal(Yb[i], baseline_regressor(one_nd, one_ndd))
    for name in ("rise_baseline", "pd_ll"):
        rows = make_controller(name, vehicle, 0.01).update(batch, eta, nu, tau_ll)
        assert rows.tau.shape == (N, 3)
        for i in range(N):
            one = make_controller(name, vehicle, 0.01).update(refs[i], eta[i], nu[i], tau_ll[i])
            for got, want in zip(rows, one):
                np.testing.assert_array_equal(got[i], want)


def test_every_gain_is_accepted_at_its_bounds_and_refused_beyond(vehicle):
    """The declared bounds are the checked ones: each number of the controller settings (the
    gains' groups included) is accepted at its lower and upper bound and refused just beyond,
    by the settings' validate and by make_controller."""
    from ll_control.core.controllers import ControllerSettings
    from ll_description.core import settings

    specs = [s for s in settings.specs(ControllerSettings) if s.setting.lo is not None]
    assert {s.name for s in specs} >= {"K_s", "alpha", "beta", "Gamma", "pd_kp", "pd_kd", "nominal_speed"}
    for s in specs:
        lo, hi = s.setting.lo, s.setting.hi
        for value, ok in ((lo, True), (hi, True), (lo - max(abs(lo), 1.0) * 1e-9, False), (hi * (1 + 1e-9), False)):
            v = [value] * s.setting.length if s.setting.length else value
            cfg = settings.build(ControllerSettings, {s.name: v})
            if ok:
                cfg.validate()
                make_controller("rise_baseline", vehicle, 0.01, cfg)
            else:
                with pytest.raises(ValueError, match=s.name):
                    cfg.validate()
                with pytest.raises(ValueError, match=s.name):
                    make_controller("rise_baseline", vehicle, 0.01, cfg)


# The closed-loop runs last (the analytic cases above first; scripts/mutation stops at the first failure).
@pytest.mark.parametrize("name", ["rise_ll", "rise_baseline", "pd_ll"])
def test_all_three_converge_to_a_setpoint_without_flow_or_noise(name):
    """Still water, perfect sensors, a setpoint 0.5 m away: every law regulates to it (the letter,
    Sec. V: PD reaches a setpoint, though it only bounds a tracking error)."""
    sc = Scenario(
        duration=40.0, flow="none", sensor_overrides=QUIET, trajectory=SineSway(amplitude=0.0), start="rest"
    ).with_()
    sc = sc.with_(initial_override=(0.5, -0.3, math.pi / 2 + 0.2, 0.0, 0.0, 0.0))
    rec = run_offline(name, sc)
    final = np.abs(rec["eta_d"][-1] - rec["eta"][-1])
    assert final.max() < 2e-3, final


@pytest.mark.parametrize("name", ["rise_ll", "rise_baseline"])
def test_robust_laws_track_the_sine_without_flow(name):
    rec = run_offline(name, Scenario(duration=40.0, flow="none", sensor_overrides=QUIET))
    e = np.hypot(*(rec["eta_d"][-1000:, :2] - rec["eta"][-1000:, :2]).T)
    assert e.max() < 5e-3


def test_the_laws_state_rows_are_new_arrays_as_broadcasting_makes_them():
    """_state_rows (one vehicle's state as a row without numpy's broadcasting) against
    np.array(np.broadcast_to(...)), the expression it stands for: the same values, dtype, shape and
    layout, and always a new array, since the law advances it in place (a view would advance the
    controller's state at construction and in the period the supervisor only looks ahead)."""
    from ll_control.core.controllers import _state_rows

    rng = np.random.default_rng(3)
    cases = [rng.normal(size=k) for k in (2, 3, 7)]
    cases += [np.arange(3), np.arange(4.0)[::2], rng.normal(size=(1, 3)), rng.normal(size=(4, 3))]
    cases += [rng.normal(size=(1, 5))[0], np.array([-0.0, np.nan, np.inf])]
    for x in cases:
        for N in (1, 4):
            if np.ndim(x) == 2 and x.shape[0] not in (1, N):
                continue
            want = np.array(np.broadcast_to(x, (N, np.shape(x)[-1])))
            got = _state_rows(x, N)
            assert got.shape == want.shape and got.dtype == want.dtype
            assert (
                got.flags.c_contiguous == want.flags.c_contiguous and got.flags.f_contiguous == want.flags.f_contiguous
            )
            assert not np.shares_memory(got, x)
            np.testing.assert_array_equal(got, want)
            assert np.array_equal(np.signbit(got), np.signbit(want))
