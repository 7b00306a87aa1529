"""Impedance mode: free tracking unchanged, gentle and paused when blocked, estimate kept."""

import math

import numpy as np
import pytest

from falconlfd.control import ImpedanceController, make_controller
from falconlfd.control.impedance import CONTACT, FREE
from falconlfd.errors import InputError
from falconlfd.loop import run_replay
from falconlfd.obstacles import HeldPoint, Wall
from falconlfd.sim import FalconSimulator, PayloadSchedule
from falconlfd.timescale import TimeScale
from falconlfd.trajectory import minimum_jerk_trajectory

A = np.array([0.0, -0.03, 0.11])
B = np.array([0.0, 0.03, 0.12])


@pytest.fixture(scope="module")
def reach():
    return minimum_jerk_trajectory(A, B, 2.0)


def test_free_of_contact_it_is_the_adaptive_law(reach):
    logs = []
    for name in ("same gain", "impedance", "plain"):
        ts = TimeScale()
        # "same gain": the impedance mode's free law, the tracking-error update alone (the
        # composite term reads a push as mass; docs/control.md) at its rate
        ctl = ImpedanceController.for_task(reach, time_scale=ts) if name == "impedance" \
            else make_controller("adaptive", **({"mass_gain_factor": 3.0, "composite_time": 0.0}
                                                if name == "same gain" else {}))
        sim = FalconSimulator(payload=PayloadSchedule.toy(40.0, 0.5, 1.5), start=reach.start)
        logs.append((ctl, run_replay(sim, ctl, reach, settle=0.2, time_scale=ts)))
    (_, same), (imp, log), (_, plain) = logs
    assert imp.events == [] and imp.suspicions == 0  # a toy is not an obstacle
    # identical torques until the adaptation is first slowed (deviation above the calm one, or
    # direction evidence) ...
    slowed = np.flatnonzero(np.abs(log.m_hat - same.m_hat) > 0)
    first = int(slowed[0]) if slowed.size else log.n
    assert first > 100
    np.testing.assert_array_equal(log.tau[:first - 1], same.tau[:first - 1])
    # ... and free tracking no worse than 1.5 times the plain law's (the target)
    rms = [float(np.sqrt(np.mean(np.sum((lg.truth_x - lg.x_d) ** 2, 1)))) for lg in (plain, log)]
    assert rms[1] <= 1.5 * rms[0]


@pytest.mark.parametrize("grams", [40.0, 60.0])
def test_a_toy_step_is_not_taken_for_an_obstacle(grams):
    """A toy added and removed mid-reach on a path with a horizontal component: its weight acts
    along gravity, so the direction test never suspects an obstacle and no contact is declared."""
    traj = minimum_jerk_trajectory(np.array([-0.03, -0.02, 0.11]), np.array([0.03, 0.02, 0.12]), 2.0)
    ts = TimeScale()
    ctl = ImpedanceController.for_task(traj, time_scale=ts)
    sim = FalconSimulator(payload=PayloadSchedule.toy(grams, 0.6, 1.4), start=traj.start)
    log = run_replay(sim, ctl, traj, settle=0.3, time_scale=ts)
    assert ctl.suspicions == 0 and ctl.events == []
    assert not ts.holds and log.meta["stop_reason"] == "completed"
    assert float(np.max(log.m_hat)) > ctl.params.m + 0.5 * grams * 10.0  # it did learn the toy


