"""Resume by trying: a toy changed while the grip is blocked mid-path (impedance mode).

The new-user trial's case: a 6.2 s minimum-jerk reach from (5, -52, 108) to (0, 50, 140) mm,
replayed as ``falconlfd replay --controller impedance --wall 0,0.02,0.13:0,-1,0 --payload P``
does it (a 2 s approach, a ceiling at y = 20 mm taken away 1.5 s after the first touch, the
payload's times from the trajectory's start), with a toy put on or taken off while the ceiling
holds the grip. Prints, per payload: how the run ended, the retries (and how many found the
grip still blocked), the peak force on the obstacle (and from the first retry on), the load a
releasing retry measured, the estimate at the end against the true toy, and when the replay
reached its end (plant time; 8.2 s uninterrupted), also counted from the ceiling's removal.
Then a hand that never lets go (300 N/m, 3 N s/m, where the reference is at 3.0 s) with the same
payloads: the run ends at the time limit (20 s), and the estimate's largest change from its
value before the touch, from the contact on. With ``--long``: the ceiling held 40 s.

Usage: python benchmarks/study_impedance_retry.py [--mujoco] [--long]
"""

from __future__ import annotations

import sys

import numpy as np

from falconlfd.cli._device import _parse_payload, _TrajectoryClock
from falconlfd.control import ImpedanceController
from falconlfd.loop import run_replay
from falconlfd.loop.runlog import PHASE_SETTLE
from falconlfd.obstacles import HandWall, HeldPoint, Wall
from falconlfd.sim import FalconSimulator
from falconlfd.timescale import TimeScale
from falconlfd.trajectory import minimum_jerk_trajectory

TRAJ = minimum_jerk_trajectory(np.array([0.005, -0.052, 0.108]), np.array([0.0, 0.05, 0.14]), 6.2)
CEILING = Wall(point=(0.0, 0.02, 0.13), normal=(0.0, -1.0, 0.0))
# the approach (s): at least what the impedance mode's own approach takes from the simulator's
# start to TRAJ's (3.42 s: it peaks at the task's speed), so that it is not lengthened and the
# hand below engages where the reference is 3.0 s into the trajectory
APPROACH = 4.0
PAYLOADS = (("+40g@4.5", 40.0), ("+20g@4.5", 20.0), ("+40g@1.5,-40g@5", 0.0), ("+10g@4.5", 10.0),
            ("none", 0.0))


def run(kind, payload, obstacle, max_duration):
    sched = _TrajectoryClock(_parse_payload(payload, TRAJ.duration + 0.5))
    if kind == "mujoco":
        from falconlfd.mujoco_plant import MujocoFalcon

        plant = MujocoFalcon(payload=sched, seed=0, f_ext=obstacle)
    else:
        plant = FalconSimulator(payload=sched, seed=0, f_ext=obstacle)
    ts = TimeScale(tau0=float(TRAJ.t[0]))
    ctl = ImpedanceController.for_task(TRAJ, time_scale=ts, points=TRAJ.x, torque_limit=3000.0)

    def on_cycle(log, k):
        if k == log.start_index:
            sched.offset = plant.t

    log = run_replay(plant, ctl, TRAJ, approach=APPROACH, settle=0.5, on_cycle=on_cycle, time_scale=ts,
                     max_duration=max_duration)
    if log.meta.get("approach_lengthened_from") is not None:  # the hand's time assumes APPROACH
        raise SystemExit(f"the approach took {log.meta['approach']:.3f} s, over APPROACH = {APPROACH} s")
    n = log.n
    t = log.plant_t[:n]
    force = obstacle.force if isinstance(obstacle, HeldPoint) else obstacle.wall.force
    if isinstance(obstacle, HandWall):
        t0 = obstacle.touched_at
        on = (t >= t0) & (t < t0 + obstacle.hold) if t0 is not None else np.zeros(n, bool)
    else:
        on = t >= obstacle.t_on
    F = np.array([np.linalg.norm(force(t[k], log.truth_x[k], log.truth_v[k])) if on[k] else 0.0
                  for k in range(n)])
    tries = [te for te, e in ctl.events if e == "retry"]
    settle = np.flatnonzero(log.phase[:n] == PHASE_SETTLE)
    return {"log": log, "ctl": ctl, "t": t, "F": F,
            "peak": float(F.max()), "peak_retries": float(F[t >= tries[0]].max()) if tries else float("nan"),
            "done": float(t[settle[0]]) if settle.size else float("nan"),
            "loads": [e for _, e in ctl.events if e.startswith("load")],
            "end_g": float(log.payload_estimate_g[n - 1])}


def _tries(ctl) -> str:
    """Retries (still blocked); 0 (0) before the retries existed (for a comparison at main)."""
    return f"{getattr(ctl, 'retries', 0)} ({getattr(ctl, 'retries_blocked', 0)})"


def main(argv):
    kind = "mujoco" if "--mujoco" in argv else "sim"
    hold = 40.0 if "--long" in argv else 1.5
    print(f"{kind}: ceiling held {hold:g} s after the touch")
    print("payload | ended | retries (still blocked) | peak force N (from the first retry) | load measured "
          "| estimate at the end g (true) | replay done at s (after the removal)")
    for payload, grams in PAYLOADS:
        wall = HandWall(CEILING, hold)
        r = run(kind, payload, wall, 60.0 if hold > 30 else 30.0)
        ctl = r["ctl"]
        removal = wall.touched_at + hold
        print(f"{payload} | {r['log'].meta['stop_reason']} | {_tries(ctl)} | "
              f"{r['peak']:.3f} ({r['peak_retries']:.3f}) | {', '.join(r['loads']) or '-'} | "
              f"{r['end_g']:+.1f} ({grams:+.0f}) | {r['done']:.3f} ({r['done'] - removal:.3f})")
        print("   events:", ", ".join(f"{e} {te:.3f}" for te, e in ctl.events))
    if "--long" in argv:
        return 0
    k = int(np.searchsorted(TRAJ.t - TRAJ.t[0], 3.0))
    print("a hand that never lets go (300 N/m), at the reference's point at 3.0 s, 20 s limit")
    print("payload | ended | retries (still blocked) | peak force N | released | estimate change from "
          "before the touch")
    for payload, _ in PAYLOADS[:3]:
        hand = HeldPoint(point=tuple(TRAJ.x[k]), stiffness=300.0, damping=3.0, t_on=APPROACH + 3.0, t_off=1e9)
        r = run(kind, payload, hand, 20.0)
        ctl, t, m = r["ctl"], r["t"], r["log"].m_hat[:r["log"].n]
        m0 = float(np.mean(m[(t >= hand.t_on - 0.3) & (t < hand.t_on)]))
        tc = next(te for te, e in ctl.events if e == "contact")
        ch = float(np.max(np.abs(m[t >= tc + 0.002] - m0)) / m0)
        print(f"{payload} | {r['log'].meta['stop_reason']} | {_tries(ctl)} | "
              f"{r['peak']:.3f} | {'release' in [e for _, e in ctl.events]} | {100 * ch:.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
