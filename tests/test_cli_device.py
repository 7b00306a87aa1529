"""The device commands end to end: record over the emulated USB Falcon, fit, replay over
the emulated Falcon and the simulator; the fault path; `devices` with and without Falcons."""

from __future__ import annotations

import numpy as np
import pytest

import falconlfd.device as device_pkg
from falconlfd.cli import main
from falconlfd.device import BackendError, FalconInfo
from falconlfd.loop import PHASE_TRAJECTORY, RunLog
from falconlfd.storage import load_demonstration, load_trajectory


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_devices_none_found(capsys, monkeypatch):
    monkeypatch.setattr(device_pkg, "find_falcons", lambda: [])
    code, out, _ = run(capsys, "devices")
    assert code == 1
    assert "No Falcon found" in out and "udev rule" in out and "plugged in" in out


def test_devices_backend_missing(capsys, monkeypatch):
    def no_backend():
        raise BackendError("no libusb-1.0 library could be loaded")

    monkeypatch.setattr(device_pkg, "find_falcons", no_backend)
    code, out, _ = run(capsys, "devices")
    assert code == 1 and "libusb" in out


def test_devices_lists(capsys, monkeypatch):
    found = [FalconInfo("A100", 1, 4, "FALCON HAPTIC"),
             FalconInfo(None, 1, 5, None, "permission denied; udev")]
    monkeypatch.setattr(device_pkg, "find_falcons", lambda: found)
    code, out, _ = run(capsys, "devices")
    assert code == 0
    assert "Falcon A100 (bus 001 address 004, FALCON HAPTIC)" in out
    assert "cannot be opened: permission denied" in out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """record over the emulated USB Falcon, then fit (module scope: done once)."""
    d = tmp_path_factory.mktemp("cli")
    assert main(["record", "--device", "emulated", "-o", str(d / "demo.h5"), "--reach-duration", "2.0",
                 "--log", str(d / "record.run.h5")]) == 0
    assert main(["fit", str(d / "demo.h5"), "-o", str(d / "traj.h5")]) == 0
    return d


def test_record_writes_the_demonstration(recorded):
    demo = load_demonstration(recorded / "demo.h5")
    # press at 1.0 s, reach from 1.5 s for 2 s, press again 0.5 s after: 3.0 s of samples
    assert abs(demo.duration - 3.0) < 0.01
    assert np.allclose(np.diff(demo.t), 0.001)
    log = RunLog.load(recorded / "record.run.h5")
    assert log.meta["mode"] == "record" and log.meta["stop_reason"] == "button"


def test_replay_with_a_toy_there_from_the_start(recorded, capsys):
    """'--payload 40g,-40g@1': the toy is in the holder from the start (the approach carries it and
    the estimate learns it there), then taken off (the new-user trial could not say it: '-40g@1'
    alone is refused, and '+40g@0' puts it on only as the trajectory starts)."""
    out = recorded / "run_initial.h5"
    code, text, err = run(capsys, "replay", str(recorded / "traj.h5"), "--payload", "40g,-40g@1", "-o",
                          str(out))
    assert code == 0, text + err
    log = RunLog.load(out)
    from falconlfd.units import GRAMS_PER_MASS_UNIT

    grams = log.truth_payload * GRAMS_PER_MASS_UNIT
    s = log.start_index
    assert grams[0] == pytest.approx(40.0) and grams[s] == pytest.approx(40.0) and grams[log.n - 1] == 0.0
    assert 30.0 < log.payload_estimate_g[s] < 50.0  # learnt over the approach
    assert abs(log.payload_estimate_g[log.n - 1]) < 5.0
    assert log.meta["payload"] == "40 g from the start, -40 g at 1 s"
    code, _, err = run(capsys, "replay", str(recorded / "traj.h5"), "--payload", "-40g@1", "-o",
                       str(recorded / "x.h5"))
    assert code == 2 and "'40g,-40g@4.5'" in err, err


def test_replay_emulated_with_payload_and_figures(recorded, capsys):
    out = recorded / "run.h5"
    code, text, _ = run(capsys, "replay", str(recorded / "traj.h5"), "--device", "emulated", "--controller",
                        "adaptive", "--payload", "+40g@0.5", "-o", str(out), "--plot")
    assert code == 0, text
    assert "tracking error" in text and "figures:" in text
    log = RunLog.load(out)
    traj = load_trajectory(recorded / "traj.h5")
    rows = log.phase == PHASE_TRAJECTORY
    assert np.allclose(log.t[rows], traj.t)
    assert np.linalg.norm(log.truth_x[rows] - traj.x, axis=1).max() < 5e-3
    # the toy arrives 0.5 s after the trajectory starts, in trajectory time
    t_arrive = log.t[np.flatnonzero(log.truth_payload > 0)[0]]
    assert abs(t_arrive - (traj.t[0] + 0.5)) < 0.003
    assert log.gamma_hat[-1] > log.gamma_hat[log.start_index]  # the estimate rose with the toy
    figs = recorded / "run_figures"
    assert {p.name for p in figs.iterdir()} >= {"positions_velocities.png", "payload_estimate.png"}


