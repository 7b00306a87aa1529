"""Issue 8: what every command guarantees under every misuse a user will try, tested per command
through the CLI: no input or earlier output destroyed, outputs checked before any work, no
traceback or unbounded allocation for any value, no silent wrong result."""

from __future__ import annotations

import hashlib
import os
import pathlib

import h5py
import numpy as np
import pytest

from falconlfd.cli import main
from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.fitting import fit_trajectory
from falconlfd.loop import PHASE_APPROACH, RunLog
from falconlfd.storage import (
    DemonstrationRecorder,
    journal_path_for,
    load_demonstration,
    load_trajectory,
    save_demonstration,
    save_trajectory,
)


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def flat(text: str) -> str:
    """A rich error box as one line of words."""
    return " ".join(text.replace("│", " ").replace("╭", " ").replace("╰", " ").split())


def digest(path) -> str:
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A demonstration, its trajectory (with source) and a replay's run log (sim, virtual time)."""
    d = tmp_path_factory.mktemp("g")
    reach = MinimumJerkReach((0.005, -0.03, 0.11), (0.0, 0.02, 0.13), 0.6, t_start=0.3, seed=3)
    demo, _ = scripted_demonstration(reach, idle_before=0.3, idle_after=0.3, seed=4)
    save_demonstration(demo, d / "demo.h5")
    traj = fit_trajectory(demo, rest_to_rest=True)
    save_trajectory(traj, d / "traj.h5", source=demo)
    assert main(["replay", str(d / "traj.h5"), "-o", str(d / "run.h5"), "--payload", "+10g@0.2"]) == 0
    return d


def snapshot(d: pathlib.Path) -> dict[str, str]:
    return {p.name: digest(p) for p in d.iterdir() if p.is_file()}


# ---- no command writes over one of its inputs, whatever the spelling ------------------------
@pytest.mark.parametrize("argv", [
    ["export", "traj.h5", "-o", "traj.h5"],
    ["export", "traj.h5", "-o", "./traj.h5"],
    ["export", "run.h5", "-o", "link.h5"],
    ["fit", "demo.h5", "-o", "x.h5", "--csv", "demo.h5"],
    ["fit", "demo.h5", "-o", "./demo.h5"],
    ["fit", "demo.h5", "-o", "x.h5", "--csv", "./x.h5"],
    ["fit", "demo.h5", "-o", "hard.h5"],
    ["show", "traj.h5", "--plot", "png.png", "--force"],
    ["replay", "traj.h5", "-o", "./traj.h5", "--force"],
    ["replay", "link.h5", "-o", "run.h5", "--force"],
    ["record", "--device", "emulated", "-o", "demo.h5", "--hand", "./demo.h5", "--force"],
    ["record", "--device", "emulated", "-o", "d.h5", "--log", "./d.h5"],
    ["recover", "j.journal", "-o", "./j.journal", "--force"],
])
def test_no_command_writes_over_its_input(files, tmp_path, monkeypatch, capsys, argv):
    for name in ("demo.h5", "traj.h5", "run.h5"):
        (tmp_path / name).write_bytes((files / name).read_bytes())
    (tmp_path / "link.h5").symlink_to(tmp_path / ("traj.h5" if argv[0] != "replay" else "run.h5"))
    if argv[0] == "replay":  # link.h5 -> run.h5 is the output; the input is traj.h5 under another name
        (tmp_path / "link.h5").unlink()
        (tmp_path / "link.h5").symlink_to(tmp_path / "traj.h5")
        argv = ["replay", "link.h5", "-o", "traj.h5", "--force"] if argv[1] == "link.h5" else argv
    if argv[0] == "export" and argv[1] == "run.h5":
        (tmp_path / "link.h5").unlink()
        (tmp_path / "link.h5").symlink_to(tmp_path / "run.h5")
    os.link(tmp_path / "demo.h5", tmp_path / "hard.h5")
    (tmp_path / "png.png").symlink_to(tmp_path / "traj.h5")
    (tmp_path / "j.journal").write_bytes(b"FLFDJRNL")
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    code, out, err = run(capsys, *argv)
    assert code == 2, err
    assert "destroy" in err or "name the same file" in err, err
    assert snapshot(tmp_path) == before  # nothing written, nothing left behind


