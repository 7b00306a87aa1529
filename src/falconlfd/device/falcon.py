r"""The Falcon driver: a :class:`~falconlfd.plant.Plant` over any :class:`~.transport.Transport`.

One :meth:`FalconDevice.step` is one exchange: the command packet out (the model torque
converted by :func:`falconlfd.units.model_to_firmware`, the one place of the sign, scale and
clamp), then the status packet in (encoder counts, grip buttons, homed flags). Over
:class:`~.ftdi.PyFtdiTransport` it drives a real Falcon; over
:class:`~.emulated.EmulatedFalconLink` the very same code drives the emulated one.

Failure handling, each ending in zero torque (as far as the device can still be reached)
and a clear :class:`~falconlfd.plant.PlantError`:

* a malformed status packet is dropped (counted in :attr:`FalconDevice.stats`); a cycle
  without a valid reply within ``reply_timeout`` re-sends the command up to ``retries``
  times, then raises :class:`~.errors.LinkStalledError`. The defaults are one timing
  budget with the safety layer's watchdog (docs/hardware.md): ``(retries + 1) *
  reply_timeout`` = 4.5 ms < 5 ms, so one lost or corrupted packet costs one re-send, never
  the run;
* the device answers every command with one packet, so the driver counts the replies it
  is owed: when a late reply turns up (after its re-send went out), the exchange reads the
  packets waiting and keeps the newest, as libnifalcon does; the older ones are counted
  as stale and the exchange as one that lagged (:class:`LinkStats`), so the readings never
  stay one exchange behind;
* a transport failure raises :class:`~.errors.DeviceDisconnectedError` (unplug) or
  :class:`~.errors.TransportError`; any failure inside an exchange but an unplug first
  tries to send the zero-torque packet (the exception's notes say whether it went out);
* a command that is not three finite numbers is refused (``ValueError`` from
  :func:`~falconlfd.units.model_to_firmware`) and zero torque is sent instead, so the
  motors never keep the previous command;
* one exchange is bounded in time and in bytes whatever arrives: each attempt ends after
  ``reply_timeout`` (on the injected ``clock``) or after reading the bytes of the packets
  owed plus ``junk_packets`` packets' worth of junk, whichever comes first, so a link
  that streams garbage ends the attempt after a fixed number of reads, never a busy spin;
* no firmware answering and no image supplied raises :class:`~.errors.FirmwareImageError`
  that says how to supply one; a loader that does not answer raises
  :class:`~.errors.HandshakeError`.

Homing (FALCON.md section 9): encoder counts are meaningful only once all three axes
report homed. :meth:`FalconDevice.home` sets the homing-mode bit and guides the user (pull
the grip fully out, then push it in) through a callback, with the LEDs showing the state:
red while no axis is homed, blue while some are, green when all are.

The homing-mode bit (``homing_bit``): libnifalcon's firmware notes say the bit must be set
in every packet for the Falcon to stay homed, and that the homed flags are reported only
while it is set; libnifalcon's tools therefore set it in every packet, and so does this
driver by default (``homing_bit="always"``). Captured packets of Novint's own driver set
it only while homing; ``homing_bit="while_homing"`` does that, and since such a firmware
may then stop reporting the flags, the driver keeps its own record that homing finished
(a reading is homed when the flags say so or homing finished in this session). The
emulated Falcon models both firmware behaviours (``homing_model``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from ..clock import as_clock
from ..plant import PlantBase, Reading
from ..units import model_to_firmware
from .errors import (
    DeviceDisconnectedError,
    FirmwareImageError,
    FirmwareUploadError,
    HandshakeError,
    HomingError,
    LinkStalledError,
    TransportError,
)
from .firmware import load_firmware, set_normal_mode, upload_firmware
from .protocol import (
    BUTTONS_MASK,
    HOMED_ALL,
    HOMING_MODE,
    LED_BLUE,
    LED_GREEN,
    LED_MASK,
    LED_RED,
    PACKET_SIZE,
    PacketReader,
    _unpack3,
    encode_command,
    is_packet,
)
from .transport import Transport

__all__ = ["FalconDevice", "LinkStats", "HOMING_INSTRUCTIONS", "REPLY_TIMEOUT", "RETRIES",
           "FIRMWARE_ANSWER_WAIT", "HOMING_BIT_POLICIES"]

#: Default wait for one reply (s): a Falcon answers within about 1 ms (USB frame and the
#: 1 ms latency timer); see the timing budget in docs/hardware.md.
REPLY_TIMEOUT = 0.0015
#: Default re-sends of a command whose reply is missing.
RETRIES = 2
#: How long the firmware may take to answer after an upload (s); libnifalcon's
#: ``isFirmwareLoaded`` polls about 1,000 times (about 1 s).
FIRMWARE_ANSWER_WAIT = 1.0
#: ``homing_bit`` policies: set in every packet (libnifalcon), or only while homing (Novint).
HOMING_BIT_POLICIES = ("always", "while_homing")

#: What the user is told to do while homing.
HOMING_INSTRUCTIONS = ("Homing: pull the grip fully out towards you, then push it all the way in "
                       "(the LEDs turn green when all three axes are homed)")


@dataclass
class LinkStats:
    """Counters of one device session.

    Attributes
    ----------
    exchanges : int
        Command packets sent.
    replies : int
        Valid status packets received.
    malformed : int
        Malformed candidates dropped.
    missed : int
        Attempts whose reply did not arrive within the reply timeout (each one re-sent:
        the number of retries).
    stale : int
        Older valid packets discarded to keep the newest (late replies).
    lagged : int
        Exchanges that found older replies waiting (the link ran behind, and caught up).
    lost : int
        Replies owed by the device that never came (dropped on the wire) once a newer
        reply had arrived.
    junk : int
        Bytes discarded outside any packet.
    """

    exchanges: int = 0
    replies: int = 0
    malformed: int = 0
    missed: int = 0
    stale: int = 0
    lagged: int = 0
    lost: int = 0
    junk: int = 0


class FalconDevice(PlantBase):
    """A Novint Falcon over a transport; implements :class:`~falconlfd.plant.Plant`.

    Parameters
    ----------
    link : Transport
        The byte link (real or emulated). The device owns it and closes it.
    firmware : bytes, path or None
        The firmware image, or a path to it (:func:`~.firmware.load_firmware`); uploaded
        only when no firmware answers. None: use the configured location if one is needed.
    realtime : bool
        Report readings in wall-clock time (a real device). False (the emulated device in
        virtual time) counts ``dt`` per step.
    reply_timeout : float
        How long one attempt of an exchange waits for the status packet (s); default
        :data:`REPLY_TIMEOUT`.
    retries : int
        Re-sends of a command whose reply is missing before the link counts as stalled;
        default :data:`RETRIES`. Keep ``(retries + 1) * reply_timeout`` below the safety
        layer's watchdog, or no re-send can save a cycle (the loop checks this).
    junk_packets : int
        Byte bound of one attempt beyond the packets owed, in packets (16 bytes each).
    firmware_wait : float
        How long the firmware may take to answer after an upload (s).
    upload_attempts : int
        Whole firmware loads tried (closing and reopening the link between them when it
        can, as libnifalcon's tools do) before giving up.
    homing_bit : {"always", "while_homing"}
        Set the homing-mode bit in every packet (libnifalcon, the default) or only while
        homing (Novint's driver); see the module notes.
    clock : Clock or callable, optional
        Where the reply deadlines and the reading times come from (default the system
        clock, :mod:`falconlfd.clock`); tests pass a :class:`~falconlfd.clock.FakeClock`.
    homing : {"guide", "require", "skip"}
        At the first :meth:`reset`: home with the user's help if needed (``"guide"``), fail
        if not homed (``"require"``), or return un-homed readings (``"skip"``; the loop then
        refuses to run).
    homing_timeout : float
        Seconds the user has for homing.
    notify : callable, optional
        ``notify(message)`` for instructions and progress (homing, upload); default silent.
    truth : callable, optional
        Returns ground truth for :attr:`Reading.truth` (the emulated device's simulator;
        a side channel for logs, never sent over the link).
    dt : float
        Control period (s).
    """

    #: A device's physics does not restart with :meth:`reset`, so a run cannot be repeated
    #: for a seed (read by :func:`~falconlfd.plant.check_plant`).
    reproducible = False

    def __init__(self, link: Transport, *, firmware=None, realtime: bool = True,
                 reply_timeout: float = REPLY_TIMEOUT, retries: int = RETRIES, homing: str = "guide",
                 homing_timeout: float = 60.0, notify: Callable[[str], None] | None = None,
                 truth: Callable[[], dict] | None = None, dt: float = 0.001, name: str | None = None,
                 junk_packets: int = 2, firmware_wait: float = FIRMWARE_ANSWER_WAIT,
                 upload_attempts: int = 10,
                 homing_bit: str = "always", clock=None) -> None:
        if homing not in ("guide", "require", "skip"):
            raise ValueError(f"homing must be 'guide', 'require' or 'skip', got {homing!r}")
        if homing_bit not in HOMING_BIT_POLICIES:
            raise ValueError(f"homing_bit must be one of {HOMING_BIT_POLICIES}, got {homing_bit!r}")
        if not (math.isfinite(reply_timeout) and reply_timeout > 0):
            raise ValueError(f"reply_timeout must be a positive time in s, got {reply_timeout!r}")
        if int(retries) < 0 or int(junk_packets) < 0:
            raise ValueError(f"retries and junk_packets must be >= 0, got {retries!r}, {junk_packets!r}")
        self.link = link
        self.clock = as_clock(clock)
        self.dt = float(dt)
        self.realtime = bool(realtime)
        self.name = name or link.name
        self.reply_timeout = float(reply_timeout)
        self.retries = int(retries)
        self.junk_packets = int(junk_packets)
        self.firmware_wait = float(firmware_wait)
        self.upload_attempts = max(1, int(upload_attempts))
        self.homing_bit = homing_bit
        self.homing = homing
        self.homing_timeout = float(homing_timeout)
        self._firmware = firmware
        self._notify = notify or (lambda message: None)
        self._truth = truth
        self._reader = PacketReader()
        self.stats = LinkStats()
        self._opened = False
        self._closed = False
        self._homing_bit = HOMING_MODE if homing_bit == "always" else 0
        self._homed_here = False  # homing finished in this session (the "while_homing" record)
        self._owed = 0  # replies the device owes (commands sent and not yet answered)
        self._n = 0
        self._t0 = self.clock.now()
        self._zero_packet = encode_command((0, 0, 0), self._homing_bit)
        self.last_command: tuple[int, int, int] = (0, 0, 0)

    # ---- the protocol --------------------------------------------------------------------
    def reset(self, *, seed: int | None = None) -> Reading:
        """Connect (upload the firmware and home if needed), zero torque, clock at 0.

        ``seed`` is accepted for the protocol and ignored: a device's physics does not
        restart (an emulated link takes its seed at construction)."""
        if self._closed:
            raise TransportError(f"{self.name}: the device was closed")
        if not self._opened:
            self._open()
        self._n = 0
        r = self._exchange((0, 0, 0), LED_GREEN)
        self._t0 = self.clock.now()
        return Reading(0.0, r.ticks, r.buttons, r.homed, truth=r.truth)

    def step(self, tau, leds: int = 0) -> Reading:
        """Send ``tau`` (3 model counts) with ``leds``; return the reading that comes back."""
        try:
            forces = model_to_firmware(tau)
        except Exception as exc:  # NaN, inf, not three numbers: the previous command must not stay
            self._zero_after_failure(exc)
            raise
        self._n += 1
        return self._exchange(forces, leds & LED_MASK)

    def write_zero(self, leds: int = 0) -> None:
        """Command zero torque now (one exchange; the reply keeps the stream in step).

        A no-op before the device was opened: nothing was ever commanded."""
        if not self._opened or self._closed:
            return
        self._exchange((0, 0, 0), leds & LED_MASK)

    def close(self) -> None:
        """Zero torque (best effort), LEDs off, release the link. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._opened:
                self._write_raw(self._zero_packet)
        except TransportError:
            pass  # the device is gone; nothing more can be written
        finally:
            self.link.close()

    # ---- connection ----------------------------------------------------------------------
    def _open(self) -> None:
        set_normal_mode(self.link)
        if not self._probe():
            image = self._firmware
            if image is None or not isinstance(image, bytes | bytearray):
                try:
                    image = load_firmware(image)
                except FirmwareImageError as exc:
                    raise FirmwareImageError(f"{self.name} runs no firmware yet and needs it uploaded: "
                                             f"{exc}") from None
            self._upload(bytes(image))
        self._opened = True
        r = self._exchange((0, 0, 0), 0)
        if not r.homed:
            if self.homing == "guide":
                self.home()
            elif self.homing == "require":
                raise HomingError(f"{self.name} is not homed; {HOMING_INSTRUCTIONS}")

    def _upload(self, image: bytes) -> None:
        """Load the firmware; a load whose firmware never answers is repeated (closing and
        reopening the link between loads when the link can), up to ``upload_attempts``."""
        for attempt in range(1, self.upload_attempts + 1):
            self._notify(f"{self.name}: uploading firmware ({len(image)} bytes"
                         + (f", attempt {attempt} of {self.upload_attempts})" if attempt > 1 else ")"))
            try:
                upload_firmware(self.link, image, attempts=1)
            except (HandshakeError, FirmwareUploadError) as exc:
                if attempt == self.upload_attempts:
                    exc.add_note(f"gave up after {attempt} whole firmware loads")
                    raise
                self._reopen()
                continue
            if self._probe(self.firmware_wait):
                return
            if attempt < self.upload_attempts:
                self._reopen()
        raise HandshakeError(f"{self.name}: firmware uploaded {self.upload_attempts} times, but the device "
                             f"does not answer in normal mode (waited {self.firmware_wait:.1f} s each time); "
                             "power-cycle it and try again")

    def _reopen(self) -> None:
        reopen = getattr(self.link, "reopen", None)
        if reopen is not None:
            reopen()

    def _probe(self, wait: float | None = None, tries: int = 5) -> bool:
        """Whether firmware answers a zero-torque packet, within ``wait`` seconds (at least
        ``tries`` packets; at most one per ``reply_timeout`` of the wait)."""
        self._reader.clear()
        self._owed = 0
        n = tries if wait is None else max(tries, int(math.ceil(wait / self.reply_timeout)))
        t_end = None if wait is None else self.clock.now() + wait
        for i in range(n):
            self._write_raw(self._zero_packet)
            self._owed += 1
            p, _ = self._collect(self.reply_timeout)
            if p is not None:
                self._owed = 0
                return True
            if t_end is not None and i + 1 >= tries and self.clock.now() >= t_end:
                break
        self._owed = 0
        return False

    def home(self, timeout: float | None = None) -> None:
        """Guide the user through homing until all three axes report homed.

        Raises
        ------
        HomingError
            If the axes are not all homed within ``timeout`` (default ``homing_timeout``).
        """
        limit = self.homing_timeout if timeout is None else float(timeout)
        self._notify(HOMING_INSTRUCTIONS)
        self._homing_bit = HOMING_MODE
        clock = self.clock
        t_end = clock.now() + limit
        shown = -1
        n = 0
        try:
            while True:
                r = self._exchange((0, 0, 0), self._led_for(shown), raw_info=True)
                flags = r[1]
                count = bin(flags).count("1")
                if count != shown:
                    shown = count
                    if count < 3:
                        self._notify(f"{self.name}: {count} of 3 axes homed")
                if count == 3:
                    break
                n += 1
                late = clock.now() > t_end if self.realtime else n * self.dt > limit
                if late:
                    raise HomingError(f"{self.name}: homing did not finish within {limit:.0f} s "
                                      f"({count} of 3 axes homed); {HOMING_INSTRUCTIONS}")
                if self.realtime:
                    clock.sleep(self.dt)
            self._homed_here = True
        finally:
            self._homing_bit = HOMING_MODE if self.homing_bit == "always" else 0
        self._exchange((0, 0, 0), LED_GREEN)
        self._notify(f"{self.name}: homed")

    @staticmethod
    def _led_for(count: int) -> int:
        return LED_RED if count <= 0 else (LED_BLUE if count < 3 else LED_GREEN)

    # ---- the exchange --------------------------------------------------------------------
    def _write_raw(self, packet: bytes) -> None:
        try:
            self.link.write(packet)
        except DeviceDisconnectedError:
            raise
        except TransportError:
            raise
        except OSError as exc:
            raise TransportError(f"{self.name}: write failed ({exc})") from exc

    def _collect(self, timeout: float, need: int = 1) -> tuple[bytes | None, int]:
        """Read until ``need`` valid packets came, within ``timeout`` (s); keep the newest.

        Returns ``(newest packet or None, valid packets read)``. Bounded in time (the
        deadline on ``self.clock``) and in bytes (``need`` packets plus ``junk_packets``
        packets' worth): a link that streams garbage, or floods packets, ends the attempt
        after a fixed number of reads. An empty read ends it too: a transport returns
        nothing only after waiting its timeout. Every packet read, valid or malformed, is
        one reply fewer owed (``self._owed``)."""
        reader = self._reader
        link = self.link
        if not len(reader) and need == 1:  # the usual case: one whole packet in one read
            chunk = link.read(PACKET_SIZE, timeout)
            if len(chunk) == PACKET_SIZE and is_packet(chunk):
                self._owed = max(0, self._owed - 1)
                return chunk, 1
            if not chunk:
                return None, 0
            reader.feed(chunk)
            budget = (need + self.junk_packets) * PACKET_SIZE - len(chunk)
        else:
            budget = (need + self.junk_packets) * PACKET_SIZE
        clock = self.clock
        deadline = clock.now() + timeout
        newest = None
        got = 0
        bad = reader.malformed
        owed = self._owed
        while True:
            p = reader.pop()
            while p is not None:
                newest = p
                got += 1
                p = reader.pop()
            if got >= need or budget <= 0:
                break
            if got + reader.malformed - bad >= owed:  # every reply owed came, some broken:
                break  # nothing more will come; re-send now rather than wait out the timeout
            remaining = deadline - clock.now()
            if remaining <= 0:
                break
            want = min((need - got) * PACKET_SIZE - len(reader), budget)
            chunk = link.read(want if want > 0 else PACKET_SIZE, remaining)
            if not chunk:
                break
            budget -= len(chunk)
            reader.feed(chunk)
        self._owed = max(0, self._owed - got - (reader.malformed - bad))
        stats = self.stats
        stats.malformed = reader.malformed
        stats.junk = reader.junk
        return newest, got

    def _drain(self) -> tuple[bytes | None, int]:
        """Valid packets the host holds already (:meth:`Transport.pending`, no USB transfer):
        ``(newest or None, count)``. Bounded by the bytes pending when called."""
        pending = getattr(self.link, "pending", None)
        n = pending() if pending is not None else 0
        if n < PACKET_SIZE and len(self._reader) + n < PACKET_SIZE:
            return None, 0
        reader = self._reader
        if n:
            reader.feed(self.link.read(n, 0.0))
        newest = None
        got = 0
        p = reader.pop()
        while p is not None:
            newest = p
            got += 1
            p = reader.pop()
        if got:
            self._owed = max(0, self._owed - got)
        self.stats.malformed = reader.malformed
        self.stats.junk = reader.junk
        return newest, got

    def _exchange(self, forces: tuple[int, int, int], leds: int, raw_info: bool = False):
        packet = encode_command(forces, leds | self._homing_bit)
        stats = self.stats
        try:
            old, n_old = self._drain()  # before the write, any packet waiting is a late reply
            if old is not None:
                stats.stale += n_old
                stats.lagged += 1
            # the device answers every command once, in order: the replies still owed from
            # earlier cycles (their re-sends) come before this one's, so wait for all of them
            need = self._owed + 1
            sent = 0
            got = 0
            p = None
            while True:
                self._write_raw(packet)
                sent += 1
                stats.exchanges += 1
                self._owed += 1
                newest, n_got = self._collect(self.reply_timeout, max(1, need - got))
                got += n_got
                if newest is not None:
                    p = newest
                if got >= need or (p is not None and sent == 1):
                    break
                if p is not None:  # a re-send answered, older replies still owed: take it
                    break
                stats.missed += 1
                if sent > self.retries:
                    self._owed = 0
                    self._stalled()
            # this command's own reply, sampled when it was sent: one send, every owed reply in
            fresh = sent == 1 and got >= need
            newer, extra = self._drain()  # packets already on the host behind this one
            if newer is not None:
                p = newer
                got += extra
                fresh = False  # more replies than commands: which sample it is, is not known
            if got > 1:  # older replies were waiting: keep the newest, the link caught up
                stats.stale += got - 1
                stats.lagged += 1
            if sent == 1 and self._owed > 0:
                # the first attempt waited its whole timeout for replies owed from an earlier
                # cycle (its re-sends) and took the newest there: the others were lost
                stats.lost += self._owed
                self._owed = 0
            # after a re-send of this cycle its reply may still come: the next exchange
            # waits for it and keeps the newest
        except DeviceDisconnectedError as exc:
            raise DeviceDisconnectedError(
                f"{self.name} is disconnected (unplugged, powered off or reset): {exc}; zero torque "
                "could not be sent: if the motors still push, switch off the Falcon's power supply"
            ) from exc
        except LinkStalledError:
            raise  # _stalled() has sent zero torque already
        except Exception as exc:  # a USB error (or a bug) after the command went out: zero it
            self._zero_after_failure(exc)
            raise
        self.last_command = forces
        stats.replies += 1
        e0, e1, e2, info = _unpack3(p)
        if raw_info:
            return (e0, e1, e2), (info & HOMED_ALL) >> 4
        t = self.clock.now() - self._t0 if self.realtime else self._n * self.dt
        truth = self._truth() if self._truth is not None else None
        homed = (info & HOMED_ALL) == HOMED_ALL or (self._homed_here and self.homing_bit == "while_homing")
        return Reading(t, (e0, e1, e2), info & BUTTONS_MASK, homed, truth=truth, fresh=fresh)

    def _zero_after_failure(self, exc: BaseException) -> None:
        """Best effort: send the zero-torque packet after ``exc``; say in its notes whether it went."""
        if not self._opened or self._closed:
            return
        try:
            self._write_raw(self._zero_packet)
            exc.add_note(f"{self.name}: zero torque was sent after this failure")
        except Exception as zero_exc:
            exc.add_note(f"{self.name}: zero torque could not be sent after this failure ({zero_exc}): "
                         "if the motors still push, switch off the Falcon's power supply")

    def _stalled(self):
        try:
            self._write_raw(self._zero_packet)
            zero = "zero torque was sent"
        except TransportError as exc:
            zero = f"zero torque could not be sent ({exc})"
        raise LinkStalledError(
            f"{self.name}: no valid reply for {self.retries + 1} packets in a row "
            f"({self.reply_timeout * 1e3:g} ms each; {self.stats.malformed} malformed so far): the link "
            f"stalled; {zero}. Check the USB cable and the power supply")
