"""The open-ended loop of a play session: :func:`run_program` runs a *program* that
supplies the reference each cycle.

A play session keeps one loop running for the whole session (the robot holds the toy
between tasks, and the payload estimate lasts from one task to the next); this loop owns
the time, the pacer and the zero-torque exit exactly as :func:`~falconlfd.loop.run_replay`
does. The program time-scales its trajectories through :class:`falconlfd.timescale.TimeScale`
(the chain rule and the smooth ramps live there).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..plant import PlantError
from ._realtime import SPIN, _Pacer, _realtime_context, _terminate_as_interrupt
from ._run import _check_homed, _controller_step, _Fk, _wrap_safety, _write_zero

__all__ = ["Program", "run_program"]


class Program(Protocol):
    """What :func:`run_program` asks each cycle.

    ``begin(reading, x0, t)`` once, after the plant's reset (``x0`` the grip's position);
    ``reference(k, t, out) -> leds`` before the controller step of cycle ``k`` at loop
    time ``t = k dt``: write ``(x_d, xd_d, xdd_d)`` into ``out`` and return the LED bits
    for the next command; ``after(k, t, reading, state, wall) -> bool`` once the torque
    is computed (``state`` the controller's state, ``wall`` seconds since the first
    cycle): record what it needs, return True to end the run. A program must be cheap:
    it runs in the loop's thread.
    """

    def begin(self, reading, x0: np.ndarray, t: float) -> None: ...

    def reference(self, k: int, t: float, out: tuple[np.ndarray, np.ndarray, np.ndarray]) -> int: ...

    def after(self, k: int, t: float, reading, state, wall: float) -> bool: ...


def run_program(plant, controller, program: Program, *, safety=None, stop=None,
                realtime_priority: int | None = 10, spin: float = SPIN, clock=None) -> dict:
    """Run ``program`` on ``plant`` with ``controller`` until it ends or ``stop`` is set.

    The same cycle as :func:`~falconlfd.loop.run_replay` (write the torque of the last
    cycle and read, reference, controller), the same pacing and the same exit: zero
    torque on every path (also an exception, which propagates with ``exc.run_meta``).

    Parameters
    ----------
    plant : Plant
        Reset here, never closed.
    controller : Controller
        Reset once at the first reading: its state (the payload estimate) then lasts the
        whole run.
    program : Program
    safety : SafetyLimits or SafePlant, optional
    stop : callable, optional
        ``stop() -> bool`` checked every cycle.
    clock : Clock or callable, optional
        The schedule's clock, as for :func:`~falconlfd.loop.run_replay`.

    Returns
    -------
    dict
        ``stop_reason`` ("program", "stop"), ``cycles``, ``overruns`` and the real-time facts.
    """
    wrapped = _wrap_safety(plant, safety, clock)
    owns_wrapper = wrapped is not plant and wrapped is not safety
    plant = wrapped
    dt = float(plant.dt)
    meta: dict = {"plant": plant.name, "controller": getattr(controller, "name", "?")}
    should_stop = stop if stop is not None else (lambda: False)
    ref = (np.zeros(3), np.zeros(3), np.zeros(3))
    pacer = _Pacer(dt, plant.realtime, spin, clock)
    k = 0
    overruns = 0
    reason = "program"
    exc_out: BaseException | None = None
    with _terminate_as_interrupt(meta), _realtime_context(plant.realtime, realtime_priority, meta,
                                                          pacer.on_machine_clock):
        try:
            r = plant.reset()
            _check_homed(r, plant)
            controller.reset(r)
            x0 = _Fk()(r.ticks)
            if not np.all(np.isfinite(x0)):
                raise PlantError(f"{plant.name}: forward kinematics failed at the first reading "
                                 f"(ticks {r.ticks})")
            if plant.realtime:  # warm-up outside the schedule (see run_replay)
                z3 = np.zeros(3)
                controller.step(r, x0, z3, z3)
                controller.reset(r)
            program.begin(r, x0, 0.0)
            tau = None
            leds = 0
            wall0 = pacer.start()
            while True:
                t = k * dt
                if k:
                    pacer.wait()
                    r = plant.step(tau, leds)
                leds = program.reference(k, t, ref)
                tau = _controller_step(plant, controller, r, ref[0], ref[1], ref[2])
                end = pacer.clock.now_ns()
                if pacer.realtime and end > pacer.deadline + pacer.dt_ns:
                    overruns += 1
                done = program.after(k, t, r, controller.state, (end - wall0) * 1e-9)
                k += 1
                if done:
                    break
                if should_stop():
                    reason = "stop"
                    break
        except BaseException as exc:
            exc_out = exc
            raise
        finally:
            zero_err = _write_zero(plant)
            if owns_wrapper:
                try:
                    plant.stop_heartbeat()
                except Exception as exc:  # reported, never masks the run's own outcome
                    meta["heartbeat_error"] = f"{type(exc).__name__}: {exc}"
            meta.update(stop_reason=reason, cycles=k, overruns=overruns)
            if zero_err is not None:
                meta["zero_torque_error"] = f"{type(zero_err).__name__}: {zero_err}"
            if exc_out is not None:
                meta["error"] = f"{type(exc_out).__name__}: {exc_out}"
                try:
                    exc_out.run_meta = meta  # type: ignore[attr-defined]
                except Exception as exc:
                    meta["note"] = f"could not attach the meta to the exception: {exc}"
    return meta
