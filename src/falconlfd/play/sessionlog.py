"""The session log: one HDF5 file written as the session goes, readable after a crash.

The file is opened in HDF5's single-writer/multiple-reader mode (SWMR, ``libver
"latest"``): every table is a resizable dataset created at the start, appended to and
flushed after each batch, so a reader (``falconlfd show``, the helper's app) can follow a
running session, and a crash or a pulled plug leaves every flushed row readable. Readers
open it with ``swmr=True`` (:func:`load_session_log` does).

Layout (root attribute ``format = "falconlfd.session"``, ``version = 1``, ``meta``: the
session's settings as JSON)

``/events``
    Every input event with its decision: ``t`` (event), ``t_decided``, ``source``,
    ``kind``, ``switch``, ``detail``, ``repeat``, ``bci``, ``accepted``, ``reason``.
``/tasks``
    Every task start and its end: ``number``, ``item``, ``task``, ``segment``,
    ``t_start``, ``t_end``, ``completed``, ``cause`` (of the end), ``start_cause``,
    ``gamma_start``, ``gamma_end``, ``toy_g_start``, ``toy_g_end`` (the payload estimate in
    grams of toy at the task's start and end; version 2), ``row_start`` and ``rows`` (its
    rows in ``/runs``).
``/highlights``
    Scan highlights and cues: ``t``, ``item``, ``name``, ``cause``.
``/safety``
    Safety stops and device faults: ``t``, ``kind``, ``message``.
``/runs/<column>``
    The run log of every replay (the columns of :class:`falconlfd.loop.RunLog`, truth
    columns NaN on a device), one after the other; ``/runs/number`` says which task row
    each belongs to.
``/summary``
    The summary as JSON bytes, written when the session ends (empty after a crash: then
    :func:`summarize` rebuilds it from the tables).
"""

from __future__ import annotations

import json
import os
import pathlib
from typing import Any

import numpy as np

from ..errors import InputError
from ..loop.runlog import _COLUMNS, _TRUTH_COLUMNS

__all__ = ["SessionLog", "load_session_log", "summarize", "SESSION_FORMAT"]

SESSION_FORMAT = "falconlfd.session"
_VERSION = 2  # 2: the task table's toy_g_start / toy_g_end

_EVENT_DT = np.dtype([("t", "f8"), ("t_decided", "f8"), ("source", "S64"), ("kind", "S12"), ("switch", "i2"),
                      ("detail", "S64"), ("repeat", "?"), ("bci", "?"), ("accepted", "?"), ("reason", "S96")])
_TASK_DT = np.dtype([("number", "i4"), ("item", "S96"), ("task", "S80"), ("segment", "S80"),
                     ("t_start", "f8"),
                     ("t_end", "f8"), ("completed", "?"), ("cause", "S96"), ("start_cause", "S96"),
                     ("gamma_start", "f8"), ("gamma_end", "f8"), ("toy_g_start", "f8"), ("toy_g_end", "f8"),
                     ("row_start", "i8"), ("rows", "i8")])
_HIGHLIGHT_DT = np.dtype([("t", "f8"), ("item", "i2"), ("name", "S96"), ("cause", "S64")])
_SAFETY_DT = np.dtype([("t", "f8"), ("kind", "S32"), ("message", "S256")])


def _b(text: Any, n: int) -> bytes:
    raw = str("" if text is None else text).encode("utf-8", "replace")
    return raw[:n]


