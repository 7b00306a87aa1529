"""The robustness study on a real dask LocalCluster: cases stored, resumed, table and plots."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("distributed")

from falconlfd.cli import main
from falconlfd.errors import InputError
from falconlfd.study import StudyGrid, cases_of, run_study

# the suite's slowest tests (a dask cluster of processes each): scheduled with the groups at
# the start of a run on workers rather than last in file order (a 20 s tail on one worker)
pytestmark = pytest.mark.xdist_group("study")

# 5 s of excitation, the least the study takes: the identified case's estimate without a toy is
# -0.4 g (the test asks under 5 g), as with 8 s
ARGS = ["--toys", "40", "--mismatch", "1.2", "--noise", "0.5", "--seeds", "1", "--plants", "sim",
        "--identify-duration", "5", "--workers", "1"]


def test_study_runs_stores_resumes_and_reports(tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["study", "robustness", "--out", str(out), *ARGS]) == 0
    text = capsys.readouterr().out
    assert "Robustness study" in text and "2/2" in text
    files = sorted((out / "cases").glob("*.json"))
    assert len(files) == 2 and len(list((out / "identified").glob("*.json"))) == 1
    table = (out / "table.md").read_text()
    assert "| sim | identified |" in table and "| sim | Table 1 |" in table
    assert "adaptive RMS <= 0.5 mm" in table and "computed torque, same model" in table
    assert (out / "robustness_noise.png").stat().st_size > 1000
    res = {json.loads(f.read_text())["case"]["identified"]: json.loads(f.read_text()) for f in files}
    # the plant is 20 % heavier than Table 1: the identified model sees no phantom toy, Table 1 does
    assert abs(res[True]["controllers"]["adaptive"]["unloaded_g"]) < 5.0
    assert res[False]["controllers"]["adaptive"]["unloaded_g"] > 10.0
    # resume: nothing is recomputed; a lost case is recomputed alone
    before = {f.name: f.stat().st_mtime_ns for f in files}
    grid = StudyGrid(toys=(40.0,), mismatch=(1.2,), noise=(0.5,), seeds=(0,), plants=("sim",),
                     identify_duration=5.0)
    seen = []
    run_study(grid, out, workers=1, plots=False, progress=lambda d, n: seen.append((d, n)))
    assert seen == [(2, 2)]
    assert {f.name: f.stat().st_mtime_ns for f in files} == before
    lost = next(c for c in cases_of(grid) if not c.identified)
    (out / "cases" / f"{lost.key}.json").unlink()
    seen.clear()
    run_study(grid, out, workers=1, plots=False, progress=lambda d, n: seen.append((d, n)))
    assert seen == [(1, 2), (2, 2)]
    assert (out / "cases" / f"{lost.key}.json").exists()


def test_study_grid_is_checked():
    with pytest.raises(InputError, match="plants"):
        StudyGrid(plants=("lego",))
    with pytest.raises(InputError, match="mismatch"):
        StudyGrid(mismatch=(3.0,))


def _children(pid: int) -> list[int]:
    """The live processes whose parent is ``pid`` (from /proc)."""
    import os

    kids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                kids.append(int(d))
    return kids


@pytest.mark.parametrize("when", ["starting", "running"])
def test_ctrl_c_at_the_terminal_stops_the_study_in_one_line(tmp_path, when):
    """A terminal's Ctrl-C goes to the whole process group, the cluster's worker processes
    too: they died mid-case with pages of CancelledError and BrokenPipe tracebacks. Pressed
    once a worker process exists ("starting") or once both run cases ("running"), and again
    every 2 s as a user would while nothing happens (one pressed in the few seconds of the
    cluster's start is not seen): one line, exit 130, no worker left behind."""
    import os
    import signal
    import subprocess
    import sys
    import time

    # Python's own Ctrl-C handler, as at a terminal (a test runner may start children ignoring it)
    cli = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
           "from falconlfd.cli import main; sys.exit(main(sys.argv[1:]))")
    argv = ["study", "robustness", "--out", str(tmp_path / "s"), "--toys", "0,40,80", "--mismatch", "1.0",
            "--noise", "0", "--seeds", "1", "--plants", "sim", "--identify-duration", "8", "--workers", "2"]
    p = subprocess.Popen([sys.executable, "-c", cli, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         start_new_session=True)
    try:
        need = 1 if when == "starting" else 3  # the workers (and the resource tracker)
        deadline = time.monotonic() + 240
        while len(_children(p.pid)) < need and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if when == "running":
            time.sleep(3.0)  # into the cases
        assert p.poll() is None, p.communicate()
        presses = 0
        while p.poll() is None and time.monotonic() < deadline:
            os.killpg(p.pid, signal.SIGINT)  # to the whole group, as the terminal does
            presses += 1
            try:
                p.wait(2.0)
            except subprocess.TimeoutExpired:
                pass
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    err = err.decode(errors="replace")
    # 130; or, after a second press that came while the interpreter was exiting (its handlers
    # are back to the default then), killed by that SIGINT once the study had said it stopped
    assert p.returncode == 130 or (p.returncode == -signal.SIGINT and presses > 1), (p.returncode, err)
    assert "interrupted (Ctrl-C)" in err and "run the same command again to resume" in err, err
    assert "Traceback" not in err and "CancelledError" not in err and "distributed." not in err, err
    for _ in range(100):  # the group empties as the cluster closes
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        raise AssertionError("processes of the study were left running")


def test_a_lost_heartbeat_at_shutdown_is_not_printed_by_the_workers():
    """A worker whose heartbeat came due as the interrupted study closed the scheduler printed
    'Failed to communicate with scheduler during heartbeat.' and a traceback on the terminal (1
    interrupted study in 10): the local workers drop that record, and only that one."""
    import logging
    import signal

    from falconlfd.study import _NoHeartbeatLossAtShutdown, _quiet_worker_logs

    log = logging.getLogger("distributed.worker")
    before = list(log.filters)
    sigint = signal.getsignal(signal.SIGINT)
    try:
        _quiet_worker_logs()
        _quiet_worker_logs()  # a restarted worker: one filter, not two
        ours = [f for f in log.filters if isinstance(f, _NoHeartbeatLossAtShutdown)]
        assert len(ours) == 1

        def rec(msg):
            return logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, msg, None, None)

        assert not log.filter(rec("Failed to communicate with scheduler during heartbeat."))
        assert log.filter(rec("Unexpected exception during heartbeat. Closing worker."))
        assert log.filter(rec("Compute Failed"))
    finally:
        log.filters[:] = before
        signal.signal(signal.SIGINT, sigint)  # _quiet_worker_logs ignores it in a worker


