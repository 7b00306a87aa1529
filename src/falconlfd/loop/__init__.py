r"""The control loop: a controller against a plant at 1 kHz, in real or virtual time.

Only the loop owns time. :func:`run_replay` follows a trajectory with a controller (after a
smooth approach from wherever the grip is); :func:`run_record` lets a helper move the grip
(zero torque or gravity compensation) and feeds every sample to a recorder. Both log every
cycle into a :class:`RunLog` and write zero torque on every exit path: normal end,
exception, safety stop, ``KeyboardInterrupt`` (and SIGTERM or SIGHUP, which a run turns
into ``KeyboardInterrupt`` while it lasts, when it runs in the main thread).

Timing. For a plant in virtual time (``plant.realtime`` False, the simulator) the loop runs
as fast as it computes. For a device it holds the period with a *sleep-then-spin*
schedule: ``time.sleep`` until a lead before the deadline, then a busy wait on the clock
(``clock``, default ``time.perf_counter_ns``; tests inject a
:class:`~falconlfd.clock.FakeClock`); the lead follows the sleep's overshoot, at most
``spin`` seconds (``_Pacer.lead_ns``). Cycle ``k`` is due at ``t0 + k dt``; a loop more
than :data:`MAX_BEHIND` periods behind skips the slots passed (no burst), and a deadline
counts as missed when its cycle starts more than :data:`LATE_FRACTION` of a period late or
is skipped (:meth:`RunLog.period_stats`). While a real-time run lasts, the garbage collector is disabled
(after a collection), the timer slack is set to 1 ns (Linux ``prctl``) and, when the
process is permitted, the scheduler is switched to ``SCHED_FIFO``; each of these is best
effort and recorded in :attr:`RunLog.meta`.

Cycle ``k`` at deadline ``T_k = T_0 + k dt``: write the torque computed in cycle ``k - 1``
and read the plant (one :meth:`~falconlfd.plant.Plant.step`), evaluate the reference at
``t_k``, compute the next torque, log the row. So the command reaches the device at the
deadline and the controller works on a fresh reading.

Symbols (per row of the log)
----------------------------
==============  ==========================================  =======  ============
column          meaning                                     shape    unit
==============  ==========================================  =======  ============
``t``           reference time (the trajectory's own time)  (N,)     s
``x_d`` ...     desired position, velocity, acceleration    (N, 3)   m, m/s, m/s^2
``x``, ``v``    controller's position, velocity estimates   (N, 3)   m, m/s
``e``, ``s``    tracking error, sliding variable            (N, 3)   m, m/s
``tau``         torque commanded                            (N, 3)   count
``gamma_hat``   payload estimate (m_hat = gamma_hat m_bar)  (N,)     1
``wall``        wall-clock start of the cycle               (N,)     s
``late``        start minus the deadline ``t0 + slot dt``   (N,)     s
``slot``        schedule slot (index + slots skipped)       (N,)     1
``retries``     commands re-sent in the cycle               (N,)     1
``stale``       late replies discarded in the cycle         (N,)     1
``lost``        replies given up in the cycle               (N,)     1
==============  ==========================================  =======  ============

Modules: ``runlog`` (:class:`RunLog`, its columns and HDF5 file), ``modes``
(:func:`run_replay` with :func:`minimum_jerk` for its approach, :func:`run_record` with
:class:`Recording`), ``_run`` (what both modes share: setup checks, writing a row, the
exit path), ``program`` (:func:`run_program`, the open-ended loop of a play session),
``_realtime`` (the pacer, the real-time process state, signal handling), ``_writer`` (the
recorder's writer thread of a real-time recording).
"""

from __future__ import annotations

from ..plant import LED_BLUE, LED_GREEN, LED_RED
from ._realtime import LATE_FRACTION, MAX_BEHIND, SPIN
from ._run import NotHomedError
from .modes import Recording, minimum_jerk, run_record, run_replay
from .program import Program, run_program
from .runlog import (
    PHASE_APPROACH,
    PHASE_RECORDING,
    PHASE_SETTLE,
    PHASE_TRAJECTORY,
    PHASE_WAITING,
    RunLog,
)

__all__ = [
    "RunLog",
    "Recording",
    "NotHomedError",
    "run_replay",
    "run_record",
    "minimum_jerk",
    "run_program",
    "Program",
    "PHASE_APPROACH",
    "PHASE_TRAJECTORY",
    "PHASE_SETTLE",
    "PHASE_WAITING",
    "PHASE_RECORDING",
    "LED_GREEN",
    "LED_BLUE",
    "LED_RED",
    "SPIN",
    "MAX_BEHIND",
    "LATE_FRACTION",
]
