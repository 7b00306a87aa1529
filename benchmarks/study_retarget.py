"""Retargeting against known truth, and the paper's trajectory moved by +-3 cm.

1. A minimum-jerk demonstration retargeted to new end points against the minimum-jerk reach
   between those points (the truth): largest position and velocity error, end-point error.
2. The paper's trajectory (scripted demonstration with tremor, fitted with the default
   smoothing, rest to rest) with its start and goal moved by +-3 cm along each axis, both
   together (a translation) and the goal alone: shape error (the result mapped back by the
   inverse of the similarity transform, against the original), end-point error, peak speed,
   and smoothness (SPARC, LDLJ, peak jerk) beside the original's; or the refusal and how
   far out.

Usage: python benchmarks/study_retarget.py
"""

from __future__ import annotations

import sys
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from falconlfd.experiment import Scenario, _demonstrate
from falconlfd.primitives import OutsideLimitsError, retarget, rotation_between
from falconlfd.smoothness import ldlj, peak_jerk, sparc
from falconlfd.trajectory import minimum_jerk_trajectory

A = np.array([0.005, -0.052, 0.108])
B = np.array([0.0, 0.05, 0.14])


def truth_table(con):
    demo = minimum_jerk_trajectory(A, B, 1.5)
    pairs = [(A + [0.03, 0, 0], B), (A, B + [0, -0.03, 0]),
             (A + [-0.02, 0.02, 0.01], B + [0.02, -0.01, -0.02]), (A + [0, 0.03, 0], B + [0, -0.03, 0]),
             (A, A + 0.2 * (B - A)), (A + [0.02, 0, 0.02], B + [-0.02, 0, -0.01])]
    t = Table(title="minimum-jerk demonstration (1.5 s) retargeted vs the minimum-jerk reach between "
                    "the new points")
    for c in ("new start mm", "new goal mm", "max |x - truth| um", "max |v - truth| mm/s", "end error um",
              "time s"):
        t.add_column(c, justify="right")
    for a2, b2 in pairs:
        t0 = time.perf_counter()
        r = retarget(demo, a2, b2)
        el = time.perf_counter() - t0
        tr = minimum_jerk_trajectory(a2, b2, demo.duration)
        t.add_row(" ".join(f"{v * 1e3:.0f}" for v in a2), " ".join(f"{v * 1e3:.0f}" for v in b2),
                  f"{np.max(np.linalg.norm(r.x - tr.x, axis=1)) * 1e6:.2f}",
                  f"{np.max(np.linalg.norm(r.xd - tr.xd, axis=1)) * 1e3:.3f}",
                  f"{np.linalg.norm(r.x[-1] - b2) * 1e6:.3f}", f"{el:.2f}")
    con.print(t)


def paper_table(con):
    _, _, traj = _demonstrate(Scenario())
    y0, g = traj.x[0], traj.x[-1]
    d = g - y0
    base = (sparc(traj.t, traj.xd), ldlj(traj.t, traj.xd, traj.xdd), peak_jerk(traj.t, traj.xdd))
    t = Table(title=f"the paper's trajectory ({traj.duration:.2f} s, fitted 'smooth') moved by +-3 cm; "
                    f"original: SPARC {base[0]:.3f}, LDLJ {base[1]:.2f}, peak jerk {base[2]:.3g} m/s^3")
    for c in ("move", "result", "shape err um", "end err um", "peak speed mm/s", "SPARC", "LDLJ",
              "peak jerk m/s^3"):
        t.add_column(c, justify="right")
    for what in ("both", "goal"):
        for axis in range(3):
            for sgn in (1, -1):
                dv = np.zeros(3)
                dv[axis] = 0.03 * sgn
                a2 = y0 + dv if what == "both" else y0
                b2 = g + dv
                label = f"{what} {'xyz'[axis]}{'+' if sgn > 0 else '-'}3cm"
                try:
                    r = retarget(traj, a2, b2)
                except OutsideLimitsError as exc:
                    t.add_row(label, "refused: " + str(exc).split(":")[0], *["-"] * 6)
                    continue
                dn = b2 - a2
                s = np.linalg.norm(dn) / np.linalg.norm(d)
                R = rotation_between(d, dn)
                back = y0 + ((r.x - a2) @ R) / s  # inverse similarity: R^T (x - a2) / s
                shape = np.max(np.linalg.norm(back - traj.x, axis=1))
                t.add_row(label, r.meta["retarget"]["mode"], f"{shape * 1e6:.1f}",
                          f"{np.linalg.norm(r.x[-1] - b2) * 1e6:.3f}", f"{r.peak_speed * 1e3:.1f}",
                          f"{sparc(r.t, r.xd):.3f}", f"{ldlj(r.t, r.xd, r.xdd):.2f}",
                          f"{peak_jerk(r.t, r.xdd):.3g}")
    con.print(t)


def main(argv):
    con = Console(width=170)
    truth_table(con)
    paper_table(con)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
