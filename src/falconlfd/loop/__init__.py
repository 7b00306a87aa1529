r"""The control loop: a controller against a plant at 1 kHz, in real or virtual time.

Only the loop owns time. :func:`run_replay` follows a trajectory with a controller (after a
smooth approach from wherever the grip is); :func:`run_record` lets a helper move the grip
(zero torque or gravity compensation) and feeds every sample to a recorder. Both log every
cycle into a :class:`RunLog` and write zero torque on every exit path: normal end,
exception, safety stop, ``KeyboardInterrupt`` (and SIGTERM or SIGHUP, which a run turns
into ``KeyboardInterrupt`` while it lasts, when it runs in the main thread).

Timing. For a plant in virtual time (``plant.realtime`` False, the simulator) the loop runs
as fast as it computes. For a device it holds the period with a *sleep-then-spin*
schedule: ``time.sleep`` until ``spin`` seconds before the deadline, then a busy wait on
``time.perf_counter_ns``. While a real-time run lasts, the garbage collector is disabled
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
==============  ==========================================  =======  ============
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._io import atomic_path
from ..errors import InputError
from ..plant import Plant, PlantError, Reading

__all__ = [
    "RunLog",
    "Recording",
    "NotHomedError",
    "run_replay",
    "run_record",
    "minimum_jerk",
    "PHASE_APPROACH",
    "PHASE_TRAJECTORY",
    "PHASE_SETTLE",
    "PHASE_WAITING",
    "PHASE_RECORDING",
    "LED_GREEN",
    "LED_BLUE",
    "LED_RED",
]

#: Row phases of a replay log.
PHASE_APPROACH, PHASE_TRAJECTORY, PHASE_SETTLE = 0, 1, 2
#: Row phases of a record log (waiting for the start trigger, recording).
PHASE_WAITING, PHASE_RECORDING = 0, 1
#: LED bits of the Falcon (FALCON.md section 9); the loop shows its state with them.
LED_GREEN, LED_BLUE, LED_RED = 0x02, 0x04, 0x08

#: Default lead time of the busy wait before each deadline (s).
SPIN = 0.0004
#: When a real-time loop falls this many periods behind, it re-anchors its schedule
#: instead of running a burst of back-to-back cycles.
MAX_BEHIND = 3


class NotHomedError(PlantError):
    """The plant reports un-homed encoders: positions would be meaningless."""


# --------------------------------------------------------------------------------------
# the log
#: name -> (per-row shape, dtype, unit, description)
_COLUMNS: dict[str, tuple[tuple[int, ...], Any, str, str]] = {
    "t": ((), np.float64, "s", "reference time; in a replay the trajectory's own time"),
    "phase": ((), np.int8, "1", "replay: 0 approach, 1 trajectory, 2 settle; record: 0 waiting, 1 recording"),
    "plant_t": ((), np.float64, "s", "Reading.t of the plant"),
    "ticks": ((3,), np.int32, "count", "encoder counts"),
    "buttons": ((), np.uint8, "1", "grip buttons bitmask"),
    "x_d": ((3,), np.float64, "m", "desired position"),
    "xd_d": ((3,), np.float64, "m/s", "desired velocity"),
    "xdd_d": ((3,), np.float64, "m/s^2", "desired acceleration"),
    "x": ((3,), np.float64, "m", "position estimate (controller state)"),
    "v": ((3,), np.float64, "m/s", "velocity estimate (controller state)"),
    "e": ((3,), np.float64, "m", "tracking error x - x_d"),
    "s": ((3,), np.float64, "m/s", "sliding variable e_dot + Lambda e"),
    "tau": ((3,), np.float64, "count", "torque commanded (model counts, before the firmware clamp)"),
    "gamma_hat": ((), np.float64, "1", "payload estimate, m_hat = gamma_hat m_bar"),
    "m_hat": ((), np.float64, "count s^2/m^2", "mass used by the controller"),
    "wall": ((), np.float64, "s", "wall-clock start of the cycle, from the first cycle"),
    "period": ((), np.float64, "s", "wall[k] - wall[k-1] (NaN in row 0)"),
    "overrun": ((), np.bool_, "1", "the cycle's work ended after the next deadline"),
    "compute": ((), np.float64, "s", "duration of the cycle's work (plant step, controller, log)"),
}
_TRUTH_COLUMNS: dict[str, tuple[tuple[int, ...], Any, str, str]] = {
    "truth_x": ((3,), np.float64, "m", "true position (simulated plants only)"),
    "truth_v": ((3,), np.float64, "m/s", "true velocity (simulated plants only)"),
    "truth_payload": ((), np.float64, "as Reading.truth['payload']", "true payload (simulated plants only)"),
}


def _fill(dtype) -> Any:
    if np.issubdtype(dtype, np.floating):
        return np.nan
    return 0


class RunLog:
    """Every cycle of one run, as numpy columns (see the module's symbol table).

    While the run lasts the columns are preallocated buffers of which the first ``n`` rows
    are valid (an ``on_cycle`` callback reads row ``k``); when it ends they are trimmed to
    ``n`` rows. ``truth_x``, ``truth_v``, ``truth_payload`` exist only when the plant
    reported ``Reading.truth``.

    Attributes
    ----------
    n : int
        Rows written.
    dt : float
        Control period (s).
    realtime : bool
        Whether the run held wall-clock time.
    start_index : int
        First row of the trajectory part of a replay (after the approach); 0 otherwise.
    meta : dict
        Plant and controller names, scheduler facts, ``stop_reason``, ``error``.
    """

    t: np.ndarray
    phase: np.ndarray
    plant_t: np.ndarray
    ticks: np.ndarray
    buttons: np.ndarray
    x_d: np.ndarray
    xd_d: np.ndarray
    xdd_d: np.ndarray
    x: np.ndarray
    v: np.ndarray
    e: np.ndarray
    s: np.ndarray
    tau: np.ndarray
    gamma_hat: np.ndarray
    m_hat: np.ndarray
    wall: np.ndarray
    period: np.ndarray
    overrun: np.ndarray
    compute: np.ndarray

    def __init__(self, capacity: int, dt: float, realtime: bool, meta: dict | None = None) -> None:
        self.n = 0
        self.dt = float(dt)
        self.realtime = bool(realtime)
        self.start_index = 0
        self.meta: dict[str, Any] = dict(meta or {})
        self.has_truth = False
        self._capacity = max(int(capacity), 16)
        for name, (shape, dtype, _, _) in _COLUMNS.items():
            setattr(self, name, np.full((self._capacity, *shape), _fill(dtype), dtype=dtype))

    # ---- filling (the loop) ------------------------------------------------------------
    @property
    def columns(self) -> tuple[str, ...]:
        """Names of the columns present."""
        names = tuple(_COLUMNS)
        return names + tuple(_TRUTH_COLUMNS) if self.has_truth else names

    def _ensure(self, k: int) -> None:
        if k < self._capacity:
            return
        new = max(2 * self._capacity, k + 1)
        for name in self.columns:
            old = getattr(self, name)
            buf = np.full((new, *old.shape[1:]), _fill(old.dtype), dtype=old.dtype)
            buf[: self._capacity] = old[: self._capacity]
            setattr(self, name, buf)
        self._capacity = new

    def _add_truth(self) -> None:
        for name, (shape, dtype, _, _) in _TRUTH_COLUMNS.items():
            setattr(self, name, np.full((self._capacity, *shape), _fill(dtype), dtype=dtype))
        self.has_truth = True

    def _trim(self) -> None:
        for name in self.columns:
            setattr(self, name, getattr(self, name)[: self.n].copy())
        self._capacity = self.n

    # ---- reading -------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.n

    def rows(self, phase: int) -> np.ndarray:
        """Boolean mask of the rows of one phase (for example :data:`PHASE_TRAJECTORY`)."""
        return self.phase[: self.n] == phase

    def period_stats(self) -> dict[str, float]:
        """Period statistics of the run, in seconds (``missed`` and ``cycles`` are counts).

        ``error_*`` are statistics of ``|period - dt|`` over rows 1..n-1; ``missed`` counts
        the cycles whose work ended after the next deadline. In virtual time the periods are
        compute times, not a schedule, and ``missed`` is 0 by definition.
        """
        n = self.n
        per = self.period[1:n]
        out: dict[str, float] = {"cycles": float(n), "dt": self.dt, "realtime": float(self.realtime)}
        if per.size == 0:
            return out | {k: math.nan for k in ("period_p50", "period_p99", "period_max", "error_p50",
                                                "error_p99", "error_max", "compute_p50",
                                                "compute_p99", "compute_max")} | {"missed": 0.0}
        err = np.abs(per - self.dt)
        comp = self.compute[:n]
        out.update(
            period_p50=float(np.percentile(per, 50)), period_p99=float(np.percentile(per, 99)),
            period_max=float(per.max()),
            error_p50=float(np.percentile(err, 50)), error_p99=float(np.percentile(err, 99)),
            error_max=float(err.max()),
            compute_p50=float(np.percentile(comp, 50)), compute_p99=float(np.percentile(comp, 99)),
            compute_max=float(comp.max()),
            missed=float(np.count_nonzero(self.overrun[:n])) if self.realtime else 0.0,
        )
        return out

    # ---- files ---------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the log to HDF5 (atomically): one dataset per column with ``unit`` and
        ``description`` attributes; ``dt``, ``realtime``, ``start_index`` and ``meta`` as
        attributes of the root."""
        import h5py

        with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
            f.attrs["format"] = "falconlfd.runlog"
            f.attrs["version"] = 1
            f.attrs["dt"] = self.dt
            f.attrs["realtime"] = self.realtime
            f.attrs["start_index"] = self.start_index
            for key, val in self.meta.items():
                f.attrs[f"meta.{key}"] = val if isinstance(val, int | float | bool | str) else repr(val)
            specs = _COLUMNS | (_TRUTH_COLUMNS if self.has_truth else {})
            for name, (_, _, unit, desc) in specs.items():
                ds = f.create_dataset(name, data=getattr(self, name)[: self.n], compression="gzip",
                                      compression_opts=4, shuffle=True)
                ds.attrs["unit"] = unit
                ds.attrs["description"] = desc

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> RunLog:
        """Read a log written by :meth:`save`."""
        import h5py

        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != "falconlfd.runlog":
                raise InputError(f"{path}: not a falconlfd run log (format attribute missing)")
            n = int(f["t"].shape[0])
            log = cls(n, float(f.attrs["dt"]), bool(f.attrs["realtime"]))
            log.start_index = int(f.attrs["start_index"])
            log.meta = {k[5:]: (v.item() if hasattr(v, "item") else v)
                        for k, v in f.attrs.items() if k.startswith("meta.")}
            if "truth_x" in f:
                log._add_truth()
            for name in log.columns:
                if name in f:
                    getattr(log, name)[:n] = f[name][...]
            log.n = n
        log._trim()
        return log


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


# --------------------------------------------------------------------------------------
# reference for the approach
def minimum_jerk(p0: np.ndarray, p1: np.ndarray, T: float, t: float,
                 out: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    r"""Rest-to-rest minimum-jerk motion from ``p0`` to ``p1`` in ``T`` seconds, at ``t``.

    .. math::
        x(t) = p_0 + (p_1 - p_0)(10\sigma^3 - 15\sigma^4 + 6\sigma^5), \quad \sigma = t / T

    (Flash and Hogan 1985, doi:10.1523/JNEUROSCI.05-07-01688.1985). Writes position,
    velocity and acceleration into the three arrays of ``out``; holds the end points
    outside [0, T].
    """
    x, xd, xdd = out
    if t <= 0.0 or T <= 0.0 or t >= T:
        x[:] = p0 if (t <= 0.0 and T > 0.0) else p1
        xd[:] = 0.0
        xdd[:] = 0.0
        return
    sig = t / T
    a = sig**3 * (10.0 - 15.0 * sig + 6.0 * sig * sig)
    b = 30.0 * sig**2 * (1.0 - sig) ** 2 / T
    c = 60.0 * sig * (1.0 - sig) * (1.0 - 2.0 * sig) / (T * T)
    d = p1 - p0
    np.multiply(d, a, out=x)
    x += p0
    np.multiply(d, b, out=xd)
    np.multiply(d, c, out=xdd)


# --------------------------------------------------------------------------------------
# real-time schedule
_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30


@contextlib.contextmanager
def _realtime_context(enabled: bool, priority: int | None, meta: dict) -> Iterator[None]:
    """GC off, timer slack 1 ns, SCHED_FIFO when permitted; all restored on exit."""
    meta.setdefault("gc_disabled", False)
    meta.setdefault("sched_fifo", False)
    meta.setdefault("timer_slack_ns", -1)
    if not enabled:
        yield
        return
    gc_was = gc.isenabled()
    gc.collect()
    gc.disable()
    meta["gc_disabled"] = True
    libc = None
    old_slack = None
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        old_slack = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
        if libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0:
            meta["timer_slack_ns"] = 1
    old_policy = None
    if priority is not None and hasattr(os, "sched_setscheduler"):
        try:
            old_policy = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
            meta["sched_fifo"] = True
        except (OSError, ValueError) as exc:
            meta["sched_fifo_error"] = f"{type(exc).__name__}: {exc}"
            old_policy = None
    try:
        yield
    finally:
        if old_policy is not None:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, old_policy[0], old_policy[1])
        if libc is not None and old_slack is not None and old_slack > 0:
            with contextlib.suppress(Exception):
                libc.prctl(_PR_SET_TIMERSLACK, old_slack, 0, 0, 0)
        if gc_was:
            gc.enable()


@contextlib.contextmanager
def _terminate_as_interrupt(meta: dict) -> Iterator[None]:
    """While a run lasts, SIGTERM and SIGHUP raise ``KeyboardInterrupt`` in the loop, so
    ``kill`` or a closed terminal also take the zero-torque exit path (main thread only)."""
    installed = {}
    if threading.current_thread() is threading.main_thread():
        def interrupt(signum, frame):
            raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")

        for sig in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)):
            if sig is None:
                continue
            with contextlib.suppress(ValueError, OSError):
                installed[sig] = signal.signal(sig, interrupt)
    meta["signals_handled"] = ",".join(signal.Signals(s).name for s in installed) or "none"
    try:
        yield
    finally:
        for sig, old in installed.items():
            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, old)


