"""Where the worst cycles of a real-time run spend their time: a per-cycle phase trace.

:func:`trace_replay` runs :func:`falconlfd.loop.run_replay` against a real-time plant with
each phase of a cycle wrapped (the safety layer, the driver, the emulated Falcon's write,
the link's reads, the safety layer's checks with their forward kinematics, the reference,
the controller; what remains of the cycle is the log). Every wrapper adds the wall time
(``time.perf_counter_ns``) and the thread's CPU time (``time.thread_time_ns``) of its call
into preallocated ``(cycles, phases)`` arrays, so the trace allocates nothing per cycle
beyond what the wrapped calls do.

With ``CONFIG_PARAVIRT_TIME_ACCOUNTING`` (a KVM guest such as this machine) the thread's
CPU time excludes the time the hypervisor did not run the vCPU (steal), and under
SCHED_FIFO the loop's thread is not preempted inside the guest: so ``wall - cpu`` of a
phase that does not sleep is time stolen from it (or spent waiting in the guest's run
queue, shown separately by the process's involuntary context switches). The emulated
Falcon runs inline, on the loop's thread (its simulator steps inside ``link.write``):
a stall of the emulated device shows in that phase, not as a lost reply.

Wrapping costs about 5 us per phase (two clock reads and two thread-time reads, a system
call each) and two ``getrusage`` calls per cycle, about 50 us of a cycle in all: the traced
run is a diagnosis, not the figure the bench reports as its timing.
"""

from __future__ import annotations

import os
import resource
import time

import numpy as np

_THREAD = getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF)

#: Phases traced, in the order of a cycle; "driver" and "safety" are what the driver and
#: the safety layer spend outside the phases nested in them; "log" is the rest of the cycle.
PHASES = ("emulated Falcon (write + physics)", "link read", "driver (encode, decode, Reading)",
          "safety checks (FK, workspace, speed)", "safety (clamp, watchdog, lock)", "reference",
          "controller (incl. its FK tracker)", "log (rows, timing columns)")
_WRITE, _READ, _DRIVER, _CHECK, _SAFETY, _REF, _CTRL, _LOG = range(len(PHASES))
_TOTAL_DRIVER, _TOTAL_SAFETY, _CYCLE, _WAIT = range(len(PHASES), len(PHASES) + 4)


class PhaseTrace:
    """Per-cycle wall and CPU time (ns) of each phase of :data:`PHASES` (plus raw totals)."""

    def __init__(self, cycles: int) -> None:
        self.wall = np.zeros((cycles, len(PHASES) + 4), dtype=np.int64)
        self.cpu = np.zeros((cycles, len(PHASES) + 4), dtype=np.int64)
        self.k = 0  # the current cycle (row of the run log)
        self.cycle_start = (0, 0)
        self.cycle_end = (0, 0)
        #: per cycle: minor page faults and involuntary context switches of the loop's thread
        #: in its work (columns 0, 1) and in the wait before it (columns 2, 3)
        self.faults = np.zeros((cycles, 4), dtype=np.int64)
        self._ru = (0, 0)
        #: per cycle: time (ns) the loop's thread waited in the guest's run queue (runnable,
        #: another task on its CPU) in its work (column 0) and in the wait before it (1)
        self.runq = np.zeros((cycles, 2), dtype=np.int64)
        self._rq = 0
        try:
            self._schedstat = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError:
            self._schedstat = None

    def _run_delay(self) -> int:
        fd = self._schedstat
        return int(os.pread(fd, 64, 0).split()[1]) if fd is not None else 0

    def wrap(self, f, column: int):
        wall, cpu = self.wall, self.cpu
        clock, tclock = time.perf_counter_ns, time.thread_time_ns

        def traced(*args, **kw):
            t, c = clock(), tclock()
            try:
                return f(*args, **kw)
            finally:
                k = self.k
                wall[k, column] += clock() - t
                cpu[k, column] += tclock() - c
        return traced

    def start_cycle(self, f):
        """Wrap the safety layer's ``step``: the first thing a cycle does after its wait."""
        inner = self.wrap(f, _TOTAL_SAFETY)
        clock, tclock = time.perf_counter_ns, time.thread_time_ns

        def step(*args, **kw):
            self.k += 1
            t, c = self.cycle_start = (clock(), tclock())
            t0, c0 = self.cycle_end
            ru = resource.getrusage(_THREAD)
            f0, s0 = self._ru
            self._ru = ru.ru_minflt, ru.ru_nivcsw
            rq0, self._rq = self._rq, self._run_delay()
            if t0:  # the wait before this cycle: the pacer's sleep, then its spin
                self.wall[self.k, _WAIT] = t - t0
                self.cpu[self.k, _WAIT] = c - c0
                self.faults[self.k, 2] = ru.ru_minflt - f0
                self.faults[self.k, 3] = ru.ru_nivcsw - s0
                self.runq[self.k, 1] = self._rq - rq0
            return inner(*args, **kw)
        return step

    def end_cycle(self, log, k: int) -> None:
        """``on_cycle``: the end of the cycle's work (after the log's timing columns)."""
        t, c = self.cycle_start
        t1, c1 = self.cycle_end = (time.perf_counter_ns(), time.thread_time_ns())
        ru = resource.getrusage(_THREAD)
        f0, s0 = self._ru
        self._ru = ru.ru_minflt, ru.ru_nivcsw
        rq0, self._rq = self._rq, self._run_delay()
        if k == self.k and k:
            self.wall[k, _CYCLE] = t1 - t
            self.cpu[k, _CYCLE] = c1 - c
            self.faults[k, 0] = ru.ru_minflt - f0
            self.faults[k, 1] = ru.ru_nivcsw - s0
            self.runq[k, 0] = self._rq - rq0

    def close(self) -> None:
        if self._schedstat is not None:
            os.close(self._schedstat)
            self._schedstat = None

    def exclusive(self, which: np.ndarray) -> np.ndarray:
        """``(cycles, len(PHASES))`` times of each phase alone (nested phases subtracted)."""
        a = which[:, : len(PHASES)].copy()
        a[:, _DRIVER] = which[:, _TOTAL_DRIVER] - which[:, _WRITE] - which[:, _READ]
        a[:, _SAFETY] = which[:, _TOTAL_SAFETY] - which[:, _TOTAL_DRIVER] - which[:, _CHECK]
        a[:, _LOG] = which[:, _CYCLE] - which[:, _TOTAL_SAFETY] - which[:, _REF] - which[:, _CTRL]
        return a


