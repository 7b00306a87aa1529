"""The safety layer: each trigger driven through the emulated Falcon, and the very next
command on the wire is zero torque."""

from __future__ import annotations

import numpy as np
import pytest

from falconlfd.clock import FakeClock
from falconlfd.control import make_controller
from falconlfd.device import DeviceDisconnectedError, LinkStalledError, emulated_falcon
from falconlfd.errors import InputError
from falconlfd.loop import run_replay
from falconlfd.plant import PlantError, check_plant
from falconlfd.safety import SafePlant, SafetyLimits, SafetyStop
from falconlfd.trajectory import Trajectory, minimum_jerk_trajectory
from falconlfd.units import FIRMWARE_SIGN

HOME = np.array([0.0, 0.0, 0.11])


def line(p0, p1, T=0.6, dt=0.001) -> Trajectory:
    """A minimum-jerk trajectory from p0 to p1 (no fitting involved)."""
    return minimum_jerk_trajectory(p0, p1, T, rate=1.0 / dt)


class Constant:
    """A 'controller' that commands a constant torque (to push the grip somewhere)."""

    name = "constant"

    def __init__(self, tau, fail_at=None):
        from falconlfd.control import ControllerState

        self.tau = np.asarray(tau, float)
        self.state = ControllerState()
        self.fail_at = fail_at
        self.n = 0

    def reset(self, reading):
        self.n = 0

    def step(self, reading, x_d, xd_d, xdd_d):
        self.n += 1
        if self.fail_at is not None and self.n >= self.fail_at:
            raise ZeroDivisionError("controller bug")
        self.state.tau = self.tau.copy()
        return self.tau


def assert_zero_after_stop(link, max_tail=2):
    """After the last non-zero command there are only zero commands, at least one."""
    cmds = list(link.commands)
    nz = [i for i, c in enumerate(cmds) if not c.zero]
    assert nz, "no torque was ever commanded"
    tail = cmds[nz[-1] + 1:]
    assert 1 <= len(tail) <= max_tail, f"{len(tail)} commands after the last torque"
    assert all(c.zero for c in tail)


def device(**kw):
    kw.setdefault("homed", True)
    return emulated_falcon(seed=0, **kw)


def test_conformance_wrapped():
    check_plant(SafePlant(device(), SafetyLimits()))


def test_limits_are_checked():
    with pytest.raises(InputError, match="torque"):
        SafetyLimits(torque=5000)
    with pytest.raises(InputError, match="speed"):
        SafetyLimits(speed=-1)
    with pytest.raises(InputError, match="heartbeat"):
        SafetyLimits(watchdog=None, heartbeat=True)
    assert SafetyLimits().but(speed=None).speed is None


def test_torque_clamp_and_non_finite():
    dev = device()
    safe = SafePlant(dev, SafetyLimits(torque=1000.0))
    safe.reset()
    safe.step(np.array([1e5, -1e5, 10.0]))
    assert dev.link.commands[-1].forces == (FIRMWARE_SIGN * 1000, -FIRMWARE_SIGN * 1000, FIRMWARE_SIGN * 10)
    with pytest.raises(SafetyStop, match=r"\(torque\).*non-finite") as exc:
        safe.step(np.array([np.nan, 0.0, 0.0]))
    assert exc.value.trigger == "torque"
    assert_zero_after_stop(dev.link, max_tail=1)


def test_workspace_wall():
    dev = device()
    # a wide margin puts the wall close to the start; a steady push reaches it
    limits = SafetyLimits(workspace_margin=0.035, speed=None)
    traj = line(HOME, HOME, T=2.0)
    with pytest.raises(SafetyStop, match="left the workspace") as exc:
        run_replay(dev, Constant([400.0, 400.0, 400.0]), traj, safety=limits)
    assert exc.value.trigger == "workspace"
    assert_zero_after_stop(dev.link)
    log = exc.value.run_log
    assert log.meta["stop_reason"] == "safety: workspace"
    assert 0 < log.n < traj.t.size


def test_speed_limit():
    dev = device()
    with pytest.raises(SafetyStop, match="moves at") as exc:
        run_replay(dev, Constant([600.0, 600.0, 600.0]), line(HOME, HOME, T=2.0),
                   safety=SafetyLimits(speed=0.05, workspace_margin=None))
    assert exc.value.trigger == "speed"
    assert_zero_after_stop(dev.link)


