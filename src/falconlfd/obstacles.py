r"""Simulated obstacles: a wall and a held point, with contact stiffness and damping.

A child's hand, a table edge or a toy may block the robot. These are external-force models
for the plants in virtual time: ``FalconSimulator(f_ext=obstacle)`` and
``MujocoFalcon(f_ext=obstacle)`` call ``obstacle(t, x, v)`` for the Cartesian load
:math:`F_{ext}` of paper eq. (4) (the force the effector exerts on its surroundings, in
counts/m, 1e-4 N each); :meth:`Wall.force` gives the force *on* the effector in newtons
for reports. Each is present from ``t_on`` to ``t_off`` (a hand that blocks, then lets go).

* :class:`Wall`: the half-space behind a plane through ``point`` with outward normal
  ``normal`` (pointing to the free side). Penetration :math:`\delta = (p - x)\cdot n > 0`
  gives :math:`F = n\,\max(0, k\delta - b\,\dot x\cdot n)` (a Kelvin-Voigt contact that
  only pushes).
* :class:`HeldPoint`: a hand that holds the grip: a spring-damper to ``point``,
  :math:`F = -k(x - p) - b\dot x`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .units import NEWTON_METRES_PER_COUNT

__all__ = ["Wall", "HeldPoint", "HandWall"]


def _vec(name: str, v) -> tuple[float, float, float]:
    arr = np.asarray(v, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be three finite numbers, got {v!r}")
    return tuple(float(c) for c in arr)


def _components(a) -> tuple:
    """The three components of a point or velocity: floats of a float 3-vector (``tolist``),
    else ``a[0], a[1], a[2]`` as given."""
    if a.__class__ is np.ndarray and a.shape == (3,) and a.dtype == np.float64:
        return a.tolist()
    return a[0], a[1], a[2]


#: -np.zeros(3) / NEWTON_METRES_PER_COUNT: the f_ext of no force (negative zeros).
_NO_F_EXT = (-0.0 / NEWTON_METRES_PER_COUNT,) * 3


def _f_ext(f) -> np.ndarray:
    """``-np.array(f) / NEWTON_METRES_PER_COUNT`` (None: no force), element by element: the
    negation, then the division."""
    if f is None:
        return np.array(_NO_F_EXT)
    return np.array([-f[0] / NEWTON_METRES_PER_COUNT, -f[1] / NEWTON_METRES_PER_COUNT,
                     -f[2] / NEWTON_METRES_PER_COUNT])


def _check(stiffness: float, damping: float, t_on: float, t_off: float) -> None:
    if not (math.isfinite(stiffness) and stiffness > 0):
        raise InputError(f"stiffness must be a positive number of N/m, got {stiffness!r}")
    if not (math.isfinite(damping) and damping >= 0):
        raise InputError(f"damping must be a non-negative number of N s/m, got {damping!r}")
    if not (t_off > t_on):
        raise InputError(f"t_off must be after t_on, got t_on={t_on!r}, t_off={t_off!r}")


@dataclass(frozen=True)
class Wall:
    """A flat obstacle (see the module docstring); stiffness in N/m, damping in N s/m."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    stiffness: float = 2000.0
    damping: float = 5.0
    t_on: float = 0.0
    t_off: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec("point", self.point))
        n = np.asarray(_vec("normal", self.normal))
        big = float(np.max(np.abs(n)))
        if big < 1e-12:
            raise InputError("normal must not be zero")
        n = n / big  # first to the largest component: the length of (0, -1e300, 0) overflowed to inf
        object.__setattr__(self, "normal", tuple((n / np.linalg.norm(n)).tolist()))
        _check(self.stiffness, self.damping, self.t_on, self.t_off)

    def force(self, t: float, x, v) -> np.ndarray:
        """Force on the effector (N), shape (3,)."""
        f = self._force3(t, x, v)
        return np.zeros(3) if f is None else np.array(f)

    def _force3(self, t: float, x, v) -> tuple[float, float, float] | None:
        """:meth:`force`'s three components as floats, None for no force (zeros); the plants call
        the wall at every physics step (MuJoCo: four a cycle), so on floats, not numpy scalars."""
        if not (self.t_on <= t < self.t_off):
            return None
        n0, n1, n2 = self.normal
        p = self.point
        x0, x1, x2 = _components(x)
        delta = (p[0] - x0) * n0 + (p[1] - x1) * n1 + (p[2] - x2) * n2
        if delta <= 0.0:
            return None
        v0, v1, v2 = _components(v)
        vn = v0 * n0 + v1 * n1 + v2 * n2
        f = max(0.0, self.stiffness * delta - self.damping * vn)
        return f * n0, f * n1, f * n2

    def __call__(self, t: float, x, v) -> np.ndarray:
        """The plant's ``f_ext``: minus the force on the effector, in counts/m."""
        if type(self).force is not Wall.force:  # a subclass's own force
            return -self.force(t, x, v) / NEWTON_METRES_PER_COUNT
        return _f_ext(self._force3(t, x, v))


@dataclass(frozen=True)
class HeldPoint:
    """A hand holding the grip at ``point`` (m): stiffness in N/m, damping in N s/m."""

    point: tuple[float, float, float]
    stiffness: float = 300.0
    damping: float = 3.0
    t_on: float = 0.0
    t_off: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec("point", self.point))
        _check(self.stiffness, self.damping, self.t_on, self.t_off)

    def force(self, t: float, x, v) -> np.ndarray:
        """Force on the effector (N), shape (3,)."""
        if not (self.t_on <= t < self.t_off):
            return np.zeros(3)
        p = self.point
        x, v = _components(x), _components(v)
        return np.array([-self.stiffness * (x[i] - p[i]) - self.damping * v[i] for i in range(3)])

    def __call__(self, t: float, x, v) -> np.ndarray:
        """The plant's ``f_ext``: minus the force on the effector, in counts/m."""
        return -self.force(t, x, v) / NEWTON_METRES_PER_COUNT


class HandWall:
    """A :class:`Wall` taken away ``hold`` seconds after the grip first touches it.

    A hand (or a toy) that blocks the robot and then lets go: stateful (it remembers the
    first touch, ``touched_at``), so use one per run.
    """

    def __init__(self, wall: Wall, hold: float) -> None:
        if not isinstance(wall, Wall):
            raise InputError(f"wall must be a Wall, got {type(wall).__name__}")
        if not (math.isfinite(hold) and hold > 0):
            raise InputError(f"hold must be a positive number of seconds, got {hold!r}")
        self.wall = wall
        self.hold = float(hold)
        self.touched_at: float | None = None

    def force(self, t: float, x, v) -> np.ndarray:
        """Force on the effector (N), shape (3,)."""
        f = self._force3(t, x, v)
        return np.zeros(3) if f is None else np.array(f)

    def _force3(self, t: float, x, v) -> tuple[float, float, float] | None:
        if self.touched_at is not None and t >= self.touched_at + self.hold:
            return None
        wall = self.wall
        if type(wall).force is not Wall.force:  # a subclass's own force
            f = tuple(wall.force(t, x, v).tolist())
        else:
            f = wall._force3(t, x, v)
        if self.touched_at is None and f is not None and (f[0] != 0.0 or f[1] != 0.0 or f[2] != 0.0):
            self.touched_at = float(t)
        return f

    def __call__(self, t: float, x, v) -> np.ndarray:
        """The plant's ``f_ext``: minus the force on the effector, in counts/m."""
        if type(self).force is not HandWall.force:  # a subclass's own force
            return -self.force(t, x, v) / NEWTON_METRES_PER_COUNT
        return _f_ext(self._force3(t, x, v))
