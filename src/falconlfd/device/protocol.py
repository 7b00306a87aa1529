r"""The Falcon's wire protocol (FALCON.md section 9), as pure functions on bytes.

Normal-mode packets are 16 bytes both ways::

    byte  0      '<'
    bytes 1-4    value 0, four nibbles, least significant first, each nibble + 0x41
    bytes 5-8    value 1
    bytes 9-12   value 2
    byte  13     info + 0x41
    byte  14     'A'
    byte  15     '>'

Host to device the values are the three motor commands (signed 16-bit, two's complement)
and ``info`` is the LED bits (:data:`LED_GREEN`, :data:`LED_BLUE`, :data:`LED_RED`) or'ed with
:data:`HOMING_MODE`. Device to host they are the three encoder counts (signed 16-bit) and
``info`` carries the grip buttons in its low nibble and the homed flags of axes 1-3 in
bits 4-6 (libnifalcon's ``FalconFirmwareNovintSDK``).

A packet is accepted only when it is framed by ``'<'`` ... ``'>'``, its twelve value bytes
are nibble characters (``'A'``..``'P'``) and its info byte is in range; anything else is
malformed and dropped, never decoded (:class:`PacketReader`). Byte 14 of a device packet
is not checked: libnifalcon ignores it, and no source pins its value. Since neither frame
character can occur inside a well-formed packet, the reader resynchronises on the next
``'<'`` after garbage.

The motor commands reach :func:`encode_command` as firmware integers; the model's torque
counts become those integers only in :func:`falconlfd.units.model_to_firmware`, which also
clamps them (a 16-bit wrap-around would reverse the force).
"""

from __future__ import annotations

from ..plant import LED_BLUE, LED_GREEN, LED_MASK, LED_RED

__all__ = [
    "VENDOR_ID",
    "PRODUCT_ID",
    "DESCRIPTION",
    "PACKET_SIZE",
    "LED_GREEN",
    "LED_BLUE",
    "LED_RED",
    "LED_MASK",
    "HOMING_MODE",
    "BUTTONS_MASK",
    "HOMED_ALL",
    "LOADER_PROBE",
    "LOADER_REPLY",
    "LOADER_START",
    "LOADER_BAUD",
    "UPLOAD_BAUD",
    "NORMAL_BAUD",
    "LOADER_LATENCY_MS",
    "NORMAL_LATENCY_MS",
    "UPLOAD_CHUNK",
    "encode_command",
    "decode_status",
    "encode_status",
    "decode_command",
    "is_packet",
    "PacketReader",
]

#: USB identity of the Falcon's FTDI FT232R.
VENDOR_ID = 0x0403
PRODUCT_ID = 0xCB48
DESCRIPTION = "FALCON HAPTIC"

PACKET_SIZE = 16
_START, _END, _OFF = 0x3C, 0x3E, 0x41

# LED bits of the info byte (host to device): the plant protocol's (falconlfd.plant).
#: Homing-mode bit of the info byte (host to device).
HOMING_MODE = 0x01
#: Grip buttons: low nibble of the device's info value.
BUTTONS_MASK = 0x0F
#: All three homed flags (bits 4-6 of the device's info value).
HOMED_ALL = 0x70

#: Firmware loader handshake (libnifalcon ``setFirmwareMode``).
LOADER_PROBE = b"\x0a\x43\x0d"
LOADER_REPLY = b"\x0a\x44\x2c\x0d"
LOADER_START = b"A"
#: Serial settings of the three stages.
LOADER_BAUD = 9600
#: Requested upload rate. On the FT232R pyftdi programs divisor value 0x0015, index 1
#: (21.375), i.e. 140,351 Bd; libnifalcon's libusb code sends 0x15, index 0 (21): 142,857 Bd.
UPLOAD_BAUD = 140000
NORMAL_BAUD = 1456312
LOADER_LATENCY_MS = 16
NORMAL_LATENCY_MS = 1
#: Upload chunk: 62 bytes keep each echo within one 64-byte FTDI packet (2 status bytes).
UPLOAD_CHUNK = 62

# two nibble characters (LSN first) of every byte value
_NIB2 = tuple(bytes(((b & 0xF) + _OFF, (b >> 4) + _OFF)) for b in range(256))
# nibble characters -> their value; used with bytes.translate
_FROM_NIB = bytes.maketrans(bytes(range(_OFF, _OFF + 16)), bytes(range(16)))
_NIBBLES = bytes(range(_OFF, _OFF + 16))
_TAIL = b"A>"


def _pack3(v0: int, v1: int, v2: int, info: int) -> bytes:
    n = _NIB2
    v0 &= 0xFFFF
    v1 &= 0xFFFF
    v2 &= 0xFFFF
    return b"".join((b"<", n[v0 & 0xFF], n[v0 >> 8], n[v1 & 0xFF], n[v1 >> 8], n[v2 & 0xFF], n[v2 >> 8],
                     bytes((info + _OFF,)), _TAIL))


