"""Gentle on contact: the impedance mode beside the plain adaptive law, free and blocked.

Prints (simulator, the paper's trajectory fitted from a scripted demonstration, a 40 g toy):

1. free tracking (no obstacle; toy added at 1.5 s, removed at 5 s): RMS and max position
   error of the plain adaptive law and of the impedance mode, and their ratio;
2. blocked mid-replay (toy on from 1.5 s; a wall across the path at its middle, stiffness
   2000 N/m, taken away 1.5 s after the first touch): peak contact force, the force once
   paused, the time from the first touch to the replay standing still, the payload
   estimate before, during and after the contact against the truth, and whether the replay
   then completes;
3. the same with the plain adaptive law (no impedance mode) for comparison.

Usage: python benchmarks/study_impedance.py [--mujoco]   (MuJoCo plant if it is installed)
"""

from __future__ import annotations

import sys

import numpy as np
from rich.console import Console
from rich.table import Table

from falconlfd.control import ImpedanceController, make_controller
from falconlfd.experiment import Scenario, _demonstrate
from falconlfd.loop import run_replay
from falconlfd.obstacles import HandWall, Wall
from falconlfd.sim import FalconSimulator, PayloadSchedule
from falconlfd.timescale import TimeScale

HOLD_S = 1.5  # the wall is taken away this long after the first touch


def _plant(kind, traj, payload, wall=None):
    if kind == "mujoco":
        from falconlfd.mujoco_plant import MujocoFalcon

        return MujocoFalcon(payload=payload, start=traj.start, f_ext=wall)
    return FalconSimulator(payload=payload, seed=0, start=traj.start, f_ext=wall)


def free(kind, traj, opts, imp_opts=None, grams=40.0, laws=("adaptive", "impedance")):
    out = {}
    for name in laws:
        payload = PayloadSchedule.toy(grams, 1.5, 5.0)
        ts = TimeScale()
        ctl = (ImpedanceController.for_task(traj, time_scale=ts, **opts, **(imp_opts or {}))
               if name == "impedance" else make_controller("adaptive", **opts))
        log = run_replay(_plant(kind, traj, payload), ctl, traj, settle=0.5, approach=0,
                         time_scale=ts if name == "impedance" else None)
        rows = log.rows(1)
        e = np.linalg.norm(log.truth_x[rows] - log.x_d[rows], axis=1)
        out[name] = {"rms": float(np.sqrt(np.mean(e ** 2))), "max": float(e.max()),
                     "contacts": sum(1 for _, ev in getattr(ctl, "events", []) if ev == "contact"),
                     "suspicions": getattr(ctl, "suspicions", 0)}
    return out


