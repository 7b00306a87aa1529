"""Compiled kernels: kinematics and the model for the 1 kHz loop and the public fast path.

These are the "fast private inner-loop versions" beside the checked public functions of
:mod:`falconlfd.kinematics` and :mod:`falconlfd.dynamics`. The scalar kernels (``ik_jac``,
``fk`` ...) do **no input checking**; callers own that. The array kernels behind the public
functions (``ik_point``, ``ik_batch`` ...) check finiteness and report any failure by their
return value, and the public function then reruns its numpy path, which raises the error.
Outputs are written into caller-owned arrays (``out`` style), so a loop does not allocate.

Compilation: when numba is importable (the ``fast`` extra) and the environment variable
``FALCONLFD_JIT`` is not ``0``, every kernel is compiled with ``numba.njit(cache=True)``
(the cache lives beside this file, so only the first run compiles). Otherwise the same
functions run as plain Python, identical in result but much slower, and the public
functions take their numpy path instead (``make bench`` measures all three; the README's
"Benchmarks" section holds the one measured set of figures); the tests run both. This
module imports numba, so the math core imports it lazily, on first use.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .geometry import _A, _B, _C, _CP, _DE, _F, _R, _S, _SINGULAR, _SP, HOME

__all__ = [
    "JIT", "leg", "ik_jac", "ik_jac_jdot", "jdot", "solve3", "solve3T", "fk",
    "fk_track", "ik_point", "jac_point", "jdot_point", "ik_jac_jdot_point", "fk_point",
    "ik_batch", "jac_batch", "ik_jac_batch", "jdot_batch", "cartesian_model", "cartesian_model_point",
    "P_CM", "P_CI", "P_CS", "P_CD", "P_M", "P_G", "P_SINPHI", "P_VARPHI", "P_SIZE",
]


def _identity(fn):
    return fn


JIT = False
jit = _identity
if os.environ.get("FALCONLFD_JIT", "1") != "0":
    try:
        import numba

        def jit(fn):
            return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)

        JIT = True
    except ImportError:  # the `fast` extra is not installed: plain Python, same results
        pass

_CP0, _CP1, _CP2 = _CP
_SP0, _SP1, _SP2 = _SP
_HX, _HY, _HZ = HOME

# The parameter vector ``P`` of the kernels, :func:`falconlfd.dynamics.params_vector`: first
# the regressor's theta in the order of :data:`falconlfd.dynamics.PARAMETER_NAMES`, then the
# constants the model needs. Kernels index ``P`` only through these names.
#: c_m, input-link gravity coefficient (count).
P_CM = 0
#: c_I, actuator and link inertia (count s^2/rad).
P_CI = 1
#: c_s, dry (Coulomb) friction (count).
P_CS = 2
#: c_d, viscous damping (count s/rad).
P_CD = 3
#: m, effector mass parameter (count s^2/m^2).
P_M = 4
#: g, gravitational acceleration (m/s^2); the model's vector is [0, g, 0].
P_G = 5
#: sin(phi_i) of legs 1..3 at P_SINPHI, P_SINPHI + 1, P_SINPHI + 2.
P_SINPHI = 6
#: varphi, offset angle of the input link's centre of mass (rad).
P_VARPHI = 9
#: Length of ``P``.
P_SIZE = 10


@jit
def leg(x, y, z, cp, sp):
    """One leg's IK terms: ``(ok, theta1, c1, s1, c2, s2, c3, s3, D)``.

    ``c`` and ``s`` are cosines and sines of theta1..3 and ``D = a s3 sin(theta2 - theta1)``
    (the Jacobian row's denominator). ``ok`` is False out of reach or at a singular pose.
    """
    u = cp * x + sp * y - _R
    c3 = (-sp * x + cp * y - _S + _F) / _B
    s3sq = 1.0 - c3 * c3
    if s3sq <= 0.0:
        return False, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0
    s3 = math.sqrt(s3sq)
    k = _DE + _B * s3
    uc = u + _C
    zz = z * z
    kk = k * k
    um = uc - _A
    up = uc + _A
    l0 = zz + um * um - kk
    l2 = zz + up * up - kk
    l1 = -4.0 * _A * z
    disc = l1 * l1 - 4.0 * l0 * l2
    if disc < 0.0 or l2 == 0.0:
        return False, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0
    t = (-l1 - math.sqrt(disc)) / (2.0 * l2)
    tt = t * t
    den = 1.0 + tt
    c1 = (1.0 - tt) / den
    s1 = 2.0 * t / den
    c2 = (uc - _A * c1) / k
    s2sq = 1.0 - c2 * c2
    if s2sq < 0.0:
        return False, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0
    s2 = math.sqrt(s2sq)
    D = _A * s3 * (s2 * c1 - c2 * s1)
    if -_SINGULAR < D < _SINGULAR:
        return False, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0
    return True, 2.0 * math.atan(t), c1, s1, c2, s2, c3, s3, D


@jit
def _jrow(c2, s2, c3, s3, D, cp, sp, J, i):
    a = c2 * s3 / D
    b = c3 / D
    J[i, 0] = cp * a - sp * b
    J[i, 1] = sp * a + cp * b
    J[i, 2] = s2 * s3 / D


@jit
def ik_jac(x, y, z, q, J):
    """IK and Jacobian at (x, y, z) into ``q`` (3,) and ``J`` (3, 3); False out of reach."""
    ok0, t0, _, _, c2, s2, c3, s3, D = leg(x, y, z, _CP0, _SP0)
    if not ok0:
        return False
    _jrow(c2, s2, c3, s3, D, _CP0, _SP0, J, 0)
    ok1, t1, _, _, c2, s2, c3, s3, D = leg(x, y, z, _CP1, _SP1)
    if not ok1:
        return False
    _jrow(c2, s2, c3, s3, D, _CP1, _SP1, J, 1)
    ok2, t2, _, _, c2, s2, c3, s3, D = leg(x, y, z, _CP2, _SP2)
    if not ok2:
        return False
    _jrow(c2, s2, c3, s3, D, _CP2, _SP2, J, 2)
    q[0] = t0
    q[1] = t1
    q[2] = t2
    return True


@jit
def _jdot_row(c1, s1, c2, s2, c3, s3, D, cp, sp, xd, yd, zd, J, Jd, i):
    a = c2 * s3 / D
    b = c3 / D
    j0 = cp * a - sp * b
    j1 = sp * a + cp * b
    j2 = s2 * s3 / D
    J[i, 0] = j0
    J[i, 1] = j1
    J[i, 2] = j2
    ud = cp * xd + sp * yd
    vd = -sp * xd + cp * yd
    k = _DE + _B * s3
    th1d = j0 * xd + j1 * yd + j2 * zd
    th3d = -vd / (_B * s3)
    cos21 = c2 * c1 + s2 * s1
    sin21 = s2 * c1 - c2 * s1
    th2d = (-s2 * ud + c2 * zd - _A * cos21 * th1d) / k
    common = -s2 * th2d * s3 + c2 * c3 * th3d
    g = _A * (c3 * th3d * sin21 + s3 * cos21 * (th2d - th1d)) / D
    Jd[i, 0] = (cp * common + sp * s3 * th3d) / D - j0 * g
    Jd[i, 1] = (sp * common - cp * s3 * th3d) / D - j1 * g
    Jd[i, 2] = (c2 * th2d * s3 + s2 * c3 * th3d) / D - j2 * g


@jit
def ik_jac_jdot(x, y, z, xd, yd, zd, q, J, Jd):
    """IK, Jacobian and its time derivative in one pass; False out of reach."""
    ok0, t0, c1, s1, c2, s2, c3, s3, D = leg(x, y, z, _CP0, _SP0)
    if not ok0:
        return False
    _jdot_row(c1, s1, c2, s2, c3, s3, D, _CP0, _SP0, xd, yd, zd, J, Jd, 0)
    ok1, t1, c1, s1, c2, s2, c3, s3, D = leg(x, y, z, _CP1, _SP1)
    if not ok1:
        return False
    _jdot_row(c1, s1, c2, s2, c3, s3, D, _CP1, _SP1, xd, yd, zd, J, Jd, 1)
    ok2, t2, c1, s1, c2, s2, c3, s3, D = leg(x, y, z, _CP2, _SP2)
    if not ok2:
        return False
    _jdot_row(c1, s1, c2, s2, c3, s3, D, _CP2, _SP2, xd, yd, zd, J, Jd, 2)
    q[0] = t0
    q[1] = t1
    q[2] = t2
    return True


@jit
def jdot(x, y, z, xd, yd, zd, J, Jd):
    """Jacobian and its time derivative into ``J`` and ``Jd``; False out of reach."""
    ok0, _, c1, s1, c2, s2, c3, s3, D = leg(x, y, z, _CP0, _SP0)
    if not ok0:
        return False
    _jdot_row(c1, s1, c2, s2, c3, s3, D, _CP0, _SP0, xd, yd, zd, J, Jd, 0)
    ok1, _, c1, s1, c2, s2, c3, s3, D = leg(x, y, z, _CP1, _SP1)
    if not ok1:
        return False
    _jdot_row(c1, s1, c2, s2, c3, s3, D, _CP1, _SP1, xd, yd, zd, J, Jd, 1)
    ok2, _, c1, s1, c2, s2, c3, s3, D = leg(x, y, z, _CP2, _SP2)
    if not ok2:
        return False
    _jdot_row(c1, s1, c2, s2, c3, s3, D, _CP2, _SP2, xd, yd, zd, J, Jd, 2)
    return True


@jit
def _cramer(a, b, c, d, e, f, g, h, i, b0, b1, b2, out):
    """Solve [[a, b, c], [d, e, f], [g, h, i]] x = (b0, b1, b2) by Cramer's rule into ``out``."""
    A0 = e * i - f * h
    A1 = f * g - d * i
    A2 = d * h - e * g
    det = a * A0 + b * A1 + c * A2
    if det == 0.0 or det != det:
        return False
    inv = 1.0 / det
    out[0] = (A0 * b0 + (c * h - b * i) * b1 + (b * f - c * e) * b2) * inv
    out[1] = (A1 * b0 + (a * i - c * g) * b1 + (c * d - a * f) * b2) * inv
    out[2] = (A2 * b0 + (b * g - a * h) * b1 + (a * e - b * d) * b2) * inv
    return True


@jit
def solve3(A, b0, b1, b2, out):
    """Solve ``A x = b`` for a 3x3 ``A`` into ``out``; False if singular."""
    return _cramer(A[0, 0], A[0, 1], A[0, 2], A[1, 0], A[1, 1], A[1, 2], A[2, 0], A[2, 1], A[2, 2],
                   b0, b1, b2, out)


@jit
def solve3T(A, b0, b1, b2, out):
    """Solve ``A^T x = b`` (the torque map tau = J^-T F) into ``out``; False if singular."""
    return _cramer(A[0, 0], A[1, 0], A[2, 0], A[0, 1], A[1, 1], A[2, 1], A[0, 2], A[1, 2], A[2, 2],
                   b0, b1, b2, out)


@jit
def fk(q0, q1, q2, x, y, z, tol, max_iter, max_halvings, p, J):
    """Damped Newton forward kinematics.

    Writes the point into ``p`` (3,) and the Jacobian at the last iterate into ``J``.
    Returns ``(iterations, residual, converged)``.

    Each iteration evaluates IK and J at the iterate and the correction
    ``dx = J^-1 (q - IK(p))``; when ``max|dx| <= tol`` it returns ``p + dx`` (whose error
    is of order ``|dx|^2``). Otherwise it steps, halving the step up to ``max_halvings``
    times while it leaves the reach or raises the residual (libnifalcon's fixed 0.5 gain,
    made adaptive); a step shorter than 1 mm is taken as soon as it stays in reach.
    An unreachable start falls back to the mid-workspace point ``HOME`` (0, 0, 0.11).
    """
    qk = np.empty(3)
    dx = np.empty(3)
    Jn = np.empty((3, 3))
    if not ik_jac(x, y, z, qk, J):
        x, y, z = _HX, _HY, _HZ
        ik_jac(x, y, z, qk, J)
    res = max(abs(q0 - qk[0]), max(abs(q1 - qk[1]), abs(q2 - qk[2])))
    for it in range(1, max_iter + 1):
        if not solve3(J, q0 - qk[0], q1 - qk[1], q2 - qk[2], dx):
            p[0], p[1], p[2] = x, y, z
            return it, res, False
        dmax = max(abs(dx[0]), max(abs(dx[1]), abs(dx[2])))
        if dmax <= tol:
            p[0], p[1], p[2] = x + dx[0], y + dx[1], z + dx[2]
            return it, res, True
        step = 1.0
        accepted = False
        xn, yn, zn, resn = x, y, z, res
        for _ in range(max_halvings + 1):
            xn = x + step * dx[0]
            yn = y + step * dx[1]
            zn = z + step * dx[2]
            if ik_jac(xn, yn, zn, qk, Jn):
                resn = max(abs(q0 - qk[0]), max(abs(q1 - qk[1]), abs(q2 - qk[2])))
                if resn < res or step * dmax < 1e-3:
                    accepted = True
                    break
            step *= 0.5
        if not accepted:
            p[0], p[1], p[2] = x, y, z
            return it, res, False
        x, y, z, res = xn, yn, zn, resn
        J[:, :] = Jn
    p[0], p[1], p[2] = x, y, z
    return max_iter, res, False


# --------------------------------------------------------------------------------------
# the public functions' fast path (falconlfd.kinematics, falconlfd.dynamics)
#
# These take whole arrays, check that the input is finite and report failure by their
# return value; the public function then reruns its numpy path, which raises the error
# (so a kernel never has to format one). Outputs go into caller-owned arrays.
@jit
def _finite3(x, y, z):
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)


