"""The pacer's busy-wait lead: the fixed 0.4 ms lead it had (before ecb8b17) against the
adaptive lead (docs/hardware.md, "The schedule and missed deadlines"), interleaved in one
process: real-time replays against the emulated Falcon (the device bench's long run,
watchdog off); period error p99 and max, missed deadlines, the process's CPU per second.

    python benchmarks/study_spin.py [SECONDS [REPEATS]]    (default 15 s, 3 of each)
"""
import sys
import time

import numpy as np

import bench_device as bd
from falconlfd.loop import _realtime as rt

new_init = rt._Pacer.__init__


def fixed_init(self, *args, **kwargs):
    """``_Pacer`` with its shortest lead at the longest: the lead stays ``spin_ns``."""
    new_init(self, *args, **kwargs)
    self.min_lead_ns = self.spin_ns


secs = float(sys.argv[1]) if len(sys.argv) > 1 else 15.0
reps = int(sys.argv[2]) if len(sys.argv) > 2 else 3
res = {"fixed": [], "adaptive": []}
print("load", open("/proc/loadavg").read().split()[:3])
for _ in range(reps):
    for mode in ("fixed", "adaptive"):
        rt._Pacer.__init__ = fixed_init if mode == "fixed" else new_init
        c0 = time.process_time()
        log, info = bd.long_run(secs)
        cpu = time.process_time() - c0
        st = log.period_stats()
        row = (st["error_p99"] * 1e6, st["period_max"] * 1e3, st.get("missed", float("nan")), cpu / secs)
        res[mode].append(row)
        print(f"{mode:9s} p99 {row[0]:7.1f} us  max {row[1]:6.2f} ms  missed {row[2]:4.0f}  "
              f"CPU {row[3]:.3f} s/s", flush=True)
print("load", open("/proc/loadavg").read().split()[:3])
for mode, rows in res.items():
    a = np.array(rows)
    p99, pmax, missed, cpu = np.median(a, axis=0)
    print(f"{mode} median p99 {p99:.1f} us, max {pmax:.2f} ms, missed {missed:.0f}, CPU {cpu:.3f} s/s")