# ---- no command replaces an existing file without --force -----------------------------------
@pytest.mark.parametrize("argv, target", [
    (["fit", "{d}/demo.h5", "-o", "{t}/old"], "old"),
    (["fit", "{d}/demo.h5", "-o", "{t}/new.h5", "--csv", "{t}/old"], "old"),
    (["export", "{d}/traj.h5", "-o", "{t}/old"], "old"),
    (["export", "{d}/run.h5", "-o", "{t}/old"], "old"),
    (["show", "{d}/traj.h5", "--plot", "{t}/old.png"], "old.png"),
    (["replay", "{d}/traj.h5", "-o", "{t}/old"], "old"),
    (["replay", "{d}/traj.h5", "-o", "{t}/new.h5", "--plot", "--figures", "{t}"], "paths_3d.png"),
    (["record", "--device", "emulated", "-o", "{t}/old", "--reach-duration", "0.5"], "old"),
    (["record", "--device", "emulated", "-o", "{t}/new.h5", "--log", "{t}/old", "--reach-duration", "0.5"],
     "old"),
    (["recover", "{t}/old.journal"], "old"),
])
def test_existing_outputs_need_force(files, tmp_path, capsys, argv, target):
    pytest.importorskip("matplotlib")
    (tmp_path / target).write_bytes(b"precious")
    if argv[0] == "recover":  # a crashed recording whose target already exists
        rec = DemonstrationRecorder(tmp_path / "old")
        for i in range(5):
            rec.append(i * 1e-3, (0, 0, 0))
        rec.flush()
        rec._fh.close()
        (tmp_path / "old").write_bytes(b"precious")
    before = snapshot(tmp_path)
    code, _, err = run(capsys, *[a.format(d=files, t=tmp_path) for a in argv])
    assert code == 2 and "--force" in err and "already exists" in err, err
    assert snapshot(tmp_path) == before
    code, _, err = run(capsys, *[a.format(d=files, t=tmp_path) for a in argv], "--force")
    assert code == 0, err
    assert (tmp_path / target).read_bytes() != b"precious"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_failed_forced_run_keeps_the_old_file(files, tmp_path, capsys):
    old = tmp_path / "t.h5"
    old.write_bytes(b"precious")
    bad = tmp_path / "still.h5"  # a demonstration without motion: the fit fails after the checks
    demo = load_demonstration(files / "demo.h5")
    save_demonstration(type(demo).from_ticks(demo.t[:200], np.repeat(demo.ticks[:1], 200, axis=0)), bad)
    code, _, err = run(capsys, "fit", bad, "-o", old, "--force")
    assert code == 2 and old.read_bytes() == b"precious"


