"""The task library: a helper's set of tasks in one folder (SQLite plus HDF5 files).

A library is a directory::

    LIB/
      library.db            SQLite (stdlib sqlite3, WAL journal): tasks, segments, history
      files/<uid>.traj.h5   each task's fitted trajectory (the trajectory file format)
      files/<uid>.demo.h5   its source demonstration, when one was given or embedded
      drafts/, sessions/    the helper's app: recordings not yet saved, play session logs

Nothing else belongs there: :meth:`TaskLibrary.check` reports any other entry (a run log
someone wrote into the folder, say), and the command line refuses to write one.

A task has a name (unique among the live tasks), its trajectory, its source
demonstration, the toy it expects (name and grams, both optional), notes, who made it and
when, and optional segments (for example "pick up", "carry", "drop", "return"), each a
time interval of the trajectory that a session can trigger on its own.

Safety of the data
------------------
- Concurrent use: every connection sets ``busy_timeout`` and WAL, writes run in
  ``BEGIN IMMEDIATE`` transactions, so a play session reading the library while a helper
  edits it in another process sees either the old or the new state, never half of one.
- Crash safety: a task's files are written atomically (:func:`falconlfd._io.atomic_path`)
  *before* the row that names them is committed; a crash in between leaves an unnamed
  file (reported by :meth:`TaskLibrary.check`), never a row without its file.
- Removal is recoverable: :meth:`TaskLibrary.remove` marks the task removed (its files
  stay); :meth:`TaskLibrary.restore` brings it back; :meth:`TaskLibrary.purge` deletes.
- Foreign files: a database whose ``application_id`` is not falconlfd's, a newer schema,
  a file that is not SQLite, a directory that is not a library: each a
  :class:`LibraryError` naming the path and what was expected.

Schema and migrations
---------------------
``PRAGMA application_id`` is :data:`APPLICATION_ID` and ``PRAGMA user_version`` the
schema version (:data:`SCHEMA_VERSION`). :data:`_MIGRATIONS` holds one function per
version step; opening an older library migrates it in one transaction.

Task sets (export / import)
---------------------------
:meth:`TaskLibrary.export` writes one zip file (``*.tasks.zip``) holding
``taskset.json`` (format, version, the tasks' fields) and the tasks' HDF5 files; a helper
sends it to another, who imports it with :meth:`TaskLibrary.import_set`.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import getpass
import hashlib
import json
import os
import pathlib
import shutil
import sqlite3
import uuid
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from ._io import atomic_path
from .errors import InputError

__all__ = [
    "TaskLibrary",
    "Task",
    "Segment",
    "LibraryError",
    "SCHEMA_VERSION",
    "APPLICATION_ID",
    "DB_NAME",
    "APP_DIRS",
    "TASKSET_FORMAT",
    "CheckedTask",
    "check_task",
    "check_taskset",
]

#: ``PRAGMA application_id`` of a falconlfd library ("FLFD").
APPLICATION_ID = 0x464C4644
#: Current schema version (``PRAGMA user_version``).
SCHEMA_VERSION = 2
DB_NAME = "library.db"
FILES_DIR = "files"
#: The folders the helper's app keeps in a library's folder: its drafts, its play session logs.
DRAFTS_DIR, SESSIONS_DIR = "drafts", "sessions"
APP_DIRS = (DRAFTS_DIR, SESSIONS_DIR)
#: Every entry a library's folder may hold (the database with SQLite's own files, the task files).
_OWN_ENTRIES = frozenset({DB_NAME, f"{DB_NAME}-wal", f"{DB_NAME}-shm", f"{DB_NAME}-journal", FILES_DIR,
                          *APP_DIRS})
TASKSET_FORMAT = "falconlfd-taskset"
TASKSET_VERSION = 1
_BUSY_TIMEOUT_MS = 10_000
_MAX_NAME = 80


class LibraryError(InputError):
    """A library or task-set file is missing, foreign, damaged or used wrongly."""


@dataclass(frozen=True)
class Segment:
    """A part of a task's trajectory that can be triggered by itself.

    Attributes
    ----------
    name : str
        For example "pick up".
    t0, t1 : float
        Start and end in the trajectory's own time (s), ``t0 < t1``.
    """

    name: str
    t0: float
    t1: float


@dataclass(frozen=True)
class Task:
    """One task of a library (a row and its files).

    Attributes
    ----------
    name : str
    uid : str
        Stable identifier (survives renames, export and import).
    trajectory_path : pathlib.Path
        The fitted trajectory (HDF5).
    demonstration_path : pathlib.Path or None
        The source demonstration (HDF5), if known.
    toy_name : str or None
    toy_grams : float or None
    notes : str
    author : str
    created, modified : str
        ISO 8601 UTC times.
    duration : float
        Trajectory duration (s).
    segments : tuple of Segment
    removed : str or None
        When it was removed (recoverable), None for a live task.
    """

    name: str
    uid: str
    trajectory_path: pathlib.Path
    demonstration_path: pathlib.Path | None
    toy_name: str | None
    toy_grams: float | None
    notes: str
    author: str
    created: str
    modified: str
    duration: float
    segments: tuple[Segment, ...] = field(default_factory=tuple)
    removed: str | None = None

    def load_trajectory(self):
        """The task's :class:`~falconlfd.trajectory.Trajectory` (validated on load)."""
        from .storage import load_trajectory

        return load_trajectory(self.trajectory_path)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (paths as strings)."""
        return {
            "name": self.name, "uid": self.uid, "trajectory": str(self.trajectory_path),
            "demonstration": None if self.demonstration_path is None else str(self.demonstration_path),
            "toy_name": self.toy_name, "toy_grams": self.toy_grams, "notes": self.notes,
            "author": self.author, "created": self.created, "modified": self.modified,
            "duration": self.duration, "removed": self.removed,
            "segments": [{"name": s.name, "t0": s.t0, "t1": s.t1} for s in self.segments],
        }


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _default_author() -> str:
    with contextlib.suppress(Exception):
        return getpass.getuser()
    return "unknown"


def check_name(name: str, what: str = "task name") -> str:
    """A task or segment name, stripped; raises :class:`LibraryError` if empty or too long."""
    if not isinstance(name, str):
        raise LibraryError(f"{what} must be text, got {type(name).__name__}")
    n = name.strip()
    if not n:
        raise LibraryError(f"{what} is empty")
    if len(n) > _MAX_NAME:
        raise LibraryError(f"{what} {n[:20]!r}... is longer than {_MAX_NAME} characters")
    if any(ord(c) < 32 for c in n):
        raise LibraryError(f"{what} {n!r} contains control characters")
    return n


# ------------------------------------------------------------------------------ schema
def _script(db: sqlite3.Connection, sql: str) -> None:
    # executescript would commit the migration's transaction; run statement by statement
    for stmt in sql.split(";"):
        if stmt.strip():
            db.execute(stmt)


def _migrate_1(db: sqlite3.Connection) -> None:
    _script(db, """
        CREATE TABLE tasks (
            id INTEGER PRIMARY KEY,
            uid TEXT NOT NULL UNIQUE,
            name TEXT NOT NULL,
            trajectory TEXT NOT NULL,
            demonstration TEXT,
            toy_name TEXT,
            toy_grams REAL,
            notes TEXT NOT NULL DEFAULT '',
            author TEXT NOT NULL DEFAULT '',
            created TEXT NOT NULL,
            modified TEXT NOT NULL,
            duration REAL NOT NULL,
            removed TEXT
        );
        CREATE UNIQUE INDEX tasks_live_name ON tasks(name) WHERE removed IS NULL;
        CREATE TABLE segments (
            task_id INTEGER NOT NULL REFERENCES tasks(id) ON DELETE CASCADE,
            idx INTEGER NOT NULL,
            name TEXT NOT NULL,
            t0 REAL NOT NULL,
            t1 REAL NOT NULL,
            PRIMARY KEY (task_id, idx)
        );
    """)


def _migrate_2(db: sqlite3.Connection) -> None:
    # version 2: a history of edits (who did what when), and the trajectory's checksum
    _script(db, """
        ALTER TABLE tasks ADD COLUMN sha256 TEXT;
        CREATE TABLE history (
            id INTEGER PRIMARY KEY,
            at TEXT NOT NULL,
            who TEXT NOT NULL,
            action TEXT NOT NULL,
            task_uid TEXT,
            detail TEXT NOT NULL DEFAULT ''
        );
    """)


#: ``_MIGRATIONS[v]`` takes a library from schema version ``v`` to ``v + 1``.
_MIGRATIONS = {0: _migrate_1, 1: _migrate_2}


def _sha256(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _copy_atomic(src: pathlib.Path, dst: pathlib.Path) -> None:
    try:
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):  # said of the library, not of its inner file
            lib = dst.parent.parent
            try:
                free = shutil.disk_usage(lib).free
            except OSError:
                free = 0
            raise LibraryError(f"{lib}: cannot write the library: the file system is full ({free} bytes "
                               f"free, {src.stat().st_size} needed for {src.name}); make room") from None
        raise


# ------------------------------------------------------------------------------ library
@dataclass(frozen=True)
class CheckedTask:
    """A task's inputs read and checked by :func:`check_task`, before any library is touched."""

    name: str
    src: pathlib.Path
    traj: Any
    demo_src: pathlib.Path | None
    embedded: bool
    toy_name: str | None
    toy_grams: float | None
    segments: list


