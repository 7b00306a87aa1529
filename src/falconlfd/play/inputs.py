"""Input adapters: devices and programs turned into timestamped press/release events.

Every adapter has ``open(clock)``, ``poll(t) -> list of InputEvent`` (the events up to
session time ``t``; called by the engine every cycle, so it only takes what a reader
thread queued) and ``close()``. :func:`parse_input` makes one from an ``--input`` spec:

``script:EVENTS.csv``
    Rows ``time_s,switch,event`` (event ``press``, ``release`` or ``stop``; switch a
    number from 1; times from the session's start; a header line is allowed). Sessions
    are tested and reproduced with no person and no device.
``keyboard``
    The terminal (Space or Enter = switch 1, keys 1-5 = switches 1-5, ``s`` or Esc =
    stop, ``q`` = end the session). A terminal reports no key releases: a key counts as
    held while its auto-repeat keeps coming (the repeats themselves never count as
    presses) and as released ``hold_timeout`` after the last one. For hold-to-run use a
    switch interface through ``evdev``.
``evdev:PATH_OR_NAME``
    A USB switch interface (or any keyboard, mouse, joystick) read directly from Linux
    evdev (``/dev/input/eventN``, or the device whose name contains NAME), so no window
    needs focus. Devices are listed, opened, grabbed and read with python-evdev (``evdev``
    on PyPI, the ``switch`` extra), key and button names are its ``ecodes``; its events go
    through :class:`EvdevDecoder`, which maps keys and buttons to switches
    (:data:`DEFAULT_KEYMAP`, changed with ``map``); auto-repeat (value 2) never counts.
    Without python-evdev, or for a path that is not a character device (a FIFO of raw
    records: the tests on a machine with no uinput), the decoder reads the raw
    ``struct input_event`` records itself, and devices are found through sysfs.
``joystick[:N]``
    The N-th (from 0) evdev device with joystick or gamepad buttons; button i is switch
    i + 1.
``lsl:NAME`` or ``lsl:type=TYPE``
    An LSL Markers stream (a BCI, OpenViBE, any program), resolved by name or type with
    pylsl. Markers map to actions (:data:`DEFAULT_MARKERS`: ``press``/``release`` act as
    switch 1, ``stop`` stops, any other marker starts the task of that name); sample
    timestamps are mapped to the local clock with ``time_correction()``. BCI events are
    subject to the refractory time.
"""

from __future__ import annotations

import collections
import contextlib
import csv
import math
import os
import pathlib
import select
import stat
import struct
import threading
import time
from typing import ClassVar

from ..errors import InputError
from .events import InputEvent

__all__ = [
    "ScriptInput", "KeyboardInput", "EvdevInput", "EvdevDecoder", "LslInput", "parse_input",
    "parse_keymap", "parse_markers", "key_code", "DEFAULT_KEYMAP", "DEFAULT_MARKERS", "INPUT_EVENT",
    "find_evdev", "list_evdev",
]

#: ``struct input_event`` on 64-bit Linux: ``struct timeval`` (two longs), type, code, value.
INPUT_EVENT = struct.Struct("llHHi")
EV_KEY = 0x01
EVIOCGRAB = 0x40044590

