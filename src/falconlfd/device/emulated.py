r"""The emulated Falcon: a byte-level fake of the Falcon's FTDI link, with physics behind it.

:class:`EmulatedFalconLink` implements :class:`~.transport.Transport` at the level of
pyftdi's ``read_data``/``write_data`` (payload bytes; the two FTDI modem-status bytes of
each USB IN transfer are pyftdi's business and are not emulated). It is a small state
machine that behaves like the device:

* **loader** (after power-up, and after every DTR low-to-high edge, which resets the
  microcontroller): at 9600 baud with DTR high it answers ``0A 43 0D`` with
  ``0A 44 2C 0D``; then at about 140 kbaud with DTR low it answers ``'A'`` with ``'A'``
  and enters the upload;
* **upload**: every byte is echoed; switching to the normal baud rate boots the image
  (an image of implausible size "crashes": the device stays silent);
* **firmware**: every well-formed 16-byte command packet (at the normal baud rate) is
  applied for one control period to the simulator (:class:`falconlfd.sim.FalconSimulator`,
  the torque converted back to model counts with the same constants as
  :func:`falconlfd.units.model_to_firmware`) and answered with a status packet: the
  simulator's quantised encoder counts, the grip buttons and the homed flags.

Before homing, the encoder counts are relative to the power-up pose (as a real Falcon's
counters are); in homing mode the axes report homed one after another (after
``homing_time``, a stand-in for the pull-out-push-in the user performs) and from then on
counts are absolute.

Faults can be injected at any time (:meth:`EmulatedFalconLink.inject`, or scheduled in
simulated time with :meth:`EmulatedFalconLink.schedule`): dropped replies (also at random,
``drop_rate``), late replies, corrupted replies (bad frame, bad nibble, truncated, junk), a
stalled link, an unplug, a loader that fails its handshake, a corrupted upload echo.

Wire timing. In real time (``realtime=True``) a read that finds nothing waits for its
timeout on the link's ``clock`` (a :class:`~falconlfd.clock.FakeClock` in tests), a reply
becomes readable ``reply_latency`` seconds after its command, and a late reply
(``inject("late", delay=...)``) that much later; in virtual time a late reply is released
by the next command (it arrives one exchange late). :meth:`EmulatedFalconLink.pending`
reports the bytes readable now, as pyftdi's buffer does.

Homing bit (``homing_model``): ``"libnifalcon"`` (default) follows libnifalcon's firmware
notes: the homed flags are reported only in replies to packets that set the homing-mode
bit; ``"latched"`` reports them in every reply once homed (what captures of Novint's
driver, which clears the bit after homing, imply). Every command received is kept in
:attr:`EmulatedFalconLink.commands` (and what the host tried to write after an unplug in
:attr:`EmulatedFalconLink.lost_writes`), so tests can check what went over the wire.

For recording, a scripted hand moves the grip (:func:`scripted_session`: by default the
scripted demonstrator's reach, pressing the start and stop buttons around it;
:func:`hand_from_file` follows a stored trajectory instead).
"""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ..clock import as_clock
from ..units import FIRMWARE_SIGN
from .errors import DeviceDisconnectedError, TransportError
from .firmware import MAX_IMAGE_SIZE, MIN_IMAGE_SIZE, dummy_firmware
from .protocol import (
    HOMING_MODE,
    LOADER_BAUD,
    LOADER_PROBE,
    LOADER_REPLY,
    LOADER_START,
    NORMAL_BAUD,
    UPLOAD_BAUD,
    PacketReader,
    _unpack3,
    encode_status,
    is_packet,
)

__all__ = [
    "EmulatedFalconLink",
    "Command",
    "emulated_falcon",
    "scripted_session",
    "hand_from_file",
    "PAPER_REACH",
    "FAULTS",
]

#: The paper's demonstration (FALCON.md section 8): start and end points (m).
PAPER_REACH = ((0.005, -0.052, 0.108), (0.0, 0.05, 0.14))
#: Faults :meth:`EmulatedFalconLink.inject` knows.
FAULTS = ("drop", "late", "corrupt", "stall", "unstall", "unplug", "fail_handshake", "corrupt_echo",
          "power_cycle")