def check_task(name: str, trajectory, *, demonstration=None, toy_name: str | None = None,
               toy_grams: float | None = None, segments=()) -> CheckedTask:
    """Read and check what :meth:`TaskLibrary.add` takes (its name, its files, the toy, the
    segments) without a library: ``tasks LIB add`` checks them before it creates a library,
    so a typo makes none.

    Raises
    ------
    LibraryError, InputError
        As :meth:`TaskLibrary.add`.
    """
    from .storage import file_kind, load_demonstration, load_trajectory

    name = check_name(name)
    src = pathlib.Path(trajectory)
    traj = load_trajectory(src)
    demo_src = None
    embedded = False
    if demonstration is not None:
        demo_src = pathlib.Path(demonstration)
        load_demonstration(demo_src)
    elif file_kind(src) == "trajectory":
        with contextlib.suppress(InputError):
            load_demonstration(src)  # embedded: the trajectory file is its own source
            embedded = True
    if toy_grams is not None:
        try:
            toy_grams = float(toy_grams)
        except (TypeError, ValueError):
            raise LibraryError(f"toy grams must be a number, got {toy_grams!r}") from None
        if not (toy_grams >= 0 and toy_grams < 1e4):
            raise LibraryError(f"toy grams must be between 0 and 10000, got {toy_grams!r}")
    if toy_name is not None:
        toy_name = check_name(toy_name, "toy name")
    segs = _check_segments(segments, float(traj.t[0]), float(traj.t[-1]))
    return CheckedTask(name, src, traj, demo_src, embedded, toy_name, toy_grams, segs)