# Linux input-event-codes.h: the keys and buttons switch interfaces send
_KEYS: dict[str, int] = {
    "KEY_ESC": 1, **{f"KEY_{i}": i + 1 for i in range(1, 10)}, "KEY_0": 11, "KEY_TAB": 15,
    "KEY_ENTER": 28, "KEY_SPACE": 57, **{f"KEY_F{i}": 58 + i for i in range(1, 11)}, "KEY_F11": 87,
    "KEY_F12": 88, "KEY_KPENTER": 96, "KEY_UP": 103, "KEY_LEFT": 105, "KEY_RIGHT": 106, "KEY_DOWN": 108,
    "KEY_PAGEUP": 104, "KEY_PAGEDOWN": 109,
    **dict(zip([f"KEY_{c}" for c in "QWERTYUIOP"], range(16, 26), strict=True)),
    **dict(zip([f"KEY_{c}" for c in "ASDFGHJKL"], range(30, 39), strict=True)),
    **dict(zip([f"KEY_{c}" for c in "ZXCVBNM"], range(44, 51), strict=True)),
    "BTN_LEFT": 272, "BTN_RIGHT": 273, "BTN_MIDDLE": 274, "BTN_SIDE": 275, "BTN_EXTRA": 276,
    "BTN_TRIGGER": 288, "BTN_THUMB": 289, "BTN_THUMB2": 290, "BTN_TOP": 291, "BTN_TOP2": 292,
    "BTN_PINKIE": 293, "BTN_BASE": 294, "BTN_BASE2": 295, "BTN_BASE3": 296, "BTN_BASE4": 297,
    "BTN_BASE5": 298, "BTN_BASE6": 299, "BTN_SOUTH": 304, "BTN_A": 304, "BTN_EAST": 305, "BTN_B": 305,
    "BTN_NORTH": 307, "BTN_X": 307, "BTN_WEST": 308, "BTN_Y": 308, "BTN_TL": 310, "BTN_TR": 311,
}
_JOY_BUTTONS = list(range(288, 300)) + [304, 305, 307, 308, 310, 311]

#: Default key and button -> switch number (or ``"stop"``) of evdev and joystick inputs.
DEFAULT_KEYMAP: dict[int, int | str] = {
    _KEYS["KEY_SPACE"]: 1, _KEYS["KEY_ENTER"]: 2, _KEYS["KEY_KPENTER"]: 2,
    **{_KEYS[f"KEY_{i}"]: i for i in range(1, 6)},
    _KEYS["KEY_TAB"]: 3, _KEYS["KEY_ESC"]: "stop",
    **{_KEYS[f"KEY_F{i}"]: i for i in range(1, 6)},
    _KEYS["BTN_LEFT"]: 1, _KEYS["BTN_RIGHT"]: 2, _KEYS["BTN_MIDDLE"]: 3,
    **{code: i + 1 for i, code in enumerate(_JOY_BUTTONS)},
}
#: Default LSL marker -> action: ``("press", n)``, ``("release", n)``, ``("stop", 0)``;
#: markers not listed start the task of that name.
DEFAULT_MARKERS: dict[str, tuple[str, int]] = {"press": ("press", 1), "release": ("release", 1),
                                               "stop": ("stop", 0)}


def _evdev():
    """python-evdev (the ``switch`` extra), or None when it is not installed."""
    try:
        import evdev
    except ImportError:
        return None
    return evdev


def key_code(name: str) -> int:
    """An evdev key or button code from its name (``KEY_SPACE``, ``BTN_0``...: python-evdev's
    ``ecodes``, or a built-in table of the usual ones without it) or number."""
    text = name.strip().upper()
    with contextlib.suppress(ValueError):
        return int(text, 0)
    ev = _evdev()
    if ev is not None and text.startswith(("KEY_", "BTN_")):
        code = ev.ecodes.ecodes.get(text)
        if isinstance(code, int):
            return code
    if text in _KEYS:
        return _KEYS[text]
    if text.startswith("BTN_") and text[4:].isdigit() and int(text[4:]) < 10:
        return 256 + int(text[4:])  # BTN_0 .. BTN_9
    raise InputError(f"unknown key or button {name!r} (use a name such as KEY_SPACE, KEY_F1, BTN_LEFT, "
                     "BTN_TRIGGER, or the evdev code as a number)")


def parse_keymap(entries: list[str] | None) -> dict[int, int | str]:
    """``["KEY_F1=3", "KEY_ESC=stop"]`` -> additions to :data:`DEFAULT_KEYMAP` (merged)."""
    out: dict[int, int | str] = dict(DEFAULT_KEYMAP)
    for e in entries or []:
        key, sep, action = e.partition("=")
        if not sep:
            raise InputError(f"key mapping {e!r}: expected KEY=SWITCH or KEY=stop, e.g. KEY_F1=3")
        code = key_code(key)
        a = action.strip().lower()
        if a == "stop":
            out[code] = "stop"
        elif a in ("none", "ignore", "off"):
            out.pop(code, None)
        else:
            try:
                n = int(a)
            except ValueError:
                raise InputError(f"key mapping {e!r}: {action!r} is neither a switch number nor "
                                 "'stop'") from None
            if not 1 <= n <= 16:
                raise InputError(f"key mapping {e!r}: switch numbers run from 1 to 16, got {n}")
            out[code] = n
    return out


