r"""Kinematics of the Novint Falcon: inverse, forward, Jacobian and its derivative.

Frame (FALCON.md section 1, libnifalcon's): origin on the device axis in the plane of the
leg bases, x right, y up, z along the axis towards the user. Metres, radians, seconds.

Symbols
-------
=========  ===========================================  ============  =====
symbol     meaning                                      shape         unit
=========  ===========================================  ============  =====
``p``      end-effector position (x, y, z)              (..., 3)      m
``v``      end-effector velocity                        (..., 3)      m/s
``q``      actuated angles theta1 of legs 1..3          (..., 3)      rad
``theta``  all leg angles, ``theta[..., i, j]`` =       (..., 3, 3)   rad
           theta_{j+1} of leg i+1
``J``      Jacobian, :math:`\dot q = J \dot x`          (..., 3, 3)   rad/m
``J_dot``  its time derivative                          (..., 3, 3)   rad/(m s)
``ticks``  encoder counts                               (..., 3)      1
=========  ===========================================  ============  =====

Each leg i is rotated into its own frame by its base angle :math:`\phi_i`,

.. math::
    u = \cos\phi_i x + \sin\phi_i y - r, \quad v = -\sin\phi_i x + \cos\phi_i y - s,
    \quad w = z

and obeys :math:`u + c = a\cos\theta_1 + k\cos\theta_2`, :math:`w = a\sin\theta_1 +
k\sin\theta_2`, :math:`v = b\cos\theta_3 - f`, :math:`k = d + e + b\sin\theta_3`.
The closed-form inverse follows FALCON.md section 2 (after Stamper's thesis, the paper's
reference [11]); the Jacobian row of leg i (FALCON.md section 3, paper eq. 1) is

.. math::
    J_i = \frac{[\cos\phi_i c_2 s_3 - \sin\phi_i c_3,\;
                 \sin\phi_i c_2 s_3 + \cos\phi_i c_3,\; s_2 s_3]}
               {a s_3 \sin(\theta_2 - \theta_1)}.

Two implementations sit side by side, behind one public function each. When numba is
installed (the ``fast`` extra, and ``FALCONLFD_JIT`` is not ``0``), the public functions
dispatch one point and batches to the compiled kernels of :mod:`falconlfd._kernels`; their
input check is a quick test for a float64 ndarray of shape ``(3,)`` (or ``(..., 3)``), the
finiteness and range checks run inside the kernel, and one point calls the kernel's
compiled function directly (:func:`falconlfd._kernels.point_entries`, without numba's type
dispatch, which that quick test makes safe). Without numba, and whenever a kernel reports a
failure (a non-finite or unreachable point), the vectorised numpy path below runs: it is
the reference, and it is the only code that raises, so both paths give the same results
(to rounding) and exactly the same errors. The tests check one against the other, for
single points and batches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .errors import ConvergenceError, InputError, UnreachableError
from .geometry import (
    _A,
    _B,
    _C,
    _CP,
    _DE,
    _F,
    _R,
    _S,
    _SINGULAR,
    _SP,
    ENCODER_DEG_PER_TICK,
    ENCODER_OFFSET_DEG,
    GEOMETRY,
    HOME,
    Geometry,
)

__all__ = [
    "Geometry",
    "GEOMETRY",
    "HOME",
    "FKResult",
    "FKSettings",
    "FK_SETTINGS",
    "FK_COUNT_MAX",
    "leg_angles",
    "inverse_kinematics",
    "jacobian",
    "inverse_kinematics_and_jacobian",
    "jacobian_derivative",
    "forward_kinematics",
    "forward_kinematics_result",
    "ticks_to_angles",
    "angles_to_ticks",
    "in_workspace",
    "WORKSPACE_BOX",
]


#: Axis-aligned box (m) of the documented ~10 cm workspace, used by :func:`in_workspace`.
WORKSPACE_BOX = ((-0.06, 0.06), (-0.065, 0.065), (0.055, 0.185))

_CP_ARR = np.array(_CP)
_SP_ARR = np.array(_SP)
_RAD_PER_TICK = math.radians(ENCODER_DEG_PER_TICK)
_OFFSET_RAD = math.radians(ENCODER_OFFSET_DEG)


_F64 = np.dtype(np.float64)
_HOME_ARR = np.array(HOME)  # the default guess of the fast path (never written)
_S3 = (3,)
_ndarray = np.ndarray
_empty = np.empty

#: The compiled kernels module once loaded (None: not looked at yet; False: numba absent or
#: disabled, the numpy path serves every call).
_FAST = None
#: The point kernels' compiled functions, called directly (:func:`falconlfd._kernels.
#: point_entries`: no type dispatch, so only exact float64 arrays of shape (3,) are passed);
#: bound with ``_FAST`` (None before, False without numba).
_ik_point = _jac_point = _ik_jac_point = _jdot_point = _fk_point = None


def _load_fast():
    """Import the kernels on first use (numba's import is slow; the core imports without it)."""
    global _FAST, _ik_point, _jac_point, _ik_jac_point, _jdot_point, _fk_point
    from . import _kernels

    if _kernels.JIT:
        e = _kernels.point_entries()
        _ik_point, _jac_point, _ik_jac_point = e["ik_point"], e["jac_point"], e["ik_jac_point"]
        _jdot_point, _fk_point = e["jdot_point"], e["fk_point"]
    else:
        _ik_point = _jac_point = _ik_jac_point = _jdot_point = _fk_point = False
    _FAST = _kernels if _kernels.JIT else False
    return _FAST


def _as_array(p) -> np.ndarray:
    """``p`` as a float ndarray, without a copy when it is one already (the fast check)."""
    if type(p) is _ndarray and p.dtype is _F64:
        return p
    return np.asarray(p, dtype=float)


_SHAPE3 = (3,)
_FLOAT64 = np.dtype(np.float64)


def _rows(p: np.ndarray) -> np.ndarray:
    """A batch of shape (..., 3) as a C-contiguous (n, 3) array for the batch kernels
    (a view, not a copy, when it is C-contiguous already)."""
    return np.ascontiguousarray(p.reshape(-1, 3))


# --------------------------------------------------------------------------------------
# input checks
def _as_points(p, name: str = "p") -> np.ndarray:
    arr = np.asarray(p, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise InputError(f"{name} must have shape (..., 3), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr if arr.size <= 9 else 'non-finite values'}")
    return arr


# --------------------------------------------------------------------------------------
# vectorised numpy implementation
def _leg_terms_unchecked(p: np.ndarray):
    """Per-leg intermediate quantities (each shape (..., 3)) and the out-of-reach mask."""
    x = p[..., 0:1]
    y = p[..., 1:2]
    w = p[..., 2:3]
    u = _CP_ARR * x + _SP_ARR * y - _R
    v = -_SP_ARR * x + _CP_ARR * y - _S
    c3 = (v + _F) / _B
    s3sq = 1.0 - c3 * c3
    s3 = np.sqrt(np.maximum(s3sq, 0.0))
    k = _DE + _B * s3
    uc = u + _C
    ww = w * w
    kk = k * k
    l0 = ww + (uc - _A) ** 2 - kk
    l2 = ww + (uc + _A) ** 2 - kk
    l1 = -4.0 * _A * w
    disc = l1 * l1 - 4.0 * l0 * l2
    t = (-l1 - np.sqrt(np.maximum(disc, 0.0))) / np.where(l2 == 0.0, np.nan, 2.0 * l2)
    tt = t * t
    den = 1.0 + tt
    c1 = (1.0 - tt) / den
    s1 = 2.0 * t / den
    c2 = (uc - _A * c1) / k
    s2 = np.sqrt(np.maximum(1.0 - c2 * c2, 0.0))
    D = _A * s3 * (s2 * c1 - c2 * s1)
    bad = (s3sq <= 0.0) | (disc < 0.0) | ~np.isfinite(t) | (np.abs(c2) > 1.0) | (np.abs(D) < _SINGULAR)
    return (t, c1, s1, c2, s2, c3, s3, D), bad


def _reachable(p: np.ndarray) -> np.ndarray:
    """Bool array of shape (...): every leg has a real, non-singular solution."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        _, bad = _leg_terms_unchecked(p)
    return ~np.any(bad, axis=-1)


def _leg_terms(p: np.ndarray):
    """Per-leg intermediate quantities, each shape (..., 3); raises if any point is unreachable."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        terms, bad = _leg_terms_unchecked(p)
    if np.any(bad):
        rows = np.any(bad, axis=-1)
        first = p.reshape(-1, 3)[np.flatnonzero(rows.reshape(-1))[0]]
        leg = bad.reshape(-1, 3)[np.flatnonzero(rows.reshape(-1))[0]]
        raise UnreachableError(tuple(first), int(np.count_nonzero(rows)),
                               f"no real solution for leg {int(np.argmax(leg)) + 1}")
    return terms


def _jacobian_from_terms(c2, s2, c3, s3, D) -> np.ndarray:
    J = np.empty(c2.shape + (3,))
    c2s3 = c2 * s3
    J[..., 0] = (_CP_ARR * c2s3 - _SP_ARR * c3) / D
    J[..., 1] = (_SP_ARR * c2s3 + _CP_ARR * c3) / D
    J[..., 2] = s2 * s3 / D
    return J


def leg_angles(p: ArrayLike) -> np.ndarray:
    """All joint angles of the three legs (closed-form inverse kinematics).

    Parameters
    ----------
    p : array-like, shape (..., 3)
        End-effector positions in metres.

    Returns
    -------
    theta : ndarray, shape (..., 3, 3)
        ``theta[..., i, j]`` is angle theta_{j+1} of leg i+1 in radians; ``theta[..., :, 0]``
        are the actuated angles.

    Raises
    ------
    UnreachableError
        If a point is out of reach (no real solution, or a singular pose).
    """
    p = _as_points(p)
    t, c1, s1, c2, s2, c3, s3, D = _leg_terms(p)
    th = np.empty(p.shape[:-1] + (3, 3))
    th[..., 0] = 2.0 * np.arctan(t)
    th[..., 1] = np.arccos(np.clip(c2, -1.0, 1.0))
    th[..., 2] = np.arccos(np.clip(c3, -1.0, 1.0))
    return th


def inverse_kinematics(p: ArrayLike) -> np.ndarray:
    """Actuated angles of the three legs for end-effector position(s) ``p``.

    Parameters
    ----------
    p : array-like, shape (..., 3)
        Positions in metres.

    Returns
    -------
    q : ndarray, shape (..., 3)
        theta1 of legs 1..3 in radians. At (0, 0, 0.11) all three are 0.2825332 rad.

    Raises
    ------
    InputError
        If ``p`` does not have shape (..., 3) or is not finite.
    UnreachableError
        If a point is out of reach (no real solution, or a singular pose).
    """
    if _ik_point and type(p) is _ndarray and p.shape == _S3 and p.dtype is _F64:  # the fast check
        q = _empty(3)
        if _ik_point(p, q):
            return q
    elif _FAST if _FAST is not None else _load_fast():
        p = _as_array(p)
        if p.shape == _S3:  # a list, another dtype or byte order
            q = _empty(3)
            if _ik_point(p, q):
                return q
        elif p.ndim > 1 and p.shape[-1] == 3:
            Q = _empty(p.shape)
            if _FAST.ik_batch(_rows(p), Q.reshape(-1, 3)) == 0:
                return Q
    return _inverse_kinematics_numpy(p)


def _inverse_kinematics_numpy(p) -> np.ndarray:
    p = _as_points(p)
    t = _leg_terms(p)[0]
    return 2.0 * np.arctan(t)


def jacobian(p: ArrayLike) -> np.ndarray:
    """Jacobian ``J`` with :math:`\\dot q = J \\dot x` (paper eq. 1).

    Parameters
    ----------
    p : array-like, shape (..., 3)
        Positions in metres.

    Returns
    -------
    J : ndarray, shape (..., 3, 3)
        Row i is leg i's (rad/m).

    Raises
    ------
    InputError, UnreachableError
        As :func:`inverse_kinematics`.
    """
    if _jac_point and type(p) is _ndarray and p.shape == _S3 and p.dtype is _F64:
        J = _empty((3, 3))
        if _jac_point(p, J):
            return J
    elif _FAST if _FAST is not None else _load_fast():
        p = _as_array(p)
        if p.shape == _S3:
            J = _empty((3, 3))
            if _jac_point(p, J):
                return J
        elif p.ndim > 1 and p.shape[-1] == 3:
            JJ = _empty(p.shape + _S3)
            if _FAST.jac_batch(_rows(p), JJ.reshape(-1, 3, 3)) == 0:
                return JJ
    return _jacobian_numpy(p)


def _jacobian_numpy(p) -> np.ndarray:
    p = _as_points(p)
    _, _, _, c2, s2, c3, s3, D = _leg_terms(p)
    return _jacobian_from_terms(c2, s2, c3, s3, D)


def inverse_kinematics_and_jacobian(p: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``(inverse_kinematics(p), jacobian(p))`` computed in one pass (shared leg terms).

    Same arguments, results and errors as the two functions; one call costs about as much
    as one of them.
    """
    if _ik_jac_point and type(p) is _ndarray and p.shape == _S3 and p.dtype is _F64:
        q = _empty(3)
        J = _empty((3, 3))
        if _ik_jac_point(p, q, J):
            return q, J
    elif _FAST if _FAST is not None else _load_fast():
        p = _as_array(p)
        if p.shape == _S3:
            q = _empty(3)
            J = _empty((3, 3))
            if _ik_jac_point(p, q, J):
                return q, J
        elif p.ndim > 1 and p.shape[-1] == 3:
            Q = _empty(p.shape)
            JJ = _empty(p.shape + _S3)
            if _FAST.ik_jac_batch(_rows(p), Q.reshape(-1, 3), JJ.reshape(-1, 3, 3)) == 0:
                return Q, JJ
    return _inverse_kinematics_and_jacobian_numpy(p)


def _inverse_kinematics_and_jacobian_numpy(p) -> tuple[np.ndarray, np.ndarray]:
    p = _as_points(p)
    t, _, _, c2, s2, c3, s3, D = _leg_terms(p)
    return 2.0 * np.arctan(t), _jacobian_from_terms(c2, s2, c3, s3, D)


def jacobian_derivative(p: ArrayLike, v: ArrayLike) -> np.ndarray:
    r"""Time derivative of the Jacobian, :math:`\dot J(p, \dot p)`, shape (..., 3, 3).

    The leg angle rates follow from the leg relations: :math:`\dot\theta_1 = J_i \dot x`,
    :math:`\dot\theta_3 = -\dot v / (b s_3)`, and
    :math:`\dot\theta_2 = (-s_2 \dot u + c_2 \dot w - a\cos(\theta_2-\theta_1)\dot\theta_1)/k`.

    Parameters
    ----------
    p : array-like, shape (..., 3)
        Positions (m).
    v : array-like, shape (..., 3)
        Velocities (m/s), broadcastable against ``p``.

    Returns
    -------
    J_dot : ndarray, shape (..., 3, 3)
        In rad/(m s); the broadcast shape of ``p`` and ``v`` plus (3,).

    Raises
    ------
    InputError, UnreachableError
        As :func:`inverse_kinematics` (``v`` is named in the message when it is bad).
    """
    if (_jdot_point and type(p) is _ndarray and type(v) is _ndarray and p.shape == _S3
            and v.shape == _S3 and p.dtype is _F64 and v.dtype is _F64):
        Jd = _empty((3, 3))
        if _jdot_point(p, v, Jd):
            return Jd
    elif _FAST if _FAST is not None else _load_fast():
        p = _as_array(p)
        try:
            v = _as_array(v)
        except (TypeError, ValueError):  # the numpy path reports p first, then v
            return _jacobian_derivative_numpy(p, v)
        if p.shape == _S3 and v.shape == _S3:
            Jd = _empty((3, 3))
            if _jdot_point(p, v, Jd):
                return Jd
        elif p.ndim > 1 and p.shape[-1] == 3 and (v.shape == p.shape or v.shape == _S3):
            JD = _empty(p.shape + _S3)
            if _FAST.jdot_batch(_rows(p), _rows(v), JD.reshape(-1, 3, 3)) == 0:
                return JD
    return _jacobian_derivative_numpy(p, v)


def _jacobian_derivative_numpy(p, v) -> np.ndarray:
    p = _as_points(p)
    v = _as_points(v, "v")
    p, v = np.broadcast_arrays(p, v)
    t, c1, s1, c2, s2, c3, s3, D = _leg_terms(p)
    J = _jacobian_from_terms(c2, s2, c3, s3, D)
    xd = v[..., 0:1]
    yd = v[..., 1:2]
    zd = v[..., 2:3]
    ud = _CP_ARR * xd + _SP_ARR * yd
    vd = -_SP_ARR * xd + _CP_ARR * yd
    k = _DE + _B * s3
    th1d = np.einsum("...ij,...j->...i", J, v)
    th3d = -vd / (_B * s3)
    cos21 = c2 * c1 + s2 * s1
    sin21 = s2 * c1 - c2 * s1
    th2d = (-s2 * ud + c2 * zd - _A * cos21 * th1d) / k
    common = -s2 * th2d * s3 + c2 * c3 * th3d
    Nd = np.empty_like(J)
    Nd[..., 0] = _CP_ARR * common + _SP_ARR * s3 * th3d
    Nd[..., 1] = _SP_ARR * common - _CP_ARR * s3 * th3d
    Nd[..., 2] = c2 * th2d * s3 + s2 * c3 * th3d
    Dd = _A * (c3 * th3d * sin21 + s3 * cos21 * (th2d - th1d))
    return Nd / D[..., None] - J * (Dd / D)[..., None]


# --------------------------------------------------------------------------------------
# forward kinematics (public)
#: Largest ``max_iter``, ``max_halvings`` and ``continuation_steps`` of forward kinematics:
#: the compiled kernels count in int64 (``max_iter + 1`` must not wrap; an int beyond
#: int64 reached them as uint64 or raised OverflowError).
FK_COUNT_MAX = 2**31 - 1


@dataclass(frozen=True)
class FKSettings:
    """Solver constants of forward kinematics, in one place for every user.

    :func:`forward_kinematics` takes its defaults from :data:`FK_SETTINGS`, and so does the
    encoder tracker (:class:`falconlfd.tracker.EncoderTracker`) that the controllers, the
    safety layer, the loop and demonstrations use.

    Attributes
    ----------
    tol : float
        Stop when the Newton correction is at most ``tol`` metres in every axis; the point
        returned adds that correction, so its error is of order ``tol**2``.
    max_iter : int
        Newton iterations per attempt.
    max_halvings : int
        How often a step may be halved when it leaves the reach or raises the residual.
    continuation_steps : int
        Stages of the joint-space continuation retry of :func:`forward_kinematics` from
        the mid-workspace pose (0 disables it). The tracker retries once from :data:`HOME`
        instead.
    """

    tol: float = 1e-9
    max_iter: int = 30
    max_halvings: int = 12
    continuation_steps: int = 8

    def __post_init__(self) -> None:
        if not (isinstance(self.tol, (int, float)) and math.isfinite(self.tol) and self.tol > 0.0):
            raise InputError(f"tol must be positive, got {self.tol!r}")
        for name, low in (("max_iter", 1), ("max_halvings", 0), ("continuation_steps", 0)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < low:
                raise InputError(f"{name} must be an integer of at least {low}, got {v!r}")
            if v > FK_COUNT_MAX:
                raise InputError(f"{name} must be at most {FK_COUNT_MAX}, got {v!r}")


#: The solver constants every forward kinematics in the package uses by default.
FK_SETTINGS = FKSettings()


@dataclass(frozen=True)
class FKResult:
    """Outcome of :func:`forward_kinematics_result`.

    Attributes
    ----------
    p : ndarray, shape (3,)
        The position found (m).
    iterations : int
        Newton iterations (Jacobian evaluations) used.
    residual : float
        Largest joint residual ``|q - IK(p_k)|`` (rad) at the last iterate ``p_k``; the
        returned ``p`` adds one more Newton correction, so its error is smaller still.
    converged : bool
        Whether the step fell below ``tol``.
    """

    p: np.ndarray
    iterations: int
    residual: float
    converged: bool


def _check_fk_args(q, guess, tol, max_iter, max_halvings, continuation_steps=0):
    q = np.asarray(q, dtype=float)
    if q.shape != (3,):
        raise InputError(f"q must have shape (3,), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InputError(f"q must be finite, got {q}")
    if guess is None:
        g = HOME
    else:
        g = np.asarray(guess, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise InputError(f"guess must be a finite point of shape (3,), got {guess!r}")
    if not (tol > 0.0):
        raise InputError(f"tol must be positive, got {tol!r}")
    if _count("max_iter", max_iter) < 1:
        raise InputError(f"max_iter must be at least 1, got {max_iter!r}")
    if _count("max_halvings", max_halvings) < 0:
        raise InputError(f"max_halvings must be non-negative, got {max_halvings!r}")
    if _count("continuation_steps", continuation_steps) < 0:
        raise InputError(f"continuation_steps must be non-negative, got {continuation_steps!r}")
    return q, g


def _count(name: str, v) -> int:
    """``int(v)`` for a solver count, at most :data:`FK_COUNT_MAX` (an InputError otherwise)."""
    try:
        n = int(v)
    except (TypeError, ValueError, OverflowError):  # None, a string, NaN, inf
        raise InputError(f"{name} must be an integer, got {v!r}") from None
    if n > FK_COUNT_MAX:
        raise InputError(f"{name} must be at most {FK_COUNT_MAX}, got {v!r}")
    return n


def forward_kinematics_result(q: ArrayLike, guess: ArrayLike | None = None, *,
                              tol: float = FK_SETTINGS.tol, max_iter: int = FK_SETTINGS.max_iter,
                              max_halvings: int = FK_SETTINGS.max_halvings,
                              continuation_steps: int = FK_SETTINGS.continuation_steps) -> FKResult:
    """Forward kinematics by damped Newton-Raphson, reporting iterations and residual.

    Same arguments as :func:`forward_kinematics`; never raises on non-convergence (look at
    ``converged``). ``iterations`` counts every Newton iteration, retries included.
    """
    q, g = _check_fk_args(q, guess, tol, max_iter, max_halvings, continuation_steps)
    from . import _kernels

    p = np.empty(3)
    J = np.empty((3, 3))
    args = (float(tol), int(max_iter), int(max_halvings), p, J)
    it, res, ok = _kernels.fk(float(q[0]), float(q[1]), float(q[2]), float(g[0]), float(g[1]),
                              float(g[2]), *args)
    if not ok and continuation_steps > 0:
        # Far from the guess Newton can stall at the edge of the reach; follow the straight
        # joint-space path from the mid-workspace pose instead, solving each point warm.
        q_home = inverse_kinematics(HOME)
        x, y, z = HOME
        total = it
        for lam in np.linspace(0.0, 1.0, int(continuation_steps) + 1)[1:]:
            qi = q_home + lam * (q - q_home)
            it, res, ok = _kernels.fk(float(qi[0]), float(qi[1]), float(qi[2]), x, y, z, *args)
            total += it
            if not ok:
                break
            x, y, z = float(p[0]), float(p[1]), float(p[2])
        it = total
    return FKResult(p, int(it), float(res), bool(ok))


def forward_kinematics(q: ArrayLike, guess: ArrayLike | None = None, *, tol: float = FK_SETTINGS.tol,
                       max_iter: int = FK_SETTINGS.max_iter, max_halvings: int = FK_SETTINGS.max_halvings,
                       continuation_steps: int = FK_SETTINGS.continuation_steps) -> np.ndarray:
    """End-effector position for actuated angles ``q`` (no closed form exists).

    Solves ``inverse_kinematics(p) = q`` by Newton-Raphson with the analytic Jacobian
    (FALCON.md section 4), warm-started from ``guess`` (the previous sample in a loop).

    Parameters
    ----------
    q : array-like, shape (3,)
        Actuated angles theta1 (rad).
    guess : array-like, shape (3,), optional
        Starting point (m); default the mid-workspace point :data:`HOME`. An unreachable
        guess falls back to :data:`HOME`.
    tol : float
        Stop when the Newton correction is at most ``tol`` metres in every axis.
    max_iter : int
        Iteration limit.
    max_halvings : int
        How often a step may be halved when it leaves the reach or raises the residual.
    continuation_steps : int
        When Newton fails from ``guess``, retry along the straight joint-space path from
        the mid-workspace pose in this many warm-started stages (0 disables the retry).

    Returns
    -------
    p : ndarray, shape (3,)

    Raises
    ------
    InputError
        If ``q`` or ``guess`` is not a finite vector of shape (3,), or a solver constant is
        out of range.
    ConvergenceError
        If no point within ``tol`` was found; carries the residual and iteration count.
    """
    if _fk_point is None:
        _load_fast()
    if (_fk_point and type(q) is _ndarray and q.shape == _S3 and q.dtype is _F64 and type(tol) is float
            and type(max_iter) is int and type(max_halvings) is int and type(continuation_steps) is int
            and max_iter <= FK_COUNT_MAX and max_halvings <= FK_COUNT_MAX
            and continuation_steps <= FK_COUNT_MAX):
        # the first attempt from the guess in one compiled call, which also checks that the
        # input is finite and the constants in range; anything else (a bad argument, no
        # convergence, the continuation retry) takes the checked path below
        g = _HOME_ARR if guess is None else guess
        if type(g) is _ndarray and g.shape == _S3 and g.dtype is _F64:
            p = _empty(3)
            try:
                if _fk_point(q, g, tol, max_iter, max_halvings, continuation_steps, p):
                    return p
            except OverflowError:  # a negative int beyond int64: the checked path says which
                pass
    r = forward_kinematics_result(q, guess, tol=tol, max_iter=max_iter, max_halvings=max_halvings,
                                  continuation_steps=continuation_steps)
    if not r.converged:
        raise ConvergenceError(
            f"forward kinematics did not converge for q = ({q[0]:.6g}, {q[1]:.6g}, {q[2]:.6g}) rad"
            " (the angles may not belong to any reachable point)",
            r.residual, r.iterations)
    return r.p


# --------------------------------------------------------------------------------------
# encoders and workspace
def ticks_to_angles(ticks: ArrayLike) -> np.ndarray:
    """Encoder counts to actuated angles (rad), FALCON.md section 5; any shape."""
    t = np.asarray(ticks)
    if not np.issubdtype(t.dtype, np.number):
        raise InputError(f"ticks must be numeric, got dtype {t.dtype}")
    return _OFFSET_RAD + _RAD_PER_TICK * t.astype(float)


def angles_to_ticks(q: ArrayLike) -> np.ndarray:
    """Actuated angles (rad) to the nearest encoder counts (int64); any shape."""
    q = np.asarray(q, dtype=float)
    if not np.all(np.isfinite(q)):
        raise InputError("q must be finite")
    return np.rint((q - _OFFSET_RAD) / _RAD_PER_TICK).astype(np.int64)


_MARGIN_DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def in_workspace(p: ArrayLike, margin: float = 0.002) -> bool | np.ndarray:
    """Whether ``p`` is reachable with a safety margin.

    A point passes when it lies inside :data:`WORKSPACE_BOX` shrunk by ``margin`` and the
    legs reach it and the six points ``margin`` away along each axis without a singular
    pose. Returns a bool for one point, a bool array of shape (...) for a batch.
    """
    if p.__class__ is np.ndarray and p.shape == _SHAPE3 and p.dtype == _FLOAT64:
        # one point, as a plant checks each reading at 1 kHz: _as_points' checks on its floats
        x, y, z = p.tolist()
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            raise InputError(f"p must be finite, got {p}")
    else:
        p = _as_points(p)
    if margin < 0:
        raise InputError(f"margin must be non-negative, got {margin!r}")
    K = _FAST if _FAST is not None else _load_fast()
    if K:  # the compiled check, row by row (a plant checks each reading: 1 kHz)
        out = np.empty(p.shape[:-1], dtype=bool)
        (lo0, hi0), (lo1, hi1), (lo2, hi2) = WORKSPACE_BOX
        K.workspace_batch(_rows(p), float(margin), lo0, hi0, lo1, hi1, lo2, hi2, out.reshape(-1))
        return bool(out) if out.ndim == 0 else out
    return _in_workspace_numpy(p, margin)


def _in_workspace_numpy(p: np.ndarray, margin: float) -> bool | np.ndarray:
    pts = p[..., None, :] + margin * _MARGIN_DIRS if margin > 0 else p[..., None, :]
    ok = np.ones(p.shape[:-1], dtype=bool)
    for axis, (lo, hi) in enumerate(WORKSPACE_BOX):
        ok &= (p[..., axis] >= lo + margin) & (p[..., axis] <= hi - margin)
    ok &= _reachable(pts).all(axis=-1)
    return bool(ok) if ok.ndim == 0 else ok