@jit
def ik_point(p, q):
    """IK of the point ``p`` (3,) into ``q`` (3,); False if non-finite or out of reach."""
    x, y, z = p[0], p[1], p[2]
    if not _finite3(x, y, z):
        return False
    ok0, t0, _, _, _, _, _, _, _ = leg(x, y, z, _CP0, _SP0)
    ok1, t1, _, _, _, _, _, _, _ = leg(x, y, z, _CP1, _SP1)
    ok2, t2, _, _, _, _, _, _, _ = leg(x, y, z, _CP2, _SP2)
    if not (ok0 and ok1 and ok2 and _finite3(t0, t1, t2)):
        return False
    q[0] = t0
    q[1] = t1
    q[2] = t2
    return True


@jit
def _jac3(x, y, z, J):
    ok0, t0, _, _, c2, s2, c3, s3, D = leg(x, y, z, _CP0, _SP0)
    if not ok0:
        return False
    _jrow(c2, s2, c3, s3, D, _CP0, _SP0, J, 0)
    ok1, t1, _, _, c2, s2, c3, s3, D = leg(x, y, z, _CP1, _SP1)
    if not ok1:
        return False
    _jrow(c2, s2, c3, s3, D, _CP1, _SP1, J, 1)
    ok2, t2, _, _, c2, s2, c3, s3, D = leg(x, y, z, _CP2, _SP2)
    if not ok2:
        return False
    _jrow(c2, s2, c3, s3, D, _CP2, _SP2, J, 2)
    return _finite3(t0, t1, t2)