def test_emergency_stop_button():
    dev = device(buttons=lambda t: 0x4 if t >= 0.25 else 0)
    traj = line(HOME, (0.0, 0.02, 0.12), T=1.0)
    with pytest.raises(SafetyStop, match="emergency-stop") as exc:
        run_replay(dev, make_controller("adaptive"), traj, safety=SafetyLimits())
    assert exc.value.trigger == "estop"
    assert abs(exc.value.run_log.plant_t[-1] - 0.25) < 0.01
    assert_zero_after_stop(dev.link)


def test_controller_exception():
    dev = device()
    with pytest.raises(SafetyStop, match="controller raised ZeroDivisionError") as exc:
        run_replay(dev, Constant([100.0, 100.0, 100.0], fail_at=30), line(HOME, HOME), safety=SafetyLimits())
    assert exc.value.trigger == "controller"
    assert isinstance(exc.value.__cause__, ZeroDivisionError)
    assert_zero_after_stop(dev.link)


def test_watchdog_with_a_fake_clock():
    dev = device(realtime=True, clock=FakeClock())
    now = [0.0]
    safe = SafePlant(dev, SafetyLimits(watchdog=0.005), clock=lambda: now[0])
    safe.reset()
    for _ in range(5):
        now[0] += 0.001
        safe.step(np.array([200.0, 200.0, 200.0]))
    now[0] += 0.020  # a late cycle: its torque must not reach the motors
    with pytest.raises(SafetyStop, match=r"\(watchdog\).*20\.0 ms"):
        safe.step(np.array([200.0, 200.0, 200.0]))
    assert_zero_after_stop(dev.link, max_tail=1)


def test_watchdog_in_a_real_time_loop():
    # a stall of 30 ms after cycle 40 (on a fake clock: exact on any machine, loaded or not)
    clock = FakeClock()
    dev = device(realtime=True, clock=clock)

    def stall(log, k):
        if k == 40:
            clock.advance(0.03)

    with pytest.raises(SafetyStop, match=r"\(watchdog\).*30\.0 ms") as exc:
        run_replay(dev, Constant([150.0, 150.0, 150.0]), line(HOME, HOME, T=0.3),
                   safety=SafetyLimits(watchdog=0.01), on_cycle=stall, clock=clock)
    assert exc.value.trigger == "watchdog"
    log = exc.value.run_log
    # the log keeps the cycle that tripped: row 41, 30 ms after row 40, in slot 70
    assert log.n == 42 and log.meta["failed_cycle"] == 41
    assert log.period[41] == pytest.approx(0.030, abs=1e-12)
    assert log.slot[41] == 70 and np.isnan(log.tau[41]).all()
    assert log.period_stats()["skipped"] == 29
    assert_zero_after_stop(dev.link)


def test_the_timing_budget_is_one_and_checked():
    # a reply timeout that, with its retries, outlasts the watchdog: no re-send could save a
    # cycle (it used to be 10 ms against 5 ms)
    with pytest.raises(InputError, match=r"timing budget.*3 attempts of 2\.0 ms.*6\.0 ms.*5\.0 ms watchdog"):
        SafePlant(emulated_falcon(seed=0, realtime=True, reply_timeout=0.002), SafetyLimits())
    b = SafePlant(emulated_falcon(seed=0, realtime=True), SafetyLimits()).budget
    assert b == {"reply_timeout": 0.0015, "retries": 2.0, "exchange_max": pytest.approx(0.0045),
                 "watchdog": 0.005, "heartbeat": 0.01, "margin": pytest.approx(0.0005)}
    assert SafePlant(emulated_falcon(seed=0), SafetyLimits()).budget is None  # virtual time: no watchdog


def test_one_lost_packet_does_not_end_a_real_time_replay():
    # a dropped reply and a corrupted one in a real-time replay under the default limits: each
    # costs one re-send (1.5 ms on the wire's clock), the watchdog holds, the run completes
    clock = FakeClock()
    dev = device(realtime=True, clock=clock, link_options={"reply_latency": 0.0002})

    def faults(log, k):
        if k == 100:
            dev.link.inject("drop")
        if k == 200:
            dev.link.inject("corrupt", mode="nibble")

    log = run_replay(dev, make_controller("adaptive"), line(HOME, (0.0, 0.01, 0.115), T=0.4),
                     safety=SafetyLimits(), on_cycle=faults, clock=clock)
    assert log.meta["stop_reason"] == "completed"
    assert log.retries[101] == 1 and log.retries[201] == 1 and log.retries.sum() == 2
    assert log.meta["link_missed"] == 2
    # the re-sent cycle took one reply timeout more: 1.5 + 0.2 ms of wire time; the next one
    # waited up to a reply timeout for the dropped reply (it might have been late), then
    # counted it lost; the corrupted reply did arrive (broken), so it is re-sent at once
    assert log.period[102] == pytest.approx(0.0017, abs=1e-9)
    assert log.period[103] == pytest.approx(0.0015, abs=1e-9) and log.lost[102] == 1
    assert log.period[202] == pytest.approx(0.0010, abs=1e-9)  # re-sent at once: 0.4 ms of wire time
    st = log.period_stats()
    assert st["retries"] == 2 and st["lost"] == 1 and st["period_max"] < 0.005


