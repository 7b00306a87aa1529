"""The Falcon's firmware: where the user's image is found, and the upload sequence.

The Falcon forgets its firmware at every power-up; the host uploads it through the FTDI
link (FALCON.md section 9, after libnifalcon's ``setFirmwareMode`` and ``loadFirmware``).
The image (for example ``nvent_firmware.bin``, 8492 bytes) is Novint's: this project does
not ship it. The user supplies its path, looked up in this order (:func:`find_firmware`):

1. an explicit path (the CLI's ``--firmware``);
2. the environment variable :data:`FIRMWARE_ENV` (``FALCONLFD_FIRMWARE``);
3. ``$XDG_CONFIG_HOME/falconlfd/firmware.bin`` (default ``~/.config/falconlfd/firmware.bin``).

Upload sequence (:func:`upload_firmware`), each step a transport call:

1. purge, reset, latency timer 16 ms, 9600 baud 8N1 without flow control, RTS low,
   DTR low then high;
2. send ``0A 43 0D`` until the loader answers ``0A 44 2C 0D`` (sometimes after a leading
   ``00``), up to ``probe_retries`` times;
3. DTR low, 140 kbaud; send ``'A'`` and expect ``'A'`` among the reply bytes;
4. stream the image in 62-byte chunks, each echoed back and compared;
5. normal mode: latency 1 ms, 1,456,312 baud, purge.

A failed attempt (no handshake, a wrong echo) is retried from step 1 up to ``attempts``
times, then raises :class:`~.errors.HandshakeError` or :class:`~.errors.FirmwareUploadError`.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Callable

from .errors import FirmwareImageError, FirmwareUploadError, HandshakeError
from .protocol import (
    LOADER_BAUD,
    LOADER_LATENCY_MS,
    LOADER_PROBE,
    LOADER_REPLY,
    LOADER_START,
    NORMAL_BAUD,
    NORMAL_LATENCY_MS,
    UPLOAD_BAUD,
    UPLOAD_CHUNK,
)
from .transport import Transport

__all__ = [
    "FIRMWARE_ENV",
    "KNOWN_IMAGE_SIZE",
    "MIN_IMAGE_SIZE",
    "MAX_IMAGE_SIZE",
    "default_firmware_path",
    "find_firmware",
    "load_firmware",
    "dummy_firmware",
    "upload_firmware",
    "set_normal_mode",
]

#: Environment variable naming the firmware image.
FIRMWARE_ENV = "FALCONLFD_FIRMWARE"
#: Size of Novint's ``nvent_firmware.bin`` as distributed with libnifalcon's tools.
KNOWN_IMAGE_SIZE = 8492
#: Plausible sizes of an image (bytes): the Falcon's microcontroller holds far less than
#: 64 KiB of program, and an image under 1 KiB is certainly not one.
MIN_IMAGE_SIZE, MAX_IMAGE_SIZE = 1024, 65536

_HOWTO = ("the Falcon firmware image is Novint's and does not ship with falconlfd; copy your "
          "nvent_firmware.bin (from the Novint driver CD or installer, or a libnifalcon checkout's "
          "firmware directory) and pass it with --firmware PATH, set " + FIRMWARE_ENV + "=PATH, or "
          "put it at {cfg} (docs/hardware.md)")


def default_firmware_path() -> pathlib.Path:
    """``$XDG_CONFIG_HOME/falconlfd/firmware.bin`` (default ``~/.config/...``)."""
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return pathlib.Path(base) / "falconlfd" / "firmware.bin"


def find_firmware(path: str | os.PathLike[str] | None = None) -> pathlib.Path:
    """The firmware image to use: ``path``, else ``$FALCONLFD_FIRMWARE``, else the config path.

    Raises
    ------
    FirmwareImageError
        If the chosen path does not exist, or none is configured; the message says how to
        supply the image.
    """
    cfg = default_firmware_path()
    howto = _HOWTO.format(cfg=cfg)
    if path is not None:
        p = pathlib.Path(path).expanduser()
        if not p.is_file():
            raise FirmwareImageError(f"firmware image {p} does not exist; {howto}")
        return p
    env = os.environ.get(FIRMWARE_ENV)
    if env:
        p = pathlib.Path(env).expanduser()
        if not p.is_file():
            raise FirmwareImageError(f"{FIRMWARE_ENV}={env} names no file; {howto}")
        return p
    if cfg.is_file():
        return cfg
    raise FirmwareImageError(f"no firmware image configured; {howto}")


def load_firmware(path: str | os.PathLike[str] | None = None) -> bytes:
    """Read and sanity-check the firmware image (see :func:`find_firmware` for ``path``).

    The checks catch the usual mistakes (an empty or truncated file, a web page saved
    instead of the binary, some other large file); they cannot prove the image is Novint's.
    """
    p = find_firmware(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise FirmwareImageError(f"cannot read firmware image {p}: {exc}") from exc
    if not MIN_IMAGE_SIZE <= len(data) <= MAX_IMAGE_SIZE:
        raise FirmwareImageError(
            f"{p} has {len(data)} bytes, not a plausible Falcon firmware image "
            f"({MIN_IMAGE_SIZE}..{MAX_IMAGE_SIZE} bytes; Novint's nvent_firmware.bin has {KNOWN_IMAGE_SIZE})")
    head = data[:256].lstrip().lower()
    if head.startswith((b"<!doctype", b"<html", b"<?xml", b"{")):
        raise FirmwareImageError(f"{p} is a text document (HTML, XML or JSON), not a firmware binary; "
                                 "download the raw file")
    return data


def dummy_firmware(size: int = KNOWN_IMAGE_SIZE, seed: int = 0) -> bytes:
    """A deterministic stand-in image for the emulated Falcon and the tests (not firmware)."""
    out = bytearray(size)
    x = (seed * 2654435761 + 12345) & 0xFFFFFFFF
    for i in range(size):
        x = (1103515245 * x + 12345) & 0x7FFFFFFF
        out[i] = (x >> 16) & 0xFF
    return bytes(out)


def set_normal_mode(link: Transport) -> None:
    """Serial settings of normal mode: latency 1 ms, 1,456,312 baud, buffers purged."""
    link.set_latency_timer(NORMAL_LATENCY_MS)
    link.set_baudrate(NORMAL_BAUD)
    link.purge()


def _handshake(link: Transport, probe_retries: int, timeout: float) -> None:
    link.purge()
    link.reset()
    link.set_latency_timer(LOADER_LATENCY_MS)
    link.set_baudrate(LOADER_BAUD)
    link.set_line_8n1()
    link.set_rts(False)
    link.set_dtr(False)
    link.set_dtr(True)
    seen = b""
    for _ in range(probe_retries):
        link.write(LOADER_PROBE)
        seen = link.read(len(LOADER_REPLY) + 1, timeout)
        if LOADER_REPLY in seen:
            break
    else:
        raise HandshakeError(
            f"{link.name}: the firmware loader did not answer its handshake after {probe_retries} "
            f"tries (last reply {seen!r}); power-cycle the Falcon (unplug its power supply and USB), "
            "then try again")
    link.set_dtr(False)
    link.set_baudrate(UPLOAD_BAUD)
    link.write(LOADER_START)
    seen = link.read(2, timeout)
    if LOADER_START not in seen:
        raise HandshakeError(f"{link.name}: the loader did not acknowledge the upload start "
                             f"(expected {LOADER_START!r}, got {seen!r})")


def _stream(link: Transport, image: bytes, timeout: float,
            progress: Callable[[int, int], None] | None) -> None:
    for off in range(0, len(image), UPLOAD_CHUNK):
        chunk = image[off:off + UPLOAD_CHUNK]
        link.write(chunk)
        echo = link.read(len(chunk), timeout)
        if echo != chunk:
            raise FirmwareUploadError(
                f"{link.name}: firmware echo mismatch at byte {off} ({len(echo)} of {len(chunk)} bytes "
                "came back" + (", different content" if len(echo) == len(chunk) else "") + ")")
        if progress is not None:
            progress(off + len(chunk), len(image))


def upload_firmware(link: Transport, image: bytes, *, attempts: int = 3, probe_retries: int = 100,
                    timeout: float = 0.1, progress: Callable[[int, int], None] | None = None) -> None:
    """Upload ``image`` to the Falcon's loader and switch the link to normal mode.

    Parameters
    ----------
    link : Transport
    image : bytes
        The firmware image (:func:`load_firmware`).
    attempts : int
        Whole-sequence attempts before giving up.
    probe_retries : int
        Handshake probes per attempt.
    timeout : float
        Read timeout of each handshake reply and each echoed chunk (s).
    progress : callable, optional
        ``progress(bytes_sent, total)`` after each chunk.

    Raises
    ------
    HandshakeError, FirmwareUploadError
        After ``attempts`` failed attempts (the message names the last failure).
    """
    if not image:
        raise FirmwareImageError("the firmware image is empty")
    attempts = max(1, int(attempts))
    for attempt in range(1, attempts + 1):
        try:
            _handshake(link, probe_retries, timeout)
            _stream(link, image, timeout, progress)
        except (HandshakeError, FirmwareUploadError) as exc:
            if attempt == attempts:
                exc.add_note(f"gave up after {attempts} upload attempts")
                raise
            continue
        set_normal_mode(link)
        return