def blocked(kind, traj, opts, impedance=True, imp_opts=None):
    mid = traj.x[traj.n_samples // 2]
    d = traj.end - traj.start
    wall = HandWall(Wall(point=tuple(mid), normal=tuple(-d / np.linalg.norm(d)), stiffness=2000.0,
                           damping=5.0), HOLD_S)
    payload = PayloadSchedule.toy(40.0, 1.5, None)
    ts = TimeScale()
    ctl = (ImpedanceController.for_task(traj, time_scale=ts, **opts, **(imp_opts or {})) if impedance
           else make_controller("adaptive", **opts))
    sigma = []
    log = run_replay(_plant(kind, traj, payload, wall), ctl, traj, settle=0.5, approach=0, time_scale=ts,
                     max_duration=traj.duration + 10.0, on_cycle=lambda lg, k: sigma.append(ts.sigma))
    n = log.n
    t = log.plant_t[:n]
    t_w = wall.touched_at

    def on(k):
        return t_w is not None and t_w <= t[k] < t_w + HOLD_S

    F = np.array([np.linalg.norm(wall.wall.force(t[k], log.truth_x[k], log.truth_v[k])) if on(k) else 0.0
                  for k in range(n)])
    sig = np.array(sigma[:n])
    t0 = wall.touched_at
    out = {"touch_s": t0, "completed": log.meta.get("stop_reason") == "completed"}
    if t0 is None:
        return out
    touch = t >= t0
    stopped = np.flatnonzero(touch & (sig == 0.0))
    out["pause_after_s"] = float(t[stopped[0]] - t0) if stopped.size else float("nan")
    out["peak_force_N"] = float(F.max())
    held = (t >= t0 + 0.5) & (t < t0 + HOLD_S)
    out["held_force_N"] = float(np.mean(F[held])) if held.any() else float("nan")
    m_true = 486.0 + 400.0
    m = log.m_hat[:n]

    def at(a, b):
        sel = (t >= a) & (t < b)
        return float(np.mean(m[sel])) if sel.any() else float("nan")

    out["m_before"] = at(t0 - 0.3, t0)
    m_b = at(t0 - 0.3, t0)
    ev = [te for te, e in getattr(ctl, "events", []) if e == "contact"]
    t_c = ev[0] if ev else t0
    spike = (t >= t0) & (t < t_c + 0.001)
    out["m_spike"] = float(np.max(np.abs(m[spike] - m_b)) / m_b) if spike.any() else 0.0
    on = (t >= t_c + 0.002) & (t < t0 + HOLD_S + 2.0)
    out["m_during_max_dev"] = float(np.max(np.abs(m[on] - m_b)) / m_b)
    out["m_held"] = at(t0 + 0.2, t0 + HOLD_S)
    out["m_after"] = at(t0 + HOLD_S + 1.0, t0 + HOLD_S + 1.5)
    out["m_true"] = m_true
    out["events"] = getattr(ctl, "events", [])
    return out


def main(argv):
    kind = "mujoco" if "--mujoco" in argv else "sim"
    scenario = Scenario()
    _, _, traj = _demonstrate(scenario)
    opts = scenario.controller_options("adaptive")
    con = Console(width=150)
    f = free(kind, traj, opts)
    t1 = Table(title=f"free tracking, {kind} (toy 40 g on at 1.5 s, off at 5 s), error of the true position")
    for c in ("law", "RMS mm", "max mm", "contacts detected", "RMS / plain"):
        t1.add_column(c, justify="right")
    for name in ("adaptive", "impedance"):
        r = f[name]
        t1.add_row(name, f"{r['rms'] * 1e3:.3f}", f"{r['max'] * 1e3:.3f}", str(r["contacts"]),
                   f"{r['rms'] / f['adaptive']['rms']:.3f}")
    con.print(t1)
    t2 = Table(title=f"blocked mid-replay, {kind}: wall across the path at its middle (2000 N/m), "
                     f"away {HOLD_S} s after the touch; toy 40 g on")
    for c in ("law", "peak force N", "force paused N", "touch -> stopped s", "m_hat before",
              "|dm|/m before detection", "|dm|/m from detection", "m_hat held", "m_hat after",
              "m true (sim)", "completed"):
        t2.add_column(c, justify="right")
    for imp in (True, False):
        r = blocked(kind, traj, opts, imp)
        if r.get("touch_s") is None:
            t2.add_row("impedance" if imp else "adaptive", *(["no touch"] + ["-"] * 10))
            continue
        t2.add_row("impedance" if imp else "adaptive (plain)", f"{r['peak_force_N']:.3f}",
                   f"{r['held_force_N']:.3f}", f"{r['pause_after_s']:.3f}", f"{r['m_before']:.0f}",
                   f"{100 * r['m_spike']:.1f} %", f"{100 * r['m_during_max_dev']:.1f} %",
                   f"{r['m_held']:.0f}", f"{r['m_after']:.0f}",
                   f"{r['m_true']:.0f}",
                   str(r["completed"]))
        if imp:
            con.print("impedance events:", [(round(t, 3), e) for t, e in r["events"]])
    con.print(t2)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