def test_replay_sim_pd(recorded, capsys):
    code, text, _ = run(capsys, "replay", str(recorded / "traj.h5"), "--device", "sim", "--controller", "pd",
                        "-o", str(recorded / "pd.h5"), "--approach", "0.5")
    assert code == 0 and "tracking error" in text
    assert RunLog.load(recorded / "pd.h5").meta["controller"] == "pd"


def test_replay_mujoco_adaptive_with_payload(recorded, capsys):
    pytest.importorskip("mujoco")
    out = recorded / "mj.h5"
    code, text, _ = run(capsys, "replay", str(recorded / "traj.h5"), "--device", "mujoco", "--payload",
                        "+40g@0.5", "-o", str(out), "--approach", "0.5")
    assert code == 0, text
    log = RunLog.load(out)
    assert log.meta["plant"].startswith("MuJoCo Falcon")
    rows = log.phase == PHASE_TRAJECTORY
    traj = load_trajectory(recorded / "traj.h5")
    assert np.linalg.norm(log.truth_x[rows] - traj.x, axis=1).max() < 5e-3
    assert log.gamma_hat[-1] > log.gamma_hat[log.start_index]


def test_replay_fault_ends_in_a_clear_message(recorded, capsys):
    out = recorded / "stall.h5"
    code, text, err = run(capsys, "replay", str(recorded / "traj.h5"), "--device", "emulated",
                          "--fault", "stall@0.3", "-o", str(out))
    assert code == 3
    assert "link stalled" in err and "zero torque was sent" in err
    log = RunLog.load(out)  # the partial log is written
    # the fault time counts from the trajectory's start, like --payload (issue 8)
    assert log.meta["stop_reason"] == "error: LinkStalledError" and abs(log.n - log.start_index - 300) < 10


@pytest.mark.parametrize("args, message", [
    (["--device", "sim", "--fault", "stall@1"], "--fault needs --device emulated"),
    (["--device", "emulated", "--fault", "melt@1"], "unknown fault 'melt'"),
    (["--device", "emulated", "--fault", "stall"], "NAME@SECONDS"),
    (["--device", "usb", "--payload", "+40g@1"], "simulated toy"),
])
def test_replay_usage_errors(recorded, capsys, args, message):
    code, _, err = run(capsys, "replay", str(recorded / "traj.h5"), *args, "-o", str(recorded / "x.h5"))
    assert code == 2 and message in err


def test_record_for_a_duration_without_button(tmp_path, capsys):
    code, text, _ = run(capsys, "record", "--device", "emulated", "-o", str(tmp_path / "d.h5"),
                        "--button", "0", "--duration", "0.4", "--gravity")
    assert code == 0 and "stopped by duration" in text
    assert load_demonstration(tmp_path / "d.h5").n_samples == 400


def test_record_with_a_hand_from_a_file(recorded, capsys):
    traj = load_trajectory(recorded / "traj.h5")
    out = recorded / "again.h5"
    code, text, _ = run(capsys, "record", "--device", "emulated", "-o", str(out), "--hand",
                        str(recorded / "traj.h5"))
    assert code == 0, text
    demo = load_demonstration(out)
    assert abs(demo.duration - (traj.duration + 1.0)) < 0.01  # 0.5 s lead and 0.5 s tail


def test_usb_without_a_falcon_is_a_clear_error(recorded, capsys, monkeypatch):
    import falconlfd.device.ftdi as F

    monkeypatch.setattr(F, "load_backend", lambda: object())
    monkeypatch.setattr(F, "_usb_devices", lambda backend: [])
    code, _, err = run(capsys, "replay", str(recorded / "traj.h5"), "--device", "usb", "--yes",
                       "-o", str(recorded / "u.h5"))
    assert code == 2 and "no Falcon (USB 0403:cb48) is visible" in err
    assert not (recorded / "u.h5").exists()


def test_missing_firmware_is_a_usage_error(recorded, capsys, tmp_path):
    code, _, err = run(capsys, "replay", str(recorded / "traj.h5"), "--device", "emulated",
                       "--firmware", str(tmp_path / "nope.bin"), "-o", str(recorded / "f.h5"))
    assert code == 2 and "does not exist" in err


def test_record_with_a_hand_from_a_demonstration(recorded, capsys):
    src = load_demonstration(recorded / "demo.h5")
    out = recorded / "copy.h5"
    code, text, _ = run(capsys, "record", "--device", "emulated", "-o", str(out), "--hand",
                        str(recorded / "demo.h5"))
    assert code == 0, text
    copy = load_demonstration(out)
    assert abs(copy.duration - (src.duration + 1.0)) < 0.01
    # the copy passes through the same places (within an encoder tick or two)
    far = np.max(np.min(np.linalg.norm(copy.x[:, None, :] - src.x[None, ::50, :], axis=2), axis=0))
    assert far < 2e-4