class _Pacer:
    """Holds the period: ``wait()`` returns at the next deadline (real time) or at once."""

    def __init__(self, dt: float, realtime: bool, spin: float = SPIN) -> None:
        self.dt_ns = int(round(dt * 1e9))
        self.realtime = realtime
        self.spin_ns = int(spin * 1e9)
        self.deadline = time.perf_counter_ns()
        self.t0 = self.deadline

    def start(self) -> int:
        self.t0 = self.deadline = time.perf_counter_ns()
        return self.t0

    def wait(self) -> int:
        """Advance the deadline by one period and wait for it; return the wall time (ns)."""
        self.deadline += self.dt_ns
        now = time.perf_counter_ns()
        if not self.realtime:
            return now
        behind = now - self.deadline
        if behind > MAX_BEHIND * self.dt_ns:  # far behind: re-anchor, do not burst
            self.deadline = now
            return now
        rest = self.deadline - now - self.spin_ns
        if rest > 0:
            time.sleep(rest * 1e-9)
        while True:
            now = time.perf_counter_ns()
            if now >= self.deadline:
                return now


# --------------------------------------------------------------------------------------
# shared plumbing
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
        except Exception as exc:  # reported to the caller through the log and the exception
            return exc
    return KeyboardInterrupt("interrupted while writing zero torque")


