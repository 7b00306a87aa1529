"""TimeScale: the one clock that pauses, resumes and slows replays (fake time, no device)."""

import numpy as np
import pytest

from falconlfd.control import make_controller
from falconlfd.errors import InputError
from falconlfd.loop import PHASE_SETTLE, PHASE_TRAJECTORY, run_replay
from falconlfd.sim import FalconSimulator, SimConfig
from falconlfd.timescale import TimeScale
from falconlfd.trajectory import minimum_jerk_trajectory


def test_hold_ramps_to_zero_within_the_ramp_and_resumes():
    ts = TimeScale(ramp=0.1)
    dt = 0.001
    for _ in range(100):
        ts.advance(dt)
    assert ts.tau == pytest.approx(0.1)
    ts.hold("switch")
    sig, sd = [], []
    for _ in range(100):
        ts.advance(dt)
        sig.append(ts.sigma)
        sd.append(ts.sigma_dot)
    assert ts.sigma == 0.0 and ts.paused
    # smooth: sigma monotone, sigma_dot continuous (no step larger than one ramp step)
    assert np.all(np.diff(sig) <= 0)
    assert np.max(np.abs(np.diff(sd))) < 6.0 / 0.1 * 0.02
    tau_p = ts.tau
    assert tau_p == pytest.approx(0.1 + 0.05, abs=1e-6)  # half the ramp on average
    for _ in range(500):
        ts.advance(dt)
    assert ts.tau == tau_p
    ts.release("switch")
    for _ in range(100):
        ts.advance(dt)
    assert ts.sigma == 1.0 and not ts.paused


def test_two_holds_need_two_releases():
    ts = TimeScale(ramp=0.01)
    ts.hold("contact")
    ts.hold("switch")
    ts.release("contact")
    for _ in range(50):
        ts.advance(0.001)
    assert ts.paused
    ts.release("switch")
    for _ in range(50):
        ts.advance(0.001)
    assert ts.sigma == 1.0


def test_rate_never_faster_than_the_limit():
    with pytest.raises(InputError, match="faster than the limit"):
        TimeScale(rate=1.5)
    ts = TimeScale(rate=0.5)
    with pytest.raises(InputError, match="rate"):
        ts.set_rate(0.0)
    with pytest.raises(InputError, match="dt"):
        ts.advance(-1.0)


def test_chain_rule_reference():
    traj = minimum_jerk_trajectory([0, 0, 0.1], [0.02, 0.01, 0.12], 1.0)
    ts = TimeScale(rate=0.5, tau0=0.3)
    x, xd, xdd = ts.reference(traj)
    x0, xd0, xdd0 = traj.reference(0.3)
    np.testing.assert_allclose(x, x0)
    np.testing.assert_allclose(xd, 0.5 * xd0)
    np.testing.assert_allclose(xdd, 0.25 * xdd0)


def _replay(ts, on_cycle=None):
    traj = minimum_jerk_trajectory([0.0, -0.02, 0.11], [0.02, 0.02, 0.12], 1.0)
    sim = FalconSimulator(SimConfig(), start=traj.start)
    ctl = make_controller("adaptive")
    return traj, run_replay(sim, ctl, traj, settle=0.1, time_scale=ts, on_cycle=on_cycle)


def test_replay_through_a_unit_time_scale_equals_the_plain_replay():
    traj, log = _replay(TimeScale())
    sim = FalconSimulator(SimConfig(), start=traj.start)
    plain = run_replay(sim, make_controller("adaptive"), traj, settle=0.1)
    assert log.n == plain.n
    np.testing.assert_allclose(log.x_d, plain.x_d, atol=1e-12)
    assert np.max(np.abs(log.x - plain.x)) < 1e-9


def test_replay_paused_mid_way_keeps_the_path_and_finishes():
    ts = TimeScale(ramp=0.1)

    def cb(log, k):
        t = log.plant_t[k]
        if 0.4 <= t < 0.41:
            ts.hold("switch")
        if 1.0 <= t < 1.01:
            ts.release("switch")

    traj, log = _replay(ts, cb)
    assert log.meta["stop_reason"] == "completed"
    tr = log.rows(PHASE_TRAJECTORY)
    # the replay took longer by about the pause, and the reference stood still in it
    assert log.plant_t[tr][-1] > 1.5
    paused = tr & (log.plant_t > 0.55) & (log.plant_t < 1.0)
    assert np.ptp(log.t[paused]) == 0.0
    assert np.max(np.abs(log.xd_d[paused])) == 0.0
    # the path is the trajectory's: every x_d is the trajectory at log.t
    x_ref, _, _ = traj.sample(log.t[tr])
    np.testing.assert_allclose(log.x_d[tr], x_ref, atol=1e-9)
    assert log.rows(PHASE_SETTLE).sum() == 100


def test_time_limit_stops_a_replay_held_for_ever():
    ts = TimeScale()
    ts.hold("forever")
    traj = minimum_jerk_trajectory([0.0, -0.02, 0.11], [0.02, 0.02, 0.12], 0.5)
    sim = FalconSimulator(SimConfig(), start=traj.start)
    log = run_replay(sim, make_controller("adaptive"), traj, time_scale=ts, max_duration=0.3)
    assert log.meta["stop_reason"] == "time limit"
    assert log.n == 301