# ---- recover --------------------------------------------------------------------------------
def test_recover_refuses_a_journal_held_by_a_running_recorder_in_another_process(tmp_path, capsys):
    import subprocess
    import sys

    target = tmp_path / "live.h5"
    code = ("import sys, time\nfrom falconlfd.storage import DemonstrationRecorder\n"
            f"r = DemonstrationRecorder({str(target)!r})\n"
            "for i in range(10): r.append(i * 1e-3, (0, 0, 0))\n"
            "r.flush()\nprint('ready', flush=True)\nsys.stdin.read()\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        j = journal_path_for(target)
        c, _, err = run(capsys, "recover", j)
        assert c == 2 and "still writing to this journal" in err
        assert j.exists() and not target.exists()
    finally:
        p.kill()
        p.wait()
    c, out, err = run(capsys, "recover", j)  # the recorder died: its lock went with it
    assert c == 0 and "recovered 10 samples" in out, err
    assert load_demonstration(target).n_samples == 10 and not j.exists()


def test_recover_keeps_the_journal_when_writing_fails(tmp_path, capsys, monkeypatch):
    import falconlfd.storage as st

    rec = DemonstrationRecorder(tmp_path / "r.h5")
    for i in range(5):
        rec.append(i * 1e-3, (0, 0, 0))
    rec.flush()
    rec._fh.close()

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(st, "save_demonstration", full_disk)
    code, _, err = run(capsys, "recover", rec.journal_path)
    assert code == 2 and "No space left" in err
    assert rec.journal_path.exists() and not (tmp_path / "r.h5").exists()


# ---- outputs checked before the device moves; a failure at the end keeps the run log -------
@pytest.mark.parametrize("argv, match", [
    (["record", "--device", "emulated", "-o", "{t}/nodir/d.h5"], "does not exist"),
    (["record", "--device", "emulated", "-o", "{t}/d.h5", "--log", "{t}/nodir/l.h5"], "does not exist"),
    (["record", "--device", "emulated", "-o", "{t}"], "is a directory"),
    (["replay", "{d}/traj.h5", "-o", "{t}/nodir/r.h5"], "does not exist"),
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--plot", "--figures", "{d}/demo.h5"], "is a file"),
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--figures", "{t}/f"], "add --plot"),
])
def test_outputs_checked_before_the_device_moves(files, tmp_path, capsys, monkeypatch, argv, match):
    import falconlfd.cli._device as dev

    def never(*a, **k):
        raise AssertionError("the device was opened")

    monkeypatch.setattr(dev, "_open_device", never)
    code, _, err = run(capsys, *[a.format(d=files, t=tmp_path) for a in argv])
    assert code == 2 and match in err, err


def test_a_run_log_that_cannot_be_written_is_kept_elsewhere(files, tmp_path, capsys, monkeypatch):
    real_save = RunLog.save

    def flaky(self, path):
        if pathlib.Path(path).parent == tmp_path:
            raise OSError(28, "No space left on device")
        real_save(self, path)

    monkeypatch.setattr(RunLog, "save", flaky)
    code, out, err = run(capsys, "replay", files / "traj.h5", "-o", tmp_path / "r.h5")
    assert code == 0
    spare = pathlib.Path(err.split("it is kept in ")[1].split()[0])
    try:
        assert "could not be written to" in err and f"run log: {spare}" in out
        assert RunLog.load(spare).n > 0
    finally:
        spare.unlink()


# ---- numbers and file attributes range-checked before allocation ----------------------------
@pytest.mark.parametrize("argv, match", [
    (["record", "--device", "emulated", "-o", "{t}/d.h5", "--duration", "0"],
     "'--duration': 0 s is too small"),
    (["record", "--device", "emulated", "-o", "{t}/d.h5", "--duration", "1e12"], "cap of 600 s"),
    (["record", "--device", "emulated", "-o", "{t}/d.h5", "--reach-duration", "nan"], "not a finite"),
    (["record", "--device", "emulated", "-o", "{t}/d.h5", "--wait-timeout", "inf"], "not a finite"),
    (["record", "--device", "emulated", "-o", "{t}/d.h5", "--seed", "-3"], "'--seed'"),
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--approach", "-1"], "'--approach': -1 s is too small"),
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--approach", "1e300"], "cap of 60 s"),
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--settle", "1e9"], "cap of 60 s"),
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--speed-limit", "nan"], "not a finite"),
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--torque-limit", "0"], "too small"),
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--seed", "99999999999999"], "'--seed'"),
    (["show", "{d}/traj.h5", "--plot", "{t}/p.bmp"], "unknown image format '.bmp'"),
    (["show", "{d}/traj.h5", "--plot", "{t}/p"], "unknown image format '(no suffix)'"),
])
def test_out_of_range_values_exit_2(files, tmp_path, capsys, argv, match):
    code, out, err = run(capsys, *[a.format(d=files, t=tmp_path) for a in argv])
    assert code == 2 and match in flat(err), err
    assert not list(tmp_path.iterdir())


def _rewrite(src, dst, group, fn):
    dst.write_bytes(pathlib.Path(src).read_bytes())
    with h5py.File(dst, "r+") as f:
        fn(f[group])


@pytest.mark.parametrize("what, fn, match", [
    ("huge times", lambda g: g["t"].write_direct(g["t"][()] * 1e300), "longer than the 600 s"),
    ("far times", lambda g: g["t"].write_direct(g["t"][()] + 1e7), "times must be within"),
    ("long span", lambda g: g["t"].write_direct(g["t"][()] * 1e4), "longer than the 600 s"),
    ("tiny spacing", lambda g: g["t"].write_direct(g["t"][()] * 1e-6), "apart"),
    ("rate attribute", lambda g: g.attrs.__setitem__("rate", 250.0), "says 250 Hz but the samples"),
    ("rate not a number", lambda g: g.attrs.__setitem__("rate", "fast"), "not a number"),
])
def test_broken_trajectory_attributes_exit_2_before_allocation(files, tmp_path, capsys, what, fn, match):
    bad = tmp_path / "bad.h5"
    _rewrite(files / "traj.h5", bad, "trajectory", fn)
    for cmd in (["show", bad], ["replay", bad, "-o", tmp_path / "r.h5"],
                ["export", bad, "-o", tmp_path / "x.csv"]):
        code, _, err = run(capsys, *cmd)
        assert code == 2 and match in err, (cmd, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.h5"]


def test_broken_run_log_exits_2(files, tmp_path, capsys):
    bad = tmp_path / "bad.run.h5"
    bad.write_bytes((files / "run.h5").read_bytes())
    with h5py.File(bad, "r+") as f:
        del f["x"]
        f["x"] = np.zeros((3, 3))
        f.attrs["dt"] = 0.0
    for cmd in (["show", bad], ["export", bad, "-o", tmp_path / "x.csv"]):
        code, _, err = run(capsys, *cmd)
        assert code == 2 and "run log attribute dt" in err


# ---- replay always approaches a far start ---------------------------------------------------
def test_replay_approach_cli(files, tmp_path, capsys):
    traj = files / "traj.h5"
    # the simulator starts at HOME, about 32 mm from the start: virtual time refuses no approach too
    code, _, err = run(capsys, "replay", traj, "-o", tmp_path / "a.h5", "--approach", "0")
    assert code == 2 and "mm from the trajectory's start" in err
    code, _, err = run(capsys, "replay", traj, "--device", "emulated", "-o", tmp_path / "b.h5",
                       "--approach", "0")
    assert code == 2 and "mm from the trajectory's start" in err
    code, out, err = run(capsys, "replay", traj, "-o", tmp_path / "c.h5", "--approach", "0.05")
    assert code == 0 and "approach lengthened from 0.05 s" in out, err
    log = RunLog.load(tmp_path / "c.h5")
    app = log.phase == PHASE_APPROACH
    assert np.linalg.norm(log.xd_d[app], axis=1).max() <= 0.15 * 1.001  # at most 0.15 m/s
    code, out, _ = run(capsys, "show", tmp_path / "c.h5")
    assert "lengthened from 0.05 s" in out


# ---- no silent wrong result -----------------------------------------------------------------
def test_record_shorter_than_the_reach_and_ending_in_motion(tmp_path, capsys):
    code, out, err = run(capsys, "record", "--device", "emulated", "-o", tmp_path / "d.h5",
                         "--duration", "1.5", "--reach-duration", "2.0")
    assert code == 0, err
    assert "--duration 1.5 s ends the recording before the scripted reach does (it ends 2.5 s" in err
    assert "the recording ended while the grip still moved" in err
    code, out, err = run(capsys, "fit", tmp_path / "d.h5", "-o", tmp_path / "t.h5")
    assert code == 0
    assert "the recording ends while the grip still moves" in err
    assert "rest to rest forced the stop within" in err and "peak acceleration of" in err
    code, out, _ = run(capsys, "show", tmp_path / "d.h5")
    assert "ends in motion" in out


def test_estimate_pinned_at_a_bound_is_reported(files, tmp_path, capsys):
    # an 80 g toy outweighs the estimate's range (20 g): gamma_hat sits at 1
    code, out, err = run(capsys, "replay", files / "traj.h5", "-o", tmp_path / "r.h5",
                         "--payload", "+80g@0.1", "--max-toy-grams", "20", "--status")
    assert code == 0, err
    assert "note: gamma_hat was pinned at its upper bound 1" in out and "ends there" in out
    assert "AT BOUND" in err  # the status line
    code, out, _ = run(capsys, "show", tmp_path / "r.h5")
    assert "estimate at a bound" in out and "upper bound 1" in out


def test_pd_summary_and_figures_hold_only_what_pd_has(files, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    code, out, err = run(capsys, "replay", files / "traj.h5", "--controller", "pd", "-o", tmp_path / "pd.h5",
                         "--plot", "--status")
    assert code == 0, err
    assert "gamma_hat" not in out + err and "nan" not in out
    figs = {p.name for p in (tmp_path / "pd_figures").iterdir()}
    assert figs == {"positions_velocities.png", "paths_3d.png"}  # no empty |s| or payload plot
    code, out, _ = run(capsys, "show", tmp_path / "pd.h5")
    assert "payload estimate" not in out and "nan" not in out


def test_show_and_export_a_run_log(files, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    code, out, err = run(capsys, "show", files / "run.h5", "--plot", tmp_path / "r.svg")
    assert code == 0, err
    for word in ("run log", "replay", "tracking error", "payload estimate", "safety", "torque clamped",
                 "approach"):
        assert word in out, word
    assert (tmp_path / "r.svg").read_text().lstrip().startswith("<?xml")
    code, _, err = run(capsys, "export", files / "run.h5", "-o", tmp_path / "r.csv")
    assert code == 0, err
    lines = (tmp_path / "r.csv").read_text().splitlines()
    log = RunLog.load(files / "run.h5")
    assert len(lines) == log.n + 1
    assert lines[0].startswith("t [s],phase,plant_t [s],ticks_1 [count]") and "gamma_hat" in lines[0]


def test_safety_stop_is_a_safety_event_of_the_run_log(files, tmp_path, capsys):
    code, _, _ = run(capsys, "replay", files / "traj.h5", "-o", tmp_path / "s.h5", "--speed-limit", "0.01",
                     "--approach", "0.5")
    assert code == 3
    code, out, _ = run(capsys, "show", tmp_path / "s.h5")
    assert code == 0 and "stop by speed" in out


# ---- --fault and --payload: one clock, lists, times within the run --------------------------
@pytest.mark.parametrize("args, match", [
    (["--payload", "+10g@99"], "99 s is outside the run"),
    (["--payload", "+1000g@0.1"], "above the cap of 400 g"),
    (["--device", "emulated", "--fault", "stall@99"], "99 s is outside the run"),
    (["--device", "emulated", "--fault", "stall@-1"], "outside the run"),
    (["--device", "emulated", "--fault", "stall@0.1,melt@0.2"], "unknown fault 'melt'"),
])
def test_fault_and_payload_times(files, tmp_path, capsys, args, match):
    code, _, err = run(capsys, "replay", files / "traj.h5", "-o", tmp_path / "r.h5", *args)
    assert code == 2 and match in err, err
    assert not (tmp_path / "r.h5").exists()


def test_fault_list_and_payload_list_on_the_trajectory_clock(files, tmp_path, capsys):
    code, _, err = run(capsys, "replay", files / "traj.h5", "--device", "emulated", "-o", tmp_path / "r.h5",
                       "--fault", "drop@0.2,stall@0.4", "--payload", "+10g@0.1,-10g@0.3")
    assert code == 3 and "stall" in err.lower()
    log = RunLog.load(tmp_path / "r.h5")
    t_stop = np.nanmax(log.t) - log.t[log.start_index]  # the failed cycle's row has no time
    assert 0.39 < t_stop < 0.45  # the stall at 0.4 s of trajectory time, after the approach
    assert log.meta["faults"] == "drop@0.2,stall@0.4"


def test_record_takes_faults(tmp_path, capsys):
    code, out, err = run(capsys, "record", "--device", "emulated", "-o", tmp_path / "d.h5",
                         "--reach-duration", "1.0", "--fault", "unplug@0.5", "--log", tmp_path / "l.h5")
    assert code == 3 and "stopped" in err
    demo = load_demonstration(tmp_path / "d.h5")
    assert abs(demo.duration - 0.5) < 0.02  # the samples until the unplug
    assert RunLog.load(tmp_path / "l.h5").meta["stop_reason"].startswith("error")
    code, _, err = run(capsys, "record", "--device", "emulated", "-o", tmp_path / "e.h5", "--reach-duration",
                       "1.0", "--fault", "unplug@5")
    assert code == 2 and "outside the run" in err and "2.000 s" in err


def test_controllers_listed_twice_are_refused(capsys, tmp_path):
    code, _, err = run(capsys, "experiment", "paper", "--out", tmp_path / "o",
                       "--controllers", "pd,adaptive,pd")
    assert code == 2 and "names pd more than once" in err


def test_trajectory_fixture_is_valid(files):
    assert load_trajectory(files / "traj.h5").duration > 0.5


def test_fit_errors_name_the_options_as_typed(files, tmp_path, capsys):
    demo = load_demonstration(files / "demo.h5")
    keep = (demo.t < 0.5) | (demo.t > 0.56)
    gappy = tmp_path / "gappy.h5"
    save_demonstration(type(demo).from_ticks(demo.t[keep], demo.ticks[keep]), gappy)
    code, _, err = run(capsys, "fit", gappy, "-o", tmp_path / "t.h5")
    assert code == 2 and "exceeds --max-gap = 0.05 s" in err and "raise --max-gap" in err
    assert "max_gap" not in err and "samples lost" in err


@pytest.mark.parametrize("argv", [
    ["play", "--seed", "-1"], ["identify", "--seed", "-1"], ["app", "--seed", "-1"],
    ["replay", "x.h5", "--seed", "4294967296"], ["tasks", "lib.db", "add", "t", "x.h5", "--toy-grams", "inf"],
])
def test_every_command_bounds_its_numbers(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, *argv)
    assert code == 2 and "Invalid value for" in flat(err), err
    assert not list(tmp_path.iterdir())


def test_record_that_cannot_write_its_file_keeps_the_journal_and_says_where(tmp_path, capsys, monkeypatch):
    import falconlfd.storage as st

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(st, "save_demonstration", full_disk)
    out, log = tmp_path / "d.h5", tmp_path / "l.h5"
    code, _, err = run(capsys, "record", "--device", "emulated", "-o", out, "--reach-duration", "0.5",
                       "--log", log)
    assert code == 3, err
    j = journal_path_for(out)
    assert f"samples are kept in {j} (falconlfd recover {j})" in err and "No space left" in err
    assert j.exists() and not out.exists() and RunLog.load(log).n > 0
    monkeypatch.undo()
    code, out_text, _ = run(capsys, "recover", j)
    assert code == 0 and load_demonstration(out).n_samples > 0


@pytest.mark.parametrize("argv, match", [
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--realtime"], "--realtime applies to --device emulated"),
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--serial", "A1"], "--serial picks one of several"),
    (["replay", "{d}/traj.h5", "-o", "{t}/r.h5", "--firmware", "{d}/demo.h5"], "--firmware applies to"),
    (["record", "--device", "usb", "-o", "{t}/d.h5", "--hand", "{d}/demo.h5"], "--hand scripts the emulated"),
    (["record", "--device", "usb", "-o", "{t}/d.h5", "--realtime"], "always runs in real time"),
])
def test_options_that_would_do_nothing_are_refused(files, tmp_path, capsys, argv, match):
    code, _, err = run(capsys, *[a.format(d=files, t=tmp_path) for a in argv])
    assert code == 2 and match in err, err
    assert not list(tmp_path.iterdir())
