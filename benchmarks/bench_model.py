"""Foundation figures: per-call cost of the kinematics and the model, and batch throughput.

Each public function is timed beside the private kernel it dispatches to and beside the
vectorised numpy path it falls back to (the one that runs without numba), in the same run.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import time

import numpy as np

from _harness import Row, per_call, verdict
from falconlfd import _kernels as K
from falconlfd import dynamics as dyn
from falconlfd import kinematics as kin

US = 1e6


def _plain_python(p: np.ndarray, near: np.ndarray) -> tuple[float, float]:
    """CPU time per call of the kernels ``ik_jac`` and warm ``fk`` as plain Python.

    In a child process with ``FALCONLFD_JIT=0``: in this one a kernel's ``py_func`` would
    still call its compiled helpers.
    """
    code = (
        "import sys, time\n"
        f"sys.path.insert(0, {str(pathlib.Path(__file__).resolve().parent)!r})\n"
        "import numpy as np\n"
        "from _harness import per_call\n"
        "from falconlfd import _kernels as K, kinematics as kin\n"
        f"p, near = np.array({p.tolist()!r}), np.array({near.tolist()!r})\n"
        "q = kin.inverse_kinematics(p)\n"
        "qo, J, po = np.empty(3), np.empty((3, 3)), np.empty(3)\n"
        "x, y, z = (float(c) for c in p); q0, q1, q2 = (float(c) for c in q)\n"
        "nx, ny, nz = (float(c) for c in near)\n"
        "a = per_call(lambda: K.ik_jac(x, y, z, qo, J), number=300, clock=time.thread_time)\n"
        "b = per_call(lambda: K.fk(q0, q1, q2, nx, ny, nz, 1e-9, 30, 12, po, J), number=100,\n"
        "             clock=time.thread_time)\n"
        "assert not K.JIT\n"
        "print(a, b)\n")
    env = dict(os.environ, FALCONLFD_JIT="0")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    a, b = out.stdout.split()
    return float(a), float(b)


def _one_point(rows: list[Row]) -> None:
    p = np.array([0.01, 0.02, 0.12])
    v = np.array([0.1, -0.05, 0.08])
    near = p + 1e-4 / np.sqrt(3)  # 0.1 mm away: a warm start
    q = kin.inverse_kinematics(p)
    qo, J, Jd, po = np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    x, y, z = (float(c) for c in p)
    xd, yd, zd = (float(c) for c in v)
    q0, q1, q2 = (float(c) for c in q)
    nx, ny, nz = (float(c) for c in near)
    tag = "compiled, numba" if K.JIT else "plain Python, numba absent"
    wall: dict[str, float] = {}

    def cpu(key: str, fn, number: int = 2000) -> float:
        """CPU time per call (the verdicts); the wall time per call goes to ``wall``."""
        wall[key] = per_call(fn, number=number)
        return per_call(fn, number=number, clock=time.thread_time)

    # private kernels (no checks, scalars in, caller-owned outputs)
    k_ikj = cpu("k_ikj", lambda: K.ik_jac(x, y, z, qo, J))
    k_jd = cpu("k_jd", lambda: K.jdot(x, y, z, xd, yd, zd, J, Jd))
    k_fk = cpu("k_fk", lambda: K.fk(q0, q1, q2, nx, ny, nz, 1e-9, 30, 12, po, J))
    it = K.fk(q0, q1, q2, nx, ny, nz, 1e-9, 30, 12, po, J)[0]
    err = float(np.abs(po - p).max())
    # public API (checked, dispatching to the kernels when numba is present)
    a_ik = cpu("a_ik", lambda: kin.inverse_kinematics(p))
    a_j = cpu("a_j", lambda: kin.jacobian(p))
    a_jd = cpu("a_jd", lambda: kin.jacobian_derivative(p, v))
    a_fk = cpu("a_fk", lambda: kin.forward_kinematics(q, near))
    a_ikj = cpu("a_ikj", lambda: kin.inverse_kinematics_and_jacobian(p))  # IK and J in one call
    # the numpy path the public functions take without numba
    n_ik = cpu("n_ik", lambda: kin._inverse_kinematics_numpy(p), number=300)
    n_j = cpu("n_j", lambda: kin._jacobian_numpy(p), number=300)
    n_jd = cpu("n_jd", lambda: kin._jacobian_derivative_numpy(p, v), number=300)
    if K.JIT:  # the same kernels run as plain Python (what FALCONLFD_JIT=0 or no numba runs)
        p_ikj, p_fk = _plain_python(p, near)
        rows.append(Row("model", "kernel IK + J, compiled vs plain Python (CPU time)", p_ikj / k_ikj,
                        "x faster", f"compiled {k_ikj * US:.2f} us; plain Python {p_ikj * US:.1f} us"))
        rows.append(Row("model", "kernel warm FK, compiled vs plain Python (CPU time)", p_fk / k_fk,
                        "x faster", f"compiled {k_fk * US:.2f} us; plain Python {p_fk * US:.1f} us"))
    rows.append(Row("model", f"IK, public inverse_kinematics ({tag}), CPU time", a_ik * US, "us/call",
                    f"numpy path {n_ik * US:.1f} us; wall {wall['a_ik'] * US:.2f} us"))
    rows.append(Row("model", "J, public jacobian, CPU time", a_j * US, "us/call",
                    f"numpy path {n_j * US:.1f} us; kernel IK + J {k_ikj * US:.2f} us; "
                    f"wall {wall['a_j'] * US:.2f} us"))
    rows.append(Row("model", "J_dot, public jacobian_derivative, CPU time", a_jd * US, "us/call",
                    f"numpy path {n_jd * US:.1f} us; kernel J + J_dot {k_jd * US:.2f} us; "
                    f"wall {wall['a_jd'] * US:.2f} us"))
    rows.append(Row("model", f"warm FK 0.1 mm -> 1e-9 m ({it} it., err {err:.0e} m), public, CPU time",
                    a_fk * US, "us/call", f"kernel {k_fk * US:.2f} us; wall {wall['a_fk'] * US:.2f} us"))
    total = (a_ik + a_j + a_jd + a_fk) * US
    total_wall = (wall["a_ik"] + wall["a_j"] + wall["a_jd"] + wall["a_fk"]) * US
    kern = (k_ikj + k_jd + k_fk) * US
    numpy_total = (n_ik + n_j + n_jd) * US
    rows.append(Row("model", "one point, public API: IK + J + J_dot + warm FK, CPU time", total, "us",
                    f"wall {total_wall:.2f} us; kernels {kern:.2f} us; numpy path (without FK) "
                    f"{numpy_total:.0f} us", "<= 5 us", verdict(total, 5)))
    one_call = (a_ikj + a_jd + a_fk) * US
    one_call_wall = (wall["a_ikj"] + wall["a_jd"] + wall["a_fk"]) * US
    rows.append(Row("model", "one point, public API: IK and J in one call "
                    "(inverse_kinematics_and_jacobian) + J_dot + warm FK, CPU time", one_call, "us",
                    f"wall {one_call_wall:.2f} us; IK + J call {a_ikj * US:.2f} us (two calls "
                    f"{(a_ik + a_j) * US:.2f} us)", "<= 5 us", verdict(one_call, 5)))
    cm = cpu("cm", lambda: dyn.cartesian_model(p, v))
    cm_np = cpu("cm_np", lambda: dyn._cartesian_model_numpy(p, v), number=300)
    P_vec = dyn.params_vector(dyn.PAPER_PARAMETERS)
    M, S, D, G = np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
    cmk = cpu("cmk", lambda: K.cartesian_model(p, v, P_vec, 486.0, M, S, D, G))
    rows.append(Row("model", "Cartesian model M_x, S_x, D_x, G_x, public cartesian_model, CPU time", cm * US,
                    "us/call", f"kernel {cmk * US:.2f} us; numpy path {cm_np * US:.1f} us; "
                    f"wall {wall['cm'] * US:.2f} us"))


def _batches(rows: list[Row]) -> None:
    n = 100_000
    P = np.random.default_rng(0).uniform([-0.03, -0.03, 0.09], [0.03, 0.03, 0.14], (n, 3))
    Q, JJ = np.empty((n, 3)), np.empty((n, 3, 3))

    def rate(fn, clock=time.thread_time):
        return n / per_call(fn, number=3, repeat=5, clock=clock) / 1e6

    one = rate(lambda: kin.inverse_kinematics_and_jacobian(P))
    one_wall = rate(lambda: kin.inverse_kinematics_and_jacobian(P), time.perf_counter)
    two = rate(lambda: (kin.inverse_kinematics(P), kin.jacobian(P)))
    kern = rate(lambda: K.ik_jac_batch(P, Q, JJ))
    base = rate(lambda: kin._inverse_kinematics_and_jacobian_numpy(P))
    rows.append(Row("model", "batched IK + J, 100k points, public inverse_kinematics_and_jacobian, CPU time",
                    one, "M points/s", f"wall {one_wall:.2f} M/s; kernel {kern:.2f} M/s; vectorised numpy "
                    f"{base:.2f} M/s", ">= 5 M/s", verdict(one, 5, higher_is_better=True)))
    rows.append(Row("model", "batched IK + J, 100k points, public inverse_kinematics then jacobian, CPU time",
                    two, "M points/s", f"vectorised numpy {base:.2f} M/s (one pass)", ">= 5 M/s",
                    verdict(two, 5, higher_is_better=True)))


def run() -> list[Row]:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    rows: list[Row] = [Row("model", "machine load (1-min average) when this area started", load, "tasks",
                           f"{os.cpu_count()} cores; figures above ~1 task per core are contended")]
    _one_point(rows)
    _batches(rows)
    return rows