@jit
def jac_point(p, J):
    """Jacobian at ``p`` (3,) into ``J`` (3, 3); False if non-finite or out of reach."""
    x, y, z = p[0], p[1], p[2]
    return _finite3(x, y, z) and _jac3(x, y, z, J)


@jit
def jdot_point(p, v, Jd):
    """J_dot at ``(p, v)`` into ``Jd`` (3, 3); False if non-finite or out of reach."""
    x, y, z = p[0], p[1], p[2]
    xd, yd, zd = v[0], v[1], v[2]
    if not (_finite3(x, y, z) and _finite3(xd, yd, zd)):
        return False
    q = np.empty(3)
    J = np.empty((3, 3))
    return ik_jac_jdot(x, y, z, xd, yd, zd, q, J, Jd) and _finite3(q[0], q[1], q[2])


@jit
def ik_jac_jdot_point(p, v, q, J, Jd):
    """IK, J and J_dot at ``(p, v)`` into ``q``, ``J``, ``Jd``; False if non-finite or out of reach."""
    x, y, z = p[0], p[1], p[2]
    xd, yd, zd = v[0], v[1], v[2]
    if not (_finite3(x, y, z) and _finite3(xd, yd, zd)):
        return False
    return ik_jac_jdot(x, y, z, xd, yd, zd, q, J, Jd) and _finite3(q[0], q[1], q[2])


