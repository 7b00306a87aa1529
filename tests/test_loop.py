"""The loop: replay (approach, trajectory time axis, log, exits), record (buttons, keyboard,
duration, interruption), the run log file, and a short real-time run."""

from __future__ import annotations

import gc
import threading

import h5py
import numpy as np
import pytest

from falconlfd import kinematics as kin
from falconlfd.clock import FakeClock
from falconlfd.control import make_controller
from falconlfd.device import emulated_falcon, scripted_session
from falconlfd.errors import InputError
from falconlfd.loop import (
    PHASE_APPROACH,
    PHASE_RECORDING,
    PHASE_SETTLE,
    PHASE_TRAJECTORY,
    NotHomedError,
    RunLog,
    minimum_jerk,
    run_record,
    run_replay,
)
from falconlfd.sim import FalconSimulator
from falconlfd.trajectory import Trajectory, minimum_jerk_trajectory

HOME = np.array([0.0, 0.0, 0.11])
A = np.array([0.005, -0.03, 0.11])
B = np.array([0.0, 0.02, 0.13])


def line(p0, p1, T=0.6, dt=0.001, t0=0.0) -> Trajectory:
    return minimum_jerk_trajectory(p0, p1, T, rate=1.0 / dt, t0=t0)


class ListRecorder:
    """Stands in for storage.DemonstrationRecorder: keeps every sample, counts closes."""

    def __init__(self):
        self.samples = []
        self.closed = 0

    def append(self, t, ticks, buttons):
        self.samples.append((t, tuple(ticks), buttons))

    def close(self):
        self.closed += 1
        return ("demo", len(self.samples))


def test_minimum_jerk():
    out = (np.empty(3), np.empty(3), np.empty(3))
    minimum_jerk(A, B, 2.0, 0.0, out)
    assert np.allclose(out[0], A) and np.allclose(out[1], 0)
    minimum_jerk(A, B, 2.0, 1.0, out)
    assert np.allclose(out[0], (A + B) / 2)
    assert np.allclose(out[1], 1.875 * (B - A) / 2.0)  # peak speed of minimum jerk
    assert np.allclose(out[2], 0, atol=1e-12)
    minimum_jerk(A, B, 2.0, 3.0, out)
    assert np.allclose(out[0], B) and np.allclose(out[2], 0)


def test_replay_log_and_time_axis():
    traj = line(A, B, T=0.8, t0=0.25)
    sim = FalconSimulator(seed=0)
    seen = []
    log = run_replay(sim, make_controller("adaptive"), traj, approach=0.5, settle=0.2,
                     on_cycle=lambda lg, k: seen.append(k))
    n_app, n_traj, n_set = 500, traj.t.size, 200
    assert log.n == n_app + n_traj + n_set == len(seen) and seen == list(range(log.n))
    assert log.start_index == n_app
    for name in ("x", "v", "e", "s", "tau", "x_d", "xd_d", "xdd_d", "ticks", "truth_x"):
        assert getattr(log, name).shape == (log.n, 3), name
    for name in ("t", "gamma_hat", "m_hat", "wall", "period", "overrun", "truth_payload"):
        assert getattr(log, name).shape == (log.n,), name
    assert (log.phase[:n_app] == PHASE_APPROACH).all()
    assert (log.phase[n_app:n_app + n_traj] == PHASE_TRAJECTORY).all()
    assert (log.phase[-n_set:] == PHASE_SETTLE).all()
    # the trajectory rows carry the trajectory's own time
    assert np.allclose(log.t[n_app:n_app + n_traj], traj.t)
    assert np.allclose(log.x_d[n_app:n_app + n_traj], traj.x)
    assert np.all(np.diff(log.t) > 0) and log.t[0] == pytest.approx(traj.t[0] - 0.5)
    # the approach runs from where the grip was to the trajectory's start, smoothly
    assert np.allclose(log.x_d[0], HOME, atol=1e-4)
    step = np.linalg.norm(np.diff(log.x_d[: n_app + 1], axis=0), axis=1)
    assert step.max() <= 1.01 * 1.875 * np.linalg.norm(traj.start - HOME) / 0.5 * 0.001  # minimum jerk
    assert np.allclose(log.x_d[n_app - 1], traj.start, atol=1e-6)
    # it tracks: measured against the trajectory at the same t
    err = np.linalg.norm(log.truth_x[n_app:n_app + n_traj] - traj.x, axis=1)
    assert err.max() < 3e-3
    assert np.all(np.isfinite(log.gamma_hat))
    assert log.meta["stop_reason"] == "completed"
    st = log.period_stats()
    assert st["cycles"] == log.n and np.isfinite(st["period_p99"])
    # virtual time has no schedule: no deadline figures rather than a vacuous 0
    assert np.isnan(st["missed"]) and np.isnan(log.late).all()
    np.testing.assert_array_equal(log.slot, np.arange(log.n))


