"""Design study of docs/control.md: the paper experiment over 4 seeds for several settings.

Run: .venv/bin/python benchmarks/study_adaptive.py (a few minutes); prints Markdown rows:
setting, Lambda, mean RMS and worst max position error (mm), worst settle time after the
toy is added and removed (s), worst end-of-phase mass error (%), mean RMS torque step.
"""

from __future__ import annotations

import numpy as np

from falconlfd.experiment import Scenario, run_experiment

SETTINGS = [
    ("reference, none", 100.0, dict(friction_compensation="reference", friction_eps=0.1,
                                    friction_correction_eps=0.1, dead_zone=0.0)),
    ("desired, none", 100.0, dict(friction_compensation="desired", friction_eps=0.05, dead_zone=0.0)),
    ("blended, none", 100.0, dict(friction_compensation="blended", dead_zone=0.0)),
    ("blended, 5 mm/s", 50.0, {}),
    ("blended, 5 mm/s", 100.0, {}),
    ("blended, 5 mm/s (default)", 150.0, {}),
    ("blended, 10 mm/s", 100.0, dict(dead_zone=0.01)),
]


def _worst(values) -> float:
    return max(np.inf if v is None else v for v in values)


def main(seeds: int = 4) -> None:
    for label, lam, opts in SETTINGS:
        ms = [run_experiment(Scenario(seed=s, controllers=("adaptive",), Lambda=lam, **opts), None,
                             figures=False).runs["adaptive"].metrics for s in range(seeds)]
        rms = np.mean([m["rms_position_error_m"] for m in ms]) * 1e3
        mx = max(m["max_position_error_m"] for m in ms) * 1e3
        s1 = _worst(m["mass_settle_time_s"][0] for m in ms)
        s2 = _worst(m["mass_settle_time_s"][1] for m in ms)
        pe = max(max(m["mass_error_end_of_phase"]) for m in ms) * 100
        ch = np.mean([m["rms_torque_step_counts"] for m in ms])
        print(f"| {label} | {lam:g} | {rms:.3f} | {mx:.2f} | {s1:.2f} | {s2:.2f} | {pe:.1f} | {ch:.1f} |",
              flush=True)


if __name__ == "__main__":
    main()
