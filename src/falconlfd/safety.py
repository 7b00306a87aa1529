r"""The safety layer: a plant wrapper that stops the motors when something is wrong.

:class:`SafePlant` wraps any :class:`~falconlfd.plant.Plant` (the simulator, the emulated
Falcon, the USB Falcon) and implements the same protocol, in the manner of Gymnasium's
``ClipAction`` wrappers. Controllers know nothing of it. On every step it

* clamps each torque to :attr:`SafetyLimits.torque` (a clamp, not a trip) and trips on a
  command that is not three finite numbers (a scalar is never spread over the motors);
* trips when the cycle starts later than :attr:`SafetyLimits.watchdog` after the previous
  one (real-time plants only), and, with the heartbeat thread, when no cycle comes at all;
* trips when the grip leaves the workspace box (:data:`falconlfd.kinematics.WORKSPACE_BOX`
  shrunk by :attr:`SafetyLimits.workspace_margin`; the position is forward kinematics of
  the encoder ticks, warm-started), moves faster than :attr:`SafetyLimits.speed` (speed of
  successive positions, low-pass filtered), loses its homing, or when an emergency-stop
  grip button is pressed;
* trips when the wrapped plant fails in any way (unplug, stalled link, any exception of its
  ``step``) and when the loop reports that the controller raised (:meth:`SafePlant.trip`).

A trip *latches*: zero torque (red LED) is written at once, :class:`SafetyStop` is raised
naming the trigger (a failure of the plant propagates as itself), and every later
:meth:`~SafePlant.step` writes zero torque and raises again until :meth:`SafePlant.rearm`
is called explicitly. The latch is also recorded on the wrapped plant, so a new
``SafePlant`` around the same plant (the loop makes one per run from a
:class:`SafetyLimits`) starts latched: only :meth:`~SafePlant.rearm` clears a stop.

The heartbeat thread and :meth:`~SafePlant.step` take the same lock to latch and to write,
and ``step`` looks at the latch again under it just before forwarding: a torque is never
written after the heartbeat's zero.

Symbols
-------
=========  ====================================  =====  =====
symbol     meaning                               shape  unit
=========  ====================================  =====  =====
``tau``    torque command                        (3,)   count
``p``      grip position from the encoders       (3,)   m
``v_f``    filtered finite-difference velocity   (3,)   m/s
=========  ====================================  =====  =====
"""

from __future__ import annotations

import contextlib
import math
import threading
import weakref
from dataclasses import dataclass, replace

import numpy as np

from .clock import as_clock
from .errors import InputError
from .kinematics import WORKSPACE_BOX
from .plant import LED_RED, Plant, PlantBase, PlantError, Reading
from .tracker import EncoderTracker
from .units import FIRMWARE_LIMIT

__all__ = ["SafetyLimits", "SafetyStop", "SafePlant", "TRIGGERS", "timing_budget"]

_SHAPE3 = (3,)

#: Names of the triggers a :class:`SafetyStop` can carry.
TRIGGERS = ("torque", "watchdog", "workspace", "speed", "estop", "homing", "controller", "plant",
            "interrupt")

#: The stops the safety layer latched, per wrapped plant (weakly held): a stop survives a new
#: wrapper of the same plant, and nothing is stored on the wrapped plant itself.
_LATCHES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _latch_of(plant) -> SafetyStop | None:
    try:
        return _LATCHES.get(plant)
    except TypeError:  # a plant that cannot be weakly referenced or hashed: this wrapper only
        return None


def _set_latch(plant, stop: SafetyStop | None) -> None:
    with contextlib.suppress(TypeError):
        if stop is None:
            _LATCHES.pop(plant, None)
        else:
            _LATCHES[plant] = stop


class SafetyStop(PlantError):
    """The safety layer stopped the motors (zero torque is latched).

    Attributes
    ----------
    trigger : str
        One of :data:`TRIGGERS`.
    """

    def __init__(self, trigger: str, message: str) -> None:
        self.trigger = trigger
        super().__init__(f"safety stop ({trigger}): {message}; zero torque written")


