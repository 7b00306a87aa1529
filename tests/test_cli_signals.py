"""Ctrl-C, SIGTERM and SIGHUP during `record` and `replay`, in real and virtual time, sent to a
real `falconlfd` process: the partial run log and the demonstration so far stay readable by
the CLI, the message says what was kept, the exit code follows the shell (130, 143, 129).

The signal is sent once the process's status line shows the run under way; whenever it
lands, the assertions hold (nothing here depends on the machine's speed). The real-time
replay runs with the safety layer's watchdog raised from 5 ms to 60 s in the child: on a
loaded machine a 5 ms gap between two cycles is common, and the watchdog stopped the run
(exit 3) before the signal or between the status line and the signal. The watchdog has
its own tests on a fake clock (tests/test_safety.py); the signal path is what is tested here."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading

import pytest

from falconlfd.cli import main
from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.fitting import fit_trajectory
from falconlfd.loop import RunLog
from falconlfd.storage import journal_path_for, load_demonstration, save_trajectory

# The child starts as at a terminal, with Python's own Ctrl-C handler: a child inherits an
# ignored SIGINT (a suite started in the background by a shell without job control, as CI
# runners and `cmd &` in a script do, ignores SIGINT and SIGQUIT), and a Ctrl-C test then
# saw its child run to the end (exit 0).
_CLI = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "from falconlfd.cli import main; sys.exit(main(sys.argv[1:]))")
# the same with the safety layer's default watchdog at 60 s (the replay command keeps the default)
_CLI_SLOW_WATCHDOG = (
    "import dataclasses, signal, sys\n"
    "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
    "import falconlfd.safety as s\n"
    "@dataclasses.dataclass(frozen=True)\n"
    "class Limits(s.SafetyLimits):\n"
    "    watchdog: float | None = 60.0\n"
    "s.SafetyLimits = Limits\n"
    "from falconlfd.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)


def _run_and_signal(argv, sig, updates: int, timeout: float = 120.0, code: str = _CLI):
    """Start the CLI, wait for ``updates`` status-line updates, send ``sig``; (code, stdout, stderr)."""
    p = subprocess.Popen([sys.executable, "-c", code, *map(str, argv), "--status"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    err = bytearray()
    seen = threading.Event()

    def read():
        while True:
            b = p.stderr.read1(4096)
            if not b:
                break
            err.extend(b)
            if not seen.is_set() and err.count(b"\r") >= updates:
                # signalled from here, the moment the line shows: a poll's delay would let a fast
                # machine's virtual-time run reach its end before the signal
                p.send_signal(sig)
                seen.set()

    t = threading.Thread(target=read, daemon=True)
    t.start()
    try:
        waited = 0.0
        while not seen.wait(0.2):
            waited += 0.2
            if p.poll() is not None or waited > timeout:
                break
        if not seen.is_set():
            p.wait(timeout)
            text = bytes(err).decode(errors="replace")
            raise AssertionError(f"no status line (exit {p.returncode}): {text}")
        out = p.stdout.read()
        p.wait(timeout)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    t.join(5)
    return p.returncode, out.decode(), bytes(err).decode()


@pytest.fixture(scope="module")
def long_traj(tmp_path_factory):
    """A slow 40 s trajectory, so a virtual-time replay is still running when the signal comes."""
    d = tmp_path_factory.mktemp("sig")
    reach = MinimumJerkReach((0.005, -0.03, 0.11), (0.0, 0.02, 0.13), 40.0, t_start=0.3, seed=1)
    demo, _ = scripted_demonstration(reach, idle_before=0.3, idle_after=0.3, seed=2)
    save_trajectory(fit_trajectory(demo, rest_to_rest=True), d / "long.h5", source=demo)
    return d / "long.h5"


@pytest.fixture(scope="module")
def short_traj(tmp_path_factory):
    """A 1 s reach, for a replay that runs to its end (its exit path is what is tested)."""
    from falconlfd.trajectory import minimum_jerk_trajectory

    d = tmp_path_factory.mktemp("sig_short")
    reach = minimum_jerk_trajectory((0.005, -0.03, 0.11), (0.0, 0.02, 0.13), 1.0)
    return save_trajectory(reach, d / "short.h5")


@pytest.mark.parametrize("sig, code, name, realtime", [
    (signal.SIGTERM, 143, "SIGTERM", False),
    (signal.SIGINT, 130, "Ctrl-C", True),
])
def test_record_interrupted_keeps_the_demonstration_and_the_run_log(tmp_path, capsys, sig, code, name,
                                                                    realtime):
    demo, log = tmp_path / "d.h5", tmp_path / "l.h5"
    argv = ["record", "--device", "emulated", "-o", demo, "--log", log, "--reach-duration", "60"]
    # 2000 cycles: 1000 past the start press at 1 s (the status line comes every 100 cycles)
    got, out, err = _run_and_signal(argv + (["--realtime"] if realtime else []), sig, updates=20)
    assert got == code, err
    assert f"interrupted ({name}): the " in err and f"samples so far in {demo}" in err
    assert "the run log so far" in err and str(log) in err
    assert "Traceback" not in err
    d = load_demonstration(demo)
    assert d.n_samples > 100 and not journal_path_for(demo).exists()
    assert RunLog.load(log).meta["stop_reason"] == "interrupted"
    assert main(["show", str(demo)]) == 0 and main(["show", str(log)]) == 0
    capsys.readouterr()


@pytest.mark.parametrize("sig, code, name, device", [
    (signal.SIGHUP, 129, "SIGHUP", ["--device", "emulated", "--realtime"]),
    # virtual time runs as fast as the machine: 60 s of settle (the cap) after the 40 s keep it
    # running for 100 000 cycles, signalled after 1000
    (signal.SIGTERM, 143, "SIGTERM", ["--device", "sim", "--settle", "60"]),
])
def test_replay_interrupted_keeps_the_run_log(long_traj, tmp_path, capsys, sig, code, name, device):
    out_log = tmp_path / "r.h5"
    realtime = "--realtime" in device
    got, out, err = _run_and_signal(["replay", long_traj, "-o", out_log, *device], sig, updates=10,
                                    code=_CLI_SLOW_WATCHDOG if realtime else _CLI)
    assert got == code, err
    assert f"interrupted ({name}): the run log so far (" in err and str(out_log) in err
    assert "Traceback" not in err
    log = RunLog.load(out_log)
    assert log.n > 500 and log.meta["stop_reason"] == "interrupted" and log.realtime == realtime
    assert main(["show", str(out_log)]) == 0
    capsys.readouterr()


@pytest.mark.parametrize("sig, code, name", [(signal.SIGTERM, 143, "SIGTERM"),
                                             (signal.SIGHUP, 129, "SIGHUP")])
def test_a_signal_during_any_command_exits_with_its_code(tmp_path, capsys, monkeypatch, sig, code, name):
    import os

    import falconlfd.storage as st

    def killed(*a, **k):
        os.kill(os.getpid(), sig)  # the entry point's handler turns it into KeyboardInterrupt here
        raise AssertionError("the signal did not interrupt")

    monkeypatch.setattr(st, "load_demonstration", killed)
    assert main(["fit", str(tmp_path / "d.h5"), "-o", str(tmp_path / "t.h5")]) == code
    err = capsys.readouterr().err
    assert f"interrupted ({name}); files are written whole or not at all" in err
    assert not list(tmp_path.iterdir())


def _signal_in_the_exit_path(monkeypatch, sig):
    """Send ``sig`` to this process from inside the run's exit path (the log's trim), once: a
    second Ctrl-C, or the copy ``timeout`` sends to the process group, lands there."""
    import os

    from falconlfd.loop import runlog

    original = runlog.RunLog._trim
    sent = []

    def trim(self):
        if not sent:
            sent.append(sig)
            os.kill(os.getpid(), sig)
        return original(self)

    monkeypatch.setattr(runlog.RunLog, "_trim", trim)
    return sent


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_in_the_exit_path_of_record_keeps_the_demonstration_and_the_run_log(tmp_path, capsys,
                                                                                     monkeypatch, sig, code):
    """It cut the exit path short: the demonstration stayed a journal (to recover by hand) and
    the run log was lost."""
    demo, log = tmp_path / "d.h5", tmp_path / "l.h5"
    sent = _signal_in_the_exit_path(monkeypatch, sig)
    got = main(["record", "--device", "emulated", "-o", str(demo), "--log", str(log), "--button", "0",
                "--duration", "1", "--no-status"])
    err = capsys.readouterr().err
    assert sent and got == code, err
    assert f"samples so far in {demo}" in err and "the run log so far" in err
    assert load_demonstration(demo).n_samples > 100 and not journal_path_for(demo).exists()
    assert RunLog.load(log).meta["stop_reason"] == "interrupted"


def test_a_signal_in_the_exit_path_of_replay_keeps_the_run_log(short_traj, tmp_path, capsys, monkeypatch):
    # the whole replay runs before its exit path: a short one (the 40 s one took 9 s here)
    out_log = tmp_path / "r.h5"
    sent = _signal_in_the_exit_path(monkeypatch, signal.SIGINT)
    got = main(["replay", str(short_traj), "--device", "sim", "-o", str(out_log), "--no-status"])
    err = capsys.readouterr().err
    assert sent and got == 130, err
    assert "the run log so far (" in err
    assert RunLog.load(out_log).meta["stop_reason"] == "interrupted"


def test_a_second_signal_while_replay_saves_the_interrupted_run_log_is_held_off(short_traj, tmp_path, capsys,
                                                                               monkeypatch):
    """A second Ctrl-C, or the copy ``timeout`` sends to the process group, while the CLI wrote
    the interrupted run's log cut the write short: the run log was lost."""
    import os

    from falconlfd.loop import runlog

    sent = _signal_in_the_exit_path(monkeypatch, signal.SIGINT)  # the first: the run is interrupted
    save = runlog.RunLog.save

    def save_with_a_signal(self, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)  # the second, as the log is written
        return save(self, *args, **kwargs)

    monkeypatch.setattr(runlog.RunLog, "save", save_with_a_signal)
    out_log = tmp_path / "r.h5"
    got = main(["replay", str(short_traj), "--device", "sim", "-o", str(out_log), "--no-status"])
    err = capsys.readouterr().err
    assert sent and got == 130, err
    assert "the run log so far (" in err
    assert RunLog.load(out_log).meta["stop_reason"] == "interrupted"