def trace_replay(make_plant, controller, trajectory, **options):
    """``run_replay`` with every phase traced: ``(log, trace, faults)``; ``faults`` holds the
    process's minor and major page faults and voluntary and involuntary context switches
    during the run, and the steal time of every CPU (s, from ``/proc/stat``)."""
    from falconlfd.loop import run_replay
    from falconlfd.safety import SafePlant

    safe, dev = make_plant()
    link = dev.link
    n = int(round((options.get("settle", 0.0) + trajectory.duration + (options.get("approach") or 0.0))
                  / dev.dt)) + 16
    tr = PhaseTrace(n + 4096)
    link.write = tr.wrap(link.write, _WRITE)
    link.read = tr.wrap(link.read, _READ)
    dev.step = tr.wrap(dev.step, _TOTAL_DRIVER)
    safe._check_reading = tr.wrap(safe._check_reading, _CHECK)
    safe.step = tr.start_cycle(safe.step)
    controller.step = tr.wrap(controller.step, _CTRL)
    ref = trajectory.reference
    object.__setattr__(trajectory, "reference", tr.wrap(ref, _REF))
    assert isinstance(safe, SafePlant)
    ru0, st0 = resource.getrusage(resource.RUSAGE_SELF), steal_seconds()
    try:
        log = run_replay(safe, controller, trajectory, on_cycle=tr.end_cycle, **options)
    finally:
        object.__setattr__(trajectory, "reference", ref)
        tr.close()
    ru1, st1 = resource.getrusage(resource.RUSAGE_SELF), steal_seconds()
    faults = {"minflt": ru1.ru_minflt - ru0.ru_minflt, "majflt": ru1.ru_majflt - ru0.ru_majflt,
              "nvcsw": ru1.ru_nvcsw - ru0.ru_nvcsw, "nivcsw": ru1.ru_nivcsw - ru0.ru_nivcsw,
              "steal": [b - a for a, b in zip(st0, st1, strict=True)]}
    return log, tr, faults


def steal_seconds() -> list[float]:
    """Steal time (s) of each CPU so far, from ``/proc/stat`` (USER_HZ ticks); [] elsewhere."""
    try:
        with open("/proc/stat") as f:
            lines = [ln.split() for ln in f if ln.startswith("cpu") and ln[3] != " "]
    except OSError:
        return []
    hz = 100.0
    try:
        hz = float(os.sysconf("SC_CLK_TCK"))
    except (ValueError, OSError, AttributeError):
        pass
    return [int(ln[8]) / hz if len(ln) > 8 else 0.0 for ln in lines]


def worst_cycles(log, tr: PhaseTrace, count: int = 10) -> list[dict]:
    """The ``count`` cycles with the longest work: their phases' wall and CPU time (us)."""
    n = min(log.n, tr.k + 1)
    comp = np.nan_to_num(log.compute[1:n], nan=0.0)
    order = np.argsort(comp)[::-1][:count] + 1
    wall, cpu = tr.exclusive(tr.wall[:n]), tr.exclusive(tr.cpu[:n])
    out = []
    for k in order:
        j = int(np.argmax(wall[k]))
        out.append({"cycle": int(k), "compute_us": float(log.compute[k] * 1e6),
                    "late_us": float(log.late[k] * 1e6),
                    "cycle_cpu_us": float(tr.cpu[k, _CYCLE] / 1e3),
                    "minflt": int(tr.faults[k, 0]), "nivcsw": int(tr.faults[k, 1]),
                    "phase": PHASES[j], "phase_wall_us": float(wall[k, j] / 1e3),
                    "phase_cpu_us": float(cpu[k, j] / 1e3)})
    return out


