"""Kinematics: reference values, round trips, Jacobian and its derivative, error paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from falconlfd import _kernels
from falconlfd import kinematics as kin
from falconlfd.errors import ConvergenceError, InputError, UnreachableError
from falconlfd.geometry import GEOMETRY

HOME = np.array([0.0, 0.0, 0.11])


def test_reference_angle_at_home():
    # FALCON.md section 2: at (0, 0, 0.11) every theta1 is 0.2825332 rad (16.188 deg)
    q = kin.inverse_kinematics(HOME)
    np.testing.assert_allclose(q, 0.2825332, atol=5e-8)
    assert math.degrees(q[0]) == pytest.approx(16.188, abs=5e-4)


def test_leg_relations_hold(points):
    # the closed-form angles satisfy the forward leg relations of FALCON.md section 2
    g = GEOMETRY
    th = kin.leg_angles(points)
    for i, phi in enumerate(g.phi):
        x, y, z = points.T
        u = math.cos(phi) * x + math.sin(phi) * y - g.r
        v = -math.sin(phi) * x + math.cos(phi) * y - g.s
        t1, t2, t3 = th[:, i, 0], th[:, i, 1], th[:, i, 2]
        k = g.d + g.e + g.b * np.sin(t3)
        np.testing.assert_allclose(u + g.c, g.a * np.cos(t1) + k * np.cos(t2), atol=1e-12)
        np.testing.assert_allclose(z, g.a * np.sin(t1) + k * np.sin(t2), atol=1e-12)
        np.testing.assert_allclose(v, g.b * np.cos(t3) - g.f, atol=1e-12)


def test_batch_shapes():
    p = np.broadcast_to(HOME, (2, 4, 3))
    assert kin.inverse_kinematics(p).shape == (2, 4, 3)
    assert kin.leg_angles(p).shape == (2, 4, 3, 3)
    assert kin.jacobian(p).shape == (2, 4, 3, 3)
    assert kin.jacobian_derivative(p, np.ones(3) * 0.1).shape == (2, 4, 3, 3)


def test_fk_after_ik_cold_start(points):
    q = kin.inverse_kinematics(points)
    worst = 0.0
    for p, qi in zip(points, q, strict=True):
        worst = max(worst, np.abs(kin.forward_kinematics(qi) - p).max())
    assert worst <= 1e-9


def test_fk_after_ik_warm_start(points):
    rng = np.random.default_rng(7)
    q = kin.inverse_kinematics(points)
    iters = []
    for p, qi in zip(points, q, strict=True):
        guess = p + rng.normal(scale=1e-4, size=3)
        r = kin.forward_kinematics_result(qi, guess)
        assert r.converged
        assert np.abs(r.p - p).max() <= 1e-9
        iters.append(r.iterations)
    assert max(iters) <= 4  # warm start from 0.1 mm: quadratic convergence


def test_ik_after_fk_in_joint_space():
    # joint angles drawn directly (not from points): keep those FK resolves, then IK returns them
    rng = np.random.default_rng(3)
    done = 0
    for _ in range(3000):
        q = rng.uniform(-0.2, 1.2, 3)
        r = kin.forward_kinematics_result(q)
        if not r.converged or not kin.in_workspace(r.p, margin=0.0):
            continue
        np.testing.assert_allclose(kin.inverse_kinematics(r.p), q, atol=1e-9)
        done += 1
        if done == 1000:
            break
    assert done == 1000


def test_jacobian_against_finite_differences(points):
    h = 1e-6
    J = kin.jacobian(points)
    Jn = np.empty_like(J)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        Jn[..., j] = (kin.inverse_kinematics(points + e) - kin.inverse_kinematics(points - e)) / (2 * h)
    rel = np.abs(J - Jn).max(axis=(1, 2)) / np.abs(J).max(axis=(1, 2))
    assert rel.max() <= 1e-6


def test_jacobian_derivative_along_motions(points):
    rng = np.random.default_rng(11)
    h = 1e-6
    for p in points[:300]:
        v = rng.normal(scale=0.2, size=3)
        a = rng.normal(scale=2.0, size=3)
        # p(t) = p + v t + a t^2 / 2 has velocity v at t = 0
        Jp = kin.jacobian(p + v * h + 0.5 * a * h * h)
        Jm = kin.jacobian(p - v * h + 0.5 * a * h * h)
        Jd_num = (Jp - Jm) / (2 * h)
        Jd = kin.jacobian_derivative(p, v)
        assert np.abs(Jd - Jd_num).max() <= 1e-5 * max(1.0, np.abs(Jd).max())


def test_jacobian_maps_velocity(points):
    # q_dot = J x_dot (paper eq. 1) against differences of IK along a motion
    rng = np.random.default_rng(5)
    h = 1e-5
    for p in points[:100]:
        v = rng.normal(scale=0.1, size=3)
        qd = (kin.inverse_kinematics(p + v * h) - kin.inverse_kinematics(p - v * h)) / (2 * h)
        np.testing.assert_allclose(kin.jacobian(p) @ v, qd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("compiled", [True, False])
def test_loop_kernels_match_numpy(points, compiled):
    pick = (lambda f: f) if compiled or not _kernels.JIT else (lambda f: f.py_func)
    ik_jac, ik_jac_jdot, fk = pick(_kernels.ik_jac), pick(_kernels.ik_jac_jdot), pick(_kernels.fk)
    rng = np.random.default_rng(2)
    q = np.empty(3)
    J = np.empty((3, 3))
    Jd = np.empty((3, 3))
    p_out = np.empty(3)
    def rel(a, b):  # norm-wise: J and J_dot grow without bound near a singular pose
        return np.linalg.norm(a - b) / np.linalg.norm(b)

    for p in points[:200]:
        v = rng.normal(scale=0.2, size=3)
        assert ik_jac(*p, q, J)
        assert np.linalg.norm(q - kin._inverse_kinematics_numpy(p)) <= 1e-13
        assert rel(J, kin._jacobian_numpy(p)) <= 1e-12
        assert ik_jac_jdot(*p, *v, q, J, Jd)
        assert rel(Jd, kin._jacobian_derivative_numpy(p, v)) <= 1e-11
        it, res, ok = fk(*q, *(p + 1e-4), 1e-9, 30, 12, p_out, J)
        assert ok
        np.testing.assert_allclose(p_out, p, atol=1e-9)
    assert not ik_jac(0.0, 0.0, 0.25, q, J)


def test_batch_kernel_path_matches_numpy(points):
    big = np.tile(points, (2, 1))
    q, J = kin.inverse_kinematics_and_jacobian(big)
    assert np.linalg.norm(q - kin._inverse_kinematics_numpy(big)) <= 1e-13 * np.sqrt(big.shape[0])
    Jn = kin._jacobian_numpy(big)
    rel = np.linalg.norm(J - Jn, axis=(1, 2)) / np.linalg.norm(Jn, axis=(1, 2))  # per point, norm-wise
    assert rel.max() <= 1e-12


def test_unreachable_raises_naming_the_point():
    with pytest.raises(UnreachableError, match=r"\(0, 0, 0\.2\) m is out of the Falcon's reach"):
        kin.inverse_kinematics([0.0, 0.0, 0.2])
    with pytest.raises(ValueError, match="2 points of the batch"):
        kin.jacobian([[0.0, 0.0, 0.11], [0.0, 0.0, 0.3], [0.04, 0.0, 0.175]])
    with pytest.raises(UnreachableError) as info:
        kin.leg_angles([0.0, 0.0, 0.19])
    assert info.value.point == (0.0, 0.0, 0.19)


@pytest.mark.parametrize("bad, match", [
    ([0.0, 0.0], r"shape \(\.\.\., 3\), got shape \(2,\)"),
    (1.0, r"shape \(\.\.\., 3\), got shape \(\)"),
    ([0.0, np.nan, 0.1], "must be finite"),
])
def test_bad_points_raise(bad, match):
    with pytest.raises(InputError, match=match):
        kin.inverse_kinematics(bad)


def test_fk_errors():
    with pytest.raises(ConvergenceError, match="did not converge") as info:
        kin.forward_kinematics([3.0, 3.0, 3.0])
    assert info.value.residual > 0.1
    assert isinstance(info.value, RuntimeError)
    q = kin.inverse_kinematics([0.03, 0.03, 0.15])
    with pytest.raises(ConvergenceError, match="after 1 iterations"):
        kin.forward_kinematics(q, [-0.03, -0.03, 0.08], max_iter=1, continuation_steps=0)
    r = kin.forward_kinematics_result(q, [-0.03, -0.03, 0.08], max_iter=1, continuation_steps=0)
    assert not r.converged and r.iterations == 1
    with pytest.raises(InputError, match=r"q must have shape \(3,\)"):
        kin.forward_kinematics([0.1, 0.2])
    with pytest.raises(InputError, match="q must be finite"):
        kin.forward_kinematics([0.1, np.inf, 0.2])
    with pytest.raises(InputError, match="tol must be positive"):
        kin.forward_kinematics(q, tol=0.0)
    with pytest.raises(InputError, match="max_iter must be at least 1"):
        kin.forward_kinematics(q, max_iter=0)
    with pytest.raises(InputError, match="guess must be a finite point"):
        kin.forward_kinematics(q, guess=[0.0, 0.1])
    with pytest.raises(InputError, match="max_halvings must be non-negative"):
        kin.forward_kinematics(q, max_halvings=-1)
    with pytest.raises(InputError, match="continuation_steps must be non-negative"):
        kin.forward_kinematics(q, continuation_steps=-1)
    # the kernels count in int64: an int beyond it reached them as uint64 (a ConvergenceError
    # "after 18446744073709551616 iterations", or none at all from a point that converges)
    # or raised OverflowError
    for name in ("max_iter", "max_halvings", "continuation_steps"):
        for n in (2**63, 10**30, kin.FK_COUNT_MAX + 1):
            with pytest.raises(InputError, match=f"{name} must be at most 2147483647"):
                kin.forward_kinematics(q, **{name: n})
        with pytest.raises(InputError, match=f"{name} must be an integer"):
            kin.forward_kinematics(q, **{name: float("inf")})
    np.testing.assert_allclose(kin.forward_kinematics(q, max_iter=kin.FK_COUNT_MAX), [0.03, 0.03, 0.15],
                               atol=1e-12)


def test_unreachable_guess_falls_back_to_home():
    q = kin.inverse_kinematics([0.01, -0.02, 0.12])
    np.testing.assert_allclose(kin.forward_kinematics(q, guess=[0.0, 0.0, 0.5]), [0.01, -0.02, 0.12],
                               atol=1e-9)


def test_encoder_conversion():
    np.testing.assert_allclose(kin.ticks_to_angles(0), math.radians(35.0))
    # FALCON.md section 5: 0.0364347 degrees per tick
    assert math.degrees(kin.ticks_to_angles(1000) - kin.ticks_to_angles(0)) / 1000 == pytest.approx(
        0.0364347, abs=1e-7)
    ticks = np.arange(-3000, 3000, 7).reshape(-1, 3)
    np.testing.assert_array_equal(kin.angles_to_ticks(kin.ticks_to_angles(ticks)), ticks)
    assert kin.angles_to_ticks([0.3, 0.3, 0.3]).dtype == np.int64
    with pytest.raises(InputError, match="ticks must be numeric"):
        kin.ticks_to_angles(["a"])
    with pytest.raises(InputError, match="q must be finite"):
        kin.angles_to_ticks([np.nan, 0.0, 0.0])


def test_in_workspace():
    assert kin.in_workspace(HOME) is True
    assert kin.in_workspace([0.0, 0.0, 0.2]) is False
    assert kin.in_workspace([0.005, -0.052, 0.108]) and kin.in_workspace([0.0, 0.05, 0.14])
    # near the box edge, a larger margin rejects a point a small one accepts
    p = [0.0, 0.0, 0.182]
    assert kin.in_workspace(p, margin=0.001) and not kin.in_workspace(p, margin=0.005)
    np.testing.assert_array_equal(kin.in_workspace([[0.0, 0.0, 0.11], [0.1, 0.0, 0.11]]), [True, False])
    with pytest.raises(InputError, match="margin must be non-negative"):
        kin.in_workspace(HOME, margin=-1.0)
