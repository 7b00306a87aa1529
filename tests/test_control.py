"""Controllers: the law against an independent computation, the Lyapunov function, adaptation."""

from __future__ import annotations

import numpy as np
import pytest

from falconlfd import _kernels
from falconlfd import dynamics as dyn
from falconlfd import kinematics as kin
from falconlfd.control import Controller, ControllerError, make_controller
from falconlfd.control.laws import tracking_step
from falconlfd.errors import InputError
from falconlfd.plant import Reading
from falconlfd.sim import FalconSimulator, PayloadSchedule, SimConfig

P0 = np.array([0.005, -0.052, 0.108])
P1 = np.array([0.0, 0.05, 0.14])
Z = np.zeros(3)


def reach(t, T=2.0, p0=P0, p1=P1):
    u = min(max(t / T, 0.0), 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    sd = (30 * u**2 - 60 * u**3 + 30 * u**4) / T
    sdd = (60 * u - 180 * u**2 + 120 * u**3) / T**2
    d = p1 - p0
    return p0 + s * d, sd * d, sdd * d


def test_law_matches_the_cartesian_model():
    # tau = J^-T (M_x_hat x_ddot_r + S_x x_dot_r + G_x_hat + D_x - K_d s), computed with numpy
    rng = np.random.default_rng(0)
    P = dyn.PAPER_PARAMETERS
    for _ in range(50):
        x = P0 + rng.normal(scale=0.01, size=3)
        v = rng.normal(scale=0.05, size=3)
        x_d = x + rng.normal(scale=1e-3, size=3)
        xd_d, xdd_d = rng.normal(scale=0.05, size=3), rng.normal(size=3)
        Lam, Kd, m_hat = np.array([80.0, 100.0, 120.0]), np.array([20.0, 30.0, 40.0]), 700.0
        q, J = kin.inverse_kinematics_and_jacobian(x)
        Jd = kin.jacobian_derivative(x, v)
        e, s, tau = np.empty(3), np.empty(3), np.empty(3)
        qd = J @ v
        ed = v - xd_d
        ok, gamma = tracking_step(q, x, v, J, Jd, x_d, xd_d, xdd_d, dyn.params_vector(P), Lam, Kd,
                                  m_hat / 1000.0, 1000.0, 500.0, 0, False, 1e-3, 0.0, 3, 0.1, 0.1, qd,
                                  e, s, tau, 0.5 * (v - xd_d), 0.0, False, v - xd_d)
        assert ok and gamma == m_hat / 1000.0
        e_ref = x - x_d
        s_ref = (v - xd_d) + Lam * e_ref
        xr_d = xd_d - Lam * e_ref
        xr_dd = xdd_d - Lam * (v - xd_d)
        M, S, D, G = dyn.cartesian_model(x, v, P.with_mass(m_hat))
        F = M @ xr_dd + S @ xr_d + G + D - Kd * s_ref
        # the torque uses the raw error rate even when the adaptation's rate (ed_f) differs:
        # a low-pass inside the M_x Lambda e_dot loop shakes the replay (docs/control.md)
        np.testing.assert_allclose(tau, np.linalg.solve(J.T, F), rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(s, s_ref, atol=1e-15)
        # the consistent update law: gamma_dot = -(m_bar / k) s^T (x_ddot_r + g)
        _, g1 = tracking_step(q, x, v, J, Jd, x_d, xd_d, xdd_d, dyn.params_vector(P), Lam, Kd, 0.5, 1000.0,
                              500.0, 0, True, 1e-3, 0.0, 3, 0.1, 0.1, qd, e, s, tau, ed, 0.0, False, ed)
        expected = 0.5 - 1e-3 * (1000.0 / 500.0) * s_ref @ (xr_dd + [0.0, P.g, 0.0])
        assert g1 == pytest.approx(min(1.0, max(0.0, expected)), rel=1e-12)
        # held: unchanged; projected onto [gamma_lo, 1]
        _, g2 = tracking_step(q, x, v, J, Jd, x_d, xd_d, xdd_d, dyn.params_vector(P), Lam, Kd, 0.5, 1000.0,
                              500.0, 0, True, 1e-3, 0.0, 3, 0.1, 0.1, qd, e, s, tau, ed, 0.0, True, ed)
        assert g2 == 0.5
        _, g3 = tracking_step(q, x, v, J, Jd, x_d, xd_d, xdd_d, dyn.params_vector(P), Lam, Kd, 0.45, 1000.0,
                              1e-3, 0, True, 1e-3, 0.0, 3, 0.1, 0.1, qd, e, s, tau, ed, 0.45, False, ed)
        assert 0.45 <= g3 <= 1.0


def _replay(name, cfg, payload, T=2.0, duration=2.5, **opts):
    sim = FalconSimulator(cfg, payload=payload, seed=0)
    c = make_controller(name, params=cfg.params, dt=cfg.dt, **opts)
    r = sim.reset(P0)
    c.reset(r)
    n = int(round(duration / cfg.dt))
    qbuf, J = np.empty(3), np.empty((3, 3))
    out = {"t": np.empty(n), "x": np.empty((n, 3)), "x_d": np.empty((n, 3)), "V": np.empty(n),
           "gamma": np.empty(n), "m_true": np.empty(n)}
    for i in range(n):
        x_d, xd_d, xdd_d = reach(r.t, T)
        gamma_before = getattr(c, "gamma_hat", np.nan)
        m_true = sim.true_params.m + r.truth["payload"]
        x, v = r.truth["x"], r.truth["v"]
        lam = getattr(c, "Lambda", np.zeros(3))
        s = (v - xd_d) + lam * (x - x_d)
        _kernels.ik_jac(x[0], x[1], x[2], qbuf, J)  # M_x = c_I J^T J + m I (paper eq. 5a)
        M = cfg.params.c_I * J.T @ J + m_true * np.eye(3)
        k, m_bar = getattr(c, "k", 1.0), getattr(c, "m_bar", 1.0)
        tau = c.step(r, x_d, xd_d, xdd_d)
        gamma = getattr(c, "gamma_hat", gamma_before)  # updated from this s, used by this torque
        out["V"][i] = 0.5 * s @ M @ s + 0.5 * k * (m_true / m_bar - gamma) ** 2
        out["t"][i], out["x"][i], out["x_d"][i] = r.t, x, x_d
        out["gamma"][i], out["m_true"][i] = gamma, m_true
        r = sim.step(tau)
    return out


@pytest.mark.parametrize("dt, tol", [(2e-4, 1e-9), (1e-3, 1e-6)])
def test_lyapunov_function_never_increases_in_the_ideal_plant(dt, tol):
    # exact measurements, no friction, the 40 g toy on from the start (gamma_tilde(0) != 0)
    cfg = SimConfig.ideal(dt=dt, substeps=1)
    # the form of the stability proof: no dead zone, no rate filter, no hold at rest, the
    # tracking-error update alone (the composite term has its own argument, next test)
    out = _replay("adaptive", cfg, PayloadSchedule(initial=400.0), estimator="exact", friction="none",
                  dead_zone=0.0, rate_filter_hz=0.0, rest_speed=0.0, composite_time=0.0)
    V = out["V"]
    assert V[0] > 10.0 and V[-1] < 1e-2 * V[0]
    # V_dot = -s^T (K_d + c_d J^T J) s <= 0; at 1 kHz the zero-order hold adds O(dt^2) terms
    assert np.diff(V).max() <= tol * V[0]


def test_gamma_converges_under_persistent_excitation():
    # a circle in the x-y plane, repeated: the regressor x_ddot_r + g keeps exciting gamma
    cfg = SimConfig.ideal()
    sim = FalconSimulator(cfg, payload=PayloadSchedule(initial=300.0))
    c = make_controller("adaptive", params=cfg.params, estimator="exact", friction="none", dead_zone=0.0,
                        m_bar=972.0)
    centre = np.array([0.0, 0.0, 0.12])
    w, rad = 2 * np.pi * 0.8, 0.02

    def ref(t):
        c_, s_ = np.cos(w * t), np.sin(w * t)
        return (centre + rad * np.array([c_, s_, 0.0]), rad * w * np.array([-s_, c_, 0.0]),
                -rad * w * w * np.array([c_, s_, 0.0]))

    r = sim.reset(ref(0.0)[0])
    c.reset(r)
    err = []
    for _ in range(10000):
        r = sim.step(c.step(r, *ref(r.t)))
        err.append(abs(c.gamma_hat - (486 + 300) / 972))
    assert err[-1] < 1e-3 * (486 + 300) / 972
    assert err[-1] < 0.05 * max(err[:2000])  # converged, not just started near the truth


def test_adaptive_beats_computed_torque_in_the_realistic_plant():
    toy = PayloadSchedule.toy(40, 0.5, None)
    res = {}
    for name in ("adaptive", "computed_torque", "pd"):
        out = _replay(name, SimConfig(), toy, T=2.5, duration=3.0)
        err = np.linalg.norm(out["x"] - out["x_d"], axis=1)
        res[name] = np.sqrt(np.mean(err**2))
    assert res["adaptive"] < 0.2 * res["computed_torque"]
    assert res["adaptive"] < 0.2 * res["pd"]


def test_paper_printed_law_is_selectable_and_differs():
    cfg = SimConfig.ideal()
    a = _replay("adaptive", cfg, PayloadSchedule(initial=400.0), duration=1.0, estimator="exact",
                friction="none")
    b = _replay("adaptive", cfg, PayloadSchedule(initial=400.0), duration=1.0, estimator="exact",
                friction="none", law="paper")
    assert np.abs(a["gamma"] - b["gamma"]).max() > 1e-3


def test_computed_torque_holds_nominal_mass_and_state_is_inspectable():
    c = make_controller("computed_torque")
    sim = FalconSimulator()
    r = sim.reset(P0)
    c.reset(r)
    tau = c.step(r, P0, Z, Z)
    assert isinstance(c, Controller)
    assert c.state.m_hat == pytest.approx(486.0) and c.state.payload_g == pytest.approx(0.0)
    np.testing.assert_allclose(c.state.x, P0, atol=5e-5)  # within a tick of the truth
    np.testing.assert_array_equal(c.state.tau, tau)
    g = make_controller("gravity")
    g.reset(r)
    np.testing.assert_allclose(g.step(r), dyn.joint_torque(c.state.x, Z, Z), rtol=1e-3)


def test_friction_compensation_does_not_chatter_at_rest():
    # holding still with quantised encoders: torque steps stay far below c_s = 112
    sim = FalconSimulator()
    c = make_controller("adaptive")
    r = sim.reset(P0)
    c.reset(r)
    taus = []
    for _ in range(2000):
        tau = c.step(r, P0, Z, Z)
        taus.append(tau.copy())
        r = sim.step(tau)
    steps = np.abs(np.diff(np.array(taus[500:]), axis=0))
    assert np.sqrt(np.mean(steps**2)) < 10.0


def test_errors():
    with pytest.raises(InputError, match="unknown controller 'mpc'"):
        make_controller("mpc")
    with pytest.raises(InputError, match="controller 'pd'"):
        make_controller("pd", Lambda=3.0)
    with pytest.raises(InputError, match="gamma0 must be in"):
        make_controller("adaptive", gamma0=1.5)
    with pytest.raises(InputError, match="Lambda must be a non-negative number"):
        make_controller("adaptive", Lambda=[1.0, 2.0])
    with pytest.raises(InputError, match="update law must be"):
        make_controller("adaptive", law="other")
    with pytest.raises(InputError, match="friction compensation must be one of"):
        make_controller("adaptive", friction="magic")
    with pytest.raises(InputError, match="adaptation constant k must be positive"):
        make_controller("adaptive", k=0.0)
    with pytest.raises(InputError, match="composite_time must be a non-negative number"):
        make_controller("adaptive", composite_time=-1.0)
    with pytest.raises(InputError, match="composite update needs prediction_filter_hz > 0"):
        make_controller("adaptive", prediction_filter_hz=0.0)
    c = make_controller("adaptive")
    with pytest.raises(ControllerError, match="cannot locate the grip"):
        c.reset(Reading(t=0.0, ticks=(40000, 40000, 40000)))
    c.reset(Reading(t=0.0, ticks=tuple(int(v) for v in kin.angles_to_ticks(kin.inverse_kinematics(P0)))))
    with pytest.raises(ControllerError, match="forward kinematics failed"):
        c.step(Reading(t=0.001, ticks=(40000, -40000, 40000)), P0, Z, Z)


def _rest_then_move(rest_speed, toy_g=60.0, t_toy=0.3, t_move=1.5, T=2.0, duration=5.0):
    """The grip rests at P0 while a toy is added, then reaches P1."""
    from falconlfd.control.controllers import FLAG_HOLDING, FLAG_UNCERTAIN

    sim = FalconSimulator(SimConfig(), payload=PayloadSchedule.toy(toy_g, t_toy, None), seed=0)
    c = make_controller("adaptive", rest_speed=rest_speed)
    r = sim.reset(P0)
    c.reset(r)
    rows = []
    for _ in range(int(duration / 0.001)):
        x_d, xd_d, xdd_d = reach(r.t - t_move, T)
        tau = c.step(r, x_d, xd_d, xdd_d)
        rows.append((r.t, c.state.payload_g, c.state.payload_flags))
        r = sim.step(tau)
    t, g, f = (np.array(v) for v in zip(*rows, strict=True))
    return t, g, f, FLAG_HOLDING, FLAG_UNCERTAIN, c


def test_toy_added_at_rest_holds_says_uncertain_and_resolves_once_moving():
    t, g, f, HOLD, UNC, c = _rest_then_move(rest_speed=0.002)
    rest = (t > 0.35) & (t < 1.5)
    assert np.all(f[rest] & HOLD)
    assert np.abs(g[rest] - g[0]).max() < 1e-9  # held: not driven anywhere while resting
    assert np.any(f[rest] & UNC)  # the sag under the unseen toy flags the estimate uncertain
    assert not np.any(f[(t > 1.5) & (t < 3.0)] & 12)  # never at a bound
    moving = (t > 2.1) & (t < 3.3)
    assert not np.any(f[moving] & UNC)  # resolved once the grip had moved for resolve_time
    # and the toy is known: measured 65.2 g
    assert abs(g[-1] - 60.0) < 6.0
    assert f[-1] & UNC  # resting again at the end: flagged, since a toy could change unseen


def test_noise_monitor_keeps_torque_and_estimate_usable_under_one_tick_noise():
    toy = PayloadSchedule.toy(40, 0.5, None)
    res = {}
    for monitor in (False, True):
        sim = FalconSimulator(SimConfig(noise_ticks=1.0), payload=toy, seed=0)
        c = make_controller("adaptive", noise_monitor=monitor)
        r = sim.reset(P0)
        c.reset(r)
        taus = []
        for _ in range(3000):
            tau = c.step(r, *reach(r.t, 2.5))
            taus.append(tau.copy())
            r = sim.step(tau)
        res[monitor] = (np.sqrt(np.mean(np.diff(np.array(taus), axis=0) ** 2)), c.state.payload_g,
                        c.noise_ticks_estimate)
    # torque change per step, counts RMS: measured 68 with the monitor, about 2,000 without
    assert res[True][0] < 200.0 < res[False][0]
    assert abs(res[True][1] - 40.0) < 6.0  # measured 36.8 g (37.1 with the prediction on the FOAW rates)
    assert 0.7 < res[True][2] < 1.3  # the monitor's estimate of the 1 tick RMS
    assert res[False][2] == 0.0


def test_noise_monitor_stays_out_of_the_way_without_noise():
    sim = FalconSimulator(SimConfig(), seed=0)
    c = make_controller("adaptive")
    r = sim.reset(P0)
    c.reset(r)
    band0 = c._band0
    assert c.estimator.band > 3.0 * band0  # starts assuming noise
    for _ in range(1500):
        r = sim.step(c.step(r, *reach(r.t, 2.5)))
    assert c.noise_ticks_estimate < 0.05 and c.estimator.band == band0


@pytest.mark.parametrize("rows, hz", [(6, 10.0), (10, 20.0)])
def test_torque_prediction_reads_the_true_mass_in_the_ideal_plant(rows, hz):
    # the composite update's filtered prediction (laws.prediction_step): with exact rates and the
    # plant's own model, the mass that explains the filtered torque is the true one, through one
    # first-order stage (6 rows of filter state) or two (10 rows, the default)
    from falconlfd.control.laws import prediction_step

    cfg = SimConfig.ideal()
    sim = FalconSimulator(cfg, payload=PayloadSchedule(initial=300.0))
    c = make_controller("adaptive", params=cfg.params, estimator="exact", friction="none", composite_time=0.0)
    r = sim.reset(P0)
    c.reset(r)
    F, z, y, w = np.zeros((rows, 3)), np.empty(3), np.empty(3), np.empty(3)
    P, a, h = dyn.params_vector(cfg.params), 1.0 - np.exp(-2 * np.pi * hz * cfg.dt), cfg.dt
    implied = []
    for i in range(2000):
        x_d, xd_d, xdd_d = reach(r.t, 2.0)
        tau_prev = c.state.tau.copy()
        tau = c.step(r, x_d, xd_d, xdd_d)
        assert prediction_step(c._q, c.estimator.qd, c._v, c._J, c._Jd, xd_d, P, tau_prev, a,
                               h if i > 1 else -1.0, 0.05, F, z, y, w)
        if 0.5 < r.t < 1.5:
            implied.append((F[3] @ y) / (F[3] @ z))
        r = sim.step(tau)
    m_true = cfg.params.m + 300.0
    assert np.max(np.abs(np.array(implied) / m_true - 1.0)) < 0.01


def test_composite_update_learns_a_toy_faster_than_the_tracking_error_alone():
    # 40 g added at 0.5 s of a 2.5 s reach: the time after which the estimate stays within
    # 4 g (10 %); measured 0.25 s with the composite term, 1.86 s with the tracking error alone
    def settle(**opts):
        sim = FalconSimulator(SimConfig(), payload=PayloadSchedule.toy(40, 0.5, None), seed=0)
        c = make_controller("adaptive", **opts)
        r = sim.reset(P0)
        c.reset(r)
        t, g = [], []
        for _ in range(2500):
            r = sim.step(c.step(r, *reach(r.t, 2.5)))
            t.append(r.t)
            g.append(c.state.payload_g)
        t, g = np.array(t), np.array(g)
        bad = (t > 0.5) & (np.abs(g - 40.0) > 4.0)
        return t[bad].max() - 0.5 if bad.any() else 0.0

    assert settle() < 0.6 < settle(composite_time=0.0)


def test_a_reading_that_is_not_fresh_keeps_the_rate_estimate():
    # a reply that may be an older one (Reading.fresh False, after a re-send) has encoders
    # sampled up to a timeout before its time stamp: its ticks must not enter the rate
    import dataclasses

    sim = FalconSimulator(seed=3)
    r = sim.reset()
    c = make_controller("adaptive")
    c.reset(r)
    x0 = np.array(r.truth["x"])
    tau = np.zeros(3)
    for _ in range(50):
        r = sim.step(tau)
        tau = c.step(r, x0, np.zeros(3), np.zeros(3))
    v_before = c.state.v.copy()
    r = sim.step(tau)
    jumped = dataclasses.replace(r, ticks=tuple(int(k) + 4 for k in r.ticks), t=r.t - 0.0008)
    c.step(dataclasses.replace(jumped, fresh=False), x0, np.zeros(3), np.zeros(3))
    assert np.allclose(c.state.v, v_before, atol=1e-9)  # held, though the position moved 4 ticks
    other = make_controller("adaptive")
    other.reset(sim.reset())
    for _ in range(50):
        rr = sim.step(np.zeros(3))
        other.step(rr, x0, np.zeros(3), np.zeros(3))
    rr = sim.step(np.zeros(3))
    other.step(dataclasses.replace(rr, ticks=tuple(int(k) + 4 for k in rr.ticks), t=rr.t - 0.0008),
               x0, np.zeros(3), np.zeros(3))
    assert np.linalg.norm(other.state.v) > 0.05  # the same reading taken as fresh: a rate spike (m/s)


def _second_half_of_a_noisy_reach(noise, record, **opts):
    """Per seed (0, 1), the list of ``record(controller)`` after each step of the second half of a
    3 s reach with a 40 g toy added at 0.5 s and ``noise`` ticks RMS of encoder noise."""
    out = []
    for seed in (0, 1):
        toy = PayloadSchedule.toy(40, 0.5, None)
        sim = FalconSimulator(SimConfig(noise_ticks=noise), payload=toy, seed=seed)
        c = make_controller("adaptive", **opts)
        r = sim.reset(P0)
        c.reset(r)
        rec = []
        for i in range(3000):
            r = sim.step(c.step(r, *reach(r.t, 3.0)))
            if i >= 1500:
                rec.append(record(c))
        out.append(rec)
    return out


def test_second_order_prediction_filter_cuts_the_prediction_errors_noise():
    # 40 g toy, 0.5 tick RMS encoder noise: the composite term's prediction error (grams) changes
    # less from one sample to the next through two 20 Hz stages than through one 10 Hz stage (same
    # low-frequency lag), on the FOAW's rates this was measured on; measured 1.59 / 0.64 g against
    # 2.35 / 4.77 g RMS on seeds 0 / 1
    from falconlfd.units import GRAMS_PER_MASS_UNIT

    def eps(c):
        F = c._F
        return float(np.sum(c._w * F[3] * (c.m_hat * c._z - c._y))) / float(F[3] @ F[3]) * GRAMS_PER_MASS_UNIT

    def step_noise(**opts):
        runs = _second_half_of_a_noisy_reach(0.5, eps, prediction_rates="estimator", **opts)
        d = [np.diff(e) for e in runs]
        return float(np.sqrt(np.mean(np.square(np.concatenate(d)))))

    assert step_noise(prediction_filter_hz=20.0) < 0.6 * step_noise(prediction_filter_order=1,
                                                                    prediction_filter_hz=10.0)


def test_difference_rates_in_the_prediction_cut_the_estimates_wander_at_one_tick():
    # 40 g toy, 1 tick RMS encoder noise, the second half of a 3 s reach: the toy estimate's RMS
    # error (g) with the prediction on the encoders' difference rates through two 25 Hz stages (the
    # default) against the FOAW's rates through two 20 Hz stages (before); measured 2.39 against
    # 5.91 g on seeds 0 and 1 (the FOAW's window and lag, wider on noise, read as grams)
    def wander(**opts):
        err = _second_half_of_a_noisy_reach(1.0, lambda c: c.state.payload_g - 40.0, **opts)
        return float(np.sqrt(np.mean(np.square(np.concatenate(err)))))

    assert wander() < 0.6 * wander(prediction_rates="estimator", prediction_filter_hz=20.0)


def test_noise_band_grows_with_the_noise_squared():
    # FOAW band (3 + n) n ticks for n ticks RMS of estimated noise: 1.75 ticks at 0.5 tick (was
    # 4 n = 2: its lag biased the estimate on the independent plant), 4 at 1 tick (as before)
    from falconlfd.control.controllers import _FLICKER_NOISE, _FLICKER_SHARE

    c = make_controller("adaptive")
    for n, band in ((0.0, 1.0), (0.25, 1.0), (0.5, 1.75), (1.0, 4.0)):
        c._flicker = float(np.interp(n, _FLICKER_NOISE, _FLICKER_SHARE))
        c._set_band()
        assert c.estimator.band / c._band0 == pytest.approx(band)
    with pytest.raises(InputError, match="prediction_filter_order must be 1 or 2"):
        make_controller("adaptive", prediction_filter_order=3)
    with pytest.raises(InputError, match="prediction_rates must be one of difference, estimator"):
        make_controller("adaptive", prediction_rates="foaw")
