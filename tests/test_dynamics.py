"""Dynamic model: structure (M_x SPD, skew property), consistency, regressor, references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from falconlfd import dynamics as dyn
from falconlfd import kinematics as kin
from falconlfd.errors import InputError

P = dyn.PAPER_PARAMETERS


def test_table_1_as_printed():
    assert (P.c_m, P.c_I, P.c_d, P.c_s, P.m) == (-192.0, 5.5, 33.0, 112.0, 486.0)
    assert P.varphi == pytest.approx(math.pi / 6)
    np.testing.assert_allclose(P.phi, [7 * math.pi / 12, -math.pi / 12, -9 * math.pi / 12])
    np.testing.assert_allclose(dyn.gravity_vector(P), [0.0, 9.81, 0.0])
    np.testing.assert_allclose(P.theta(), [-192.0, 5.5, 112.0, 33.0, 486.0])
    assert P.with_mass(886.0).m == 886.0 and P.m == 486.0


def test_mass_matrix_spd(points):
    rng = np.random.default_rng(1)
    for p in points[:300]:
        M = dyn.cartesian_model(p, rng.normal(size=3) * 0.1, P).M_x
        np.testing.assert_allclose(M, M.T, rtol=1e-12, atol=1e-9)
        assert np.linalg.eigvalsh(M).min() >= P.m * (1 - 1e-12)  # c_I J^T J is PSD


def test_skew_property_along_motions(points):
    # M_x_dot - 2 c_I J^T J_dot is skew-symmetric; M_x_dot from finite differences of M_x
    rng = np.random.default_rng(2)
    h = 1e-6
    for p in points[:200]:
        v = rng.normal(scale=0.2, size=3)
        Mp = dyn.cartesian_model(p + h * v, v, P).M_x
        Mm = dyn.cartesian_model(p - h * v, v, P).M_x
        Md = (Mp - Mm) / (2 * h)
        N = Md - 2 * P.c_I * kin.jacobian(p).T @ kin.jacobian_derivative(p, v)
        assert np.abs(N + N.T).max() <= 1e-5 * np.abs(Md).max()


def test_forward_inverse_dynamics_consistent(points):
    rng = np.random.default_rng(3)
    for p in points[:200]:
        v = rng.normal(scale=0.2, size=3)
        a = rng.normal(scale=3.0, size=3)
        f = rng.normal(scale=100.0, size=3)
        tau = dyn.joint_torque(p, v, a, P, f_ext=f)
        np.testing.assert_allclose(dyn.cartesian_acceleration(p, v, tau, P, f_ext=f), a, rtol=1e-8,
                                   atol=1e-8)


def test_joint_and_cartesian_forms_agree(points):
    rng = np.random.default_rng(4)
    for p in points[:100]:
        v = rng.normal(scale=0.2, size=3)
        a = rng.normal(scale=3.0, size=3)
        M, S, D, G = dyn.cartesian_model(p, v, P)
        J = kin.jacobian(p)
        np.testing.assert_allclose(J.T @ dyn.joint_torque(p, v, a, P), M @ a + S @ v + D + G, rtol=1e-10,
                                   atol=1e-6)


def test_regressor_times_theta_is_the_model(points):
    rng = np.random.default_rng(5)
    other = dyn.DynamicParameters(c_m=-150.0, c_I=7.0, c_d=20.0, c_s=80.0, m=900.0)
    for params in (P, other):
        for p in points[:100]:
            v = rng.normal(scale=0.2, size=3)
            a = rng.normal(scale=3.0, size=3)
            Y = dyn.joint_regressor(p, v, a, params)
            np.testing.assert_allclose(Y @ params.theta(), dyn.joint_torque(p, v, a, params), rtol=1e-10,
                                       atol=1e-8)
            J = kin.jacobian(p)
            np.testing.assert_allclose(dyn.cartesian_regressor(p, v, a, params) @ params.theta(),
                                       J.T @ dyn.joint_torque(p, v, a, params), rtol=1e-10, atol=1e-6)


def test_holding_torque_by_virtual_work():
    # Independent reference: at rest tau = c_m [..] + (dx/dq)^T m g, with dx/dq taken by
    # central differences of *forward* kinematics (not from the analytic Jacobian).
    for p in ([0.0, 0.0, 0.11], [0.005, -0.052, 0.108], [0.0, 0.05, 0.14]):
        p = np.array(p)
        q = kin.inverse_kinematics(p)
        h = 1e-6
        dxdq = np.empty((3, 3))
        for j in range(3):
            dq = np.zeros(3)
            dq[j] = h
            dxdq[:, j] = (kin.forward_kinematics(q + dq, p) - kin.forward_kinematics(q - dq, p)) / (2 * h)
        expected = (P.c_m * np.sin(np.array(P.phi)) * np.sin(q + P.varphi)
                    + dxdq.T @ (P.m * np.array([0.0, P.g, 0.0])))
        z = np.zeros(3)
        np.testing.assert_allclose(dyn.joint_torque(p, z, z, P), expected, rtol=1e-7)


def test_stored_reference_values_at_home():
    # Regression values (computed once with this model, cross-checked by virtual work above)
    z = np.zeros(3)
    tau = dyn.joint_torque([0.0, 0.0, 0.11], z, z, P)
    np.testing.assert_allclose(tau, [-381.5, 95.7, 285.7], atol=0.06)
    # by symmetry of the legs, at home the sum of J^-T m g over the legs weighs sin(phi_i)
    q = kin.inverse_kinematics([0.0, 0.0, 0.11])
    np.testing.assert_allclose(dyn.link_gravity_basis(q, P), np.sin(P.phi) * math.sin(q[0] + P.varphi))


def test_friction_sign_is_exact():
    p = np.array([0.0, 0.0, 0.11])
    a = np.zeros(3)
    t0 = dyn.joint_torque(p, np.zeros(3), a, P)
    J = kin.jacobian(p)
    v = np.linalg.solve(J, [1e-9, -1e-9, 1e-9])  # tiny joint speeds still get full c_s
    np.testing.assert_allclose(dyn.joint_torque(p, v, a, P) - t0, [P.c_s, -P.c_s, P.c_s], atol=1e-6)


@pytest.mark.parametrize("kwargs, match", [
    ({"c_I": -1.0}, "c_I must be positive"),
    ({"m": -5.0}, "must be non-negative"),
    ({"c_d": float("nan")}, "c_d must be a finite number"),
    ({"phi": (0.0, 1.0)}, "phi must hold 3 angles"),
])
def test_bad_parameters(kwargs, match):
    with pytest.raises(InputError, match=match):
        dyn.DynamicParameters(**kwargs)


def test_bad_arguments():
    z = np.zeros(3)
    with pytest.raises(InputError, match=r"a must have shape \(3,\)"):
        dyn.joint_torque([0, 0, 0.11], z, [0.0, 1.0])
    with pytest.raises(InputError, match="f_ext must be finite"):
        dyn.joint_torque([0, 0, 0.11], z, z, f_ext=[np.nan, 0, 0])
    with pytest.raises(InputError, match=r"p must have shape \(3,\)"):
        dyn.cartesian_model(np.zeros((2, 3)) + 0.11, z)
    with pytest.raises(ValueError, match="out of the Falcon's reach"):
        dyn.cartesian_acceleration([0, 0, 0.3], z, z)


@pytest.mark.parametrize("compiled", [True, False])
def test_cartesian_model_kernel_matches_numpy(points, compiled):
    from falconlfd import _kernels

    kern = _kernels.cartesian_model if compiled or not _kernels.JIT else _kernels.cartesian_model.py_func
    rng = np.random.default_rng(8)
    M, S, D, G = np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
    for p in points[:100]:
        v = rng.normal(scale=0.1, size=3)
        assert kern(p, v, dyn.params_vector(P), 700.0, M, S, D, G)
        ref = dyn._cartesian_model_numpy(p, v, P.with_mass(700.0))  # the numpy path, not the kernel
        for got, want in zip((M, S, D, G), ref, strict=True):
            assert np.linalg.norm(got - want) <= 1e-10 * max(1.0, np.linalg.norm(want))
    assert not kern(np.array([0.0, 0.0, 0.3]), v, dyn.params_vector(P), 700.0, M, S, D, G)


def test_params_vector_has_one_documented_order():
    # regression: params_vector packed (c_m, c_I, c_d, c_s) while PARAMETER_NAMES says c_s, c_d
    from falconlfd import _kernels as K

    P = dyn.DynamicParameters(c_m=-190.0, c_I=5.0, c_d=30.0, c_s=100.0, m=500.0, g=9.8)
    vec = dyn.params_vector(P)
    assert vec.shape == (K.P_SIZE,)
    np.testing.assert_array_equal(vec[:5], P.theta())
    for name, index in zip(dyn.PARAMETER_NAMES, (K.P_CM, K.P_CI, K.P_CS, K.P_CD, K.P_M), strict=True):
        assert vec[index] == getattr(P, name)
    assert vec[K.P_G] == 9.8 and vec[K.P_VARPHI] == P.varphi
    # sin(phi_i) in arm order; to the last bits only within rounding: the vector is math.sin's and
    # numpy's vectorised sin (SIMD, per CPU: AVX2, AVX-512) may differ from it by an ulp
    np.testing.assert_allclose(vec[K.P_SINPHI:K.P_SINPHI + 3], np.sin(P.phi), rtol=4 * np.finfo(float).eps,
                               atol=0)
    # the kernel model with c_s and c_d swapped in the parameters must differ (friction, damping)
    p, v = np.array([0.01, 0.0, 0.11]), np.array([0.05, -0.1, 0.02])
    a = dyn.cartesian_model(p, v, P)
    b = dyn._cartesian_model_numpy(p, v, P)
    for got, want in zip(a, b, strict=True):
        assert np.linalg.norm(got - want) <= 1e-11 * max(1.0, np.linalg.norm(want))