class SessionLog:
    """Writer of a session log (see the module docstring). Not thread safe: one writer thread.

    Parameters
    ----------
    path : path-like
        The file to create (must not exist unless ``force``).
    meta : dict
        The session's settings (JSON-serialisable).
    """

    def __init__(self, path: str | os.PathLike[str], meta: dict, *, force: bool = False) -> None:
        import h5py

        self.path = pathlib.Path(path)
        if self.path.exists() and not force:
            raise InputError(f"{self.path}: exists already (choose another --log directory or use --force)")
        if not self.path.parent.is_dir():
            raise InputError(f"{self.path}: directory {self.path.parent} does not exist")
        f = h5py.File(self.path, "w", libver="latest")
        self._f = f
        f.attrs["format"] = SESSION_FORMAT
        f.attrs["version"] = _VERSION
        f.attrs["meta"] = json.dumps(meta, default=str)
        self._tables = {
            "events": f.create_dataset("events", (0,), maxshape=(None,), dtype=_EVENT_DT, chunks=(256,)),
            "tasks": f.create_dataset("tasks", (0,), maxshape=(None,), dtype=_TASK_DT, chunks=(64,)),
            "highlights": f.create_dataset("highlights", (0,), maxshape=(None,), dtype=_HIGHLIGHT_DT,
                                           chunks=(256,)),
            "safety": f.create_dataset("safety", (0,), maxshape=(None,), dtype=_SAFETY_DT, chunks=(16,)),
        }
        runs = f.create_group("runs")
        self._runs = {}
        for name, (shape, dtype, unit, desc) in (_COLUMNS | _TRUTH_COLUMNS).items():
            ds = runs.create_dataset(name, (0, *shape), maxshape=(None, *shape), dtype=dtype,
                                     chunks=(2048, *shape), compression="gzip", compression_opts=1,
                                     shuffle=True)
            ds.attrs["unit"] = unit
            ds.attrs["description"] = desc
            self._runs[name] = ds
        self._runs["number"] = runs.create_dataset("number", (0,), maxshape=(None,), dtype="i4",
                                                   chunks=(2048,))
        self._summary = f.create_dataset("summary", (0,), maxshape=(None,), dtype="u1", chunks=(4096,))
        f.swmr_mode = True
        self.rows = 0
        self.closed = False

    def _append(self, table: str, rows: list[tuple]) -> None:
        ds = self._tables[table]
        n = ds.shape[0]
        ds.resize((n + len(rows),))
        ds[n:] = np.array(rows, dtype=ds.dtype)

    def events(self, decisions) -> None:
        """Append decisions (:class:`~falconlfd.play.events.Decision`)."""
        rows = []
        for d in decisions:
            e = d.event
            rows.append((e.t, d.t, _b(e.source, 64), _b(e.kind, 12), e.switch, _b(e.detail, 64), e.repeat,
                         e.bci,
                         d.accepted, _b(d.reason, 96)))
        if rows:
            self._append("events", rows)

    def highlight(self, info: dict) -> None:
        self._append("highlights", [(info["t"], info["item"], _b(info["name"], 96), _b(info["cause"], 64))])

    def safety(self, t: float, kind: str, message: str) -> None:
        self._append("safety", [(t, _b(kind, 32), _b(message, 256))])

    def task_started(self, info: dict) -> int:
        """Append a task's row at its start (``cause`` "running"); returns the row index."""
        ds = self._tables["tasks"]
        i = ds.shape[0]
        self._append("tasks", [self._task_row(info, np.nan, False, "running", self.rows, 0)])
        return i

    def run_rows(self, number: int, log, lo: int, hi: int) -> None:
        """Append rows ``lo:hi`` of a task's run log (streamed while it runs)."""
        n = hi - lo
        if n <= 0:
            return
        start = self.rows
        for name, ds in self._runs.items():
            if name == "number":
                data = np.full(n, number, dtype="i4")
            elif name in _TRUTH_COLUMNS and not log.has_truth:
                shape, dtype = _TRUTH_COLUMNS[name][:2]
                data = np.full((n, *shape), np.nan, dtype=dtype)
            else:
                data = getattr(log, name)[lo:hi]
            ds.resize((start + n, *ds.shape[1:]))
            ds[start:start + n] = data
        self.rows += n

    def task_ended(self, index: int, info: dict, row_start: int) -> None:
        """Complete the task's row ``index`` with its end."""
        ds = self._tables["tasks"]
        ds[index] = np.array(self._task_row(info, info["t_end"], bool(info["completed"]), info["cause"],
                                            row_start, self.rows - row_start), dtype=ds.dtype)

    @staticmethod
    def _task_row(info: dict, t_end: float, completed: bool, cause: str, row_start: int, rows: int) -> tuple:
        return (info["number"], _b(info["item"], 96), _b(info["task"], 80), _b(info.get("segment") or "", 80),
                info.get("t_start", info.get("t", np.nan)), t_end, completed, _b(cause, 96),
                _b(info.get("start_cause", info.get("cause")), 96),
                info.get("gamma_start", info.get("gamma_hat", np.nan)),
                info.get("gamma_end", np.nan), info.get("toy_g_start", info.get("payload_g", np.nan)),
                info.get("toy_g_end", np.nan), row_start, rows)

    def flush(self) -> None:
        if not self.closed:
            self._f.flush()

    def close(self, summary: dict | None = None) -> None:
        """Write the summary (if given) and close; idempotent."""
        if self.closed:
            return
        try:
            if summary is not None:
                raw = np.frombuffer(json.dumps(summary, default=str).encode(), dtype="u1")
                self._summary.resize((raw.size,))
                self._summary[:] = raw
            self._f.flush()
        finally:
            self.closed = True
            self._f.close()


