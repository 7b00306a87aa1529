"""The byte link to a Falcon: what the driver needs from an FTDI serial port.

Two implementations: :class:`~falconlfd.device.ftdi.PyFtdiTransport` (pyftdi over pyusb,
the real device) and :class:`~falconlfd.device.emulated.EmulatedFalconLink` (a byte-level
emulation of the Falcon behind an FTDI chip). The driver,
:class:`~falconlfd.device.falcon.FalconDevice`, runs unchanged over either.

The level of the interface is that of pyftdi's ``Ftdi.read_data``/``write_data``: every
USB IN transfer of an FTDI chip starts with two modem-status bytes, which pyftdi strips;
a transport returns payload bytes only. The emulated link therefore never produces status
bytes; what it emulates is the payload stream and the control requests (baud rate,
latency timer, modem lines, purge) the real chip receives.

Errors: a transport raises :class:`~falconlfd.device.errors.DeviceDisconnectedError` when
the device is gone and :class:`~falconlfd.device.errors.TransportError` for any other
link failure; a read that times out is not an error (it returns fewer bytes).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

__all__ = ["Transport"]


@runtime_checkable
class Transport(Protocol):
    """An FTDI-like serial link.

    Attributes
    ----------
    name : str
        What to call the link in messages ("Falcon A1B2C3", "emulated Falcon").
    """

    name: str

    def write(self, data: bytes) -> int:
        """Send ``data``; return the number of bytes written (all of them, or raise)."""
        ...

    def read(self, n: int, timeout: float) -> bytes:
        """Up to ``n`` bytes: returns once ``n`` arrived or ``timeout`` seconds passed (so an
        empty result means the whole timeout passed without a byte)."""
        ...

    def pending(self) -> int:
        """Bytes already received by the host and buffered, readable without a USB
        transfer (0 when unknown). The driver uses it to keep the newest packet."""
        ...

    def reopen(self) -> None:
        """Close and reopen the USB device (between whole firmware loads, as libnifalcon's
        tools do). The modem lines and serial settings are lost; the device keeps power."""
        ...

    def set_baudrate(self, baud: int) -> int:
        """Set the UART rate; return the rate actually configured."""
        ...

    def set_latency_timer(self, ms: int) -> None:
        """Set the FTDI latency timer (ms): how long the chip holds a partial packet."""
        ...

    def set_line_8n1(self) -> None:
        """8 data bits, no parity, 1 stop bit, no flow control."""
        ...

    def set_dtr(self, state: bool) -> None:
        """Drive the DTR line."""
        ...

    def set_rts(self, state: bool) -> None:
        """Drive the RTS line."""
        ...

    def reset(self) -> None:
        """Reset the FTDI's serial engine (libftdi's ``ftdi_usb_reset``)."""
        ...

    def purge(self) -> None:
        """Discard the chip's (and the host's) receive and transmit buffers."""
        ...

    def close(self) -> None:
        """Release the link. Idempotent."""
        ...
