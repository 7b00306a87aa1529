"""Errors of the Falcon device layer; each says what happened and what to do.

All derive from :class:`~falconlfd.plant.PlantError` (a ``RuntimeError``), so the loop and
the CLI treat them like any plant failure; a bad or missing firmware image is also an
:class:`~falconlfd.errors.InputError` (a ``ValueError``): the user supplied it.
"""

from __future__ import annotations

from ..errors import InputError
from ..plant import PlantError

__all__ = [
    "DeviceError",
    "BackendError",
    "DeviceNotFoundError",
    "TransportError",
    "DeviceDisconnectedError",
    "LinkStalledError",
    "HandshakeError",
    "FirmwareUploadError",
    "FirmwareImageError",
    "HomingError",
]


class DeviceError(PlantError):
    """Base class of the device layer's errors."""


class BackendError(DeviceError):
    """pyftdi, pyusb or the libusb shared library is missing (the ``usb`` extra)."""


class DeviceNotFoundError(DeviceError):
    """No Falcon (vendor 0x0403, product 0xCB48), or not the one asked for, is visible."""


class TransportError(DeviceError):
    """The USB link failed (an FTDI or libusb error)."""


class DeviceDisconnectedError(TransportError):
    """The device vanished from the bus (unplugged, powered off, or reset)."""


class LinkStalledError(DeviceError):
    """The device stopped answering: no valid packet within the reply timeout."""


class HandshakeError(DeviceError):
    """The firmware loader did not answer its handshake."""


class FirmwareUploadError(DeviceError):
    """The firmware upload failed (an echoed chunk did not match)."""


class FirmwareImageError(InputError, DeviceError):
    """The firmware image is missing, unreadable or implausible."""


class HomingError(DeviceError):
    """Homing did not finish (the axes never all reported homed)."""
