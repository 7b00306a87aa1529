"""The plant protocol: one interface for the simulator, the emulated Falcon and the USB Falcon.

A plant is stepped like a Gymnasium environment: :meth:`Plant.reset` returns the first
:class:`Reading` with zero torque applied; each :meth:`Plant.step` applies a torque (model
counts, held for one control period ``dt``) and returns the reading at the end of that
period. For the USB Falcon one step is one command packet out and one encoder packet in;
for the simulator it integrates the physics over ``dt`` (in virtual time). The same record
and replay code therefore runs on all three, and safety wrappers
(:mod:`falconlfd.safety`) compose around any plant.

Torques cross this interface in the model's count unit (Table 1) as floats; the conversion
to the firmware's signed, clamped integers happens in one place,
:func:`falconlfd.units.model_to_firmware`, inside the device drivers.

:func:`check_plant` is the conformance check every implementation passes in the tests (in
the style of Gymnasium's ``check_env``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Reading", "Plant", "check_plant", "PlantError", "LED_GREEN", "LED_BLUE", "LED_RED", "LED_MASK"]

from .errors import FalconError

#: LED bits of the Falcon (FALCON.md section 9), the ``leds`` argument of :meth:`Plant.step`:
#: the one definition (the USB protocol, the loop and the safety layer use these).
LED_GREEN = 0x02
LED_BLUE = 0x04
LED_RED = 0x08
#: Every LED bit.
LED_MASK = LED_GREEN | LED_BLUE | LED_RED


class PlantError(FalconError, RuntimeError):
    """A plant failed (device unplugged, link stalled, simulation diverged...)."""


@dataclass(frozen=True)
class Reading:
    """What a plant reports once per control period.

    Attributes
    ----------
    t : float
        Time of the reading (s): virtual time for the simulator, the device's monotonic
        clock for hardware, both starting near 0 at :meth:`Plant.reset`.
    ticks : tuple of 3 int
        Encoder counts of the three actuated joints (FALCON.md section 5).
    buttons : int
        Grip buttons bitmask (0x1, 0x2, 0x4, 0x8).
    homed : bool
        Whether all three axes are homed (encoder counts are meaningful only then).
    q : tuple of 3 float, optional
        Joint angles (rad) when the plant measures them more finely than encoder ticks (an
        ideal simulated sensor). None for real encoders: then q comes from ``ticks``.
    qd : tuple of 3 float, optional
        Joint rates (rad/s) when the plant has rate sensors (the gyroscopes the paper's
        conclusion proposes, or an ideal simulated sensor); None otherwise, and the
        controller estimates them.
    truth : dict, optional
        Ground truth a simulated plant can expose for logging and tests (``x``, ``v``,
        ``payload`` ...). Controllers must never read it.
    """

    t: float
    ticks: tuple[int, int, int]
    buttons: int = 0
    homed: bool = True
    q: tuple[float, float, float] | None = None
    qd: tuple[float, float, float] | None = None
    truth: dict[str, Any] | None = field(default=None, compare=False)


@runtime_checkable
class Plant(Protocol):
    """What the loop needs from a plant.

    Attributes
    ----------
    dt : float
        Control period (s), 0.001 for the Falcon.
    realtime : bool
        True when the plant runs in wall-clock time (a device: the loop must hold the
        period); False when it runs in virtual time (the simulator: as fast as it computes).
    name : str
        Human-readable name ("simulator", "emulated Falcon", "Falcon <serial>").
    """

    dt: float
    realtime: bool
    name: str

    def reset(self) -> Reading:
        """Start (or restart) the plant with zero torque and return the first reading."""
        ...

    def step(self, tau: np.ndarray, leds: int = 0) -> Reading:
        """Apply ``tau`` (3 model counts) for one period; return the reading after it."""
        ...

    def close(self) -> None:
        """Leave the plant with zero torque and release it. Idempotent."""
        ...


def check_plant(plant: Plant, steps: int = 20) -> None:
    """Conformance check of a plant implementation; raises ``AssertionError`` on a breach.

    Checks the attributes, that :meth:`~Plant.reset` and :meth:`~Plant.step` return
    well-formed readings with increasing times about ``dt`` apart (in virtual time exactly
    ``dt``), that zero torque is accepted, and that :meth:`~Plant.close` is idempotent.
    """
    if not isinstance(plant, Plant):
        raise AssertionError(f"{type(plant).__name__} does not implement the Plant protocol")
    if not (isinstance(plant.dt, float) and 0.0 < plant.dt <= 0.1):
        raise AssertionError(f"plant.dt must be a float in (0, 0.1] s, got {plant.dt!r}")
    if not isinstance(plant.realtime, bool):
        raise AssertionError("plant.realtime must be a bool")
    if not isinstance(plant.name, str) or not plant.name:
        raise AssertionError("plant.name must be a non-empty string")

    def _check_reading(r: Any, what: str) -> None:
        if not isinstance(r, Reading):
            raise AssertionError(f"{what} must return a Reading, got {type(r).__name__}")
        if not (isinstance(r.t, float) and math.isfinite(r.t)):
            raise AssertionError(f"{what}: Reading.t must be a finite float, got {r.t!r}")
        if len(r.ticks) != 3 or not all(isinstance(k, int) for k in r.ticks):
            raise AssertionError(f"{what}: Reading.ticks must be 3 ints, got {r.ticks!r}")
        if not (isinstance(r.buttons, int) and 0 <= r.buttons <= 0xF):
            raise AssertionError(f"{what}: Reading.buttons must be a 4-bit int, got {r.buttons!r}")
        if not isinstance(r.homed, bool):
            raise AssertionError(f"{what}: Reading.homed must be a bool")

    try:
        r = plant.reset()
        _check_reading(r, "reset()")
        last = r.t
        for n in range(steps):
            r = plant.step(np.zeros(3))
            _check_reading(r, f"step() #{n}")
            if not r.t > last:
                raise AssertionError(f"step() #{n}: time did not increase ({last} -> {r.t})")
            if not plant.realtime and abs((r.t - last) - plant.dt) > 1e-9:
                raise AssertionError(f"step() #{n}: virtual time advanced {r.t - last} s, not dt")
            last = r.t
        r = plant.reset()
        _check_reading(r, "second reset()")
    finally:
        plant.close()
    plant.close()