@jit
def fk_point(q, guess, tol, max_iter, max_halvings, p):
    """:func:`fk` from ``guess`` (3,) into ``p`` (3,): True only if finite input converged."""
    if not (_finite3(q[0], q[1], q[2]) and _finite3(guess[0], guess[1], guess[2])):
        return False
    J = np.empty((3, 3))
    it, res, ok = fk(q[0], q[1], q[2], guess[0], guess[1], guess[2], tol, max_iter, max_halvings, p, J)
    return ok


@jit
def fk_track(q0, q1, q2, p, J, tol, max_iter, max_halvings):
    """One step of the encoder tracker: :func:`fk` warm-started from ``p`` (3,), retried
    once from ``HOME`` when that fails. On success ``p`` holds the new point (and ``J`` the
    Jacobian at the last iterate); on failure ``p`` is left unchanged.

    Returns ``(iterations, residual, converged)``, iterations of both attempts counted."""
    out = np.empty(3)
    it, res, ok = fk(q0, q1, q2, p[0], p[1], p[2], tol, max_iter, max_halvings, out, J)
    if not ok:
        it2, res, ok = fk(q0, q1, q2, _HX, _HY, _HZ, tol, max_iter, max_halvings, out, J)
        it += it2
    if ok:
        p[0], p[1], p[2] = out[0], out[1], out[2]
    return it, res, ok


