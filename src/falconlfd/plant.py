"""The plant protocol: one interface for the simulator, the emulated Falcon and the USB Falcon.

A plant is stepped like a Gymnasium environment: :meth:`Plant.reset` returns the first
:class:`Reading` with zero torque applied; each :meth:`Plant.step` applies a torque (model
counts, held for one control period ``dt``) and returns the reading at the end of that
period. For the USB Falcon one step is one command packet out and one encoder packet in;
for the simulator it integrates the physics over ``dt`` (in virtual time). The same record
and replay code therefore runs on all three, and safety wrappers
(:mod:`falconlfd.safety`) compose around any plant; a wrapper's :attr:`~PlantBase.unwrapped`
is the plant inside (as in Gymnasium).

Every plant also writes zero torque on demand (:meth:`Plant.write_zero`, the loop's exit
paths), is a context manager (``with plant:`` closes it, whatever happens inside), and
restarts reproducibly for a seed when it runs in virtual time (``reset(seed=...)``).
:class:`PlantBase` gives an implementation the context manager and ``unwrapped``.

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

__all__ = ["Reading", "Plant", "PlantBase", "RealTimePlant", "check_plant", "PlantError", "LED_GREEN",
           "LED_BLUE", "LED_RED", "LED_MASK"]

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
    fresh : bool
        Whether the encoders were sampled when ``t`` says: False when the device's reply
        may be an older one (a re-send this cycle, or the newest of replies owed from an
        earlier cycle), whose sample is up to a reply timeout older than its arrival. A
        controller keeps its rate estimate over such a reading (a tick over a wrong
        fraction of a period reads as a rate many times the real one).
    """

    t: float
    ticks: tuple[int, int, int]
    buttons: int = 0
    homed: bool = True
    q: tuple[float, float, float] | None = None
    qd: tuple[float, float, float] | None = None
    truth: dict[str, Any] | None = field(default=None, compare=False)
    fresh: bool = True


_object_new = object.__new__


def _new_reading(t, ticks, buttons=0, homed=True, q=None, qd=None, truth=None, fresh=True) -> Reading:
    """``Reading(t, ticks, buttons, homed, q, qd, truth, fresh)`` for the simulated plants'
    readings (one a cycle), without the frozen dataclass's eight ``object.__setattr__`` calls
    (1.5-3 us a reading): the same fields into the instance's ``__dict__``, so an equal object
    of the same class (tests/test_fast_paths.py checks it field for field against
    :class:`Reading`'s own ``__init__``)."""
    r = _object_new(Reading)
    d = r.__dict__
    d["t"] = t
    d["ticks"] = ticks
    d["buttons"] = buttons
    d["homed"] = homed
    d["q"] = q
    d["qd"] = qd
    d["truth"] = truth
    d["fresh"] = fresh
    return r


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

    def reset(self, *, seed: int | None = None) -> Reading:
        """Start (or restart) the plant with zero torque and return the first reading.

        ``seed`` reseeds the plant's randomness (sensor noise): a virtual-time plant reset
        twice with the same seed gives the same readings for the same torques. A device
        accepts and ignores it (its physics cannot restart).
        """
        ...

    def step(self, tau: np.ndarray, leds: int = 0) -> Reading:
        """Apply ``tau`` (3 model counts) for one period; return the reading after it."""
        ...

    def write_zero(self, leds: int = 0) -> None:
        """Command zero torque now, without waiting for a period; allowed at any time, a
        no-op on a closed plant. The loop's exit paths use it."""
        ...

    def close(self) -> None:
        """Leave the plant with zero torque and release it. Idempotent."""
        ...

    def __enter__(self) -> Plant:
        ...

    def __exit__(self, *exc_info: object) -> None:
        ...

    @property
    def unwrapped(self) -> Plant:
        """The plant inside any wrappers (the plant itself when it is no wrapper)."""
        ...


class PlantBase:
    """What every plant shares: context-manager use and :attr:`unwrapped`.

    ``with plant:`` returns the plant and closes it on the way out, also after an
    exception (which it never swallows).
    """

    def __enter__(self):
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def unwrapped(self):
        """This plant (a wrapper returns the plant it wraps, all the way down)."""
        return self


class RealTimePlant(PlantBase):
    """A virtual-time plant (the simulator, the MuJoCo Falcon) run in wall-clock time.

    The loop paces a plant whose ``realtime`` is True, so a person can drive the simulated
    grip (the app, play sessions); the physics and the readings (``truth`` included) are the
    wrapped plant's. Every call is forwarded; :attr:`unwrapped` is the plant inside.
    """

    realtime = True

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self.dt = float(plant.dt)
        self.name = f"{plant.name} (real time)"

    @property
    def unwrapped(self) -> Plant:
        inner = self.plant
        return getattr(inner, "unwrapped", inner)

    def reset(self, *, seed: int | None = None) -> Reading:
        return self.plant.reset() if seed is None else self.plant.reset(seed=seed)

    def step(self, tau, leds: int = 0) -> Reading:
        return self.plant.step(tau, leds)

    def write_zero(self, leds: int = 0) -> None:
        self.plant.write_zero(leds)

    def close(self) -> None:
        self.plant.close()


