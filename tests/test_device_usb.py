"""The pyftdi transport: discovery, opening by serial, and the whole driver stack through
pyftdi's API, run against the emulated Falcon behind a stand-in for pyftdi's ``Ftdi``."""

from __future__ import annotations

import subprocess
import sys

import pytest

from falconlfd.device import (
    DeviceDisconnectedError,
    DeviceNotFoundError,
    FalconDevice,
    PyFtdiTransport,
    find_falcons,
    why_none_found,
)
from falconlfd.device import ftdi as F
from falconlfd.device.emulated import EmulatedFalconLink
from falconlfd.device.errors import DeviceError
from falconlfd.device.firmware import dummy_firmware
from falconlfd.plant import check_plant
from falconlfd.sim import FalconSimulator

pyftdi_ftdi = pytest.importorskip("pyftdi.ftdi")
usb_core = pytest.importorskip("usb.core")
usb_util = pytest.importorskip("usb.util")


class FakeUsbDevice:
    """What usb.core.find yields for a Falcon, with an emulated Falcon behind it."""

    idVendor = 0x0403
    idProduct = 0xCB48
    iSerialNumber = 3
    iProduct = 2

    def __init__(self, serial, address, locked=False):
        self.serial = serial
        self.bus = 1
        self.address = address
        self.locked = locked
        self.link = EmulatedFalconLink(FalconSimulator(seed=address), homed=True)


class FakeFtdi:
    """pyftdi.ftdi.Ftdi's UART API, forwarding to the emulated link, raising FtdiError."""

    def __init__(self):
        self.link = None
        self.timeouts = (5000, 5000)

    def _do(self, fn, *args):
        try:
            return fn(*args)
        except DeviceDisconnectedError:
            gone = "UsbError: [Errno 19] No such device (it may have been disconnected)"
            raise pyftdi_ftdi.FtdiError(gone) from None

    def open_from_device(self, dev):
        self.link = dev.link
        if self.link.closed:  # a handle opened again after a close (PyFtdiTransport.reopen)
            self.link.reopen()

    def write_data(self, data):
        return self._do(self.link.write, data)

    def read_data(self, n):
        return self._do(self.link.read, n, 0.0)

    def set_baudrate(self, baud, constrain=True):
        return self._do(self.link.set_baudrate, baud)

    def set_latency_timer(self, ms):
        self._do(self.link.set_latency_timer, ms)

    def set_line_property(self, bits, stopbit, parity):
        assert (bits, stopbit, parity) == (8, 1, "N")
        self._do(self.link.set_line_8n1)

    def set_flowctrl(self, flowctrl):
        assert flowctrl == ""

    def set_dtr(self, state):
        self._do(self.link.set_dtr, state)

    def set_rts(self, state):
        self._do(self.link.set_rts, state)

    def reset(self):
        self._do(self.link.reset)

    def purge_buffers(self):
        self._do(self.link.purge)

    def close(self):
        self.link.close()


@pytest.fixture
def bus(monkeypatch):
    devices = [FakeUsbDevice("A100", 5), FakeUsbDevice("B200", 4)]

    def get_string(dev, index):
        if dev.locked:
            raise usb_core.USBError("Access denied (insufficient permissions)", errno=13)
        return dev.serial if index == dev.iSerialNumber else "FALCON HAPTIC"

    monkeypatch.setattr(F, "load_backend", lambda: object())
    monkeypatch.setattr(F, "_usb_devices", lambda backend: list(devices))
    monkeypatch.setattr(usb_util, "get_string", get_string)
    monkeypatch.setattr(pyftdi_ftdi, "Ftdi", FakeFtdi)
    return devices


def test_discovery_lists_falcons_by_serial(bus):
    found = find_falcons()
    assert [f.serial for f in found] == ["B200", "A100"]  # bus order
    assert all(f.description == "FALCON HAPTIC" and f.problem is None for f in found)


def test_discovery_reports_permission_problem(bus):
    bus[0].locked = True
    found = {f.address: f for f in find_falcons()}
    assert "udev rule" in found[5].problem
    with pytest.raises(DeviceNotFoundError, match=r"no Falcon with serial 'A100'.*udev"):
        PyFtdiTransport("A100")  # its serial cannot be read without permission
    del bus[1]
    with pytest.raises(DeviceNotFoundError, match=r"cannot be opened.*udev"):
        PyFtdiTransport()


def test_open_by_serial(bus):
    link = PyFtdiTransport("A100")
    assert link.name == "Falcon A100"
    with pytest.raises(DeviceNotFoundError, match=r"2 Falcons are attached.*serial"):
        PyFtdiTransport()
    with pytest.raises(DeviceNotFoundError, match="no Falcon with serial 'C300'"):
        PyFtdiTransport("C300")


def test_no_device(monkeypatch):
    monkeypatch.setattr(F, "load_backend", lambda: object())
    monkeypatch.setattr(F, "_usb_devices", lambda backend: [])
    with pytest.raises(DeviceNotFoundError, match="plugged in"):
        PyFtdiTransport()


def test_whole_driver_through_pyftdi_api(bus):
    dev = FalconDevice(PyFtdiTransport("B200"), firmware=dummy_firmware(), realtime=False)
    check_plant(dev)
    link = bus[1].link
    assert link.uploads == 1 and bytes(link.image) == dummy_firmware()
    assert link.closed


def test_unplug_through_pyftdi_api(bus):
    dev = FalconDevice(PyFtdiTransport("B200"), firmware=dummy_firmware(), realtime=False)
    dev.reset()
    bus[1].link.inject("unplug")
    with pytest.raises(DeviceDisconnectedError, match="disconnected"):
        dev.step([0.0, 0.0, 0.0])
    dev.close()


def test_real_backend_loads_and_search_runs():
    # libusb comes from the libusb-package wheel; on this machine there may be no Falcon
    assert F.load_backend() is not None
    try:
        found = find_falcons()
    except DeviceError as exc:  # a sandbox without USB enumeration
        pytest.skip(f"USB enumeration unavailable: {exc}")
    assert isinstance(found, list)
    assert "plugged in" in why_none_found()


def test_importing_the_package_loads_no_usb_library():
    code = ("import sys, falconlfd, falconlfd.device, falconlfd.loop, falconlfd.safety\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('pyftdi', 'usb', 'libusb_package')]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_whole_load_retry_reopens_through_pyftdi_api(bus):
    # libnifalcon's tools close and reopen the device between whole firmware loads
    link = PyFtdiTransport("B200")
    first = link._ftdi
    bus[1].link.inject("corrupt_echo", n=1)
    dev = FalconDevice(link, firmware=dummy_firmware(), realtime=False)
    dev.reset()
    assert bus[1].link.uploads == 1 and bus[1].link.reopens == 1
    assert link._ftdi is not first  # a fresh pyftdi handle after the reopen
    assert link.pending() == 0  # the stand-in has no pyftdi read buffer: nothing is claimed
    dev.close()
