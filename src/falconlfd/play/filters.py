"""Timing filters per switch: acceptance, release lock-out, debounce, BCI refractory.

The conventions of switch access (Saltillo scan timing, Apple Switch Control; see
PLAY.md): a press counts only after being held for the *acceptance* time; after a
counted release, presses within the *lock-out* time are ignored (double hits from a
spasm); edges within the *debounce* time of the previous edge are contact bounce; a BCI
(or any program's) press within the *refractory* time of the previous counted one is
ignored (asynchronous BCIs give false positives). Key auto-repeat never counts.

A :class:`SwitchFilter` is a pure state machine of events and time: :meth:`~SwitchFilter.feed`
takes an event, :meth:`~SwitchFilter.tick` the passing of time (an acceptance time
completing, a bounce settling); both return the decisions, in time order, every event
getting exactly one. A release of a counted press always passes (after the debounce), so
that letting go always stops a hold-to-run motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InputError
from .events import Decision, InputEvent

__all__ = ["FilterSettings", "SwitchFilter", "FilterBank"]


@dataclass(frozen=True)
class FilterSettings:
    """Filter times of one switch (s); 0 disables a filter.

    Attributes
    ----------
    acceptance : float
        A press counts once held this long (typical 0.25-0.5 s for a child with spasms).
    lockout : float
        Presses within this time after a counted release are ignored (about 1 s).
    debounce : float
        Edges within this time after the previous edge are bounce (up to 0.4 s).
    refractory : float
        BCI events within this time after a counted one are ignored.
    """

    acceptance: float = 0.0
    lockout: float = 0.0
    debounce: float = 0.0
    refractory: float = 0.0

    def __post_init__(self) -> None:
        for name in ("acceptance", "lockout", "debounce", "refractory"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0.0 <= v <= 60.0):
                raise InputError(f"filter {name} must be a time between 0 and 60 s, got {v!r}")

    def as_dict(self) -> dict[str, float]:
        return {"acceptance": self.acceptance, "lockout": self.lockout, "debounce": self.debounce,
                "refractory": self.refractory}


class SwitchFilter:
    """The filters of one switch (see the module docstring)."""

    def __init__(self, settings: FilterSettings | None = None) -> None:
        self.settings = settings or FilterSettings()
        self.raw = False  # the switch as last reported (after repeats are dropped)
        self.down = False  # the switch as counted
        self._last_edge = -math.inf  # last raw edge outside a bounce
        self._pending: InputEvent | None = None  # press waiting for its acceptance time
        self._last_release = -math.inf
        self._last_bci = -math.inf
        self._bounced: InputEvent | None = None  # the last edge ignored as bounce

    @property
    def pending(self) -> bool:
        return self._pending is not None or self._bounced is not None

    def feed(self, ev: InputEvent) -> list[Decision]:
        """Decisions caused by ``ev`` (and by the time up to ``ev.t``)."""
        out = self.tick(ev.t)
        s = self.settings
        t = ev.t
        if ev.kind not in ("press", "release"):
            if ev.bci and ev.kind == "task" and s.refractory and t - self._last_bci < s.refractory:
                return [*out, Decision(ev, False, "refractory", t)]
            if ev.bci and ev.kind == "task":
                self._last_bci = t
            return [*out, Decision(ev, True, "accepted", t)]
        if ev.repeat:
            return [*out, Decision(ev, False, "autorepeat", t)]
        want = ev.kind == "press"
        if want == self.raw:
            return [*out, Decision(ev, False, "already pressed" if want else "not pressed", t)]
        self.raw = want
        if s.debounce and t - self._last_edge < s.debounce:
            self._bounced = ev  # settled (or undone) by a later edge or by tick()
            return [*out, Decision(ev, False, "debounce", t)]
        self._bounced = None
        self._last_edge = t
        return out + self._edge(ev, t)

    def _edge(self, ev: InputEvent, t: float) -> list[Decision]:
        s = self.settings
        if ev.kind == "press":
            if self.down:
                return [Decision(ev, False, "already pressed", t)]
            if s.lockout and t - self._last_release < s.lockout:
                return [Decision(ev, False, "lockout", t)]
            if ev.bci and s.refractory and t - self._last_bci < s.refractory:
                return [Decision(ev, False, "refractory", t)]
            if s.acceptance:
                self._pending = ev
                return []
            return self._count_press(ev, t)
        # release
        if self._pending is not None:
            p, self._pending = self._pending, None
            return [Decision(p, False, "too short", t),
                    Decision(ev, False, "not counted (press too short)", t)]
        if not self.down:
            return [Decision(ev, False, "not pressed", t)]
        self.down = False
        self._last_release = t
        return [Decision(ev, True, "accepted", t)]

    def _count_press(self, ev: InputEvent, t: float) -> list[Decision]:
        self.down = True
        if ev.bci:
            self._last_bci = t
        return [Decision(ev, True, "accepted", t)]

    def tick(self, t: float) -> list[Decision]:
        """Decisions that the passing of time up to ``t`` makes (in time order)."""
        out: list[Decision] = []
        s = self.settings
        b = self._bounced
        if b is not None and t - self._last_edge >= s.debounce:
            self._bounced = None
            at = self._last_edge + s.debounce
            if self.raw != (self.down or self._pending is not None):
                # the switch settled in the state of the ignored edge: take that edge now
                settled = InputEvent(at, b.kind, b.switch, b.source, "settled after bounce", False, b.bci)
                self._last_edge = at
                out += self._edge(settled, at)
        p = self._pending
        if p is not None and t - p.t >= s.acceptance:
            self._pending = None
            out += self._count_press(p, p.t + s.acceptance)
        return out


class FilterBank:
    """One :class:`SwitchFilter` per switch, made on first use with the settings of that
    switch (``per_switch``) or the default ones; ``bci`` settings for events from a BCI."""

    def __init__(self, default: FilterSettings | None = None,
                 per_switch: dict[int, FilterSettings] | None = None,
                 bci: FilterSettings | None = None) -> None:
        self.default = default or FilterSettings()
        self.per_switch = dict(per_switch or {})
        self.bci = bci or FilterSettings(refractory=1.5)
        self._filters: dict[tuple[int, bool], SwitchFilter] = {}

    def _filter(self, switch: int, bci: bool) -> SwitchFilter:
        key = (switch, bci)
        f = self._filters.get(key)
        if f is None:
            f = SwitchFilter(self.bci if bci else self.per_switch.get(switch, self.default))
            self._filters[key] = f
        return f

    def feed(self, ev: InputEvent) -> list[Decision]:
        if ev.kind in ("press", "release", "task"):
            return self._filter(ev.switch, ev.bci).feed(ev)
        return [Decision(ev, True, "accepted", ev.t)]  # stop, pause, resume, select, quit: never filtered

    def tick(self, t: float) -> list[Decision]:
        out: list[Decision] = []
        for f in self._filters.values():
            if f.pending:
                out += f.tick(t)
        return out

    @property
    def pending(self) -> bool:
        """Whether an event still waits for a decision (its acceptance time, a bounce)."""
        return any(f.pending for f in self._filters.values())

    def held(self, switch: int) -> bool:
        """Whether ``switch`` is counted as held (by any of its filters)."""
        return any(f.down for (s, _), f in self._filters.items() if s == switch)

    def describe(self) -> dict:
        return {"default": self.default.as_dict(), "bci": self.bci.as_dict(),
                "per_switch": {str(k): v.as_dict() for k, v in self.per_switch.items()}}
