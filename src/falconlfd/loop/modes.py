"""The two modes of the loop, side by side: replay (follow a trajectory with a controller,
after a smooth approach to its start) and record (a helper moves the grip under zero torque
or gravity compensation; every sample goes to a recorder). They share every helper and the
same cycle structure (setup, warm-up, cycle, exit), kept in step here."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..plant import LED_BLUE, LED_GREEN, Plant, PlantError
from ..trajectory import minimum_jerk
from ._realtime import SPIN, _Pacer, _realtime_context, _signals_deferred, _terminate_as_interrupt
from ._run import (
    _as_stop,
    _check_homed,
    _controller_step,
    _end_cycle,
    _fail_cycle,
    _Fk,
    _LinkCounter,
    _log_reading,
    _log_state,
    _Run,
    _wrap_safety,
)
from ._writer import _RecorderWriter
from .runlog import PHASE_APPROACH, PHASE_RECORDING, PHASE_SETTLE, PHASE_TRAJECTORY, PHASE_WAITING, RunLog

__all__ = ["run_replay", "minimum_jerk", "run_record", "Recording", "MAX_START_GAP", "APPROACH_SPEED",
           "approach_duration"]

#: Largest distance (m) between the grip and a trajectory's start that a replay accepts
#: without an approach: farther, the controller would jump to the start.
MAX_START_GAP = 0.005
#: Peak speed (m/s) of an approach when the safety layer states no speed limit; with one,
#: an approach peaks at half of it.
APPROACH_SPEED = 0.15
#: Shortest automatic approach (s).
MIN_APPROACH = 0.5
#: Slowest automatic approach peak (m/s) when it follows the task's own peak speed.
MIN_TASK_APPROACH_SPEED = 0.01


def approach_duration(gap: float, speed: float) -> float:
    """Shortest minimum-jerk approach over ``gap`` metres whose peak speed, 1.875 gap / T,
    stays at ``speed`` (m/s)."""
    return 1.875 * gap / speed


def _approach_speed(plant, controller=None) -> float:
    """Peak speed of an automatic approach: :data:`APPROACH_SPEED`, at most half the safety
    layer's speed limit, and at most the task's own peak speed when the controller was designed
    for it (the impedance mode's ``task["peak_speed"]``: its contact stiffness bounds the force
    at that speed; an obstacle met by a faster approach was pushed at 2.7 N, over the 2 N target)."""
    limit = getattr(getattr(plant, "limits", None), "speed", None)
    speed = APPROACH_SPEED if limit is None else min(APPROACH_SPEED, 0.5 * float(limit))
    task = getattr(controller, "task", None)
    if isinstance(task, dict) and task.get("peak_speed"):
        speed = min(speed, max(float(task["peak_speed"]), MIN_TASK_APPROACH_SPEED))
    return speed


# --------------------------------------------------------------------------------------
# replay
def run_replay(plant: Plant, controller, trajectory, *, approach: float | None = None,
               settle: float = 0.0, safety=None, on_cycle: Callable[[RunLog, int], None] | None = None,
               stop=None, realtime_priority: int | None = 10, spin: float = SPIN,
               time_scale=None, max_duration: float | None = None, clock=None) -> RunLog:
    """Follow ``trajectory`` with ``controller`` on ``plant``; return the log of every cycle.

    Parameters
    ----------
    plant : Plant
        Reset here (zero torque), never closed: the caller owns it.
    controller : Controller
        Reset at the first reading; used for the approach and the trajectory.
    trajectory : Trajectory
        Anything with ``t`` (array), ``start`` (3,), ``duration`` (s) and
        ``reference(t) -> (x_d, xd_d, xdd_d)``.
    approach : float, optional
        Seconds to move (minimum jerk, rest to rest) from the grip's position at reset to
        ``trajectory.start`` first. ``None`` (the default): an approach only when the grip
        is more than :data:`MAX_START_GAP` from the start, as long as the speed allows
        (at least :data:`MIN_APPROACH`). An approach too short for the speed (peak
        1.875 gap / T above :data:`APPROACH_SPEED`, or half the safety layer's speed limit)
        is lengthened (``meta["approach_lengthened_from"]`` keeps what was asked). ``0``: no
        approach; a start farther than :data:`MAX_START_GAP` is then refused (real and
        virtual time), never jumped to. Rows of the approach have phase
        :data:`PHASE_APPROACH` and times ``t < trajectory.t[0]``.
    settle : float
        Extra seconds holding the end point after the trajectory (phase :data:`PHASE_SETTLE`).
    safety : SafetyLimits or SafePlant, optional
        Wrap the plant in the safety layer (:mod:`falconlfd.safety`).
    on_cycle : callable, optional
        ``on_cycle(log, k)`` after row ``k`` is written (keep it cheap: it runs in the loop).
    stop : threading.Event or callable, optional
        Checked every cycle; when set the run ends early (``meta["stop_reason"] == "stop"``).
    realtime_priority : int or None
        SCHED_FIFO priority tried for real-time plants (best effort); None to skip.
    spin : float
        Longest busy-wait lead before each deadline (s), real-time plants only; the pacer
        shortens it to what the sleep overshoots (0: sleep only).
    time_scale : TimeScale, optional
        Replay through this clock (:class:`falconlfd.timescale.TimeScale`): each trajectory
        row advances it by ``dt`` and takes the reference at its ``tau`` by the chain rule,
        so whoever holds it (a play mode, the impedance controller) pauses and resumes the
        replay. The approach runs on it too (its ``tau`` starts the approach's duration before
        ``trajectory.t[0]``), so a contact during the approach pauses the approach instead of
        letting its reference run on past a blocked grip; the trajectory phase begins on the
        row where ``tau`` reaches ``trajectory.t[0]`` (``log.start_index``) and ends when it
        reaches the trajectory's end.
    max_duration : float, optional
        With ``time_scale``: the longest the trajectory phase may last (s; beyond the approach's
        planned duration, which a paused approach may overrun into it) before the run
        stops with ``meta["stop_reason"] == "time limit"``; default ``10 * duration / rate +
        60``.
    clock : Clock or callable, optional
        The schedule's clock (default the system clock, :mod:`falconlfd.clock`), also handed
        to the :class:`~falconlfd.safety.SafePlant` made from ``safety``; give a device
        the same clock (tests run whole real-time runs on a
        :class:`~falconlfd.clock.FakeClock`).

    Returns
    -------
    RunLog
        ``log.t`` is the trajectory's time on the trajectory rows (``log.start_index`` is the
        first of them), so ``log.x`` compares directly with the trajectory at ``log.t``
        (with ``time_scale``, ``log.t`` is ``tau``; ``log.plant_t`` is the plant's time).

    Raises
    ------
    NotHomedError, PlantError, SafetyStop, KeyboardInterrupt, or what the controller
    raised; zero torque has been written before it propagates, and the partial log is
    attached to the exception as ``exc.run_log``.
    """
    if approach is not None and not (math.isfinite(approach) and approach >= 0):
        raise InputError(f"approach must be a duration of 0 s or more, or None, got {approach!r}")
    if not (math.isfinite(settle) and settle >= 0):
        raise InputError(f"settle must be a non-negative duration in seconds, got {settle!r}")
    wrapped = _wrap_safety(plant, safety, clock)
    owns_wrapper = wrapped is not plant and wrapped is not safety
    plant = wrapped
    dt = float(plant.dt)
    t_start = float(np.asarray(trajectory.t)[0])
    duration = float(trajectory.duration)
    n_app = int(round(approach / dt)) if approach else 0  # grown after the reset if the gap needs it
    n_traj = int(math.floor(duration / dt + 1e-9)) + 1
    n_settle = int(round(settle / dt))
    if time_scale is not None:
        if max_duration is None:
            max_duration = 10.0 * duration / time_scale.rate + 60.0
        if not (math.isfinite(max_duration) and max_duration > 0):
            raise InputError(f"max_duration must be a positive duration in seconds, got {max_duration!r}")
        n_traj = int(math.floor(max_duration / dt + 1e-9)) + 1
        t_end = t_start + duration
    n = n_app + n_traj + n_settle
    log = RunLog(n, dt, plant.realtime, meta={
        "mode": "replay", "plant": plant.name, "controller": getattr(controller, "name", "?"),
        "approach": float(approach or 0.0), "settle": float(settle)})
    log.start_index = n_app
    run = _Run(plant, log, owns_wrapper=owns_wrapper)
    should_stop = _as_stop(stop)
    p_goal = np.asarray(trajectory.start, dtype=float).reshape(3)
    ref = (np.empty(3), np.empty(3), np.empty(3))
    pacer = _Pacer(dt, plant.realtime, spin, clock)
    exc_out: BaseException | None = None
    link = _LinkCounter(plant)
    started, stepped, k, now, prev, r = False, True, 0, 0, 0, None
    late: list[str] = []  # signals held off while the real-time state was restored
    with _terminate_as_interrupt(log.meta), _realtime_context(plant.realtime, realtime_priority, log.meta,
                                                              pacer.on_machine_clock, late):
        try:
            r = plant.reset()
            _check_homed(r, plant)
            controller.reset(r)
            p0 = _Fk()(r.ticks)
            if plant.realtime and np.all(np.isfinite(p0)):
                # warm-up: the first call of a controller may compile or import (tens of ms);
                # one discarded step at rest, then a fresh reset, keeps that out of the schedule
                z3 = np.zeros(3)
                controller.step(r, p0, z3, z3)
                _log_reading(log, 0, r)  # touches the log's pages and allocates truth columns
                _log_state(log, 0, controller.state)
                controller.reset(r)
            if not np.all(np.isfinite(p0)):
                raise PlantError(f"{plant.name}: forward kinematics failed at the first reading "
                                 f"(ticks {r.ticks})")
            log.meta["p0"] = repr(tuple(float(v) for v in p0))
            gap = float(np.linalg.norm(p0 - p_goal))
            log.meta["start_gap"] = gap
            if approach == 0 and gap > MAX_START_GAP:
                raise InputError(
                    f"{plant.name}: the grip is {gap * 1e3:.1f} mm from the trajectory's start; without "
                    f"an approach the controller would jump there (limit {MAX_START_GAP * 1e3:.0f} mm): "
                    "replay with an approach (for example 2 s: --approach 2)")
            if (approach is None and gap > MAX_START_GAP) or approach:
                need = approach_duration(gap, _approach_speed(plant, controller))
                asked = approach if approach else MIN_APPROACH
                if need > asked:
                    if approach:
                        log.meta["approach_lengthened_from"] = float(approach)
                    asked = need
                n_app = max(n_app, int(math.ceil(asked / dt - 1e-9)))
                n = n_app + n_traj + n_settle
                log._ensure(n - 1)  # before the schedule starts: no allocation in the loop
                log.start_index = n_app
                log.meta["approach"] = n_app * dt
            tau = None
            k_end = -1  # time-scaled: the row at which tau reached the end
            t_app0 = t_start - n_app * dt  # time-scaled: tau at the approach's start
            if time_scale is not None and n_app:
                # time-scaled, the approach runs on tau as well (a contact during it pauses it):
                # the trajectory's first row is the one where tau reaches t_start
                log.start_index = n
            link.mark()  # counts of the reset and homing are not the run's
            wall0 = pacer.start()
            prev = now = wall0
            started = True
            for k in range(n):
                if k == 0:
                    now = wall0
                else:
                    now = pacer.wait()
                    leds = LED_BLUE if k < log.start_index else LED_GREEN
                    stepped = False
                    r = plant.step(tau, leds)
                    stepped = True
                link.row(log, k)
                # reference at this row's time
                if k < n_app and time_scale is None:
                    t_k = t_start - (n_app - k) * dt
                    minimum_jerk(p0, p_goal, n_app * dt, k * dt, ref)
                    x_d, xd_d, xdd_d = ref
                    log.phase[k] = PHASE_APPROACH
                elif time_scale is None:
                    t_k = t_start + (k - n_app) * dt
                    x_d, xd_d, xdd_d = trajectory.reference(t_k)
                    log.phase[k] = PHASE_TRAJECTORY if k < n_app + n_traj else PHASE_SETTLE
                else:  # time-scaled: the approach's rows and the trajectory's until tau reaches
                    # the end, then the settle rows
                    if k == 0:
                        time_scale.tau = t_app0
                    elif k_end < 0:
                        time_scale.advance(dt)
                    if k_end < 0 and k < log.start_index and time_scale.tau < t_start - 1e-9:
                        t_k = time_scale.tau
                        minimum_jerk(p0, p_goal, n_app * dt, t_k - t_app0, ref)
                        time_scale.scale_in_place(ref[1], ref[2])
                        x_d, xd_d, xdd_d = ref
                        log.phase[k] = PHASE_APPROACH
                    elif k_end < 0:
                        if k < log.start_index:  # the first row of the trajectory (tau exactly
                            log.start_index = k  # t_start when it arrives unpaused, as it was)
                            if time_scale.tau < t_start + 1e-9:
                                time_scale.tau = t_start
                        t_k = min(time_scale.tau, t_end)
                        x_d, xd_d, xdd_d = time_scale.reference(trajectory)
                        log.phase[k] = PHASE_TRAJECTORY
                        if time_scale.tau >= t_end:
                            k_end = k
                    else:
                        t_k = t_end
                        x_d, xd_d, xdd_d = trajectory.reference(t_end)
                        log.phase[k] = PHASE_SETTLE
                tau = _controller_step(plant, controller, r, x_d, xd_d, xdd_d)
                log.t[k] = t_k
                log.x_d[k] = x_d
                log.xd_d[k] = xd_d
                log.xdd_d[k] = xdd_d
                _log_reading(log, k, r)
                _log_state(log, k, controller.state)
                _end_cycle(log, k, now, prev, pacer, on_cycle)
                prev = now
                if should_stop():
                    run.stop_reason = "stop"
                    break
                if time_scale is not None:
                    if k_end >= 0 and k >= k_end + n_settle:
                        break
                    if k_end < 0 and k == n - n_settle - 1:
                        run.stop_reason = "time limit"
                        break
        except BaseException as exc:
            exc_out = exc
            if started:  # a cycle had begun: keep its row (the watchdog's gap)
                _fail_cycle(log, k, now, prev, pacer, link,
                            r if stepped else getattr(plant, "last_reading", None),
                            PHASE_APPROACH if k < log.start_index else PHASE_TRAJECTORY)
            raise
        finally:
            with _signals_deferred() as noted:  # a second signal must not cut the exit path short
                link.totals(log.meta)
                run.finish(exc_out)
            _raise_noted(noted, exc_out, log)
    _raise_noted(late, exc_out, log)
    return log


def _raise_noted(noted: list[str], exc_out: BaseException | None, log) -> None:
    """A signal noted during a run's exit path: when the run had ended by itself, it is an
    interruption all the same (with the run log, like one during the run); when the run was
    already ending by an exception, that exception goes on."""
    if noted and exc_out is None:
        exc = KeyboardInterrupt() if noted[0] == "SIGINT" else KeyboardInterrupt(f"signal {noted[0]}")
        exc.run_log = log  # type: ignore[attr-defined]
        log.meta["stop_reason"] = "interrupted"
        raise exc


# --------------------------------------------------------------------------------------
# record
@dataclass
class Recording:
    """Outcome of :func:`run_record`.

    Attributes
    ----------
    demonstration : object
        What ``recorder.close()`` returned (a :class:`falconlfd.demonstration.Demonstration`).
    log : RunLog
        Every cycle, including the wait for the start trigger (phase 0).
    samples : int
        Samples handed to the recorder.
    stop_reason : str
        ``"button"``, ``"duration"``, ``"stop"``, ``"wait_timeout"``, ``"limit"``.
    """

    demonstration: Any
    log: RunLog
    samples: int
    stop_reason: str


def _make_record_controller(controller):
    if controller is None:
        return None
    if isinstance(controller, str):
        if controller in ("zero", "none"):
            return None
        from ..control import make_controller

        return make_controller(controller)
    return controller


def run_record(plant: Plant, recorder, *, controller=None, duration: float | None = None,
               start_button: int | None = 0x1, stop_button: int | None = 0x1, start=None, stop=None,
               wait_timeout: float | None = None, limit: float = 600.0, safety=None,
               on_cycle: Callable[[RunLog, int], None] | None = None,
               realtime_priority: int | None = 10, spin: float = SPIN, clock=None) -> Recording:
    """Let a helper move the grip and record every sample.

    The plant runs with zero torque (``controller=None``) or under a controller that ignores
    the reference, typically ``"gravity"`` (gravity compensation at the nominal mass, made
    with :func:`falconlfd.control.make_controller`). Recording starts when ``start_button``
    is pressed (a rising edge of that bit of ``Reading.buttons``) or ``start`` is set, and
    stops when ``stop_button`` is pressed again, ``stop`` is set or ``duration`` seconds of
    recording have passed. Each recorded cycle calls ``recorder.append(t, ticks, buttons)``
    with ``t`` counted from the first recorded sample, so the recorder's journal keeps every
    sample even if the session is interrupted; for a real-time plant the calls come from a
    writer thread fed through a bounded, preallocated buffer, so no file is written on the
    loop's thread (:mod:`falconlfd.loop._writer`). ``recorder.close()`` is called on every exit
    path.

    Parameters
    ----------
    start_button, stop_button : int or None
        Button bitmasks; ``start_button=None`` starts at once, ``stop_button=None`` ignores
        the buttons for stopping.
    start, stop : threading.Event or callable, optional
        Keyboard (or any other) start and stop triggers, checked every cycle.
    wait_timeout : float, optional
        Give up waiting for the start trigger after this many seconds.
    limit : float
        Hard cap on the recording (s) when no other stop comes (bounds memory and a
        forgotten session); ``stop_reason`` is then ``"limit"``.
    realtime_priority, spin, clock
        As for :func:`run_replay`.
    """
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputError(f"duration must be a positive number of seconds or None, got {duration!r}")
    if wait_timeout is not None and not (math.isfinite(wait_timeout) and wait_timeout > 0):
        raise InputError(f"wait_timeout must be a positive number of seconds or None, got {wait_timeout!r}")
    if not (math.isfinite(limit) and limit > 0):
        raise InputError(f"limit must be a positive number of seconds, got {limit!r}")
    ctrl = _make_record_controller(controller)
    wrapped = _wrap_safety(plant, safety, clock)
    owns_wrapper = wrapped is not plant and wrapped is not safety
    plant = wrapped
    dt = float(plant.dt)
    # real time: room for the whole recording up front (about 0.35 kB per cycle, so 200 MB for
    # the 600 s cap), since growing the log copies it, a stall the loop must not take
    longest = min(duration, limit) if duration else (limit if plant.realtime else 60.0)
    est = longest + (wait_timeout if wait_timeout else 10.0)
    log = RunLog(int(est / dt) + 16, dt, plant.realtime, meta={
        "mode": "record", "plant": plant.name,
        "controller": getattr(ctrl, "name", "zero torque") if ctrl is not None else "zero torque"})
    run = _Run(plant, log, owns_wrapper=owns_wrapper)
    start_now = _as_stop(start) if start is not None else (lambda: start_button is None)
    should_stop = _as_stop(stop)
    n_rec_max = int(round(min(duration, limit) / dt)) if duration else int(round(limit / dt))
    cap_reason = "duration" if duration and duration <= limit else "limit"
    n_wait_max = int(round(wait_timeout / dt)) if wait_timeout else None
    fk = _Fk()
    zero = np.zeros(3)
    pacer = _Pacer(dt, plant.realtime, spin, clock)
    exc_out: BaseException | None = None
    link = _LinkCounter(plant)
    started, stepped, k, now, prev, r = False, True, 0, 0, 0, None
    samples = 0
    demo = None
    late: list[str] = []  # signals held off while the real-time state was restored
    with _terminate_as_interrupt(log.meta), _realtime_context(plant.realtime, realtime_priority, log.meta,
                                                              pacer.on_machine_clock, late):
        if plant.realtime:  # the journal's writes and fsyncs on a thread of their own
            recorder = _RecorderWriter(recorder)
            log.meta["recorder_thread"] = True
        try:
            r = plant.reset()
            _check_homed(r, plant)
            x_hold = fk(r.ticks)  # the reference a record controller is handed (it ignores it)
            if ctrl is not None:
                ctrl.reset(r)
            if plant.realtime:  # warm-up outside the schedule (see run_replay)
                if ctrl is not None:
                    ctrl.step(r, x_hold, zero, zero)
                    ctrl.reset(r)
                _log_reading(log, 0, r)
            recording = False
            prev_buttons = r.buttons
            t_rec0 = 0.0
            k_rec0 = 0
            tau = zero
            link.mark()  # counts of the reset and homing are not the run's
            wall0 = pacer.start()
            prev = now = wall0
            started = True
            while True:
                if k == 0:
                    now = wall0
                else:
                    now = pacer.wait()
                    log._ensure(k)
                    stepped = False
                    r = plant.step(tau, LED_GREEN if recording else LED_BLUE)
                    stepped = True
                log._ensure(k)
                link.row(log, k)
                pressed = r.buttons & ~prev_buttons
                prev_buttons = r.buttons
                if not recording:
                    if start_now() or (start_button is not None and pressed & start_button):
                        recording = True
                        t_rec0 = r.t
                        k_rec0 = k
                        pressed = 0  # the press that started must not also stop
                        log.start_index = k
                    elif n_wait_max is not None and k >= n_wait_max:
                        run.stop_reason = "wait_timeout"
                        break
                if recording:
                    if (stop_button is not None and pressed & stop_button) or should_stop():
                        run.stop_reason = "button" if not should_stop() else "stop"
                        break
                    recorder.append(r.t - t_rec0, r.ticks, r.buttons)
                    samples += 1
                    if k - k_rec0 + 1 >= n_rec_max:
                        run.stop_reason = cap_reason
                elif should_stop():
                    run.stop_reason = "stop"
                    break
                if ctrl is not None:
                    tau = _controller_step(plant, ctrl, r, x_hold, zero, zero)
                    _log_state(log, k, ctrl.state)
                    if np.all(np.isfinite(ctrl.state.x)):
                        x_hold = ctrl.state.x.copy()
                else:
                    log.x[k] = fk(r.ticks)
                    log.tau[k] = zero
                log.t[k] = r.t - t_rec0 if recording else r.t
                log.phase[k] = PHASE_RECORDING if recording else PHASE_WAITING
                _log_reading(log, k, r)
                _end_cycle(log, k, now, prev, pacer, on_cycle)
                prev = now
                if run.stop_reason in ("duration", "limit"):
                    break
                k += 1
        except BaseException as exc:
            exc_out = exc
            if started:  # a cycle had begun: keep its row (the watchdog's gap)
                _fail_cycle(log, k, now, prev, pacer, link,
                            r if stepped else getattr(plant, "last_reading", None),
                            PHASE_RECORDING if recording else PHASE_WAITING)
            raise
        finally:
            with _signals_deferred() as noted:  # a second signal must not lose the log or the recording
                link.totals(log.meta)
                run.finish(exc_out)
                close_err = None
                try:
                    demo = recorder.close()
                except Exception as exc:
                    close_err = exc
            if close_err is not None:
                if exc_out is None:
                    with contextlib.suppress(Exception):
                        close_err.run_log = log  # type: ignore[attr-defined]  # the run itself went well
                    raise close_err
                exc_out.add_note(f"closing the recorder also failed: {close_err}")
            _raise_noted(noted, exc_out, log)
    _raise_noted(late, exc_out, log)
    log.meta["samples"] = samples
    return Recording(demo, log, samples, run.stop_reason)
