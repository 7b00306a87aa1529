"""Access modes: pure state machines of (filtered) input events and time.

A mode turns counted switch events into :class:`~falconlfd.play.events.Command` s for the
engine, knowing only what the engine tells it: its status (``"starting"``: settling at
the session's start, ``"ready"``: at rest and holding, ``"moving"``, ``"paused"``,
``"stopping"``) and when a task's motion ended. It
never sees a clock of its own: every call carries the session time, so a mode is tested
on a fake clock with no device.

Modes (PLAY.md: switch-adapted toys and scanning)
-------------------------------------------------
``momentary``
    Hold to run: a press starts the current item (or resumes it), a release pauses it
    (the engine ramps the time scale to zero within the stop time and holds).
``latched``
    A press starts; the next press pauses as a release does in momentary; the next
    resumes. Releases do nothing.
``timed``
    A press runs the item to its end; presses meanwhile are ignored.
``scan``
    Single-switch automatic scanning: the items are highlighted in turn every
    ``scan_interval`` s; a press selects the highlighted one (which then runs as in
    timed); after ``scan_rounds`` rounds with no choice the scan stops, and a press
    starts it again.
``step-scan``
    Two-switch step scanning: switch ``step_switch`` moves the highlight, switch
    ``select_switch`` runs the highlighted item.

In every mode a press while a task moves never queues another task; the separate stop is
the engine's (it always stops, whatever the mode); after a task completes, the sequential
modes move on to the next item.
"""

from __future__ import annotations

import math

from ..errors import InputError
from .events import Command, InputEvent

__all__ = ["Mode", "Momentary", "Latched", "Timed", "Scan", "StepScan", "make_mode", "MODES"]

MODES = ("momentary", "latched", "timed", "scan", "step-scan")


class Mode:
    """Base: the item sequence and what every mode shares.

    Parameters
    ----------
    n_items : int
        How many items (tasks or segments) the session plays.
    """

    name = "mode"

    def __init__(self, n_items: int) -> None:
        if not (isinstance(n_items, int) and n_items >= 1):
            raise InputError(f"a mode needs at least one item, got {n_items!r}")
        self.n_items = n_items
        self.item = 0  # the item the next start plays
        self.highlighted: int | None = None

    # -- what the engine calls ----------------------------------------------------------
    def event(self, ev: InputEvent, status: str, t: float) -> tuple[list[Command], str]:
        """Commands for a counted event and the reason logged with it."""
        return [], "ignored"

    def tick(self, t: float, status: str) -> list[Command]:
        """Commands the passing of time gives (scanning)."""
        return []

    def ended(self, t: float, item: int, completed: bool) -> list[Command]:
        """A task's motion ended (``completed`` False: stopped). Move on after completion."""
        if completed:
            self.item = (item + 1) % self.n_items
        return []

    def select(self, item: int, t: float) -> list[Command]:
        """The helper chose the next item."""
        self._check_item(item)
        self.item = item
        return []

    def _check_item(self, item: int) -> None:
        if not (isinstance(item, int) and 0 <= item < self.n_items):
            raise InputError(f"item {item!r} is not one of 0..{self.n_items - 1}")

    def _busy(self, status: str) -> str:
        if status == "starting":
            return "ignored: starting (the robot settles before the first task)"
        return f"ignored: {status} (a press during motion never queues a task)"


class Momentary(Mode):
    """Hold to run: motion goes on while any switch is held (several switches may share it)."""

    name = "momentary"

    def __init__(self, n_items: int) -> None:
        super().__init__(n_items)
        self.held: set[int] = set()

    def event(self, ev, status, t):
        if ev.kind == "press":
            self.held.add(ev.switch)
            if status == "ready":
                return [Command("start", self.item, f"press of switch {ev.switch}")], "start"
            if status == "paused":
                return [Command("resume", cause=f"press of switch {ev.switch}")], "resume"
            return [], self._busy(status)
        if ev.kind == "release":
            self.held.discard(ev.switch)
            if self.held:
                return [], f"ignored: switch {min(self.held)} still held"
            if status == "moving":
                return [Command("pause", cause=f"release of switch {ev.switch}")], "pause"
            return [], f"ignored: {status}"
        return [], "ignored"


class Latched(Mode):
    name = "latched"

    def event(self, ev, status, t):
        if ev.kind == "release":
            return [], "ignored: latched (releases do nothing)"
        if ev.kind != "press":
            return [], "ignored"
        if status == "ready":
            return [Command("start", self.item, f"press of switch {ev.switch}")], "start"
        if status == "moving":
            return [Command("pause", cause=f"press of switch {ev.switch} (latched off)")], "pause"
        if status == "paused":
            return [Command("resume", cause=f"press of switch {ev.switch}")], "resume"
        return [], f"ignored: {status}"


