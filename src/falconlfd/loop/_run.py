"""What both modes share: setup checks, writing a row of the log, the exit path."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..plant import PlantError, Reading
from ._realtime import _Pacer
from .runlog import RunLog


class NotHomedError(PlantError):
    """The plant reports un-homed encoders: positions would be meaningless."""


def _as_stop(stop) -> Callable[[], bool]:
    if stop is None:
        return lambda: False
    if isinstance(stop, threading.Event):
        return stop.is_set
    if callable(stop):
        return stop
    raise InputError(f"stop must be None, a threading.Event or a callable, got {type(stop).__name__}")


def _write_zero(plant) -> BaseException | None:
    """Leave the plant at zero torque; return the error if that failed (never raises)."""
    for _ in range(3):  # a second Ctrl-C must not skip the zero command
        try:
            if hasattr(plant, "write_zero"):
                plant.write_zero()
            else:
                plant.step(np.zeros(3))
            return None
        except KeyboardInterrupt:
            continue
        except BaseException as exc:  # reported through the log and the exception (SystemExit too)
            return exc
    return KeyboardInterrupt("interrupted while writing zero torque")


def _wrap_safety(plant, safety, clock=None):
    if safety is None:
        return plant
    from ..safety import SafePlant, SafetyLimits

    if isinstance(safety, SafePlant):
        return safety
    if isinstance(safety, SafetyLimits):
        return SafePlant(plant, safety, clock=clock)
    raise InputError(f"safety must be None, a SafetyLimits or a SafePlant, got {type(safety).__name__}")


def _check_homed(r: Reading, plant) -> None:
    if not r.homed:
        raise NotHomedError(
            f"{plant.name}: the encoders are not homed, so positions would be wrong; home the "
            "device first (the USB driver guides you through it: pull the grip fully out, then "
            "push it in)")


class _Fk:
    """Positions of the ticks for rows without a controller: the encoder tracker, NaN on failure."""

    def __init__(self) -> None:
        from ..tracker import EncoderTracker

        self.tracker = EncoderTracker()

    def __call__(self, ticks) -> np.ndarray:
        """Position (m) for encoder ``ticks``; NaN where forward kinematics fails."""
        tr = self.tracker
        if tr.update(ticks):
            return tr.p.copy()
        return np.full(3, np.nan)


def _log_reading(log: RunLog, k: int, r: Reading) -> None:
    log.plant_t[k] = r.t
    log.ticks[k] = r.ticks
    log.buttons[k] = r.buttons
    truth = r.truth
    if truth is not None:
        if not log.has_truth:
            log._add_truth()
        if "x" in truth:
            log.truth_x[k] = truth["x"]
        if "v" in truth:
            log.truth_v[k] = truth["v"]
        if "payload" in truth:
            log.truth_payload[k] = truth["payload"]


def _log_state(log: RunLog, k: int, st) -> None:
    log.x[k] = st.x
    log.v[k] = st.v
    log.e[k] = st.e
    log.s[k] = st.s
    log.tau[k] = st.tau
    log.gamma_hat[k] = st.gamma_hat
    log.m_hat[k] = st.m_hat
    log.payload_estimate_g[k] = st.payload_g
    log.payload_flags[k] = st.payload_flags


class _LinkCounter:
    """Per-cycle differences of a device's link counters (:class:`falconlfd.device.LinkStats`)
    into the log's ``retries``, ``stale``, ``lost`` columns; nothing for a plant without a link."""

    __slots__ = ("lost", "missed", "stale", "stats")

    def __init__(self, plant) -> None:
        inner = getattr(plant, "unwrapped", plant)
        stats = getattr(inner, "stats", None)
        self.stats = stats if all(hasattr(stats, a) for a in ("missed", "stale", "lost")) else None
        self.mark()

    def mark(self) -> None:
        s = self.stats
        if s is not None:
            self.missed, self.stale, self.lost = s.missed, s.stale, s.lost
        else:
            self.missed = self.stale = self.lost = 0

    def row(self, log: RunLog, k: int) -> None:
        s = self.stats
        if s is None:
            return
        m, st, lo = s.missed, s.stale, s.lost
        log.retries[k] = m - self.missed
        log.stale[k] = st - self.stale
        log.lost[k] = lo - self.lost
        self.missed, self.stale, self.lost = m, st, lo

    def totals(self, meta: dict) -> None:
        s = self.stats
        if s is not None:
            for name in ("exchanges", "replies", "missed", "stale", "lagged", "lost", "malformed", "junk"):
                if hasattr(s, name):
                    meta[f"link_{name}"] = int(getattr(s, name))


