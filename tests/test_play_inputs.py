"""Play sessions from each live input kind in each mode, on the simulator and the emulated
Falcon, in real time (a person's pace): the terminal keyboard through a pseudo-terminal,
evdev and a joystick through their event parser fed real ``struct input_event`` records
(through a FIFO where /dev/input would be: this machine has no uinput), and LSL through a
real pylsl outlet. The tests wait for what the session publishes (generous timeouts, never
a timing threshold)."""

from __future__ import annotations

import contextlib
import os
import threading
import time
import uuid
from typing import ClassVar

import numpy as np
import pytest

from falconlfd.errors import InputError
from falconlfd.geometry import HOME
from falconlfd.play import Item, PlaySession
from falconlfd.play.inputs import (
    EV_KEY,
    INPUT_EVENT,
    EvdevDecoder,
    EvdevInput,
    KeyboardInput,
    find_evdev,
    key_code,
    list_evdev,
)
from falconlfd.trajectory import minimum_jerk_trajectory

MODES = ("momentary", "latched", "timed", "scan", "step-scan")
TIMEOUT = 300.0  # a ceiling: every wait returns as soon as what it waits for is published


@pytest.fixture(scope="module")
def items():
    # a short reach (0.2 s, peak 105 mm/s): each of the 20 sessions runs in real time; what they
    # check is the input's path to the task, which a longer motion would only make wait longer
    p0 = np.array(HOME)
    return [Item.whole("reach", minimum_jerk_trajectory(p0, p0 + [0.01, 0.0, 0.005], 0.2, rate=1000.0))]


def record(code, value, etype=EV_KEY, t=None):
    t = time.time() if t is None else t
    return INPUT_EVENT.pack(int(t), int((t % 1) * 1e6), etype, code, value)


SYN = (0x00, 0, 0)


# ------------------------------------------------------------------------------- drivers
class Evdev:
    """Writes input_event records into a FIFO that the evdev adapter reads as its device."""

    keys: ClassVar[dict[int, int]] = {1: key_code("KEY_SPACE"), 2: key_code("KEY_ENTER")}

    def __init__(self, tmp_path):
        self.path = tmp_path / "event9"
        os.mkfifo(self.path)

    def adapter(self):
        a = EvdevInput(str(self.path))
        self.fd = os.open(self.path, os.O_WRONLY)
        return a

    def send(self, kind, switch):
        code = self.keys[switch]
        data = record(code, 1 if kind == "press" else 0) + record(SYN[1], 0, SYN[0])
        if kind == "press":  # the kernel's auto-repeat while held: never a press
            data += record(code, 2)
        os.write(self.fd, data)

    def close(self):
        os.close(self.fd)


class Joystick(Evdev):
    keys: ClassVar[dict[int, int]] = {1: key_code("BTN_TRIGGER"), 2: key_code("BTN_THUMB")}

    def __init__(self, tmp_path):
        sys_dir = tmp_path / "sys" / "event5" / "device"
        (sys_dir / "capabilities").mkdir(parents=True)
        (sys_dir / "name").write_text("Fake USB Joystick\n")
        (sys_dir / "capabilities" / "key").write_text(f"{3 << 32:x} 0 0 0 0\n")  # BTN_TRIGGER, BTN_THUMB
        (tmp_path / "dev").mkdir()
        self.path = tmp_path / "dev" / "event5"
        os.mkfifo(self.path)
        self.root, self.dev = str(tmp_path / "sys"), str(tmp_path / "dev")

    def adapter(self):
        a = EvdevInput("0", joystick=True, root=self.root, dev=self.dev)
        self.fd = os.open(self.path, os.O_WRONLY)
        return a


