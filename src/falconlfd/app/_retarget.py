"""Move a trajectory's start or end point (teach mode), through the retargeting API."""

from __future__ import annotations

from ._station import StationError

__all__ = ["retarget_trajectory"]


def retarget_trajectory(trajectory, *, start=None, end=None):
    """``trajectory`` moved to begin at ``start`` and end at ``end`` (m, either may be None)."""
    raise StationError("moving the start or the end needs the retargeting module, which this "
                       "installation does not have yet")
