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


def test_a_ramp_is_a_quintic_jerk_continuous_at_both_ends():
    T, dt = 0.1, 1e-4
    ts = TimeScale(ramp=T)
    ts.advance(0.05)
    ts.hold("switch")
    sdd = []
    for _ in range(int(round(T / dt)) + 5):
        ts.advance(dt)
        sdd.append(ts.sigma_ddot)
    sdd = np.array(sdd)
    snap = 60.0 / T ** 3  # the quintic smoothstep's largest third derivative, at its ends
    # sigma_ddot starts from zero and ends at zero without a step (a cubic steps by 6 / T^2)
    assert abs(sdd[0]) <= snap * dt * 1.001
    assert np.max(np.abs(np.diff(sdd))) <= snap * dt * 1.001
    assert sdd[-1] == 0.0 and ts.paused
    # the reference's jerk through the ramp's start: what the motion had before, no step
    traj = minimum_jerk_trajectory([0.0, 0.0, 0.1], [0.06, 0.0, 0.1], 0.6, rate=1000.0)
    ts = TimeScale(ramp=T, tau0=0.2005)  # between two samples (the spline's jerk steps at its knots)
    j_before = ts.jerk(traj)
    ts.hold("switch")
    ts.advance(1e-6)
    # (the cubic ramp stepped the jerk by about 16 times its size here)
    assert np.linalg.norm(ts.jerk(traj) - j_before) < 1e-2 * np.linalg.norm(j_before)


@pytest.mark.parametrize("first", ["hold", "release"])
@pytest.mark.parametrize("at", [0.01, 0.03, 0.05, 0.08])
def test_an_interrupting_ramp_continues_from_the_current_slope_and_curvature(first, at):
    T = 0.1
    ts = TimeScale(ramp=T)
    if first == "release":
        ts.hold("switch")
        ts.advance(1.0)
        assert ts.paused
        ts.release("switch")
    else:
        ts.hold("switch")
    ts.advance(at)
    before = (ts.sigma, ts.sigma_dot, ts.sigma_ddot)
    assert abs(before[1]) > 1.0  # mid-ramp: a slope to continue
    (ts.release if first == "hold" else ts.hold)("switch")
    ts.advance(1e-6)
    # no step in the rate, its slope or its curvature (the cubic restarted the slope at zero)
    assert abs(ts.sigma - before[0]) < 1e-4
    assert abs(ts.sigma_dot - before[1]) < 1e-2
    assert abs(ts.sigma_ddot - before[2]) < 1.0
    taus, sig = [ts.tau], []
    for _ in range(200):
        ts.advance(0.001)
        taus.append(ts.tau)
        sig.append(ts.sigma)
    assert np.all(np.diff(taus) >= 0.0) and min(sig) >= 0.0 and max(sig) <= 1.0
    assert ts.sigma == (1.0 if first == "hold" else 0.0) and ts.sigma_dot == 0.0 and ts.sigma_ddot == 0.0


def test_stop_distance_is_where_the_hold_ends():
    ts = TimeScale(ramp=0.2)
    ts.hold("a")
    ts.advance(0.5)
    ts.release("a")
    ts.advance(0.07)  # mid-resume: slope and curvature
    predicted = ts.tau + ts.stop_distance()
    ts.hold("a")
    for _ in range(300):
        ts.advance(0.001)
    assert ts.paused and ts.tau == pytest.approx(predicted, abs=1e-12)


def test_switch_chatter_keeps_the_rate_in_bounds():
    rng = np.random.default_rng(3)
    ts = TimeScale(ramp=0.2)
    held, lo, hi = False, 1.0, 0.0
    for _ in range(20000):
        if rng.random() < 0.02:  # toggles every 50 ms on average, four times faster than the ramps
            held = not held
            (ts.hold if held else ts.release)("a")
        ts.advance(0.001)
        lo, hi = min(lo, ts.sigma), max(hi, ts.sigma)
    assert lo >= 0.0 and hi <= 1.0
