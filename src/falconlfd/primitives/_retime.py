r"""Speed scaling of a stored task: the same path, slower (or faster within the limits).

:math:`x'(t) = x(\kappa t)` on :math:`[0, D/\kappa]`, so :math:`\dot x' = \kappa\dot x` and
:math:`\ddot x' = \kappa^2\ddot x` (:math:`\kappa < 1` is slower). The path (the set of
points visited, in order) is unchanged. Positions are resampled by cubic Hermite
interpolation on the stored positions and velocities, velocities on the stored velocities
and accelerations, so the resampled curve keeps the stored derivatives at every stored
sample.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..trajectory import Trajectory
from ._build import build_trajectory
from ._limits import ReplayLimits

__all__ = ["scale_speed"]


def _hermite(t: np.ndarray, y: np.ndarray, dy: np.ndarray, tq: np.ndarray) -> np.ndarray:
    from scipy.interpolate import CubicHermiteSpline

    return CubicHermiteSpline(t, y, dy, axis=0)(tq)


def scale_speed(traj: Trajectory, factor: float, *, limits: ReplayLimits | None = None,
                rate: float | None = None) -> Trajectory:
    """The trajectory replayed ``factor`` times as fast (0.5: half speed, twice as long).

    Parameters
    ----------
    traj : Trajectory
    factor : float
        Speed factor, > 0. Above 1 only if the result stays within ``limits`` (the device's
        speed limit and the mode's).
    limits : ReplayLimits, optional
        Speed and workspace limits the result must respect.
    rate : float, optional
        Output rate (Hz); default the input's.

    Raises
    ------
    InputError
        A factor that is not a positive number.
    OutsideLimitsError
        The scaled trajectory is faster than the limit (the message gives the largest factor
        allowed).
    """
    if not isinstance(traj, Trajectory):
        raise InputError(f"traj must be a Trajectory, got {type(traj).__name__}")
    k = float(factor)
    if not (math.isfinite(k) and k > 0.0):
        raise InputError(f"speed factor must be a positive number (0.5 = half speed), got {factor!r}")
    rate = traj.rate if rate is None else float(rate)
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"rate must be a positive number of Hz, got {rate!r}")
    lim = limits or ReplayLimits()
    peak = traj.peak_speed * k
    if peak > lim.speed:
        from ._limits import OutsideLimitsError

        raise OutsideLimitsError(
            f"speed factor {k:g} would reach {peak:.3f} m/s, over the speed limit {lim.speed:.3f} m/s: the "
            f"largest factor allowed for this task is {lim.speed / traj.peak_speed:.3g}",
            speed_ratio=peak / lim.speed)
    D = traj.duration / k
    n = int(math.floor(D * rate + 1e-9)) + 1
    tn = np.arange(n) / rate
    if tn[-1] < D - 1e-12:
        tn = np.append(tn, D)
    ts = traj.t[0] + tn * k  # the stored time of each new sample
    ts[-1] = min(ts[-1], traj.t[-1])
    X = _hermite(traj.t, traj.x, traj.xd, ts)
    V = _hermite(traj.t, traj.xd, traj.xdd, ts) * k
    A = np.column_stack([np.interp(ts, traj.t, traj.xdd[:, c]) for c in range(3)]) * (k * k)
    meta = {"kind": "speed-scaled trajectory", "speed_factor": k, "duration": float(tn[-1]),
            "source": dict(traj.meta)}
    return build_trajectory(tn, X, V, A, meta, lim, "speed-scaled trajectory")
