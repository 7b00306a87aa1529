"""Stop after a release in a momentary play session: time to rest and distance, overshoot.

A minimum-jerk reach (60 mm) is played in momentary mode from a scripted switch in virtual
time; the switch is released when the reach is at its peak speed. From the session log's
run rows (the plant's true position):

- reference stop: time from the release until the time-scaled reference stands still;
- at rest: time from the release until the grip stays within 0.2 mm of where it comes to
  rest, at under 2 mm/s;
- distance: how far the grip travels after the release;
- overshoot: how far the grip goes beyond the point where the reference stopped, along
  the direction of motion (0 when it never passes it).

Target (issue 11): at rest within 0.3 s, overshoot under 1 mm. Baseline in the same run: the
shortest stop time the engine accepts (0.05 s), an abrupt stop. The reference's stopping ramp
(a quintic of the time scale) lasts ``STOP_RAMP_SHARE`` of the stop time (0.075 s of 0.3 s),
the rest being the controller's to bring the grip to rest; the start's ramp lasts the stop
time less ``RAMP_MARGIN``.
"""

from __future__ import annotations

import pathlib
import sys
import tempfile

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "src"))

from _harness import Row
from falconlfd.geometry import HOME
from falconlfd.play import Item, PlaySession, load_session_log
from falconlfd.play.engine import RAMP_MARGIN, STOP_RAMP_SHARE
from falconlfd.play.inputs import ScriptInput
from falconlfd.trajectory import minimum_jerk_trajectory

REST_SPEED = 0.002  # m/s
REST_BAND = 0.0002  # m


def stop_figures(plant_name: str, duration: float, stop_time: float, toy_grams: float = 0.0,
                 seed: int = 0) -> dict[str, float]:
    """Release at peak speed; the stop's figures (s, m) from the true position."""
    p0 = np.array(HOME)
    p1 = p0 + np.array([0.06, 0.0, 0.0])
    traj = minimum_jerk_trajectory(p0, p1, duration, rate=1000.0)
    t_press = 0.5
    # the start ramps the time scale up over the ramp (phase lag ramp / 2), so the reach is at
    # its peak speed (tau = duration / 2) at:
    ramp = max(0.05, stop_time - RAMP_MARGIN)
    t_release = round(t_press + ramp + duration / 2 - ramp / 2, 3)
    with tempfile.TemporaryDirectory() as tmp:
        ev = pathlib.Path(tmp) / "ev.csv"
        ev.write_text(f"{t_press},1,press\n{t_release},1,release\n")
        plant = _plant(plant_name, seed)
        s = PlaySession(items=[Item.whole("reach", traj, toy_grams)], plant=plant, device="sim",
                        realtime=False, mode="momentary", inputs=[ScriptInput(ev)], stop_time=stop_time,
                        until_time=t_release + 2.0, log_dir=tmp)
        s.start()
        summary = s.wait(600)
        runs = load_session_log(pathlib.Path(tmp) / "session.h5", runs=True)["runs"]
    if summary["error"]:
        raise RuntimeError(summary["error"])
    t = runs["plant_t"]
    x = runs["truth_x"]
    v = runs["truth_v"]
    xd_d = np.linalg.norm(runs["xd_d"], axis=1)
    after = t >= t_release
    k_rel = int(np.flatnonzero(after)[0])
    u = runs["xd_d"][k_rel] / np.linalg.norm(runs["xd_d"][k_rel])
    k_ref = k_rel + int(np.flatnonzero(xd_d[k_rel:] == 0.0)[0])
    x_hold = runs["x_d"][k_ref]
    x_end = x[-1]
    speed = np.linalg.norm(v, axis=1)
    moving = (np.linalg.norm(x - x_end, axis=1) > REST_BAND) | (speed > REST_SPEED)
    last_moving = k_rel + int(np.flatnonzero(moving[k_rel:])[-1]) if moving[k_rel:].any() else k_rel
    path = np.sum(np.linalg.norm(np.diff(x[k_rel:], axis=0), axis=1))
    overshoot = max(0.0, float(np.max((x[k_rel:] - x_hold) @ u)))
    return {
        "speed_at_release": float(speed[k_rel]),
        "reference_stop": float(t[k_ref] - t[k_rel]),
        "at_rest": float(t[min(last_moving + 1, len(t) - 1)] - t[k_rel]),
        "distance": float(path),
        "overshoot": overshoot,
        "hold_error": float(np.linalg.norm(x_end - x_hold)),
    }


def _plant(name: str, seed: int):
    from falconlfd.sim import FalconSimulator

    if name == "mujoco":
        from falconlfd.mujoco_plant import MujocoFalcon

        return MujocoFalcon(seed=seed)
    return FalconSimulator(seed=seed)


def run() -> list[Row]:
    rows = []
    plants = ["sim"]
    try:
        import mujoco  # noqa: F401

        plants.append("mujoco")
    except ImportError:
        pass
    for plant in plants:
        for duration in (1.0, 0.6):
            base = stop_figures(plant, duration, 0.05)
            f = stop_figures(plant, duration, 0.3)
            v = f["speed_at_release"] * 1e3
            label = f"{plant}, 60 mm reach in {duration:g} s, release at {v:.0f} mm/s"
            rows += [
                Row("play", f"stop: time to rest after release ({label})", f["at_rest"], "s",
                    f"abrupt (0.05 s ramp): {base['at_rest']:.3f} s", "< 0.3 s",
                    "met" if f["at_rest"] < 0.3 else "NOT met"),
                Row("play", f"stop: reference still after release ({label})", f["reference_stop"], "s",
                    f"abrupt: {base['reference_stop']:.3f} s", f"= {STOP_RAMP_SHARE:.3g} x 0.3 s", ""),
                Row("play", f"stop: distance after release ({label})", f["distance"] * 1e3, "mm",
                    f"abrupt: {base['distance'] * 1e3:.2f} mm", "", ""),
                Row("play", f"stop: overshoot past the hold point ({label})", f["overshoot"] * 1e3, "mm",
                    f"abrupt: {base['overshoot'] * 1e3:.3f} mm", "< 1 mm",
                    "met" if f["overshoot"] < 1e-3 else "NOT met"),
            ]
    return rows


if __name__ == "__main__":
    for r in run():
        print(f"{r.what}: {r.value:.4g} {r.unit}  [{r.baseline}]  target {r.target} {r.verdict}")