def test_replay_without_an_approach_far_from_the_start_names_the_option(long_traj, tmp_path, capsys):
    """The hint said "approach=2.0 s", the API's spelling, not the option a user types."""
    assert main(["replay", str(long_traj), "--device", "sim", "--approach", "0", "--no-status",
                 "-o", str(tmp_path / "r.h5")]) == 2
    err = capsys.readouterr().err
    assert "--approach 2" in err and "Traceback" not in err


def test_a_ctrl_c_while_the_command_starts_is_one_line(tmp_path):
    """A Ctrl-C in the first half second (the CLI's imports) gave a page of import traceback.
    The entry point is imported, then SIGINT is raised before falconlfd.cli is: one line, 130."""
    code = ("import signal, sys\n"
            "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "import falconlfd._entry as e\n"
            "import builtins\n"
            "real = builtins.__import__\n"
            "def imp(name, *a, **k):\n"
            "    if name in ('cli', 'falconlfd.cli'):  # the entry point's 'from .cli import main'\n"
            "        signal.raise_signal(signal.SIGINT)\n"
            "    return real(name, *a, **k)\n"
            "builtins.__import__ = imp\n"
            "sys.exit(e.main())\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 130, p.stderr
    assert "Traceback" not in p.stderr and "interrupted (Ctrl-C) while starting" in p.stderr, p.stderr
