"""Foundation figures: per-call cost of the kinematics and the model, and batch throughput."""

from __future__ import annotations

import numpy as np

from _harness import Row, per_call, verdict
from falconlfd import _kernels as K
from falconlfd import dynamics as dyn
from falconlfd import kinematics as kin


def run() -> list[Row]:
    rows: list[Row] = []
    p = np.array([0.01, 0.02, 0.12])
    v = np.array([0.1, -0.05, 0.08])
    near = p + 1e-4 / np.sqrt(3)  # 0.1 mm away
    q = kin.inverse_kinematics(p)
    qo, J, Jd, po = np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    x, y, z = (float(c) for c in p)
    xd, yd, zd = (float(c) for c in v)
    q0, q1, q2 = (float(c) for c in q)
    nx, ny, nz = (float(c) for c in near)
    tag = "compiled, numba" if K.JIT else "plain Python, numba absent"

    ik = per_call(lambda: K.ik_jac(x, y, z, qo, J))
    jd = per_call(lambda: K.jdot(x, y, z, xd, yd, zd, J, Jd))
    fk = per_call(lambda: K.fk(q0, q1, q2, nx, ny, nz, 1e-9, 30, 12, po, J))
    it = K.fk(q0, q1, q2, nx, ny, nz, 1e-9, 30, 12, po, J)[0]
    err = float(np.abs(po - p).max())
    np_ik = per_call(lambda: kin.inverse_kinematics_and_jacobian(p), number=500)
    np_jd = per_call(lambda: kin.jacobian_derivative(p, v), number=500)
    api_fk = per_call(lambda: kin.forward_kinematics(q, near), number=500)
    py = {}
    if K.JIT:
        py["ik"] = per_call(lambda: K.ik_jac.py_func(x, y, z, qo, J), number=300)
        py["fk"] = per_call(lambda: K.fk.py_func(q0, q1, q2, nx, ny, nz, 1e-9, 30, 12, po, J), number=100)
    us = 1e6
    plain = f"; plain Python {py['ik'] * us:.1f} us" if py else ""
    rows.append(Row("model", f"IK + J, loop kernel ({tag})", ik * us, "us/call",
                    f"numpy API {np_ik * us:.1f} us{plain}"))
    rows.append(Row("model", "J_dot, loop kernel", jd * us, "us/call", f"numpy API {np_jd * us:.1f} us"))
    rows.append(Row("model", f"warm FK 0.1 mm -> 1e-9 m ({it} it., err {err:.0e} m)", fk * us, "us/call",
                    f"public forward_kinematics {api_fk * us:.1f} us"
                    + (f"; plain Python {py['fk'] * us:.1f} us" if py else "")))
    total = (ik + jd + fk) * us
    rows.append(Row("model", "sum IK + J + J_dot + warm FK", total, "us", "", "<= 20 us", verdict(total, 20)))
    cm = per_call(lambda: dyn.cartesian_model(p, v), number=300)
    P_vec = dyn.params_vector(dyn.PAPER_PARAMETERS)
    M, S, D, G = np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
    cmk = per_call(lambda: K.cartesian_model(p, v, P_vec, 486.0, M, S, D, G))
    rows.append(Row("model", "full Cartesian model M_x, S_x, D_x, G_x, loop kernel", cmk * us, "us/call",
                    f"numpy API {cm * us:.1f} us"))

    P = np.random.default_rng(0).uniform([-0.03, -0.03, 0.09], [0.03, 0.03, 0.14], (100_000, 3))
    batch = per_call(lambda: kin.inverse_kinematics_and_jacobian(P), number=3, repeat=5)

    def numpy_path():
        t, _, _, c2, s2, c3, s3, D = kin._leg_terms(P)
        return 2 * np.arctan(t), kin._jacobian_from_terms(c2, s2, c3, s3, D)

    base = per_call(numpy_path, number=3, repeat=5)
    rate = 1e5 / batch / 1e6
    rows.append(Row("model", "batched IK + J, 100k points", rate, "M points/s",
                    f"vectorised numpy {1e5 / base / 1e6:.2f} M/s", ">= 2.5 M/s",
                    verdict(rate, 2.5, higher_is_better=True)))
    return rows
