"""A :class:`~falconlfd.trajectory.Trajectory` from Cartesian samples (joint columns by kinematics)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..fitting._joint import joint_space
from ..trajectory import Trajectory
from ._limits import ReplayLimits, check_replayable


def build_trajectory(t: np.ndarray, X: np.ndarray, V: np.ndarray, A: np.ndarray, meta: dict[str, Any],
                     limits: ReplayLimits | None, what: str) -> Trajectory:
    """Check the limits, then add q, qd, qdd (paper eq. 1 and its derivative)."""
    check_replayable(t, X, V, limits, what=what)
    q, qd, qdd = joint_space(np.ascontiguousarray(X), np.ascontiguousarray(V), np.ascontiguousarray(A))
    return Trajectory(t=t, x=X, xd=V, xdd=A, q=q, qd=qd, qdd=qdd, meta=meta)


def derivatives(t: np.ndarray, X: np.ndarray, pad: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration of samples ``X`` on the uniform grid ``t`` (central differences).

    ``X`` may hold ``pad`` extra samples on each side (the curve's continuation, or its rest)
    so that the end samples get central differences too; they are cut from the result.
    """
    h = float(t[1] - t[0])
    V = np.gradient(X, h, axis=0, edge_order=2)
    A = np.gradient(V, h, axis=0, edge_order=2)
    if pad:
        V, A = V[pad:-pad], A[pad:-pad]
    return V, A


def quintic_correction(t: np.ndarray, dp: np.ndarray, dv: np.ndarray, da: np.ndarray,
                       window: float | None = None):
    """The quintic c(t) with c, c', c'' zero before ``t[-1] - window`` and (dp, dv, da) at t[-1].

    Returns ``(c, c', c'')``, each (N, 3): added to a curve, it moves its end state by
    (dp, dv, da) and leaves the curve before the window (default: all of it) untouched.
    """
    T = float(t[-1] - t[0]) if window is None else min(float(window), float(t[-1] - t[0]))
    s = np.clip((t - (t[-1] - T)) / T, 0.0, 1.0)[:, None]
    # end conditions in the scaled variable s: c(1) = dp, c'(1) = dv T, c''(1) = da T^2
    P, Vs, As = dp[None, :], dv[None, :] * T, da[None, :] * T * T
    a3 = 10 * P - 4 * Vs + 0.5 * As
    a4 = -15 * P + 7 * Vs - As
    a5 = 6 * P - 3 * Vs + 0.5 * As
    c = a3 * s**3 + a4 * s**4 + a5 * s**5
    c1 = (3 * a3 * s**2 + 4 * a4 * s**3 + 5 * a5 * s**4) / T
    c2 = (6 * a3 * s + 12 * a4 * s**2 + 20 * a5 * s**3) / (T * T)
    return c, c1, c2
