"""The task library: SQLite with WAL, migrations, recoverable removal, task sets, CLI."""

from __future__ import annotations

import json
import multiprocessing as mp
import sqlite3
import zipfile

import numpy as np
import pytest

from falconlfd.cli import main
from falconlfd.library import (
    APPLICATION_ID,
    DB_NAME,
    SCHEMA_VERSION,
    LibraryError,
    Segment,
    TaskLibrary,
    _migrate_1,
)
from falconlfd.storage import save_trajectory
from falconlfd.trajectory import minimum_jerk_trajectory


@pytest.fixture()
def traj_file(tmp_path):
    traj = minimum_jerk_trajectory((0.0, 0.0, 0.11), (0.02, 0.01, 0.12), 1.0, rate=200.0)
    return save_trajectory(traj, tmp_path / "reach.h5")


def test_add_list_show_rename_remove_restore(tmp_path, traj_file):
    with TaskLibrary(tmp_path / "lib", create=True, author="ana") as lib:
        t = lib.add("reach", traj_file, toy_name="duck", toy_grams=40, notes="left side",
                    segments=[Segment("go", 0.0, 0.5), Segment("back", 0.5, 1.0)])
        assert t.toy_grams == 40 and t.author == "ana" and [s.name for s in t.segments] == ["go", "back"]
        assert np.isclose(t.load_trajectory().duration, 1.0)
        assert lib.schema_version == SCHEMA_VERSION
        with pytest.raises(LibraryError, match="exists already"):
            lib.add("reach", traj_file)
        lib.rename("reach", "reach left")
        assert lib.names() == ["reach left"]
        lib.remove("reach left")
        assert lib.names() == [] and [r.name for r in lib.tasks(removed=True)] == ["reach left"]
        assert lib.get  # removed tasks keep their files
        assert lib.tasks(removed=True)[0].trajectory_path.is_file()
        with pytest.raises(LibraryError, match="no task 'reach left'"):
            lib.get("reach left")
        lib.restore("reach left")
        assert lib.names() == ["reach left"]
        assert lib.check() == []
        assert [h["action"] for h in lib.history()] == ["add", "rename", "remove", "restore"]


def test_bad_inputs_are_clear_errors(tmp_path, traj_file):
    with TaskLibrary(tmp_path / "lib", create=True) as lib:
        with pytest.raises(LibraryError, match=r"segment 'x'.*must satisfy"):
            lib.add("a", traj_file, segments=[Segment("x", 0.5, 3.0)])
        with pytest.raises(LibraryError, match="task name is empty"):
            lib.add("  ", traj_file)
        bogus = tmp_path / "bogus.h5"
        bogus.write_bytes(b"not hdf5")
        with pytest.raises(Exception, match=r"bogus\.h5: not a readable HDF5"):
            lib.add("b", bogus)
        assert lib.names() == [] and lib.check() == []
    with pytest.raises(LibraryError, match="no task library here"):
        TaskLibrary(tmp_path / "nowhere")
    (tmp_path / "file").write_text("x")
    with pytest.raises(LibraryError, match="is a file"):
        TaskLibrary(tmp_path / "file")


def test_foreign_and_damaged_databases(tmp_path):
    d = tmp_path / "foreign"
    d.mkdir()
    db = sqlite3.connect(d / DB_NAME)
    db.execute("PRAGMA application_id = 1234")
    db.execute("CREATE TABLE x (a)")
    db.commit()
    db.close()
    with pytest.raises(LibraryError, match="another program"):
        TaskLibrary(d)
    g = tmp_path / "garbage"
    g.mkdir()
    (g / DB_NAME).write_bytes(b"hello, not sqlite at all" * 10)
    with pytest.raises(LibraryError, match="not an SQLite database"):
        TaskLibrary(g)
    n = tmp_path / "newer"
    n.mkdir()
    db = sqlite3.connect(n / DB_NAME)
    db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.execute("CREATE TABLE x (a)")
    db.commit()
    db.close()
    with pytest.raises(LibraryError, match="newer than this falconlfd"):
        TaskLibrary(n)


def test_migration_from_version_1(tmp_path, traj_file):
    d = tmp_path / "old"
    d.mkdir()
    (d / "files").mkdir()
    db = sqlite3.connect(d / DB_NAME, isolation_level=None)
    db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    _migrate_1(db)
    db.execute("INSERT INTO tasks (uid, name, trajectory, created, modified, duration) "
               "VALUES ('u1', 'old task', 'u1.traj.h5', 'then', 'then', 1.0)")
    db.execute("PRAGMA user_version = 1")
    db.close()
    (d / "files" / "u1.traj.h5").write_bytes(traj_file.read_bytes())
    with TaskLibrary(d) as lib:
        assert lib.schema_version == SCHEMA_VERSION
        assert lib.names() == ["old task"]
        lib.rename("old task", "kept")  # the new history table exists
        assert lib.history()[-1]["action"] == "rename"


def test_export_import_round_trip_and_bad_sets(tmp_path, traj_file):
    with TaskLibrary(tmp_path / "a", create=True) as a:
        a.add("one", traj_file, toy_name="ball", toy_grams=12.5, segments=[Segment("s", 0.1, 0.9)])
        a.add("two", traj_file, notes="n")
        out = a.export(tmp_path / "set.tasks.zip")
        with pytest.raises(LibraryError, match="exists already"):
            a.export(tmp_path / "set.tasks.zip")
    with TaskLibrary(tmp_path / "b", create=True) as b:
        got = b.import_set(out)
        assert sorted(t.name for t in got) == ["one", "two"]
        one = b.get("one")
        assert one.toy_name == "ball" and one.toy_grams == 12.5 and one.segments == (Segment("s", 0.1, 0.9),)
        with pytest.raises(LibraryError, match="exist already"):
            b.import_set(out)
        b.import_set(out, replace=True)
        assert sorted(t.name for t in b.tasks(removed=True)) == ["one", "two"]
    z = tmp_path / "foreign.zip"
    with zipfile.ZipFile(z, "w") as f:
        f.writestr("taskset.json", json.dumps({"format": "other", "version": 1, "tasks": []}))
    with TaskLibrary(tmp_path / "b") as b, pytest.raises(LibraryError, match="does not say format"):
        b.import_set(z)
    (tmp_path / "x.zip").write_text("nope")
    with TaskLibrary(tmp_path / "b") as b, pytest.raises(LibraryError, match="not a task-set file"):
        b.import_set(tmp_path / "x.zip")


