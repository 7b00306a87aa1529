"""The real link: pyftdi over pyusb, with libusb from the ``libusb-package`` wheel.

pyftdi enumerates devices through pyusb, and pyusb needs a libusb shared library; when the
system has none, pyusb finds no backend and pyftdi simply sees no device, without a word.
:func:`load_backend` therefore loads libusb-1.0 from the ``libusb-package`` wheel (the
``usb`` extra) through ``usb.backend.libusb1.get_backend(find_library=...)``. pyusb keeps
that library for the rest of the process, so pyftdi's own lookups find it as well; the
devices themselves are found with ``usb.core.find(backend=...)`` and handed to
``Ftdi.open_from_device``.

pyftdi, pyusb and libusb are imported here only, on first use: importing
:mod:`falconlfd` or the rest of :mod:`falconlfd.device` does not load them.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any

from .errors import BackendError, DeviceDisconnectedError, DeviceNotFoundError, TransportError
from .protocol import PRODUCT_ID, VENDOR_ID

__all__ = ["FalconInfo", "load_backend", "find_falcons", "why_none_found", "PyFtdiTransport"]

_INSTALL = "install the usb extra: pip install 'falconlfd[usb]'"
_UDEV = ("non-root access needs the udev rule of docs/hardware.md (vendor 0403, product cb48); "
         "after installing it, unplug and replug the Falcon")


def load_backend() -> Any:
    """The pyusb libusb-1.0 backend, preferring the library of the ``libusb-package`` wheel.

    Raises
    ------
    BackendError
        pyusb is not installed, or no libusb-1.0 library can be loaded.
    """
    try:
        import usb.backend.libusb1 as libusb1
    except ImportError as exc:
        raise BackendError(f"pyusb is not installed ({exc}); {_INSTALL}") from exc
    find_library = None
    with contextlib.suppress(ImportError):
        import libusb_package

        find_library = libusb_package.find_library
    backend = libusb1.get_backend(find_library=find_library)
    if backend is None:
        where = "the libusb-package wheel" if find_library else "the system (libusb-package is not installed)"
        raise BackendError(f"no libusb-1.0 library could be loaded from {where}; {_INSTALL}")
    return backend


@dataclass(frozen=True)
class FalconInfo:
    """A Falcon seen on the bus.

    Attributes
    ----------
    serial : str or None
        USB serial number (None when it could not be read).
    bus, address : int
        USB location.
    description : str or None
        Product string ("FALCON HAPTIC").
    problem : str or None
        Why the device cannot be opened (typically missing permissions), or None.
    """

    serial: str | None
    bus: int
    address: int
    description: str | None
    problem: str | None = None


def _strings(dev) -> tuple[str | None, str | None, str | None]:
    import usb.core
    import usb.util

    try:
        serial = usb.util.get_string(dev, dev.iSerialNumber) if dev.iSerialNumber else None
        desc = usb.util.get_string(dev, dev.iProduct) if dev.iProduct else None
        return serial, desc, None
    except (usb.core.USBError, ValueError, NotImplementedError) as exc:
        errno = getattr(exc, "errno", None)
        if errno == 13 or "langid" in str(exc) or "ccess" in str(exc):
            return None, None, f"permission denied ({exc}); {_UDEV}"
        return None, None, f"cannot read its descriptors ({exc})"


def _usb_devices(backend) -> list:
    import usb.core

    try:
        return list(usb.core.find(find_all=True, idVendor=VENDOR_ID, idProduct=PRODUCT_ID, backend=backend))
    except usb.core.USBError as exc:
        raise TransportError(f"USB enumeration failed: {exc}") from exc


def find_falcons() -> list[FalconInfo]:
    """All Falcons on the bus (vendor 0x0403, product 0xCB48), in bus order.

    Raises
    ------
    BackendError
        If the USB stack itself is unavailable (see :func:`load_backend`).
    """
    backend = load_backend()
    out = []
    for dev in _usb_devices(backend):
        serial, desc, problem = _strings(dev)
        out.append(FalconInfo(serial, int(dev.bus or 0), int(dev.address or 0), desc, problem))
    return sorted(out, key=lambda f: (f.bus, f.address))


def why_none_found() -> str:
    """A plain explanation of why :func:`find_falcons` may find nothing."""
    try:
        load_backend()
    except BackendError as exc:
        return f"the USB backend is missing: {exc}"
    return ("no Falcon (USB 0403:cb48) is visible. Check that it is plugged in and its power supply "
            "is on (`lsusb` should list 0403:cb48); if lsusb lists it, the kernel may be hiding it "
            f"from users: {_UDEV}")


def _map_error(exc: BaseException, what: str, name: str) -> TransportError:
    text = str(exc)
    low = text.lower()
    if "no such device" in low or "disconnected" in low or "errno 19" in low or "not connected" in low:
        return DeviceDisconnectedError(f"{name}: the device is gone during {what} ({text}): unplugged, "
                                       "powered off or reset")
    return TransportError(f"{name}: USB {what} failed ({text})")


class PyFtdiTransport:
    """A Falcon's FTDI port opened with pyftdi; implements :class:`~.transport.Transport`.

    Parameters
    ----------
    serial : str, optional
        Open the Falcon with this USB serial number; default the only one (several
        Falcons attached without a serial is an error that lists them).
    usb_timeout : float
        Timeout of one USB transfer (s). Reads return early anyway: the chip answers every
        IN request within its latency timer, with status bytes when it has no data.
    clock : Clock or callable, optional
        Where a read's deadline comes from (default the system clock, :mod:`falconlfd.clock`).
    """

    def __init__(self, serial: str | None = None, *, usb_timeout: float = 0.1, clock=None) -> None:
        from ..clock import as_clock

        self._clock = as_clock(clock)
        backend = load_backend()
        try:
            from pyftdi.ftdi import Ftdi, FtdiError
        except ImportError as exc:
            raise BackendError(f"pyftdi is not installed ({exc}); {_INSTALL}") from exc
        self._FtdiError = FtdiError
        devs = _usb_devices(backend)
        if not devs:
            raise DeviceNotFoundError(why_none_found())
        infos = [(dev, *_strings(dev)) for dev in devs]
        if serial is not None:
            chosen = [d for d in infos if d[1] == serial]
            if not chosen:
                seen = ", ".join(repr(d[1]) for d in infos if d[1] is not None) or "none readable"
                locked = [d[3] for d in infos if d[3] is not None]
                extra = f"; {len(locked)} more could not be read: {locked[0]}" if locked else ""
                raise DeviceNotFoundError(f"no Falcon with serial {serial!r}; found: {seen}{extra}")
        elif len(infos) > 1:
            seen = ", ".join(repr(d[1]) for d in infos)
            raise DeviceNotFoundError(f"{len(infos)} Falcons are attached ({seen}); choose one by serial")
        else:
            chosen = infos
        dev, ser, _, problem = chosen[0]
        if problem is not None:
            raise DeviceNotFoundError(f"a Falcon is attached but cannot be opened: {problem}")
        self.serial = ser
        self.name = f"Falcon {ser}" if ser else "Falcon"
        self._Ftdi = Ftdi
        self._dev = dev
        self._ms = max(1, int(usb_timeout * 1000))
        self._open_ftdi()
        self._closed = False

    def _open_ftdi(self) -> None:
        self._ftdi = self._Ftdi()
        try:
            self._ftdi.open_from_device(self._dev)
            self._ftdi.timeouts = (self._ms, self._ms)
        except (self._FtdiError, ValueError, OSError) as exc:
            raise _map_error(exc, "open", self.name) from exc

    def reopen(self) -> None:
        """Close and reopen the USB device (between whole firmware loads)."""
        if self._closed:
            raise TransportError(f"{self.name}: the link is closed")
        with contextlib.suppress(Exception):
            self._ftdi.close()
        self._open_ftdi()

    def pending(self) -> int:
        """Bytes pyftdi holds from an earlier USB transfer (no transfer is made).

        pyftdi keeps the rest of a transfer in ``Ftdi._readbuffer`` from ``_readoffset``;
        if a pyftdi version renames them this returns 0 and the driver relies on counting
        the replies owed."""
        f = self._ftdi
        buf = getattr(f, "_readbuffer", None)
        off = getattr(f, "_readoffset", None)
        if buf is None or not isinstance(off, int):
            return 0
        return max(0, len(buf) - off)

    def _call(self, what: str, fn, *args):
        if self._closed:
            raise TransportError(f"{self.name}: the link is closed")
        try:
            return fn(*args)
        except (self._FtdiError, OSError, ValueError) as exc:
            raise _map_error(exc, what, self.name) from exc

    def write(self, data: bytes) -> int:
        n = self._call("write", self._ftdi.write_data, data)
        if n != len(data):
            raise TransportError(f"{self.name}: short USB write ({n} of {len(data)} bytes)")
        return n

    def read(self, n: int, timeout: float) -> bytes:
        clock = self._clock
        deadline = clock.now() + timeout
        got = bytearray()
        while len(got) < n:
            got += self._call("read", self._ftdi.read_data, n - len(got))
            if len(got) >= n or clock.now() >= deadline:
                break
        return bytes(got)

    def set_baudrate(self, baud: int) -> int:
        return int(self._call("baud rate setting", self._ftdi.set_baudrate, int(baud), False))

    def set_latency_timer(self, ms: int) -> None:
        self._call("latency setting", self._ftdi.set_latency_timer, int(ms))

    def set_line_8n1(self) -> None:
        self._call("line setting", self._ftdi.set_line_property, 8, 1, "N")
        self._call("flow-control setting", self._ftdi.set_flowctrl, "")

    def set_dtr(self, state: bool) -> None:
        self._call("DTR setting", self._ftdi.set_dtr, bool(state))

    def set_rts(self, state: bool) -> None:
        self._call("RTS setting", self._ftdi.set_rts, bool(state))

    def reset(self) -> None:
        self._call("reset", self._ftdi.reset)

    def purge(self) -> None:
        self._call("purge", self._ftdi.purge_buffers)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):  # an unplugged device cannot be closed cleanly
            self._ftdi.close()
