"""What a replayable trajectory must respect: the workspace and a speed limit.

:class:`ReplayLimits` holds the limits; :func:`check_replayable` raises
:class:`OutsideLimitsError` saying *how far* a trajectory is out (millimetres beyond the
workspace, the peak speed over the limit and the duration that would fix it), so the CLI
and the helper's app can show a helper what to change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..kinematics import WORKSPACE_BOX, in_workspace

__all__ = ["ReplayLimits", "OutsideLimitsError", "check_replayable", "DEVICE_SPEED_LIMIT"]

#: The safety layer's default speed limit (m/s), :class:`falconlfd.safety.SafetyLimits`.
DEVICE_SPEED_LIMIT = 0.6


class OutsideLimitsError(InputError):
    """A trajectory leaves the workspace or exceeds the speed limit.

    Attributes
    ----------
    distance : float
        How far the worst sample lies outside the workspace box shrunk by the margin (m);
        0 when only the speed is over, or when the point is in the box but not reachable.
    speed_ratio : float
        Peak speed over the limit (1 or less when the speed is fine).
    """

    def __init__(self, message: str, *, distance: float = 0.0, speed_ratio: float = 0.0) -> None:
        super().__init__(message)
        self.distance = float(distance)
        self.speed_ratio = float(speed_ratio)


@dataclass(frozen=True)
class ReplayLimits:
    """Limits a generated trajectory must respect.

    Attributes
    ----------
    margin : float
        Distance (m) to keep from the workspace box and from the legs' reach (the safety
        layer's default wall is 2 mm inside; 5 mm leaves room for tracking error).
    max_speed : float
        Largest Cartesian speed (m/s): the device's (the safety layer trips at 0.6 m/s) with
        headroom for tracking error, 0.3 m/s by default.
    mode_speed : float, optional
        A further limit of the mode the trajectory is for (a child's play mode, m/s).
    """

    margin: float = 0.005
    max_speed: float = 0.5 * DEVICE_SPEED_LIMIT
    mode_speed: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin) and 0.0 <= self.margin < 0.05):
            raise InputError(f"margin must be in [0, 0.05) m, got {self.margin!r}")
        if not (math.isfinite(self.max_speed) and 0.0 < self.max_speed <= DEVICE_SPEED_LIMIT):
            raise InputError(f"max_speed must be in (0, {DEVICE_SPEED_LIMIT}] m/s (the device's limit), "
                             f"got {self.max_speed!r}")
        if self.mode_speed is not None and not (math.isfinite(self.mode_speed) and self.mode_speed > 0.0):
            raise InputError(f"mode_speed must be a positive speed in m/s or None, got {self.mode_speed!r}")

    @property
    def speed(self) -> float:
        """The speed limit in force (m/s): the smaller of the device's and the mode's."""
        return self.max_speed if self.mode_speed is None else min(self.max_speed, self.mode_speed)


def box_excess(X: np.ndarray, margin: float) -> np.ndarray:
    """Distance (m) of each point of ``X`` (N, 3) outside the workspace box shrunk by ``margin``."""
    lo = np.array([b[0] for b in WORKSPACE_BOX]) + margin
    hi = np.array([b[1] for b in WORKSPACE_BOX]) - margin
    out = np.maximum(lo - X, 0.0) + np.maximum(X - hi, 0.0)
    return np.sqrt(np.einsum("ij,ij->i", out, out))


def _mm(p) -> str:
    return "(" + ", ".join(f"{v * 1e3:.1f}" for v in p) + ") mm"


def check_replayable(t: np.ndarray, X: np.ndarray, V: np.ndarray, limits: ReplayLimits | None = None,
                     *, what: str = "trajectory") -> None:
    """Raise :class:`OutsideLimitsError` unless every sample is inside the workspace and speed limit.

    Parameters
    ----------
    t : ndarray, shape (N,)
    X, V : ndarray, shape (N, 3)
        Positions (m) and velocities (m/s).
    limits : ReplayLimits, optional
    what : str
        How the message names the trajectory.
    """
    lim = limits or ReplayLimits()
    d = box_excess(X, lim.margin)
    k = int(np.argmax(d))
    if d[k] > 0.0:
        lo = [b[0] + lim.margin for b in WORKSPACE_BOX]
        hi = [b[1] - lim.margin for b in WORKSPACE_BOX]
        raise OutsideLimitsError(
            f"the {what} leaves the workspace by {d[k] * 1e3:.1f} mm (at t = {t[k] - t[0]:.2f} s, "
            f"x = {_mm(X[k])}; allowed box {_mm(lo)} to {_mm(hi)}, {lim.margin * 1e3:.0f} mm inside the "
            "Falcon's reach): move the start or goal that much inwards", distance=float(d[k]))
    ok = in_workspace(X[::10], margin=lim.margin)
    if not np.all(ok):
        j = int(np.flatnonzero(~ok)[0]) * 10
        raise OutsideLimitsError(
            f"the {what} passes where the Falcon's legs cannot reach (at t = {t[j] - t[0]:.2f} s, "
            f"x = {_mm(X[j])}, within {lim.margin * 1e3:.0f} mm of the edge of the reach): move the start "
            "or goal towards the middle of the workspace (0, 0, 110) mm")
    speed = np.sqrt(np.einsum("ij,ij->i", V, V))
    k = int(np.argmax(speed))
    if speed[k] > lim.speed:
        ratio = float(speed[k] / lim.speed)
        dur = float(t[-1] - t[0])
        raise OutsideLimitsError(
            f"the {what} reaches {speed[k]:.3f} m/s at t = {t[k] - t[0]:.2f} s, "
            f"{100 * (ratio - 1):.0f} % over the speed limit {lim.speed:.3f} m/s: make it slower "
            f"(a duration of at least {dur * ratio:.2f} s instead of {dur:.2f} s)", speed_ratio=ratio)