def _writer(path, traj, n, tag):
    with TaskLibrary(path, author=tag) as lib:
        for i in range(n):
            lib.add(f"{tag}{i}", traj)


def test_concurrent_writers_and_a_reader(tmp_path, traj_file):
    path = tmp_path / "lib"
    TaskLibrary(path, create=True).close()
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_writer, args=(path, traj_file, 5, tag)) for tag in ("p", "q")]
    for p in procs:
        p.start()
    with TaskLibrary(path) as reader:  # a play session reading while helpers edit
        seen = [len(reader.names()) for _ in range(20)]
    for p in procs:
        p.join(300)  # a spawned interpreter importing numpy and h5py on a loaded machine: generous
        assert p.exitcode == 0
    assert seen == sorted(seen)
    with TaskLibrary(path) as lib:
        assert len(lib.names()) == 10 and lib.check() == []


def test_cli_add_warns_of_a_toy_above_the_payload_range(tmp_path, traj_file, capsys):
    """A 900 g toy was added without a word, and playing the task ended in a safety stop (the
    grip sagged away under the weight): the helper is told when adding it."""
    lib = str(tmp_path / "lib")
    assert main(["tasks", lib, "add", "light", str(traj_file), "--toy-grams", "30"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main(["tasks", lib, "add", "heavy", str(traj_file), "--toy-grams", "900"]) == 0
    err = capsys.readouterr().err
    assert "warning: a 900 g toy is above what the Falcon can carry along 'heavy' (up to " in err


def test_cli(tmp_path, traj_file, capsys):
    lib = str(tmp_path / "lib")
    assert main(["tasks", lib, "add", "reach", str(traj_file), "--toy", "duck", "--toy-grams", "30",
                 "--segment", "go:0-0.5"]) == 0
    assert main(["tasks", lib, "list"]) == 0
    assert "reach" in capsys.readouterr().out
    assert main(["tasks", lib, "show", "reach", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["toy_grams"] == 30 and d["segments"][0]["name"] == "go"
    assert main(["tasks", lib, "rename", "reach", "grab"]) == 0
    assert main(["tasks", lib, "remove", "grab"]) == 0
    assert main(["tasks", lib, "list", "--removed"]) == 0
    assert "grab" in capsys.readouterr().out
    assert main(["tasks", lib, "restore", "grab"]) == 0
    assert main(["tasks", lib, "export", str(tmp_path / "s.zip")]) == 0
    assert main(["tasks", str(tmp_path / "lib2"), "import", str(tmp_path / "s.zip")]) == 0
    assert main(["tasks", lib, "show", "nope"]) == 2
    assert "no task 'nope'" in capsys.readouterr().err
    assert main(["tasks", lib, "export", str(tmp_path / "s.zip")]) == 2
    assert main(["tasks", str(tmp_path / "missing"), "list"]) == 2
    assert main(["tasks", lib, "add", "x", str(traj_file), "--segment", "bad"]) == 2


def test_a_crash_mid_add_loses_nothing_committed(tmp_path, traj_file):
    import subprocess
    import sys
    import textwrap

    path = tmp_path / "lib"
    with TaskLibrary(path, create=True) as lib:
        lib.add("kept", traj_file)
    code = textwrap.dedent(f"""
        import os
        from falconlfd.library import TaskLibrary
        lib = TaskLibrary({str(path)!r})
        def crash(*a, **k):
            os._exit(3)  # killed inside the transaction: after the INSERT, before the COMMIT
        lib._history = crash
        lib.add("lost", {str(traj_file)!r})
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 3, r.stderr
    with TaskLibrary(path) as lib:
        assert lib.names() == ["kept"]
        assert lib.get("kept").load_trajectory().duration > 0
        problems = lib.check()
        assert len(problems) == 1 and "belongs to no task" in problems[0]
        lib.add("lost", traj_file)  # the name is free: nothing half-added


def test_a_session_plays_one_segment_by_its_item_name(tmp_path, traj_file):
    # `play LIB reach/back`: the item's name as the session lists it, that segment alone
    from falconlfd.errors import InputError
    from falconlfd.play.session import load_items

    with TaskLibrary(tmp_path / "lib", create=True) as lib:
        lib.add("reach", traj_file, segments=[Segment("go", 0.0, 0.5), Segment("back", 0.5, 1.0)])
        lib.add("a/b", traj_file)  # a task's own name may hold "/": it comes first
        assert [i.name for i in load_items(lib, ["reach"])] == ["reach/go", "reach/back"]
        (back,) = load_items(lib, ["reach/back"])
        assert (back.name, back.segment, back.t0, back.t1) == ("reach/back", "back", 0.5, 1.0)
        assert [i.name for i in load_items(lib, ["a/b"])] == ["a/b"]
        with pytest.raises(InputError, match=r"task 'reach' has no segment 'up' \(segments: go, back\)"):
            load_items(lib, ["reach/up"])
        with pytest.raises(LibraryError, match="no task 'nope/x'"):
            load_items(lib, ["nope/x"])
