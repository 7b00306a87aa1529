"""Gentle on contact: the impedance mode beside the plain adaptive law, free and blocked.

Prints (simulator, the paper's trajectory fitted from a scripted demonstration, a 40 g toy):

1. free tracking (no obstacle; toy added at 1.5 s, removed at 5 s): RMS and max position
   error of the plain adaptive law and of the impedance mode, and their ratio; contacts
   and direction-test suspicions (both should be 0: a toy is not an obstacle);
2. toy steps of 40, 60 and 80 g (added at 1.5 s, removed at 5 s): false contacts and
   suspicions of the impedance mode;
3. blocked mid-replay (toy on from 1.5 s): a wall across the path at its middle (stiffness
   2000 N/m, taken away 1.5 s after the first touch), and a hand holding the grip at the
   middle (300 N/m, 1.5 s): peak contact force, the force once paused, the time from the
   first touch to the replay standing still, the payload estimate before, during and after
   the contact (the largest change before contact is declared, and from then to the
   release), and whether the replay then completes; the plain adaptive law for comparison;
4. with ``--sweep``: the wall at 35, 50 and 65 % of the path, 1000, 2000 and 5000 N/m: the
   largest estimate change from the touch to the release, the time to pause, peak force.

Usage: python benchmarks/study_impedance.py [--mujoco] [--sweep] [--direction-source momentum] [--identified]
(MuJoCo plant if installed; ``--direction-source momentum``: the direction test on the loop's
momentum alone, as before the disturbance observer, for comparison; ``--identified``: every
controller, the plain law's and the impedance mode's with its observer, on the model identified
on the same plant, ``identify(plant, duration=20.0, seed=0)``, as with a user's installed
profile, instead of Table 1)
"""

from __future__ import annotations

import sys

import numpy as np
from rich.console import Console
from rich.table import Table

from falconlfd.control import ImpedanceController, make_controller
from falconlfd.experiment import Scenario, _demonstrate
from falconlfd.loop import run_replay
from falconlfd.obstacles import HandWall, HeldPoint, Wall
from falconlfd.sim import FalconSimulator, PayloadSchedule
from falconlfd.timescale import TimeScale

#: Options of the impedance mode for every run (``--direction-source`` sets one).
IMP_OPTS: dict = {}
HOLD_S = 1.5  # the wall is taken away this long after the first touch (the hand lets go)
M_TRUE = 486.0 + 400.0  # the effector and the 40 g toy (mass units)


def _plant(kind, traj, payload, wall=None):
    if kind == "mujoco":
        from falconlfd.mujoco_plant import MujocoFalcon

        return MujocoFalcon(payload=payload, start=traj.start, f_ext=wall)
    return FalconSimulator(payload=payload, seed=0, start=traj.start, f_ext=wall)


def _controller(traj, opts, impedance, ts, imp_opts=None):
    if impedance:
        return ImpedanceController.for_task(traj, time_scale=ts, **opts, **{**IMP_OPTS, **(imp_opts or {})})
    return make_controller("adaptive", **opts)


def free(kind, traj, opts, imp_opts=None, grams=40.0, laws=("adaptive", "impedance")):
    out = {}
    for name in laws:
        payload = PayloadSchedule.toy(grams, 1.5, 5.0)
        ts = TimeScale()
        ctl = _controller(traj, opts, name == "impedance", ts, imp_opts)
        peak = {"observer": 0.0, "momentum": 0.0}  # the direction statistic's largest value, by source

        def watch(lg, k, ctl=ctl, peak=peak):
            if getattr(ctl, "direction_impulse", None) is None:
                return
            if ctl._observed:
                peak["observer"] = max(peak["observer"],
                                       ctl.opposing_impulse * ctl.direction_force / ctl.direction_impulse)
            else:
                peak["momentum"] = max(peak["momentum"], ctl.opposing_impulse)

        log = run_replay(_plant(kind, traj, payload), ctl, traj, settle=0.5, approach=0,
                         time_scale=ts if name == "impedance" else None, on_cycle=watch)
        rows = log.rows(1)
        e = np.linalg.norm(log.truth_x[rows] - log.x_d[rows], axis=1)
        out[name] = {"rms": float(np.sqrt(np.mean(e ** 2))), "max": float(e.max()),
                     "contacts": sum(1 for _, ev in getattr(ctl, "events", []) if ev == "contact"),
                     "suspicions": getattr(ctl, "suspicions", 0), "peak_observer_N": peak["observer"],
                     "peak_momentum_Ns": peak["momentum"]}
    return out


