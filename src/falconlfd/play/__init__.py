"""Play sessions: a child triggers, with whatever action they can, the movements a helper
demonstrated; the helper changes tasks and toys as play changes.

Data through a session::

    switch or BCI -> input adapter -> events -> filters -> mode -> engine -> loop
                                                                     \\-> session log, published state

Modules
-------
``events``      the records that flow (:class:`InputEvent`, :class:`Decision`, :class:`Command`)
``inputs``      adapters: ``script:``, ``keyboard``, ``evdev:``, ``joystick:``, ``lsl:``
``filters``     acceptance, release lock-out, debounce, BCI refractory (pure, fake-clock tested)
``modes``       momentary, latched, timed, scan, step-scan (pure state machines)
``engine``      :class:`PlayEngine`, the program the loop runs for the whole session
``session``     :class:`PlaySession`, the API the CLI and the helper's app both use
``sessionlog``  the crash-safe HDF5 session log and its summary

The API for front ends is :class:`PlaySession` (see :mod:`falconlfd.play.session` for its
methods and the messages it publishes); nothing else should be needed to drive a session.
"""

from __future__ import annotations

from .engine import Item, PlayEngine, SessionClock, led_for_item
from .events import Command, Decision, InputEvent
from .filters import FilterBank, FilterSettings, SwitchFilter
from .modes import MODES, make_mode
from .session import DEVICES, PlaySession, Subscription, load_items
from .sessionlog import SessionLog, load_session_log, summarize

__all__ = [
    "PlaySession", "Subscription", "load_items", "DEVICES", "MODES", "make_mode", "Item", "PlayEngine",
    "SessionClock", "led_for_item", "InputEvent", "Decision", "Command", "FilterSettings", "FilterBank",
    "SwitchFilter", "SessionLog", "load_session_log", "summarize",
]