def test_heartbeat_stops_a_loop_that_hangs():
    clock = FakeClock()
    dev = device(realtime=True, clock=clock)
    safe = SafePlant(dev, SafetyLimits(watchdog=0.005, heartbeat=True), clock=clock)
    safe.reset()
    for _ in range(5):
        clock.advance(0.001)
        safe.step(np.array([200.0, 200.0, 200.0]))
    clock.advance(0.009)  # no step for 9 ms: under the heartbeat's 10 ms
    assert not _latched_within(safe, 0.2)
    clock.advance(0.002)  # the loop "hangs": no step for 11 ms
    assert _latched_within(safe, 30.0)  # the thread looks every 2.5 ms; 30 s of slack for a loaded machine
    assert safe.latched.trigger == "watchdog"
    assert_zero_after_stop(dev.link, max_tail=1)
    with pytest.raises(SafetyStop, match="latched"):
        safe.step(np.zeros(3))
    safe.close()


def _latched_within(safe, seconds):
    """Whether the heartbeat thread latched a stop within ``seconds`` of real time."""
    import time

    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        if safe.latched is not None:
            return True
        time.sleep(0.001)
    return safe.latched is not None


def test_keyboard_interrupt_writes_zero():
    dev = device()

    def interrupt(log, k):
        if k == 50:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_replay(dev, Constant([120.0, 120.0, 120.0]), line(HOME, HOME), safety=SafetyLimits(),
                   on_cycle=interrupt)
    assert_zero_after_stop(dev.link, max_tail=1)


def test_stall_and_unplug_latch():
    dev = device()
    safe = SafePlant(dev)
    safe.reset()
    safe.step(np.array([100.0, 100.0, 100.0]))
    dev.link.inject("stall")
    with pytest.raises(LinkStalledError):
        safe.step(np.array([100.0, 100.0, 100.0]))
    assert safe.latched.trigger == "plant"
    assert dev.link.commands[-1].zero
    dev2 = device()
    safe2 = SafePlant(dev2)
    safe2.reset()
    dev2.link.inject("unplug")
    with pytest.raises(DeviceDisconnectedError):
        safe2.step(np.array([100.0, 100.0, 100.0]))
    assert safe2.latched.trigger == "plant"
    with pytest.raises(PlantError):
        safe2.step(np.zeros(3))


def test_latch_needs_an_explicit_rearm():
    dev = device()
    safe = SafePlant(dev)
    safe.reset()
    with pytest.raises(SafetyStop):
        safe.step(np.array([np.inf, 0.0, 0.0]))
    n = len(dev.link.commands)
    with pytest.raises(SafetyStop, match="latched"):
        safe.step(np.array([100.0, 0.0, 0.0]))
    assert all(c.zero for c in list(dev.link.commands)[n:])  # a latched stop only ever writes zero
    with pytest.raises(SafetyStop, match="rearm"):
        safe.reset()
    safe.rearm()
    safe.reset()
    safe.step(np.array([100.0, 0.0, 0.0]))
    assert not dev.link.commands[-1].zero


def test_sigterm_takes_the_zero_torque_exit():
    import os
    import signal

    dev = device()
    before = signal.getsignal(signal.SIGTERM)

    def kill(log, k):
        if k == 30:
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
        run_replay(dev, Constant([120.0, 120.0, 120.0]), line(HOME, HOME), safety=SafetyLimits(),
                   on_cycle=kill)
    assert_zero_after_stop(dev.link, max_tail=1)
    assert signal.getsignal(signal.SIGTERM) is before  # restored after the run