def late_summary(log, tr: PhaseTrace, late: float = 0.0005) -> dict:
    """The cycles that started more than ``late`` seconds after their deadline: how many,
    their lateness in all (s), and how much of it the thread spent runnable in the guest's
    run queue (another task held its CPU: the guest's contention, which ``preempt=none``
    lengthens) against the rest, when it was neither running nor queued in the guest (its
    timer's wake-up came late or its vCPU was not running: the hypervisor)."""
    n = min(log.n, tr.k + 1)
    lat = np.nan_to_num(log.late[1:n], nan=0.0)
    sel = lat > late
    total = float(lat[sel].sum())
    queued = float(np.minimum(tr.runq[1:n, 1][sel] * 1e-9, lat[sel]).sum())
    return {"late_cycles": int(sel.sum()), "lateness": total, "run_queue": queued,
            "host": total - queued, "late_max": float(lat.max()) if lat.size else 0.0}


def summary(log, tr: PhaseTrace) -> dict:
    """Per phase: p50, p99, max of the wall time (us); and over all cycles, how much of the
    time above 500 us of a cycle's work was CPU time (the rest: stolen or waiting)."""
    n = min(log.n, tr.k + 1)
    wall, cpu = tr.exclusive(tr.wall[1:n]), tr.exclusive(tr.cpu[1:n])
    rows = {}
    for j, name in enumerate(PHASES):
        w = wall[:, j] / 1e3
        rows[name] = (float(np.percentile(w, 50)), float(np.percentile(w, 99)), float(w.max()),
                      float(np.max(w - cpu[:, j] / 1e3)))
    cyc_w, cyc_c = tr.wall[1:n, _CYCLE] / 1e3, tr.cpu[1:n, _CYCLE] / 1e3
    slow = cyc_w > 500.0
    return {"phases": rows, "slow_cycles": int(slow.sum()),
            "slow_wall_us": float(cyc_w[slow].sum()), "slow_cpu_us": float(cyc_c[slow].sum())}


def spin_gaps(seconds: float, threshold: float = 200e-6, burst: float = 0.0005) -> dict:
    """A bare busy loop on the clock, no work at all, in the loop's process state (GC off,
    SCHED_FIFO, memory locked when permitted): every gap longer than ``threshold`` between
    two clock reads is time the thread did not run. Spins in bursts of ``burst`` seconds
    with as long a sleep after each (under the kernel's real-time throttling). For each gap
    the thread's CPU time over it says how much of it the thread was on the CPU; with
    paravirtual steal accounting the rest is steal (the hypervisor ran something else) or,
    without SCHED_FIFO, preemption (counted as involuntary context switches).

    Returns ``gaps``, ``max_gap``, ``gap_time``, ``stolen`` (s of the gaps' time off the
    CPU), ``spun`` (s spinning), ``nivcsw``, ``steal`` (per CPU, s, from /proc/stat)."""
    from falconlfd.loop._realtime import _realtime_context

    clock, tclock = time.perf_counter_ns, time.thread_time_ns
    thr, burst_ns = int(threshold * 1e9), int(burst * 1e9)
    cap = 100_000
    gap = np.zeros(cap, dtype=np.int64)
    off = np.zeros(cap, dtype=np.int64)
    n = 0
    spun = 0
    meta: dict = {}
    ru0, st0 = resource.getrusage(_THREAD), steal_seconds()
    with _realtime_context(True, 10, meta):
        t_end = clock() + int(seconds * 1e9)
        last = clock()
        while last < t_end:
            c_prev = tclock()
            b0 = last = clock()
            end = b0 + burst_ns
            while last < end:
                c = tclock()
                t = clock()
                if t - last > thr and n < cap:
                    # the thread's CPU time from the previous read to this one: a second
                    # thread-time read bounds it (the gap sits between c_prev and c)
                    gap[n] = t - last
                    off[n] = (t - last) - (c - c_prev)
                    n += 1
                c_prev = c
                last = clock()
            spun += last - b0
            time.sleep(burst)
    ru1, st1 = resource.getrusage(_THREAD), steal_seconds()
    g, o = gap[:n], np.clip(off[:n], 0, None)
    return {"gaps": n, "max_gap": float(g.max() * 1e-9) if n else 0.0, "gap_time": float(g.sum() * 1e-9),
            "stolen": float(min(o.sum(), g.sum()) * 1e-9), "spun": spun * 1e-9,
            "nivcsw": ru1.ru_nivcsw - ru0.ru_nivcsw, "minflt": ru1.ru_minflt - ru0.ru_minflt,
            "steal": [b - a for a, b in zip(st0, st1, strict=True)], "meta": meta}