def wall_at(traj, frac=0.5, stiffness=2000.0):
    """A wall across the path at ``frac`` of its samples, taken away HOLD_S after the touch."""
    d = traj.end - traj.start
    point = tuple(traj.x[int(traj.n_samples * frac)])
    return HandWall(Wall(point=point, normal=tuple(-d / np.linalg.norm(d)), stiffness=stiffness, damping=5.0),
                    HOLD_S)


def held_at_middle(traj):
    """A hand holding the grip where the reference is at the middle of the path, for HOLD_S."""
    k = traj.n_samples // 2
    t_mid = float(traj.t[k] - traj.t[0])
    return HeldPoint(point=tuple(traj.x[k]), stiffness=300.0, damping=3.0, t_on=t_mid, t_off=t_mid + HOLD_S)


def _touch_and_force(obstacle):
    if isinstance(obstacle, HandWall):
        return obstacle.touched_at, obstacle.wall.force
    return obstacle.t_on, obstacle.force


def blocked(kind, traj, opts, impedance=True, imp_opts=None, obstacle=None):
    obstacle = wall_at(traj) if obstacle is None else obstacle
    payload = PayloadSchedule.toy(40.0, 1.5, None)
    ts = TimeScale()
    ctl = _controller(traj, opts, impedance, ts, imp_opts)
    sigma = []
    log = run_replay(_plant(kind, traj, payload, obstacle), ctl, traj, settle=0.5, approach=0, time_scale=ts,
                     max_duration=traj.duration + 10.0, on_cycle=lambda lg, k: sigma.append(ts.sigma))
    n = log.n
    t = log.plant_t[:n]
    t0, force = _touch_and_force(obstacle)
    out = {"touch_s": t0, "completed": log.meta.get("stop_reason") == "completed"}
    if t0 is None:
        return out

    def on(k):
        return t0 <= t[k] < t0 + HOLD_S

    F = np.array([np.linalg.norm(force(t[k], log.truth_x[k], log.truth_v[k])) if on(k) else 0.0
                  for k in range(n)])
    sig = np.array(sigma[:n])
    touch = t >= t0
    stopped = np.flatnonzero(touch & (sig == 0.0))
    out["pause_after_s"] = float(t[stopped[0]] - t0) if stopped.size else float("nan")
    out["peak_force_N"] = float(F.max())
    held = (t >= t0 + 0.5) & (t < t0 + HOLD_S)
    out["held_force_N"] = float(np.mean(F[held])) if held.any() else float("nan")
    m = log.m_hat[:n]

    def at(a, b):
        sel = (t >= a) & (t < b)
        return float(np.mean(m[sel])) if sel.any() else float("nan")

    m_b = at(t0 - 0.3, t0)
    out["m_before"] = m_b
    events = getattr(ctl, "events", [])
    ev = [te for te, e in events if e == "contact"]
    t_c = ev[0] if ev else t0
    rel = [te for te, e in events if e == "release"]
    t_r = rel[0] if rel else t0 + HOLD_S + 2.0
    spike = (t >= t0) & (t < t_c + 0.001)
    out["m_spike"] = float(np.max(np.abs(m[spike] - m_b)) / m_b) if spike.any() else 0.0
    on = (t >= t_c + 0.002) & (t <= t_r)
    out["m_during_max_dev"] = float(np.max(np.abs(m[on] - m_b)) / m_b) if on.any() else 0.0
    out["m_through"] = max(out["m_spike"], out["m_during_max_dev"])
    out["m_held"] = at(t0 + 0.2, t0 + HOLD_S)
    out["m_after"] = at(t0 + HOLD_S + 1.0, t0 + HOLD_S + 1.5)
    out["m_true"] = M_TRUE
    out["events"] = events
    out["suspicions"] = getattr(ctl, "suspicions", 0)
    return out