def _open(path):
    import h5py

    p = pathlib.Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such session log")
    try:
        f = h5py.File(p, "r", swmr=True, libver="latest")
    except OSError as exc:
        raise InputError(f"{p}: not a readable HDF5 file ({exc})") from None
    if f.attrs.get("format") != SESSION_FORMAT:
        f.close()
        raise InputError(f"{p}: not a falconlfd session log (format attribute is not {SESSION_FORMAT!r})")
    if int(f.attrs.get("version", 0)) > _VERSION:
        f.close()
        raise InputError(f"{p}: session log version {f.attrs.get('version')} is newer than this "
                         "falconlfd reads")
    return f


def _decode(arr: np.ndarray) -> list[dict]:
    out = []
    for row in arr:
        d = {}
        for name in arr.dtype.names:
            v = row[name]
            d[name] = v.decode("utf-8", "replace") if isinstance(v, bytes) else v.item()
        out.append(d)
    return out


def load_session_log(path: str | os.PathLike[str], *, runs: bool = False) -> dict[str, Any]:
    """The tables of a session log as lists of dicts (and with ``runs`` the run columns)."""
    with _open(path) as f:
        out: dict[str, Any] = {"meta": json.loads(f.attrs.get("meta", "{}"))}
        for name in ("events", "tasks", "highlights", "safety"):
            out[name] = _decode(f[name][()])
        raw = bytes(f["summary"][()])
        out["summary"] = json.loads(raw) if raw else None
        if runs:
            out["runs"] = {k: f["runs"][k][()] for k in f["runs"]}
    return out


def summarize(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A summary of a session log, rebuilt from its tables (also after a crash)."""
    d = load_session_log(path)
    tasks = d["tasks"]
    events = d["events"]
    reasons: dict[str, int] = {}
    for e in events:
        if not e["accepted"]:
            reasons[e["reason"]] = reasons.get(e["reason"], 0) + 1
    causes: dict[str, int] = {}
    for t in tasks:
        if not t["completed"]:
            causes[t["cause"]] = causes.get(t["cause"], 0) + 1
    written = d["summary"] or {}
    return {
        "file": str(path), "complete": d["summary"] is not None, "meta": d["meta"],
        "tasks_started": len(tasks), "tasks_completed": sum(1 for t in tasks if t["completed"]),
        "tasks_stopped": sum(1 for t in tasks if not t["completed"]), "stop_causes": causes,
        "events": len(events), "events_accepted": sum(1 for e in events if e["accepted"]),
        "events_filtered": sum(1 for e in events if not e["accepted"]), "filter_reasons": reasons,
        "safety_events": d["safety"], "tasks": tasks,
        "end_cause": written.get("end_cause"), "duration": written.get("duration"),
    }