# ---- regression tests: each pins a defect of the safety layer ---------------------------
class Flaky:
    """A plant around a device whose ``step`` sends the torque, then fails (as a plant can
    fail after the command went out: a simulator leaving its reach, a driver bug)."""

    def __init__(self, dev, error):
        self.dev, self.error = dev, error
        self.dt, self.realtime, self.name = dev.dt, dev.realtime, "flaky"
        self.fail = False

    def reset(self):
        return self.dev.reset()

    def step(self, tau, leds=0):
        r = self.dev.step(tau, leds)
        if self.fail:
            raise self.error
        return r

    def write_zero(self, leds=0):
        self.dev.write_zero(leds)

    def close(self):
        self.dev.close()


@pytest.mark.parametrize("error", [PlantError("simulated effector left the reach"),
                                   ZeroDivisionError("bug in the plant")])
def test_any_plant_failure_latches_and_writes_zero(error):
    # a PlantError used to latch without writing zero; any other exception did not even latch
    dev = device()
    flaky = Flaky(dev, error)
    safe = SafePlant(flaky)
    safe.reset()
    safe.step(np.array([300.0, 300.0, 300.0]))
    flaky.fail = True
    with pytest.raises(type(error)):
        safe.step(np.array([300.0, 300.0, 300.0]))
    assert safe.latched is not None and safe.latched.trigger == "plant"
    assert dev.link.commands[-1].zero
    flaky.fail = False
    with pytest.raises(SafetyStop, match="latched"):
        safe.step(np.array([300.0, 300.0, 300.0]))
    assert dev.link.commands[-1].zero


def test_heartbeat_stop_is_not_overwritten_by_a_step_in_flight():
    # the heartbeat may latch between step()'s look at the latch and its write: the torque
    # of that step used to go out after the heartbeat's zero (and stay, the loop being hung)
    dev = device(realtime=True)
    now = [0.0]
    safe = SafePlant(dev, SafetyLimits(watchdog=0.005), clock=lambda: now[0])
    safe.reset()
    now[0] += 0.001
    safe.step(np.array([200.0, 200.0, 200.0]))
    safe._running = True

    def clock_with_heartbeat_firing():
        # what the heartbeat thread does when it finds the loop late, at the worst moment
        safe._latch(SafetyStop("watchdog", "no cycle for 12.0 ms (heartbeat)"))
        safe._write_zero_quietly()
        return now[0] + 0.001

    safe._clock = clock_with_heartbeat_firing
    n = len(dev.link.commands)
    with pytest.raises(SafetyStop, match=r"\(watchdog\)"):
        safe.step(np.array([200.0, 200.0, 200.0]))
    assert all(c.zero for c in list(dev.link.commands)[n:])


def test_heartbeat_check_decides_under_the_lock():
    # the heartbeat finds the loop late, but a step holds the lock and refreshes the time
    # before the heartbeat gets it: the heartbeat must decide again, not trip on stale data
    dev = device(realtime=True)
    now = [0.0]
    safe = SafePlant(dev, SafetyLimits(watchdog=0.005), clock=lambda: now[0])
    safe.reset()
    safe.step(np.zeros(3))
    lock = safe._lock

    class StepInBetween:
        """The lock, with a cycle arriving while the heartbeat waits for it."""

        def __enter__(self):
            if safe._last < now[0]:
                safe._last = now[0]
            return lock.__enter__()

        def __exit__(self, *exc):
            return lock.__exit__(*exc)

    safe._lock = StepInBetween()
    now[0] += 0.02
    safe._heartbeat_check(0.005)
    assert safe.latched is None
    safe._lock = lock
    now[0] += 0.02  # now really no cycle for 20 ms
    safe._heartbeat_check(0.005)
    assert safe.latched is not None and safe.latched.trigger == "watchdog"
    assert dev.link.commands[-1].zero


def test_a_new_wrapper_does_not_clear_a_latched_stop():
    # run_replay(..., safety=SafetyLimits()) wraps the plant anew on every run: a stop used
    # to vanish with the old wrapper, and the next run drove the motors again
    dev = device()
    safe = SafePlant(dev)
    safe.reset()
    with pytest.raises(SafetyStop):
        safe.step(np.array([np.nan, 0.0, 0.0]))
    n = len(dev.link.commands)
    with pytest.raises(SafetyStop, match=r"\(torque\).*rearm"):
        run_replay(dev, Constant([300.0, 300.0, 300.0]), line(HOME, HOME, T=0.1), safety=SafetyLimits())
    again = SafePlant(dev)
    assert again.latched is not None and again.latched.trigger == "torque"
    with pytest.raises(SafetyStop, match="latched"):
        again.step(np.array([300.0, 300.0, 300.0]))
    assert all(c.zero for c in list(dev.link.commands)[n:])
    again.rearm()  # the explicit reset, on any wrapper of the plant, clears it for all
    assert SafePlant(dev).latched is None
    run_replay(dev, Constant([30.0, 30.0, 30.0]), line(HOME, HOME, T=0.05), safety=SafetyLimits())
    assert not all(c.zero for c in list(dev.link.commands)[n:])


