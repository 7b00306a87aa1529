"""The process state of a real-time run: memory locked while it lasts (best effort), and
everything restored afterwards; a run on a fake clock does not lock."""

from __future__ import annotations

import ctypes
import errno
import gc
import sys

import numpy as np
import pytest

from falconlfd.clock import FakeClock
from falconlfd.control import make_controller
from falconlfd.device import emulated_falcon
from falconlfd.loop import run_replay
from falconlfd.loop._realtime import (
    _MCL_CURRENT,
    _MCL_FUTURE,
    _MCL_ONFAULT,
    _lock_memory,
    _realtime_context,
)
from falconlfd.trajectory import minimum_jerk_trajectory

HOME = (0.0, 0.0, 0.11)


class _Libc:
    """A libc whose successive mlockall calls answer ``results`` (setting ``err`` as errno
    on a failure)."""

    def __init__(self, *results: int, err: int = 0) -> None:
        self.results, self.err, self.calls, self.unlocked = list(results), err, [], 0

    def mlockall(self, flags):
        self.calls.append(flags)
        result = self.results.pop(0)
        if result != 0:
            ctypes.set_errno(self.err)
        return result

    def munlockall(self):
        self.unlocked += 1
        return 0


def test_lock_memory_locks_current_pages_then_future_pages_on_first_use():
    # not MCL_FUTURE alone: it would fault in each new 1 MiB arena of the interpreter at once
    libc, meta = _Libc(0, 0), {}
    assert _lock_memory(libc, meta) is True
    assert libc.calls == [_MCL_CURRENT, _MCL_FUTURE | _MCL_ONFAULT] and meta["mlocked"] is True
    assert "mlock_error" not in meta and "mlock_future_error" not in meta


def test_lock_memory_failure_is_reported_not_raised():
    libc, meta = _Libc(-1, err=errno.EPERM), {}
    assert _lock_memory(libc, meta) is False
    assert libc.calls == [_MCL_CURRENT]  # nothing more tried
    assert "mlocked" not in meta
    assert meta["mlock_error"].startswith("EPERM")
    libc, meta = _Libc(0, -1, err=errno.EINVAL), {}  # a kernel without MCL_ONFAULT
    assert _lock_memory(libc, meta) is True and meta["mlocked"] is True
    assert meta["mlock_future_error"].startswith("EINVAL")
    meta = {}
    assert _lock_memory(None, meta) is False and "not available" in meta["mlock_error"]


def test_realtime_context_skips_the_lock_when_asked():
    meta: dict = {}
    with _realtime_context(True, None, meta, lock_memory=False):
        assert meta["mlocked"] is False and "mlock_error" not in meta
    meta = {}
    with _realtime_context(False, None, meta):
        assert meta["mlocked"] is False


def test_an_interrupt_during_the_setup_restores_the_process_state(monkeypatch):
    from falconlfd.loop import _realtime

    def interrupted(libc, meta):  # Ctrl-C while the memory is being locked
        raise KeyboardInterrupt

    monkeypatch.setattr(_realtime, "_lock_memory", interrupted)
    gc.enable()
    meta: dict = {}
    with pytest.raises(KeyboardInterrupt), _realtime_context(True, None, meta):
        pass
    assert meta["gc_disabled"] is True  # it had been switched off ...
    assert gc.isenabled()  # ... and is on again


class _SignallingLibc(_Libc):
    """A libc whose munlockall (the slow first step of the restore) receives a SIGTERM, as a
    run's restore does when ``timeout`` sends its second copy to the process group."""

    def munlockall(self):
        import os
        import signal

        os.kill(os.getpid(), signal.SIGTERM)
        return super().munlockall()


@pytest.mark.parametrize("ended", ["interrupted", "by itself"])
def test_a_signal_while_the_real_time_state_is_restored_is_held_off(monkeypatch, ended):
    """Raised there, it replaced the run's own interrupt (the one that carries the run log:
    `timeout 6 falconlfd replay ... --realtime` lost it 2 runs in 3) and left the GC off."""
    from falconlfd.loop import _realtime

    monkeypatch.setattr(_realtime, "_libc", lambda: _SignallingLibc(0, 0))
    gc.enable()
    late: list[str] = []
    with _realtime.signals_as_interrupt():  # SIGTERM raises KeyboardInterrupt, as in the CLI
        if ended == "interrupted":
            with pytest.raises(KeyboardInterrupt, match="the run's own"), \
                    _realtime_context(True, None, {}, noted=late):
                raise KeyboardInterrupt("the run's own")
        else:
            with _realtime_context(True, None, {}, noted=late):
                pass
        assert late == ["SIGTERM"] and gc.isenabled()
        # without a list to note it in, a signal after a run that ended by itself interrupts
        with pytest.raises(KeyboardInterrupt, match="signal SIGTERM"), _realtime_context(True, None, {}):
            pass
    assert gc.isenabled()


def _locked_kib() -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmLck:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def test_real_time_run_on_a_fake_clock_does_not_lock_memory():
    clock = FakeClock()
    dev = emulated_falcon(seed=0, homed=True, realtime=True, clock=clock,
                          link_options={"reply_latency": 0.0002})
    traj = minimum_jerk_trajectory(HOME, (0.0, 0.01, 0.12), 0.05, rate=1000.0)
    log = run_replay(dev, make_controller("adaptive"), traj, approach=0, clock=clock)
    assert log.meta["mlocked"] is False and "mlock_error" not in log.meta


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmLck is Linux's")
def test_real_time_run_locks_memory_while_it_lasts_and_unlocks_after():
    before = _locked_kib()
    seen = []
    dev = emulated_falcon(seed=0, homed=True, realtime=True)
    traj = minimum_jerk_trajectory(HOME, (0.0, 0.01, 0.12), 0.03, rate=1000.0)

    def on_cycle(log, k):
        if k == 1:
            seen.append(_locked_kib())

    log = run_replay(dev, make_controller("adaptive"), traj, approach=0, on_cycle=on_cycle)
    assert log.meta["stop_reason"] == "completed"
    if log.meta["mlocked"]:  # permitted (root, CAP_IPC_LOCK or a large ulimit -l)
        assert seen and seen[0] is not None and seen[0] > 0
        assert "mlock_error" not in log.meta
    else:  # refused: said why, and the run went on all the same
        assert log.meta["mlock_error"]
    assert _locked_kib() == before  # nothing stays locked after the run
    assert np.all(np.isfinite(log.x))