def check_plant(plant: Plant, steps: int = 20, *, seed: int = 0, deterministic: bool | None = None) -> None:
    """Conformance check of a plant implementation; raises ``AssertionError`` on a breach.

    Checks, in the manner of Gymnasium's ``check_env``:

    * the attributes, and that the plant implements the whole protocol;
    * that :meth:`~Plant.reset` and :meth:`~Plant.step` return well-formed readings with
      increasing times about ``dt`` apart (in virtual time exactly ``dt``), that zero
      torque is accepted, and that a reset's reading reports zero torque when the plant
      exposes its torque in ``truth``;
    * :meth:`~Plant.write_zero`: callable after a reset and after a torque, returning
      None, with the plant still stepping afterwards;
    * determinism for a seed (when ``deterministic``; default: the innermost plant's
      optional ``reproducible`` attribute, else whether it runs in virtual time): two resets
      with the same ``seed`` followed by the same torques give the same readings;
    * :meth:`~Plant.close`: ``with plant:`` returns the plant and closes it, ``close`` is
      idempotent, and a closed plant refuses a step with :class:`PlantError`.

    A device in virtual time (the emulated Falcon) keeps its physics across resets, so it
    declares ``reproducible = False``. The check closes the plant.
    """
    if not isinstance(plant, Plant):
        missing = [m for m in ("dt", "realtime", "name", "reset", "step", "write_zero", "close",
                               "__enter__", "__exit__", "unwrapped") if not hasattr(plant, m)]
        raise AssertionError(f"{type(plant).__name__} does not implement the Plant protocol"
                             + (f" (missing {', '.join(missing)})" if missing else ""))
    if not (isinstance(plant.dt, float) and 0.0 < plant.dt <= 0.1):
        raise AssertionError(f"plant.dt must be a float in (0, 0.1] s, got {plant.dt!r}")
    if not isinstance(plant.realtime, bool):
        raise AssertionError("plant.realtime must be a bool")
    if not isinstance(plant.name, str) or not plant.name:
        raise AssertionError("plant.name must be a non-empty string")
    if deterministic is None:
        deterministic = bool(getattr(plant.unwrapped, "reproducible", not plant.realtime))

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

    def _run(n: int, what: str, torque: np.ndarray) -> list[Reading]:
        r = plant.reset(seed=seed)
        _check_reading(r, f"{what} reset()")
        if r.truth is not None and "tau" in r.truth and np.any(np.asarray(r.truth["tau"]) != 0.0):
            raise AssertionError(f"{what} reset(): the first reading reports torque {r.truth['tau']}, "
                                 "not zero")
        out = [r]
        last = r.t
        for k in range(n):
            r = plant.step(torque if k % 2 else np.zeros(3))
            _check_reading(r, f"{what} step() #{k}")
            if not r.t > last:
                raise AssertionError(f"{what} step() #{k}: time did not increase ({last} -> {r.t})")
            if not plant.realtime and abs((r.t - last) - plant.dt) > 1e-9:
                raise AssertionError(f"{what} step() #{k}: virtual time advanced {r.t - last} s, not dt")
            last = r.t
            out.append(r)
        return out

    small = np.array([5.0, -5.0, 5.0])  # counts: far below anything that moves the grip far
    try:
        first = _run(steps, "", small)
        if plant.write_zero() is not None:
            raise AssertionError("write_zero() must return None")
        r = plant.step(np.zeros(3))
        _check_reading(r, "step() after write_zero()")
        plant.reset()
        if plant.write_zero() is not None:  # right after a reset too
            raise AssertionError("write_zero() must return None")
        if deterministic:
            again = _run(steps, "second", small)
            for k, (a, b) in enumerate(zip(first, again, strict=True)):
                if a != b:
                    raise AssertionError(f"not deterministic for seed {seed}: reading #{k} differs after a "
                                         f"second reset(seed={seed}) ({a} != {b})")
        r = plant.reset()
        _check_reading(r, "reset() without a seed")
    finally:
        with plant as inside:
            if inside is not plant:
                raise AssertionError("`with plant as p` must give the plant itself")
    plant.close()  # idempotent
    try:
        plant.step(np.zeros(3))
    except PlantError:
        pass
    else:
        raise AssertionError("a closed plant accepted a step (it must raise PlantError)")
    if plant.unwrapped is None:
        raise AssertionError("plant.unwrapped must be a plant")
