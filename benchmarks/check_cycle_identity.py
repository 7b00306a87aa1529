"""Bit-identity check of the simulated 1 kHz loop: run a set of virtual-time scenarios and save
every RunLog array (and the meta minus its wall-clock fields), or compare with a saved set.

    python benchmarks/check_cycle_identity.py save  OUT.npz    # e.g. on origin/main
    python benchmarks/check_cycle_identity.py check OUT.npz    # after a change: exact, NaN-aware

A speed-up of the cycle's Python (the safety layer, the simulator, the controllers, the loop's
rows) must leave every figure of every scenario bit for bit as it was; ``check`` exits 1 and
names the first differing array otherwise. The scenarios cover adaptive (payload, 1-tick noise),
computed torque, PD, the ideal plant, latency, the safety layer (one run through it, one that
trips it), the impedance mode against a wall and a floor across the approach, MuJoCo (with the
safety layer too), record under a scripted hand (simulator and the emulated Falcon) and a replay
over the emulated Falcon.
"""

from __future__ import annotations

import sys

import numpy as np

from falconlfd.control import ImpedanceController, make_controller
from falconlfd.loop import run_record, run_replay
from falconlfd.obstacles import HandWall, Wall
from falconlfd.safety import SafetyLimits, SafetyStop
from falconlfd.sim import FalconSimulator, PayloadSchedule, SimConfig
from falconlfd.timescale import TimeScale
from falconlfd.trajectory import minimum_jerk_trajectory

#: Columns that read the wall clock (they differ from run to run by nature).
WALL_COLUMNS = ("wall", "period", "compute")
#: Meta entries that read the wall clock or the machine.
WALL_META = ("realtime", "sched", "priority", "mlock", "affinity", "gc")

A = np.array([0.0, -0.03, 0.11])
B = np.array([0.0, 0.03, 0.12])
P0 = np.array([0.005, -0.052, 0.108])
P1 = np.array([0.0, 0.05, 0.14])


class _Recorder:
    def __init__(self):
        self.samples = []

    def append(self, t, ticks, buttons):
        self.samples.append((t, *ticks, buttons))

    def close(self):
        return None


def _log_arrays(prefix, log, out):
    for name in log.columns:
        if name in WALL_COLUMNS:
            continue
        out[f"{prefix}/{name}"] = np.array(getattr(log, name)[:log.n])
    meta = {k: v for k, v in sorted(log.meta.items()) if not any(w in k for w in WALL_META)}
    out[f"{prefix}/meta"] = np.array(repr(meta))
    out[f"{prefix}/n"] = np.array([log.n, log.start_index])


def _replay(prefix, out, plant, ctl, traj, **kw):
    try:
        log = run_replay(plant, ctl, traj, **kw)
        out[f"{prefix}/raised"] = np.array("")
    except SafetyStop as exc:
        log = exc.run_log
        out[f"{prefix}/raised"] = np.array(f"{type(exc).__name__}: {exc}")
    _log_arrays(prefix, log, out)
    events = getattr(ctl, "events", None)
    if events is not None:
        out[f"{prefix}/events"] = np.array(repr(events))
    return log