def _wall_at_middle(traj, t_off=math.inf):
    d = (traj.end - traj.start) / np.linalg.norm(traj.end - traj.start)
    return Wall(point=tuple(traj.x[traj.n_samples // 2]), normal=tuple(-d), stiffness=2000.0, damping=5.0,
                t_off=t_off)


def _phases(ctl):
    """The contact events without the retries (a retry while the obstacle is still there ends
    "still blocked"; the release that follows is the obstacle's going)."""
    return [e for _, e in ctl.events if e not in ("retry", "still blocked") and not e.startswith("load ")]


def _retries_found_it_blocked(ctl):
    """Every retry before the last release found the grip still blocked."""
    ev = [e for _, e in ctl.events]
    last = len(ev) - 1 - ev[::-1].index("release") if "release" in ev else len(ev)
    tries = [i for i, e in enumerate(ev[:last]) if e == "retry"]
    return all(i + 1 < len(ev) and ev[i + 1] == "still blocked" for i in tries)


def _blocked(traj, controller, ts, wall):
    sim = FalconSimulator(payload=PayloadSchedule.toy(40.0, 0.2, None), start=traj.start, f_ext=wall)
    sig = []
    log = run_replay(sim, controller, traj, settle=0.3, time_scale=ts, max_duration=traj.duration + 6.0,
                     on_cycle=lambda lg, k: sig.append(ts.sigma))
    n = log.n
    F = np.array([np.linalg.norm(wall.force(log.plant_t[k], log.truth_x[k], log.truth_v[k]))
                  for k in range(n)])
    return log, F, np.array(sig[:n])


@pytest.fixture(scope="module")
def blocked_mid(reach):
    """The impedance mode on ``reach``, blocked at its middle by a wall that lets go at 2.5 s:
    one run for the two tests that read it (the controller, the log, the wall's force, sigma)."""
    ts = TimeScale()
    ctl = ImpedanceController.for_task(reach, time_scale=ts)
    wall = _wall_at_middle(reach, t_off=2.5)  # the hand lets go at 2.5 s
    return (ctl, *_blocked(reach, ctl, ts, wall))


def test_blocked_mid_replay_pauses_gently_and_resumes_when_released(reach, blocked_mid):
    ctl, log, F, sig = blocked_mid
    t = log.plant_t
    touch = float(t[np.flatnonzero(F > 0)[0]])
    stop = float(t[np.flatnonzero((t >= touch) & (sig == 0.0))[0]])
    assert stop - touch <= 0.2  # paused within 0.2 s of the first touch
    assert F.max() < 2.0  # N, beyond the toy, which the controller carries
    assert _phases(ctl) == ["contact", "release", "adapting"]
    assert _retries_found_it_blocked(ctl)
    m_before = float(np.mean(log.m_hat[(t > touch - 0.2) & (t < touch)]))
    t_contact = ctl.events[0][0]
    # from the moment contact is declared (the estimate rolled back, then frozen) to the end
    after = t >= t_contact + 0.002
    m_true = 486.0 + 400.0  # the effector and the 40 g toy
    assert abs(m_before - m_true) < 0.1 * m_true
    assert np.max(np.abs(log.m_hat[after] - m_true)) < 0.1 * m_true
    assert log.meta["stop_reason"] == "completed"
    np.testing.assert_allclose(log.x_d[-1], reach.end, atol=1e-12)  # the replay went on to the end
    assert np.linalg.norm(log.truth_x[-1] - reach.end) < 2e-3


@pytest.mark.parametrize("obstacle", ["wall", "held point"])
def test_blocked_across_a_sideways_path_the_direction_test_catches_it_early(obstacle):
    """A mostly horizontal reach blocked at its middle (a wall across it, or a hand holding the
    grip): the momentum the loop gains opposes the path, not gravity, so the estimate freezes and
    contact is declared at ``direction_deviation`` (1 mm), before the 2 mm of the size test; the
    estimate stays within 10 % of its value before the touch, from the touch to the release
    (before detection too); the replay resumes and completes."""
    traj = minimum_jerk_trajectory(np.array([-0.03, -0.01, 0.11]), np.array([0.03, 0.0, 0.12]), 2.0)
    mid = traj.x[traj.n_samples // 2]
    t_mid = float(traj.t[traj.n_samples // 2])
    if obstacle == "wall":
        block = _wall_at_middle(traj, t_off=t_mid + 0.3 + 1.0)
    else:
        block = HeldPoint(point=tuple(mid), stiffness=300.0, damping=3.0, t_on=t_mid, t_off=t_mid + 1.0)
    ts = TimeScale()
    ctl = ImpedanceController.for_task(traj, time_scale=ts)
    log, F, sig = _blocked(traj, ctl, ts, block)
    assert ctl.suspicions >= 1
    assert _phases(ctl) == ["contact", "release", "adapting"]
    assert _retries_found_it_blocked(ctl)
    t = log.plant_t
    t_contact = ctl.events[0][0]
    k = int(np.searchsorted(t, t_contact))
    assert np.linalg.norm(log.e[k]) < ctl.contact_deviation  # declared by the direction test
    assert np.any(sig == 0.0)  # the replay paused
    touch = float(t[np.flatnonzero(F > 0)[0]])
    m_before = float(np.mean(log.m_hat[(t > touch - 0.1) & (t < touch)]))
    t_release = next(te for te, e in ctl.events if e == "release")
    through = (t >= touch) & (t <= t_release)  # from the touch to the release
    assert np.max(np.abs(log.m_hat[through] - m_before)) < 0.1 * m_before
    assert log.meta["stop_reason"] == "completed"
    assert np.linalg.norm(log.truth_x[-1] - traj.end) < 2e-3


def test_the_plain_law_pushes_harder(reach, blocked_mid):
    ts = TimeScale()
    _, F_plain, _ = _blocked(reach, make_controller("adaptive"), ts, _wall_at_middle(reach, t_off=2.5))
    F_imp = blocked_mid[2]  # the impedance mode against the same wall
    assert F_plain.max() > 1.5 * F_imp.max()


def test_contact_state_machine_on_a_fake_clock():
    ts = TimeScale()
    ctl = ImpedanceController(time_scale=ts, detect_time=0.01, release_time=0.1, blend_time=0.05)
    ctl.gamma_hat = 0.4
    t = 0.0
    for _ in range(5):
        ctl._update_contact(t, 0.0001)
        t += 0.001
    ctl.gamma_hat = 0.9  # what an obstacle would teach the estimate while the deviation grows
    for _ in range(9):  # 8 ms above the threshold: not yet
        ctl._update_contact(t, 0.003)
        t += 0.001
    assert ctl.contact == FREE
    for _ in range(5):
        ctl._update_contact(t, 0.003)
        t += 0.001
    assert ctl.contact == CONTACT and ctl.frozen and "contact" in ts.holds
    assert ctl.gamma_hat == 0.4  # rolled back to the calm value
    for _ in range(200):
        ctl._update_contact(t, 0.0015)  # between the thresholds: stays in contact
        t += 0.001
    assert ctl.contact == CONTACT and ctl.alpha == 1.0
    for _ in range(102):
        ctl._update_contact(t, 0.0005)
        t += 0.001
    assert ctl.contact == FREE and not ts.holds
    for _ in range(60):
        ctl._update_contact(t, 0.0005)
        t += 0.001
    assert ctl.alpha == 0.0 and not ctl.frozen


def test_direction_test_on_a_fake_clock():
    """Momentum gained along gravity (a toy) raises no suspicion; momentum gained against the
    path's horizontal direction does: the estimate freezes at once, and contact is declared at
    the lower ``direction_deviation`` instead of ``contact_deviation``."""
    ts = TimeScale()
    ctl = ImpedanceController(time_scale=ts, direction_impulse=0.009, direction_window=0.04,
                              direction_deviation=0.001, contact_deviation=0.002)
    path = np.array([0.03, 0.01, 0.0])  # moving right (and a little up), m/s
    t, toy = 0.0, np.zeros(3)
    for _ in range(100):  # a toy: 0.5 N s of downward momentum per second, for 0.1 s
        toy[1] -= 0.5 * 0.001 / 1e-4  # counts s/m
        ctl._update_contact(t, 0.0008, ctl._opposing_impulse(t, toy, path))
        t += 0.001
    assert not ctl.suspect and ctl.contact == FREE and ctl._wary == pytest.approx(
        max(0.0, _smooth_wary(ctl, 0.0008)))
    blocked = toy.copy()
    for _ in range(40):  # blocked: the loop gains momentum against the motion (to the left)
        blocked[0] -= 0.3 * 0.001 / 1e-4
        ctl._update_contact(t, 0.0008, ctl._opposing_impulse(t, blocked, path))
        t += 0.001
    assert ctl.suspect and ctl._wary == 1.0 and ctl.contact == FREE  # frozen, not yet in contact
    for _ in range(11):  # 1.2 mm > direction_deviation for detect_time: contact
        ctl._update_contact(t, 0.0012, ctl._opposing_impulse(t, blocked, path))
        t += 0.001
    assert ctl.contact == CONTACT and "contact" in ts.holds
    # a near-vertical path: no horizontal direction to oppose, so no evidence either way
    still = ImpedanceController(direction_impulse=0.009)
    assert still._opposing_impulse(0.0, np.zeros(3), np.array([0.0, 0.03, 0.0])) == 0.0
    assert still._opposing_impulse(0.05, np.array([-1e3, 0.0, 0.0]), np.array([0.001, 0.03, 0.0])) == 0.0


def test_loop_momentum_is_the_model_mass_times_s():
    from falconlfd.control.impedance import loop_momentum
    from falconlfd.kinematics import inverse_kinematics_and_jacobian

    _, J = inverse_kinematics_and_jacobian(np.array([0.01, -0.02, 0.12]))
    s = np.array([0.01, -0.03, 0.02])
    p = np.empty(3)
    loop_momentum(J, s, 5.5, 886.0, p)
    np.testing.assert_allclose(p, (5.5 * J.T @ J + 886.0 * np.eye(3)) @ s, rtol=1e-12)


def _smooth_wary(ctl, dev):
    e_w = 0.25 * ctl.contact_deviation
    u = min(max((dev - e_w) / (ctl.contact_deviation - e_w), 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def test_gains_from_the_task(reach):
    ctl = ImpedanceController.for_task(reach, contact_force=0.5)
    e_c = ctl.contact_deviation + reach.peak_speed * (ctl.detect_time + 0.5 * ctl.pause_time)
    assert ctl.task["K_c_N_per_m"] == pytest.approx(0.5 / e_c)
    np.testing.assert_allclose(ctl.K_c, 0.5 / e_c * 1e4)
    slow = ImpedanceController.for_task(minimum_jerk_trajectory(A, B, 6.0))
    assert slow.task["K_c_N_per_m"] > ctl.task["K_c_N_per_m"]  # slower task: stiffer in contact
    with pytest.raises(InputError, match="hysteresis"):
        ImpedanceController(contact_deviation=0.001, release_deviation=0.002)


def test_obstacles_push_only_from_their_side():
    w = Wall(point=(0.0, 0.0, 0.1), normal=(0.0, 0.0, 2.0), stiffness=1000.0, damping=0.0)
    np.testing.assert_array_equal(w.force(0.0, [0, 0, 0.101], [0, 0, 0]), 0.0)
    np.testing.assert_allclose(w.force(0.0, [0, 0, 0.099], [0, 0, 0]), [0, 0, 1.0])
    np.testing.assert_allclose(w(0.0, [0, 0, 0.099], [0, 0, 0]), [0, 0, -1e4])  # plant load, counts/m
    damped = Wall(point=(0.0, 0.0, 0.1), normal=(0.0, 0.0, 1.0), stiffness=1000.0, damping=100.0)
    assert np.all(damped.force(0.0, [0, 0, 0.0999], [0, 0, 1.0]) == 0.0)  # leaving fast: never pulls
    h = HeldPoint(point=(0.0, 0.0, 0.1), stiffness=100.0, damping=0.0, t_on=1.0, t_off=2.0)
    np.testing.assert_array_equal(h.force(0.5, [0.01, 0, 0.1], [0, 0, 0]), 0.0)
    np.testing.assert_allclose(h.force(1.5, [0.01, 0, 0.1], [0, 0, 0]), [-1.0, 0, 0])
    with pytest.raises(InputError, match="normal"):
        Wall(point=(0, 0, 0.1), normal=(0, 0, 0))


def test_a_wall_stops_the_mujoco_falcon():
    pytest.importorskip("mujoco")
    from falconlfd.mujoco_plant import MujocoFalcon

    # no torque: the grip falls (gravity along -y) onto a floor 5 mm below
    floor = Wall(point=(0.0, -0.005, 0.11), normal=(0.0, 1.0, 0.0), stiffness=3000.0, damping=10.0)
    plant = MujocoFalcon(start=(0.0, 0.0, 0.11), f_ext=floor)
    plant.reset()
    for _ in range(600):
        r = plant.step(np.zeros(3))
    y = float(r.truth["x"][1])
    assert -0.0065 < y < -0.005  # resting on the floor, pressed in by the weight only


def test_cli_replay_with_the_impedance_mode_and_a_wall(tmp_path, capsys, reach):
    from falconlfd.cli import main
    from falconlfd.loop import RunLog
    from falconlfd.storage import save_trajectory

    p = tmp_path / "t.h5"
    save_trajectory(reach, p)
    d = (reach.end - reach.start) / np.linalg.norm(reach.end - reach.start)
    mid = reach.x[reach.n_samples // 2]
    wall = ",".join(f"{v:.6f}" for v in mid) + ":" + ",".join(f"{v:.6f}" for v in -d)
    code = main(["replay", str(p), "--controller", "impedance", "--wall", wall, "--payload", "+40g@0.2",
                 "--no-status", "-o", str(tmp_path / "r.h5")])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "contact at" in out and "release at" in out
    log = RunLog.load(tmp_path / "r.h5")
    np.testing.assert_allclose(log.x_d[log.n - 1], reach.end, atol=1e-9)
    code = main(["replay", str(p), "--wall", "0,0,0.1", "--no-status", "-o", str(tmp_path / "r2.h5")])
    assert code == 2 and "X,Y,Z:NX,NY,NZ" in capsys.readouterr().err


def test_a_toy_put_on_while_blocked_is_learnt_after_the_release(tmp_path, capsys):
    # the new-user trial: the approach hits a wall, the toy goes on while the grip is held
    # there (the estimate frozen), the wall goes away. The toy's sag, unlearnt while the
    # replay ramped up from rest (estimate held at rest, slowed as the deviation grew), read
    # as a second contact that never released: paused until the time limit, toy -1.7 g
    from falconlfd.cli import main
    from falconlfd.experiment import Scenario, _demonstrate
    from falconlfd.loop import RunLog
    from falconlfd.storage import save_trajectory

    _, _, traj = _demonstrate(Scenario())
    p = save_trajectory(traj, tmp_path / "traj.h5")
    code = main(["replay", str(p), "--controller", "impedance", "--payload", "+40g@0.5", "--wall",
                 "0.003,-0.03,0.11:0,1,0", "--no-status", "-o", str(tmp_path / "r.h5")])
    out, err = capsys.readouterr()
    assert code == 0, err
    events = out.split("impedance mode: contact events")[1].splitlines()[0]
    assert events.count("contact at") == 1 and "release at" in events, events
    log = RunLog.load(tmp_path / "r.h5")
    assert log.meta["stop_reason"] == "completed"
    np.testing.assert_allclose(log.x_d[log.n - 1], traj.end, atol=1e-9)
    assert abs(log.payload_estimate_g[log.n - 1] - 40.0) < 4.0  # learnt, within 10 %


@pytest.mark.parametrize(("wall", "message"), [("0,0,0.12:0,0,0", "normal must not be zero"),
                                               ("nan,0,0.12:0,0,1", "point"),
                                               ("0,0.02,0.13:0,1,0", "20.0 mm behind the wall"),
                                               ("5,0,0:1,0,0", "5000.0 mm behind the wall"),
                                               ("0,0,0.12:0,-1,0", "starts on the wall")])
def test_cli_replay_a_bad_wall_names_the_option(tmp_path, capsys, reach, wall, message):
    """A zero normal or a non-finite point: exit 2, the message names --wall (it did not). A
    wall with the resting grip behind it (a normal typed the wrong way) flung the simulated grip
    at 0.6-1.7 m/s into a safety stop; it is refused before the run."""
    from falconlfd.cli import main
    from falconlfd.storage import save_trajectory

    p = tmp_path / "t.h5"
    save_trajectory(reach, p)
    code = main(["replay", str(p), "--wall", wall, "--no-status", "-o", str(tmp_path / "r.h5")])
    err = capsys.readouterr().err
    assert code == 2 and f"--wall {wall!r}: " in err and message in err, err
    assert not (tmp_path / "r.h5").exists()


def test_the_disturbance_observer_sees_a_known_push():
    """The observer's force (the model's residual, from the torque and the encoders) moved by a
    known constant push by that push, during the reach (run with and without it)."""
    traj = minimum_jerk_trajectory(np.array([-0.03, -0.02, 0.11]), np.array([0.03, 0.02, 0.12]), 2.0)
    push = np.array([0.15, 0.0, -0.1])  # N on the effector
    seen = []
    for F in (np.zeros(3), push):
        ts = TimeScale()
        # the observer runs, its test cannot act (thresholds out of reach): the same law both times
        ctl = ImpedanceController.for_task(traj, time_scale=ts, direction_impulse=1e3, direction_force=1e9)
        f_hat = []
        sim = FalconSimulator(start=traj.start, f_ext=lambda t, x, v, F=F: -F / 1e-4)
        log = run_replay(sim, ctl, traj, settle=0.3, time_scale=ts,
                         on_cycle=lambda lg, k, ctl=ctl, f_hat=f_hat: f_hat.append(ctl._fh * 1e-4))
        t = log.plant_t[:log.n]
        mid = (t > 0.3 + 0.7) & (t < 0.3 + 1.3)  # the middle of the reach, joints clear of reversal
        seen.append(np.array(f_hat)[mid].mean(axis=0))
        assert ctl.events == [] and ctl.suspicions == 0
    np.testing.assert_allclose(seen[1] - seen[0], push, atol=0.02)


def test_a_hand_holding_the_grip_on_a_steep_reach_barely_moves_the_estimate():
    """The demo's reach (17.6 degrees off vertical, 40 g toy on): a hand holds the grip at the
    middle (300 N/m, a pull that builds slowly). The observer's force turns against the path
    before the deviation is large, so the estimate moves less than 10 % before the contact is
    declared; the momentum statistic alone let it move some 30 % (docs/control.md)."""
    from falconlfd.experiment import Scenario, _demonstrate

    scenario = Scenario()
    _, _, traj = _demonstrate(scenario)
    opts = scenario.controller_options("adaptive")
    k = traj.n_samples // 2
    t_mid = float(traj.t[k] - traj.t[0])
    rises = {}
    for source in ("observer", "momentum"):
        hand = HeldPoint(point=tuple(traj.x[k]), stiffness=300.0, damping=3.0, t_on=t_mid, t_off=t_mid + 1.5)
        ts = TimeScale()
        ctl = ImpedanceController.for_task(traj, time_scale=ts, direction_source=source, **opts)
        sim = FalconSimulator(payload=PayloadSchedule.toy(40.0, 1.5, None), seed=0, start=traj.start,
                              f_ext=hand)
        log = run_replay(sim, ctl, traj, settle=0.5, approach=0, time_scale=ts,
                         max_duration=traj.duration + 10.0)
        t = log.plant_t[:log.n]
        m = log.m_hat[:log.n]
        touch = hand.t_on
        m_before = float(np.mean(m[(t >= touch - 0.3) & (t < touch)]))
        t_contact = next(te for te, e in ctl.events if e == "contact")
        pre = (t >= touch) & (t < t_contact + 0.001)
        rises[source] = float(np.max(np.abs(m[pre] - m_before)) / m_before)
        assert log.meta["stop_reason"] == "completed"
    assert rises["observer"] < 0.1
    assert rises["momentum"] > 0.1  # the case the observer was added for


def test_observer_statistic_reads_only_a_horizontal_push_against_the_path():
    from falconlfd.control.impedance import observer_statistic

    J = np.array([[10.0, 0.0, 5.0], [0.0, 10.0, 5.0], [5.0, 5.0, 10.0]])  # every joint moves on the path
    path = np.array([0.03, 0.01, 0.0])  # m/s, moving right and a little up
    e = np.zeros(3)

    def read(df_newtons, xd=path, gate=0.05):
        fb = np.zeros(3)
        fh = np.asarray(df_newtons, dtype=float) / 1e-4  # counts/m
        return observer_statistic(J, xd, fh, fb, e, False, 0.0, 0.001, 0.2, 0.001, 0.002, gate, 0.5, 1e-4)

    assert read([0.0, -0.5, 0.0]) == (True, 0.0)  # a toy's weight: along gravity
    assert read([0.0, 0.5, 0.0]) == (True, 0.0)  # a toy taken off: pushes up, not against the path
    known, f = read([-0.1, -0.02, 0.0])  # against the path, mostly horizontal
    assert known and f == pytest.approx(0.1)
    assert read([-0.1, 0.3, 0.0]) == (True, 0.0)  # horizontal part, but the change points up
    assert read([-0.1, 0.0, 0.0], xd=np.array([0.0, 0.03, 0.0]))[1] == 0.0  # vertical path
    assert not read([-0.1, 0.0, 0.0], gate=0.5)[0]  # a joint's desired rate under the gate: unknown


def test_on_the_identified_model_an_early_stiff_wall_leaves_the_mujoco_estimate_within_10_percent():
    """MuJoCo's arm is not Table 1's (identified: varphi 0.315 rad, not pi/6; m 519, not 486).
    On the model identified on the plant, as with a user's installed profile, the estimate
    moves 4.2 % before contact is declared at a stiff wall early in the reach (docs/control.md,
    measured after 0d31fe2; on Table 1 9.6 %, and 32 % before it)."""
    pytest.importorskip("mujoco")
    from falconlfd.experiment import Scenario, _demonstrate
    from falconlfd.identification import identify
    from falconlfd.mujoco_plant import MujocoFalcon
    from falconlfd.obstacles import HandWall

    params = identify(MujocoFalcon(), duration=20.0, seed=0).params  # the CLI's default profile
    scenario = Scenario()
    _, _, traj = _demonstrate(scenario)
    k = int(traj.n_samples * 0.35)
    d = traj.end - traj.start
    wall = HandWall(Wall(point=tuple(traj.x[k]), normal=tuple(-d / np.linalg.norm(d)), stiffness=5000.0,
                         damping=5.0), 1.5)
    ts = TimeScale()
    ctl = ImpedanceController.for_task(traj, time_scale=ts, **{**scenario.controller_options("adaptive"),
                                                              "params": params})
    plant = MujocoFalcon(payload=PayloadSchedule.toy(40.0, 1.5, None), start=traj.start, f_ext=wall)
    t_wall = 0.5 + float(traj.t[k] - traj.t[0])  # settle, then the reference reaches the wall
    log = run_replay(plant, ctl, traj, settle=0.5, approach=0, time_scale=ts, max_duration=t_wall + 0.5)
    t0 = wall.touched_at
    assert t0 is not None
    contacts = [t for t, e in ctl.events if e == "contact"]
    assert contacts and contacts[0] - t0 < 0.2
    t = log.plant_t[:log.n]
    m = log.m_hat[:log.n]
    m_before = float(np.mean(m[(t >= t0 - 0.3) & (t < t0)]))
    through = (t >= t0) & (t < contacts[0] + 0.001)
    assert np.max(np.abs(m[through] - m_before)) / m_before < 0.10


def test_cli_replay_wall_options_that_would_do_nothing_are_refused(tmp_path, capsys, reach):
    """--wall-hold without --wall, --max-toy-grams with pd were ignored; a normal of length
    1e300 overflowed to a zero normal and switched the wall off. (The impedance mode now takes
    --max-toy-grams as the adaptive law does.)"""
    from falconlfd.cli import main
    from falconlfd.obstacles import Wall
    from falconlfd.storage import save_trajectory

    p = tmp_path / "t.h5"
    save_trajectory(reach, p)
    for argv, message in ((["--wall-hold", "3"], "add --wall"),
                          (["--controller", "pd", "--max-toy-grams", "10"], "has no estimate")):
        code = main(["replay", str(p), *argv, "--no-status", "-o", str(tmp_path / "r.h5")])
        err = capsys.readouterr().err
        assert code == 2 and message in err, err
    assert not (tmp_path / "r.h5").exists()
    assert Wall(point=(0, 0, 0.12), normal=(0, -1e300, 0)).normal == (0.0, -1.0, 0.0)
    code = main(["replay", str(p), "--controller", "impedance", "--max-toy-grams", "25", "--no-status",
                 "-o", str(tmp_path / "r.h5")])
    assert code == 0 and "payload range: no toy to 25 g" in capsys.readouterr().err


def test_cli_replay_paused_in_contact_until_the_time_limit_says_so(tmp_path, capsys, monkeypatch):
    """A wall that stays (longer than the replay's time limit, shortened here to 3 s): the
    replay stays paused in contact until that limit. The CLI said nothing of it and exited 0
    (the new-user trial); now exit 3 and a clear line."""
    import falconlfd.loop as loop
    from falconlfd.cli import main
    from falconlfd.loop import RunLog
    from falconlfd.storage import save_trajectory

    traj = minimum_jerk_trajectory(np.array([0.0, -0.02, 0.11]), np.array([0.0, 0.03, 0.12]), 1.0)
    p = save_trajectory(traj, tmp_path / "t.h5")
    replay = loop.run_replay  # the CLI imports it from falconlfd.loop when it runs
    monkeypatch.setattr(loop, "run_replay", lambda *a, **kw: replay(*a, max_duration=3.0, **kw))
    code = main(["replay", str(p), "--controller", "impedance", "--wall", "0,0.01,0.11:0,-1,0",
                 "--wall-hold", "60", "--no-status", "-o", str(tmp_path / "r.h5")])
    out, err = capsys.readouterr()
    assert code == 3, (out, err)
    assert "did not complete: paused in contact until the time limit" in err, err
    log = RunLog.load(tmp_path / "r.h5")  # the run log is kept
    assert log.meta["stop_reason"] == "time limit"


@pytest.fixture(scope="module")
def ceiling_reach():
    """The new-user trial's reach: 6.2 s from (5, -52, 108) to (0, 50, 140) mm; a ceiling at
    y = 20 mm (``--wall 0,0.02,0.13:0,-1,0``) blocks it at 3.8 s, taken away 1.5 s later."""
    return minimum_jerk_trajectory(np.array([0.005, -0.052, 0.108]), np.array([0.0, 0.05, 0.14]), 6.2)


@pytest.mark.parametrize(("payload", "grams"), [("+40g@4.5", 40.0), ("+20g@4.5", 20.0),
                                                ("+40g@1.5,-40g@5", 0.0)])
def test_a_toy_changed_while_blocked_mid_path_is_found_by_retrying(tmp_path, capsys, ceiling_reach, payload,
                                                                   grams):
    """The toy goes on (or off) while a ceiling holds the grip mid-path, the estimate frozen; the
    ceiling goes away. At rest the toy's weight and the ceiling's push are the same force along
    gravity, and the spring's offset (2.7 mm for 40 g) stayed above the 1 mm release: paused
    until the time limit (docs/control.md). Now the replay is resumed by trying: the first retry,
    with the ceiling still there, finds the grip blocked and pauses again; a later one finds it
    following, releases and the estimate learns the toy. The replay completes."""
    from falconlfd.cli import main
    from falconlfd.loop import RunLog
    from falconlfd.storage import save_trajectory

    p = save_trajectory(ceiling_reach, tmp_path / "t.h5")
    code = main(["replay", str(p), "--controller", "impedance", "--wall", "0,0.02,0.13:0,-1,0", "--payload",
                 payload, "--no-status", "-o", str(tmp_path / "r.h5")])
    out, err = capsys.readouterr()
    assert code == 0, (out, err)
    events = out.split("impedance mode: contact events")[1].splitlines()[0]
    first = events.index("retry at")
    assert events.index("still blocked at") > first  # the ceiling was still there at the first retry
    assert "release at" in events[first:]
    log = RunLog.load(tmp_path / "r.h5")
    assert log.meta["stop_reason"] == "completed"
    assert 2 <= log.meta["retries"] <= 4 and log.meta["retries_blocked"] >= 1
    np.testing.assert_allclose(log.x_d[log.n - 1], ceiling_reach.end, atol=1e-9)
    assert abs(log.payload_estimate_g[log.n - 1] - grams) < 4.0  # learnt, within 10 % of a 40 g toy
    t = log.plant_t[:log.n]
    touch = float(out.split("wall touched at ")[1].split(" s")[0])
    F = np.array([np.linalg.norm(Wall(point=(0, 0.02, 0.13), normal=(0, -1, 0)).force(t[k], log.truth_x[k],
                                                                                        log.truth_v[k]))
                  if touch <= t[k] < touch + 1.5 else 0.0 for k in range(log.n)])
    assert F.max() < 2.0  # N, retries included
    assert main(["show", str(tmp_path / "r.h5")]) == 0
    shown = capsys.readouterr().out
    assert "contact events" in shown and f"({log.meta['retries']} retries to resume" in shown, shown


def test_a_hand_that_keeps_holding_is_not_taken_for_a_toy(ceiling_reach):
    """A hand holds the grip mid-path and does not let go; a 40 g toy goes on meanwhile. The
    retries find the grip blocked every time (the hand pulls it back as the reference moves on):
    paused gently until the time limit, never released, the estimate frozen within 10 % of its
    value before the touch (it did not learn the hand), the force under 2 N throughout."""
    traj = ceiling_reach
    k = int(np.searchsorted(traj.t - traj.t[0], 3.0))
    hand = HeldPoint(point=tuple(traj.x[k]), stiffness=300.0, damping=3.0, t_on=3.0, t_off=math.inf)
    ts = TimeScale()
    ctl = ImpedanceController.for_task(traj, time_scale=ts)
    sim = FalconSimulator(payload=PayloadSchedule.toy(40.0, 4.5, None), seed=0, start=traj.start, f_ext=hand)
    log = run_replay(sim, ctl, traj, settle=0.5, approach=0, time_scale=ts, max_duration=12.0)
    assert log.meta["stop_reason"] == "time limit"
    assert "release" not in [e for _, e in ctl.events]
    assert ctl.retries >= 1 and ctl.retries_blocked == ctl.retries  # then the pull is off gravity: no more
    t = log.plant_t[:log.n]
    m = log.m_hat[:log.n]
    m_before = float(np.mean(m[(t >= 2.7) & (t < 3.0)]))
    t_contact = next(te for te, e in ctl.events if e == "contact")
    after = t >= t_contact + 0.002
    assert np.max(np.abs(m[after] - m_before)) < 0.1 * m_before
    F = np.array([np.linalg.norm(hand.force(t[i], log.truth_x[i], log.truth_v[i])) for i in range(log.n)])
    assert F.max() < 2.0


@pytest.mark.parametrize("plant_kind", ["sim", "mujoco"])
def test_an_obstacle_met_during_the_approach_pauses_the_approach(plant_kind):
    """The new-user trial: a floor across the approach (the grip starts at the middle of the
    workspace, the trajectory at (5, -52, 108) mm). The approach's reference ran on in fixed
    steps past the blocked grip: 20.8 mm behind it, 2.73 N on the floor, and a 20 mm jump at
    166 mm/s when the floor went (sim and MuJoCo alike). The approach runs on the time scale
    now, so a contact pauses it as it pauses the trajectory."""
    from falconlfd.experiment import Scenario, _demonstrate
    from falconlfd.obstacles import HandWall

    if plant_kind == "mujoco":
        pytest.importorskip("mujoco")
        from falconlfd.mujoco_plant import MujocoFalcon as Plant
    else:
        Plant = FalconSimulator
    _, _, traj = _demonstrate(Scenario())
    floor = HandWall(Wall(point=(0.0, -0.03, 0.11), normal=(0.0, 1.0, 0.0)), 1.5)
    ts = TimeScale(tau0=float(traj.t[0]))
    ctl = ImpedanceController.for_task(traj, time_scale=ts)
    log = run_replay(Plant(f_ext=floor), ctl, traj, time_scale=ts)
    assert log.meta["stop_reason"] == "completed"
    n, k0 = log.n, log.start_index
    t = log.plant_t[:n]
    assert floor.touched_at is not None and floor.touched_at < t[k0]  # met during the approach
    contacts = [tc for tc, e in ctl.events if e == "contact"]
    assert contacts and contacts[0] - floor.touched_at < 0.2
    held = (t >= floor.touched_at) & (t < floor.touched_at + floor.hold)
    F = [np.linalg.norm(floor.wall.force(t[k], log.truth_x[k], log.truth_v[k])) for k in np.flatnonzero(held)]
    assert max(F) < 2.0  # the target (was 2.73 N)
    e = np.linalg.norm(log.x_d[:n] - log.truth_x[:n], axis=1)
    assert e.max() < 8e-3  # the reference waits for the grip (was 20.8 mm)
    # no jump when the floor goes: the grip's speed (over 10 ms) stays within twice the approach's
    # planned peak, 1.875 gap / T, the task's own peak speed in the impedance mode (it reached
    # 166 mm/s; now 39-40 mm/s, the spring's catch-up after the release, against 28.7 planned)
    import ast

    gap = float(np.linalg.norm(traj.start - np.asarray(ast.literal_eval(log.meta["p0"]))))
    v_plan = 1.875 * gap / log.meta["approach"]
    speed = np.linalg.norm(log.truth_x[10:n] - log.truth_x[:n - 10], axis=1) / (10 * log.dt)
    assert speed.max() < 2.0 * v_plan, (speed.max(), v_plan)
    assert np.all(np.diff(log.t[:n]) >= -1e-12)  # tau never runs back
    np.testing.assert_allclose(log.x_d[n - 1], traj.end, atol=1e-9)


def test_cli_a_floor_across_the_approach_is_reported_as_a_paused_approach(tmp_path, capsys):
    """The trial of the approach fix: `show` gave the approach's rows, pause included (4.713 s),
    beside replay's 3.032 s, and said it was lengthened "for the speed limit"."""
    from falconlfd.cli import main
    from falconlfd.experiment import Scenario, _demonstrate
    from falconlfd.storage import save_trajectory

    _, _, traj = _demonstrate(Scenario())
    p = save_trajectory(traj, tmp_path / "traj.h5")
    log = tmp_path / "r.h5"
    code = main(["replay", str(p), "--controller", "impedance", "--wall", "0,-0.03,0.11:0,1,0", "--no-status",
                 "-o", str(log)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "approach lengthened from 2 s to 3.4" in out and "contact at" in out and "release at" in out
    assert main(["show", str(log)]) == 0
    import re

    text = re.sub(r"[│┃\s]+", " ", capsys.readouterr().out)  # the table's wrapped cells, as one line
    row = text[text.index("approach 3.4"):][:160]
    assert "from 52.3 mm away (lengthened from 2 s for a gentle speed); " in row, row
    assert re.search(r"; [4-9]\.\d{3} s with its pauses", row), row