def _wrap_safety(plant, safety):
    if safety is None:
        return plant
    from ..safety import SafePlant, SafetyLimits

    if isinstance(safety, SafePlant):
        return safety
    if isinstance(safety, SafetyLimits):
        return SafePlant(plant, safety)
    raise InputError(f"safety must be None, a SafetyLimits or a SafePlant, got {type(safety).__name__}")


def _check_homed(r: Reading, plant) -> None:
    if not r.homed:
        raise NotHomedError(
            f"{plant.name}: the encoders are not homed, so positions would be wrong; home the "
            "device first (the USB driver guides you through it: pull the grip fully out, then "
            "push it in)")


class _Fk:
    """Warm-started forward kinematics of the ticks (for rows without a controller)."""

    def __init__(self) -> None:
        from .. import _kernels, kinematics

        self._fk = _kernels.fk
        self._ticks_to_angles = kinematics.ticks_to_angles
        self.guess = np.array([0.0, 0.0, 0.11])
        self.J = np.empty((3, 3))
        self.p = np.empty(3)

    def __call__(self, ticks) -> np.ndarray:
        """Position (m) for encoder ``ticks``; NaN where forward kinematics fails."""
        q = self._ticks_to_angles(np.asarray(ticks))
        g = self.guess
        _, _, ok = self._fk(q[0], q[1], q[2], g[0], g[1], g[2], 1e-9, 30, 12, self.p, self.J)
        if ok:
            g[:] = self.p
            return self.p.copy()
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


