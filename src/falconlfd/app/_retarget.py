"""Move a trajectory's start or end point (teach mode) through the retargeting API
(:func:`falconlfd.primitives.retarget`: the demonstrated shape between the new end points,
rest to rest, checked against the workspace and the speed limit)."""

from __future__ import annotations

import functools

import numpy as np

from ._station import StationError

__all__ = ["retarget_trajectory", "available"]


@functools.cache
def available() -> bool:
    """Whether the retargeting API (the ``primitives`` extra) is installed."""
    try:
        import movement_primitives  # noqa: F401

        from ..primitives import retarget  # noqa: F401
    except ImportError:
        return False
    return True


def retarget_trajectory(trajectory, *, start=None, end=None, max_speed: float | None = None):
    """``trajectory`` moved to begin at ``start`` and end at ``end`` (m; None keeps that end).

    Raises
    ------
    StationError
        The retargeting API is not installed.
    InputError, OutsideLimitsError
        What :func:`~falconlfd.primitives.retarget` raises (bad points, a result outside
        the workspace or too fast), with its message.
    """
    if not available():
        raise StationError("moving the start or the end needs the primitives extra "
                           "(pip install 'falconlfd[primitives]')")
    from ..primitives import ReplayLimits, retarget

    s = trajectory.start if start is None else np.asarray(start, dtype=float)
    g = trajectory.end if end is None else np.asarray(end, dtype=float)
    limits = ReplayLimits() if max_speed is None else ReplayLimits(mode_speed=max_speed)
    return retarget(trajectory, s, g, limits=limits)