def parse_markers(entries: list[str] | None) -> dict[str, tuple[str, int]]:
    """``["769=press", "770=release", "32770=stop", "go=task:reach"]`` -> marker actions."""
    out = dict(DEFAULT_MARKERS)
    for e in entries or []:
        marker, sep, action = e.partition("=")
        if not sep or not marker:
            raise InputError(f"marker mapping {e!r}: expected MARKER=ACTION (press[:N], release[:N], stop, "
                             "task:NAME)")
        a, _, arg = action.strip().partition(":")
        a = a.lower()
        if a in ("press", "release"):
            try:
                n = int(arg) if arg else 1
            except ValueError:
                raise InputError(f"marker mapping {e!r}: switch {arg!r} is not a number") from None
            out[marker] = (a, n)
        elif a == "stop":
            out[marker] = ("stop", 0)
        elif a == "task" and arg:
            out[marker] = ("task:" + arg, 0)
        else:
            raise InputError(f"marker mapping {e!r}: action {action!r} is not press[:N], release[:N], "
                             "stop or "
                             "task:NAME")
    return out


# --------------------------------------------------------------------------------------
class ScriptInput:
    """Events from a CSV file ``time_s,switch,event`` (see the module docstring)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = pathlib.Path(path)
        self.source = f"script:{self.path.name}"
        self.events = self._read()
        self._i = 0

    def _read(self) -> list[InputEvent]:
        p = self.path
        if not p.is_file():
            raise InputError(f"{p}: no such script file")
        out = []
        try:
            with open(p, newline="") as fh:
                rows = list(csv.reader(fh))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise InputError(f"{p}: cannot be read as CSV ({exc})") from None
        if not any(c.strip() for row in rows for c in row):
            raise InputError(f"{p}: the script file is empty; expected CSV lines time_s,switch,event "
                             "(a header, then e.g. 0.5,1,press)")
        last = -math.inf
        for n, row in enumerate(rows, 1):
            cells = [c.strip() for c in row]
            if not cells or not any(cells) or cells[0].startswith("#"):
                continue
            if n == 1 and cells[0].lower() in ("time_s", "time", "t"):
                continue
            if len(cells) != 3:
                raise InputError(f"{p}, line {n}: expected 3 fields time_s,switch,event, got {len(cells)}")
            try:
                t = float(cells[0])
            except ValueError:
                raise InputError(f"{p}, line {n}: time_s {cells[0]!r} is not a number") from None
            if not (math.isfinite(t) and t >= 0):
                raise InputError(f"{p}, line {n}: time_s must be a time from the session's start (>= 0), "
                                 f"got {t}")
            if t < last:
                raise InputError(f"{p}, line {n}: times must not decrease ({t} after {last})")
            last = t
            kind = cells[2].lower()
            if kind not in ("press", "release", "stop"):
                raise InputError(f"{p}, line {n}: event {cells[2]!r} is not 'press', 'release' or 'stop'")
            try:
                sw = int(cells[1])
            except ValueError:
                raise InputError(f"{p}, line {n}: switch {cells[1]!r} is not a whole number") from None
            if not (1 <= sw <= 16) and kind != "stop":
                raise InputError(f"{p}, line {n}: switch numbers run from 1 to 16, got {sw}")
            out.append(InputEvent(t, kind, sw, self.source, f"line {n}"))
        return out

    def open(self, clock) -> None:
        self._i = 0

    def poll(self, t: float):
        ev = self.events
        i = self._i
        if i >= len(ev) or ev[i].t > t:
            return ()
        j = i
        while j < len(ev) and ev[j].t <= t:
            j += 1
        self._i = j
        return ev[i:j]

    @property
    def exhausted(self) -> bool:
        return self._i >= len(self.events)

    def close(self) -> None:
        pass


class _Threaded:
    """A reader thread that queues events; :meth:`poll` takes them in the loop's thread."""

    source = "?"

    def __init__(self) -> None:
        self._q: collections.deque[InputEvent] = collections.deque()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.clock = None
        self.error: BaseException | None = None

    def open(self, clock) -> None:
        self.clock = clock
        self._stop.clear()
        self._thread = threading.Thread(target=self._guarded, name=f"falconlfd-input-{self.source}",
                                        daemon=True)
        self._thread.start()

    def _guarded(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # kept for the session to report; the thread ends
            self.error = exc

    def _run(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def _emit(self, ev: InputEvent) -> None:
        self._q.append(ev)

    def poll(self, t: float):
        q = self._q
        if not q:
            return ()
        out = []
        while q:
            out.append(q.popleft())
        return out

    def close(self) -> None:
        self._stop.set()
        th = self._thread
        if th is not None and th is not threading.current_thread():
            th.join(2.0)
        self._thread = None


# --------------------------------------------------------------------------------------
class KeyboardInput(_Threaded):
    """The terminal as a switch (see the module docstring).

    Parameters
    ----------
    fd : int, optional
        The terminal's file descriptor (default standard input).
    hold_timeout : float
        A held key counts as released this long after its last auto-repeat (s); longer
        than the terminal's repeat delay (typically 0.5 s).
    """

    source = "keyboard"
    KEYS: ClassVar[dict[str, int]] = {" ": 1, "\n": 1, "\r": 1, "1": 1, "2": 2, "3": 3, "4": 4, "5": 5}

    def __init__(self, fd: int | None = None, hold_timeout: float = 0.6) -> None:
        super().__init__()
        self.fd = 0 if fd is None else fd
        self.hold_timeout = float(hold_timeout)
        self._saved = None

    def open(self, clock) -> None:
        with contextlib.suppress(Exception):
            import termios
            import tty

            if os.isatty(self.fd):
                self._saved = termios.tcgetattr(self.fd)
                tty.setcbreak(self.fd)
        super().open(clock)

    def close(self) -> None:
        super().close()
        if self._saved is not None:
            import termios

            with contextlib.suppress(Exception):
                termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None

    def _run(self) -> None:
        held: str | None = None
        last = 0.0
        clock = self.clock
        while not self._stop.is_set():
            r, _, _ = select.select([self.fd], [], [], 0.05)
            now = time.monotonic()
            if held is not None and now - last >= self.hold_timeout:
                self._emit(InputEvent(clock.from_monotonic(last + 0.05), "release", self.KEYS[held],
                                      self.source, repr(held)))
                held = None
            if not r:
                continue
            data = os.read(self.fd, 64)
            if not data:
                return
            for ch in data.decode(errors="replace"):
                t = clock.from_monotonic(now)
                if ch in ("s", "S", "\x1b"):
                    self._emit(InputEvent(t, "stop", 0, self.source, repr(ch)))
                elif ch in ("q", "Q"):
                    self._emit(InputEvent(t, "quit", 0, self.source, repr(ch)))
                elif ch in self.KEYS:
                    if held == ch or (held in ("\n", "\r") and ch in ("\n", "\r")):
                        self._emit(InputEvent(t, "press", self.KEYS[ch], self.source, repr(ch), repeat=True))
                    else:
                        if held is not None:
                            self._emit(InputEvent(t, "release", self.KEYS[held], self.source, repr(held)))
                        self._emit(InputEvent(t, "press", self.KEYS[ch], self.source, repr(ch)))
                        held = ch
                    last = now


# --------------------------------------------------------------------------------------
class EvdevDecoder:
    """Decodes ``struct input_event`` records into switch events (pure, no device).

    Parameters
    ----------
    keymap : dict
        Key or button code -> switch number or ``"stop"``.
    source : str
    clock : callable, optional
        Maps an event's ``timeval`` (CLOCK_REALTIME, s) to session time.
    """

    def __init__(self, keymap: dict[int, int | str] | None = None, source: str = "evdev", clock=None) -> None:
        self.keymap = dict(DEFAULT_KEYMAP if keymap is None else keymap)
        self.source = source
        self.clock = clock or (lambda t: t)
        self._buf = b""

    def feed(self, data: bytes) -> list[InputEvent]:
        """Events in raw ``struct input_event`` records ``data`` (any number of bytes; a
        partial record waits for the rest): the fallback without python-evdev."""
        buf = self._buf + data
        n = len(buf) // INPUT_EVENT.size
        out = self.decode(INPUT_EVENT.iter_unpack(buf[: n * INPUT_EVENT.size]))
        self._buf = buf[n * INPUT_EVENT.size:]
        return out

    def decode(self, events) -> list[InputEvent]:
        """Switch events from ``(sec, usec, type, code, value)`` tuples (python-evdev's
        ``InputEvent`` fields, or unpacked records)."""
        out = []
        for sec, usec, etype, code, value in events:
            if etype != EV_KEY:
                continue  # EV_SYN, EV_MSC (scan codes), EV_REL... carry no switch edges
            action = self.keymap.get(code)
            if action is None:
                continue
            t = self.clock(sec + usec * 1e-6)
            detail = f"code {code}"
            if action == "stop":
                if value == 1:
                    out.append(InputEvent(t, "stop", 0, self.source, detail))
                continue
            if value == 1:
                out.append(InputEvent(t, "press", int(action), self.source, detail))
            elif value == 0:
                out.append(InputEvent(t, "release", int(action), self.source, detail))
            elif value == 2:
                out.append(InputEvent(t, "press", int(action), self.source, detail, repeat=True))
        return out


_SYSFS = "/sys/class/input"


def list_evdev(root: str = _SYSFS, dev: str = "/dev/input") -> list[tuple[str, str, set[int]]]:
    """``(device path, name, key codes)`` of every evdev device the kernel lists (``root``
    the sysfs class directory, ``dev`` where the device nodes are). The devices this user
    may open are listed by python-evdev (``list_devices``, ``InputDevice.name`` and
    ``capabilities``); the others (no permission, or without python-evdev) from sysfs."""
    out = _sysfs_evdev(root, dev)
    ev = _evdev()
    if ev is None or root != _SYSFS:
        return out
    seen: dict[str, tuple[str, set[int]]] = {}
    for path in ev.list_devices(dev):
        try:
            d = ev.InputDevice(path)
        except OSError:
            continue
        try:
            seen[path] = (d.name, set(d.capabilities().get(EV_KEY, [])))
        finally:
            d.close()
    listed = [(p, *seen.pop(p)) if p in seen else (p, n, k) for p, n, k in out]
    return listed + [(p, n, k) for p, (n, k) in sorted(seen.items())]


def _sysfs_evdev(root: str, dev: str) -> list[tuple[str, str, set[int]]]:
    out: list[tuple[str, str, set[int]]] = []
    base = pathlib.Path(root)
    if not base.is_dir():
        return out
    for ev in sorted(base.glob("event*"), key=lambda p: int(p.name[5:]) if p.name[5:].isdigit() else 0):
        try:
            name = (ev / "device" / "name").read_text().strip()
        except OSError:
            continue
        keys: set[int] = set()
        with contextlib.suppress(OSError, ValueError):
            words = (ev / "device" / "capabilities" / "key").read_text().split()
            for i, w in enumerate(reversed(words)):
                v = int(w, 16)
                for b in range(64):
                    if v >> b & 1:
                        keys.add(64 * i + b)
        out.append((f"{dev}/{ev.name}", name, keys))
    return out


def find_evdev(spec: str, *, joystick: bool = False, root: str = _SYSFS,
               dev: str = "/dev/input") -> tuple[str, str]:
    """``(path, name)`` of the device at path ``spec`` or whose name contains ``spec``; with
    ``joystick``, ``spec`` is the index among devices that have joystick buttons."""
    devices = list_evdev(root, dev)
    if joystick:
        joys = [d for d in devices if d[2] & set(_JOY_BUTTONS)]
        n = int(spec or 0)
        if n >= len(joys):
            have = ", ".join(f"{i}: {d[1]}" for i, d in enumerate(joys)) or "none"
            raise InputError(f"joystick {n} not found (joysticks seen by the kernel: {have})")
        return joys[n][0], joys[n][1]
    if "/" in spec:
        if not os.path.exists(spec):
            raise InputError(f"{spec}: no such input device")
        name = next((d[1] for d in devices if d[0] == spec), spec)
        return spec, name
    hits = [d for d in devices if d[1] == spec] or [d for d in devices if spec.lower() in d[1].lower()]
    if not hits:
        have = "; ".join(f"{d[0]}: {d[1]}" for d in devices) or "none visible"
        raise InputError(f"no input device named {spec!r} (devices: {have}); is the switch interface "
                         "plugged in, and may this user read /dev/input (group 'input')?")
    if len(hits) > 1 and hits[0][1] != spec:
        names = "; ".join(f"{d[0]}: {d[1]}" for d in hits)
        raise InputError(f"{spec!r} matches several input devices ({names}): give the path or the full name")
    return hits[0][0], hits[0][1]


class EvdevInput(_Threaded):
    """A Linux evdev device read directly (see the module docstring).

    Parameters
    ----------
    spec : str
        Device path (``/dev/input/event3``, also a FIFO of raw records) or name.
    keymap : dict, optional
        Code -> switch or ``"stop"`` (default :data:`DEFAULT_KEYMAP`).
    joystick : bool
        ``spec`` is a joystick index.
    grab : bool
        Take the device for this session (``EVIOCGRAB``): its keys then reach no other program.
    """

    def __init__(self, spec: str, keymap: dict[int, int | str] | None = None, *, joystick: bool = False,
                 grab: bool = False, root: str = _SYSFS, dev: str = "/dev/input") -> None:
        super().__init__()
        self.path, self.name = find_evdev(spec, joystick=joystick, root=root, dev=dev)
        self.source = f"{'joystick' if joystick else 'evdev'}:{self.path}"
        self.grab = grab
        self.decoder = EvdevDecoder(keymap, self.source)
        self._dev = None  # python-evdev's InputDevice, for a real device node
        ev = _evdev()
        try:
            if ev is not None and stat.S_ISCHR(os.stat(self.path).st_mode):
                self._dev = ev.InputDevice(self.path)
                self._fd = self._dev.fd
            else:  # a FIFO of raw records, or no python-evdev: the record parser
                self._fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
        except PermissionError:
            raise InputError(f"{self.path}: permission denied; add the user to the 'input' group or use a "
                             "udev rule for the switch interface (see docs/play.md)") from None
        except OSError as exc:
            raise InputError(f"{self.path}: cannot be opened ({exc.strerror})") from None

    def open(self, clock) -> None:
        offset = time.time() - time.monotonic()  # input_event times are CLOCK_REALTIME
        self.decoder.clock = lambda t: clock.from_monotonic(t - offset)
        if self.grab:
            with contextlib.suppress(OSError):
                if self._dev is not None:
                    self._dev.grab()
                else:
                    import fcntl

                    fcntl.ioctl(self._fd, EVIOCGRAB, 1)
        super().open(clock)

    def _run(self) -> None:
        fd = self._fd
        dev = self._dev
        while not self._stop.is_set():
            r, _, _ = select.select([fd], [], [], 0.05)
            if not r:
                continue
            if dev is not None:
                try:
                    got = [(e.sec, e.usec, e.type, e.code, e.value) for e in dev.read()]
                except BlockingIOError:
                    continue
                except OSError as exc:
                    raise InputError(f"{self.path}: the input device failed ({exc.strerror}); "
                                     "unplugged?") from None
                for ev in self.decoder.decode(got):
                    self._emit(ev)
                continue
            try:
                data = os.read(fd, INPUT_EVENT.size * 64)
            except BlockingIOError:
                continue
            except OSError as exc:
                raise InputError(f"{self.path}: the input device failed ({exc.strerror}); "
                                 "unplugged?") from None
            if not data:  # a FIFO without a writer
                time.sleep(0.02)
                continue
            for ev in self.decoder.feed(data):
                self._emit(ev)

    def close(self) -> None:
        super().close()
        fd, self._fd = self._fd, -1
        dev, self._dev = self._dev, None
        if dev is not None:
            with contextlib.suppress(OSError):
                dev.close()  # also ends a grab
        elif fd >= 0:
            with contextlib.suppress(OSError):
                os.close(fd)


# --------------------------------------------------------------------------------------
class LslInput(_Threaded):
    """An LSL Markers stream (see the module docstring).

    Parameters
    ----------
    spec : str
        The stream's name, or ``type=TYPE`` (e.g. ``type=Markers``).
    markers : dict, optional
        Marker -> action (default :data:`DEFAULT_MARKERS`).
    timeout : float
        How long to look for the stream (s).
    """

    def __init__(self, spec: str, markers: dict[str, tuple[str, int]] | None = None, *,
                 timeout: float = 10.0) -> None:
        super().__init__()
        try:
            import pylsl
        except ImportError:
            raise InputError("LSL input needs pylsl: pip install 'falconlfd[lsl]'") from None
        self._pylsl = pylsl
        prop, value = ("type", spec[5:]) if spec.startswith("type=") else ("name", spec)
        if not value:
            raise InputError("lsl input: give a stream name (lsl:NAME) or type (lsl:type=Markers)")
        found = pylsl.resolve_byprop(prop, value, 1, timeout)
        if not found:
            raise InputError(f"no LSL stream with {prop} {value!r} found within {timeout:g} s (is the BCI or "
                             "the marker program running and on this network?)")
        self.info = found[0]
        self.name = self.info.name()
        self.source = f"lsl:{self.name}"
        self.markers = dict(DEFAULT_MARKERS if markers is None else markers)
        self.inlet = pylsl.StreamInlet(self.info, max_buflen=60)
        self.inlet.open_stream(timeout=timeout)
        self.offset = self.inlet.time_correction(timeout=timeout)

    def _run(self) -> None:
        inlet = self.inlet
        clock = self.clock
        offset = self.offset
        t_corr = time.monotonic()
        # pylsl.local_clock() is the monotonic clock of time.monotonic(); check it once
        mono_minus_lsl = time.monotonic() - self._pylsl.local_clock()
        while not self._stop.is_set():
            sample, ts = inlet.pull_sample(timeout=0.1)
            if time.monotonic() - t_corr > 5.0:
                with contextlib.suppress(Exception):
                    offset = inlet.time_correction(timeout=0.5)
                t_corr = time.monotonic()
            if sample is None:
                continue
            marker = str(sample[0]).strip()
            t = clock.from_monotonic(ts + offset + mono_minus_lsl)
            action, n = self.markers.get(marker, ("task:" + marker, 0))
            if action == "stop":
                self._emit(InputEvent(t, "stop", 0, self.source, marker, bci=True))
            elif action in ("press", "release"):
                self._emit(InputEvent(t, action, n, self.source, marker, bci=True))
            else:
                self._emit(InputEvent(t, "task", 0, self.source, action[5:], bci=True))

    def close(self) -> None:
        super().close()
        with contextlib.suppress(Exception):
            self.inlet.close_stream()


# --------------------------------------------------------------------------------------
def parse_input(spec: str, *, keymap: dict | None = None, markers: dict | None = None,
                grab: bool = False, lsl_timeout: float = 10.0):
    """An input adapter from an ``--input`` spec (see the module docstring)."""
    kind, _, arg = spec.partition(":")
    kind = kind.strip().lower()
    if kind == "script":
        if not arg:
            raise InputError("script input: give the file, e.g. --input script:EVENTS.csv")
        return ScriptInput(arg)
    if kind == "keyboard":
        return KeyboardInput()
    if kind == "evdev":
        if not arg:
            raise InputError("evdev input: give a device path or name, e.g. --input evdev:/dev/input/event5")
        return EvdevInput(arg, keymap, grab=grab)
    if kind == "joystick":
        if arg and not arg.isdigit():
            raise InputError(f"joystick input: {arg!r} is not a joystick number (joystick:0, joystick:1...)")
        return EvdevInput(arg or "0", keymap, joystick=True, grab=grab)
    if kind == "lsl":
        return LslInput(arg, markers, timeout=lsl_timeout)
    raise InputError(f"unknown input {spec!r}: expected keyboard, evdev:PATH_OR_NAME, joystick[:N], "
                     "lsl:STREAM_NAME or script:FILE")