@dataclass
class _Run:
    """Exit bookkeeping shared by the two modes."""

    plant: Any
    log: RunLog
    stop_reason: str = "completed"

    def finish(self, exc: BaseException | None) -> None:
        zero_err = _write_zero(self.plant)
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


# --------------------------------------------------------------------------------------
# replay
def run_replay(plant: Plant, controller, trajectory, *, approach: float | None = None,
               settle: float = 0.0, safety=None, on_cycle: Callable[[RunLog, int], None] | None = None,
               stop=None, realtime_priority: int | None = 10, spin: float = SPIN) -> RunLog:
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
        If given, first move for this many seconds (minimum jerk, rest to rest) from the
        grip's position at reset to ``trajectory.start``. Rows of the approach have phase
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
        Busy-wait lead before each deadline (s), real-time plants only.

    Returns
    -------
    RunLog
        ``log.t`` is the trajectory's time on the trajectory rows (``log.start_index`` is the
        first of them), so ``log.x`` compares directly with the trajectory at ``log.t``.

    Raises
    ------
    NotHomedError, PlantError, SafetyStop, KeyboardInterrupt, or what the controller
    raised; zero torque has been written before it propagates, and the partial log is
    attached to the exception as ``exc.run_log``.
    """
    if approach is not None and not (math.isfinite(approach) and approach > 0):
        raise InputError(f"approach must be a positive duration in seconds or None, got {approach!r}")
    if not (math.isfinite(settle) and settle >= 0):
        raise InputError(f"settle must be a non-negative duration in seconds, got {settle!r}")
    plant = _wrap_safety(plant, safety)
    dt = float(plant.dt)
    t_start = float(np.asarray(trajectory.t)[0])
    duration = float(trajectory.duration)
    n_app = int(round(approach / dt)) if approach else 0
    n_traj = int(math.floor(duration / dt + 1e-9)) + 1
    n_settle = int(round(settle / dt))
    n = n_app + n_traj + n_settle
    log = RunLog(n, dt, plant.realtime, meta={
        "mode": "replay", "plant": plant.name, "controller": getattr(controller, "name", "?"),
        "approach": float(approach or 0.0), "settle": float(settle)})
    log.start_index = n_app
    run = _Run(plant, log)
    should_stop = _as_stop(stop)
    p_goal = np.asarray(trajectory.start, dtype=float).reshape(3)
    ref = (np.empty(3), np.empty(3), np.empty(3))
    pacer = _Pacer(dt, plant.realtime, spin)
    realtime = bool(plant.realtime)
    exc_out: BaseException | None = None
    with _terminate_as_interrupt(log.meta), _realtime_context(plant.realtime, realtime_priority, log.meta):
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
            tau = None
            wall0 = pacer.start()
            prev = wall0
            for k in range(n):
                if k == 0:
                    now = wall0
                else:
                    now = pacer.wait()
                    leds = LED_BLUE if k < n_app else LED_GREEN
                    r = plant.step(tau, leds)
                # reference at this row's time
                if k < n_app:
                    t_k = t_start - (n_app - k) * dt
                    minimum_jerk(p0, p_goal, n_app * dt, k * dt, ref)
                    x_d, xd_d, xdd_d = ref
                    log.phase[k] = PHASE_APPROACH
                else:
                    t_k = t_start + (k - n_app) * dt
                    x_d, xd_d, xdd_d = trajectory.reference(t_k)
                    log.phase[k] = PHASE_TRAJECTORY if k < n_app + n_traj else PHASE_SETTLE
                tau = _controller_step(plant, controller, r, x_d, xd_d, xdd_d)
                log.t[k] = t_k
                log.x_d[k] = x_d
                log.xd_d[k] = xd_d
                log.xdd_d[k] = xdd_d
                _log_reading(log, k, r)
                _log_state(log, k, controller.state)
                log.wall[k] = (now - wall0) * 1e-9
                if k:
                    log.period[k] = (now - prev) * 1e-9
                prev = now
                end = time.perf_counter_ns()
                log.compute[k] = (end - now) * 1e-9
                log.overrun[k] = realtime and end > pacer.deadline + pacer.dt_ns
                log.n = k + 1
                if on_cycle is not None:
                    on_cycle(log, k)
                if should_stop():
                    run.stop_reason = "stop"
                    break
        except BaseException as exc:
            exc_out = exc
            raise
        finally:
            run.finish(exc_out)
    return log


def _controller_step(plant, controller, r, x_d, xd_d, xdd_d) -> np.ndarray:
    try:
        tau = controller.step(r, x_d, xd_d, xdd_d)
    except Exception as exc:
        trip = getattr(plant, "trip", None)
        if trip is not None:  # a SafePlant: latch zero torque and raise SafetyStop from exc
            trip("controller", f"the controller raised {type(exc).__name__}: {exc}", cause=exc)
        raise
    return tau


# --------------------------------------------------------------------------------------
# record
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
               realtime_priority: int | None = 10, spin: float = SPIN) -> Recording:
    """Let a helper move the grip and record every sample.

    The plant runs with zero torque (``controller=None``) or under a controller that ignores
    the reference, typically ``"gravity"`` (gravity compensation at the nominal mass, made
    with :func:`falconlfd.control.make_controller`). Recording starts when ``start_button``
    is pressed (a rising edge of that bit of ``Reading.buttons``) or ``start`` is set, and
    stops when ``stop_button`` is pressed again, ``stop`` is set or ``duration`` seconds of
    recording have passed. Each recorded cycle calls ``recorder.append(t, ticks, buttons)``
    with ``t`` counted from the first recorded sample, so the recorder's journal keeps every
    sample even if the session is interrupted; ``recorder.close()`` is called on every exit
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
    """
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputError(f"duration must be a positive number of seconds or None, got {duration!r}")
    if wait_timeout is not None and not (math.isfinite(wait_timeout) and wait_timeout > 0):
        raise InputError(f"wait_timeout must be a positive number of seconds or None, got {wait_timeout!r}")
    if not (math.isfinite(limit) and limit > 0):
        raise InputError(f"limit must be a positive number of seconds, got {limit!r}")
    ctrl = _make_record_controller(controller)
    plant = _wrap_safety(plant, safety)
    dt = float(plant.dt)
    est = min(duration if duration else 60.0, limit) + (wait_timeout if wait_timeout else 10.0)
    log = RunLog(int(est / dt) + 16, dt, plant.realtime, meta={
        "mode": "record", "plant": plant.name,
        "controller": getattr(ctrl, "name", "zero torque") if ctrl is not None else "zero torque"})
    run = _Run(plant, log)
    start_now = _as_stop(start) if start is not None else (lambda: start_button is None)
    should_stop = _as_stop(stop)
    n_rec_max = int(round(min(duration, limit) / dt)) if duration else int(round(limit / dt))
    cap_reason = "duration" if duration and duration <= limit else "limit"
    n_wait_max = int(round(wait_timeout / dt)) if wait_timeout else None
    fk = _Fk()
    zero = np.zeros(3)
    pacer = _Pacer(dt, plant.realtime, spin)
    realtime = bool(plant.realtime)
    exc_out: BaseException | None = None
    samples = 0
    demo = None
    with _terminate_as_interrupt(log.meta), _realtime_context(plant.realtime, realtime_priority, log.meta):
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
            wall0 = pacer.start()
            prev = wall0
            k = 0
            while True:
                if k == 0:
                    now = wall0
                else:
                    now = pacer.wait()
                    r = plant.step(tau, LED_GREEN if recording else LED_BLUE)
                log._ensure(k)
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
                log.wall[k] = (now - wall0) * 1e-9
                if k:
                    log.period[k] = (now - prev) * 1e-9
                prev = now
                end = time.perf_counter_ns()
                log.compute[k] = (end - now) * 1e-9
                log.overrun[k] = realtime and end > pacer.deadline + pacer.dt_ns
                log.n = k + 1
                if on_cycle is not None:
                    on_cycle(log, k)
                if run.stop_reason in ("duration", "limit"):
                    break
                k += 1
        except BaseException as exc:
            exc_out = exc
            raise
        finally:
            run.finish(exc_out)
            close_err = None
            try:
                demo = recorder.close()
            except Exception as exc:
                close_err = exc
            if close_err is not None:
                if exc_out is None:
                    raise close_err
                exc_out.add_note(f"closing the recorder also failed: {close_err}")
    log.meta["samples"] = samples
    return Recording(demo, log, samples, run.stop_reason)