def _remove_made(made: list[pathlib.Path], path: pathlib.Path) -> None:
    """Remove what a failed creation of the library at ``path`` made: its files, then its
    folders while they are empty (``made`` lists both; a folder is never emptied)."""
    for p in made:
        if not p.is_dir():
            with contextlib.suppress(OSError):
                p.unlink()
    folders = sorted((p for p in made if p.is_dir()), key=lambda p: p.name != FILES_DIR)  # files/ first
    up = [path, *path.parents]
    for p in folders:  # the files folder, then the library folder and those made above it
        chain = [p] if p not in up else up[:up.index(p) + 1]
        for d in ([p] if p.name == FILES_DIR else chain):
            with contextlib.suppress(OSError):
                d.rmdir()


class TaskLibrary:
    """A task library folder (see the module docstring). A context manager.

    Parameters
    ----------
    path : path-like
        The library's folder.
    create : bool
        Create the folder and database if they do not exist (else a missing library is a
        :class:`LibraryError`).
    author : str, optional
        Who is editing (default: the login name); written into new tasks and the history.

    Raises
    ------
    LibraryError
        Not a directory, no library there (and ``create`` False), a foreign or damaged
        database, a schema newer than this falconlfd reads.
    """

    def __init__(self, path: str | os.PathLike[str], *, create: bool = False,
                 author: str | None = None) -> None:
        self.path = pathlib.Path(path)
        self.author = author or _default_author()
        if self.path.exists() and not self.path.is_dir():
            raise LibraryError(f"{self.path}: is a file, not a task library folder")
        db_path = self.path / DB_NAME
        made: list[pathlib.Path] = []  # what a creation made, removed again if it fails
        if not db_path.exists():
            if not create:
                if self.path.is_dir() and any(self.path.iterdir()):
                    raise LibraryError(f"{self.path}: not a task library (no {DB_NAME}); "
                                       "create one with `falconlfd tasks LIB add ...` in an empty folder")
                raise LibraryError(f"{self.path}: no task library here (create one with "
                                   "`falconlfd tasks LIB add NAME TRAJ.h5`)")
            if self.path.is_dir() and any(p.name not in (FILES_DIR,) for p in self.path.iterdir()):
                raise LibraryError(f"{self.path}: folder is not empty and holds no library; "
                                   "choose a new or empty folder")
            missing = self.path
            while not missing.parent.exists() and missing.parent != missing:
                missing = missing.parent
            if not self.path.exists():
                made.append(missing)
            made += [db_path.with_name(db_path.name + sfx) for sfx in ("", "-wal", "-shm")]
        try:
            if made:
                self.path.mkdir(parents=True, exist_ok=True)
            if not (self.path / FILES_DIR).exists():
                made.append(self.path / FILES_DIR)
            (self.path / FILES_DIR).mkdir(exist_ok=True)
            self._db = self._connect(db_path)
        except BaseException:
            if made:  # a library that could not be made leaves nothing behind (a full disk, a signal)
                _remove_made(made, self.path)
            raise
        self._made = made  # empty unless this call created the library

    def discard_if_new(self) -> bool:
        """Close, and remove the library again if this object created it and it holds no task
        (a first ``add`` or ``import`` that failed: a full disk, a bad file, a signal); True if
        it was removed. An existing library, or one holding a task, is only closed."""
        made = getattr(self, "_made", [])
        if not made or self._db is None:
            self.close()
            return False
        n = self._db.execute("SELECT count(*) FROM tasks").fetchone()[0]
        self.close()
        if n:
            return False
        files = self.path / FILES_DIR
        if files in made and files.is_dir():
            shutil.rmtree(files, ignore_errors=True)  # made by this call: at most a partial copy
        _remove_made(made, self.path)
        return True

    # ---- connection and schema ------------------------------------------------------
    def _connect(self, db_path: pathlib.Path) -> sqlite3.Connection:
        if db_path.exists():
            with open(db_path, "rb") as fh:
                head = fh.read(16)
            if head and head != b"SQLite format 3\x00":
                raise LibraryError(f"{db_path}: not an SQLite database (a foreign or damaged file)")
        try:
            db = sqlite3.connect(db_path, timeout=_BUSY_TIMEOUT_MS / 1000, isolation_level=None,
                                 check_same_thread=False)
            db.execute(f"PRAGMA busy_timeout = {_BUSY_TIMEOUT_MS}")
            db.execute("PRAGMA foreign_keys = ON")
            mode = db.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            if str(mode).lower() != "wal":
                raise LibraryError(f"{db_path}: cannot use a write-ahead log here (journal mode {mode})")
            db.execute("PRAGMA synchronous = NORMAL")
            self._migrate(db, db_path)
        except sqlite3.DatabaseError as exc:
            raise LibraryError(f"{db_path}: {_db_problem(exc, db_path)}") from None
        return db

    def _migrate(self, db: sqlite3.Connection, db_path: pathlib.Path) -> None:
        db.execute("BEGIN IMMEDIATE")
        try:
            app_id = db.execute("PRAGMA application_id").fetchone()[0]
            version = db.execute("PRAGMA user_version").fetchone()[0]
            n_tables = db.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
            if app_id == 0 and version == 0 and n_tables == 0:
                db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            elif app_id != APPLICATION_ID:
                raise LibraryError(f"{db_path}: an SQLite database of another program (application_id "
                                   f"{app_id:#x}), not a falconlfd task library")
            if version > SCHEMA_VERSION:
                raise LibraryError(f"{db_path}: schema version {version} is newer than this falconlfd "
                                   f"reads ({SCHEMA_VERSION}); update falconlfd")
            while version < SCHEMA_VERSION:
                _MIGRATIONS[version](db)
                version += 1
                db.execute(f"PRAGMA user_version = {version}")
            db.execute("COMMIT")
        except BaseException:
            if db.in_transaction:
                with contextlib.suppress(sqlite3.Error):
                    db.execute("ROLLBACK")
            raise

    @property
    def schema_version(self) -> int:
        return int(self._db.execute("PRAGMA user_version").fetchone()[0])

    @contextlib.contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        db = self._db
        try:
            db.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as exc:
            if "locked" in str(exc) or "busy" in str(exc):
                raise LibraryError(f"{self.path}: the library is busy (another program holds it: {exc})"
                                   ) from None
            raise LibraryError(f"{self.path}: {_db_problem(exc, self.path / DB_NAME)}") from None
        try:
            yield db
            db.execute("COMMIT")
        except BaseException as exc:
            if db.in_transaction:  # SQLite has already rolled back a COMMIT that failed (a full disk)
                with contextlib.suppress(sqlite3.Error):
                    db.execute("ROLLBACK")
            if isinstance(exc, sqlite3.DatabaseError):
                raise LibraryError(f"{self.path}: {_db_problem(exc, self.path / DB_NAME)}") from None
            raise

    def _history(self, db, action: str, uid: str | None, detail: str = "") -> None:
        db.execute("INSERT INTO history (at, who, action, task_uid, detail) VALUES (?, ?, ?, ?, ?)",
                   (_now(), self.author, action, uid, detail))

    def close(self) -> None:
        """Close the database (idempotent)."""
        db, self._db = getattr(self, "_db", None), None
        if db is not None:
            db.close()

    def __enter__(self) -> TaskLibrary:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"TaskLibrary({str(self.path)!r})"

    # ---- reading ----------------------------------------------------------------------
    def _task(self, row) -> Task:
        (tid, uid, name, traj, demo, toy, grams, notes, author, created, modified, duration, removed) = row
        segs = tuple(Segment(n, t0, t1) for n, t0, t1 in self._db.execute(
            "SELECT name, t0, t1 FROM segments WHERE task_id = ? ORDER BY idx", (tid,)))
        files = self.path / FILES_DIR
        return Task(name=name, uid=uid, trajectory_path=files / traj,
                    demonstration_path=None if demo is None else files / demo, toy_name=toy,
                    toy_grams=grams, notes=notes, author=author, created=created, modified=modified,
                    duration=duration, segments=segs, removed=removed)

    _COLS = ("id, uid, name, trajectory, demonstration, toy_name, toy_grams, notes, author, created, "
             "modified, duration, removed")

    def tasks(self, *, removed: bool = False) -> list[Task]:
        """The live tasks by name (``removed=True``: the removed ones instead)."""
        where = "removed IS NOT NULL" if removed else "removed IS NULL"
        rows = self._db.execute(f"SELECT {self._COLS} FROM tasks WHERE {where} ORDER BY name").fetchall()
        return [self._task(r) for r in rows]

    def names(self) -> list[str]:
        return [t.name for t in self.tasks()]

    def get(self, name: str) -> Task:
        """The live task called ``name``; :class:`LibraryError` (listing the names) if none."""
        row = self._db.execute(f"SELECT {self._COLS} FROM tasks WHERE name = ? AND removed IS NULL",
                               (name,)).fetchone()
        if row is None:
            raise self._missing(name)
        return self._task(row)

    def _missing(self, name: str) -> LibraryError:
        known = ", ".join(self.names()) or "none"
        return LibraryError(f"{self.path}: no task {name!r} (tasks: {known})")

    def __contains__(self, name: str) -> bool:
        return self._db.execute("SELECT 1 FROM tasks WHERE name = ? AND removed IS NULL",
                                (name,)).fetchone() is not None

    def history(self) -> list[dict[str, Any]]:
        """Every edit, oldest first (``at``, ``who``, ``action``, ``task_uid``, ``detail``)."""
        rows = self._db.execute("SELECT at, who, action, task_uid, detail FROM history ORDER BY id")
        return [dict(zip(("at", "who", "action", "task_uid", "detail"), r, strict=True)) for r in rows]

    def check(self) -> list[str]:
        """Problems found: missing or altered files, files no task names, foreign entries in
        the library's folder. Empty when healthy."""
        problems = []
        named = set()
        rows = self._db.execute("SELECT name, trajectory, demonstration, sha256, removed FROM tasks")
        for name, traj, demo, sha, removed in rows:
            label = f"task {name!r}" + (" (removed)" if removed else "")
            for f in (traj, demo):
                if f is None:
                    continue
                named.add(f)
                p = self.path / FILES_DIR / f
                if not p.is_file():
                    problems.append(f"{label}: file {p} is missing")
            p = self.path / FILES_DIR / traj
            if sha and p.is_file() and _sha256(p) != sha:
                problems.append(f"{label}: trajectory file {p} was changed outside the library")
        for p in sorted((self.path / FILES_DIR).iterdir()):
            if p.name not in named and not p.name.startswith("."):
                problems.append(f"file {p} belongs to no task (left by an interrupted add?)")
        for p in sorted(self.path.iterdir()):
            if p.name not in _OWN_ENTRIES and not p.name.startswith("."):
                kind = "folder" if p.is_dir() else "file"
                problems.append(f"{kind} {p} is not part of the library (a foreign {kind}); move it out of "
                                f"{self.path}")
        return problems

    # ---- editing ----------------------------------------------------------------------
    def add(self, name: str, trajectory: str | os.PathLike[str], *, demonstration=None,
            toy_name: str | None = None, toy_grams: float | None = None, notes: str = "",
            segments: list[Segment] | tuple[Segment, ...] = (), author: str | None = None,
            uid: str | None = None, created: str | None = None) -> Task:
        """Add a task from a trajectory file (copied into the library).

        A trajectory file that embeds its demonstration also serves as the source
        demonstration unless ``demonstration`` names another file.

        Raises
        ------
        LibraryError
            Name taken or invalid, grams not a non-negative number, segments outside the
            trajectory's time or overlapping-out-of-order, files not readable trajectories.
        """
        c = check_task(name, trajectory, demonstration=demonstration, toy_name=toy_name, toy_grams=toy_grams,
                       segments=segments)
        name, src, traj, demo_src, embedded = c.name, c.src, c.traj, c.demo_src, c.embedded
        toy_name, toy_grams, segs = c.toy_name, c.toy_grams, c.segments
        if name in self:
            raise LibraryError(f"{self.path}: a task called {name!r} exists already (rename or remove it)")
        uid = uid or uuid.uuid4().hex
        files = self.path / FILES_DIR
        traj_name = f"{uid}.traj.h5"
        demo_name = f"{uid}.demo.h5" if demo_src is not None else (traj_name if embedded else None)
        _copy_atomic(src, files / traj_name)  # files first: a crash leaves a stray file, not a bad row
        if demo_src is not None:
            _copy_atomic(demo_src, files / demo_name)
        now = _now()
        try:
            with self._write() as db:
                if db.execute("SELECT 1 FROM tasks WHERE name = ? AND removed IS NULL", (name,)).fetchone():
                    raise LibraryError(f"{self.path}: a task called {name!r} exists already")
                cur = db.execute(
                    "INSERT INTO tasks (uid, name, trajectory, demonstration, toy_name, toy_grams, notes, "
                    "author, created, modified, duration, sha256) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                    (uid, name, traj_name, demo_name, toy_name, toy_grams, notes or "",
                     author or self.author, created or now, now, float(traj.duration),
                     _sha256(files / traj_name)))
                for i, s in enumerate(segs):
                    db.execute("INSERT INTO segments (task_id, idx, name, t0, t1) VALUES (?,?,?,?,?)",
                               (cur.lastrowid, i, s.name, s.t0, s.t1))
                self._history(db, "add", uid, name)
        except BaseException as exc:
            for f in {traj_name, demo_name}:
                if f is not None:
                    with contextlib.suppress(OSError):
                        (files / f).unlink()
            if isinstance(exc, sqlite3.IntegrityError):
                raise LibraryError(f"{self.path}: cannot add {name!r}: {exc}") from None
            raise
        return self.get(name)

    def rename(self, old: str, new: str) -> Task:
        """Rename a live task (the new name must be free)."""
        new = check_name(new)
        with self._write() as db:
            row = db.execute("SELECT uid FROM tasks WHERE name = ? AND removed IS NULL", (old,)).fetchone()
            if row is None:
                raise self._missing(old)
            if new != old and db.execute("SELECT 1 FROM tasks WHERE name = ? AND removed IS NULL",
                                         (new,)).fetchone():
                raise LibraryError(f"{self.path}: a task called {new!r} exists already")
            db.execute("UPDATE tasks SET name = ?, modified = ? WHERE uid = ?", (new, _now(), row[0]))
            self._history(db, "rename", row[0], f"{old} -> {new}")
        return self.get(new)

    def update(self, name: str, *, toy_name: str | None = None, toy_grams: float | None = None,
               notes: str | None = None, segments: list[Segment] | None = None) -> Task:
        """Change a task's toy, notes or segments (None leaves a field as it is)."""
        task = self.get(name)
        sets, args = [], []
        if toy_name is not None:
            sets.append("toy_name = ?")
            args.append(check_name(toy_name, "toy name") if toy_name else None)
        if toy_grams is not None:
            if not (float(toy_grams) >= 0):
                raise LibraryError(f"toy grams must be a non-negative number, got {toy_grams!r}")
            sets.append("toy_grams = ?")
            args.append(float(toy_grams))
        if notes is not None:
            sets.append("notes = ?")
            args.append(notes)
        segs = None
        if segments is not None:
            traj = task.load_trajectory()
            segs = _check_segments(segments, float(traj.t[0]), float(traj.t[-1]))
        with self._write() as db:
            tid = db.execute("SELECT id FROM tasks WHERE uid = ?", (task.uid,)).fetchone()[0]
            sets.append("modified = ?")
            args.append(_now())
            db.execute(f"UPDATE tasks SET {', '.join(sets)} WHERE id = ?", (*args, tid))
            if segs is not None:
                db.execute("DELETE FROM segments WHERE task_id = ?", (tid,))
                for i, s in enumerate(segs):
                    db.execute("INSERT INTO segments (task_id, idx, name, t0, t1) VALUES (?,?,?,?,?)",
                               (tid, i, s.name, s.t0, s.t1))
            self._history(db, "update", task.uid, ", ".join(s.split(" ")[0] for s in sets))
        return self.get(name)

    def remove(self, name: str) -> Task:
        """Mark a task removed; its files stay, :meth:`restore` brings it back."""
        with self._write() as db:
            row = db.execute("SELECT uid FROM tasks WHERE name = ? AND removed IS NULL", (name,)).fetchone()
            if row is None:
                raise self._missing(name)
            db.execute("UPDATE tasks SET removed = ? WHERE uid = ?", (_now(), row[0]))
            self._history(db, "remove", row[0], name)
        return self._by_uid(row[0])

    def _by_uid(self, uid: str) -> Task:
        row = self._db.execute(f"SELECT {self._COLS} FROM tasks WHERE uid = ?", (uid,)).fetchone()
        return self._task(row)

    def restore(self, name: str, *, as_name: str | None = None) -> Task:
        """Bring back the most recently removed task called ``name`` (optionally renamed)."""
        new = check_name(as_name) if as_name else name
        with self._write() as db:
            row = db.execute("SELECT uid FROM tasks WHERE name = ? AND removed IS NOT NULL "
                             "ORDER BY removed DESC, id DESC LIMIT 1", (name,)).fetchone()
            if row is None:
                raise LibraryError(f"{self.path}: no removed task {name!r}")
            if db.execute("SELECT 1 FROM tasks WHERE name = ? AND removed IS NULL", (new,)).fetchone():
                raise LibraryError(f"{self.path}: a live task called {new!r} exists; restore with another "
                                   "name (--as NAME)")
            db.execute("UPDATE tasks SET removed = NULL, name = ?, modified = ? WHERE uid = ?",
                       (new, _now(), row[0]))
            self._history(db, "restore", row[0], new)
        return self.get(new)

    def purge(self) -> int:
        """Delete the removed tasks and their files for good; returns how many."""
        with self._write() as db:
            rows = db.execute("SELECT uid, trajectory, demonstration FROM tasks WHERE removed IS NOT NULL"
                              ).fetchall()
            db.execute("DELETE FROM tasks WHERE removed IS NOT NULL")
            for uid, _, _ in rows:
                self._history(db, "purge", uid)
        for _, traj, demo in rows:
            for f in (traj, demo):
                if f is not None:
                    with contextlib.suppress(FileNotFoundError):
                        (self.path / FILES_DIR / f).unlink()
        return len(rows)

    # ---- task sets ------------------------------------------------------------------------
    def export(self, out: str | os.PathLike[str], names: list[str] | None = None, *,
               force: bool = False) -> pathlib.Path:
        """Write the tasks ``names`` (default all live ones) as one task-set zip file."""
        out = pathlib.Path(out)
        if out.exists() and not force:
            raise LibraryError(f"{out}: exists already (use --force to overwrite it)")
        if out.resolve().is_relative_to(self.path.resolve()):
            raise LibraryError(f"{out}: write the task set outside the library folder")
        tasks = [self.get(n) for n in names] if names else self.tasks()
        if not tasks:
            raise LibraryError(f"{self.path}: no tasks to export")
        manifest = {"format": TASKSET_FORMAT, "version": TASKSET_VERSION, "exported": _now(),
                    "by": self.author, "tasks": []}
        with atomic_path(out) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for t in tasks:
                d = t.to_dict()
                d["trajectory"] = f"{t.uid}.traj.h5"
                z.write(t.trajectory_path, d["trajectory"])
                if t.demonstration_path == t.trajectory_path:
                    d["demonstration"] = d["trajectory"]  # embedded in the trajectory file
                elif t.demonstration_path is not None:
                    d["demonstration"] = f"{t.uid}.demo.h5"
                    z.write(t.demonstration_path, d["demonstration"])
                d.pop("removed")
                manifest["tasks"].append(d)
            z.writestr("taskset.json", json.dumps(manifest, indent=1))
        return out

    def import_set(self, path: str | os.PathLike[str], *, replace: bool = False) -> list[Task]:
        """Add every task of a task-set file; a name already taken is an error unless
        ``replace`` (the old task is then removed, recoverably). All or nothing."""
        import tempfile

        path = pathlib.Path(path)
        manifest, z = _open_taskset(path)
        with z:
            tasks = manifest["tasks"]
            clash = [t["name"] for t in tasks if t["name"] in self]
            if clash and not replace:
                raise LibraryError(f"{path}: tasks {', '.join(map(repr, clash))} exist already in "
                                   f"{self.path} (rename them, or import with --replace)")
            added: list[str] = []
            with tempfile.TemporaryDirectory(prefix="falconlfd-import-") as tmpdir:
                tmp = pathlib.Path(tmpdir)
                staged = []
                for i, t in enumerate(tasks):
                    traj = tmp / f"{i}.traj.h5"
                    traj.write_bytes(_member(z, path, t["trajectory"]))
                    demo = None
                    if t.get("demonstration") and t["demonstration"] != t["trajectory"]:
                        demo = tmp / f"{i}.demo.h5"
                        demo.write_bytes(_member(z, path, t["demonstration"]))
                    staged.append((t, traj, demo))
                removed = []
                try:
                    for t, traj, demo in staged:
                        if t["name"] in self:
                            self.remove(t["name"])
                            removed.append(t["name"])
                        segs = [Segment(s["name"], float(s["t0"]), float(s["t1"]))
                                for s in t.get("segments", [])]
                        self.add(t["name"], traj, demonstration=demo, toy_name=t.get("toy_name"),
                                 toy_grams=t.get("toy_grams"), notes=t.get("notes", ""), segments=segs,
                                 author=t.get("author") or None, created=t.get("created"))
                        added.append(t["name"])
                except BaseException as exc:
                    for n in added:  # undo: all or nothing
                        with contextlib.suppress(Exception):
                            self.remove(n)
                    self.purge_names(added)
                    for n in removed:
                        with contextlib.suppress(Exception):
                            self.restore(n)
                    if isinstance(exc, InputError) and not isinstance(exc, LibraryError):
                        raise LibraryError(f"{path}: {exc}") from None
                    raise
        return [self.get(n) for n in added]

    def purge_names(self, names: list[str]) -> None:
        """Delete removed tasks with these names for good (used to undo a failed import)."""
        if not names:
            return
        with self._write() as db:
            marks = ",".join("?" * len(names))
            rows = db.execute(f"SELECT trajectory, demonstration FROM tasks WHERE removed IS NOT NULL "
                              f"AND name IN ({marks})", names).fetchall()
            db.execute(f"DELETE FROM tasks WHERE removed IS NOT NULL AND name IN ({marks})", names)
        for traj, demo in rows:
            for f in (traj, demo):
                if f is not None:
                    with contextlib.suppress(FileNotFoundError):
                        (self.path / FILES_DIR / f).unlink()