@dataclass(frozen=True)
class SafetyLimits:
    """Limits of :class:`SafePlant`; a limit set to ``None`` (or 0 buttons) is not checked.

    Attributes
    ----------
    torque : float
        Largest torque magnitude per motor (counts); commands beyond it are clamped.
        At most the firmware's 16-bit-safe limit (:data:`falconlfd.units.FIRMWARE_LIMIT`).
    workspace_margin : float or None
        The grip must stay inside :data:`~falconlfd.kinematics.WORKSPACE_BOX` shrunk by this
        margin (m); None switches the wall off.
    speed : float or None
        Largest speed of the grip (m/s), from the filtered difference of positions over the
        readings' time stamps (not the nominal period: after a late cycle the grip has moved
        for the whole gap).
    speed_filter : float
        Time constant (s) of the first-order filter on the finite-difference velocity (one
        encoder tick per period alone reads as about 0.04 m/s).
    watchdog : float or None
        Largest gap between two steps (s), checked for real-time plants only.
    heartbeat : bool
        Also run a background thread that writes zero torque when no step arrives within
        ``watchdog`` while the plant is running (catches a loop stuck in Python code).
    estop_buttons : int
        Grip buttons (bitmask) that stop the motors while pressed.
    require_homed : bool
        Trip when the plant reports that the homing was lost.
    """

    torque: float = 3000.0
    workspace_margin: float | None = 0.002
    speed: float | None = 0.6
    speed_filter: float = 0.02
    watchdog: float | None = 0.005
    heartbeat: bool = False
    estop_buttons: int = 0xF
    require_homed: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.torque) and 0 < self.torque <= FIRMWARE_LIMIT):
            raise InputError(f"torque must be in (0, {FIRMWARE_LIMIT}] counts, got {self.torque!r}")
        if self.workspace_margin is not None and not (0 <= self.workspace_margin < 0.05):
            raise InputError("workspace_margin must be in [0, 0.05) m or None, "
                             f"got {self.workspace_margin!r}")
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise InputError(f"speed must be a positive speed in m/s or None, got {self.speed!r}")
        if not (math.isfinite(self.speed_filter) and self.speed_filter >= 0):
            raise InputError(f"speed_filter must be a non-negative time in s, got {self.speed_filter!r}")
        if self.watchdog is not None and not (math.isfinite(self.watchdog) and self.watchdog > 0):
            raise InputError(f"watchdog must be a positive time in s or None, got {self.watchdog!r}")
        if self.heartbeat and self.watchdog is None:
            raise InputError("heartbeat needs a watchdog time")
        if not (isinstance(self.estop_buttons, int) and 0 <= self.estop_buttons <= 0xF):
            raise InputError(f"estop_buttons must be a 4-bit mask, got {self.estop_buttons!r}")

    def but(self, **changes) -> SafetyLimits:
        """A copy with some limits changed (``limits.but(speed=None)``)."""
        return replace(self, **changes)


def timing_budget(plant, limits: SafetyLimits) -> dict[str, float] | None:
    """The timing budget of a real-time device under ``limits``, checked (docs/hardware.md).

    A lost or corrupted reply costs one attempt of ``reply_timeout`` before the command is
    re-sent, up to ``retries`` times. The cycle after the slowest exchange that still
    succeeds starts at most ``(retries + 1) * reply_timeout`` (plus the cycle's work)
    after the one before it, so that must stay below the watchdog, or no re-send could
    ever save a cycle: the watchdog would stop the run first. The heartbeat stops the
    motors after ``2 * watchdog`` without any cycle.

    Returns ``None`` for a plant without a reply timeout (the simulator) or without a
    watchdog; else ``{"reply_timeout", "retries", "exchange_max", "watchdog", "heartbeat",
    "margin"}`` (s, ``retries`` a count).

    Raises
    ------
    InputError
        If ``(retries + 1) * reply_timeout >= watchdog``.
    """
    unwrapped = getattr(plant, "unwrapped", plant)
    reply = getattr(unwrapped, "reply_timeout", None)
    retries = getattr(unwrapped, "retries", None)
    wd = limits.watchdog
    if reply is None or retries is None or wd is None or not getattr(plant, "realtime", False):
        return None
    worst = (int(retries) + 1) * float(reply)
    if worst >= wd:
        raise InputError(
            f"{plant.name}: the timing budget does not hold: {int(retries) + 1} attempts of "
            f"{float(reply) * 1e3:.1f} ms (reply_timeout, retries {int(retries)}) take {worst * 1e3:.1f} ms, "
            f"not less than the {wd * 1e3:.1f} ms watchdog, so a lost packet would stop the run "
            "before its re-send could answer; shorten reply_timeout, lower retries or raise the watchdog")
    return {"reply_timeout": float(reply), "retries": float(retries), "exchange_max": worst,
            "watchdog": float(wd), "heartbeat": 2.0 * float(wd), "margin": float(wd) - worst}


