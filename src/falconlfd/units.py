"""Units: the one place where model units meet SI units and firmware commands.

The paper's identified dynamic parameters (Table 1) are not SI: torque is expressed in the
Falcon firmware's motor-command unit, here called a *count*. Everything in
:mod:`falconlfd.dynamics` and :mod:`falconlfd.control` works in counts, exactly as the
paper printed it. The conversions below are the only place where counts meet SI units or
the sign convention of the firmware:

* The open-source driver libnifalcon sends ``command = -10000 * torque[N m]``, i.e. one
  count is about 1e-4 N m and the firmware's sign is opposite to the joint angle's.
  Whether the paper's identification used the same scale and sign is **not confirmed**
  (FALCON.md section 1); a driver that finds otherwise changes :data:`FIRMWARE_SIGN` or
  passes its own sign, nothing else.
* With torque in counts and lengths in metres, Cartesian force is in counts per metre
  (about 1e-4 N each) and the effector "mass" ``m`` of Table 1 is in counts s^2 / m^2
  (about 0.1 g each): m = 486 is about 49 g.
"""

from __future__ import annotations

from math import isfinite

import numpy as np

__all__ = [
    "NEWTON_METRES_PER_COUNT",
    "FIRMWARE_SIGN",
    "FIRMWARE_LIMIT",
    "GRAMS_PER_MASS_UNIT",
    "counts_to_newton_metres",
    "newton_metres_to_counts",
    "grams_to_mass_units",
    "mass_units_to_grams",
    "model_to_firmware",
]

#: One torque count in N m (libnifalcon's scale; unconfirmed for the paper's identification).
NEWTON_METRES_PER_COUNT = 1.0e-4
#: Sign of the firmware command relative to the model torque (libnifalcon's convention).
FIRMWARE_SIGN = -1
#: Largest motor command the firmware accepts without 16-bit wrap-around (FALCON.md s. 9).
FIRMWARE_LIMIT = 4096
#: One unit of the model's mass parameter ``m`` in grams (1 count / m = 1e-4 N).
GRAMS_PER_MASS_UNIT = NEWTON_METRES_PER_COUNT * 1000.0


def counts_to_newton_metres(tau):
    """Model torque in counts to N m."""
    return np.asarray(tau, dtype=float) * NEWTON_METRES_PER_COUNT


def newton_metres_to_counts(tau):
    """Torque in N m to model counts."""
    return np.asarray(tau, dtype=float) / NEWTON_METRES_PER_COUNT


def grams_to_mass_units(grams: float) -> float:
    """A payload in grams to the model's mass unit (0.1 g)."""
    return float(grams) / GRAMS_PER_MASS_UNIT


def mass_units_to_grams(m: float) -> float:
    """The model's mass unit to grams."""
    return float(m) * GRAMS_PER_MASS_UNIT


def model_to_firmware(tau, sign: int = FIRMWARE_SIGN, limit: int = FIRMWARE_LIMIT) -> tuple[int, int, int]:
    """Model torques (counts) to the three integer firmware commands, clamped to ``limit``.

    Clamping happens here, before packing, because a 16-bit wrap-around would reverse the
    force (FALCON.md section 9). A NaN or infinite command raises ``ValueError``: it never
    reaches a motor.
    """
    t0, t1, t2 = float(tau[0]), float(tau[1]), float(tau[2])
    if not (isfinite(t0) and isfinite(t1) and isfinite(t2)):
        raise ValueError(f"torque command is not finite: ({t0}, {t1}, {t2})")
    c0, c1, c2 = round(sign * t0), round(sign * t1), round(sign * t2)
    return (limit if c0 > limit else -limit if c0 < -limit else c0,
            limit if c1 > limit else -limit if c1 < -limit else c1,
            limit if c2 > limit else -limit if c2 < -limit else c2)
