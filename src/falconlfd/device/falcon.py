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
  times, then raises :class:`~.errors.LinkStalledError`;
* a transport failure raises :class:`~.errors.DeviceDisconnectedError` (unplug) or
  :class:`~.errors.TransportError`; any failure inside an exchange but an unplug first
  tries to send the zero-torque packet (the exception's notes say whether it went out);
* a command that is not three finite numbers is refused (``ValueError`` from
  :func:`~falconlfd.units.model_to_firmware`) and zero torque is sent instead, so the
  motors never keep the previous command;
* one exchange takes a bounded time whatever arrives: ``reply_timeout`` per attempt even
  when the link streams bytes that never form a packet;
* no firmware answering and no image supplied raises :class:`~.errors.FirmwareImageError`
  that says how to supply one; a loader that does not answer raises
  :class:`~.errors.HandshakeError`.

Homing (FALCON.md section 9): encoder counts are meaningful only once all three axes
report homed. :meth:`FalconDevice.home` sets the homing-mode bit and guides the user (pull
the grip fully out, then push it in) through a callback, with the LEDs showing the state:
red while no axis is homed, blue while some are, green when all are.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from ..plant import PlantBase, Reading
from ..units import model_to_firmware
from .errors import (
    DeviceDisconnectedError,
    FirmwareImageError,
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

__all__ = ["FalconDevice", "LinkStats", "HOMING_INSTRUCTIONS"]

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
        Cycles whose reply did not arrive within the reply timeout (each re-sent).
    stale : int
        Extra valid packets discarded to read the newest one after a re-send.
    """

    exchanges: int = 0
    replies: int = 0
    malformed: int = 0
    missed: int = 0
    stale: int = 0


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
        How long one exchange waits for the status packet (s).
    retries : int
        Re-sends of a command whose reply is missing before the link counts as stalled.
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
                 reply_timeout: float = 0.01, retries: int = 2, homing: str = "guide",
                 homing_timeout: float = 60.0, notify: Callable[[str], None] | None = None,
                 truth: Callable[[], dict] | None = None, dt: float = 0.001, name: str | None = None) -> None:
        if homing not in ("guide", "require", "skip"):
            raise ValueError(f"homing must be 'guide', 'require' or 'skip', got {homing!r}")
        self.link = link
        self.dt = float(dt)
        self.realtime = bool(realtime)
        self.name = name or link.name
        self.reply_timeout = float(reply_timeout)
        self.retries = int(retries)
        self.homing = homing
        self.homing_timeout = float(homing_timeout)
        self._firmware = firmware
        self._notify = notify or (lambda message: None)
        self._truth = truth
        self._reader = PacketReader()
        self.stats = LinkStats()
        self._opened = False
        self._closed = False
        self._homing_bit = 0
        self._n = 0
        self._t0 = time.perf_counter()
        self._zero_packet = encode_command((0, 0, 0), 0)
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
        self._homing_bit = 0
        self._n = 0
        r = self._exchange((0, 0, 0), LED_GREEN)
        self._t0 = time.perf_counter()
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
            self._notify(f"{self.name}: uploading firmware ({len(image)} bytes)")
            upload_firmware(self.link, bytes(image))
            if not self._probe():
                raise HandshakeError(f"{self.name}: firmware uploaded, but the device does not answer "
                                     "in normal mode; power-cycle it and try again")
        self._opened = True
        r = self._exchange((0, 0, 0), 0)
        if not r.homed:
            if self.homing == "guide":
                self.home()
            elif self.homing == "require":
                raise HomingError(f"{self.name} is not homed; {HOMING_INSTRUCTIONS}")

    def _probe(self, tries: int = 5) -> bool:
        """Whether firmware answers a zero-torque packet."""
        self._reader.clear()
        for _ in range(tries):
            self._write_raw(self._zero_packet)
            if self._read_packet(self.reply_timeout) is not None:
                return True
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
        t_end = time.perf_counter() + limit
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
                late = time.perf_counter() > t_end if self.realtime else n * self.dt > limit
                if late:
                    raise HomingError(f"{self.name}: homing did not finish within {limit:.0f} s "
                                      f"({count} of 3 axes homed); {HOMING_INSTRUCTIONS}")
                if self.realtime:
                    time.sleep(self.dt)
        finally:
            self._homing_bit = 0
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

    def _read_packet(self, timeout: float) -> bytes | None:
        """The next valid packet within ``timeout`` (s), or None; at least one read is made.

        The deadline holds whatever arrives: a link that streams garbage (or packets that
        never complete) ends the wait like a silent one, so an exchange never hangs with
        the last torque applied."""
        reader = self._reader
        deadline = time.perf_counter() + timeout
        tried = False
        if not len(reader):  # the usual case: one whole packet in one read
            chunk = self.link.read(PACKET_SIZE, timeout)
            if len(chunk) == PACKET_SIZE and is_packet(chunk):
                return chunk
            reader.feed(chunk)
            tried = True
        p = reader.pop()
        while p is None:
            remaining = deadline - time.perf_counter()
            if remaining <= 0 and tried:
                break
            chunk = self.link.read(PACKET_SIZE - len(reader) if len(reader) < PACKET_SIZE else PACKET_SIZE,
                                   max(remaining, 0.0))
            tried = True
            if chunk:
                reader.feed(chunk)
                p = reader.pop()
        self.stats.malformed = reader.malformed
        return p

    def _exchange(self, forces: tuple[int, int, int], leds: int, raw_info: bool = False):
        packet = encode_command(forces, leds | self._homing_bit)
        try:
            sent = 0
            while True:
                self._write_raw(packet)
                sent += 1
                self.stats.exchanges += 1
                p = self._read_packet(self.reply_timeout)
                if p is not None:
                    break
                self.stats.missed += 1
                if sent > self.retries:
                    self._stalled()
            # after a re-send a late reply may follow: keep the newest packet (at most one
            # per extra command sent, so a link that floods packets cannot hold the cycle)
            for _ in range(sent - 1):
                newer = self._read_packet(0.0)
                if newer is None:
                    break
                self.stats.stale += 1
                p = newer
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
        self.stats.replies += 1
        e0, e1, e2, info = _unpack3(p)
        if raw_info:
            return (e0, e1, e2), (info & HOMED_ALL) >> 4
        t = time.perf_counter() - self._t0 if self.realtime else self._n * self.dt
        truth = self._truth() if self._truth is not None else None
        return Reading(t, (e0, e1, e2), info & BUTTONS_MASK, (info & HOMED_ALL) == HOMED_ALL, truth=truth)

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
            f"({self.reply_timeout * 1e3:.0f} ms each; {self.stats.malformed} malformed so far): the link "
            f"stalled; {zero}. Check the USB cable and the power supply")
