"""Device benchmarks: packet encode + decode, one driver exchange, and the 1 kHz real-time loop
against the emulated Falcon (10 s, adaptive controller, safety layer on).

Baselines measured in the same run: for the packets, a ``struct`` pack/unpack of the same
three int16 values (what a binary protocol would cost); for the loop, the same 2 s loop
holding its period with ``time.sleep`` alone (no spin).
"""

from __future__ import annotations

import resource
import struct

import numpy as np

from _harness import Row, per_call, verdict
from falconlfd import dynamics as dyn
from falconlfd.control import make_controller
from falconlfd.device import emulated_falcon
from falconlfd.device.falcon import FalconDevice
from falconlfd.device.protocol import decode_status, encode_command, encode_status
from falconlfd.loop import run_replay
from falconlfd.safety import SafetyLimits
from falconlfd.trajectory import Trajectory, minimum_jerk_trajectory
from falconlfd.units import model_to_firmware


def _line(p0, p1, T, dt=0.001) -> Trajectory:
    return minimum_jerk_trajectory(p0, p1, T, rate=1.0 / dt)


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


def _realtime_run(seconds: float, spin: float):
    start = (0.0, -0.03, 0.11)
    dev = emulated_falcon(seed=0, homed=True, realtime=True, link_options={"p0": start})
    traj = _line(start, (0.0, 0.03, 0.13), seconds - 0.5)
    # the watchdog is off here: this measures the schedule, it does not stop at the first late cycle
    log = run_replay(dev, make_controller("adaptive"), traj, settle=0.5, safety=SafetyLimits(watchdog=None),
                     spin=spin)
    dev.close()
    return log


def run() -> list[Row]:
    rows = []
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

    base = _realtime_run(2.0, spin=0.0)
    b = base.period_stats()
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    log = _realtime_run(10.0, spin=0.0004)
    ru1 = resource.getrusage(resource.RUSAGE_SELF)
    st = log.period_stats()
    sched = ("SCHED_FIFO" if log.meta.get("sched_fifo") else "SCHED_OTHER") + \
        (", gc off" if log.meta.get("gc_disabled") else "")
    baseline = (f"sleep only, 2 s: error p99 {b['error_p99'] * 1e6:.0f} us, "
                f"max {b['error_max'] * 1e6:.0f} us, missed {int(b['missed'])}")
    rows.append(Row("device", f"1 kHz loop vs emulated Falcon, 10 s real time ({sched}): period p50",
                    st["period_p50"] * 1e6, "us"))
    rows.append(Row("device", "  period error p99", st["error_p99"] * 1e6, "us", baseline, "<= 100 us",
                    verdict(st["error_p99"] * 1e6, 100.0)))
    rows.append(Row("device", "  period error max", st["error_max"] * 1e6, "us"))
    rows.append(Row("device", "  missed deadlines", st["missed"], "cycles", "", "0",
                    verdict(st["missed"], 0.0)))
    rows.append(Row("device", "  cycle work p50 (controller, exchange, log)", st["compute_p50"] * 1e6, "us",
                    f"p99 {st['compute_p99'] * 1e6:.0f} us, max {st['compute_max'] * 1e6:.0f} us"))
    rows.append(Row("device", "  involuntary context switches during the 10 s run",
                    ru1.ru_nivcsw - ru0.ru_nivcsw, "", "preemptions (0 expected under SCHED_FIFO)"))
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
