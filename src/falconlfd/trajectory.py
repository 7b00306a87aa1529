r"""A fitted trajectory: the desired motion the replay loop tracks.

The paper stores :math:`(q, \dot q, \ddot q, t_s)` for reproduction mode; the adaptive
controller (paper eq. 9) needs the Cartesian :math:`x_d, \dot x_d, \ddot x_d`. Both are
kept, on one time grid (uniform at the control rate when produced by
:func:`falconlfd.fitting.fit_trajectory`).

Symbols
-------
========  ================================  ========  ========
symbol    meaning                           shape     unit
========  ================================  ========  ========
``t``     times, strictly increasing        (N,)      s
``x``     position :math:`x_d`              (N, 3)    m
``xd``    velocity :math:`\dot x_d`         (N, 3)    m/s
``xdd``   acceleration :math:`\ddot x_d`    (N, 3)    m/s^2
``q``     actuated angles                   (N, 3)    rad
``qd``    joint rates (paper eq. 1)         (N, 3)    rad/s
``qdd``   joint accelerations               (N, 3)    rad/s^2
========  ================================  ========  ========
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputError

__all__ = ["MIN_TRAJECTORY_SAMPLES", "Trajectory", "minimum_jerk_profile", "minimum_jerk",
           "minimum_jerk_trajectory"]

#: Fewest samples a trajectory may hold.
MIN_TRAJECTORY_SAMPLES = 2
#: Relative spread of the time steps below which the grid counts as uniform.
_UNIFORM_RTOL = 1e-6

_FIELDS = ("x", "xd", "xdd", "q", "qd", "qdd")


def _frozen(name: str, value, n: int | None) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf":
        raise InputError(f"{name} must be numeric, got dtype {arr.dtype}")
    arr = np.array(arr, dtype=float, copy=True)
    if n is None:
        if arr.ndim != 1:
            raise InputError(f"{name} must have shape (N,), got shape {arr.shape}")
    elif arr.shape != (n, 3):
        raise InputError(f"{name} must have shape (N, 3) with N = len(t) = {n}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = tuple(int(v) for v in np.argwhere(~np.isfinite(arr))[0])
        raise InputError(f"{name} must be finite; {name}{list(bad)} = {arr[bad]}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Desired motion in Cartesian and joint space on one time grid.

    Attributes
    ----------
    t : ndarray, shape (N,)
    x, xd, xdd, q, qd, qdd : ndarray, shape (N, 3)
        See the module docstring.
    meta : dict
        Fit settings, the smoothing chosen, the source demonstration; JSON-serialisable.

    Raises
    ------
    InputError
        Wrong shapes, non-numeric or non-finite values, fewer than
        :data:`MIN_TRAJECTORY_SAMPLES` samples, or times not strictly increasing.
    """

    t: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = _frozen("t", self.t, None)
        n = t.shape[0]
        if n < MIN_TRAJECTORY_SAMPLES:
            raise InputError(f"a trajectory needs at least {MIN_TRAJECTORY_SAMPLES} samples, got {n}")
        dt = np.diff(t)
        if not np.all(dt > 0.0):
            i = int(np.flatnonzero(~(dt > 0.0))[0])
            raise InputError(f"t must be strictly increasing; t[{i + 1}] = {float(t[i + 1])!r} "
                             f"<= t[{i}] = {float(t[i])!r}")
        object.__setattr__(self, "t", t)
        for name in _FIELDS:
            object.__setattr__(self, name, _frozen(name, getattr(self, name), n))
        if not isinstance(self.meta, dict):
            raise InputError(f"meta must be a dict, got {type(self.meta).__name__}")
        object.__setattr__(self, "meta", dict(self.meta))
        # replay lookup: one (N, 9) table [x | xd | xdd]; uniform grids use index arithmetic
        table = np.ascontiguousarray(np.hstack([self.x, self.xd, self.xdd]))
        table.setflags(write=False)
        step = (t[-1] - t[0]) / (n - 1)
        uniform = bool(np.all(np.abs(dt - step) <= _UNIFORM_RTOL * step))
        slope = np.ascontiguousarray(np.diff(table, axis=0))
        slope.setflags(write=False)
        object.__setattr__(self, "_table", table)
        object.__setattr__(self, "_slope", slope)
        object.__setattr__(self, "_t0", float(t[0]))
        object.__setattr__(self, "_t1", float(t[-1]))
        object.__setattr__(self, "_inv_step", 1.0 / step if uniform else math.nan)
        object.__setattr__(self, "_uniform", uniform)
        object.__setattr__(self, "_last", n - 1)

    # ------------------------------------------------------------------ summaries
    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` (s)."""
        return self._t1 - self._t0

    @property
    def rate(self) -> float:
        """Samples per second of the grid, ``(N - 1) / duration`` (Hz)."""
        return self._last / self.duration

    @property
    def uniform(self) -> bool:
        """Whether the time grid is uniform (then :meth:`reference` uses index arithmetic)."""
        return self._uniform

    @property
    def start(self) -> np.ndarray:
        """Position at ``t[0]`` (m), shape (3,)."""
        return self.x[0].copy()

    @property
    def end(self) -> np.ndarray:
        """Position at ``t[-1]`` (m), shape (3,)."""
        return self.x[-1].copy()

    @property
    def peak_speed(self) -> float:
        """Largest Cartesian speed on the grid (m/s)."""
        return float(np.sqrt(np.max(np.einsum("ij,ij->i", self.xd, self.xd))))

    @property
    def n_samples(self) -> int:
        """Number of grid points N."""
        return self._last + 1

    # ------------------------------------------------------------------ replay
    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired ``(x_d, xd_d, xdd_d)`` at time ``t`` (s), each shape (3,), new arrays.

        Linear interpolation between grid points (index arithmetic on a uniform grid, a
        bisection otherwise). Before ``t[0]`` the start is held at rest, after ``t[-1]``
        the end: position held, velocity and acceleration zero. Cheap enough for the
        1 kHz loop (a few microseconds, no scipy call).
        """
        if not (self._t0 < t < self._t1):
            if t != t:
                raise InputError("reference time must not be NaN")
            row = self._table[0] if t <= self._t0 else self._table[self._last]
            if t == self._t0 or t == self._t1:  # exactly on an end sample
                r = row.copy()
                return r[0:3], r[3:6], r[6:9]
            return row[0:3].copy(), np.zeros(3), np.zeros(3)  # held at rest
        if self._uniform:
            u = (t - self._t0) * self._inv_step
            i = int(u)
            if i >= self._last:
                i = self._last - 1
            w = u - i
        else:
            i = int(np.searchsorted(self.t, t, side="right")) - 1
            w = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
        r = self._table[i] + w * self._slope[i]
        return r[0:3], r[3:6], r[6:9]

    def sample(self, tq) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`reference`: ``(x_d, xd_d, xdd_d)`` at times ``tq``, each (M, 3)."""
        tq = np.asarray(tq, dtype=float)
        if tq.ndim != 1 or not np.all(np.isfinite(tq)):
            raise InputError(f"tq must be a finite 1-D array, got shape {tq.shape}")
        out = np.empty((tq.shape[0], 9))
        for c in range(9):
            out[:, c] = np.interp(tq, self.t, self._table[:, c])
        outside = (tq < self._t0) | (tq > self._t1)
        out[outside, 3:] = 0.0
        return out[:, 0:3], out[:, 3:6], out[:, 6:9]

    def __repr__(self) -> str:
        return (f"Trajectory(N={self.n_samples}, duration={self.duration:.3f} s, "
                f"rate={self.rate:.6g} Hz)")


def minimum_jerk_profile(s, duration: float = 1.0):
    r"""The minimum-jerk blend :math:`\beta(\sigma) = 10\sigma^3 - 15\sigma^4 + 6\sigma^5` and
    its first two time derivatives, for :math:`\sigma = t / T \in [0, 1]`.

    .. math::
        \dot\beta = 30\sigma^2 (1 - \sigma)^2 / T, \quad
        \ddot\beta = 60\sigma (1 - \sigma)(1 - 2\sigma) / T^2

    (Flash and Hogan 1985, doi:10.1523/JNEUROSCI.05-07-01688.1985): rest to rest, zero
    velocity and acceleration at both ends. The package's one minimum-jerk helper: the
    loop's approach (:func:`minimum_jerk`), scripted trajectories
    (:func:`minimum_jerk_trajectory`) and the fit's blends into rest use it.

    Parameters
    ----------
    s : float or ndarray
        Normalised time sigma (not clipped).
    duration : float
        T (s); 1 gives derivatives with respect to sigma.

    Returns
    -------
    beta, beta_dot, beta_ddot : float or ndarray
        Same shape as ``s``. Plain arithmetic, so a float in gives floats out (no
        allocation on the loop's thread).
    """
    b = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    b1 = 30.0 * s * s * (1.0 - s) * (1.0 - s) / duration
    b2 = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (duration * duration)
    return b, b1, b2


def minimum_jerk(p0: np.ndarray, p1: np.ndarray, T: float, t: float,
                 out: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    r"""Rest-to-rest minimum-jerk motion from ``p0`` to ``p1`` in ``T`` seconds, at ``t``.

    .. math::
        x(t) = p_0 + (p_1 - p_0)\,\beta(t / T)

    with :func:`minimum_jerk_profile`. Writes position, velocity and acceleration into the
    three arrays of ``out`` (no allocation: the loop's approach calls it every cycle); holds
    the end points outside [0, T].
    """
    x, xd, xdd = out
    if t <= 0.0 or T <= 0.0 or t >= T:
        x[:] = p0 if (t <= 0.0 and T > 0.0) else p1
        xd[:] = 0.0
        xdd[:] = 0.0
        return
    a, b, c = minimum_jerk_profile(t / T, T)
    d = p1 - p0
    np.multiply(d, a, out=x)
    x += p0
    np.multiply(d, b, out=xd)
    np.multiply(d, c, out=xdd)


def minimum_jerk_trajectory(start, end, duration: float, *, rate: float = 1000.0,
                            t0: float = 0.0) -> Trajectory:
    """A rest-to-rest minimum-jerk straight line from ``start`` to ``end`` (no fitting).

    Position :math:`x(s) = x_0 + \beta(s)(x_1 - x_0)` (:func:`minimum_jerk_profile`), ``s = (t - t0) /
    duration``, sampled at ``rate``; the joint-space columns follow from the kinematics
    (``qd = J xd``, ``qdd = J xdd + J_dot xd``). For tests, benchmarks and scripted moves.

    Raises
    ------
    InputError
        For a non-positive duration or rate; UnreachableError if the line leaves the reach.
    """
    from .kinematics import inverse_kinematics_and_jacobian, jacobian_derivative

    if not (duration > 0 and math.isfinite(duration)) or not (rate > 0 and math.isfinite(rate)):
        raise InputError(f"duration and rate must be positive, got duration={duration!r}, rate={rate!r}")
    p0 = np.asarray(start, dtype=float)
    p1 = np.asarray(end, dtype=float)
    dt = 1.0 / rate
    t = np.arange(0.0, duration + dt / 2, dt)
    a, b, c = minimum_jerk_profile(t / duration, duration)
    d = p1 - p0
    x, xd, xdd = p0 + a[:, None] * d, b[:, None] * d, c[:, None] * d
    q, J = inverse_kinematics_and_jacobian(x)
    qd = np.einsum("nij,nj->ni", J, xd)
    qdd = np.einsum("nij,nj->ni", J, xdd) + np.einsum("nij,nj->ni", jacobian_derivative(x, xd), xd)
    return Trajectory(t=t + t0, x=x, xd=xd, xdd=xdd, q=q, qd=qd, qdd=qdd,
                      meta={"source": "minimum_jerk_trajectory", "duration": float(duration)})