def _fail_cycle(log: RunLog, k: int, now: int, prev: int, pacer: _Pacer, link: _LinkCounter,
                reading: Reading | None, phase: int) -> None:
    """Keep row ``k`` of a cycle that raised (a safety stop, a device failure, an error):
    its time (one period after the row before), its timing (the gap that tripped a
    watchdog shows in ``period``), its link counts and the reading if one came back; the
    rest stays NaN. ``meta["failed_cycle"] = k``."""
    if log.n > k or k >= log._capacity:  # the row is complete already (on_cycle raised)
        return
    log.phase[k] = phase
    if k and not np.isfinite(log.t[k]):
        log.t[k] = log.t[k - 1] + log.dt  # the time the row was due at
    if reading is not None:
        _log_reading(log, k, reading)
    link.row(log, k)
    log.wall[k] = (now - pacer.t0) * 1e-9
    if k:
        log.period[k] = (now - prev) * 1e-9
    log.slot[k] = pacer.slot
    if pacer.realtime:
        log.late[k] = (now - pacer.deadline) * 1e-9
    log.compute[k] = (pacer.clock.now_ns() - now) * 1e-9
    log.n = k + 1
    log.meta["failed_cycle"] = k


def _end_cycle(log: RunLog, k: int, now: int, prev: int, pacer: _Pacer,
               on_cycle: Callable[[RunLog, int], None] | None) -> None:
    """Close row ``k``: its timing columns, then ``log.n = k + 1``, then ``on_cycle(log, k)``.

    The last step of every cycle of both modes, once the rest of the row is written, so
    ``compute`` covers the plant step, the controller and the log. It runs at 1 kHz: it
    takes positional arguments, returns nothing and creates no object the same lines
    written inline would not.

    Parameters
    ----------
    log : RunLog
        The run's log; row ``k`` is written but for ``wall``, ``period``, ``compute`` and
        ``overrun``.
    k : int
        Row index (the cycle).
    now, prev : int
        The pacer's clock (ns) at the start of cycle ``k`` and of cycle ``k - 1``
        (``prev`` is not read in row 0).
    pacer : _Pacer
        The run's schedule: ``t0`` is the start of row 0, ``slot`` and ``deadline`` the slot
        and deadline of cycle ``k``; an overrun is work that ends after the next deadline
        (real time only).
    on_cycle : callable or None
        The run's callback, handed the complete row.
    """
    log.wall[k] = (now - pacer.t0) * 1e-9
    if k:
        log.period[k] = (now - prev) * 1e-9
    log.slot[k] = pacer.slot
    if pacer.realtime:
        log.late[k] = (now - pacer.deadline) * 1e-9
    end = pacer.clock.now_ns()
    log.compute[k] = (end - now) * 1e-9
    log.overrun[k] = pacer.realtime and end > pacer.deadline + pacer.dt_ns
    log.n = k + 1
    if on_cycle is not None:
        on_cycle(log, k)


@dataclass
class _Run:
    """Exit bookkeeping shared by the two modes."""

    plant: Any
    log: RunLog
    stop_reason: str = "completed"
    owns_wrapper: bool = False

    def finish(self, exc: BaseException | None) -> None:
        zero_err = _write_zero(self.plant)
        if self.owns_wrapper:  # a SafePlant this loop made: stop its heartbeat, keep the device
            with contextlib.suppress(Exception):
                self.plant.stop_heartbeat()
        self.log._trim()
        self.log.meta["stop_reason"] = self.stop_reason if exc is None else _reason(exc)
        if exc is not None:
            self.log.meta["error"] = f"{type(exc).__name__}: {exc}"
            with contextlib.suppress(Exception):
                exc.run_log = self.log  # type: ignore[attr-defined]
        if zero_err is not None:
            self.log.meta["zero_torque_error"] = f"{type(zero_err).__name__}: {zero_err}"
            if exc is not None:
                with contextlib.suppress(Exception):
                    exc.add_note(f"writing zero torque afterwards also failed: {zero_err}")


def _reason(exc: BaseException) -> str:
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted"
    trigger = getattr(exc, "trigger", None)
    if trigger:
        return f"safety: {trigger}"
    return f"error: {type(exc).__name__}"


def _controller_step(plant, controller, r, x_d, xd_d, xdd_d) -> np.ndarray:
    try:
        tau = controller.step(r, x_d, xd_d, xdd_d)
    except Exception as exc:
        trip = getattr(plant, "trip", None)
        if trip is not None:  # a SafePlant: latch zero torque and raise SafetyStop from exc
            trip("controller", f"the controller raised {type(exc).__name__}: {exc}", cause=exc)
        raise
    return tau