def main(argv):
    kind = "mujoco" if "--mujoco" in argv else "sim"
    if "--direction-source" in argv:
        IMP_OPTS["direction_source"] = argv[argv.index("--direction-source") + 1]
    scenario = Scenario()
    _, _, traj = _demonstrate(scenario)
    opts = scenario.controller_options("adaptive")
    con = Console(width=150)
    if "--identified" in argv:
        from falconlfd.identification import identify

        if kind == "mujoco":
            from falconlfd.mujoco_plant import MujocoFalcon

            plant = MujocoFalcon()
        else:
            plant = FalconSimulator(seed=0)
        opts["params"] = identify(plant, duration=20.0, seed=0).params
        con.print(f"model identified on the {kind} plant (20 s, seed 0):", opts["params"])
    f = free(kind, traj, opts)
    t1 = Table(title=f"free tracking, {kind} (toy 40 g on at 1.5 s, off at 5 s), error of the true position")
    for c in ("law", "RMS mm", "max mm", "contacts detected", "suspicions", "RMS / plain"):
        t1.add_column(c, justify="right")
    for name in ("adaptive", "impedance"):
        r = f[name]
        t1.add_row(name, f"{r['rms'] * 1e3:.3f}", f"{r['max'] * 1e3:.3f}", str(r["contacts"]),
                   str(r["suspicions"]) if name == "impedance" else "-",
                   f"{r['rms'] / f['adaptive']['rms']:.3f}")
    con.print(t1)
    t3 = Table(title=f"toy steps, {kind}, impedance mode (on at 1.5 s, off at 5 s)")
    for c in ("toy g", "false contacts", "suspicions", "max error mm", "peak statistic: observer N",
              "momentum mN s"):
        t3.add_column(c, justify="right")
    for grams in (40.0, 60.0, 80.0):
        r = free(kind, traj, opts, grams=grams, laws=("impedance",))["impedance"]
        t3.add_row(f"{grams:.0f}", str(r["contacts"]), str(r["suspicions"]), f"{r['max'] * 1e3:.3f}",
                   f"{r['peak_observer_N']:.4f}", f"{1e3 * r['peak_momentum_Ns']:.2f}")
    con.print(t3)
    t2 = Table(title=f"blocked mid-replay, {kind}: a wall across the path at its middle (2000 N/m), away "
                     f"{HOLD_S} s after the touch, or a hand holding the grip there (300 N/m, {HOLD_S} s); "
                     "toy 40 g on")
    for c in ("obstacle, law", "peak force N", "force paused N", "touch -> stopped s", "m_hat before",
              "|dm|/m before detection", "|dm|/m detection to release", "m_hat held", "m_hat after",
              "m true (sim)", "completed"):
        t2.add_column(c, justify="right")
    for label, obstacle, imp in (("wall, impedance", wall_at(traj), True),
                                 ("wall, adaptive (plain)", wall_at(traj), False),
                                 ("held point, impedance", held_at_middle(traj), True),
                                 ("held point, adaptive (plain)", held_at_middle(traj), False)):
        r = blocked(kind, traj, opts, imp, obstacle=obstacle)
        if r.get("touch_s") is None:
            t2.add_row(label, *(["no touch"] + ["-"] * 10))
            continue
        t2.add_row(label, f"{r['peak_force_N']:.3f}", f"{r['held_force_N']:.3f}",
                   f"{r['pause_after_s']:.3f}", f"{r['m_before']:.0f}", f"{100 * r['m_spike']:.1f} %",
                   f"{100 * r['m_during_max_dev']:.1f} %",
                   f"{r['m_held']:.0f}", f"{r['m_after']:.0f}", f"{r['m_true']:.0f}", str(r["completed"]))
        if imp:
            con.print(f"{label} events:", [(round(t, 3), e) for t, e in r["events"]],
                      f"suspicions {r['suspicions']}")
    con.print(t2)
    if "--sweep" in argv:
        t4 = Table(title=f"wall sweep, {kind}, impedance mode (away {HOLD_S} s after the touch; toy 40 g on)")
        for c in ("wall at", "N/m", "|dm|/m touch to release", "before detection", "touch -> stopped s",
                  "peak force N", "completed"):
            t4.add_column(c, justify="right")
        for frac in (0.35, 0.5, 0.65):
            for k in (1000.0, 2000.0, 5000.0):
                r = blocked(kind, traj, opts, True, obstacle=wall_at(traj, frac, k))
                if r.get("touch_s") is None:
                    t4.add_row(f"{frac:.0%}", f"{k:.0f}", "no touch", "-", "-", "-", "-")
                    continue
                t4.add_row(f"{frac:.0%}", f"{k:.0f}", f"{100 * r['m_through']:.1f} %",
                           f"{100 * r['m_spike']:.1f} %", f"{r['pause_after_s']:.3f}",
                           f"{r['peak_force_N']:.3f}", str(r["completed"]))
        con.print(t4)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