class Timed(Mode):
    name = "timed"

    def event(self, ev, status, t):
        if ev.kind == "release":
            return [], "ignored: timed (runs to its end)"
        if ev.kind != "press":
            return [], "ignored"
        if status == "ready":
            return [Command("start", self.item, f"press of switch {ev.switch}")], "start"
        return [], self._busy(status)


class Scan(Mode):
    """Single-switch automatic scanning (see the module docstring)."""

    name = "scan"

    def __init__(self, n_items: int, scan_interval: float = 1.0, scan_rounds: int = 3) -> None:
        super().__init__(n_items)
        if not (math.isfinite(scan_interval) and 0.2 <= scan_interval <= 30.0):
            raise InputError(f"scan interval must be between 0.2 and 30 s, got {scan_interval!r}")
        if not (isinstance(scan_rounds, int) and scan_rounds >= 1):
            raise InputError(f"scan rounds must be a whole number from 1, got {scan_rounds!r}")
        self.scan_interval = float(scan_interval)
        self.scan_rounds = scan_rounds
        self.scanning = True
        self._next = math.nan  # time of the next step (set at the first tick when ready)
        self._steps = 0

    def _restart(self, t: float, first: int) -> list[Command]:
        self.scanning = True
        self.highlighted = first % self.n_items
        self._steps = 0
        self._next = t + self.scan_interval
        return [Command("highlight", self.highlighted, "scan")]

    def tick(self, t, status):
        if status != "ready" or not self.scanning:
            return []
        if self.highlighted is None or self._next != self._next:
            return self._restart(t, self.item)
        out = []
        while t >= self._next:
            self._steps += 1
            if self._steps >= self.scan_rounds * self.n_items:
                self.scanning = False
                self.highlighted = None
                self._next = math.nan
                return [*out, Command("highlight", -1, f"scan stopped after {self.scan_rounds} rounds")]
            self.highlighted = (self.highlighted + 1) % self.n_items
            self._next += self.scan_interval
            out.append(Command("highlight", self.highlighted, "scan"))
        return out

    def event(self, ev, status, t):
        if ev.kind == "release":
            return [], "ignored: scan (a press selects)"
        if ev.kind != "press":
            return [], "ignored"
        if status != "ready":
            return [], self._busy(status)
        if not self.scanning or self.highlighted is None:
            return self._restart(t, self.item), "scan restarted"
        item = self.highlighted
        self.highlighted = None
        self._next = math.nan
        return [Command("start", item, f"scan selection by switch {ev.switch}")], f"select item {item}"

    def ended(self, t, item, completed):
        super().ended(t, item, completed)
        self.scanning = True  # the scan starts again (from the next item) at the next tick
        self.highlighted = None
        self._next = math.nan
        return []

    def select(self, item, t):
        super().select(item, t)
        return self._restart(t, item)


class StepScan(Mode):
    """Two-switch step scanning (see the module docstring)."""

    name = "step-scan"

    def __init__(self, n_items: int, step_switch: int = 1, select_switch: int = 2) -> None:
        super().__init__(n_items)
        if step_switch == select_switch:
            raise InputError(f"step scanning needs two different switches, got {step_switch} twice")
        self.step_switch = step_switch
        self.select_switch = select_switch
        self.highlighted = 0
        self._announced = False

    def tick(self, t, status):
        if not self._announced and status == "ready":
            self._announced = True
            return [Command("highlight", self.highlighted, "step scan")]
        return []

    def event(self, ev, status, t):
        if ev.kind == "release":
            return [], "ignored: step scan (presses step and select)"
        if ev.kind != "press":
            return [], "ignored"
        if status != "ready":
            return [], self._busy(status)
        if ev.switch == self.step_switch:
            self.highlighted = (self.highlighted + 1) % self.n_items
            return [Command("highlight", self.highlighted, "step")], f"step to item {self.highlighted}"
        if ev.switch == self.select_switch:
            return ([Command("start", self.highlighted, f"step-scan selection by switch {ev.switch}")],
                    f"select item {self.highlighted}")
        return [], f"ignored: switch {ev.switch} is neither the step ({self.step_switch}) nor the select " \
                   f"({self.select_switch}) switch"

    def ended(self, t, item, completed):
        super().ended(t, item, completed)
        self.highlighted = self.item
        self._announced = False
        return []

    def select(self, item, t):
        super().select(item, t)
        self.highlighted = item
        return [Command("highlight", item, "selected by the helper")]


def make_mode(name: str, n_items: int, *, scan_interval: float = 1.0, scan_rounds: int = 3,
              step_switch: int = 1, select_switch: int = 2) -> Mode:
    """A mode by name (one of :data:`MODES`)."""
    if name == "momentary":
        return Momentary(n_items)
    if name == "latched":
        return Latched(n_items)
    if name == "timed":
        return Timed(n_items)
    if name == "scan":
        return Scan(n_items, scan_interval, scan_rounds)
    if name in ("step-scan", "step_scan", "stepscan"):
        return StepScan(n_items, step_switch, select_switch)
    raise InputError(f"unknown mode {name!r}; choose one of {', '.join(MODES)}")
