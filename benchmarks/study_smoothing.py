"""Smooth by default: the default fit beside the faithful one on scripted demonstrations.

Each case is a scripted minimum-jerk reach (falconlfd.demonstrator) with physiological
tremor, sampled as a Falcon reports it (jittered times, dropped samples, whole encoder
ticks), fitted rest to rest as ``falconlfd fit`` does, with ``smoothing="smooth"`` (the
default) and ``"faithful"`` (the discrepancy principle). Against the *intended* path (the
reach without tremor) it prints the RMS position and velocity errors, the peak jerk, SPARC
and LDLJ (falconlfd.smoothness), with the intended path's own values.

Usage: python benchmarks/study_smoothing.py [--quick]
"""

from __future__ import annotations

import sys

import numpy as np
from rich.console import Console
from rich.table import Table

from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.fitting import fit_trajectory
from falconlfd.smoothness import ldlj, peak_jerk, sparc

START, END = (0.005, -0.052, 0.108), (0.0, 0.05, 0.14)  # the paper's reach (FALCON.md section 8)
CASES = [(0.8, 20e-6), (1.5, 20e-6), (1.5, 50e-6), (3.0, 50e-6), (7.0, 50e-6)]
SEEDS = (1, 2, 3)


def intended(reach: MinimumJerkReach, t: np.ndarray):
    """The reach without tremor: position, velocity, acceleration at times t."""
    T = reach.duration
    tau = np.clip((t - reach.t_start) / T, 0.0, 1.0)
    d = reach.end - reach.start
    s0 = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    s1 = 30 * tau ** 2 * (1 - tau) ** 2 / T
    s2 = 60 * tau * (1 - tau) * (1 - 2 * tau) / T ** 2
    return reach.start + s0[:, None] * d, s1[:, None] * d, s2[:, None] * d


def measure(duration: float, tremor: float, seed: int) -> dict[str, dict[str, float]]:
    reach = MinimumJerkReach(START, END, duration, t_start=0.5, tremor_amplitude=tremor, seed=seed)
    demo, _ = scripted_demonstration(reach, seed=seed + 100)
    out = {}
    for name in ("smooth", "faithful"):
        tr = fit_trajectory(demo, smoothing=name, rest_to_rest=True)
        t = tr.t + tr.meta["t_offset"]
        x, v, a = intended(reach, t)
        out[name] = {"rms_mm": 1e3 * float(np.sqrt(np.mean(np.sum((tr.x - x) ** 2, 1)))),
                     "rms_v": 1e3 * float(np.sqrt(np.mean(np.sum((tr.xd - v) ** 2, 1)))),
                     "jerk": peak_jerk(tr.t, tr.xdd), "sparc": sparc(tr.t, tr.xd),
                     "ldlj": ldlj(tr.t, tr.xd, tr.xdd),
                     "fc": float((tr.meta["smoothing"].get("smooth") or {}).get("cutoff_hz", np.nan))}
        if name == "smooth":
            out["intended"] = {"rms_mm": 0.0, "rms_v": 0.0, "jerk": peak_jerk(tr.t, a),
                               "sparc": sparc(tr.t, v), "ldlj": ldlj(tr.t, v, a), "fc": np.nan}
    return out


def main(argv: list[str]) -> int:
    cases = CASES[1:3] if "--quick" in argv else CASES
    seeds = SEEDS[:1] if "--quick" in argv else SEEDS
    table = Table(title="smooth (default) vs faithful fit against the intended path "
                        f"(mean over seeds {', '.join(map(str, seeds))})")
    for col in ("reach", "tremor", "fit", "cut-off Hz", "RMS x mm", "RMS v mm/s", "peak jerk m/s^3",
                "SPARC", "LDLJ"):
        table.add_column(col, justify="right")
    for duration, tremor in cases:
        runs = [measure(duration, tremor, s) for s in seeds]
        for name in ("intended", "smooth", "faithful"):
            m = {k: float(np.mean([r[name][k] for r in runs])) for k in runs[0][name]}
            table.add_row(f"{duration:g} s", f"{tremor * 1e6:.0f} um", name,
                          "-" if np.isnan(m["fc"]) else f"{m['fc']:.2f}", f"{m['rms_mm']:.4f}",
                          f"{m['rms_v']:.2f}", f"{m['jerk']:.3g}", f"{m['sparc']:.3f}", f"{m['ldlj']:.2f}")
        table.add_section()
    Console(width=140).print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
