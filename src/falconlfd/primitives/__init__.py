"""New places without a new demonstration: retargeting, task distributions, speed scaling.

The API the CLI (``falconlfd retarget``, ``falconlfd rescale``) and the helper's app use:

* :func:`retarget` (one demonstration, a DMP): ``retarget(traj, start, goal)`` returns a new
  :class:`~falconlfd.trajectory.Trajectory` with the demonstrated shape between the new end
  points, rest to rest, inside the workspace and speed limit, or raises
  :class:`OutsideLimitsError` saying how far out.
* :class:`TaskDistribution` (several demonstrations, a ProMP): mean, spread, conditioning on
  a via point, and the mean as a trajectory.
* :func:`scale_speed`: the same path slower (or faster within the limits).
* :class:`ReplayLimits`, :func:`check_replayable`: the limits every result is checked against.

Needs the ``primitives`` extra (DFKI's ``movement_primitives``, with ``pytransform3d``).

Symbols
-------
=========  =========================================  ======  =====
symbol     meaning                                    shape   unit
=========  =========================================  ======  =====
``y0, g``  demonstrated start and goal                (3,)    m
``d``      demonstrated start-to-goal vector g - y0   (3,)    m
``R``      rotation taking d onto the new d'          (3, 3)  1
``z``      phase of a ProMP (t / duration)            ()      1
=========  =========================================  ======  =====
"""

from ._dmp import LOOP_FRACTION, WEIGHTS_PER_SECOND, retarget, rotation_between
from ._limits import DEVICE_SPEED_LIMIT, OutsideLimitsError, ReplayLimits, check_replayable
from ._promp import TaskDistribution
from ._retime import scale_speed

__all__ = [
    "retarget",
    "scale_speed",
    "TaskDistribution",
    "ReplayLimits",
    "OutsideLimitsError",
    "check_replayable",
    "rotation_between",
    "LOOP_FRACTION",
    "WEIGHTS_PER_SECOND",
    "DEVICE_SPEED_LIMIT",
]
