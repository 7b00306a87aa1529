"""What a new user tried on a fresh clone (the trial of 2026-12-21): each test is a defect found
then, through the CLI (``falconlfd.cli.main(argv)`` returns the exit code)."""

from __future__ import annotations

import json
import pathlib
import signal
import subprocess
import sys

import numpy as np
import pytest

from falconlfd.cli import main
from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.fitting import fit_trajectory
from falconlfd.loop import RunLog
from falconlfd.storage import save_demonstration, save_trajectory


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, " ".join(err.replace("│", " ").split())


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> pathlib.Path:
    """A demonstration, its trajectory and a replay's run log with a 40 g toy (sim, virtual time)."""
    d = tmp_path_factory.mktemp("trial")
    reach = MinimumJerkReach((0.005, -0.03, 0.11), (0.0, 0.02, 0.13), 0.6, t_start=0.3, seed=3)
    demo, _ = scripted_demonstration(reach, idle_before=0.3, idle_after=0.3, seed=4)
    save_demonstration(demo, d / "demo.h5")
    save_trajectory(fit_trajectory(demo, rest_to_rest=True), d / "traj.h5", source=demo)
    assert main(["tasks", str(d / "lib"), "add", "reach", str(d / "traj.h5"), "--segment", "a:0-0.6"]) == 0
    assert main(["replay", str(d / "traj.h5"), "-o", str(d / "run.h5"), "--payload", "+40g@0.1",
                 "--settle", "2"]) == 0
    return d


def test_show_of_a_run_log_gives_the_payload_estimate_in_grams(files, capsys):
    code, out, err = run(capsys, "show", files / "run.h5")
    assert code == 0, err
    row = " ".join(next(ln for ln in out.splitlines() if "payload estimate" in ln).replace("│", " ").split())
    log = RunLog.load(files / "run.h5")
    end = log.payload_estimate_g[log.n - 1]
    assert np.isfinite(end) and end > 20.0  # the 40 g toy was learnt
    assert f"-> {end:+.1f} g" in row, row


@pytest.mark.parametrize("argv", [
    ["fit", "{run}", "-o", "{tmp}/t.h5"],
    ["replay", "{run}", "-o", "{tmp}/r.h5"],
    ["rescale", "{run}", "--speed", "0.5", "-o", "{tmp}/s.h5"],
    ["tasks", "{tmp}/lib", "add", "reach", "{run}"],
])
def test_a_run_log_where_a_trajectory_is_expected_is_named_as_a_run_log(files, tmp_path, capsys, argv):
    argv = [a.format(run=files / "run.h5", tmp=tmp_path) for a in argv]
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert "run.h5: is a run log" in err and "not a trajectory or demonstration" in err, err
    assert not any(tmp_path.iterdir())  # nothing written, no library made