def test_status_line(capsys):
    from falconlfd.cli._device import StatusLine
    from falconlfd.control import make_controller
    from falconlfd.loop import run_replay
    from falconlfd.sim import FalconSimulator

    traj_x = np.array([[0.0, 0.0, 0.11]] * 400)
    from falconlfd import kinematics as kin
    from falconlfd.trajectory import Trajectory

    q = kin.inverse_kinematics(traj_x)
    z = np.zeros_like(traj_x)
    traj = Trajectory(t=np.arange(400) * 0.001, x=traj_x, xd=z, xdd=z, q=q, qd=z, qdd=z)
    line = StatusLine(enabled=True)
    run_replay(FalconSimulator(seed=0), make_controller("adaptive"), traj, on_cycle=line)
    line.done()
    err = capsys.readouterr().err
    assert err.count("\r") == 3  # every 100 cycles
    assert "Hz" in err and "overruns 0" in err and "gamma_hat" in err and "x (" in err


# ---- regression tests: each pins a defect of the device commands ------------------------
def _capture_devices(monkeypatch, prepare=None):
    """Let the commands open their devices as usual, but keep them (and prepare them)."""
    import falconlfd.cli._device as D

    opened = []
    real = D._open_device

    def open_device(kind, **kw):
        plant, sim, link = real(kind, **kw)
        if prepare is not None:
            prepare(plant)
        opened.append(plant)
        return plant, sim, link

    monkeypatch.setattr(D, "_open_device", open_device)
    return opened


def test_record_stopped_by_a_device_failure_exits_3_and_keeps_the_log(tmp_path, capsys, monkeypatch):
    # a failure mid-recording used to end as "error:" with exit 2 (a user mistake) and lose --log
    _capture_devices(monkeypatch, lambda dev: dev.link.schedule(2.5, "stall"))
    out, log_path = tmp_path / "d.h5", tmp_path / "d.run.h5"
    code, text, err = run(capsys, "record", "--device", "emulated", "-o", str(out), "--reach-duration", "2.0",
                          "--log", str(log_path))
    assert code == 3, err
    assert "stopped:" in err and "link stalled" in err and "error:" not in err
    assert RunLog.load(log_path).meta["stop_reason"] == "error: LinkStalledError"
    demo = load_demonstration(out)  # the samples until the stop
    assert 0.5 < demo.duration < 1.5


def test_device_is_closed_even_if_the_terminal_fails(recorded, capsys, monkeypatch):
    # the cleanup ended the status line first: an error there (a closed pipe) skipped
    # plant.close(), the last zero-torque packet and the release of the device
    from falconlfd.cli._device import StatusLine

    def broken(self):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(StatusLine, "done", broken)
    opened = _capture_devices(monkeypatch)
    code, _, _ = run(capsys, "replay", str(recorded / "traj.h5"), "--device", "emulated", "--approach", "0.1",
                     "--settle", "0", "-o", str(recorded / "pipe.h5"))
    assert code == 1  # click's exit on a broken pipe
    assert opened and opened[0].link.closed


def test_replay_output_directory_is_checked_before_the_device_moves(recorded, capsys, monkeypatch):
    # a run log in a missing directory used to fail only after the whole replay had run
    import falconlfd.cli._device as D

    def must_not_open(*args, **kw):
        raise AssertionError("the device was opened")

    monkeypatch.setattr(D, "_open_device", must_not_open)
    code, _, err = run(capsys, "replay", str(recorded / "traj.h5"), "--device", "emulated",
                       "-o", str(recorded / "missing" / "run.h5"))
    assert code == 2 and "does not exist" in err


def test_usb_replay_stops_its_heartbeat_thread(tmp_path, capsys, monkeypatch):
    # the loop made a SafePlant per run and nobody closed it: its heartbeat thread polled on
    # forever (one more per run in a long-lived process)
    import dataclasses
    import threading

    import falconlfd.safety as safety
    from falconlfd.device import emulated_falcon
    from falconlfd.storage import save_trajectory
    from falconlfd.trajectory import minimum_jerk_trajectory

    @dataclasses.dataclass(frozen=True)
    class Limits(safety.SafetyLimits):  # the replay's own limits with a 60 s watchdog (heartbeat 120 s)
        watchdog: float | None = 60.0

    # on a loaded machine the 5 ms watchdog could stop the run (exit 3, then accepted), so the
    # test took one exit path or the other by the machine's load; now the run completes (exit 0)
    monkeypatch.setattr(safety, "SafetyLimits", Limits)
    monkeypatch.setattr(device_pkg, "open_falcon",
                        lambda serial, **kw: emulated_falcon(realtime=True, homed=True, seed=0))
    save_trajectory(minimum_jerk_trajectory((0.0, 0.0, 0.11), (0.0, 0.0, 0.11), 0.05, rate=1000.0),
                    tmp_path / "t.h5")
    before = set(threading.enumerate())
    code, _, err = run(capsys, "replay", str(tmp_path / "t.h5"), "--device", "usb", "--yes",
                       "--approach", "0", "--settle", "0", "-o", str(tmp_path / "run.h5"))
    assert code == 0, err
    new = set(threading.enumerate()) - before
    left = [t for t in new if t.name == "falconlfd-heartbeat" and t.is_alive()]
    assert not left
