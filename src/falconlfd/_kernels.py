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
    "fk_track", "ik_point", "jac_point", "ik_jac_point", "jdot_point", "ik_jac_jdot_point", "fk_point",
    "POINT_SIGNATURES", "point_entries",
    "ik_batch", "jac_batch", "ik_jac_batch", "jdot_batch", "cartesian_model", "cartesian_model_point",
    "P_CM", "P_CI", "P_CS", "P_CD", "P_M", "P_G", "P_SINPHI", "P_VARPHI", "P_SIZE",
]


def _identity(fn):
    return fn


JIT = False
jit = _identity
inline = _identity
jit_point = _identity
if os.environ.get("FALCONLFD_JIT", "1") != "0":
    try:
        import numba

        def jit(fn):
            return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)

        def inline(fn):
            """:func:`jit`, and inlined into every kernel that calls it (numba's IR inlining:
            the same operations in the same order, without a call, its argument passing and
            the reference counting of array arguments)."""
            return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(fn)

        def jit_point(fn):
            """:func:`jit` for the point kernels the public functions call, keeping the GIL
            (releasing it and taking it back costs about what ``ik_point`` computes)."""
            return numba.njit(cache=True, error_model="numpy")(fn)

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


@inline
def _leg_t(x, y, z, cp, sp):
    """One leg's IK terms: ``(ok, t, c1, s1, c2, s2, c3, s3, D)``, ``t = tan(theta1 / 2)``.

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
    return True, t, c1, s1, c2, s2, c3, s3, D


@inline
def _theta3(t0, t1, t2):
    """The actuated angles ``2 atan(t)`` of the three legs' :func:`_leg_t` tangents.

    Each is finite unless its ``t`` is NaN (``atan`` of an infinity is finite), so a kernel
    that needs only the Jacobian checks ``t`` instead (:func:`_notnan3`), without ``atan``."""
    return 2.0 * math.atan(t0), 2.0 * math.atan(t1), 2.0 * math.atan(t2)


@inline
def _notnan3(x, y, z):
    return x == x and y == y and z == z


@inline
def leg(x, y, z, cp, sp):
    """One leg's IK terms: ``(ok, theta1, c1, s1, c2, s2, c3, s3, D)``, :func:`_leg_t` with
    the angle ``theta1 = 2 atan(t)`` in place of ``t``."""
    ok, t, c1, s1, c2, s2, c3, s3, D = _leg_t(x, y, z, cp, sp)
    return ok, 2.0 * math.atan(t), c1, s1, c2, s2, c3, s3, D


@inline
def _jrow(c2, s2, c3, s3, D, cp, sp, J, i):
    a = c2 * s3 / D
    b = c3 / D
    J[i, 0] = cp * a - sp * b
    J[i, 1] = sp * a + cp * b
    J[i, 2] = s2 * s3 / D


@inline
def _legs_jac(x, y, z, J):
    """IK and the Jacobian's rows of the three legs at (x, y, z), the rows into ``J``.

    Returns ``(ok, t of legs 1..3)``, the tangents of :func:`_leg_t` (:func:`_theta3` turns
    them into angles); ``ok`` is False out of reach (the rows of the legs before the first
    one out of reach are written, the rest are not)."""
    ok0, t0, _, _, c2, s2, c3, s3, D = _leg_t(x, y, z, _CP0, _SP0)
    if not ok0:
        return False, 0.0, 0.0, 0.0
    _jrow(c2, s2, c3, s3, D, _CP0, _SP0, J, 0)
    ok1, t1, _, _, c2, s2, c3, s3, D = _leg_t(x, y, z, _CP1, _SP1)
    if not ok1:
        return False, 0.0, 0.0, 0.0
    _jrow(c2, s2, c3, s3, D, _CP1, _SP1, J, 1)
    ok2, t2, _, _, c2, s2, c3, s3, D = _leg_t(x, y, z, _CP2, _SP2)
    if not ok2:
        return False, 0.0, 0.0, 0.0
    _jrow(c2, s2, c3, s3, D, _CP2, _SP2, J, 2)
    return True, t0, t1, t2


@jit
def ik_jac(x, y, z, q, J):
    """IK and Jacobian at (x, y, z) into ``q`` (3,) and ``J`` (3, 3); False out of reach."""
    ok, t0, t1, t2 = _legs_jac(x, y, z, J)
    if ok:
        q[0], q[1], q[2] = _theta3(t0, t1, t2)
    return ok


@inline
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


@inline
def _legs_jdot(x, y, z, xd, yd, zd, J, Jd):
    """IK, the Jacobian's and its derivative's rows of the three legs, into ``J`` and ``Jd``.

    Returns ``(ok, t of legs 1..3)`` as :func:`_legs_jac`."""
    ok0, t0, c1, s1, c2, s2, c3, s3, D = _leg_t(x, y, z, _CP0, _SP0)
    if not ok0:
        return False, 0.0, 0.0, 0.0
    _jdot_row(c1, s1, c2, s2, c3, s3, D, _CP0, _SP0, xd, yd, zd, J, Jd, 0)
    ok1, t1, c1, s1, c2, s2, c3, s3, D = _leg_t(x, y, z, _CP1, _SP1)
    if not ok1:
        return False, 0.0, 0.0, 0.0
    _jdot_row(c1, s1, c2, s2, c3, s3, D, _CP1, _SP1, xd, yd, zd, J, Jd, 1)
    ok2, t2, c1, s1, c2, s2, c3, s3, D = _leg_t(x, y, z, _CP2, _SP2)
    if not ok2:
        return False, 0.0, 0.0, 0.0
    _jdot_row(c1, s1, c2, s2, c3, s3, D, _CP2, _SP2, xd, yd, zd, J, Jd, 2)
    return True, t0, t1, t2


@jit
def ik_jac_jdot(x, y, z, xd, yd, zd, q, J, Jd):
    """IK, Jacobian and its time derivative in one pass; False out of reach."""
    ok, t0, t1, t2 = _legs_jdot(x, y, z, xd, yd, zd, J, Jd)
    if ok:
        q[0], q[1], q[2] = _theta3(t0, t1, t2)
    return ok


@jit
def jdot(x, y, z, xd, yd, zd, J, Jd):
    """Jacobian and its time derivative into ``J`` and ``Jd``; False out of reach."""
    return _legs_jdot(x, y, z, xd, yd, zd, J, Jd)[0]


@inline
def _cramer(a, b, c, d, e, f, g, h, i, b0, b1, b2):
    """Solve [[a, b, c], [d, e, f], [g, h, i]] x = (b0, b1, b2) by Cramer's rule.

    Returns ``(ok, x0, x1, x2)``; ``ok`` is False (and x zero) if the matrix is singular."""
    A0 = e * i - f * h
    A1 = f * g - d * i
    A2 = d * h - e * g
    det = a * A0 + b * A1 + c * A2
    if det == 0.0 or det != det:
        return False, 0.0, 0.0, 0.0
    inv = 1.0 / det
    return (True, (A0 * b0 + (c * h - b * i) * b1 + (b * f - c * e) * b2) * inv,
            (A1 * b0 + (a * i - c * g) * b1 + (c * d - a * f) * b2) * inv,
            (A2 * b0 + (b * g - a * h) * b1 + (a * e - b * d) * b2) * inv)


@inline
def _put3(ok, x0, x1, x2, out):
    """``out[:] = (x0, x1, x2)`` when ``ok``; returns ``ok``."""
    if ok:
        out[0] = x0
        out[1] = x1
        out[2] = x2
    return ok


@jit
def solve3(A, b0, b1, b2, out):
    """Solve ``A x = b`` for a 3x3 ``A`` into ``out``; False if singular."""
    ok, x0, x1, x2 = _cramer(A[0, 0], A[0, 1], A[0, 2], A[1, 0], A[1, 1], A[1, 2], A[2, 0], A[2, 1],
                             A[2, 2], b0, b1, b2)
    return _put3(ok, x0, x1, x2, out)


@jit
def solve3T(A, b0, b1, b2, out):
    """Solve ``A^T x = b`` (the torque map tau = J^-T F) into ``out``; False if singular."""
    ok, x0, x1, x2 = _cramer(A[0, 0], A[1, 0], A[2, 0], A[0, 1], A[1, 1], A[2, 1], A[0, 2], A[1, 2],
                             A[2, 2], b0, b1, b2)
    return _put3(ok, x0, x1, x2, out)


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
    Jn = np.empty((3, 3))
    ok, t0, t1, t2 = _legs_jac(x, y, z, J)
    if not ok:
        x, y, z = _HX, _HY, _HZ
        ok, t0, t1, t2 = _legs_jac(x, y, z, J)
    t0, t1, t2 = _theta3(t0, t1, t2)  # the angles from here on
    res = max(abs(q0 - t0), max(abs(q1 - t1), abs(q2 - t2)))
    for it in range(1, max_iter + 1):
        ok, d0, d1, d2 = _cramer(J[0, 0], J[0, 1], J[0, 2], J[1, 0], J[1, 1], J[1, 2], J[2, 0], J[2, 1],
                                 J[2, 2], q0 - t0, q1 - t1, q2 - t2)
        if not ok:
            p[0], p[1], p[2] = x, y, z
            return it, res, False
        dmax = max(abs(d0), max(abs(d1), abs(d2)))
        if dmax <= tol:
            p[0], p[1], p[2] = x + d0, y + d1, z + d2
            return it, res, True
        step = 1.0
        accepted = False
        xn, yn, zn, resn = x, y, z, res
        u0, u1, u2 = t0, t1, t2
        for _ in range(max_halvings + 1):
            xn = x + step * d0
            yn = y + step * d1
            zn = z + step * d2
            ok, u0, u1, u2 = _legs_jac(xn, yn, zn, Jn)
            if ok:
                u0, u1, u2 = _theta3(u0, u1, u2)
                resn = max(abs(q0 - u0), max(abs(q1 - u1), abs(q2 - u2)))
                if resn < res or step * dmax < 1e-3:
                    accepted = True
                    break
            step *= 0.5
        if not accepted:
            p[0], p[1], p[2] = x, y, z
            return it, res, False
        x, y, z, res = xn, yn, zn, resn
        t0, t1, t2 = u0, u1, u2
        J[:, :] = Jn
    p[0], p[1], p[2] = x, y, z
    return max_iter, res, False


# --------------------------------------------------------------------------------------
# the public functions' fast path (falconlfd.kinematics, falconlfd.dynamics)
#
# These take whole arrays, check that the input is finite and report failure by their
# return value; the public function then reruns its numpy path, which raises the error
# (so a kernel never has to format one). Outputs go into caller-owned arrays.
@inline
def _finite3(x, y, z):
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)


@jit_point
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


@inline
def _jac3(x, y, z, J):
    """Jacobian at (x, y, z) into ``J``; False out of reach or with a non-finite angle."""
    ok, t0, t1, t2 = _legs_jac(x, y, z, J)
    return ok and _notnan3(t0, t1, t2)


@inline
def _ik_jac3(x, y, z, q, J):
    """IK and Jacobian at (x, y, z) into ``q`` and ``J``; False out of reach or non-finite."""
    ok, t0, t1, t2 = _legs_jac(x, y, z, J)
    if not ok:
        return False
    q[0], q[1], q[2] = _theta3(t0, t1, t2)
    return _finite3(q[0], q[1], q[2])


@jit_point
def jac_point(p, J):
    """Jacobian at ``p`` (3,) into ``J`` (3, 3); False if non-finite or out of reach."""
    x, y, z = p[0], p[1], p[2]
    return _finite3(x, y, z) and _jac3(x, y, z, J)


@jit_point
def ik_jac_point(p, q, J):
    """IK and Jacobian at ``p`` (3,) into ``q`` (3,) and ``J`` (3, 3); False if non-finite or
    out of reach."""
    x, y, z = p[0], p[1], p[2]
    return _finite3(x, y, z) and _ik_jac3(x, y, z, q, J)


@jit_point
def jdot_point(p, v, Jd):
    """J_dot at ``(p, v)`` into ``Jd`` (3, 3); False if non-finite or out of reach."""
    x, y, z = p[0], p[1], p[2]
    xd, yd, zd = v[0], v[1], v[2]
    if not (_finite3(x, y, z) and _finite3(xd, yd, zd)):
        return False
    J = np.empty((3, 3))
    ok, t0, t1, t2 = _legs_jdot(x, y, z, xd, yd, zd, J, Jd)
    return ok and _notnan3(t0, t1, t2)


@jit
def ik_jac_jdot_point(p, v, q, J, Jd):
    """IK, J and J_dot at ``(p, v)`` into ``q``, ``J``, ``Jd``; False if non-finite or out of reach."""
    x, y, z = p[0], p[1], p[2]
    xd, yd, zd = v[0], v[1], v[2]
    if not (_finite3(x, y, z) and _finite3(xd, yd, zd)):
        return False
    ok, t0, t1, t2 = _legs_jdot(x, y, z, xd, yd, zd, J, Jd)
    if not ok:
        return False
    q[0], q[1], q[2] = _theta3(t0, t1, t2)
    return _finite3(q[0], q[1], q[2])


@jit_point
def fk_point(q, guess, tol, max_iter, max_halvings, continuation_steps, p):
    """:func:`fk` from ``guess`` (3,) into ``p`` (3,): True only if the input is finite, the
    constants are in range (``tol > 0``, ``max_iter >= 1``, ``max_halvings >= 0``,
    ``continuation_steps >= 0``, the last unused here) and Newton converged."""
    if not (tol > 0.0 and max_iter >= 1 and max_halvings >= 0 and continuation_steps >= 0
            and _finite3(q[0], q[1], q[2]) and _finite3(guess[0], guess[1], guess[2])):
        return False
    J = np.empty((3, 3))
    it, res, ok = fk(q[0], q[1], q[2], guess[0], guess[1], guess[2], tol, max_iter, max_halvings, p, J)
    return ok


#: The signatures of the point kernels' direct entries (:func:`point_entries`): inputs of
#: any strides (``float64[:]``: a strided view of shape (3,) too), outputs C-contiguous.
POINT_SIGNATURES = {
    "ik_point": "(float64[:], float64[::1])",
    "jac_point": "(float64[:], float64[:, ::1])",
    "ik_jac_point": "(float64[:], float64[::1], float64[:, ::1])",
    "jdot_point": "(float64[:], float64[:], float64[:, ::1])",
    "fk_point": "(float64[:], float64[:], float64, int64, int64, int64, float64[::1])",
}


def point_entries() -> dict:
    """The compiled point kernels of :data:`POINT_SIGNATURES`, to call directly.

    Called, a kernel's dispatcher works out the numba type of every argument and picks the
    compiled version for them (about 0.15 us a call here, more than ``ik_point`` computes);
    the compiled function of one signature (numba's ``get_overload``) skips that, so its
    caller must pass exactly these types: float64 ndarrays of shape (3,) or (3, 3), never
    another dtype or number of dimensions, and Python floats and ints (an int beyond int64
    raises OverflowError). The public functions of :mod:`falconlfd.kinematics` check that
    before every call. Without numba the plain functions are returned.
    """
    out = {}
    for name, sig in POINT_SIGNATURES.items():
        kernel = globals()[name]
        if JIT and hasattr(kernel, "get_overload"):  # else the dispatcher (safe, slower)
            kernel.compile(sig)  # from numba's cache after the first run
            kernel = kernel.get_overload(sig)
        out[name] = kernel
    return out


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
    ok0 = _leg_t(x, y, z, _CP0, _SP0)[0]
    ok1 = _leg_t(x, y, z, _CP1, _SP1)[0]
    ok2 = _leg_t(x, y, z, _CP2, _SP2)[0]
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
        if not (_finite3(x, y, z) and _ik_jac3(x, y, z, Q[n], JJ[n])):
            bad += 1
    return bad


@jit
def jdot_batch(P, V, JD):
    """J_dot at each row of ``P`` (n, 3) with the velocities ``V`` (n, 3) or (1, 3) into
    ``JD`` (n, 3, 3); the number of rows that failed."""
    J = np.empty((3, 3))
    bad = 0
    one = V.shape[0] == 1
    for n in range(P.shape[0]):
        x, y, z = P[n, 0], P[n, 1], P[n, 2]
        r = 0 if one else n
        xd, yd, zd = V[r, 0], V[r, 1], V[r, 2]
        if not (_finite3(x, y, z) and _finite3(xd, yd, zd)):
            bad += 1
            continue
        ok, t0, t1, t2 = _legs_jdot(x, y, z, xd, yd, zd, J, JD[n])
        if not (ok and _notnan3(t0, t1, t2)):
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
    ok, t0, t1, t2 = _legs_jdot(x[0], x[1], x[2], v[0], v[1], v[2], J, Jd)
    if not ok:
        return False
    q[0], q[1], q[2] = _theta3(t0, t1, t2)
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