@pytest.mark.parametrize("argv", [
    ["add", "reach", "{png}"],
    ["add", "reach", "{tmp}/no-such.h5"],
    ["add", "reach", "{traj}", "--segment", "a:0-99"],
    ["add", "reach", "{traj}", "--demonstration", "{png}"],
    ["import", "{png}"],
    ["import", "{tmp}/no-such.tasks.zip"],
])
def test_tasks_make_no_library_for_a_bad_file(files, tmp_path, capsys, argv):
    (tmp_path / "pic.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    argv = [a.format(png=tmp_path / "pic.png", traj=files / "traj.h5", tmp=tmp_path) for a in argv]
    for lib in (tmp_path / "kids" / "ana", tmp_path / "empty"):  # a new folder, and an empty one
        (tmp_path / "empty").mkdir(exist_ok=True)
        code, out, err = run(capsys, "tasks", lib, *argv)
        assert code == 2 and err.startswith("error: "), err
        assert not (tmp_path / "kids").exists() and not any((tmp_path / "empty").iterdir())


def test_play_refuses_an_empty_script_file(files, tmp_path, capsys):
    (tmp_path / "empty.csv").write_bytes(b"")
    code, out, err = run(capsys, "play", files / "lib", "--device", "sim", "--input",
                         f"script:{tmp_path / 'empty.csv'}", "--log", tmp_path / "s")
    assert code == 2 and "empty.csv: the script file is empty" in err, err
    assert not (tmp_path / "s").exists()


def test_a_signal_during_play_is_the_session_s_end_cause(files, tmp_path, capsys):
    """It read 'ended by quit from closed by the helper' after Ctrl-C."""
    (tmp_path / "ev.csv").write_text("time_s,switch,event\n0.5,1,press\n")
    log = tmp_path / "log"
    cli = "import sys; from falconlfd.cli import main; sys.exit(main(sys.argv[1:]))"
    p = subprocess.Popen([sys.executable, "-c", cli, "play", str(files / "lib"), "--device", "sim",
                          "--input", f"script:{tmp_path / 'ev.csv'}", "--mode", "timed", "--log", str(log),
                          "--json", "--status"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    err = b""
    while b"start reach" not in err:  # a task is moving: the session is running
        b = p.stderr.read1(4096)
        if not b:
            break
        err += b
    p.send_signal(signal.SIGTERM)
    out, rest = p.communicate(timeout=120)
    assert b"start reach" in err, (err + rest).decode(errors="replace")
    assert p.returncode == 143
    assert "ended by SIGTERM" in out.decode(), out.decode()
    assert json.loads((log / "summary.json").read_text())["end_cause"] == "SIGTERM"
    code, shown, _ = run(capsys, "show", log / "session.h5")
    assert code == 0 and "ended by SIGTERM" in shown


def test_a_script_ending_on_the_press_that_starts_a_task_plays_that_task(files, tmp_path, capsys):
    """A press as the script's last event: the session ended ('script ended') before the task began."""
    (tmp_path / "ev.csv").write_text("time_s,switch,event\n0.5,1,press\n")
    code, out, err = run(capsys, "play", files / "lib", "--device", "sim", "--no-realtime", "--input",
                         f"script:{tmp_path / 'ev.csv'}", "--mode", "timed", "--log", tmp_path / "log")
    assert code == 0, err
    assert "ended by script ended" in out and "tasks: 1 started, 1 completed" in out, out


@pytest.mark.parametrize("which", ["traj", "png", "dir"])
def test_replay_profile_that_is_not_a_profile_is_one_line(files, tmp_path, capsys, which):
    (tmp_path / "pic.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    (tmp_path / "d").mkdir()
    profile = {"traj": files / "traj.h5", "png": tmp_path / "pic.png", "dir": tmp_path / "d"}[which]
    code, out, err = run(capsys, "replay", files / "traj.h5", "--device", "sim", "--profile", profile,
                         "-o", tmp_path / "r.h5")
    assert code == 2 and err.startswith(f"error: {profile}:") and "device profile" in err, err
    assert not (tmp_path / "r.h5").exists()


def test_study_into_the_folder_of_another_grid_needs_force(tmp_path, capsys):
    """Re-running into an earlier study's --out with other values replaced its table.md silently."""
    from dataclasses import asdict

    from falconlfd.study import StudyGrid

    s = tmp_path / "s"
    s.mkdir()
    old = StudyGrid(toys=(0.0, 40.0, 80.0), mismatch=(1.0,), noise=(0.0,), seeds=(0, 1), plants=("sim",),
                    identified=(False,))
    (s / "grid.json").write_text(json.dumps(asdict(old)))
    (s / "table.md").write_text("the earlier grid's table")
    argv = ["study", "robustness", "-o", s, "--toys", "0,40", "--mismatch", "1", "--noise", "0",
            "--seeds", "2", "--plants", "sim", "--identification", "without", "--workers", "1", "--no-plots"]
    code, out, err = run(capsys, *argv)
    assert code == 2 and "another grid" in err and "toys [0.0, 40.0, 80.0]" in err and "--force" in err, err
    assert (s / "table.md").read_text() == "the earlier grid's table"


def _full_open(real_open):
    """``open`` whose files opened for writing fail as on a full disk."""
    import errno

    class Full:
        def __init__(self, fh):
            self.fh = fh

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

    def fake(file, mode="r", *args, **kwargs):
        fh = real_open(file, mode, *args, **kwargs)
        return Full(fh) if mode in ("wb", "w") else fh
    return fake


@pytest.mark.parametrize("cmd", ["fit", "rescale", "export"])
def test_a_full_disk_is_one_error_line_and_keeps_the_old_file(files, tmp_path, capsys, monkeypatch, cmd):
    """HDF5 written straight to a full disk crashed the process (exit 139, tracebacks from h5py's
    destructors, a stray temporary file); now the file is built in memory and written plainly."""
    import builtins

    from falconlfd import _io

    out = tmp_path / ("t.csv" if cmd == "export" else "t.h5")
    out.write_bytes(b"the old file")
    from falconlfd import storage

    for module in (_io, storage):  # the HDF5 bytes are written in _io, the CSV in storage
        monkeypatch.setattr(module, "open", _full_open(builtins.open), raising=False)
    argv = {"fit": ["fit", files / "demo.h5"], "rescale": ["rescale", files / "traj.h5", "--speed", "0.5"],
            "export": ["export", files / "traj.h5"]}[cmd]
    code, _, err = run(capsys, *argv, "-o", out, "--force")
    assert code == 2 and f"{out}: No space left on device" in err, err
    assert out.read_bytes() == b"the old file"
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no temporary file left


def _small_fs(tmp_path, size):
    """A real small file system (a tmpfs of ``size``), where root may mount one."""
    import os
    import subprocess as sp

    full = tmp_path / "full"
    full.mkdir()
    if os.geteuid() != 0 or sp.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(full)],
                                   capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here")
    yield full
    sp.run(["umount", "-l", str(full)], check=False)  # lazy: a file still open does not keep it mounted


@pytest.fixture
def full_fs(tmp_path):
    """64 KiB: too small for a library's database."""
    yield from _small_fs(tmp_path, "64k")


@pytest.fixture
def small_fs(tmp_path):
    """128 KiB: a library's database fits, a trajectory of some 260 kB does not."""
    yield from _small_fs(tmp_path, "128k")


def test_a_real_full_file_system(files, full_fs):
    """The same on a real full file system: HDF5 itself crashed there."""
    cli = "import sys; from falconlfd.cli import main; sys.exit(main(sys.argv[1:]))"
    argv = ["fit", str(files / "demo.h5"), "-o", str(full_fs / "t.h5")]
    p = subprocess.run([sys.executable, "-c", cli, *argv],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr[-2000:]
    assert "Traceback" not in p.stderr and f"{full_fs / 't.h5'}: No space left on device" in p.stderr
    assert not any(full_fs.iterdir())


def test_a_library_on_a_full_file_system_is_not_called_damaged(files, full_fs, capsys):
    code, _, err = run(capsys, "tasks", full_fs / "lib", "add", "reach", files / "traj.h5")
    assert code == 2 and "the file system is full" in err and "damaged" not in err, err
    assert not (full_fs / "lib").exists(), sorted(p.name for p in (full_fs / "lib").rglob("*"))


def test_a_first_add_that_fails_on_a_full_disk_leaves_no_library(files, small_fs, capsys):
    """The library itself fits, the task's files do not: the empty library made for them goes,
    with the folders made for it; an existing library keeps its tasks."""
    assert (files / "traj.h5").stat().st_size > 128 * 1024
    code, _, err = run(capsys, "tasks", small_fs / "a" / "lib", "add", "reach", files / "traj.h5")
    assert code == 2 and "Traceback" not in err and "the file system is full" in err, err
    assert "files/" not in err  # said of the library, not of its inner file
    assert not any(small_fs.iterdir()), sorted(p.name for p in small_fs.rglob("*"))
    (small_fs / "mine").mkdir()  # a folder the user made stays
    code, _, err = run(capsys, "tasks", small_fs / "mine", "add", "reach", files / "traj.h5")
    assert code == 2 and [p.name for p in small_fs.iterdir()] == ["mine"]
    assert not any((small_fs / "mine").iterdir())


@pytest.mark.parametrize("error, said", [("KeyboardInterrupt: ", "interrupted (Ctrl-C)"),
                                         ("KeyboardInterrupt: signal SIGTERM", "interrupted (SIGTERM)")])
def test_show_of_an_interrupted_run_log_names_the_signal(files, tmp_path, capsys, error, said):
    """It read 'interrupted (KeyboardInterrupt: )' after a Ctrl-C; and the row the interruption
    cut short is the 'interrupted cycle', not a 'failed cycle' (the new-user trial)."""
    log = RunLog.load(files / "run.h5")
    log.meta.update(stop_reason="interrupted", error=error, failed_cycle=log.n - 1)
    log.save(tmp_path / "i.h5")
    code, out, err = run(capsys, "show", tmp_path / "i.h5")
    assert code == 0, err
    row = " ".join(next(ln for ln in out.splitlines() if "ended" in ln).replace("│", " ").split())
    assert row == f"ended {said}", row
    rows = [" ".join(ln.replace("│", " ").split()) for ln in out.splitlines()]
    assert f"interrupted cycle row {log.n - 1} (kept in the log)" in rows and "failed cycle" not in out, out
    log.meta.update(stop_reason="device", error="PlantError: the Falcon stopped answering")
    log.save(tmp_path / "f.h5")
    code, out, err = run(capsys, "show", tmp_path / "f.h5")
    rows = [" ".join(ln.replace("│", " ").split()) for ln in out.splitlines()]
    assert code == 0 and f"failed cycle row {log.n - 1} (kept in the log)" in rows, out
    assert "interrupted cycle" not in out, out


@pytest.fixture
def mid_fs(tmp_path):
    """4 MiB: a library and a task fit; the test fills the rest."""
    yield from _small_fs(tmp_path, "4000k")


def test_a_full_disk_at_any_point_of_an_add_is_one_line_and_the_library_stays_whole(files, mid_fs, capsys):
    """With room for the task's file but not for the database's commit, SQLite's COMMIT failed,
    and so did the ROLLBACK after it ('no transaction is active'): a traceback and exit 1. Every
    amount of room around the file's size now gives one line and exit 2, and the library stays
    healthy with the tasks it had."""
    import os
    import shutil

    lib = mid_fs / "lib"
    code, _, err = run(capsys, "tasks", lib, "add", "reach", files / "traj.h5")
    assert code == 0, err
    pages = -(-(files / "traj.h5").stat().st_size // 4096)
    for extra in range(0, 12, 2):  # room for the file, and a few pages more or less
        fill = mid_fs / "fill"
        fill.unlink(missing_ok=True)
        room = shutil.disk_usage(mid_fs).free - (pages + extra) * 4096
        if room > 0:
            with open(fill, "wb") as fh:
                fh.truncate(0)
                fh.write(b"\0" * room)
                fh.flush()
                os.fsync(fh.fileno())
        code, out, err = run(capsys, "tasks", lib, "add", f"r{extra}", files / "traj.h5")
        assert "Traceback" not in err, err
        assert code in (0, 2), err
        if code == 2:
            assert "the file system is full" in err, err
        fill.unlink(missing_ok=True)
        code, out, err = run(capsys, "tasks", lib, "check")
        assert code == 0 and "healthy" in out, out + err
    code, out, _ = run(capsys, "tasks", lib, "list")
    assert "reach" in out


def test_an_interrupted_add_says_the_task_was_not_added(files, tmp_path, capsys, monkeypatch):
    """It said 'files are written whole or not at all' and not whether the task was in; a
    first add's new library goes again."""
    import falconlfd.library as L

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(L, "_copy_atomic", interrupted)  # Ctrl-C while the task's file is copied
    code, _, err = run(capsys, "tasks", tmp_path / "lib", "add", "reach", files / "traj.h5")
    assert code == 130 and "'reach' was not added; the library is as it was" in err, err
    assert "written whole" not in err and not (tmp_path / "lib").exists()
