"""The real-time schedule: the pacer (sleep-then-spin on an injectable clock), and the
process state a real-time run holds while it lasts (GC off, 1 ns timer slack, SCHED_FIFO,
memory locked, SIGTERM and SIGHUP as ``KeyboardInterrupt``)."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import functools
import gc
import os
import signal
import threading
from collections.abc import Callable, Iterator

from ..clock import SYSTEM_CLOCK, as_clock

#: Default lead time of the busy wait before each deadline (s): the longest; the pacer
#: shortens it to what the machine's sleep overshoots (:data:`MIN_SPIN` at least).
SPIN = 0.0004
#: The shortest busy-wait lead (s) the pacer's adaptation goes down to.
MIN_SPIN = 0.00008
#: The lead is this many times the sleep's recent worst overshoot (plus :data:`MIN_SPIN`).
SPIN_MARGIN = 1.5
#: Per-cycle decay of the recent worst overshoot (its peak halves in about 0.14 s at 1 kHz).
SPIN_DECAY = 0.995
_SPIN_ONLY = 1 << 62  # a lead longer than any wait: sleep_until_ns only spins
#: When a real-time loop falls this many periods behind, it re-anchors its schedule
#: instead of running a burst of back-to-back cycles.
MAX_BEHIND = 3
#: A cycle that starts more than this fraction of a period after its deadline missed it
#: (it is then nearer the next deadline than its own).
LATE_FRACTION = 0.5

_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30
#: mlockall flags (Linux): the pages mapped now, the pages mapped later, lock those on first use
_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4


def _lock_memory(libc, meta: dict) -> bool:
    """Best effort: ``mlockall(MCL_CURRENT)``, every page mapped now faulted in and kept
    resident (no page fault, no reclaim of the interpreter's or the libraries' code during
    the run), then ``mlockall(MCL_FUTURE | MCL_ONFAULT)``, pages mapped later locked as they
    are first touched. Not ``MCL_FUTURE`` alone: that faults in a whole new mapping at once,
    and the interpreter maps 1 MiB at a time (an arena of small objects: 256 page faults,
    about 0.7 ms, in one cycle). Needs ``CAP_IPC_LOCK`` (root) or a large enough
    ``ulimit -l``; else ``meta["mlock_error"]`` says why. True when locked."""
    if libc is None or not hasattr(libc, "mlockall"):
        meta["mlock_error"] = "mlockall is not available"
        return False
    if libc.mlockall(_MCL_CURRENT) != 0:
        err = ctypes.get_errno()
        meta["mlock_error"] = f"{errno.errorcode.get(err, err)}: {os.strerror(err)}"
        return False
    meta["mlocked"] = True
    if libc.mlockall(_MCL_FUTURE | _MCL_ONFAULT) != 0:  # a kernel before 4.4: the current pages only
        err = ctypes.get_errno()
        meta["mlock_future_error"] = f"{errno.errorcode.get(err, err)}: {os.strerror(err)}"
    return True


@functools.cache
def _libc() -> ctypes.CDLL:
    """The C library, loaded once: ``find_library`` runs ``ldconfig -p`` in a child process
    (a fork of this one) at every call."""
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


@contextlib.contextmanager
def _realtime_context(enabled: bool, priority: int | None, meta: dict,
                      lock_memory: bool = True, noted: list[str] | None = None) -> Iterator[None]:
    """GC off (after a collection of the young generations), timer slack 1 ns, SCHED_FIFO
    when permitted, memory locked (``lock_memory``: a run on the machine's clock; a run on a
    fake clock skips the ~0.1 s it takes); all restored on exit.

    The restore runs with Ctrl-C, SIGTERM and SIGHUP held off (:func:`_signals_deferred`): it
    takes milliseconds (``munlockall``), and leaving SCHED_FIFO is when a process that sent
    the run's signal gets the core back to send its second copy (``timeout`` signals the
    child, then its process group); raised there, that copy replaced the run's own interrupt
    (which carries the run log) and skipped the rest of the restore (the GC stayed off). The
    signals held off are appended to ``noted`` when given (the caller decides); without it,
    one held off after a run that ended by itself is raised as ``KeyboardInterrupt``."""
    meta.setdefault("gc_disabled", False)
    meta.setdefault("sched_fifo", False)
    meta.setdefault("timer_slack_ns", -1)
    meta.setdefault("mlocked", False)
    if not enabled:
        yield
        return
    gc_was = gc.isenabled()
    meta["mlocked"] = False
    libc = None
    old_slack = None
    old_policy = None
    failed = False
    try:  # every step inside: an interrupt during the setup still restores what was done
        # the young generations only: what the run's setup left; a full collection walks
        # every object of the process (0.1-0.5 s in a large one, the app's or a test
        # worker's, for each run) and the old generation's garbage waits for the next one
        gc.collect(1)
        gc.disable()
        meta["gc_disabled"] = True
        with contextlib.suppress(Exception):
            libc = _libc()
            old_slack = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
            if libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0:
                meta["timer_slack_ns"] = 1
        if lock_memory:
            with contextlib.suppress(Exception):
                _lock_memory(libc, meta)
        if priority is not None and hasattr(os, "sched_setscheduler"):
            try:
                old_policy = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
                meta["sched_fifo"] = True
            except (OSError, ValueError) as exc:
                meta["sched_fifo_error"] = f"{type(exc).__name__}: {exc}"
                old_policy = None
        yield
    except BaseException:
        failed = True
        raise
    finally:
        with _signals_deferred() as late:
            if meta.get("mlocked") and libc is not None:
                with contextlib.suppress(Exception):
                    libc.munlockall()
            if old_policy is not None:
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(0, old_policy[0], old_policy[1])
            if libc is not None and old_slack is not None and old_slack > 0:
                with contextlib.suppress(Exception):
                    libc.prctl(_PR_SET_TIMERSLACK, old_slack, 0, 0, 0)
            if gc_was:
                gc.enable()
        if noted is not None:
            noted.extend(late)
        elif late and not failed:
            raise KeyboardInterrupt() if late[0] == "SIGINT" else KeyboardInterrupt(f"signal {late[0]}")


@contextlib.contextmanager
def signals_as_interrupt(on_signal: Callable[[str], None] | None = None) -> Iterator[list[int]]:
    """While the block lasts, SIGTERM and SIGHUP raise ``KeyboardInterrupt("signal NAME")``
    (main thread only; elsewhere nothing is installed), so ``kill`` or a closed terminal take
    the same clean exit path as Ctrl-C. ``on_signal(NAME)`` is called first when given.
    Yields the signals installed; the previous handlers are restored on exit. The one
    mechanism behind the loop's runs and the CLI's commands."""
    installed = {}
    if threading.current_thread() is threading.main_thread():
        def interrupt(signum, frame):
            name = signal.Signals(signum).name
            if on_signal is not None:
                on_signal(name)
            raise KeyboardInterrupt(f"signal {name}")

        for sig in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)):
            if sig is None:
                continue
            with contextlib.suppress(ValueError, OSError):
                installed[sig] = signal.signal(sig, interrupt)
    try:
        yield list(installed)
    finally:
        for sig, old in installed.items():
            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, old)


@contextlib.contextmanager
def _terminate_as_interrupt(meta: dict) -> Iterator[None]:
    """:func:`signals_as_interrupt` for a run, noting in ``meta`` which signals it handled."""
    with signals_as_interrupt() as installed:
        meta["signals_handled"] = ",".join(signal.Signals(s).name for s in installed) or "none"
        yield


@contextlib.contextmanager
def _signals_deferred() -> Iterator[list[str]]:
    """While a run's exit path writes zero torque, trims the log and closes the recording,
    a further Ctrl-C, SIGTERM or SIGHUP (a second press, or the same signal sent to the
    process group as well, as ``timeout`` does) is noted instead of raised, so it cannot
    cut the exit path short and lose the run log or the demonstration. Yields the names of
    the signals noted (main thread only; elsewhere nothing is deferred)."""
    noted: list[str] = []
    installed = {}
    if threading.current_thread() is threading.main_thread():
        def note(signum, frame):
            noted.append(signal.Signals(signum).name)

        for sig in (signal.SIGINT, getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)):
            if sig is None:
                continue
            with contextlib.suppress(ValueError, OSError):
                installed[sig] = signal.signal(sig, note)
    try:
        yield noted
    finally:
        for sig, old in installed.items():
            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, old)


class _Pacer:
    """Holds the schedule: cycle ``k`` is due at ``t0 + k dt``; ``wait()`` returns at the
    next deadline (real time) or at once (virtual time).

    Attributes
    ----------
    t0 : int
        Clock time (ns) of :meth:`start`, the deadline of slot 0.
    slot : int
        Schedule slot of the current cycle (its deadline is ``t0 + slot dt``); ahead of the
        cycle index by the slots skipped.
    deadline : int
        Deadline of the current cycle (ns).
    skipped : int
        Slots skipped when the loop fell more than :data:`MAX_BEHIND` periods behind: the
        pacer then re-anchors on the schedule's grid (the cycle takes the latest slot whose
        deadline has passed) instead of running a burst of back-to-back cycles. Each
        skipped slot is a missed deadline.
    clock : Clock
        Where the time comes from (:mod:`falconlfd.clock`).
    spin_ns : int
        The longest busy-wait lead before a deadline (ns), ``spin``.
    lead_ns : int
        The lead now: the pacer sleeps until ``lead_ns`` before the deadline, then spins.
        It starts at ``spin_ns`` and follows the sleep's overshoot (how long after the
        wake-up time the sleep returned): :data:`SPIN_MARGIN` times its recent worst
        (a peak decaying by :data:`SPIN_DECAY` a cycle; an overshoot beyond ``spin``,
        which no lead would cover, is not counted) plus :data:`MIN_SPIN`, within
        ``[min(MIN_SPIN, spin), spin]``. A sleep overshoots by tens of microseconds, so
        the loop spins about a tenth of each period instead of 40 %; longer overshoots
        lengthen the lead again at once.
    """

    def __init__(self, dt: float, realtime: bool, spin: float = SPIN, clock=None) -> None:
        self.clock = as_clock(clock)
        self.dt_ns = int(round(dt * 1e9))
        self.realtime = bool(realtime)
        self.spin_ns = int(spin * 1e9)
        self.min_lead_ns = min(int(MIN_SPIN * 1e9), self.spin_ns)
        self.lead_ns = self.spin_ns
        # the sleep's recent worst overshoot (ns), from the value that gives the lead spin_ns
        self._over_ns = (self.spin_ns - self.min_lead_ns) / SPIN_MARGIN
        self.deadline = self.clock.now_ns()
        self.t0 = self.deadline
        self.slot = 0
        self.skipped = 0

    @property
    def on_machine_clock(self) -> bool:
        """Whether the schedule runs on the machine's clock (not a fake one)."""
        return self.clock is SYSTEM_CLOCK

    def start(self) -> int:
        self.t0 = self.deadline = self.clock.now_ns()
        self.slot = 0
        self.skipped = 0
        return self.t0

    def wait(self) -> int:
        """Move to the next slot and wait for its deadline; return the clock time (ns)."""
        self.slot += 1
        dt_ns = self.dt_ns
        self.deadline = self.t0 + self.slot * dt_ns
        now = self.clock.now_ns()
        if not self.realtime:
            return now
        behind = now - self.deadline
        if behind > MAX_BEHIND * dt_ns:  # far behind: skip the slots passed, do not burst
            skip = behind // dt_ns
            self.slot += skip
            self.skipped += skip
            self.deadline += skip * dt_ns
            return now
        lead = self.lead_ns
        wake = self.deadline - lead
        clock = self.clock
        if now < wake:  # sleep until the lead, then spin the rest
            woke = clock.sleep_until_ns(wake, 0)
            over = float(woke - wake)
            peak = self._over_ns * SPIN_DECAY
            # an overshoot beyond the longest lead says nothing of the lead needed (none covers it)
            self._over_ns = over if peak < over <= self.spin_ns else peak
            lead = int(SPIN_MARGIN * self._over_ns) + self.min_lead_ns
            self.lead_ns = self.spin_ns if lead > self.spin_ns else lead
            if woke >= self.deadline:
                return woke
        return clock.sleep_until_ns(self.deadline, _SPIN_ONLY)