def test_a_sigterm_while_the_local_cluster_starts_is_held_then_raised_after_it(tmp_path, monkeypatch):
    """A SIGTERM in the few seconds of the local cluster's start raised inside distributed's
    start and left the cluster half made: the CLI said 'interrupted (SIGTERM)', then a traceback
    at exit ('AssertionError: Status.init' from close_clusters; the new-user trial, 1 in 2 at
    2.5 s). It is held over the start (SIGINT ignored there, as before, for the workers to
    inherit) and raised by the handler that was there once the cluster exists, which is then
    shut down."""
    import os
    import signal

    import distributed

    from falconlfd import study

    seen = {}

    class FakeCluster:
        def __init__(self, **kw):
            seen["sigint in start"] = signal.getsignal(signal.SIGINT)
            os.kill(os.getpid(), signal.SIGTERM)  # arrives while the cluster starts
            seen["still starting"] = True

        def close(self, timeout=None):
            seen["cluster closed"] = True

    class FakeClient:
        def __init__(self, cluster):
            pass

        def run(self, fn):
            pass

        def submit(self, *a, **kw):
            raise AssertionError("no case is submitted after the held SIGTERM")

        def close(self):
            seen["client closed"] = True

    def on_term(signum, frame):
        raise KeyboardInterrupt("signal SIGTERM")

    monkeypatch.setattr(distributed, "LocalCluster", FakeCluster)
    monkeypatch.setattr(distributed, "Client", FakeClient)
    old = signal.signal(signal.SIGTERM, on_term)
    try:
        grid = StudyGrid(toys=(40.0,), mismatch=(1.0,), noise=(0.0,), seeds=(0,), plants=("sim",),
                         identified=(False,))
        with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
            run_study(grid, tmp_path / "s", workers=1, plots=False)
        assert signal.getsignal(signal.SIGTERM) is on_term  # the handler is back
    finally:
        signal.signal(signal.SIGTERM, old)
    assert seen == {"sigint in start": signal.SIG_IGN, "still starting": True, "client closed": True,
                    "cluster closed": True}
    assert study._holding_signals(lambda: 7) == (7, None)