#: Longest gap (s) between two commands the physics catches up over when it follows the
#: clock (``physics_clock``); after a longer one (no command: between runs, a paused
#: process) it resumes from where it was, as the simulator did before.
MAX_CATCH_UP = 0.02
#: Firmware behaviours of the homing-mode bit the emulated Falcon can model.
HOMING_MODELS = ("libnifalcon", "latched")
_CORRUPT_MODES = ("frame", "nibble", "truncate", "junk")


def _near(baud: int, nominal: int, tol: float = 0.05) -> bool:
    return abs(baud - nominal) <= tol * nominal


class Command(NamedTuple):
    """One command packet as the emulated device received it.

    Attributes
    ----------
    index : int
        Running number of valid command packets since power-up.
    forces : tuple of 3 int
        Firmware motor commands.
    info : int
        LED bits | homing mode.
    t : float
        Simulated time when it arrived (s).
    """

    index: int
    forces: tuple[int, int, int]
    info: int
    t: float

    @property
    def zero(self) -> bool:
        """Whether this command is zero torque."""
        return self.forces == (0, 0, 0)


class EmulatedFalconLink:
    """A Falcon behind an FTDI chip, emulated byte by byte; implements the transport.

    Parameters
    ----------
    sim : Plant, optional
        The physics; default ``FalconSimulator(seed=seed)``. It is reset at power-up at
        ``p0``.
    p0 : array-like, shape (3,), optional
        Where the grip rests at power-up (default the simulator's default).
    realtime : bool
        Behave like a wire in wall-clock time: a read that finds no data waits for its
        timeout. False returns at once (virtual time, for fast tests).
    hand : callable, optional
        ``hand(t) -> (3,)`` moves the grip kinematically (simulated time; see
        :meth:`FalconSimulator.set_hand`); None: the motors and gravity move it.
    buttons : callable, optional
        ``buttons(t) -> int``: grip buttons pressed at simulated time ``t``.
    homed : bool
        Start with all axes homed (as after a previous session).
    homing_time : float
        Seconds of homing mode after which the last axis reports homed.
    handshake : bool
        False: the loader never answers its handshake.
    firmware_loaded : bool
        Start with the firmware running (no upload needed).
    expected_image : bytes, optional
        If given, only this exact image boots.
    hold_until_homed : bool
        Until homing is done, the (emulated) user's hand holds the grip still at its
        power-up pose; afterwards the grip is free (or follows ``hand``).
    history : int
        How many received commands :attr:`commands` keeps.
    seed : int, optional
        Seeds the default simulator, the junk of corrupted packets and random drops.
    clock : Clock or callable, optional
        The wire's clock in real time (default the system clock).
    reply_latency : float
        Real time only: seconds from a command to its reply being readable.
    drop_rate : float
        Probability that a reply is lost on the wire (seeded by ``seed``).
    homing_model : {"libnifalcon", "latched"}
        When the homed flags are reported (see the module notes).
    physics_clock : bool, optional
        Real time only: the physics follows the wire's clock, as a real Falcon's does: a
        command steps the simulator by the whole periods elapsed since the first command
        (rounded to the nearest), so a command on time steps it once, a late one more, and
        commands bunched behind a late reply (or a re-send) step it not at all; gaps over
        :data:`MAX_CATCH_UP` are not simulated (the physics pauses, as between sessions).
        False: one period per command, whenever it comes (virtual time always is).
        Default: ``realtime``.
    """

    def __init__(self, sim=None, *, p0=None, realtime: bool = False, hand: Callable | None = None,
                 buttons: Callable[[float], int] | None = None, homed: bool = False,
                 homing_time: float = 0.3, handshake: bool = True, firmware_loaded: bool = False,
                 expected_image: bytes | None = None, hold_until_homed: bool = True,
                 history: int = 200_000, seed: int | None = None, name: str = "emulated Falcon",
                 clock=None, reply_latency: float = 0.0, drop_rate: float = 0.0,
                 homing_model: str = "libnifalcon", physics_clock: bool | None = None) -> None:
        if homing_model not in HOMING_MODELS:
            raise ValueError(f"homing_model must be one of {HOMING_MODELS}, got {homing_model!r}")
        if not 0.0 <= drop_rate < 1.0:
            raise ValueError(f"drop_rate must be in [0, 1), got {drop_rate!r}")
        if sim is None:
            from ..sim import FalconSimulator

            sim = FalconSimulator(seed=seed)
        self.sim = sim
        self.name = name
        self.realtime = bool(realtime)
        self.clock = as_clock(clock)
        self.reply_latency = float(reply_latency)
        self.drop_rate = float(drop_rate)
        self.homing_model = homing_model
        self.dropped = 0  # replies lost on the wire (injected or at random)
        self.late_sent = 0  # replies delivered late
        self.dt = float(sim.dt)
        self.physics_clock = self.realtime if physics_clock is None else bool(physics_clock) and self.realtime
        self._phys_t0 = -1  # ns of the first command's period (physics on the clock)
        self._phys_steps = 0
        self.physics_skipped = 0  # commands that found their period simulated already
        self._p0 = p0
        self._buttons = buttons
        self.homing_time = float(homing_time)
        self.handshake_ok = bool(handshake)
        self.expected_image = expected_image
        self.hold_until_homed = bool(hold_until_homed)
        self.commands: deque[Command] = deque(maxlen=int(history))
        self.lost_writes: deque[bytes] = deque(maxlen=64)
        self._rng = np.random.default_rng(seed)
        # line state (what the FTDI chip was told)
        self.baud = 9600
        self.latency_ms = 16
        self.dtr = False
        self.rts = False
        self.line_8n1 = False
        self.closed = False
        # faults
        self._drop = 0
        self._late: list[float] = []  # delays of the next late replies
        self._inflight: deque[tuple[int, bytes]] = deque()  # (readable at ns, bytes) in real time
        self._held: list[bytes] = []  # late replies waiting for the next command (virtual time)
        self._corrupt: list[str] = []
        self._corrupt_echo = 0
        self.stalled = False
        self.unplugged = False
        self._schedule: list[tuple[float, int, str, dict]] = []
        self._sched_n = 0
        # device state
        self._out = bytearray()
        self._tau = np.zeros(3)
        self._cmd = PacketReader(max_info=0x0F)
        self._loader_in = bytearray()
        self.image = bytearray()
        self.uploads = 0
        self.handshakes = 0
        self.reopens = 0  # USB reopens (between whole firmware loads)
        self._hand = hand
        self._power_up(firmware_loaded, homed)

    # ---- device state --------------------------------------------------------------------
    def _power_up(self, firmware_loaded: bool = False, homed: bool = False) -> None:
        r = self.sim.reset() if self._p0 is None else self.sim.reset(self._p0)
        self._phys_t0 = -1
        self._rest = np.array(r.truth["x"], dtype=float) if r.truth and "x" in r.truth else None
        self._reading = r
        self._hold = False
        self.mode = "firmware" if firmware_loaded else "loader"
        self._probed = False
        self._homed_axes = 3 if homed else 0
        self._homing_elapsed = 0.0
        self._offset = (0, 0, 0) if homed else tuple(int(v) for v in r.ticks)
        self._update_hand()
        self._n_cmd = 0
        self._out.clear()
        self._inflight.clear()
        self._held.clear()
        self._loader_in.clear()

    @property
    def t(self) -> float:
        """Simulated time since power-up (s)."""
        return float(self._reading.t)

    def truth(self) -> dict:
        """Ground truth of the last reading (a side channel for logs; not on the wire)."""
        return self._reading.truth or {}

    def set_hand(self, hand: Callable | None) -> None:
        """Let a scripted hand move the grip (``hand(t) -> (3,)``), or release it (None)."""
        self._hand = hand
        self._update_hand()

    def _update_hand(self) -> None:
        """The scripted hand if any; else, until homing is done, the user's hand holds the
        grip at its power-up pose (homing is done with a hand on the grip); else none."""
        if self._hand is not None:
            self.sim.set_hand(self._hand)
            self._hold = False
        elif self._homed_axes < 3 and self.hold_until_homed and self._rest is not None:
            rest = self._rest.copy()
            self.sim.set_hand(lambda t: rest)
            self._hold = True
        else:
            self.sim.set_hand(None)
            self._hold = False

    def set_buttons(self, buttons: Callable[[float], int] | None) -> None:
        """Script the grip buttons: ``buttons(t) -> int`` (simulated time), or None."""
        self._buttons = buttons

    # ---- faults --------------------------------------------------------------------------
    def inject(self, fault: str, n: int = 1, mode: str = "frame", delay: float = 0.002) -> None:
        """Inject a fault now.

        ``"drop"``/``"corrupt"``: the next ``n`` replies are lost / corrupted (``mode`` one
        of ``"frame"``, ``"nibble"``, ``"truncate"``, ``"junk"``); ``"late"``: the next
        ``n`` replies arrive ``delay`` seconds late (real time) or after the next command
        (virtual time); ``"stall"``: no reply
        until ``"unstall"``; ``"unplug"``: every later call fails as if the cable were
        pulled; ``"fail_handshake"``: the loader stops answering; ``"corrupt_echo"``: the
        next ``n`` upload echoes carry a wrong byte; ``"power_cycle"``: the device restarts
        (firmware and homing lost).
        """
        if fault == "drop":
            self._drop += int(n)
        elif fault == "late":
            self._late.extend([float(delay)] * int(n))
        elif fault == "corrupt":
            if mode not in _CORRUPT_MODES:
                raise ValueError(f"corrupt mode must be one of {_CORRUPT_MODES}, got {mode!r}")
            self._corrupt.extend([mode] * int(n))
        elif fault == "stall":
            self.stalled = True
        elif fault == "unstall":
            self.stalled = False
        elif fault == "unplug":
            self.unplugged = True
        elif fault == "fail_handshake":
            self.handshake_ok = False
        elif fault == "corrupt_echo":
            self._corrupt_echo += int(n)
        elif fault == "power_cycle":
            self._power_up()
        else:
            raise ValueError(f"unknown fault {fault!r}; known: {', '.join(FAULTS)}")

    def schedule(self, t: float, fault: str, **options) -> None:
        """Inject ``fault`` when the simulated time reaches ``t`` (s); see :meth:`inject`."""
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; known: {', '.join(FAULTS)}")
        self._sched_n += 1
        bisect.insort(self._schedule, (float(t), self._sched_n, fault, options))

    def _run_schedule(self) -> None:
        while self._schedule and self._schedule[0][0] <= self.t + 1e-12:
            _, _, fault, options = self._schedule.pop(0)
            self.inject(fault, **options)

    def _check_plugged(self, what: str) -> None:
        if self.unplugged:
            raise DeviceDisconnectedError(f"{self.name}: the device is gone during {what} "
                                          "(No such device (it may have been disconnected))")
        if self.closed:
            raise TransportError(f"{self.name}: the link is closed")

    # ---- the transport -------------------------------------------------------------------
    def write(self, data: bytes) -> int:
        if self.unplugged:  # what the host tried to send into the void (tests look at it)
            self.lost_writes.append(bytes(data))
        self._check_plugged("write")
        data = bytes(data)
        if self.mode == "firmware":
            self._firmware_rx(data)
        elif self.mode == "upload":
            self._upload_rx(data)
        else:
            self._loader_rx(data)
        return len(data)

    def _arrive(self, now_ns: int) -> None:
        q = self._inflight
        while q and q[0][0] <= now_ns:
            self._out += q.popleft()[1]

    def pending(self) -> int:
        """Bytes readable now (what pyftdi's buffer would hold)."""
        if self._inflight:
            self._arrive(self.clock.now_ns())
        return len(self._out)

    def read(self, n: int, timeout: float) -> bytes:
        self._check_plugged("read")
        if self._inflight:
            clock = self.clock
            now = clock.now_ns()
            self._arrive(now)
            if not self._out and timeout > 0:
                due = self._inflight[0][0]
                if due <= now + int(timeout * 1e9):
                    clock.sleep_until_ns(due)  # the reply arrives within the wait
                    self._arrive(clock.now_ns())
        if not self._out:
            if self.realtime and timeout > 0:
                self.clock.sleep(timeout)  # a silent device: the wire waits for its timeout
            return b""
        out = bytes(self._out[:n])
        del self._out[:n]
        return out

    def set_baudrate(self, baud: int) -> int:
        self._check_plugged("baud rate setting")
        self.baud = int(baud)
        if self.mode == "upload" and _near(self.baud, NORMAL_BAUD):
            self._boot()
        return self.baud

    def set_latency_timer(self, ms: int) -> None:
        self._check_plugged("latency setting")
        if not 1 <= int(ms) <= 255:
            raise TransportError(f"{self.name}: latency timer {ms} ms out of range")
        self.latency_ms = int(ms)

    def set_line_8n1(self) -> None:
        self._check_plugged("line setting")
        self.line_8n1 = True

    def set_dtr(self, state: bool) -> None:
        self._check_plugged("DTR setting")
        rising = bool(state) and not self.dtr
        self.dtr = bool(state)
        if rising:  # DTR resets the microcontroller into its loader
            self._reset_mcu()

    def set_rts(self, state: bool) -> None:
        self._check_plugged("RTS setting")
        self.rts = bool(state)

    def reset(self) -> None:
        self._check_plugged("reset")
        self._out.clear()
        self._inflight.clear()

    def purge(self) -> None:
        self._check_plugged("purge")
        self._out.clear()
        self._inflight.clear()
        self._held.clear()
        self._cmd.clear()

    def reopen(self) -> None:
        """Close and reopen the USB device: buffers and the FTDI's settings are lost, the
        microcontroller keeps running (its state is unchanged). Also after :meth:`close`."""
        if self.unplugged:
            self._check_plugged("reopen")
        self.closed = False
        self.reopens += 1
        self.purge()
        self._loader_in.clear()
        self.baud, self.latency_ms = 9600, 16
        self.dtr = self.rts = self.line_8n1 = False

    def close(self) -> None:
        self.closed = True

    # ---- loader, upload, boot ------------------------------------------------------------
    def _reset_mcu(self) -> None:
        self.mode = "loader"
        self._probed = False
        self._loader_in.clear()
        self.image.clear()

    def _loader_rx(self, data: bytes) -> None:
        if not self.line_8n1:
            return
        buf = self._loader_in
        buf += data
        if _near(self.baud, LOADER_BAUD) and self.dtr and not self.rts and LOADER_PROBE in buf:
            buf.clear()
            if self.handshake_ok:
                self.handshakes += 1
                self._probed = True
                self._out += (b"\x00" if self.handshakes % 2 == 0 else b"") + LOADER_REPLY
        elif (self._probed and _near(self.baud, UPLOAD_BAUD) and not self.dtr
              and LOADER_START in buf):
            buf.clear()
            self._out += LOADER_START
            self.mode = "upload"
            self.image.clear()
        elif len(buf) > 64:
            del buf[:-8]

    def _upload_rx(self, data: bytes) -> None:
        if not _near(self.baud, UPLOAD_BAUD):
            return
        self.image += data
        echo = bytearray(data)
        if self._corrupt_echo and echo:
            self._corrupt_echo -= 1
            echo[len(echo) // 2] ^= 0x5A
        self._out += echo

    def _boot(self) -> None:
        self.uploads += 1
        img = bytes(self.image)
        plausible = MIN_IMAGE_SIZE <= len(img) <= MAX_IMAGE_SIZE
        if plausible and (self.expected_image is None or img == self.expected_image):
            self.mode = "firmware"
        else:
            self.mode = "crashed"  # a wrong image runs nothing: the device stays silent
        self._cmd.clear()

    # ---- firmware ------------------------------------------------------------------------
    def _firmware_rx(self, data: bytes) -> None:
        if not _near(self.baud, NORMAL_BAUD):
            return  # at the wrong rate the UART sees garbage
        reader = self._cmd
        if not len(reader) and is_packet(data, 0x0F):  # the usual case: one whole packet
            self._command(data)
            return
        reader.feed(data)
        p = reader.pop()
        while p is not None:
            self._command(p)
            p = reader.pop()

    def _command(self, p: bytes) -> None:
        f0, f1, f2, info = _unpack3(p)
        self._n_cmd += 1
        self.commands.append(Command(self._n_cmd, (f0, f1, f2), info, self._reading.t))
        tau = self._tau
        tau[0] = f0 * FIRMWARE_SIGN  # back to model counts: the inverse of model_to_firmware
        tau[1] = f1 * FIRMWARE_SIGN
        tau[2] = f2 * FIRMWARE_SIGN
        if self.physics_clock:
            r = self._step_on_clock(tau)
        else:
            r = self._reading = self.sim.step(tau)
        if self._schedule:
            self._run_schedule()
        if info & HOMING_MODE and self._homed_axes < 3:
            self._homing_elapsed += self.dt
            axes = min(3, int(3 * self._homing_elapsed / max(self.homing_time, 1e-9) + 1e-9))
            if axes > self._homed_axes:
                self._homed_axes = axes
                if axes == 3:
                    self._offset = (0, 0, 0)
                    self._update_hand()
        if self._held:  # virtual time: the late replies arrive before this command's reply
            for late in self._held:
                self._out += late
            self._held.clear()
        if self.stalled or self.unplugged:
            return
        if self._drop:
            self._drop -= 1
            self.dropped += 1
            return
        if self.drop_rate and self._rng.random() < self.drop_rate:
            self.dropped += 1
            return
        k = r.ticks
        o = self._offset
        e0, e1, e2 = int(k[0]) - o[0], int(k[1]) - o[1], int(k[2]) - o[2]
        if not (-32768 <= e0 <= 32767 and -32768 <= e1 <= 32767 and -32768 <= e2 <= 32767):
            e0, e1, e2 = (max(-32768, min(32767, v)) for v in (e0, e1, e2))  # the counter saturates
        buttons = int(self._buttons(r.t)) & 0x0F if self._buttons is not None else 0
        report = self.homing_model == "latched" or info & HOMING_MODE
        flags = ((1 << self._homed_axes) - 1) << 4 if report else 0
        out = encode_status((e0, e1, e2), buttons | flags)
        if self._corrupt:
            out = self._corrupted(out, self._corrupt.pop(0))
        delay = self.reply_latency if self.realtime else 0.0
        if self._late:
            self.late_sent += 1
            d = self._late.pop(0)
            if not self.realtime:
                self._held.append(out)
                return
            delay += d
        q = self._inflight
        if delay > 0 or q:  # bytes on a wire keep their order: nothing overtakes a late reply
            due = self.clock.now_ns() + int(delay * 1e9)
            q.append((max(due, q[-1][0]) if q else due, out))
        else:
            self._out += out

    def _step_on_clock(self, tau):
        """Step the physics to the wire's clock (see ``physics_clock``): the reading after
        the last period due now."""
        now = self.clock.now_ns()
        dt_ns = self.dt * 1e9
        due = 0 if self._phys_t0 < 0 else int((now - self._phys_t0) / dt_ns + 0.5) + 1
        n = due - self._phys_steps
        if self._phys_t0 < 0 or n > MAX_CATCH_UP / self.dt:  # the first command, or after a pause
            self._phys_t0 = now
            self._phys_steps = 0
            n = 1
        if n <= 0:
            self.physics_skipped += 1
            return self._reading
        for _ in range(n):
            self._reading = self.sim.step(tau)
        self._phys_steps += n
        return self._reading

    def _corrupted(self, p: bytes, mode: str) -> bytes:
        b = bytearray(p)
        if mode == "frame":
            b[15] = 0x3F
        elif mode == "nibble":
            b[1 + int(self._rng.integers(0, 12))] = 0x30
        elif mode == "truncate":
            del b[-3:]
        else:  # junk before the packet and a broken packet
            b = bytearray(self._rng.integers(0x00, 0x3B, 5).astype(np.uint8).tobytes()) + b[:9]
        return bytes(b)


# --------------------------------------------------------------------------------------
# the device
def emulated_falcon(*, sim=None, realtime: bool = False, hand: Callable | None = None,
                    buttons: Callable[[float], int] | None = None, homed: bool = False,
                    firmware: bytes | None = None, link_options: dict | None = None,
                    seed: int | None = None, clock=None, **device_options):
    """A :class:`~.falcon.FalconDevice` over an :class:`EmulatedFalconLink`.

    The driver is the one the USB Falcon uses; only the transport differs. Without
    ``firmware`` a generated stand-in image (:func:`~.firmware.dummy_firmware`) is
    uploaded. The link is ``device.link`` (faults, the commands received). ``clock``
    (default the system clock) is shared by the link and the driver.
    ``device_options`` go to :class:`~.falcon.FalconDevice` (``reply_timeout``,
    ``retries``, ``homing``, ``notify`` ...).
    """
    from .falcon import FalconDevice

    image = dummy_firmware() if firmware is None else bytes(firmware)
    link = EmulatedFalconLink(sim, realtime=realtime, hand=hand, buttons=buttons, homed=homed, seed=seed,
                              clock=clock, **(link_options or {}))
    device_options.setdefault("name", link.name)
    return FalconDevice(link, firmware=image, realtime=realtime, truth=link.truth, clock=clock,
                        **device_options)


class _Path:
    """``path(t) -> (3,)`` with ``velocity(t)`` when the source has one (for set_hand)."""

    def __init__(self, position: Callable, velocity: Callable | None = None) -> None:
        self._position = position
        if velocity is not None:
            self.velocity = velocity

    def __call__(self, t: float) -> np.ndarray:
        return self._position(t)


def scripted_session(*, start=PAPER_REACH[0], end=PAPER_REACH[1], duration: float = 6.0,
                     press_at: float = 0.5, lead: float = 0.5, tail: float = 0.5, button: int = 0x1,
                     hold: float = 0.1, path: Callable | None = None, seed: int | None = None):
    """A scripted helper for an emulated recording: ``(hand, buttons, t_stop)``.

    The hand rests at ``start``; at ``press_at`` (simulated time since power-up, after
    firmware upload and homing) it presses ``button`` for ``hold`` seconds, starts the
    reach ``lead`` seconds later (the scripted demonstrator's minimum-jerk reach with
    tremor, :class:`falconlfd.demonstrator.MinimumJerkReach`, or ``path`` if given, then
    shifted to begin at that time), and presses the button again ``tail`` seconds after
    the reach ends (at ``t_stop``).
    """
    t0 = press_at + lead
    if path is None:
        from ..demonstrator import MinimumJerkReach

        reach = MinimumJerkReach(start, end, duration, t_start=t0, seed=seed)
        hand = _Path(reach.position, reach.velocity)
    else:
        hand = _Path(lambda t: path(t - t0))
    t_stop = t0 + duration + tail

    def buttons(t: float) -> int:
        return button if (press_at <= t < press_at + hold) or (t_stop <= t < t_stop + hold) else 0

    return hand, buttons, t_stop


def hand_from_file(path) -> tuple[Callable, float]:
    """A hand that follows the positions stored in a file: ``(hand(t), duration)``.

    The file is a trajectory (its positions) or a demonstration (its forward-kinematics
    positions, linearly interpolated). ``hand(t)`` is the position ``t`` seconds after the
    first sample, holding the end points outside the recording.
    """
    from ..storage import file_kind, load_demonstration, load_trajectory

    if file_kind(path) == "trajectory":
        traj = load_trajectory(path)
        t0 = float(traj.t[0])

        def hand(t: float) -> np.ndarray:
            return traj.reference(t0 + t)[0]

        return hand, float(traj.duration)
    demo = load_demonstration(path)
    ts = np.asarray(demo.t, dtype=float) - float(demo.t[0])
    xs = np.asarray(demo.x, dtype=float)

    def hand(t: float) -> np.ndarray:
        return np.array([np.interp(t, ts, xs[:, j]) for j in range(3)])

    return hand, float(ts[-1])
