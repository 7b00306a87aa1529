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
        if not (self.t_on <= t < self.t_off):
            return np.zeros(3)
        n = self.normal
        delta = (self.point[0] - x[0]) * n[0] + (self.point[1] - x[1]) * n[1] + (self.point[2] - x[2]) * n[2]
        if delta <= 0.0:
            return np.zeros(3)
        vn = v[0] * n[0] + v[1] * n[1] + v[2] * n[2]
        f = max(0.0, self.stiffness * delta - self.damping * vn)
        return np.array([f * n[0], f * n[1], f * n[2]])

    def __call__(self, t: float, x, v) -> np.ndarray:
        """The plant's ``f_ext``: minus the force on the effector, in counts/m."""
        return -self.force(t, x, v) / NEWTON_METRES_PER_COUNT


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
        if self.touched_at is not None and t >= self.touched_at + self.hold:
            return np.zeros(3)
        f = self.wall.force(t, x, v)
        if self.touched_at is None and np.any(f != 0.0):
            self.touched_at = float(t)
        return f

    def __call__(self, t: float, x, v) -> np.ndarray:
        """The plant's ``f_ext``: minus the force on the effector, in counts/m."""
        return -self.force(t, x, v) / NEWTON_METRES_PER_COUNT
