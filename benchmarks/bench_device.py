"""Device benchmarks: the per-cycle costs of the device path, and the 1 kHz real-time loop
against the emulated Falcon (issue 9's targets).

Rows:

* packet encode + decode, one driver exchange, one emulated-Falcon step, and the per-cycle
  costs of the reference (``Trajectory.reference``), of the scripted hand
  (``MinimumJerkReach.position``) and of the recorder (``DemonstrationRecorder.append``);
* a long real-time replay (default 60 s at 1 kHz; adaptive controller, safety layer with
  the watchdog off so the whole schedule is measured) beside a *sleep-only baseline* in
  the same run (the same pacer holding the same period with ``time.sleep`` alone, no
  spin, no device, no work): period error p99 and max, missed deadlines per 10,000
  (deadline ``t0 + k dt``, late by more than half a period or skipped);
* real-time replays of the paper's trajectory in a row under the default safety limits
  (watchdog 5 ms, heartbeat on): how many complete without a safety stop;
* the paper's trajectory replayed in real time with 1 % of the replies dropped at random
  beside the same replay without drops: tracking error (true position against the
  reference, RMS over the trajectory rows), and the re-sends.

Only the device benchmark: ``python benchmarks/run.py device`` (or this file directly:
``python benchmarks/bench_device.py [--seconds 60] [--baseline 20] [--replays 20]``).
The figures depend on the machine's load (printed as the load average before and after).
"""

from __future__ import annotations

import argparse
import os
import resource
import struct
import sys
import time

import numpy as np

from _harness import Row, per_call, verdict
from _phases import late_summary, spin_gaps, steal_seconds, summary, trace_replay, worst_cycles
from falconlfd import dynamics as dyn
from falconlfd.control import make_controller
from falconlfd.device import emulated_falcon
from falconlfd.device.falcon import FalconDevice
from falconlfd.device.protocol import decode_status, encode_command, encode_status
from falconlfd.loop import LATE_FRACTION, PHASE_TRAJECTORY, run_replay
from falconlfd.loop._realtime import _Pacer, _realtime_context
from falconlfd.safety import SafePlant, SafetyLimits, SafetyStop
from falconlfd.trajectory import minimum_jerk_trajectory
from falconlfd.units import model_to_firmware

#: Defaults of the issue (override with environment variables for a quick look).
SECONDS = float(os.environ.get("FALCONLFD_BENCH_SECONDS", "60"))
BASELINE = float(os.environ.get("FALCONLFD_BENCH_BASELINE", "20"))
REPLAYS = int(os.environ.get("FALCONLFD_BENCH_REPLAYS", "20"))
DROP_RATE = 0.01


class _Echo:
    """A link that answers every command at once with a fixed status packet."""

    name = "echo"
    packet = encode_status((-520, 12, 300), 0x70)

    def write(self, data):
        return len(data)

    def read(self, n, timeout):
        return self.packet

    def set_baudrate(self, baud):
        return baud

    def set_latency_timer(self, ms):
        pass

    def purge(self):
        pass

    def close(self):
        pass


def _schedule_stats(late: np.ndarray, slots: int, dt: float, period: np.ndarray) -> dict:
    err = np.abs(period - dt)
    missed = int(np.count_nonzero(late > LATE_FRACTION * dt)) + (slots - late.size)
    return {"error_p99": float(np.percentile(err, 99)), "error_max": float(err.max()),
            "missed": missed, "per_10k": 1e4 * missed / slots, "late_max": float(late.max())}