class Keyboard:
    """A pseudo-terminal: a held key is its auto-repeat, written every 30 ms."""

    chars: ClassVar[dict[int, bytes]] = {1: b" ", 2: b"2"}

    def __init__(self, tmp_path):
        self.master, self.slave = os.openpty()
        self._held = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._repeat, daemon=True)
        self._thread.start()

    def adapter(self):
        return KeyboardInput(self.slave, hold_timeout=0.15)

    def _repeat(self):
        while not self._stop.wait(0.03):
            if self._held is not None:
                os.write(self.master, self.chars[self._held])

    def send(self, kind, switch):
        if kind == "press":
            os.write(self.master, self.chars[switch])
            self._held = switch
        else:
            self._held = None
            time.sleep(0.3)  # a terminal sees a release as the end of the repeats

    def close(self):
        self._stop.set()
        self._thread.join()
        os.close(self.master)
        os.close(self.slave)


class Lsl:
    """A real LSL Markers outlet (a BCI's stand-in)."""

    def __init__(self, tmp_path):
        import pylsl

        self.name = f"falconlfd-test-{uuid.uuid4().hex[:8]}"
        info = pylsl.StreamInfo(self.name, "Markers", 1, 0, "string", self.name)
        self.outlet = pylsl.StreamOutlet(info)

    def adapter(self):
        from falconlfd.play.inputs import LslInput, parse_markers

        a = LslInput(self.name, parse_markers(["select=press:2", "select_off=release:2"]), timeout=20)
        deadline = time.monotonic() + TIMEOUT
        while not self.outlet.have_consumers() and time.monotonic() < deadline:
            time.sleep(0.01)
        return a

    def send(self, kind, switch):
        marker = {("press", 1): "press", ("release", 1): "release", ("press", 2): "select",
                  ("release", 2): "select_off"}[(kind, switch)]
        self.outlet.push_sample([marker])

    def close(self):
        del self.outlet


DRIVERS = {"keyboard": Keyboard, "evdev": Evdev, "joystick": Joystick, "lsl": Lsl}


def wait_for(sub, pred, what):
    deadline = time.monotonic() + TIMEOUT
    seen = []
    while time.monotonic() < deadline:
        m = sub.get(0.5)
        if m is None:
            if sub.closed:
                break
            continue
        seen.append(m)
        if pred(m):
            return seen
    events = [x for x in seen if x["type"] != "state"]
    raise AssertionError(f"no {what} within {TIMEOUT} s; saw {events[-20:]}")


# Every input kind in every mode; the device alternates over that grid so that every kind and
# every mode meets both devices (a pairwise design: the device's part, the motion, does not depend
# on the input kind or the mode, and tests/test_play_session.py runs each mode on each device).
CASES = [(kind, mode, ("sim", "emulated")[(i + j) % 2])
         for i, kind in enumerate(DRIVERS) for j, mode in enumerate(MODES)]