def scenarios() -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    traj = minimum_jerk_trajectory(P0, P1, 3.0)
    pay = PayloadSchedule.toy(80.0, 0.8, 2.2)
    _replay("adaptive_noise1", out,
            FalconSimulator(SimConfig(noise_ticks=1.0), payload=pay, seed=3, start=traj.start),
            make_controller("adaptive"), traj, settle=0.2)
    _replay("adaptive_noise05_mismatch", out,
            FalconSimulator(SimConfig(noise_ticks=0.5, mismatch=0.1), payload=pay, seed=5),
            make_controller("adaptive"), traj)  # starts at HOME: an approach
    _replay("computed_torque", out, FalconSimulator(payload=pay, seed=1, start=traj.start),
            make_controller("computed_torque"), traj)
    _replay("pd", out, FalconSimulator(SimConfig(noise_ticks=0.5), seed=2, start=traj.start),
            make_controller("pd"), traj)
    _replay("ideal_latency", out, FalconSimulator(SimConfig.ideal(latency=2), payload=pay, start=traj.start),
            make_controller("adaptive", estimator="exact"), traj)
    _replay("difference_smooth", out,
            FalconSimulator(SimConfig(friction="smooth", quantize=False), payload=pay, start=traj.start),
            make_controller("adaptive", estimator="difference", prediction_rates="estimator"), traj)
    _replay("safety_adaptive", out,
            FalconSimulator(SimConfig(noise_ticks=1.0), payload=pay, seed=4, start=traj.start),
            make_controller("adaptive"), traj, safety=SafetyLimits())
    _replay("safety_pd", out, FalconSimulator(payload=pay, seed=4),
            make_controller("pd"), traj, safety=SafetyLimits(torque=800.0))
    _replay("safety_trips_speed", out, FalconSimulator(payload=pay, seed=4),
            make_controller("adaptive"), minimum_jerk_trajectory(P0, P1, 0.6),
            safety=SafetyLimits(speed=0.2), approach=0.6)
    _replay("safety_trips_workspace", out, FalconSimulator(seed=4, start=traj.start),
            make_controller("computed_torque"), traj, safety=SafetyLimits(workspace_margin=0.049))
    # the impedance mode: a wall at the middle of the reach, let go at 2.5 s
    reach = minimum_jerk_trajectory(A, B, 2.0)
    d = (reach.end - reach.start) / np.linalg.norm(reach.end - reach.start)
    wall = Wall(point=tuple(reach.x[reach.n_samples // 2]), normal=tuple(-d), stiffness=2000.0, damping=5.0,
                t_off=2.5)
    ts = TimeScale()
    _replay("impedance_wall", out,
            FalconSimulator(payload=PayloadSchedule.toy(40.0, 0.2, None), start=reach.start, f_ext=wall),
            ImpedanceController.for_task(reach, time_scale=ts), reach, settle=0.3, time_scale=ts,
            max_duration=reach.duration + 6.0)
    floor = HandWall(Wall(point=(0.0, -0.03, 0.11), normal=(0.0, 1.0, 0.0)), 1.5)
    ts = TimeScale(tau0=float(traj.t[0]))
    _replay("impedance_floor_approach", out,
            FalconSimulator(SimConfig(noise_ticks=0.5), f_ext=floor, seed=6),
            ImpedanceController.for_task(traj, time_scale=ts), traj, time_scale=ts, safety=SafetyLimits())
    try:
        from falconlfd.mujoco_plant import MujocoFalcon
    except ImportError:  # pragma: no cover
        MujocoFalcon = None
    if MujocoFalcon is not None:
        _replay("mujoco_adaptive", out, MujocoFalcon(payload=pay, seed=7, start=traj.start),
                make_controller("adaptive"), traj)
        _replay("mujoco_safety_ct", out, MujocoFalcon(payload=pay, seed=7),
                make_controller("computed_torque"), traj, safety=SafetyLimits())
        ts = TimeScale()
        _replay("mujoco_impedance_wall", out,
                MujocoFalcon(payload=PayloadSchedule.toy(40.0, 0.2, None), start=reach.start,
                             f_ext=Wall(point=wall.point, normal=wall.normal, stiffness=2000.0, damping=5.0,
                                        t_off=2.5)),
                ImpedanceController.for_task(reach, time_scale=ts), reach, settle=0.3, time_scale=ts,
                max_duration=reach.duration + 6.0)
    # record under a scripted hand: the simulator (zero torque, then gravity compensation)
    for name, ctl, safety in (("record_sim_zero", None, None),
                              ("record_sim_gravity", "gravity", SafetyLimits())):
        sim = FalconSimulator(seed=8, start=P0)
        sim.set_hand(lambda t: P0 + (P1 - P0) * min(t / 1.5, 1.0) ** 2)
        rec = _Recorder()
        res = run_record(sim, rec, controller=ctl, duration=1.2, start_button=None, stop_button=None,
                         safety=safety)
        _log_arrays(name, res.log, out)
        out[f"{name}/samples"] = np.array(rec.samples, dtype=float)
    # the emulated Falcon in virtual time: record by buttons, replay with a toy
    from falconlfd.device import emulated_falcon, scripted_session

    hand, buttons, _ = scripted_session(duration=0.6, press_at=0.5, lead=0.2, tail=0.2, seed=0)
    dev = emulated_falcon(seed=0, hand=hand, buttons=buttons, link_options={"p0": hand(0.0)})
    rec = _Recorder()
    res = run_record(dev, rec, safety=SafetyLimits(estop_buttons=0))
    _log_arrays("record_emulated", res.log, out)
    out["record_emulated/samples"] = np.array(rec.samples, dtype=float)
    dev = emulated_falcon(seed=0, homed=True, sim=FalconSimulator(payload=pay, seed=9))
    _replay("replay_emulated", out, dev, make_controller("adaptive"), minimum_jerk_trajectory(A, B, 1.5),
            approach=0.5, safety=SafetyLimits())
    return out


def compare(saved, now) -> list[str]:
    bad = []
    for key in sorted(set(saved) | set(now)):
        if key not in saved or key not in now:
            bad.append(f"{key}: only in {'the saved set' if key in saved else 'this run'}")
            continue
        a, b = saved[key], now[key]
        nan_ok = a.dtype.kind in "fc"
        if a.shape != b.shape or a.dtype != b.dtype or not np.array_equal(a, b, equal_nan=nan_ok):
            where = ""
            if a.shape == b.shape and a.dtype.kind in "fc":
                diff = np.flatnonzero(~((a == b) | (np.isnan(a) & np.isnan(b))).ravel())
                where = f" ({diff.size} elements differ, first at flat index {diff[0]})" if diff.size else ""
            bad.append(f"{key}: differs{where}")
    return bad


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("save", "check"):
        print(__doc__)
        return 2
    out = scenarios()
    if argv[0] == "save":
        np.savez_compressed(argv[1], **out)
        print(f"saved {len(out)} arrays to {argv[1]}")
        return 0
    with np.load(argv[1]) as f:
        saved = {k: f[k] for k in f.files}
    bad = compare(saved, out)
    for line in bad:
        print(line)
    print(f"{len(out)} arrays, {len(bad)} differ" + ("" if bad else ": bit-identical"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