def test_replay_without_approach_starts_on_the_trajectory():
    traj = line(HOME, B, T=0.3)
    log = run_replay(FalconSimulator(seed=0), make_controller("pd"), traj)
    assert log.start_index == 0 and log.n == traj.t.size
    assert np.allclose(log.t, traj.t)


def test_replay_over_emulated_usb_ends_at_zero_torque():
    dev = emulated_falcon(seed=0, homed=True)
    log = run_replay(dev, make_controller("computed_torque"), line(A, B, T=0.4), approach=0.3)
    assert dev.link.commands[-1].zero
    assert not dev.link.commands[-2].zero
    assert log.has_truth and np.isfinite(log.truth_x).all()


def test_stop_event():
    stop = threading.Event()

    def cb(log, k):
        if k == 99:
            stop.set()

    log = run_replay(FalconSimulator(seed=0), make_controller("pd"), line(HOME, B), on_cycle=cb, stop=stop)
    assert log.n == 100 and log.meta["stop_reason"] == "stop"
    with pytest.raises(InputError, match="stop"):
        run_replay(FalconSimulator(seed=0), make_controller("pd"), line(HOME, B), stop=3)


def test_controller_error_propagates_after_zero_torque():
    dev = emulated_falcon(seed=0, homed=True)
    ctrl = make_controller("adaptive")
    real_step = ctrl.step
    calls = [0]

    def step(*args):
        calls[0] += 1
        if calls[0] == 20:
            raise RuntimeError("boom")
        return real_step(*args)

    ctrl.step = step
    with pytest.raises(RuntimeError, match="boom") as exc:
        run_replay(dev, ctrl, line(HOME, B))
    assert dev.link.commands[-1].zero
    log = exc.value.run_log
    assert log.n == 20 and log.meta["failed_cycle"] == 19  # the failing cycle's row is kept
    assert np.all(np.isfinite(log.ticks[19])) and np.isnan(log.tau[19]).all()
    assert exc.value.run_log.meta["stop_reason"] == "error: RuntimeError"


def test_unhomed_plant_is_refused():
    dev = emulated_falcon(seed=0, homing="skip")
    with pytest.raises(NotHomedError, match="not homed"):
        run_replay(dev, make_controller("pd"), line(HOME, B))


def test_input_checks():
    with pytest.raises(InputError, match="approach"):
        run_replay(FalconSimulator(), make_controller("pd"), line(HOME, B), approach=-1.0)
    with pytest.raises(InputError, match="settle"):
        run_replay(FalconSimulator(), make_controller("pd"), line(HOME, B), settle=float("nan"))
    with pytest.raises(InputError, match="duration"):
        run_record(FalconSimulator(), ListRecorder(), duration=0.0)


def test_log_file_round_trip(tmp_path):
    log = run_replay(FalconSimulator(seed=1), make_controller("adaptive"), line(A, B, T=0.3), approach=0.2)
    path = tmp_path / "run.h5"
    log.save(path)
    back = RunLog.load(path)
    assert back.n == log.n and back.start_index == log.start_index and back.dt == log.dt
    for name in log.columns:
        np.testing.assert_array_equal(getattr(back, name), getattr(log, name), err_msg=name)
    assert back.meta["controller"] == "adaptive"
    with h5py.File(path) as f:
        assert f["x"].attrs["unit"] == "m" and f["tau"].attrs["unit"] == "count"
        assert f["wall"].attrs["unit"] == "s"
    bad = tmp_path / "other.h5"
    with h5py.File(bad, "w") as f:
        f["t"] = np.zeros(3)
    with pytest.raises(InputError, match="not a falconlfd run log"):
        RunLog.load(bad)