@pytest.mark.parametrize(("kind", "mode", "device"), CASES)
def test_a_session_from_each_input_in_each_mode(kind, mode, device, items, tmp_path):
    if kind == "lsl":
        pytest.importorskip("pylsl")
    drv = DRIVERS[kind](tmp_path)
    s = None
    try:
        inp = drv.adapter()
        # LSL events come from a BCI: a refractory time applies; keep it short here
        from falconlfd.play import FilterSettings

        # scan: the press must come while the scan runs; it stops after scan_rounds rounds of
        # 0.3 s (3 by default: 0.9 s after the highlight the test waits for, in reach of a loaded
        # machine's latency from the published highlight to the press reaching the loop)
        s = PlaySession(items=items, device=device, realtime=True, mode=mode, inputs=[inp], until_tasks=1,
                        scan_interval=0.3, scan_rounds=1000, bci_filters=FilterSettings(refractory=0.05))
        sub = s.subscribe(100_000)
        s.start()
        seen = wait_for(sub, lambda m: m["type"] == "state" and m["status"] == "ready", "ready")
        if mode in ("scan", "step-scan") and not any(m["type"] == "highlight" for m in seen):
            seen += wait_for(sub, lambda m: m["type"] == "highlight", "highlight")
        if mode == "step-scan":
            drv.send("press", 1)
            drv.send("release", 1)
            seen += wait_for(sub, lambda m: m["type"] == "event" and m["reason"].startswith("step"), "step")
            drv.send("press", 2)
            drv.send("release", 2)
        else:
            drv.send("press", 1)
            if mode != "momentary":
                drv.send("release", 1)
        seen += wait_for(sub, lambda m: m["type"] == "task_end", "task end")
        summary = s.wait(TIMEOUT)
        if mode == "momentary":
            # the hand lets go after the session (until_tasks=1) ended and closed its input: an
            # evdev FIFO without its reader refuses the write. Sent between the task's end and the
            # session's close, the release raced that close (BrokenPipeError on a loaded machine)
            with contextlib.suppress(BrokenPipeError):
                drv.send("release", 1)
    finally:
        if s is not None and s.running:
            s.close()  # a failed wait must not leave the session running
        drv.close()
    assert summary["tasks_completed"] == 1 and summary["error"] is None, summary
    start = next(m for m in seen if m["type"] == "task_start")
    cause_ev = [m for m in seen if m["type"] == "event" and m["accepted"] and m["reason"].startswith(("start",
                                                                                                       "select"))]
    assert cause_ev and cause_ev[0]["source"] == inp.source, cause_ev
    assert start["item"] == "reach"
    if kind in ("evdev", "joystick", "keyboard"):  # the repeats of a held key never counted
        if mode == "momentary" and kind == "keyboard":  # held key = its auto-repeat, filtered
            assert summary["filter_reasons"].get("autorepeat", 0) >= 1
        reps = [m for m in seen if m["type"] == "event" and not m["accepted"]]
        assert all(m["reason"] in ("autorepeat", "debounce") for m in reps)


# ------------------------------------------------------------------------------- parsers
def test_evdev_decoder_on_real_records():
    t = 1_700_000_000.25
    data = b"".join([
        record(4, 0x39, etype=0x04, t=t),  # EV_MSC scan code: ignored
        record(key_code("KEY_SPACE"), 1, t=t), record(0, 0, etype=0, t=t),  # press, SYN
        record(key_code("KEY_SPACE"), 2, t=t + 0.5),  # auto-repeat
        record(key_code("KEY_A"), 1, t=t + 0.6),  # unmapped key
        record(key_code("KEY_ESC"), 1, t=t + 0.7), record(key_code("KEY_ESC"), 0, t=t + 0.8),
        record(key_code("KEY_SPACE"), 0, t=t + 0.9),
    ])
    dec = EvdevDecoder(source="evdev:test", clock=lambda s: s - t)
    got = dec.feed(data[:30]) + dec.feed(data[30:])  # a record split across reads
    assert [(e.kind, e.switch, e.repeat, round(e.t, 6)) for e in got] == [
        ("press", 1, False, 0.0), ("press", 1, True, 0.5), ("stop", 0, False, 0.7),
        ("release", 1, False, 0.9)]
    assert INPUT_EVENT.size == 24


def test_evdev_lookup_by_name_and_clear_errors(tmp_path):
    for i, name in enumerate(["AT Translated Keyboard", "Switch Interface USB"]):
        d = tmp_path / "sys" / f"event{i}" / "device"
        (d / "capabilities").mkdir(parents=True)
        (d / "name").write_text(name + "\n")
        (d / "capabilities" / "key").write_text("0\n")
    root = str(tmp_path / "sys")
    assert [n for _, n, _ in list_evdev(root)] == ["AT Translated Keyboard", "Switch Interface USB"]
    assert find_evdev("switch interface", root=root) == ("/dev/input/event1", "Switch Interface USB")
    with pytest.raises(InputError, match=r"no input device named 'Joypad'.*Switch Interface USB"):
        find_evdev("Joypad", root=root)
    with pytest.raises(InputError, match="joystick 0 not found"):
        find_evdev("0", joystick=True, root=root)
    with pytest.raises(InputError, match="no such input device"):
        find_evdev("/dev/input/event99", root=root)


def test_lsl_stream_not_found_is_a_clear_error():
    pytest.importorskip("pylsl")
    from falconlfd.play.inputs import LslInput

    with pytest.raises(InputError, match="no LSL stream with name 'no-such-bci-stream'"):
        LslInput("no-such-bci-stream", timeout=0.2)