def sleep_only_baseline(seconds: float, dt: float = 0.001) -> dict:
    """The pacer alone holding ``dt`` with ``time.sleep`` (no spin, no work), same process state."""
    n = int(round(seconds / dt))
    wall = np.empty(n, dtype=np.int64)
    late = np.empty(n)
    slot = np.empty(n, dtype=np.int64)
    meta: dict = {}
    pacer = _Pacer(dt, True, spin=0.0)
    with _realtime_context(True, 10, meta):
        wall[0] = pacer.start()
        late[0] = 0.0
        slot[0] = 0
        for k in range(1, n):
            now = pacer.wait()
            wall[k] = now
            late[k] = (now - pacer.deadline) * 1e-9
            slot[k] = pacer.slot
    return _schedule_stats(late, int(slot[-1]) + 1, dt, np.diff(wall) * 1e-9)


def _paper_trajectory():
    from falconlfd.experiment import Scenario, _demonstrate

    return _demonstrate(Scenario())[2]


_START = (0.0, -0.03, 0.11)


def _long_plant():
    dev = emulated_falcon(seed=0, homed=True, realtime=True, link_options={"p0": _START})
    return SafePlant(dev, SafetyLimits(watchdog=None)), dev


def long_run(seconds: float):
    """A real-time replay of ``seconds`` against the emulated Falcon (watchdog off: the whole
    schedule is measured rather than stopped at the first late cycle). Returns the log and
    what the process went through meanwhile: involuntary context switches, minor and major
    page faults, steal time per CPU (s)."""
    safe, dev = _long_plant()
    traj = minimum_jerk_trajectory(_START, (0.0, 0.03, 0.13), seconds - 0.5, rate=1000.0)
    ru0, st0 = resource.getrusage(resource.RUSAGE_SELF), steal_seconds()
    log = run_replay(safe, make_controller("adaptive"), traj, settle=0.5, approach=0)
    ru1, st1 = resource.getrusage(resource.RUSAGE_SELF), steal_seconds()
    dev.close()
    return log, {"nivcsw": ru1.ru_nivcsw - ru0.ru_nivcsw, "minflt": ru1.ru_minflt - ru0.ru_minflt,
                 "majflt": ru1.ru_majflt - ru0.ru_majflt,
                 "steal": [b - a for a, b in zip(st0, st1, strict=True)]}


def traced_run(seconds: float):
    """The long run's replay, shorter, with every phase of every cycle timed (wall and the
    thread's CPU time): where the slow cycles lose their time."""
    traj = minimum_jerk_trajectory(_START, (0.0, 0.03, 0.13), seconds - 0.5, rate=1000.0)
    log, tr, _ = trace_replay(_long_plant, make_controller("adaptive"), traj, settle=0.5, approach=0)
    return log, tr


def _tracking_rms(log) -> float:
    """RMS distance (m) of the true position from the reference over the trajectory rows done."""
    sl = log.rows(PHASE_TRAJECTORY)
    err = np.linalg.norm(log.truth_x[sl] - log.x_d[sl], axis=1)
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan")


def replay_paper(traj, *, seed: int, drop_rate: float = 0.0, limits: SafetyLimits | None = None,
                 clock=None):
    """One real-time replay of the paper's trajectory (approach from the rest pose). With a
    :class:`~falconlfd.clock.FakeClock` the same replay runs on exact wire timing (reply
    0.2 ms after its command), whatever the machine's load."""
    options = {"drop_rate": drop_rate}
    if clock is not None:
        options["reply_latency"] = 0.0002
    dev = emulated_falcon(seed=seed, homed=True, realtime=True, link_options=options, clock=clock)
    try:
        return run_replay(dev, make_controller("adaptive"), traj, approach=1.0, clock=clock,
                          safety=limits if limits is not None else SafetyLimits(heartbeat=True))
    finally:
        dev.close()


def _attempt(traj, **kw):
    """``(log, None)`` for a replay that completed, ``(partial log, trigger)`` for a safety stop."""
    try:
        return replay_paper(traj, **kw), None
    except SafetyStop as exc:
        return exc.run_log, exc.trigger