def test_short_real_time_run_holds_its_schedule():
    # on the machine's clock, whatever its load: no cycle starts before its deadline, the
    # schedule's slots account for every cycle, and the figures agree with the log's rows
    dev = emulated_falcon(seed=0, homed=True, realtime=True)
    was = gc.isenabled()
    log = run_replay(dev, make_controller("adaptive"), line(HOME, B, T=0.15))
    assert gc.isenabled() == was
    assert log.realtime and log.meta["gc_disabled"]
    n = log.n
    assert n == 151 and log.meta["stop_reason"] == "completed"
    assert np.all(np.diff(log.wall) > 0)
    assert np.all(log.late >= 0)  # never early
    assert np.all(log.wall >= log.slot * log.dt - 1e-9)  # cycle in slot j starts at t0 + j dt or later
    np.testing.assert_allclose(log.wall - log.late, log.slot * log.dt, atol=1e-9)
    assert np.all(np.diff(log.slot) >= 1)
    st = log.period_stats()
    skipped = int(log.slot[-1]) + 1 - n
    assert st["skipped"] == skipped and st["slots"] == n + skipped
    assert st["missed"] == np.count_nonzero(log.late > 0.5 * log.dt) + skipped
    np.testing.assert_allclose(st["period_max"], np.max(np.diff(log.wall)), rtol=1e-12)
    assert dev.link.commands[-1].zero


