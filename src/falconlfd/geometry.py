"""Geometry of the Novint Falcon (FALCON.md sections 2 and 5): constants shared by the
numpy functions of :mod:`falconlfd.kinematics` and the loop kernels."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Geometry", "GEOMETRY", "HOME", "ENCODER_OFFSET_DEG", "ENCODER_DEG_PER_TICK"]


@dataclass(frozen=True)
class Geometry:
    """Leg geometry of the Falcon in metres (FALCON.md section 2) and leg base angles (rad)."""

    a: float = 0.060
    b: float = 0.1025
    c: float = 0.01443
    d: float = 0.01125
    e: float = 0.01125
    f: float = -0.025
    r: float = 0.0400
    s: float = -0.02309
    phi: tuple[float, float, float] = (7 * math.pi / 12, -math.pi / 12, -9 * math.pi / 12)


#: The Falcon's geometry.
GEOMETRY = Geometry()
#: Mid-workspace point (m): the cold start of forward kinematics, the simulator's start and
#: the tracker's first guess. The one home position of the package.
HOME = (0.0, 0.0, 0.11)

# Encoder (FALCON.md section 5): theta1 [deg] = 35 + ticks * (0.01425 / 1280) / (0.110 / 360)
#: Angle (deg) at zero ticks.
ENCODER_OFFSET_DEG = 35.0
#: Degrees per tick: 320 slots x 4 quadrature, capstan 14.25 mm onto 110 mm.
ENCODER_DEG_PER_TICK = (0.01425 / 1280.0) / (0.110 / 360.0)

_A, _B, _C = GEOMETRY.a, GEOMETRY.b, GEOMETRY.c
_DE, _F, _R, _S = GEOMETRY.d + GEOMETRY.e, GEOMETRY.f, GEOMETRY.r, GEOMETRY.s
_CP = tuple(math.cos(p) for p in GEOMETRY.phi)
_SP = tuple(math.sin(p) for p in GEOMETRY.phi)
#: |a s3 sin(theta2 - theta1)| below this is treated as a singular (unusable) pose.
_SINGULAR = 1e-9