def run(seconds: float = SECONDS, baseline: float = BASELINE, replays: int = REPLAYS) -> list[Row]:
    rows = []
    load0 = os.getloadavg()
    forces = (1234, -2048, 77)
    status = encode_status((-520, 12, 300), 0x71)
    t_codec = per_call(lambda: (encode_command(forces, 2), decode_status(status)), number=20000)
    fmt = struct.Struct("<hhhB")
    raw = fmt.pack(-520, 12, 300, 0x71)
    t_struct = per_call(lambda: (fmt.pack(*forces, 2), fmt.unpack(raw)), number=20000)
    rows.append(Row("device", "packet encode + decode per cycle", t_codec * 1e6, "us",
                    f"struct pack+unpack {t_struct * 1e6:.2f} us"))
    tau = np.array([100.0, -200.0, 300.0])
    t_conv = per_call(lambda: model_to_firmware(tau), number=20000)
    dev = FalconDevice(_Echo(), realtime=False, homing="skip")
    dev.reset()
    t_ex = per_call(lambda: dev.step(tau), number=20000)
    rows.append(Row("device", "driver step (convert, encode, write, read, decode, Reading)", t_ex * 1e6, "us",
                    f"of which model_to_firmware {t_conv * 1e6:.2f} us"))
    emu = emulated_falcon(seed=0, homed=True)
    emu.reset()
    hold = dyn.joint_torque(np.array([0.0, 0.0, 0.11]), np.zeros(3), np.zeros(3))  # static holding torque
    t_emu = per_call(lambda: emu.step(hold), number=2000, repeat=5)
    rows.append(Row("device", "emulated Falcon step (driver + byte-level link + simulator)", t_emu * 1e6,
                    "us"))
    rows.extend(_per_cycle_costs())

    # the long run beside the sleep-only baseline and a bare spin loop (what the VM steals)
    b = sleep_only_baseline(baseline)
    spin = spin_gaps(min(baseline, 20.0))
    log, proc = long_run(seconds)
    preempted = proc["nivcsw"]
    st = log.period_stats()
    sched = ("SCHED_FIFO" if log.meta.get("sched_fifo") else "SCHED_OTHER") + \
        (", gc off" if log.meta.get("gc_disabled") else "")
    base = (f"sleep only, {baseline:.0f} s: error p99 {b['error_p99'] * 1e6:.0f} us, "
            f"max {b['error_max'] * 1e6:.0f} us, missed {b['per_10k']:.1f} / 10k")
    what = f"1 kHz loop vs emulated Falcon, {seconds:.0f} s real time ({sched})"
    rows.append(Row("device", f"{what}: period p50", st["period_p50"] * 1e6, "us"))
    rows.append(Row("device", "  period error p99", st["error_p99"] * 1e6, "us", base, "<= 100 us",
                    verdict(st["error_p99"] * 1e6, 100.0)))
    rows.append(Row("device", "  period error max", st["error_max"] * 1e6, "us",
                    f"sleep only {b['error_max'] * 1e6:.0f} us", "< 5000 us (watchdog)",
                    verdict(st["error_max"] * 1e6, 4999.0)))
    rows.append(Row("device", "  missed deadlines per 10,000", st["missed_per_10k"], "",
                    f"{int(st['missed'])} of {int(st['slots'])} slots ({int(st['skipped'])} skipped); "
                    f"sleep only {b['per_10k']:.1f}", "<= 1", verdict(st["missed_per_10k"], 1.0)))
    rows.append(Row("device", "  cycle work p50 (exchange, controller, log)", st["compute_p50"] * 1e6, "us",
                    f"p99 {st['compute_p99'] * 1e6:.0f} us, max {st['compute_max'] * 1e6:.0f} us"))
    rows.append(Row("device", "  involuntary context switches during the run", preempted, "",
                    "preemptions by other processes"))
    stolen = proc["steal"]
    per_cpu = ", ".join(f"{v * 1e3:.0f}" for v in stolen)
    rows.append(Row("device", "  steal time during the run (/proc/stat), busiest CPU",
                    max(stolen, default=0) * 1e3, "ms", f"per CPU {per_cpu} ms in {seconds:.0f} s; "
                    f"memory locked: {bool(log.meta.get('mlocked'))}; page faults during the run: "
                    f"{proc['minflt']} minor, {proc['majflt']} major"))
    rows.append(Row("device", f"bare spin loop, no work ({spin['spun']:.0f} s spinning, same process state): "
                    "longest gap", spin["max_gap"] * 1e6, "us",
                    f"{spin['gaps']} gaps > 200 us, {spin['gap_time'] * 1e3:.1f} ms in all, "
                    f"{spin['stolen'] * 1e3:.1f} ms of it off the CPU (stolen by the VM: neither running "
                    f"nor preempted; {spin['nivcsw']} involuntary switches)"))
    # where the slow cycles lose their time: every phase of every cycle timed
    tlog, tr = traced_run(min(seconds, 20.0))
    ts = summary(tlog, tr)
    worst = worst_cycles(tlog, tr, 1)
    frac = ts["slow_cpu_us"] / ts["slow_wall_us"] if ts["slow_wall_us"] else float("nan")
    note = ""
    if worst:
        w = worst[0]
        note = (f"; the slowest ({w['compute_us'] / 1e3:.2f} ms) lost it in {w['phase']}: "
                f"{w['phase_wall_us']:.0f} us of which {w['phase_cpu_us']:.0f} us on the CPU, "
                f"{w['minflt']} page faults, {w['nivcsw']} preemptions")
    rows.append(Row("device", f"traced run ({min(seconds, 20.0):.0f} s, every phase timed): cycles with "
                    "> 0.5 ms of work", ts["slow_cycles"], "", f"their time on the CPU {frac:.0%} of their "
                    f"wall time{note}"))
    lt = late_summary(tlog, tr)
    share = lt["run_queue"] / lt["lateness"] if lt["lateness"] else float("nan")
    rows.append(Row("device", "  traced run: cycles that started > 0.5 ms late", lt["late_cycles"], "",
                    f"{lt['lateness'] * 1e3:.1f} ms late in all (worst {lt['late_max'] * 1e3:.2f} ms): "
                    f"{share:.0%} of it queued behind another task on the CPU (the guest), the rest "
                    "neither running nor queued (a late wake-up or the vCPU not running: the host)"))

    # replays in a row, default safety limits
    traj = _paper_trajectory()
    stops: list[str] = []
    worst = 0.0
    done = 0
    for i in range(replays):
        lg, trig = _attempt(traj, seed=i)
        done += trig is None
        if trig is not None:
            stops.append(f"#{i} {trig}")
        worst = max(worst, lg.period_stats()["error_max"])
    note = f"worst period error {worst * 1e3:.2f} ms" + (f"; stops: {', '.join(stops)}" if stops else "")
    rows.append(Row("device", f"real-time replays of the paper's trajectory in a row ({traj.duration:.1f} s "
                    "each, watchdog 5 ms, heartbeat)", done, f"of {replays}", note,
                    f"{replays} of {replays}", verdict(done, replays, higher_is_better=True)))

    # 1 % of the replies dropped at random, beside no drops (same seed)
    clean, t0 = _attempt(traj, seed=100)
    lossy, t1 = _attempt(traj, seed=100, drop_rate=DROP_RATE)
    e0, e1 = _tracking_rms(clean), _tracking_rms(lossy)
    ls = lossy.period_stats()
    ended = "" if t0 is None and t1 is None else f"; STOPPED: clean {t0}, lossy {t1}"
    rows.append(Row("device", f"replay with {DROP_RATE:.0%} of replies dropped: tracking error RMS", e1 * 1e3,
                    "mm", f"no drops {e0 * 1e3:.3f} mm; {int(ls['retries'])} re-sent, {int(ls['lost'])} "
                    f"lost, period error max {ls['error_max'] * 1e3:.2f} ms{ended}", "within 10 %",
                    verdict(abs(e1 / e0 - 1.0), 0.10) if not ended else "MISSES"))
    # the same on a fake clock, five seeds of the drops: the wire's timing exact, the
    # machine's load out of it
    from falconlfd.clock import FakeClock

    clean, t0 = _attempt(traj, seed=100, clock=FakeClock())
    e0 = _tracking_rms(clean)
    ratios, resent, stopped = [], 0, []
    for seed in range(100, 105):
        lossy, t1 = _attempt(traj, seed=seed, drop_rate=DROP_RATE, clock=FakeClock())
        ratios.append(_tracking_rms(lossy) / e0)
        resent += int(lossy.period_stats()["retries"])
        if t1 is not None:
            stopped.append(f"seed {seed} {t1}")
    mean = float(np.mean(ratios))
    rows.append(Row("device", "  the same on a fake clock (reply 0.2 ms), 5 seeds of drops: lossy / clean",
                    mean, "", f"clean {e0 * 1e3:.3f} mm; range {min(ratios):.3f}-{max(ratios):.3f}; "
                    f"{resent} re-sent" + (f"; STOPPED {', '.join(stopped)}" if stopped or t0 else ""),
                    "within 10 %",
                    verdict(abs(mean - 1.0), 0.10) if not stopped and t0 is None else "MISSES"))
    load1 = os.getloadavg()
    rows.append(Row("device", "machine load average (1 min) before / after the device bench", load0[0], "",
                    f"after {load1[0]:.2f}; {os.cpu_count()} CPUs"))
    return rows


