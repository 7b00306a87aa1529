"""Smoothing splines, automatic smoothing, fit_trajectory and Trajectory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from falconlfd import kinematics as kin
from falconlfd.demonstration import Demonstration
from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.errors import InputError
from falconlfd.fitting import (
    GapError,
    NoMotionError,
    SmoothingSpec,
    _reinsch,
    difference_noise_std,
    encoder_noise_std,
    fit_trajectory,
    gcv_score,
    lam_from_p,
    p_from_lam,
    parse_smoothing,
    smoothing_spline,
)
from falconlfd.fitting._joint import joint_space
from falconlfd.fitting._spline import _Problem
from falconlfd.trajectory import Trajectory

PAPER_START = (0.005, -0.052, 0.108)
PAPER_END = (0.0, 0.05, 0.14)


def _data(n=400, seed=0, noise=1e-3, jitter=2e-4):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 1000.0 + rng.uniform(-jitter, jitter, n)
    Y = np.c_[np.sin(2 * np.pi * 3 * t), np.cos(2 * np.pi * t)] + noise * rng.standard_normal((n, 2))
    return t, Y


def _dense_influence(t, lam):
    """A(lam) column by column: the fit of each unit vector (small n only)."""
    n = t.shape[0]
    return smoothing_spline(t, np.eye(n), f"lambda={lam}").g


@pytest.fixture(scope="module")
def paper_demo():
    reach = MinimumJerkReach(PAPER_START, PAPER_END, 1.5, t_start=0.5, seed=3)
    demo, truth = scripted_demonstration(reach, seed=4)
    return reach, demo, truth


# ------------------------------------------------------------------ the spline itself
@pytest.mark.parametrize("lam", [1e-9, 1e-6, 1e-4, 1e-2])
def test_fixed_lambda_matches_scipy(lam):
    from scipy.interpolate import make_smoothing_spline

    t, Y = _data()
    s = smoothing_spline(t, Y, SmoothingSpec.from_lambda(lam))
    ref = make_smoothing_spline(t, Y, lam=lam)
    tq = np.linspace(t[0], t[-1], 2001)
    for nu, rtol in ((0, 1e-8), (1, 1e-7), (2, 1e-6)):
        np.testing.assert_allclose(s(tq, nu), ref(tq, nu), rtol=0, atol=rtol * np.abs(ref(tq, nu)).max())


def test_derivatives_are_derivatives_of_the_spline():
    t, Y = _data(seed=1)
    s = smoothing_spline(t, Y, "lambda=1e-6")
    tq = np.linspace(t[1], t[-2], 500)
    h = 1e-6
    np.testing.assert_allclose(s(tq, 1), (s(tq + h) - s(tq - h)) / (2 * h), rtol=0, atol=1e-5)
    # f''' jumps at the knots, so the central difference of f' is only good to O(h)
    np.testing.assert_allclose(s(tq, 2), (s(tq + h, 1) - s(tq - h, 1)) / (2 * h), rtol=0, atol=1e-2)
    # natural ends, linear continuation outside
    np.testing.assert_allclose(s.M[[0, -1]], 0.0)
    out = s(np.array([t[0] - 0.01, t[-1] + 0.01]), 2)
    np.testing.assert_allclose(out, 0.0)
    lo = s(np.array([t[0] - 0.01]))[0]
    np.testing.assert_allclose(lo, s(t[:1])[0] - 0.01 * s(t[:1], 1)[0], rtol=1e-12, atol=1e-12)


def test_trace_is_exact_against_the_dense_influence_matrix():
    t, _ = _data(n=60, seed=2)
    for lam in (1e-8, 1e-6, 1e-3):
        A = _dense_influence(t, lam)
        prob = _Problem(t, np.zeros((60, 1)))
        _, tr = prob.solve(lam / prob.hbar ** 3)
        assert tr[0] == pytest.approx(60 - np.trace(A), rel=1e-9)


def test_gcv_minimum_matches_brute_force():
    t, Y = _data(n=120, seed=3, noise=2e-2)
    y = Y[:, 0]
    lams = np.logspace(-9, -2, 141)
    V = []
    for lam in lams:
        A = _dense_influence(t, lam)
        r = y - A @ y
        V.append(120 * r @ r / (120 - np.trace(A)) ** 2)
    V = np.array(V)
    s = smoothing_spline(t, y, "gcv")
    assert s.criterion == "gcv" and not s.at_bound[0]
    np.testing.assert_allclose(gcv_score(t, y, lams[[10, 70]]), V[[10, 70]], rtol=1e-8)
    assert s.gcv[0] <= V.min() * (1 + 1e-6)
    assert abs(math.log10(s.lam[0]) - math.log10(lams[np.argmin(V)])) < 0.06


def test_gcv_agrees_with_scipy_where_scipy_resolves_lambda():
    from scipy.interpolate import make_smoothing_spline

    rng = np.random.default_rng(5)
    t = np.sort(rng.uniform(0, 4, 300))
    y = np.sin(t) + 0.1 * rng.standard_normal(300)
    ours = smoothing_spline(t, y, "gcv")
    ref = make_smoothing_spline(t, y)
    assert np.abs(ours(t) - ref(t)).max() < 0.01 * 0.1
    # scipy's lambda, read back from its curve: residual = lambda Q gamma
    lam_ref = _lambda_of_curve(t, y, ref)
    assert abs(math.log10(lam_ref / ours.lam[0])) < 0.1
    assert ours.gcv[0] <= float(gcv_score(t, y, lam_ref)) * (1 + 1e-9)


def _lambda_of_curve(t, y, spl):
    n = t.shape[0]
    hbar = (t[-1] - t[0]) / (n - 1)
    al, be, ga = _reinsch.structure(np.diff(t) / hbar)[5:]
    gam = spl(t, 2)[1:-1]
    Qg = np.zeros(n)
    Qg[:-2] += al * gam
    Qg[1:-1] += be * gam
    Qg[2:] += ga * gam
    Qg /= hbar
    r = y - spl(t)
    return float(r @ Qg / (Qg @ Qg))


def test_discrepancy_matches_the_noise_level():
    t, Y = _data(n=2000, seed=6, noise=2e-3)
    s = smoothing_spline(t, Y, noise_std=2e-3)
    assert s.criterion == "discrepancy"
    prob = _Problem(t, Y)
    for c in range(2):
        rss, tr = prob.solve(s.mu[c], [c])
        assert math.sqrt(rss[0] / tr[0]) == pytest.approx(2e-3, rel=1e-3)
    # without a noise level, auto is GCV; an explicit noise in the spec wins
    assert smoothing_spline(t, Y).criterion == "gcv"
    s2 = smoothing_spline(t, Y, "noise=4e-3", noise_std=2e-3)
    assert np.all(s2.lam > s.lam)


def test_compiled_kernel_equals_plain_python():
    if not _reinsch.JIT:
        pytest.skip("numba not installed: only the plain-Python kernel exists")
    t, Y = _data(n=200, seed=7)
    prob = _Problem(t, Y)
    mu = np.array([123.0, 4.5e3])  # each column at its own mu
    outs = []
    for fn in (_reinsch.solve_columns, _reinsch.solve_columns.py_func):
        G = np.empty((198, 2))
        RES = np.empty((200, 2))
        rss, tr = np.empty(2), np.empty(2)
        ok = fn(*prob.bands, prob.QtY, mu, True, G, RES, rss, tr, *(np.empty((198, 2)) for _ in range(3)))
        outs.append((ok, tr, G, RES, rss))
    assert outs[0][0] and outs[1][0]
    for a, b in zip(outs[0][1:], outs[1][1:], strict=True):  # norm-wise: LLVM and CPython may round apart
        assert np.linalg.norm(a - b) <= 1e-12 * np.linalg.norm(b)
    # a column at its own mu is the same as that column alone
    for c in range(2):
        rss1, tr1 = prob.solve(mu[c], [c])
        assert rss1[0] == pytest.approx(outs[0][4][c], rel=1e-12)
        assert tr1[0] == pytest.approx(outs[0][1][c], rel=1e-12)


def test_lapack_fallback_equals_the_kernel():
    t, Y = _data(n=300, seed=8)
    Y = np.c_[Y, Y[:, 0] ** 2]
    prob = _Problem(t, Y)
    for mu in (np.array([50.0, 50.0, 50.0]), np.array([3.0, 4e4, 2e7])):
        outs = []
        for lapack in (False, True):
            G, RES = np.empty((298, 3)), np.empty((300, 3))
            rss, tr = np.empty(3), np.empty(3)
            if lapack:
                ok = _reinsch.solve_columns_lapack(*prob.bands, prob.QtY, mu, True, G, RES, rss, tr)
            else:
                ok = _reinsch.solve_columns(*prob.bands, prob.QtY, mu, True, G, RES, rss, tr,
                                            *(np.empty((298, 3)) for _ in range(3)))
            assert ok
            outs.append((G, RES, rss, tr))
        # compared column by column, norm-wise: an ill-conditioned column (mu = 2e7) differs
        # element-wise by a few 1e-7 between BLAS kernels (AVX2 vs AVX-512 OpenBLAS)
        for a, b in zip(*outs, strict=True):
            a2, b2 = a.reshape(-1, 3), b.reshape(-1, 3)
            err = np.linalg.norm(a2 - b2, axis=0)
            scale = np.linalg.norm(b2, axis=0)
            assert np.all(err <= 1e-7 * scale), (err / scale)


def test_spline_input_errors():
    t, Y = _data(n=50)
    with pytest.raises(InputError, match="at least 5 samples"):
        smoothing_spline(t[:4], Y[:4])
    with pytest.raises(InputError, match="strictly increasing"):
        smoothing_spline(t[::-1], Y)
    with pytest.raises(InputError, match="shape"):
        smoothing_spline(t, Y[:-1])
    Yn = Y.copy()
    Yn[3, 0] = np.nan
    with pytest.raises(InputError, match="finite"):
        smoothing_spline(t, Yn)
    with pytest.raises(InputError, match="noise_std"):
        smoothing_spline(t, Y, noise_std=-1.0)
    with pytest.raises(InputError, match="derivative orders"):
        smoothing_spline(t, Y, "lambda=1e-6").evaluate(t, (3,))


# ------------------------------------------------------------------ how much to smooth
def test_p_conversion_is_exact_for_strings():
    lam = lam_from_p("0.9999999999")
    assert lam == pytest.approx(1e-10 / 0.9999999999, rel=1e-15)
    # the float route loses digits: the reason strings are parsed with decimal
    assert abs((1 - 0.9999999999) / 0.9999999999 - lam) / lam > 1e-8
    p, omp = p_from_lam(lam)
    assert float(omp) == pytest.approx(1e-10, rel=1e-12)
    assert SmoothingSpec.from_p("0.99999").lam == pytest.approx(1e-5 / 0.99999, rel=1e-15)
    assert lam_from_p(1) == 0.0
    assert lam_from_p(0.5) == pytest.approx(1.0)


@pytest.mark.parametrize(("text", "lam", "criterion"), [
    ("auto", None, "auto"), (" GCV ", None, "gcv"), ("p=0.9999999999", 1.0000000001e-10, "auto"),
    ("lambda=1e-6", 1e-6, "auto"), ("lam = 2e-5", 2e-5, "auto"), ("noise=2e-5", None, "discrepancy"),
])
def test_parse_smoothing(text, lam, criterion):
    spec = parse_smoothing(text)
    assert spec.criterion == criterion
    if lam is None:
        assert spec.lam is None
    else:
        assert spec.lam == pytest.approx(lam, rel=1e-12)
    assert spec.text


@pytest.mark.parametrize(("text", "match"), [
    ("bogus", "not understood"), ("p=1.5", r"p must be in \(0, 1\]"), ("p=0", r"\(0, 1\]"),
    ("p=abc", "p must be a number"), ("lambda=-1", "finite and >= 0"), ("lambda=abc", "not a number"),
    ("discrepancy", "needs a noise level"), ("noise=-2", "positive"), ("lambda=", "not understood"),
])
def test_parse_smoothing_errors(text, match):
    with pytest.raises(InputError, match=match):
        parse_smoothing(text)


def test_spec_errors():
    with pytest.raises(InputError, match="criterion"):
        SmoothingSpec(criterion="aic")
    with pytest.raises(InputError, match="mu_bounds"):
        SmoothingSpec(mu_bounds=(10.0, 1.0))
    with pytest.raises(InputError, match="grid_step"):
        SmoothingSpec(grid_step=0.0)
    with pytest.raises(InputError, match="xtol"):
        SmoothingSpec(xtol=5.0)
    with pytest.raises(InputError, match="not by GCV"):
        SmoothingSpec(criterion="gcv", noise_std=1e-5)
    with pytest.raises(InputError, match="string or a SmoothingSpec"):
        parse_smoothing(3)


# ------------------------------------------------------------------ noise levels
def test_encoder_noise_std_matches_simulated_quantisation():
    rng = np.random.default_rng(8)
    x = np.array(kin.HOME) + rng.uniform(-0.01, 0.01, (4000, 3))
    q = kin.inverse_kinematics(x)
    xq = np.array([kin.forward_kinematics(qq, xx) for qq, xx in
                   zip(kin.ticks_to_angles(kin.angles_to_ticks(q)), x, strict=True)])
    measured = np.std(xq - x, axis=0)
    np.testing.assert_allclose(encoder_noise_std(x), measured, rtol=0.06)
    assert difference_noise_std(np.arange(4000) * 1e-3, xq - x).shape == (3,)


# ------------------------------------------------------------------ fit_trajectory
def _rms(a):
    return float(np.sqrt(np.mean(np.asarray(a) ** 2)))


def _errors(traj, reach, lo=None, hi=None):
    t = traj.t + traj.meta["t_offset"]
    m = np.ones(t.shape, bool) if lo is None else (t >= lo) & (t <= hi)
    return (_rms(traj.x[m] - reach.position(t[m])), _rms(traj.xd[m] - reach.velocity(t[m])),
            _rms(traj.xdd[m] - reach.acceleration(t[m])))


def test_fit_accuracy_beats_finite_differences(paper_demo):
    reach, demo, truth = paper_demo
    traj = fit_trajectory(demo, smoothing="faithful")  # against the true (trembling) hand
    ep, ev, ea = _errors(traj, reach)
    t = traj.t + traj.meta["t_offset"]
    m = (demo.t >= t[0]) & (demo.t <= t[-1])
    fd_v = np.gradient(demo.x, demo.t, axis=0)
    fd_a = np.gradient(fd_v, demo.t, axis=0)
    ev_fd, ea_fd = _rms(fd_v[m] - truth.xd[m]), _rms(fd_a[m] - truth.xdd[m])
    # measured: ev ~ 0.3 mm/s vs 8.5 mm/s, ea ~ 0.02 vs 7 m/s^2
    assert ep < 2e-5
    assert ev < 1e-3 and ev < ev_fd / 10
    assert ea < 0.05 and ea < ea_fd / 100


def test_gcv_undersmooths_quantised_data(paper_demo):
    """Why auto is the discrepancy principle: GCV follows the quantisation staircase."""
    reach, demo, _ = paper_demo
    auto = fit_trajectory(demo, smoothing="auto")
    gcv = fit_trajectory(demo, smoothing="gcv")
    assert auto.meta["smoothing"]["criterion"] == "discrepancy"
    assert gcv.meta["smoothing"]["criterion"] == "gcv"
    lam_auto = [a["lambda"] for a in auto.meta["smoothing"]["axes"]]
    lam_gcv = [a["lambda"] for a in gcv.meta["smoothing"]["axes"]]
    assert all(g < a / 10 for g, a in zip(lam_gcv, lam_auto, strict=True))
    assert _errors(auto, reach)[1] < _errors(gcv, reach)[1] / 2


def test_fixed_smoothing_is_recorded(paper_demo):
    _, demo, _ = paper_demo
    traj = fit_trajectory(demo, smoothing="p=0.99999")
    sm = traj.meta["smoothing"]
    assert sm["requested"] == "p=0.99999" and sm["criterion"] == "fixed"
    assert all(a["lambda"] == pytest.approx(1e-5 / 0.99999) for a in sm["axes"])
    assert all(a["one_minus_p"] == pytest.approx(1e-5) for a in sm["axes"])


def test_rest_to_rest_stops_at_both_ends_without_touching_the_motion(paper_demo):
    reach, demo, _ = paper_demo
    free = fit_trajectory(demo)
    rest = fit_trajectory(demo, rest_to_rest=True)
    np.testing.assert_array_equal(rest.t, free.t)
    for arr in (rest.xd, rest.xdd):
        np.testing.assert_array_equal(arr[[0, -1]], 0.0)
    assert np.abs(free.xd[[0, -1]]).max() > 0.0
    w0 = rest.meta["rest_to_rest"]["window_start_s"]
    w1 = rest.meta["rest_to_rest"]["window_end_s"]
    inner = (rest.t > w0) & (rest.t < rest.t[-1] - w1)
    for a in ("x", "xd", "xdd", "q", "qd", "qdd"):
        np.testing.assert_array_equal(getattr(rest, a)[inner], getattr(free, a)[inner])
    # the blend windows lie in the rest before and after the reach
    t0 = rest.meta["t_offset"]
    assert t0 + w0 <= reach.t_start + 0.02 and t0 + rest.t[-1] - w1 >= reach.t_end - 0.02
    # motion error unchanged, ends at the rest positions (within tremor and quantisation)
    motion = (reach.t_start, reach.t_end)
    assert _errors(rest, reach, *motion) == _errors(free, reach, *motion)
    assert np.abs(rest.start - reach.start).max() < 1e-4
    assert np.abs(rest.end - reach.end).max() < 1e-4
    # smooth joins: no jump in velocity or acceleration larger than the motion's own steps
    assert np.abs(np.diff(rest.xd, axis=0)).max() < 2 * np.abs(np.diff(free.xd, axis=0)).max()


def test_idle_ends_are_trimmed_with_a_margin(paper_demo):
    reach, demo, _ = paper_demo
    traj = fit_trajectory(demo)
    t0 = traj.meta["t_offset"]
    t1 = t0 + traj.duration
    # the trajectory covers the reach plus about the margin of rest, not the 0.5 s idle
    assert reach.t_start - 0.3 < t0 < reach.t_start
    assert reach.t_end < t1 < reach.t_end + 0.3
    assert traj.duration < demo.duration - 0.5
    full = fit_trajectory(demo, trim=False)
    assert full.meta["t_offset"] == pytest.approx(demo.t[0])
    assert full.duration == pytest.approx(demo.duration, abs=1e-3)
    with pytest.raises(NoMotionError, match="idle_threshold = 500 mm"):
        fit_trajectory(demo, idle_threshold=0.5)


def test_no_motion_is_an_error():
    reach = MinimumJerkReach(PAPER_START, PAPER_START, 1.0, seed=1)
    demo, _ = scripted_demonstration(reach, seed=1)
    with pytest.raises(NoMotionError, match="holds no motion"):
        fit_trajectory(demo)
    assert isinstance(NoMotionError("x"), ValueError)


def _without(demo: Demonstration, lo: float, hi: float) -> Demonstration:
    keep = (demo.t < lo) | (demo.t > hi)
    return Demonstration.from_ticks(demo.t[keep], demo.ticks[keep], demo.buttons[keep], demo.meta)


def test_short_gaps_are_bridged_long_ones_fail(paper_demo):
    reach, demo, _ = paper_demo
    gappy = _without(demo, 1.0, 1.03)  # 30 ms lost mid-reach, at full speed
    traj = fit_trajectory(gappy)
    assert traj.meta["gaps"]["count"] >= 1 and traj.meta["gaps"]["largest"] > 0.03
    assert _errors(traj, reach)[1] < 1.5e-3
    long = _without(demo, 1.0, 1.1)
    with pytest.raises(GapError, match=r"0\.10\d* s without samples after t = 0\.99\d* s .* max_gap = 0\.05"):
        fit_trajectory(long)
    bridged = fit_trajectory(long, max_gap=0.2)
    assert bridged.meta["gaps"]["max_gap"] == 0.2
    # a long gap in the trimmed idle does not matter
    fit_trajectory(_without(demo, -0.49, -0.4))


def test_jitter_is_tolerated_by_using_the_true_times():
    reach = MinimumJerkReach(PAPER_START, PAPER_END, 1.5, t_start=0.5, seed=9)
    demo, _ = scripted_demonstration(reach, jitter=3e-4, seed=9)
    traj = fit_trajectory(demo, smoothing="faithful")
    assert _errors(traj, reach)[1] < 1e-3
    # the same counts stamped with the nominal times fit worse
    nominal = np.round(demo.t * 1000.0) / 1000.0
    bad = Demonstration.from_ticks(nominal, demo.ticks, demo.buttons, demo.meta)
    assert _errors(fit_trajectory(bad), reach)[1] > 1.5 * _errors(traj, reach)[1]


def test_joint_space_is_consistent(paper_demo):
    _, demo, _ = paper_demo
    traj = fit_trajectory(demo, rate=500.0)
    assert traj.rate == pytest.approx(500.0)
    np.testing.assert_allclose(np.diff(traj.t), 1 / 500.0, rtol=1e-9)
    np.testing.assert_allclose(traj.q, kin.inverse_kinematics(traj.x), atol=1e-12)
    np.testing.assert_allclose(traj.qd[1:-1], np.gradient(traj.q, traj.t, axis=0)[1:-1], atol=2e-3)
    np.testing.assert_allclose(traj.qdd[5:-5], np.gradient(traj.qd, traj.t, axis=0)[5:-5], atol=0.05)
    numpy_path = joint_space(traj.x, traj.xd, traj.xdd, compiled=False)
    for a, b in zip(numpy_path, (traj.q, traj.qd, traj.qdd), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


def test_meta_records_settings_and_source(paper_demo):
    _, demo, _ = paper_demo
    traj = fit_trajectory(demo, rest_to_rest=True)
    m = traj.meta
    assert m["rate"] == 1000.0 and m["rest_to_rest"]["enabled"]
    assert m["source"]["n_samples"] == demo.n_samples
    assert m["source"]["meta"]["device"] == "scripted"
    assert len(m["smoothing"]["axes"]) == 3
    assert m["noise_std"]["used"] == pytest.approx(np.maximum(m["noise_std"]["encoder"],
                                                              m["noise_std"]["difference"]))
    assert traj.t[0] == 0.0


def test_fit_argument_errors(paper_demo):
    _, demo, _ = paper_demo
    with pytest.raises(InputError, match="must be a Demonstration"):
        fit_trajectory(demo.x)
    with pytest.raises(InputError, match="rate must be a positive"):
        fit_trajectory(demo, rate=0.0)
    with pytest.raises(InputError, match="max_gap must be a positive"):
        fit_trajectory(demo, max_gap=-1.0)
    with pytest.raises(InputError, match="idle_threshold"):
        fit_trajectory(demo, idle_threshold=float("nan"))
    with pytest.raises(InputError, match="not understood"):
        fit_trajectory(demo, smoothing="fast")
    tiny = Demonstration.from_ticks(demo.t[:4], demo.ticks[:4])
    with pytest.raises(InputError, match="only 4 samples to fit"):
        fit_trajectory(tiny, trim=False)


# ------------------------------------------------------------------ Trajectory
def _traj(t):
    n = t.shape[0]
    rng = np.random.default_rng(0)
    x = np.array(kin.HOME) + 1e-3 * rng.standard_normal((n, 3))
    z = rng.standard_normal((n, 3))
    return Trajectory(t, x, z, 2 * z, kin.inverse_kinematics(x), z, z, {"k": 1})


@pytest.mark.parametrize("uniform", [True, False])
def test_reference_interpolates_and_holds_the_ends(uniform):
    steps = np.random.default_rng(1).uniform(5e-4, 2e-3, 49)
    t = np.arange(50) * 0.001 if uniform else np.cumsum(np.r_[0.0, steps])
    tr = _traj(t)
    assert tr.uniform is uniform
    for tq in np.linspace(t[0], t[-1], 333):
        x, xd, xdd = tr.reference(float(tq))
        for c in range(3):
            assert x[c] == pytest.approx(np.interp(tq, t, tr.x[:, c]), abs=1e-15)
            assert xd[c] == pytest.approx(np.interp(tq, t, tr.xd[:, c]), abs=1e-12)
            assert xdd[c] == pytest.approx(np.interp(tq, t, tr.xdd[:, c]), abs=1e-12)
    x, xd, xdd = tr.reference(t[0] - 1.0)
    np.testing.assert_array_equal(x, tr.start)
    np.testing.assert_array_equal(xd, 0.0)
    np.testing.assert_array_equal(xdd, 0.0)
    x, xd, xdd = tr.reference(t[-1] + 1.0)
    np.testing.assert_array_equal(x, tr.end)
    np.testing.assert_array_equal(xd, 0.0)
    np.testing.assert_array_equal(xdd, 0.0)
    np.testing.assert_array_equal(tr.reference(t[-1])[1], tr.xd[-1])
    # results are new arrays: changing them does not change the trajectory
    x[:] = 7.0
    assert tr.end[0] != 7.0
    sx, sxd, _ = tr.sample(np.r_[t[0] - 1, t[3], t[-1] + 1])
    np.testing.assert_array_equal(sxd[[0, 2]], 0.0)
    np.testing.assert_allclose(sx[1], tr.x[3])
    with pytest.raises(InputError, match="NaN"):
        tr.reference(float("nan"))


def test_trajectory_properties_and_validation():
    t = np.arange(11) * 0.01
    tr = _traj(t)
    assert tr.duration == pytest.approx(0.1) and tr.rate == pytest.approx(100.0)
    assert tr.n_samples == 11 and tr.peak_speed > 0
    with pytest.raises(ValueError):
        tr.x[0, 0] = 1.0  # read-only
    with pytest.raises(InputError, match="strictly increasing"):
        _traj(t[::-1])
    with pytest.raises(InputError, match="at least 2 samples"):
        _traj(t[:1])
    with pytest.raises(InputError, match=r"xd must have shape \(N, 3\)"):
        Trajectory(t, tr.x, tr.xd[:, :2], tr.xdd, tr.q, tr.qd, tr.qdd)
    bad = tr.qdd.copy()
    bad[4, 1] = np.inf
    with pytest.raises(InputError, match=r"qdd must be finite; qdd\[4, 1\]"):
        Trajectory(t, tr.x, tr.xd, tr.xdd, tr.q, tr.qd, bad)
    with pytest.raises(InputError, match="meta must be a dict"):
        Trajectory(t, tr.x, tr.xd, tr.xdd, tr.q, tr.qd, tr.qdd, meta=[])


def test_triangular_smooth_cannot_overshoot():
    from falconlfd.fitting._prepare import triangular_smooth

    x = np.r_[np.zeros(100), np.linspace(0, 1, 50), np.ones(100)][:, None]
    y = triangular_smooth(x, 21)
    assert y.shape == x.shape
    assert y.min() >= 0.0 and y.max() <= 1.0
    assert np.all(np.diff(y[:, 0]) >= -1e-15)  # monotone in, monotone out
    np.testing.assert_allclose(triangular_smooth(np.arange(30.0)[:, None], 5)[5:-5, 0], np.arange(5, 25.0))
    with pytest.raises(InputError, match="width"):
        triangular_smooth(x, 0)


def test_plain_python_fallback_gives_the_same_fit(tmp_path):
    """FALCONLFD_JIT=0 (no numba): same kernels as plain Python, same smoothing chosen."""
    import json
    import os
    import subprocess
    import sys

    code = (
        "import json, sys\n"
        "from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration\n"
        "from falconlfd.fitting import fit_trajectory, _reinsch\n"
        "r = MinimumJerkReach((0.005, -0.052, 0.108), (0.0, 0.05, 0.14), 0.5, t_start=0.2, seed=1)\n"
        "d, _ = scripted_demonstration(r, idle_before=0.2, idle_after=0.2, seed=2)\n"
        "tr = fit_trajectory(d, rest_to_rest=True)\n"
        "json.dump({'jit': _reinsch.JIT, 'lam': [a['lambda'] for a in tr.meta['smoothing']['axes']],\n"
        "           'x': tr.x[::50].tolist(), 'qdd': tr.qdd[::50].tolist()}, sys.stdout)\n"
    )
    runs = {}
    for jit in ("0", "1"):
        env = dict(os.environ, FALCONLFD_JIT=jit)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
        assert r.returncode == 0, r.stderr
        runs[jit] = json.loads(r.stdout)
    assert runs["0"]["jit"] is False
    np.testing.assert_allclose(runs["0"]["lam"], runs["1"]["lam"], rtol=1e-6)
    # norm-wise: the kernels round apart (measured here: x by 1.3e-13 m at most, against the old
    # element-wise atol of 1e-12; qdd by 1.9e-9 rad/s^2, beyond atol 1e-9: it passed by the rtol of
    # its large elements), relative 4.7e-13 and 5.4e-11 of the norms; another CPU or numba rounds otherwise
    for key, rel in (("x", 1e-10), ("qdd", 1e-8)):
        a, b = np.asarray(runs["0"][key]), np.asarray(runs["1"][key])
        assert np.linalg.norm(a - b) <= rel * np.linalg.norm(b), key


# ------------------------------------------------------------------ smooth by default
def _intended(reach, t):
    tau = np.clip((t - reach.t_start) / reach.duration, 0.0, 1.0)
    s1 = 30 * tau ** 2 * (1 - tau) ** 2 / reach.duration
    return s1[:, None] * (reach.end - reach.start)


@pytest.mark.parametrize("duration", [1.5, 7.0])
def test_smooth_default_removes_the_tremor_the_faithful_fit_keeps(duration):
    reach = MinimumJerkReach(PAPER_START, PAPER_END, duration, t_start=0.5, tremor_amplitude=5e-5, seed=4)
    demo, _ = scripted_demonstration(reach, seed=5)
    smooth = fit_trajectory(demo)
    faithful = fit_trajectory(demo, smoothing="faithful")
    assert smooth.meta["smoothing"]["criterion"] == "smooth"
    ev = [_rms(tr.xd - _intended(reach, tr.t + tr.meta["t_offset"])) for tr in (smooth, faithful)]
    assert ev[0] < ev[1] / 10  # measured: 16x (1.5 s) and 110x (7 s)
    info = smooth.meta["smoothing"]["smooth"]
    # the rule: 12 times the movement's own frequency (0.49 / D for minimum jerk), below the tremor
    # (measured 0.083 Hz at 7 s: what is left of the tremor adds to the peak acceleration)
    assert info["movement_hz"] == pytest.approx(0.49 / duration, rel=0.25)
    assert info["cutoff_hz"] == pytest.approx(min(12 * info["movement_hz"], info["max_cutoff_hz"]))
    assert info["max_cutoff_hz"] == pytest.approx(8.0 / 9.0 ** 0.25)
    # never less smooth than the faithful fit
    lam_s = [a["lambda"] for a in smooth.meta["smoothing"]["axes"]]
    lam_f = [a["lambda"] for a in faithful.meta["smoothing"]["axes"]]
    assert all(s >= f for s, f in zip(lam_s, lam_f, strict=True))


def test_a_fast_reach_is_limited_by_the_tremor_band():
    reach = MinimumJerkReach(PAPER_START, PAPER_END, 0.6, t_start=0.5, tremor_amplitude=2e-5, seed=4)
    demo, _ = scripted_demonstration(reach, seed=5)
    info = fit_trajectory(demo).meta["smoothing"]["smooth"]
    assert info["limited_by"] == "tremor" and info["cutoff_hz"] == pytest.approx(info["max_cutoff_hz"])


def test_smooth_spec_is_checked():
    with pytest.raises(InputError, match="tremor_gain"):
        SmoothingSpec(criterion="smooth", tremor_gain=1.5)
    with pytest.raises(InputError, match="min_cutoff"):
        SmoothingSpec(criterion="smooth", min_cutoff=10.0)
    assert parse_smoothing("faithful").criterion == "auto"
    assert parse_smoothing(" Smooth ").criterion == "smooth"
