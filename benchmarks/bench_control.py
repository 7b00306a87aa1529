"""Reproduction figures: one control step, the simulator step, and the paper experiment."""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from _harness import Row, once, per_call, verdict
from falconlfd.control import make_controller
from falconlfd.experiment import Scenario, run_experiment
from falconlfd.loop import run_replay
from falconlfd.safety import SafetyLimits
from falconlfd.sim import FalconSimulator
from falconlfd.trajectory import minimum_jerk_trajectory


def _stepper(name: str):
    """A step function replaying, in order, the readings of a real replay in the simulator
    (a 5 s reach): the estimator and FK see consecutive, moving samples as in the loop."""
    traj = minimum_jerk_trajectory([0.005, -0.052, 0.108], [0.0, 0.05, 0.14], 5.0)
    sim = FalconSimulator(start=traj.start)
    r = sim.reset()
    c = make_controller(name)
    c.reset(r)
    seq = []
    for _ in range(5000):
        ref = traj.reference(r.t)
        seq.append((r, ref))
        r = sim.step(c.step(r, *ref))
    fresh = make_controller(name)
    state = {"k": 0}

    def step():
        k = state["k"]
        if k == len(seq):
            fresh.reset(seq[0][0])
            k = 0
        r, ref = seq[k]
        state["k"] = k + 1
        return fresh.step(r, *ref)

    fresh.reset(seq[0][0])
    return step, sim


def _replay_cycle(repeat: int = 5) -> dict[str, float]:
    """CPU time (s) of one cycle of a 5 s replay (adaptive, on the simulator, in virtual time),
    through the safety layer (``"safe"``) and without it (``"bare"``): median of ``repeat`` runs."""
    traj = minimum_jerk_trajectory([0.005, -0.052, 0.108], [0.0, 0.05, 0.14], 5.0)

    def replay(safety) -> float:
        sim = FalconSimulator(start=traj.start)
        t0 = time.thread_time()
        log = run_replay(sim, make_controller("adaptive"), traj, safety=safety)
        return (time.thread_time() - t0) / log.n

    replay(SafetyLimits())  # warm up (kernels, imports)
    times: dict[str, list[float]] = {"safe": [], "bare": []}
    for _ in range(repeat):  # interleaved: a load that comes and goes shifts both
        times["safe"].append(replay(SafetyLimits()))
        times["bare"].append(replay(None))
    return {k: statistics.median(v) for k, v in times.items()}


def run() -> list[Row]:
    rows: list[Row] = []
    us = 1e6
    step, sim = _stepper("adaptive")
    t_ad = per_call(step, number=4999)
    step_ct, _ = _stepper("computed_torque")
    t_ct = per_call(step_ct, number=4999)
    step_pd, _ = _stepper("pd")
    t_pd = per_call(step_pd, number=4999)
    rows.append(Row("control", "adaptive control step (ticks in, torque out, gamma updated)", t_ad * us,
                    "us/step", f"computed torque {t_ct * us:.1f} us; PD {t_pd * us:.1f} us", "<= 25 us",
                    verdict(t_ad * us, 25)))
    tau = np.array([-381.5, 95.7, 285.7])
    sim.reset(np.array([0.0, 0.0, 0.11]))
    t_sim = per_call(lambda: sim.step(tau), number=3000)
    rows.append(Row("control", "simulator step (1 ms, 4 substeps, sticking friction)", t_sim * us, "us/step"))
    cyc = _replay_cycle()
    rows.append(Row("control", "replay cycle through the safety layer (simulator, adaptive; plant, "
                    "controller, checks, log row; CPU time)", cyc["safe"] * us, "us/cycle",
                    f"without the safety layer {cyc['bare'] * us:.1f} us"))

    res = {}

    def sims():
        res["r"] = run_experiment(Scenario(), None, figures=False)

    wall = once(sims, repeat=3)
    r = res["r"]
    per = r.timings["simulated_time_per_controller"]
    fit = r.timings["demonstration_and_fit"]
    rows.append(Row("control", f"paper experiment simulations (3 controllers x {per:.2f} s simulated)",
                    r.timings["simulations"], "s wall",
                    f"{per * len(r.runs):.1f} s simulated; demo + fit {fit:.2f} s",
                    "< 5 s", verdict(r.timings["simulations"], 5.0)))
    with tempfile.TemporaryDirectory() as out:
        # --force: the second run replaces the first's outputs (without it, it exits 2)
        cmd = [sys.executable, "-m", "falconlfd.cli", "experiment", "paper", "--out", out, "--force"]
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
        best = min(times)
    base = once(lambda: subprocess.run([sys.executable, "-c", "import falconlfd.cli"], check=True), repeat=2)
    rows.append(Row("control", "whole `falconlfd experiment paper` (figures included)", best, "s wall",
                    f"python start + CLI import {base:.2f} s; in-process run {wall:.2f} s", "< 10 s",
                    verdict(best, 10.0)))
    return rows