@jit
def _legs_reach(x, y, z):
    """All three legs reach ``(x, y, z)`` without a singular pose."""
    ok0 = leg(x, y, z, _CP0, _SP0)[0]
    ok1 = leg(x, y, z, _CP1, _SP1)[0]
    ok2 = leg(x, y, z, _CP2, _SP2)[0]
    return ok0 and ok1 and ok2


@jit
def workspace_batch(P, margin, lo0, hi0, lo1, hi1, lo2, hi2, out):
    """``out[n]``: row ``n`` of ``P`` (n, 3) lies in the box ``[lo + margin, hi - margin]`` and
    the legs reach it and the six points ``margin`` away along each axis (the point alone at
    ``margin == 0``): :func:`falconlfd.kinematics.in_workspace` row by row. Rows are finite
    (the caller checks)."""
    for n in range(P.shape[0]):
        x, y, z = P[n, 0], P[n, 1], P[n, 2]
        ok = (lo0 + margin <= x <= hi0 - margin and lo1 + margin <= y <= hi1 - margin
              and lo2 + margin <= z <= hi2 - margin)
        if ok:
            if margin > 0.0:
                ok = (_legs_reach(x + margin, y, z) and _legs_reach(x - margin, y, z)
                      and _legs_reach(x, y + margin, z) and _legs_reach(x, y - margin, z)
                      and _legs_reach(x, y, z + margin) and _legs_reach(x, y, z - margin))
            else:
                ok = _legs_reach(x, y, z)
        out[n] = ok


@jit
def ik_batch(P, Q):
    """IK of each row of ``P`` (n, 3) into ``Q`` (n, 3); the number of rows that failed
    (non-finite or out of reach; their rows are left undefined)."""
    bad = 0
    for n in range(P.shape[0]):
        x, y, z = P[n, 0], P[n, 1], P[n, 2]
        ok0, t0, _, _, _, _, _, _, _ = leg(x, y, z, _CP0, _SP0)
        ok1, t1, _, _, _, _, _, _, _ = leg(x, y, z, _CP1, _SP1)
        ok2, t2, _, _, _, _, _, _, _ = leg(x, y, z, _CP2, _SP2)
        if ok0 and ok1 and ok2 and _finite3(x, y, z) and _finite3(t0, t1, t2):
            Q[n, 0] = t0
            Q[n, 1] = t1
            Q[n, 2] = t2
        else:
            bad += 1
    return bad