def test_real_time_run_on_a_fake_clock_is_exact():
    clock = FakeClock()
    dev = emulated_falcon(seed=0, homed=True, realtime=True, clock=clock)
    log = run_replay(dev, make_controller("adaptive"), line(HOME, B, T=0.15), clock=clock)
    assert log.n == 151
    np.testing.assert_allclose(log.period[1:], 0.001, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(log.late, 0.0)
    st = log.period_stats()
    assert st["missed"] == 0 and st["skipped"] == 0 and st["error_max"] < 1e-12
    # the plant's clock is the loop's: its reading times are the schedule's
    np.testing.assert_allclose(np.diff(log.plant_t), 0.001, atol=1e-12)


def test_missed_deadlines_are_counted_from_the_schedule():
    # a cycle late by 0.7 periods misses its deadline; a stall of 7.5 periods makes the
    # pacer re-anchor, skipping the slots passed: each of them is a missed deadline too
    clock = FakeClock()
    dev = emulated_falcon(seed=0, homed=True, realtime=True, clock=clock)

    def stalls(log, k):
        if k == 20:
            clock.advance(0.0017)  # cycle 21 starts 0.7 ms late (no re-anchor: within 3 periods)
        if k == 60:
            clock.advance(0.0085)  # cycle 61 starts 7.5 periods after its deadline's slot

    log = run_replay(dev, make_controller("adaptive"), line(HOME, B, T=0.15), on_cycle=stalls, clock=clock)
    st = log.period_stats()
    assert log.late[21] == pytest.approx(0.0007, abs=1e-12)
    # cycle 61 was due at slot 61 (t = 61 ms) and started at 69.5 ms: it takes slot 68
    assert log.slot[61] == 68 and log.late[61] == pytest.approx(0.0005, abs=1e-12)
    assert st["skipped"] == 7
    assert st["missed"] == 1 + 7  # cycle 21, and the seven skipped slots (cycle 61 is 0.5 dt late: on time)
    assert log.n == 151 and st["slots"] == 158
    assert st["missed_per_10k"] == pytest.approx(1e4 * 8 / 158)


# ---- record ------------------------------------------------------------------------------
def session_device(**kw):
    # homing takes 0.3 s of simulated time: the helper presses the start button after it
    hand, buttons, t_stop = scripted_session(duration=0.6, press_at=0.5, lead=0.2, tail=0.2, seed=0)
    dev = emulated_falcon(seed=0, hand=hand, buttons=buttons, link_options={"p0": hand(0.0)}, **kw)
    return dev, hand, t_stop


def test_record_by_button_follows_the_hand():
    dev, hand, t_stop = session_device()
    rec = ListRecorder()
    out = run_record(dev, rec)
    assert out.stop_reason == "button" and rec.closed == 1
    assert out.samples == len(rec.samples) == int(np.count_nonzero(out.log.phase == PHASE_RECORDING))
    t = np.array([s[0] for s in rec.samples])
    assert t[0] == 0.0 and np.allclose(np.diff(t), 0.001)
    # from the start press (0.5 s) to the stop press (t_stop), in simulated time
    assert abs(out.samples * 0.001 - (t_stop - 0.5)) < 0.02
    ticks = np.array([s[1] for s in rec.samples])
    p_end = kin.forward_kinematics(kin.ticks_to_angles(ticks[-1]))
    assert np.linalg.norm(p_end - hand(t_stop)) < 5e-4
    assert dev.link.commands[-1].zero


def test_record_with_gravity_compensation_for_a_duration():
    dev, _, _ = session_device()
    rec = ListRecorder()
    out = run_record(dev, rec, controller="gravity", duration=0.3, start_button=None, stop_button=None)
    assert out.stop_reason == "duration" and out.samples == 300 == len(rec.samples)
    assert np.all(np.isfinite(out.log.tau[: out.log.n]))
    assert out.log.meta["controller"] == "gravity"


def test_record_keyboard_start_and_stop():
    dev, _, _ = session_device()
    start, stop = threading.Event(), threading.Event()
    start.set()

    def cb(log, k):
        if k == 150:
            stop.set()

    out = run_record(dev, ListRecorder(), start=start, stop=stop, on_cycle=cb)
    assert out.stop_reason == "stop" and out.samples == 151  # rows 0..150


def test_interrupted_recording_keeps_its_samples():
    dev, _, _ = session_device()
    rec = ListRecorder()

    def cb(log, k):
        if len(rec.samples) == 100:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_record(dev, rec, on_cycle=cb)
    assert rec.closed == 1 and len(rec.samples) == 100
    assert dev.link.commands[-1].zero


def test_record_wait_timeout_and_limit():
    dev = emulated_falcon(seed=0, homed=True)
    out = run_record(dev, ListRecorder(), wait_timeout=0.1)
    assert out.stop_reason == "wait_timeout" and out.samples == 0
    out = run_record(dev, ListRecorder(), start_button=None, limit=0.2)
    assert out.stop_reason == "limit" and out.samples == 200


def test_record_fit_replay_through_the_api(tmp_path):
    from falconlfd.fitting import fit_trajectory
    from falconlfd.storage import DemonstrationRecorder, load_demonstration

    dev, hand, _ = session_device()
    out = run_record(dev, DemonstrationRecorder(tmp_path / "demo.h5", {"device": dev.name}))
    demo = load_demonstration(tmp_path / "demo.h5")
    assert demo.n_samples == out.samples
    traj = fit_trajectory(demo, rest_to_rest=True)
    dev2 = emulated_falcon(seed=1)
    log = run_replay(dev2, make_controller("adaptive"), traj, approach=0.5)
    rows = log.phase == PHASE_TRAJECTORY
    # the replay follows the hand's path (through quantisation, fit and control)
    x_hand = np.array([hand(t) for t in np.linspace(0.7, 1.3, 5)])
    dist = np.min(np.linalg.norm(log.truth_x[rows][:, None, :] - x_hand[None], axis=2), axis=0)
    assert dist.max() < 2e-3
    assert dev2.link.commands[-1].zero


def test_interrupted_recording_keeps_its_file(tmp_path):
    from falconlfd.storage import DemonstrationRecorder, load_demonstration

    dev, _, _ = session_device()
    rec = DemonstrationRecorder(tmp_path / "demo.h5")

    def cb(log, k):
        if rec.n_samples == 250:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_record(dev, rec, on_cycle=cb)
    assert load_demonstration(tmp_path / "demo.h5").n_samples == 250


# ---- regressions from the safety review ----------------------------------------------------
def test_real_time_replay_without_approach_refuses_a_far_start():
    # the grip rests at HOME; jumping 2 cm to the start is refused, and zero torque goes out
    dev = emulated_falcon(seed=0, homed=True, realtime=True)
    with pytest.raises(InputError, match=r"mm from the trajectory's start.*approach"):
        run_replay(dev, make_controller("adaptive"), line(B, HOME, T=0.15), approach=0)
    assert dev.link.commands[-1].zero


def test_virtual_time_replay_without_approach_refuses_a_far_start():
    with pytest.raises(InputError, match=r"mm from the trajectory's start"):
        run_replay(FalconSimulator(), make_controller("pd"), line(B, HOME, T=0.15), approach=0)


def test_default_replay_approaches_a_far_start_at_a_bounded_speed():
    # issue 8: the Python API's default never jumps, in virtual time too
    from falconlfd.loop.modes import APPROACH_SPEED, MIN_APPROACH

    log = run_replay(FalconSimulator(), make_controller("computed_torque"), line(B, HOME, T=0.15))
    gap = np.linalg.norm(B - HOME)
    want = max(MIN_APPROACH, 1.875 * gap / APPROACH_SPEED)
    assert log.start_index * log.dt == pytest.approx(want, abs=2e-3)
    speed = np.linalg.norm(log.xd_d[: log.start_index], axis=1)
    assert speed.max() <= APPROACH_SPEED * 1.001
    assert np.linalg.norm(log.truth_x[log.start_index] - B) < 3e-3
    # a start on the grip: no approach
    log = run_replay(FalconSimulator(start=B), make_controller("pd"), line(B, HOME, T=0.15))
    assert log.start_index == 0


def test_too_short_approach_is_lengthened():
    log = run_replay(FalconSimulator(), make_controller("pd"), line(B, HOME, T=0.15), approach=0.05)
    assert log.meta["approach_lengthened_from"] == 0.05
    assert np.linalg.norm(log.xd_d[: log.start_index], axis=1).max() <= 0.15 * 1.001


def test_loop_stops_the_heartbeat_of_the_safety_wrapper_it_made():
    from falconlfd.safety import SafetyLimits

    # on a fake clock: a loaded machine cannot make the 5 ms watchdog trip mid-run
    clock = FakeClock()
    dev = emulated_falcon(seed=0, homed=True, realtime=True, clock=clock)
    seen = []
    log = run_replay(dev, make_controller("adaptive"), line(HOME, B, T=0.1),
                     safety=SafetyLimits(heartbeat=True), clock=clock,
                     on_cycle=lambda lg, k: seen.append(
                         [t.name for t in threading.enumerate() if t.name == "falconlfd-heartbeat"]))
    assert log.meta["stop_reason"] == "completed"
    assert seen[5] == ["falconlfd-heartbeat"]  # it ran during the replay
    assert not [t for t in threading.enumerate() if t.name == "falconlfd-heartbeat"]


def test_write_zero_never_raises_even_on_system_exit():
    from falconlfd.loop._run import _write_zero

    class Exiting:
        def write_zero(self):
            raise SystemExit(3)

    err = _write_zero(Exiting())
    assert isinstance(err, SystemExit)


# ---- the recorder's writer thread (real time) ---------------------------------------------
class ThreadRecorder(ListRecorder):
    """Also notes the thread each sample is handed over from."""

    def __init__(self):
        super().__init__()
        self.threads = set()

    def append(self, t, ticks, buttons):
        self.threads.add(threading.current_thread().name)
        super().append(t, ticks, buttons)


def test_real_time_recording_writes_from_its_own_thread():
    clock = FakeClock()
    dev, hand, t_stop = session_device(realtime=True, clock=clock)
    rec = ThreadRecorder()
    out = run_record(dev, rec, clock=clock)
    assert out.stop_reason == "button" and rec.closed == 1
    assert rec.threads == {"falconlfd-recorder"}  # never the loop's thread
    assert out.log.meta["recorder_thread"] is True
    assert out.samples == len(rec.samples)
    t = np.array([s[0] for s in rec.samples])
    np.testing.assert_allclose(np.diff(t), 0.001, atol=1e-9)  # every sample, in order
    assert not [th for th in threading.enumerate() if th.name == "falconlfd-recorder"]


def test_real_time_recording_keeps_its_journal_when_interrupted(tmp_path):
    from falconlfd.storage import DemonstrationRecorder, load_demonstration

    clock = FakeClock()
    dev, _, _ = session_device(realtime=True, clock=clock)
    rec = DemonstrationRecorder(tmp_path / "demo.h5")
    recorded = [0]

    def cb(log, k):
        recorded[0] += log.phase[k] == PHASE_RECORDING
        if recorded[0] == 250:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_record(dev, rec, on_cycle=cb, clock=clock)
    assert load_demonstration(tmp_path / "demo.h5").n_samples == 250
    assert dev.link.commands[-1].zero


def test_the_writer_buffer_is_bounded_and_errors_reach_the_loop():
    from falconlfd.loop._writer import RecorderBehindError, _RecorderWriter

    gate = threading.Event()

    class Stuck(ListRecorder):
        def append(self, t, ticks, buttons):
            gate.wait(10.0)  # a disk that stalled
            super().append(t, ticks, buttons)

    w = _RecorderWriter(Stuck(), capacity=4, period=0.001)
    for i in range(4):
        w.append(i * 1e-3, (1, 2, 3), 0)
    with pytest.raises(RecorderBehindError, match="4 samples behind"):
        w.append(0.004, (1, 2, 3), 0)  # never blocks the loop, never drops a sample silently
    gate.set()
    assert w.close() == ("demo", 4) and [s[0] for s in w.recorder.samples] == [0.0, 0.001, 0.002, 0.003]

    class Full(ListRecorder):
        def append(self, t, ticks, buttons):
            raise OSError(28, "No space left on device")

    w = _RecorderWriter(Full(), capacity=64, period=0.001)
    w.append(0.0, (1, 2, 3), 0)
    for _ in range(10000):  # wait (in real time) for the writer to meet the error
        if w.error is not None:
            break
        threading.Event().wait(0.001)
    with pytest.raises(OSError, match="No space left"):
        w.append(0.001, (1, 2, 3), 0)
    with pytest.raises(OSError):
        w.close()
    assert w.recorder.closed == 1


class _OvershootClock(FakeClock):
    """A fake clock whose sleeps return ``overshoot_ns`` late (a spin, ``spin_ns`` past the
    rest, returns on time); counts the time spent spinning."""

    def __init__(self, overshoot_ns: int) -> None:
        super().__init__()
        self.overshoot_ns = overshoot_ns
        self.spun_ns = 0

    def sleep_until_ns(self, t_ns: int, spin_ns: int = 0) -> int:
        start = self.t_ns
        rest = t_ns - start - spin_ns
        if rest > 0:  # a sleep: it wakes late
            self.t_ns = start + rest + self.overshoot_ns
        if self.t_ns < t_ns:  # the spin: on time
            self.spun_ns += t_ns - self.t_ns
            self.t_ns = int(t_ns)
        return self.t_ns


def test_the_pacer_spins_only_as_long_as_its_sleeps_overshoot():
    """The busy-wait lead follows the sleep's overshoot (1.5 x its recent worst + 80 us), within
    [80 us, spin]: every deadline is still met exactly while a sleep overshoots by less than
    the lead; a longer overshoot lengthens the lead at once; spin 0 stays a pure sleep."""
    from falconlfd.loop._realtime import MIN_SPIN, SPIN, _Pacer

    clock = _OvershootClock(overshoot_ns=30_000)
    pacer = _Pacer(0.001, True, clock=clock)
    assert pacer.lead_ns == int(SPIN * 1e9)  # starts at the longest lead
    pacer.start()
    for k in range(5000):
        if k == 3000:
            clock.spun_ns = 0  # the steady state: the last 2 s
        now = pacer.wait()
        assert now == pacer.deadline  # on time: the spin covered the overshoot
    assert pacer.lead_ns == pytest.approx(1.5 * 30_000 + MIN_SPIN * 1e9, abs=2_000)
    fixed = 2000 * (SPIN * 1e9 - 30_000)  # what the fixed lead spun in the same 2 s
    assert clock.spun_ns < 0.3 * fixed
    clock.overshoot_ns = 250_000  # a loaded machine: the sleeps come back later
    late = [pacer.wait() - pacer.deadline for _ in range(20)]
    assert late[0] > 0  # the first long overshoot is late by what the lead did not cover ...
    assert all(x == 0 for x in late[1:])  # ... then the lead has grown to cover it
    assert pacer.lead_ns == int(SPIN * 1e9)  # capped at spin

    sleeper = _Pacer(0.001, True, spin=0.0, clock=_OvershootClock(overshoot_ns=30_000))
    sleeper.start()
    assert all(sleeper.wait() - sleeper.deadline == 30_000 for _ in range(100))  # never spins
    assert sleeper.lead_ns == 0 and sleeper.clock.spun_ns == 0