def test_lsl_timestamps_are_mapped_to_session_time():
    pylsl = pytest.importorskip("pylsl")
    from falconlfd.play import SessionClock
    from falconlfd.play.inputs import LslInput

    name = f"falconlfd-clock-{uuid.uuid4().hex[:8]}"
    outlet = pylsl.StreamOutlet(pylsl.StreamInfo(name, "Markers", 1, 0, "string", name))
    inp = LslInput(name, timeout=20)
    clock = SessionClock(realtime=True)
    clock.start(time.monotonic())
    inp.open(clock)
    try:
        while not outlet.have_consumers():
            time.sleep(0.01)
        stamp = pylsl.local_clock() - 0.25  # an event the BCI detected 0.25 s ago
        outlet.push_sample(["reach"], stamp)
        deadline = time.monotonic() + TIMEOUT
        got = []
        while not got and time.monotonic() < deadline:
            got = list(inp.poll(0.0))
            time.sleep(0.01)
    finally:
        inp.close()
    assert got and got[0].kind == "task" and got[0].detail == "reach" and got[0].bci
    # the event keeps the sender's time: earlier than its arrival, by the 0.25 s (to clock noise)
    arrival = time.monotonic() - clock.mono0
    assert got[0].t < arrival


def test_key_names_are_python_evdevs():
    evdev = pytest.importorskip("evdev", reason="python-evdev (the 'switch' extra) is not installed")
    from falconlfd.play.inputs import _KEYS

    for name, code in _KEYS.items():  # the built-in table (the fallback) agrees with ecodes
        assert evdev.ecodes.ecodes[name] == code, name
        assert key_code(name) == code
    assert key_code("KEY_F20") == evdev.ecodes.KEY_F20  # beyond the table: python-evdev's names
    assert key_code("btn_dpad_up") == evdev.ecodes.BTN_DPAD_UP
    with pytest.raises(InputError, match="unknown key or button 'KEY_NOPE'"):
        key_code("KEY_NOPE")


@pytest.mark.skipif(not os.path.exists("/dev/uinput") or not os.access("/dev/uinput", os.W_OK),
                    reason="no writable /dev/uinput on this machine (the kernel's virtual input devices): "
                           "python-evdev's InputDevice needs a real evdev node; the record parser is tested "
                           "through a FIFO instead")
def test_evdev_through_a_uinput_virtual_device():
    evdev = pytest.importorskip("evdev", reason="python-evdev (the 'switch' extra) is not installed")
    from falconlfd.play.engine import SessionClock

    e = evdev.ecodes
    name = f"falconlfd test switch {uuid.uuid4().hex[:6]}"
    with evdev.UInput({e.EV_KEY: [e.KEY_SPACE, e.KEY_ENTER, e.KEY_ESC]}, name=name) as ui:
        deadline = time.monotonic() + TIMEOUT
        while time.monotonic() < deadline:  # udev makes the node
            with contextlib.suppress(InputError):
                inp = EvdevInput(name, grab=True)
                break
            time.sleep(0.05)
        assert inp._dev is not None and inp.name == name  # opened through python-evdev
        clock = SessionClock(True)
        clock.start(time.monotonic())
        inp.open(clock)
        try:
            for code, value in [(e.KEY_SPACE, 1), (e.KEY_SPACE, 2), (e.KEY_SPACE, 0), (e.KEY_ENTER, 1),
                                (e.KEY_ENTER, 0), (e.KEY_ESC, 1)]:
                ui.write(e.EV_KEY, code, value)
                ui.syn()
            got = []
            while len(got) < 6 and time.monotonic() < deadline:
                got += inp.poll(0.0)
                time.sleep(0.01)
        finally:
            inp.close()
    assert [(g.kind, g.switch, g.repeat) for g in got] == [
        ("press", 1, False), ("press", 1, True), ("release", 1, False), ("press", 2, False),
        ("release", 2, False), ("stop", 0, False)]
    assert all(g.source == inp.source for g in got)