class SafePlant(PlantBase):
    """A plant wrapped in the safety layer; implements :class:`~falconlfd.plant.Plant`.

    Parameters
    ----------
    plant : Plant
        The plant to protect. ``SafePlant`` forwards ``dt``, ``realtime``, ``name``.
    limits : SafetyLimits, optional
        Default :class:`SafetyLimits()`.
    clock : Clock or callable, optional
        Where the watchdog and the heartbeat read the time: a :mod:`falconlfd.clock` clock
        or a callable returning seconds (default the system clock); tests pass a
        :class:`~falconlfd.clock.FakeClock`, the loop the clock of its schedule.

    Attributes
    ----------
    plant : Plant
        The wrapped plant (:attr:`unwrapped` is the one inside every wrapper).
    latched : SafetyStop or None
        The stop in force, if any (also one latched by an earlier wrapper of ``plant``: the
        safety layer keeps a weak record of its stops per plant, and only :meth:`rearm`
        clears it; the wrapped plant carries no trace of it).
    position : ndarray, shape (3,)
        Grip position at the last reading (m), NaN before the first.
    speed : float
        Filtered speed at the last reading (m/s).
    budget : dict or None
        The checked timing budget of a real-time device (:func:`timing_budget`).
    last_reading : Reading or None
        The reading of the last step, also one that tripped a stop (the loop logs it).
    """

    def __init__(self, plant: Plant, limits: SafetyLimits | None = None, *, clock=None) -> None:
        self.plant = plant
        self.limits = limits if limits is not None else SafetyLimits()
        if not isinstance(self.limits, SafetyLimits):
            raise InputError(f"limits must be a SafetyLimits, got {type(self.limits).__name__}")
        self.dt = float(plant.dt)
        self.realtime = bool(plant.realtime)
        self.name = f"{plant.name} (safety layer)"
        self.latched: SafetyStop | None = _latch_of(plant)
        self.clock = as_clock(clock)
        self._clock = self.clock.now
        self.budget = timing_budget(plant, self.limits)
        self.last_reading: Reading | None = None  # the reading of the last step (also one that tripped)
        self._last: float | None = None
        self._zero = np.zeros(3)
        self._tau = np.zeros(3)
        self._tracker = EncoderTracker()
        self.position = np.full(3, np.nan)
        self._v_f = np.zeros(3)
        self.speed = 0.0
        lo = self.limits.workspace_margin
        self._box = None if lo is None else tuple((a + lo, b - lo) for a, b in WORKSPACE_BOX)
        self._t_read = math.nan  # time stamp of the last reading whose position was taken
        self._lock = threading.RLock()
        self._running = False
        self._closed = False
        self._hb: threading.Thread | None = None
        self._hb_stop = threading.Event()

    # ---- the protocol --------------------------------------------------------------------
    @property
    def unwrapped(self) -> Plant:
        """The plant inside every wrapper (as Gymnasium's ``Wrapper.unwrapped``)."""
        inner = self.plant
        return getattr(inner, "unwrapped", inner)

    def reset(self, *, seed: int | None = None) -> Reading:
        """Reset the wrapped plant (with ``seed`` when given); refuses while a stop is
        latched (call :meth:`rearm`)."""
        if self.latched is not None:
            raise SafetyStop(self.latched.trigger, "a safety stop is latched; call rearm() after "
                             "checking the device and the workspace")
        with self._lock:
            r = self.plant.reset() if seed is None else self.plant.reset(seed=seed)
        self.position[:] = np.nan
        self._v_f[:] = 0.0
        self.speed = 0.0
        self._last = None  # the gap from reset to the first step is not watched (JIT warm-up)
        self._check_reading(r, first=True)
        self._running = True
        if self.limits.heartbeat and self.realtime and self._hb is None:
            self._hb_stop = threading.Event()
            self._hb = threading.Thread(target=self._heartbeat, args=(self._hb_stop,),
                                        name="falconlfd-heartbeat", daemon=True)
            self._hb.start()
        return r

    def step(self, tau, leds: int = 0) -> Reading:
        """Check, clamp and forward one command; check the reading that comes back."""
        self.last_reading = None
        if self.latched is not None:
            self._write_zero_quietly()
            raise SafetyStop(self.latched.trigger, "stop latched earlier; call rearm() to continue")
        now = self._clock()
        wd = self.limits.watchdog
        if wd is not None and self.realtime and self._last is not None and now - self._last > wd:
            late = now - self._last
            self._last = now
            self.trip("watchdog", f"the cycle came {late * 1e3:.1f} ms after the previous one "
                      f"(limit {wd * 1e3:.1f} ms)")
        self._last = now
        t = self._tau
        try:
            # an ndarray of shape (3,) is what every controller returns: no np.ndim/len for it
            if not (tau.__class__ is np.ndarray and tau.shape == _SHAPE3) and (np.ndim(tau) != 1
                                                                              or len(tau) != 3):
                raise ValueError(f"shape {np.shape(tau)}, not (3,)")
            t[:] = tau
        except (ValueError, TypeError, OverflowError) as exc:  # an int beyond float: OverflowError
            self.trip("torque", f"the torque command is not three numbers ({exc})", cause=exc)
        # scalar checks on the three elements (np.all(np.isfinite) and np.clip cost 5 and 3 us)
        t0, t1, t2 = t.tolist()
        if not (math.isfinite(t0) and math.isfinite(t1) and math.isfinite(t2)):
            self.trip("torque", f"non-finite torque command {np.asarray(tau)!r}")
        lim = self.limits.torque  # the clamp: min(max(t, -lim), lim) per motor, as np.clip
        if not -lim <= t0 <= lim:
            t[0] = lim if t0 > lim else -lim
        if not -lim <= t1 <= lim:
            t[1] = lim if t1 > lim else -lim
        if not -lim <= t2 <= lim:
            t[2] = lim if t2 > lim else -lim
        with self._lock:
            if self.latched is not None:  # latched meanwhile (the heartbeat): only zero goes out
                self._write_zero_quietly()
                raise SafetyStop(self.latched.trigger, "stop latched while this cycle was prepared; "
                                 "call rearm() to continue")
            try:
                r = self.plant.step(t, leds)
            except KeyboardInterrupt:
                self._latch(SafetyStop("interrupt", "interrupted (Ctrl-C)"))
                self._write_zero_quietly()
                raise
            except Exception as exc:  # unplug, stalled link, or any failure of the plant
                self._latch(SafetyStop("plant", f"{type(exc).__name__}: {exc}"))
                self._write_zero_quietly(exc)
                raise
        self.last_reading = r
        self._check_reading(r)
        self._running = True
        return r

    def stop_heartbeat(self) -> None:
        """Stop the heartbeat thread (if any) but keep the wrapped plant open. Idempotent."""
        self._running = False
        hb, self._hb = self._hb, None
        self._hb_stop.set()
        if hb is not None:
            hb.join(timeout=1.0)

    def close(self) -> None:
        """Zero torque, stop the heartbeat and close the wrapped plant. Idempotent."""
        self._closed = True
        self.stop_heartbeat()
        with self._lock:
            self.plant.close()

    def write_zero(self, leds: int = 0) -> None:
        """Write zero torque now (allowed while latched); used by the loop's exit paths."""
        self._running = False
        with self._lock:
            if hasattr(self.plant, "write_zero"):
                self.plant.write_zero(leds) if leds else self.plant.write_zero()
            else:
                self.plant.step(self._zero, leds)

    # ---- stops ---------------------------------------------------------------------------
    def trip(self, trigger: str, message: str, cause: BaseException | None = None):
        """Latch a stop, write zero torque, raise :class:`SafetyStop` (from ``cause``)."""
        stop = SafetyStop(trigger, message)
        self._latch(stop)
        self._write_zero_quietly()
        raise stop from cause

    def rearm(self) -> None:
        """Clear a latched stop (the explicit reset a stop needs), also the safety layer's
        record of it for the wrapped plant."""
        with self._lock:
            self.latched = None
            self._last = None
            _set_latch(self.plant, None)

    def _latch(self, stop: SafetyStop) -> None:
        self._running = False
        if self.latched is None:
            self.latched = stop
            _set_latch(self.plant, stop)

    def _write_zero_quietly(self, failure: BaseException | None = None) -> None:
        try:
            self.write_zero(LED_RED)
        except Exception as exc:  # the plant is failing already; keep the first error in front
            for err in (self.latched, failure):  # the stop, and the failure that caused it
                if err is not None:
                    err.add_note(f"writing zero torque failed: {type(exc).__name__}: {exc}")

    def _heartbeat(self, stop: threading.Event) -> None:
        wd = float(self.limits.watchdog or 0.005)
        while not self._closed and not stop.wait(wd / 2):
            self._heartbeat_check(wd)

    def _heartbeat_check(self, wd: float) -> None:
        """One look of the heartbeat: latch and write zero when no cycle came for ``2 wd``.

        The clock is read before the time of the last cycle: if this thread is delayed in
        between (by the GIL while the loop spins, or by the OS), the cycle's time can only
        be fresher, so a delay of the heartbeat itself never reads as a late loop."""
        now = self._clock()
        last = self._last
        if not self._running or self.latched is not None or last is None or now - last <= 2 * wd:
            return
        with self._lock:  # decide again under the lock: a step may have come meanwhile
            now = self._clock()
            last = self._last
            if not self._running or self.latched is not None or last is None:
                return
            late = now - last
            if late > 2 * wd:
                self._latch(SafetyStop("watchdog", f"no cycle for {late * 1e3:.1f} ms "
                                       f"(heartbeat, limit {2 * wd * 1e3:.1f} ms)"))
                self._write_zero_quietly()

    # ---- checks of a reading -------------------------------------------------------------
    def _check_reading(self, r: Reading, first: bool = False) -> None:
        lim = self.limits
        if lim.require_homed and not r.homed and not first:
            self.trip("homing", "the device reports its axes as not homed any more")
        if lim.estop_buttons and r.buttons & lim.estop_buttons:
            self.trip("estop", f"emergency-stop grip button pressed (buttons 0x{r.buttons:x})")
        if not r.homed:
            return  # un-homed positions are meaningless; the loop refuses such a start
        tracker = self._tracker
        if not tracker.update(r.ticks):
            if self._box is not None:
                self.trip("workspace", f"the encoder ticks {r.ticks} match no reachable position")
            return
        p = tracker.p
        pl = p.tolist()  # the checks on Python floats (the same comparisons and operations)
        box = self._box
        if box is not None:
            (lo0, hi0), (lo1, hi1), (lo2, hi2) = box
            if not (lo0 <= pl[0] <= hi0 and lo1 <= pl[1] <= hi1 and lo2 <= pl[2] <= hi2):
                for axis, (lo, hi) in enumerate(box):  # the first axis outside, as it is named
                    if not (lo <= pl[axis] <= hi):
                        self.trip("workspace", "the grip left the workspace at ({:.4f}, {:.4f}, {:.4f}) m "
                                  "(axis {} outside [{:.4f}, {:.4f}] m)".format(pl[0], pl[1], pl[2],
                                                                               "xyz"[axis], lo, hi))
        position = self.position
        q0, q1, q2 = position.tolist()
        if lim.speed is not None and not first and math.isfinite(q0):
            # first-order low-pass of the velocity over the readings' own time stamps: after a
            # late cycle the grip has moved for the whole gap, and dividing by the nominal period
            # read a 4 ms stall at 60 mm/s as 0.3 m/s (a false stop on a loaded machine)
            gap = r.t - self._t_read
            if not gap >= 0.0:  # no usable stamp (nan) or out of order: the nominal period
                gap = self.dt if not math.isfinite(gap) else 0.0
            den = lim.speed_filter + gap
            if den <= 0.0:
                den = self.dt
            vf = self._v_f
            v0, v1, v2 = vf.tolist()
            # vf += ((p - position) - vf * gap) / den, element by element
            v0 += ((pl[0] - q0) - v0 * gap) / den
            v1 += ((pl[1] - q1) - v1 * gap) / den
            v2 += ((pl[2] - q2) - v2 * gap) / den
            vf[0] = v0
            vf[1] = v1
            vf[2] = v2
            self.speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            if self.speed > lim.speed:
                position[:] = p
                self.trip("speed", f"the grip moves at {self.speed:.3f} m/s (limit {lim.speed:.3f} m/s)")
        position[:] = p
        self._t_read = float(r.t)
