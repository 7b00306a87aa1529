"""The app's devices: one plant opened per activity (a recording, a preview), closed after it.

``sim`` and ``emulated`` have no person at the grip: a *scripted hand* makes the
demonstration (a minimum-jerk reach with tremor, :class:`~falconlfd.demonstrator.MinimumJerkReach`)
that begins :data:`HAND_LEAD` seconds after the recording starts. The simulator runs in
virtual time; the app wraps it in :class:`RealtimeSim` so the 1 kHz loop paces it in
wall-clock time and a person watching the page sees the motion as it happens. ``usb`` is
the real Falcon (the helper moves the grip); ``mujoco`` replays on the independent MuJoCo
plant (its demonstrations are recorded on the simulator, since only the scripted hand moves
the grip there).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..plant import RealTimePlant

__all__ = ["DEVICES", "DeviceOptions", "RealtimeSim", "ScriptedHand", "OpenedDevice", "open_device",
           "HAND_LEAD"]

#: Device kinds of ``falconlfd app --device``.
DEVICES = ("sim", "emulated", "usb", "mujoco")
#: Seconds between the start of a recording and the start of the scripted hand's reach.
HAND_LEAD = 0.5


#: The simulator run in wall-clock time (the one wrapper of :mod:`falconlfd.plant`).
RealtimeSim = RealTimePlant


class ScriptedHand:
    """``hand(t) -> (3,)`` for a simulated grip: rests at the reach's start until
    :meth:`begin` is called, then makes the reach ``lead`` seconds later.

    ``clock`` None: the hand moves in the plant's time ``t`` (the simulator, whose readings
    carry that time). A clock (``time.perf_counter``): it moves in wall-clock time, as a
    person's hand does, which matches the emulated Falcon, whose readings are stamped with
    the wall clock; a loop that falls behind then sees the hand where it really is.
    """

    def __init__(self, start, end, duration: float, *, lead: float = HAND_LEAD, seed: int | None = 0,
                 clock: Callable[[], float] | None = None) -> None:
        from ..demonstrator import MinimumJerkReach

        self.reach = MinimumJerkReach(start, end, duration, 0.0, seed=seed)
        self.lead = float(lead)
        self.clock = clock
        self.t0 = math.inf
        self.start = np.asarray(start, dtype=float)

    def begin(self, t: float) -> None:
        """The recording started at plant time ``t`` (ignored with a wall clock)."""
        if not math.isfinite(self.t0):
            self.t0 = (self.clock() if self.clock is not None else float(t)) + self.lead

    def _local(self, t: float) -> float:
        if not math.isfinite(self.t0):
            return -1.0
        now = self.clock() if self.clock is not None else t
        return max(now - self.t0, -1.0)

    def __call__(self, t: float) -> np.ndarray:
        return self.reach.position(self._local(t))

    def velocity(self, t: float) -> np.ndarray:
        return self.reach.velocity(self._local(t))


@dataclass
class DeviceOptions:
    """How the app opens its device.

    Attributes
    ----------
    kind : str
        One of :data:`DEVICES`.
    serial : str or None
        usb: the Falcon's serial when several are attached.
    firmware : path or None
        usb (and optionally emulated): the firmware image.
    seed : int
        Seed of the simulated devices.
    reach : tuple
        sim/emulated: the scripted hand's start and end points (m).
    reach_duration : float
        sim/emulated: seconds of the scripted reach.
    payload_grams : float
        sim/emulated: grams of the simulated toy in the holder during a replay.
    """

    kind: str = "sim"
    serial: str | None = None
    firmware: object = None
    seed: int = 0
    reach: tuple = ((0.005, -0.052, 0.108), (0.0, 0.05, 0.14))
    reach_duration: float = 3.0
    payload_grams: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in DEVICES:
            raise InputError(f"device must be one of {', '.join(DEVICES)}, got {self.kind!r}")
        if not (math.isfinite(self.reach_duration) and self.reach_duration > 0):
            raise InputError(f"reach_duration must be a positive number of seconds, "
                             f"got {self.reach_duration!r}")
        if not (math.isfinite(self.payload_grams) and self.payload_grams >= 0):
            raise InputError(f"payload_grams must be >= 0 g, got {self.payload_grams!r}")

    @property
    def simulated(self) -> bool:
        """Whether no person holds the grip (a scripted hand records)."""
        return self.kind in ("sim", "emulated", "mujoco")


@dataclass
class OpenedDevice:
    """A plant opened for one activity, with its simulator (if any) and scripted hand."""

    plant: object
    sim: object | None = None
    hand: ScriptedHand | None = None

    def sim_time(self) -> float:
        return float(self.sim.t) if self.sim is not None else math.nan

    def close(self) -> None:
        self.plant.close()


def _payload(grams: float):
    from ..units import grams_to_mass_units

    return _Constant(grams_to_mass_units(grams)) if grams > 0 else None


class _Constant:
    """A payload that stays on (mass units)."""

    def __init__(self, m: float) -> None:
        self.m = float(m)

    def __call__(self, t: float) -> float:
        return self.m


def open_device(opts: DeviceOptions, *, purpose: str, notify: Callable[[str], None] | None = None,
                start=None) -> OpenedDevice:
    """Open the device for a ``purpose`` ("record" or "replay").

    For a recording on a simulated device the grip is held by a :class:`ScriptedHand`
    (call ``hand.begin(sim_time)`` when the recording starts); for a replay it starts at
    ``start`` (sim) or the middle of the workspace and the controller holds it.
    """
    from ..sim import FalconSimulator

    say = notify or (lambda message: None)
    if purpose not in ("record", "replay"):
        raise InputError(f"purpose must be 'record' or 'replay', got {purpose!r}")
    if opts.kind == "usb":
        from ..device import load_firmware, open_falcon

        image = load_firmware(opts.firmware) if opts.firmware is not None else None
        return OpenedDevice(open_falcon(opts.serial, firmware=image, notify=say))
    if opts.kind == "mujoco" and purpose == "replay":
        from ..mujoco_plant import MujocoFalcon

        plant = MujocoFalcon(payload=_payload(opts.payload_grams), seed=opts.seed, start=start)
        return OpenedDevice(RealtimeSim(plant), plant, None)
    hand = None
    if purpose == "record":
        hand = ScriptedHand(opts.reach[0], opts.reach[1], opts.reach_duration, seed=opts.seed,
                            clock=time.perf_counter if opts.kind == "emulated" else None)
    payload = _payload(opts.payload_grams) if purpose == "replay" else None
    sim = FalconSimulator(payload=payload, seed=opts.seed,
                          start=hand.start if hand is not None else start)
    if opts.kind == "sim":
        if hand is not None:
            sim.set_hand(hand)
        return OpenedDevice(RealtimeSim(sim), sim, hand)
    from ..device import emulated_falcon, load_firmware

    image = load_firmware(opts.firmware) if opts.firmware is not None else None
    p0 = hand.start if hand is not None else start
    dev = emulated_falcon(sim=sim, realtime=True, hand=hand, homed=True, firmware=image,
                          link_options={"p0": p0} if p0 is not None else None, notify=say)
    return OpenedDevice(dev, sim, hand)


def warm_up() -> None:
    """Compile and import what the loop uses (kernels, controllers, fitting) before any
    real-time run, so the first cycle of the first recording or replay is not late: a
    short replay and a recording on the simulator in virtual time."""
    from ..control import make_controller
    from ..demonstrator import MinimumJerkReach, scripted_demonstration
    from ..fitting import fit_trajectory
    from ..loop import run_replay
    from ..sim import FalconSimulator
    from ..trajectory import minimum_jerk_trajectory

    traj = minimum_jerk_trajectory((0.0, 0.0, 0.11), (0.0, 0.01, 0.115), 0.05)
    for name in ("adaptive", "gravity"):
        run_replay(FalconSimulator(seed=0, start=traj.start), make_controller(name), traj, approach=0.01)
    demo, _ = scripted_demonstration(MinimumJerkReach((0.0, 0.0, 0.11), (0.0, 0.02, 0.12), 0.3, seed=0),
                                     idle_before=0.3, idle_after=0.3, seed=0)
    fit_trajectory(demo)