def _check_segments(segments, t_lo: float, t_hi: float) -> tuple[Segment, ...]:
    out = []
    seen = set()
    for s in segments:
        if not isinstance(s, Segment):
            raise LibraryError(f"segment must be a Segment, got {type(s).__name__}")
        name = check_name(s.name, "segment name")
        if name in seen:
            raise LibraryError(f"segment name {name!r} appears twice")
        seen.add(name)
        t0, t1 = float(s.t0), float(s.t1)
        tol = 1e-9
        if not (t_lo - tol <= t0 < t1 <= t_hi + tol):
            raise LibraryError(f"segment {name!r} ({t0:g}-{t1:g} s) must satisfy {t_lo:g} <= start < end "
                               f"<= {t_hi:g} s (the trajectory's time)")
        out.append(Segment(name, max(t0, t_lo), min(t1, t_hi)))
    return tuple(out)


def parse_segment(text: str) -> Segment:
    """``NAME:T0-T1`` (seconds of the trajectory's time) -> :class:`Segment`."""
    name, sep, span = text.rpartition(":")
    a, dash, b = span.partition("-")
    try:
        if not sep or not dash:
            raise ValueError
        return Segment(check_name(name, "segment name"), float(a), float(b))
    except ValueError:
        raise LibraryError(f"segment {text!r}: expected NAME:START-END in seconds, "
                           "e.g. 'pick up:0-2.5'") from None