def encode_command(forces: tuple[int, int, int], info: int = 0) -> bytes:
    """The 16-byte host-to-device packet for three firmware motor commands.

    Parameters
    ----------
    forces : tuple of 3 int
        Firmware commands, already clamped to +-4096 by
        :func:`falconlfd.units.model_to_firmware` (checked here again: a value outside the
        signed 16-bit range is a ``ValueError``, never a wrap-around).
    info : int
        LED bits | :data:`HOMING_MODE`, in [0, 0x0F].
    """
    f0, f1, f2 = forces
    if not (-32768 <= f0 <= 32767 and -32768 <= f1 <= 32767 and -32768 <= f2 <= 32767):
        raise ValueError(f"motor commands must be signed 16-bit integers, got {forces!r}")
    if not 0 <= info <= 0x0F:
        raise ValueError(f"command info must be in [0, 0x0F] (LEDs | homing), got {info!r}")
    return _pack3(f0, f1, f2, info)


def encode_status(encoders: tuple[int, int, int], info: int = 0) -> bytes:
    """The 16-byte device-to-host packet (what the emulated Falcon sends).

    ``info``: buttons in bits 0-3, homed flags in bits 4-6.
    """
    e0, e1, e2 = encoders
    if not (-32768 <= e0 <= 32767 and -32768 <= e1 <= 32767 and -32768 <= e2 <= 32767):
        raise ValueError(f"encoder counts must be signed 16-bit integers, got {encoders!r}")
    if not 0 <= info <= 0x7F:
        raise ValueError(f"status info must be in [0, 0x7F], got {info!r}")
    return _pack3(e0, e1, e2, info)


def is_packet(p: bytes | bytearray, max_info: int = 0x7F) -> bool:
    """Whether ``p`` is one well-formed 16-byte packet (framing, nibbles, info range)."""
    return (len(p) == PACKET_SIZE and p[0] == _START and p[15] == _END
            and not p[1:13].translate(None, _NIBBLES) and 0 <= p[13] - _OFF <= max_info)


def _unpack3(p: bytes | bytearray) -> tuple[int, int, int, int]:
    q = p[1:13].translate(_FROM_NIB)
    v0 = q[0] | q[1] << 4 | q[2] << 8 | q[3] << 12
    v1 = q[4] | q[5] << 4 | q[6] << 8 | q[7] << 12
    v2 = q[8] | q[9] << 4 | q[10] << 8 | q[11] << 12
    if v0 & 0x8000:
        v0 -= 0x10000
    if v1 & 0x8000:
        v1 -= 0x10000
    if v2 & 0x8000:
        v2 -= 0x10000
    return v0, v1, v2, p[13] - _OFF


def decode_status(p: bytes | bytearray) -> tuple[int, int, int, int]:
    """``(encoder0, encoder1, encoder2, info)`` of a device packet; ``ValueError`` if malformed."""
    if not is_packet(p, 0x7F):
        raise ValueError(f"malformed Falcon packet {bytes(p)!r}")
    return _unpack3(p)


def decode_command(p: bytes | bytearray) -> tuple[int, int, int, int]:
    """``(force0, force1, force2, info)`` of a host packet; ``ValueError`` if malformed."""
    if not is_packet(p, 0x0F):
        raise ValueError(f"malformed Falcon command packet {bytes(p)!r}")
    return _unpack3(p)


class PacketReader:
    """Reassembles packets from a byte stream, dropping malformed ones.

    Bytes go in with :meth:`feed`; :meth:`pop` returns the next well-formed packet or None.
    A candidate that starts with ``'<'`` but is not well formed is dropped and the reader
    resynchronises on the next ``'<'``; bytes before a ``'<'`` are junk.

    Attributes
    ----------
    malformed : int
        Candidates dropped as malformed.
    junk : int
        Bytes discarded outside any frame (including those of malformed candidates).
    """

    def __init__(self, max_info: int = 0x7F) -> None:
        self._buf = bytearray()
        self._max_info = max_info
        self.malformed = 0
        self.junk = 0

    def feed(self, data: bytes | bytearray) -> None:
        self._buf += data

    def clear(self) -> None:
        self.junk += len(self._buf)
        self._buf.clear()

    def __len__(self) -> int:
        return len(self._buf)

    def pop(self) -> bytes | None:
        buf = self._buf
        while buf:
            i = buf.find(b"<")
            if i < 0:
                self.junk += len(buf)
                buf.clear()
                return None
            if i:
                self.junk += i
                del buf[:i]
            if len(buf) < PACKET_SIZE:
                if buf.find(b">", 1) < 0 and buf.find(b"<", 1) < 0:
                    return None  # incomplete: wait for more bytes
                # a frame character before 16 bytes: a truncated packet
            elif is_packet(buf[:PACKET_SIZE], self._max_info):
                p = bytes(buf[:PACKET_SIZE])
                del buf[:PACKET_SIZE]
                return p
            self.malformed += 1
            j = buf.find(b"<", 1)
            cut = j if j > 0 else len(buf)
            self.junk += cut
            del buf[:cut]
        return None