@jit
def jac_batch(P, JJ):
    """Jacobian at each row of ``P`` (n, 3) into ``JJ`` (n, 3, 3); the number of rows that failed."""
    bad = 0
    for n in range(P.shape[0]):
        x, y, z = P[n, 0], P[n, 1], P[n, 2]
        if not (_finite3(x, y, z) and _jac3(x, y, z, JJ[n])):
            bad += 1
    return bad


@jit
def ik_jac_batch(P, Q, JJ):
    """IK and Jacobian for each row of ``P`` (n, 3) into ``Q`` (n, 3) and ``JJ`` (n, 3, 3).

    Returns the number of rows that failed (non-finite or out of reach; left undefined)."""
    bad = 0
    for n in range(P.shape[0]):
        x, y, z = P[n, 0], P[n, 1], P[n, 2]
        if not (_finite3(x, y, z) and ik_jac(x, y, z, Q[n], JJ[n]) and _finite3(Q[n, 0], Q[n, 1], Q[n, 2])):
            bad += 1
    return bad


@jit
def jdot_batch(P, V, JD):
    """J_dot at each row of ``P`` (n, 3) with the velocities ``V`` (n, 3) or (1, 3) into
    ``JD`` (n, 3, 3); the number of rows that failed."""
    q = np.empty(3)
    J = np.empty((3, 3))
    bad = 0
    one = V.shape[0] == 1
    for n in range(P.shape[0]):
        x, y, z = P[n, 0], P[n, 1], P[n, 2]
        r = 0 if one else n
        xd, yd, zd = V[r, 0], V[r, 1], V[r, 2]
        if not (_finite3(x, y, z) and _finite3(xd, yd, zd)
                and ik_jac_jdot(x, y, z, xd, yd, zd, q, J, JD[n]) and _finite3(q[0], q[1], q[2])):
            bad += 1
    return bad


@jit
def cartesian_model(x, v, P, m, M, S, D, G):
    """The Cartesian model's terms (paper eq. 5) at (x, v) into M, S (3, 3), D, G (3,).

    ``P`` is :func:`falconlfd.dynamics.params_vector` and ``m`` the effector mass to use.
    Friction uses the exact sign of the joint rates. False out of reach.
    """
    q = np.empty(3)
    J = np.empty((3, 3))
    Jd = np.empty((3, 3))
    if not ik_jac_jdot(x[0], x[1], x[2], v[0], v[1], v[2], q, J, Jd):
        return False
    c_m, c_I, c_s, c_d = P[P_CM], P[P_CI], P[P_CS], P[P_CD]
    b = np.empty(3)
    sg = np.empty(3)
    for i in range(3):
        b[i] = P[P_SINPHI + i] * math.sin(q[i] + P[P_VARPHI])
        w = J[i, 0] * v[0] + J[i, 1] * v[1] + J[i, 2] * v[2]
        sg[i] = 1.0 if w > 0.0 else (-1.0 if w < 0.0 else 0.0)
    for i in range(3):
        for j in range(3):
            jtj = J[0, i] * J[0, j] + J[1, i] * J[1, j] + J[2, i] * J[2, j]
            M[i, j] = c_I * jtj
            S[i, j] = c_I * (J[0, i] * Jd[0, j] + J[1, i] * Jd[1, j] + J[2, i] * Jd[2, j]) + c_d * jtj
        M[i, i] += m
        D[i] = c_s * (J[0, i] * sg[0] + J[1, i] * sg[1] + J[2, i] * sg[2])
        G[i] = c_m * (J[0, i] * b[0] + J[1, i] * b[1] + J[2, i] * b[2])
    G[1] += m * P[P_G]
    return True


@jit
def cartesian_model_point(p, v, P, M, S, D, G):
    """:func:`cartesian_model` with the mass of ``P``; False if non-finite or out of reach."""
    if not (_finite3(p[0], p[1], p[2]) and _finite3(v[0], v[1], v[2])):
        return False
    return cartesian_model(p, v, P, P[P_M], M, S, D, G)
