"""What flows through a play session: input events, the filters' and modes' decisions, and
the commands a mode gives the engine. Small frozen records, made only when something happens.

Times are *session time*: seconds from the session's first loop cycle (the loop's time,
virtual on the simulator in a test, wall-clock time in a real session).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["InputEvent", "Decision", "Command", "EVENT_KINDS", "COMMAND_KINDS"]

#: Kinds of input events: a switch edge; ``stop`` (the separate stop: always obeyed);
#: ``task`` (start the task named in ``detail``, e.g. an LSL marker); ``pause``,
#: ``resume``, ``select`` (a helper's app: select item number ``switch``); ``quit`` (end the
#: session once at rest).
EVENT_KINDS = ("press", "release", "stop", "task", "pause", "resume", "select", "quit")
#: Kinds of commands a mode gives the engine.
COMMAND_KINDS = ("start", "pause", "resume", "stop", "highlight")


@dataclass(frozen=True, slots=True)
class InputEvent:
    """One event from an input adapter.

    Attributes
    ----------
    t : float
        Session time (s) the event happened (the adapter maps its own clock).
    kind : str
        One of :data:`EVENT_KINDS`.
    switch : int
        Switch number from 1 for ``press``/``release`` (0 otherwise; the item number for
        ``select``).
    source : str
        Which input: ``"script"``, ``"keyboard"``, ``"evdev:/dev/input/event3"``,
        ``"lsl:openvibeMarkers"``, ``"app"``...
    detail : str
        The raw key, button or marker; the task name for ``task``.
    repeat : bool
        A key auto-repeat (never counts as a press).
    bci : bool
        From a BCI or another program (the refractory time applies).
    """

    t: float
    kind: str
    switch: int = 0
    source: str = ""
    detail: str = ""
    repeat: bool = False
    bci: bool = False

    def describe(self) -> str:
        what = f"switch {self.switch} {self.kind}" if self.kind in ("press", "release") else self.kind
        if self.detail:
            what += f" ({self.detail})"
        return f"{what} from {self.source or '?'} at {self.t:.3f} s"


@dataclass(frozen=True, slots=True)
class Decision:
    """What became of an input event: accepted or not, and why (logged for every event).

    Attributes
    ----------
    event : InputEvent
    accepted : bool
        Passed the filters (an accepted event can still have no effect: see ``reason``).
    reason : str
        ``"accepted"``, ``"autorepeat"``, ``"debounce"``, ``"lockout"``, ``"refractory"``,
        ``"too short"``, ``"already pressed"``, ``"not pressed"``; then the mode's or the
        engine's outcome such as ``"start: reach"``, ``"pause"``, ``"ignored: moving"``.
    t : float
        Session time of the decision (later than ``event.t`` for the acceptance time).
    """

    event: InputEvent
    accepted: bool
    reason: str
    t: float


@dataclass(frozen=True, slots=True)
class Command:
    """An order from a mode to the engine.

    Attributes
    ----------
    kind : str
        One of :data:`COMMAND_KINDS`.
    item : int
        The item (task or segment) to start or highlight; -1 otherwise.
    cause : str
        Why (logged with the task's start or stop).
    """

    kind: str
    item: int = -1
    cause: str = ""
