"""HDF5 files, CSV export, the live recorder and its journal."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from falconlfd.demonstration import Demonstration
from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.errors import InputError
from falconlfd.fitting import fit_trajectory
from falconlfd.storage import (
    SCHEMA_VERSION,
    DemonstrationRecorder,
    TrajectoryFileError,
    export_csv,
    file_kind,
    journal_path_for,
    load_demonstration,
    load_trajectory,
    recover_recording,
    save_demonstration,
    save_trajectory,
)


@pytest.fixture(scope="module")
def demo_traj():
    reach = MinimumJerkReach((0.005, -0.052, 0.108), (0.0, 0.05, 0.14), 0.6, t_start=0.2, seed=1)
    demo, _ = scripted_demonstration(reach, idle_before=0.2, idle_after=0.3, seed=2)
    return demo, fit_trajectory(demo, rest_to_rest=True)


def _strip(meta):
    return {k: v for k, v in meta.items() if k != "source_file"}


# ------------------------------------------------------------------ round trips
def test_demonstration_round_trip(tmp_path, demo_traj):
    demo, _ = demo_traj
    p = save_demonstration(demo, tmp_path / "d.h5")
    back = load_demonstration(p)
    for a in ("t", "ticks", "q", "x", "buttons"):
        np.testing.assert_array_equal(getattr(back, a), getattr(demo, a))
    assert _strip(back.meta) == demo.meta and back.meta["source_file"] == str(p)
    assert file_kind(p) == "demonstration"
    with h5py.File(p) as f:  # self-describing: units and versions on the file
        assert f.attrs["format"] == "falconlfd" and f.attrs["schema_version"] == SCHEMA_VERSION
        assert f["demonstration/x"].attrs["units"] == "m"
        assert f["demonstration/ticks"].dtype == np.int32


def test_trajectory_round_trip_with_source(tmp_path, demo_traj):
    demo, traj = demo_traj
    p = save_trajectory(traj, tmp_path / "t.h5", source=demo)
    back = load_trajectory(p)
    for a in ("t", "x", "xd", "xdd", "q", "qd", "qdd"):
        np.testing.assert_array_equal(getattr(back, a), getattr(traj, a))
    assert _strip(back.meta) == traj.meta
    assert back.meta["smoothing"]["criterion"] == "smooth"
    assert back.meta["smoothing"]["smooth"]["cutoff_hz"] > 0
    src = load_demonstration(p)  # the embedded source demonstration
    np.testing.assert_array_equal(src.ticks, demo.ticks)
    assert file_kind(p) == "trajectory"
    with h5py.File(p) as f:
        assert f["trajectory/xdd"].attrs["units"] == "m/s^2"
        assert f["trajectory"].attrs["rate"] == pytest.approx(1000.0)
    save_trajectory(traj, tmp_path / "bare.h5")
    with pytest.raises(TrajectoryFileError, match="without its source demonstration"):
        load_demonstration(tmp_path / "bare.h5")


def test_writes_are_atomic(tmp_path, demo_traj, monkeypatch):
    demo, traj = demo_traj
    p = save_trajectory(traj, tmp_path / "t.h5")
    before = p.read_bytes()

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(h5py.Group, "create_dataset", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        save_trajectory(traj, p, source=demo)
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["t.h5"]  # no temporary left behind


def test_save_errors(tmp_path, demo_traj):
    demo, traj = demo_traj
    with pytest.raises(InputError, match="must be a Demonstration"):
        save_demonstration(traj, tmp_path / "x.h5")
    with pytest.raises(InputError, match="must be a Trajectory"):
        save_trajectory(demo, tmp_path / "x.h5")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        save_demonstration(demo, tmp_path / "nowhere" / "x.h5")
    odd = Demonstration(demo.t, demo.ticks, demo.q, demo.x, demo.buttons, {"f": object()})
    with pytest.raises(InputError, match="metadata cannot be stored"):
        save_demonstration(odd, tmp_path / "x.h5")


# ------------------------------------------------------------------ load validation
def _valid(tmp_path, demo_traj, kind="trajectory"):
    demo, traj = demo_traj
    p = tmp_path / f"{kind}.h5"
    if kind == "trajectory":
        save_trajectory(traj, p, source=demo)
    else:
        save_demonstration(demo, p)
    return p


def _replace(f, name, data):
    units = f[name].attrs.get("units")
    del f[name]
    f[name] = data
    if units is not None:
        f[name].attrs["units"] = units


@pytest.mark.parametrize(("mutate", "match"), [
    (lambda f: f.attrs.__delitem__("format"), "not a falconlfd file"),
    (lambda f: f.attrs.__setitem__("schema_version", 99), "schema version 99 is not supported"),
    (lambda f: f.attrs.__setitem__("kind", "movie"), "unknown kind 'movie'"),
    (lambda f: f.__delitem__("trajectory/xd"), "missing dataset /trajectory/xd"),
    (lambda f: f.__delitem__("trajectory"), "missing group /trajectory"),
    (lambda f: _replace(f, "trajectory/xdd", f["trajectory/xdd"][:, :2]),
     r"/trajectory/xdd has shape \(\d+, 2\), expected \(N, 3\) with N = \d+"),
    (lambda f: _replace(f, "trajectory/q", f["trajectory/q"][:-1]), r"/trajectory/q has shape"),
    (lambda f: _replace(f, "trajectory/x", np.where(np.arange(3) == 1, np.nan, f["trajectory/x"][()])),
     r"/trajectory/x holds NaN or infinite values \(first at row 0\)"),
    (lambda f: _replace(f, "trajectory/qd", np.full(f["trajectory/qd"].shape, np.inf)),
     "qd holds NaN or inf"),
    (lambda f: _replace(f, "trajectory/t", f["trajectory/t"][()][::-1]),
     "/trajectory/t is not strictly increasing"),
    (lambda f: [_replace(f, f"trajectory/{k}", f[f"trajectory/{k}"][:1]) for k in
                ("t", "x", "xd", "xdd", "q", "qd", "qdd")], r"holds 1 sample\(s\); at least 2 needed"),
    (lambda f: _replace(f, "trajectory/x", f["trajectory/x"][()] + [0.0, 0.0, 0.2]),
     r"/trajectory/x leaves the Falcon's workspace at row 0"),
    (lambda f: f["trajectory/x"].attrs.__setitem__("units", "mm"), "has units 'mm', expected 'm'"),
    (lambda f: _replace(f, "trajectory/xd", np.array([["a", "b", "c"]] * f["trajectory/t"].shape[0], "S1")),
     "has dtype"),
    (lambda f: f["trajectory"].attrs.__setitem__("meta", "{not json"), "'meta' is not valid JSON"),
    (lambda f: f["trajectory"].attrs.__setitem__("meta", "[1, 2]"), "'meta' is not a JSON object"),
])
def test_trajectory_load_errors_name_the_file(tmp_path, demo_traj, mutate, match):
    p = _valid(tmp_path, demo_traj)
    with h5py.File(p, "r+") as f:
        mutate(f)
    with pytest.raises(TrajectoryFileError, match=match) as info:
        load_trajectory(p)
    assert str(p) in str(info.value) and info.value.path == str(p)
    assert isinstance(info.value, InputError) and isinstance(info.value, ValueError)


@pytest.mark.parametrize(("mutate", "match"), [
    (lambda f: _replace(f, "demonstration/ticks", f["demonstration/ticks"][()] + 1),
     "/demonstration/q does not match the encoder counts at row 0"),
    (lambda f: _replace(f, "demonstration/ticks", f["demonstration/ticks"][()].astype(float)),
     "ticks has dtype float64, expected integers"),
    (lambda f: f.__delitem__("demonstration/buttons"), "missing dataset /demonstration/buttons"),
    (lambda f: _replace(f, "demonstration/t", np.zeros(f["demonstration/t"].shape)),
     r"t\[1\] = 0.0 <= t\[0\] = 0.0"),
])
def test_demonstration_load_errors(tmp_path, demo_traj, mutate, match):
    p = _valid(tmp_path, demo_traj, "demonstration")
    with h5py.File(p, "r+") as f:
        mutate(f)
    with pytest.raises(TrajectoryFileError, match=match):
        load_demonstration(p)


def test_load_errors_for_files_that_are_not_ours(tmp_path, demo_traj):
    with pytest.raises(TrajectoryFileError, match="no such file"):
        load_trajectory(tmp_path / "missing.h5")
    (tmp_path / "text.h5").write_text("hello")
    with pytest.raises(TrajectoryFileError, match="not a readable HDF5 file"):
        load_demonstration(tmp_path / "text.h5")
    with pytest.raises(TrajectoryFileError, match="is a directory"):
        load_trajectory(tmp_path)
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(TrajectoryFileError, match="not a falconlfd file"):
        load_trajectory(tmp_path / "other.h5")
    p = _valid(tmp_path, demo_traj, "demonstration")
    with pytest.raises(TrajectoryFileError, match="holds a demonstration, not a trajectory"):
        load_trajectory(p)


# ------------------------------------------------------------------ CSV
def test_csv_export(tmp_path, demo_traj):
    demo, traj = demo_traj
    p = export_csv(traj, tmp_path / "t.csv")
    lines = p.read_text().splitlines()
    assert lines[0].startswith("t [s],x [m],y [m],z [m],xd [m/s]")
    assert len(lines) == traj.n_samples + 1
    data = np.loadtxt(p, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], traj.t, atol=1e-9)
    np.testing.assert_allclose(data[:, 1:4], traj.x, rtol=1e-11)
    np.testing.assert_allclose(data[:, 16:19], traj.qdd, rtol=1e-11, atol=1e-300)
    d = np.loadtxt(export_csv(demo, tmp_path / "d.csv"), delimiter=",", skiprows=1)
    np.testing.assert_array_equal(d[:, 1:4], demo.ticks)
    with pytest.raises(InputError, match="takes a Demonstration, a Trajectory or a RunLog"):
        export_csv({"t": 1}, tmp_path / "x.csv")


# ------------------------------------------------------------------ recorder and journal
def _feed(rec, demo, n=None):
    for i in range(demo.n_samples if n is None else n):
        rec.append(float(demo.t[i]), demo.ticks[i], int(demo.buttons[i]))


def test_recorder_writes_the_demonstration_and_removes_the_journal(tmp_path, demo_traj):
    demo, _ = demo_traj
    target = tmp_path / "rec.h5"
    rec = DemonstrationRecorder(target, {"device": "test", "notes": "n"})
    assert journal_path_for(target).exists()
    _feed(rec, demo)
    out = rec.close()
    assert not journal_path_for(target).exists()
    assert out.meta["device"] == "test"
    back = load_demonstration(target)
    np.testing.assert_array_equal(back.ticks, demo.ticks)
    np.testing.assert_allclose(back.x, demo.x, atol=1e-9)
    assert rec.close() is out  # idempotent
    with pytest.raises(InputError, match="closed"):
        rec.append(99.0, (0, 0, 0))


def test_recorder_journal_keeps_flushed_samples(tmp_path, demo_traj):
    demo, _ = demo_traj
    target = tmp_path / "rec.h5"
    rec = DemonstrationRecorder(target, {"device": "test"}, flush_samples=50, flush_interval=3600)
    _feed(rec, demo, 120)
    # the live recorder holds the journal's lock: recovering it now is refused
    with pytest.raises(TrajectoryFileError, match="still writing to this journal"):
        recover_recording(rec.journal_path)
    snap = tmp_path / "snap.journal"  # what a crash right now would leave
    shutil.copyfile(rec.journal_path, snap)
    got = recover_recording(snap)
    assert got.n_samples == 100  # two flushes of 50; 20 still in memory
    np.testing.assert_array_equal(got.ticks, demo.ticks[:100])
    assert "recovered" in got.meta["notes"] and got.meta["recovered_from"] == str(snap)
    rec.flush()
    shutil.copyfile(rec.journal_path, snap)
    assert recover_recording(snap).n_samples == 120
    # a partly written record (death mid-write) is dropped
    with open(snap, "ab") as fh:
        fh.write(b"\x01\x02\x03")
    assert recover_recording(snap).n_samples == 120
    rec.discard()
    assert not rec.journal_path.exists() and not target.exists()


def test_recorder_survives_a_hard_crash(tmp_path):
    # flushes every 50 samples only: with the default 50 ms flush too, a pause of 50 ms between
    # two appends (a loaded machine) flushed off the 50-sample grid, and the crash after sample
    # 1000 then lost the samples since the last flush (987 of 1000 recovered)
    target = tmp_path / "crash.h5"
    code = textwrap.dedent(f"""
        import os
        from falconlfd.storage import DemonstrationRecorder
        rec = DemonstrationRecorder({str(target)!r}, {{"device": "crash test"}}, flush_samples=50,
                                    flush_interval=3600)
        for i in range(1000):
            rec.append(i * 1e-3, (10 + i // 10, -5, 3), 0)
        os._exit(1)   # no close, no cleanup, no atexit: as if killed
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=120)
    assert r.returncode == 1, r.stderr.decode()
    assert not target.exists()
    demo = recover_recording(journal_path_for(target))
    assert demo.n_samples == 1000 and demo.meta["device"] == "crash test"
    np.testing.assert_array_equal(demo.ticks[-1], (109, -5, 3))


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_recorder_context_manager_closes_on_exceptions(tmp_path, demo_traj, exc):
    demo, _ = demo_traj
    target = tmp_path / "cm.h5"
    with pytest.raises(type(exc)), DemonstrationRecorder(target) as rec:
        _feed(rec, demo, 300)
        raise exc
    assert load_demonstration(target).n_samples == 300
    assert not journal_path_for(target).exists()


def test_recorder_context_manager_keeps_the_journal_when_closing_fails(tmp_path):
    target = tmp_path / "bad.h5"
    with pytest.raises(RuntimeError, match="unplugged") as info, DemonstrationRecorder(target) as rec:
        rec.append(0.0, (0, 0, 0))  # one sample: a demonstration needs two
        raise RuntimeError("unplugged")
    assert journal_path_for(target).exists() and not target.exists()
    assert any("falconlfd recover" in n for n in info.value.__notes__)


def test_recorder_refuses_bad_input_and_old_journals(tmp_path):
    target = tmp_path / "r.h5"
    rec = DemonstrationRecorder(target)
    rec.append(0.0, (1, 2, 3), 1)
    with pytest.raises(InputError, match="sample times must increase"):
        rec.append(0.0, (1, 2, 3))
    with pytest.raises(InputError, match="sample times must increase"):
        rec.append(float("nan"), (1, 2, 3))
    with pytest.raises(InputError, match="bad sample"):
        rec.append(1.0, (1, 2))
    with pytest.raises(InputError, match="bad sample"):
        rec.append(1.0, (1, 2, 3), 300)
    with pytest.raises(TrajectoryFileError, match="an unfinished recording is here"):
        DemonstrationRecorder(target)
    rec.discard()
    with pytest.raises(InputError, match="discarded"):
        rec.close()
    empty = DemonstrationRecorder(target)
    with pytest.raises(InputError, match="no samples were recorded"):
        empty.close()
    assert not journal_path_for(target).exists()
    with pytest.raises(TrajectoryFileError, match="directory"):
        DemonstrationRecorder(tmp_path / "no" / "r.h5")
    with pytest.raises(InputError, match="flush_samples"):
        DemonstrationRecorder(tmp_path / "z.h5", flush_samples=0)


def test_recover_errors(tmp_path):
    with pytest.raises(TrajectoryFileError, match="no such journal"):
        recover_recording(tmp_path / "none.journal")
    (tmp_path / "bad.journal").write_bytes(b"not a journal at all")
    with pytest.raises(TrajectoryFileError, match="bad magic"):
        recover_recording(tmp_path / "bad.journal")
    rec = DemonstrationRecorder(tmp_path / "e.h5")
    shutil.copyfile(rec.journal_path, tmp_path / "copy.journal")
    with pytest.raises(TrajectoryFileError, match="no complete sample"):
        recover_recording(tmp_path / "copy.journal")
    rec.discard()
