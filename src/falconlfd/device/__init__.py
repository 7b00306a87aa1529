"""The Falcon as a device: wire protocol, links (USB and emulated), firmware, the driver.

=============================  =========================================================
module                         contents
=============================  =========================================================
:mod:`.protocol`               16-byte packets, handshake bytes, serial settings
:mod:`.transport`              the :class:`Transport` protocol (an FTDI serial link)
:mod:`.ftdi`                   :class:`PyFtdiTransport` (pyftdi + libusb-package), discovery
:mod:`.firmware`               finding the user's image, the upload sequence
:mod:`.falcon`                 :class:`FalconDevice`, the driver (a Plant)
:mod:`.emulated`               :class:`EmulatedFalconLink`, the byte-level emulated Falcon
:mod:`.errors`                 what can go wrong, each with what to do about it
=============================  =========================================================

Importing this package does not import pyftdi, pyusb or libusb; they load when a USB
link is opened or the bus is searched (:func:`open_falcon`, :func:`find_falcons`).
"""

from __future__ import annotations

from .emulated import EmulatedFalconLink, emulated_falcon, hand_from_file, scripted_session
from .errors import (
    BackendError,
    DeviceDisconnectedError,
    DeviceError,
    DeviceNotFoundError,
    FirmwareImageError,
    FirmwareUploadError,
    HandshakeError,
    HomingError,
    LinkStalledError,
    TransportError,
)
from .falcon import FalconDevice, LinkStats
from .firmware import FIRMWARE_ENV, default_firmware_path, find_firmware, load_firmware, upload_firmware
from .ftdi import FalconInfo, PyFtdiTransport, find_falcons, why_none_found
from .transport import Transport

__all__ = [
    "BackendError",
    "DeviceDisconnectedError",
    "DeviceError",
    "DeviceNotFoundError",
    "EmulatedFalconLink",
    "FIRMWARE_ENV",
    "FalconDevice",
    "FalconInfo",
    "FirmwareImageError",
    "FirmwareUploadError",
    "HandshakeError",
    "HomingError",
    "LinkStalledError",
    "LinkStats",
    "PyFtdiTransport",
    "Transport",
    "TransportError",
    "default_firmware_path",
    "emulated_falcon",
    "find_falcons",
    "find_firmware",
    "hand_from_file",
    "load_firmware",
    "open_falcon",
    "scripted_session",
    "upload_firmware",
    "why_none_found",
]


def open_falcon(serial: str | None = None, *, firmware=None, clock=None, **options) -> FalconDevice:
    """The USB Falcon (with ``serial``, or the only one attached) as a :class:`FalconDevice`.

    ``firmware`` is the image or its path (default: ``$FALCONLFD_FIRMWARE``, then
    ``~/.config/falconlfd/firmware.bin``), needed only when the device runs no firmware
    yet. ``clock`` (default the system clock) serves the link's and the driver's deadlines.
    ``options`` go to :class:`FalconDevice` (``notify``, ``homing``, ``homing_bit`` ...).
    """
    link = PyFtdiTransport(serial, clock=clock)
    return FalconDevice(link, firmware=firmware, realtime=True, clock=clock, **options)