def _per_cycle_costs() -> list[Row]:
    """What used to be timed asserts in the tests ("... is cheap"): per-call costs on the loop's path."""
    import tempfile

    from falconlfd.demonstrator import MinimumJerkReach
    from falconlfd.storage import DemonstrationRecorder

    rows = []
    reach = MinimumJerkReach((0.005, -0.052, 0.108), (0.0, 0.05, 0.14), 1.0, seed=0)
    ts = iter(np.arange(10**7) * 1e-4)
    t_pos = per_call(lambda: reach.position(next(ts)), number=5000)
    rows.append(Row("device", "scripted hand MinimumJerkReach.position, one time", t_pos * 1e6, "us"))
    traj = minimum_jerk_trajectory((0.0, 0.0, 0.11), (0.0, 0.02, 0.13), 10.0, rate=1000.0)
    rng = iter(np.random.default_rng(2).uniform(0, 10, 10**6).tolist())
    t_ref = per_call(lambda: traj.reference(next(rng)), number=20000)
    rows.append(Row("device", "Trajectory.reference, one time (10 s trajectory)", t_ref * 1e6, "us"))
    with tempfile.TemporaryDirectory() as tmp:
        rec = DemonstrationRecorder(os.path.join(tmp, "bench.h5"), fsync_interval=None)
        k = [0]
        ticks = (1, 2, 3)

        def append():
            k[0] += 1
            rec.append(k[0] * 1e-3, ticks, 0)

        t_app = per_call(append, number=20000)
        rec.discard()
    rows.append(Row("device", "DemonstrationRecorder.append, one sample (journal flushes included)",
                    t_app * 1e6, "us"))
    return rows


def main(argv: list[str]) -> int:
    from rich.console import Console
    from rich.table import Table

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=SECONDS, help="length of the long real-time run (s)")
    ap.add_argument("--baseline", type=float, default=BASELINE, help="length of the sleep-only baseline (s)")
    ap.add_argument("--replays", type=int, default=REPLAYS, help="real-time replays in a row")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    table = Table(title="falconlfd device benchmark")
    for col in ("what", "value", "unit", "baseline (same run)", "target", "verdict"):
        table.add_column(col, overflow="fold")
    for r in run(args.seconds, args.baseline, args.replays):
        table.add_row(r.what, f"{r.value:.4g}", r.unit, r.baseline, r.target, r.verdict)
    con = Console(width=160)
    con.print(table)
    con.print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