def _db_problem(exc: sqlite3.DatabaseError, db_path: pathlib.Path) -> str:
    """What an SQLite error opening a library means to a helper: a full or read-only disk is
    not a damaged library."""
    text = str(exc)
    try:
        free = shutil.disk_usage(db_path.parent).free
    except OSError:
        free = None
    if "disk is full" in text or (free is not None and free < 1 << 20 and (
            "disk I/O error" in text or "rollback" in text)):
        return f"cannot write the library: the file system is full ({free or 0} bytes free); make room"
    if "readonly" in text or "read-only" in text:
        return f"cannot write the library: it is read-only here ({text})"
    return f"damaged or not a falconlfd library ({text})"


def check_taskset(path: str | os.PathLike[str]) -> int:
    """The number of tasks in a task-set file, after the checks of :meth:`TaskLibrary.import_set`
    on its manifest (``tasks LIB import`` runs them before it creates a library)."""
    manifest, z = _open_taskset(pathlib.Path(path))
    z.close()
    return len(manifest["tasks"])


def _open_taskset(path: pathlib.Path):
    if not path.is_file():
        raise LibraryError(f"{path}: no such task-set file")
    try:
        z = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError):
        raise LibraryError(f"{path}: not a task-set file (expected a zip written by "
                           "`falconlfd tasks LIB export`)") from None
    try:
        raw = z.read("taskset.json")
        manifest = json.loads(raw)
    except KeyError:
        z.close()
        raise LibraryError(f"{path}: a zip file without taskset.json, not a falconlfd task set") from None
    except ValueError:
        z.close()
        raise LibraryError(f"{path}: taskset.json is not valid JSON") from None
    problem = None
    if not isinstance(manifest, dict) or manifest.get("format") != TASKSET_FORMAT:
        problem = f"taskset.json does not say format {TASKSET_FORMAT!r}"
    elif not isinstance(manifest.get("version"), int) or manifest["version"] > TASKSET_VERSION:
        problem = (f"task-set version {manifest.get('version')!r} is not supported (this falconlfd reads "
                   f"up to {TASKSET_VERSION})")
    elif not isinstance(manifest.get("tasks"), list) or not all(
            isinstance(t, dict) and isinstance(t.get("name"), str) and isinstance(t.get("trajectory"), str)
            for t in manifest["tasks"]):
        problem = "taskset.json 'tasks' must be a list of objects with 'name' and 'trajectory'"
    else:
        names = [t["name"] for t in manifest["tasks"]]
        if len(set(names)) != len(names):
            problem = "taskset.json names a task twice"
    if problem:
        z.close()
        raise LibraryError(f"{path}: {problem}")
    return manifest, z


def _member(z: zipfile.ZipFile, path: pathlib.Path, name: str) -> bytes:
    if "/" in name or "\\" in name or name.startswith("."):
        raise LibraryError(f"{path}: member name {name!r} is not a plain file name")
    try:
        return z.read(name)
    except KeyError:
        raise LibraryError(f"{path}: taskset.json names {name!r}, which the zip does not hold") from None
