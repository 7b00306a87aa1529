r"""Clocks: where every deadline, watchdog and pacer of the package reads the time.

Only the loop owns time, and the time it owns comes from a clock that can be injected
(STYLE.md). The driver's reply deadlines (:class:`falconlfd.device.FalconDevice`), the
emulated Falcon's wire delays, the loop's pacer and the safety layer's watchdog and
heartbeat all take a ``clock``; tests hand them one :class:`FakeClock`, so timing
behaviour (a late cycle, a missed deadline, a stalled link) is tested exactly, on any
machine, loaded or not.

A clock has three methods:

============================  ==========================================================
``now()``                     monotonic time in seconds (float)
``now_ns()``                  the same in integer nanoseconds
``sleep_until_ns(t, spin)``   return at ``now_ns() >= t``: sleep until ``spin`` ns
                              before ``t``, then busy-wait (the real clock); jump to
                              ``t`` (the fake clock)
``sleep(seconds)``            wait that long (a silent wire waiting for its timeout)
============================  ==========================================================

:data:`SYSTEM_CLOCK` is the real one (``time.perf_counter_ns``); :class:`FakeClock` moves
only when something sleeps on it or a test calls :meth:`FakeClock.advance`.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "SystemClock", "FakeClock", "SYSTEM_CLOCK", "as_clock"]


@runtime_checkable
class Clock(Protocol):
    """What a deadline, watchdog or pacer needs from a clock."""

    def now(self) -> float:
        """Monotonic time (s)."""
        ...

    def now_ns(self) -> int:
        """Monotonic time (ns)."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds``."""
        ...

    def sleep_until_ns(self, t_ns: int, spin_ns: int = 0) -> int:
        """Wait until ``now_ns() >= t_ns``; return ``now_ns()`` then."""
        ...


class SystemClock:
    """The machine's monotonic clock (``time.perf_counter_ns``), with a sleep-then-spin wait."""

    now = staticmethod(time.perf_counter)
    now_ns = staticmethod(time.perf_counter_ns)

    @staticmethod
    def sleep(seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)

    @staticmethod
    def sleep_until_ns(t_ns: int, spin_ns: int = 0) -> int:
        clock = time.perf_counter_ns
        rest = t_ns - clock() - spin_ns
        if rest > 0:
            time.sleep(rest * 1e-9)
        while True:
            now = clock()
            if now >= t_ns:
                return now

    def __repr__(self) -> str:
        return "SystemClock()"


#: The real clock every component uses unless it is handed another.
SYSTEM_CLOCK = SystemClock()


class FakeClock:
    """A clock that moves only when told: by :meth:`advance`, :meth:`sleep` or a wait.

    Parameters
    ----------
    t0 : float
        Starting time (s).

    Attributes
    ----------
    t_ns : int
        The current time (ns).
    slept : float
        Total seconds spent in :meth:`sleep` and :meth:`sleep_until_ns` (what a real run
        would have waited).
    """

    def __init__(self, t0: float = 0.0) -> None:
        self.t_ns = int(round(t0 * 1e9))
        self.slept = 0.0

    def now(self) -> float:
        return self.t_ns * 1e-9

    def now_ns(self) -> int:
        return self.t_ns

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` pass (a stall, a slow computation, a paused process)."""
        if seconds < 0:
            raise ValueError(f"a clock cannot go back; advance({seconds!r})")
        self.t_ns += int(round(seconds * 1e9))

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.advance(seconds)
            self.slept += seconds

    def sleep_until_ns(self, t_ns: int, spin_ns: int = 0) -> int:
        if t_ns > self.t_ns:
            self.slept += (t_ns - self.t_ns) * 1e-9
            self.t_ns = int(t_ns)
        return self.t_ns

    def __call__(self) -> float:  # usable where a plain ``clock() -> seconds`` is expected
        return self.now()

    def __repr__(self) -> str:
        return f"FakeClock(t={self.now():.9f})"


class _CallableClock:
    """A clock around a plain ``f() -> seconds`` (waits advance nothing: the caller owns it)."""

    def __init__(self, f) -> None:
        self._f = f

    def now(self) -> float:
        return float(self._f())

    def now_ns(self) -> int:
        return int(round(float(self._f()) * 1e9))

    def sleep(self, seconds: float) -> None:
        return None

    def sleep_until_ns(self, t_ns: int, spin_ns: int = 0) -> int:
        return max(self.now_ns(), int(t_ns))


def as_clock(clock) -> Clock:
    """``clock`` as a :class:`Clock`: None is :data:`SYSTEM_CLOCK`; a clock is itself; a plain
    callable returning seconds (``time.perf_counter``, ``lambda: now[0]``) is wrapped."""
    if clock is None:
        return SYSTEM_CLOCK
    if isinstance(clock, Clock):
        return clock
    if clock is time.perf_counter:
        return SYSTEM_CLOCK
    if callable(clock):
        return _CallableClock(clock)
    raise TypeError(f"clock must be a Clock or a callable returning seconds, got {type(clock).__name__}")