@pytest.mark.parametrize("tau", [np.array([500.0]), 500.0, np.full((3, 1), 500.0), [1.0, 2.0, 3.0, 4.0],
                                 ["a", "b", "c"], [10**400, 0, 0]])
def test_torque_must_be_three_numbers(tau):
    # a scalar or a (1,) array used to be broadcast to all three motors; an int beyond a
    # float's range raised OverflowError through the safety layer (no latch, the previous
    # torque left on the motors)
    dev = device()
    safe = SafePlant(dev)
    safe.reset()
    safe.step(np.array([100.0, 100.0, 100.0]))
    with pytest.raises(SafetyStop, match=r"\(torque\).*not three numbers"):
        safe.step(tau)
    assert dev.link.commands[-1].zero


def test_a_delayed_heartbeat_does_not_read_as_a_late_loop():
    # the heartbeat read the time of the last cycle, then the clock: when the thread was held
    # in between (the GIL while the loop spins, a loaded machine) the cycles that ran
    # meanwhile looked missing and it stopped a healthy run
    clock = FakeClock()
    dev = device(realtime=True, clock=clock)
    safe = SafePlant(dev, SafetyLimits(watchdog=0.005), clock=clock)
    safe.reset()
    safe.step(np.zeros(3))
    safe._running = True

    def clock_while_the_loop_ran():
        clock.advance(0.02)  # the heartbeat was held for 20 ms ...
        safe._last = clock.now()  # ... while the loop kept stepping
        return clock.now()

    safe._clock = clock_while_the_loop_ran
    safe._heartbeat_check(0.005)
    assert safe.latched is None


class _Stalling:
    """A plant whose loop stalls: at the given cycles the device runs ``periods`` periods on
    the held torque before its reading comes back (as a real Falcon does while the host is
    late), and the reading's time stamp says so."""

    def __init__(self, plant, at, periods):
        self.plant, self.at, self.periods, self.n = plant, set(at), periods, 0

    def __getattr__(self, name):
        return getattr(self.plant, name)

    def reset(self, **kw):
        self.n = 0
        return self.plant.reset(**kw)

    def step(self, tau, leds=0):
        self.n += 1
        for _ in range(self.periods - 1 if self.n in self.at else 0):
            self.plant.step(tau, leds)
        return self.plant.step(tau, leds)


def test_speed_is_read_over_the_readings_time_so_a_late_cycle_is_no_false_stop():
    """A late cycle's reading shows the grip moved for the whole gap: over the nominal period
    that read as several times the speed (a 20 ms stall on this 0.1 m/s reach as 0.19 m/s
    against a 0.15 m/s limit: a false stop on a loaded machine). A real fast motion still trips."""
    from falconlfd.sim import FalconSimulator

    traj = line(HOME, (0.0, 0.0, 0.11 + 0.055), T=1.0)
    peak = float(np.max(np.linalg.norm(traj.xd, axis=1)))
    assert 0.09 < peak < 0.11
    mid = int(np.argmax(np.linalg.norm(traj.xd, axis=1)))
    limits = SafetyLimits(speed=1.5 * peak, workspace_margin=None)
    stalls = [mid - 40, mid, mid + 40]
    plant = _Stalling(FalconSimulator(seed=0, start=HOME), stalls, 20)
    log = run_replay(plant, make_controller("adaptive"), traj, safety=limits, approach=0)
    assert log.meta["stop_reason"] in ("completed", "end"), log.meta
    gaps = np.diff(log.plant_t[:log.n])
    assert np.sum(gaps > 0.015) == 3  # the stalls happened, the grip kept moving through them
    # the same trajectory twice as fast trips the same limit
    with pytest.raises(SafetyStop, match="moves at") as exc:
        run_replay(FalconSimulator(seed=0, start=HOME), make_controller("adaptive"),
                   line(HOME, (0.0, 0.0, 0.11 + 0.055), T=0.5), safety=limits, approach=0)
    assert exc.value.trigger == "speed"
