"""The robustness study on a real dask LocalCluster: cases stored, resumed, table and plots."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("distributed")

from falconlfd.cli import main
from falconlfd.errors import InputError
from falconlfd.study import StudyGrid, cases_of, run_study

ARGS = ["--toys", "40", "--mismatch", "1.2", "--noise", "0.5", "--seeds", "1", "--plants", "sim",
        "--identify-duration", "8", "--workers", "1"]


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
                     identify_duration=8.0)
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


def test_ctrl_c_at_the_terminal_stops_the_study_in_one_line(tmp_path):
    """A terminal's Ctrl-C goes to the whole process group, the cluster's worker processes
    too: they died mid-case with pages of CancelledError and BrokenPipe tracebacks. Now
    the workers ignore it and the study shuts its cluster down: one line, exit 130, no
    worker left behind. The signal is sent once both workers run (and again every 2 s, as a
    user would press again, since one that lands while the cluster starts is not seen)."""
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
        deadline = time.monotonic() + 240
        while len(_children(p.pid)) < 2 and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert p.poll() is None, p.communicate()
        while p.poll() is None and time.monotonic() < deadline:
            os.killpg(p.pid, signal.SIGINT)  # the whole group, as the terminal does
            try:
                p.wait(2.0)
            except subprocess.TimeoutExpired:
                pass
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    err = err.decode(errors="replace")
    assert p.returncode == 130, err
    assert "interrupted (Ctrl-C)" in err and "run the same command again to resume" in err, err
    assert "Traceback" not in err and "CancelledError" not in err and "distributed." not in err, err
    for _ in range(100):  # the nannies end their workers as the cluster closes
        if not _children(p.pid):
            break
        time.sleep(0.1)
    assert _children(p.pid) == []
