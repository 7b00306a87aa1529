r"""The encoder tracker: ticks -> angles -> warm-started forward kinematics.

Every user of readings locates the grip the same way, with the same solver constants:
the controllers (:mod:`falconlfd.control.controllers`), the safety layer
(:mod:`falconlfd.safety`), the loop's rows without a controller and the conversion of a
recorded demonstration (:func:`falconlfd.demonstration.track_forward_kinematics`).

Each reading's encoder counts become actuated angles (FALCON.md section 5),

.. math::
    q_i = \mathrm{offset} + \mathrm{rad\_per\_tick}\; \mathrm{ticks}_i,

and the angles a point by damped Newton forward kinematics (FALCON.md section 4) started
from the previous point, so a sample costs one to three iterations; when that start
fails (a jump, a first reading far from the guess) the solve is retried once from
:data:`~falconlfd.geometry.HOME`. The solver constants are one frozen
:class:`~falconlfd.kinematics.FKSettings` (default :data:`~falconlfd.kinematics.FK_SETTINGS`).

Symbols
-------
=========  =========================================  ========  =======
symbol     meaning                                    shape     unit
=========  =========================================  ========  =======
``q``      actuated angles of the last reading        (3,)      rad
``p``      grip position at the last success           (3,)      m
``J``      Jacobian at the last Newton iterate        (3, 3)    rad/m
=========  =========================================  ========  =======

The arrays are allocated once and updated in place (the 1 kHz loop does not allocate), so a
user may keep references to :attr:`EncoderTracker.q`, :attr:`~EncoderTracker.p` and
:attr:`~EncoderTracker.J`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .errors import InputError
from .geometry import HOME
from .kinematics import _OFFSET_RAD, _RAD_PER_TICK, FK_SETTINGS, FKSettings

__all__ = ["EncoderTracker"]


class EncoderTracker:
    """Ticks -> angles -> warm-started forward kinematics, with one set of solver constants.

    Parameters
    ----------
    settings : FKSettings
        Solver constants; default :data:`~falconlfd.kinematics.FK_SETTINGS`.
    guess : array-like, shape (3,), optional
        First warm start (m); default :data:`~falconlfd.geometry.HOME`.

    Attributes
    ----------
    q : ndarray, shape (3,)
        Angles (rad) of the last reading given.
    p : ndarray, shape (3,)
        Position (m) of the last successful solve, the next warm start.
    J : ndarray, shape (3, 3)
        Jacobian at the last Newton iterate of the last successful solve.
    iterations : int
        Newton iterations of the last solve (both attempts).
    residual : float
        Joint residual (rad) of the last solve at its last iterate.
    """

    def __init__(self, settings: FKSettings = FK_SETTINGS, guess: ArrayLike | None = None) -> None:
        if not isinstance(settings, FKSettings):
            raise InputError(f"settings must be an FKSettings, got {type(settings).__name__}")
        self.settings = settings
        self._tol = float(settings.tol)
        self._max_iter = int(settings.max_iter)
        self._max_halvings = int(settings.max_halvings)
        self.q = np.zeros(3)
        self.p = np.empty(3)
        self.J = np.empty((3, 3))
        self.iterations = 0
        self.residual = float("nan")
        from . import _kernels

        self._track = _kernels.fk_track
        self.reset(guess)

    def reset(self, guess: ArrayLike | None = None) -> None:
        """Start again from ``guess`` (m; default :data:`~falconlfd.geometry.HOME`)."""
        g = np.asarray(HOME if guess is None else guess, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise InputError(f"guess must be a finite point of shape (3,), got {guess!r}")
        self.p[:] = g

    def angles(self, ticks) -> np.ndarray:
        """Encoder counts (3 ints) to actuated angles, written into :attr:`q` and returned."""
        q = self.q
        q[0] = _OFFSET_RAD + _RAD_PER_TICK * ticks[0]
        q[1] = _OFFSET_RAD + _RAD_PER_TICK * ticks[1]
        q[2] = _OFFSET_RAD + _RAD_PER_TICK * ticks[2]
        return q

    def reading_angles(self, reading) -> np.ndarray:
        """A :class:`~falconlfd.plant.Reading`'s angles: ``reading.q`` when the plant measures
        them finer than ticks, else from ``reading.ticks``; into :attr:`q`."""
        q = self.q
        if reading.q is not None:
            q[:] = reading.q
            return q
        ticks = reading.ticks  # angles(), inline (the controllers call this every cycle)
        q[0] = _OFFSET_RAD + _RAD_PER_TICK * ticks[0]
        q[1] = _OFFSET_RAD + _RAD_PER_TICK * ticks[1]
        q[2] = _OFFSET_RAD + _RAD_PER_TICK * ticks[2]
        return q

    def solve(self, q) -> bool:
        """Locate the grip for angles ``q`` (3,) from the last point; True on success.

        On success :attr:`p` and :attr:`J` hold the new point and its Jacobian; on failure
        :attr:`p` keeps the last good point (the angles match no reachable point).
        """
        if q.__class__ is np.ndarray:
            q0, q1, q2 = q.tolist()  # the same floats as float(q[i]), without three indexings
        else:
            q0, q1, q2 = float(q[0]), float(q[1]), float(q[2])
        it, res, ok = self._track(q0, q1, q2, self.p, self.J, self._tol, self._max_iter, self._max_halvings)
        self.iterations = it
        self.residual = res
        return ok

    def update(self, ticks) -> bool:
        """:meth:`angles` then :meth:`solve`: locate the grip from encoder counts."""
        q = self.q  # angles() and solve() inline (the 1 kHz loop's safety layer calls this)
        q0 = _OFFSET_RAD + _RAD_PER_TICK * ticks[0]
        q1 = _OFFSET_RAD + _RAD_PER_TICK * ticks[1]
        q2 = _OFFSET_RAD + _RAD_PER_TICK * ticks[2]
        q[0] = q0
        q[1] = q1
        q[2] = q2
        it, res, ok = self._track(float(q0), float(q1), float(q2), self.p, self.J, self._tol, self._max_iter,
                                  self._max_halvings)
        self.iterations = it
        self.residual = res
        return ok
