"""Play mode: a :class:`~falconlfd.play.PlaySession` run by the station, read for the page.

The app is a client of the session API, as the CLI is: it builds the session, starts it,
subscribes to what it publishes (switch presses with their decisions, task starts and
ends, the state ten times a second) and calls its actions (press, release, stop, close).
The live trace comes from the run log of the task under way, which the loop fills
(the same preallocated buffer the session log streams from); between tasks the robot holds
still and the published state gives its position.

After the session, the summary per task (triggered, completed, stopped, tracking error,
toy estimate) is computed from the session log's run rows.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import pathlib
import threading
from typing import Any

import numpy as np

from ..errors import InputError
from ..library import SESSIONS_DIR
from ._live import LogReader, grams_estimate
from ._station import Activity

__all__ = ["PlayActivity", "INPUTS", "play_options", "task_summary"]

#: Inputs the page offers: value, label, what the detail field holds (None: nothing).
INPUTS = (
    ("page", "On-screen switch (this page)", None),
    ("evdev", "USB switch interface (keyboard or joystick device)", "device path or name"),
    ("joystick", "Joystick buttons", "joystick number (0, 1, ...)"),
    ("lsl", "BCI or other program (LSL markers)", "LSL stream name"),
    ("script", "Scripted presses (CSV file on the server)", "file path"),
)
MODE_LABELS = {"momentary": "Momentary (hold to run)", "latched": "Latched (press on, press off)",
               "timed": "Timed (one press runs it to the end)", "scan": "Scanning (one switch)",
               "step-scan": "Step scanning (two switches)"}


def play_options() -> dict[str, Any]:
    from ..play import MODES

    return {"inputs": [{"value": v, "label": label, "argument": arg} for v, label, arg in INPUTS],
            "modes": [{"value": m, "label": MODE_LABELS.get(m, m)} for m in MODES]}


def _input_spec(kind: str, arg: str | None) -> list[str]:
    kinds = [v for v, _, _ in INPUTS]
    if kind not in kinds:
        raise InputError(f"input must be one of {', '.join(kinds)}, got {kind!r}")
    if kind == "page":
        return []
    if kind == "joystick":
        return [f"joystick:{arg}" if arg else "joystick"]
    if not arg:
        raise InputError(f"the {kind} input needs its {dict((v, a) for v, _, a in INPUTS)[kind]}")
    return [f"{kind}:{arg}"]


def _path_json(traj, t0: float, t1: float, points: int = 300) -> dict[str, Any]:
    t = np.linspace(t0, t1, points)
    x = traj.sample(t)[0]
    return {"t": t.round(4).tolist(), "x": (x * 1e3).round(2).tolist()}


def task_summary(log_path, nominal_mass: float) -> list[dict[str, Any]]:
    """Per task of a session log: times triggered, completed, stopped, the tracking error
    (RMS of |x - x_d| over its trajectory rows, mm) and the toy estimate at the end of its
    last run (g, :func:`~._live.grams_estimate`)."""
    from ..loop import RunLog
    from ..play import load_session_log

    d = load_session_log(log_path, runs=True)
    runs = d.get("runs") or {}
    number = runs.get("number", np.zeros(0, dtype=int))
    out: dict[str, dict[str, Any]] = {}
    for t in d["tasks"]:
        name = t["item"] or t["task"]
        row = out.setdefault(name, {"name": name, "triggered": 0, "completed": 0, "stopped": 0,
                                    "_sq": 0.0, "_n": 0, "toy_grams": None})
        row["triggered"] += 1
        row["completed" if t["completed"] else "stopped"] += 1
        sel = number == t["number"]
        if sel.any():
            e = runs["e"][sel]
            phase = runs["phase"][sel]
            on = (phase == 1) & np.all(np.isfinite(e), axis=1)
            if on.any():
                row["_sq"] += float(np.sum(np.sum(e[on] ** 2, axis=1)))
                row["_n"] += int(on.sum())
            log = RunLog(int(sel.sum()), 0.001, True)
            log.m_hat[:] = runs["m_hat"][sel]
            g, _ = grams_estimate(log, int(sel.sum()), nominal_mass)
            row["toy_grams"] = g
    rows = []
    for row in out.values():
        n = row.pop("_n")
        sq = row.pop("_sq")
        row["tracking_error_mm"] = math.sqrt(sq / n) * 1e3 if n else None
        rows.append(row)
    return rows


class PlayActivity(Activity):
    """A play session on the station's device (see the module docstring)."""

    kind = "play"

    def __init__(self, station, *, tasks: list[str], input_kind: str, input_arg: str | None, mode: str,
                 filters: dict[str, float] | None = None, stop_switches=()) -> None:
        from ..play import PlaySession
        from ..play.filters import FilterSettings
        from ..safety import SafetyLimits

        super().__init__(station)
        if not tasks:
            raise InputError("choose at least one task for the session")
        f = dict(filters or {})
        unknown = set(f) - {"acceptance", "release", "debounce", "refractory"}
        if unknown:
            raise InputError(f"unknown filter(s) {', '.join(sorted(unknown))}: expected acceptance, release, "
                             "debounce, refractory (s)")
        switch = FilterSettings(acceptance=float(f.get("acceptance", 0.0)),
                                lockout=float(f.get("release", 0.0)), debounce=float(f.get("debounce", 0.0)))
        bci = FilterSettings(refractory=float(f.get("refractory", 1.5)))
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        log_dir = pathlib.Path(station.library_path) / SESSIONS_DIR / stamp
        i = 1
        while log_dir.exists():
            i += 1
            log_dir = log_dir.with_name(f"{stamp}-{i}")
        self.input = input_kind
        self.mode = mode
        dev = station.device
        self.session = PlaySession(station.library, tasks, device=dev.kind, realtime=True, mode=mode,
                                   inputs=_input_spec(input_kind, input_arg), filters=switch, bci_filters=bci,
                                   stop_switches=stop_switches, log_dir=log_dir, write_json=True,
                                   seed=dev.seed, serial=dev.serial, firmware=dev.firmware,
                                   safety=SafetyLimits(watchdog=station.watchdog,
                                                       heartbeat=dev.kind == "usb"))
        self.log_dir = log_dir
        self.paths = {it.name: _path_json(it.trajectory, it.t0, it.t1) for it in self.session.items}
        self.snapshot: dict[str, Any] = {"status": "starting"}
        self.summary: dict[str, Any] | None = None
        self.per_task: list[dict[str, Any]] | None = None
        self._events: list[dict[str, Any]] = []
        self._events_lock = threading.Lock()
        self._current: str | None = None
        self._last_x = None
        self._sub = None

    # ---- the thread ------------------------------------------------------------------------
    def run(self) -> None:
        s = self.session
        s.start()
        self._sub = s.subscribe(1024)
        self.status = "running"
        self.station._changed()
        for msg in self._sub:
            self._take(msg)
        self.summary = s.summary()
        if self.summary.get("log"):
            with contextlib.suppress(Exception):
                self.per_task = task_summary(self.summary["log"], self.station.nominal_mass)
        if s.error is not None:
            self.status = "failed"
            self.message = f"the session stopped: {s.error}"
        self.station._changed()

    def _event(self, ev: dict[str, Any]) -> None:
        with self._events_lock:
            self._events.append(ev)
            del self._events[:-500]

    def take_events(self) -> list[dict[str, Any]]:
        with self._events_lock:
            out, self._events = self._events, []
        return out

    def _take(self, msg: dict[str, Any]) -> None:
        kind = msg.get("type")
        if kind == "state":
            self.snapshot = msg
            return
        t = msg.get("t", 0.0)
        if kind == "event":
            what = msg["kind"] if not msg.get("switch") else f"switch {msg['switch']} {msg['kind']}"
            verdict = "accepted" if msg["accepted"] else "filtered"
            self._event({"kind": "input", "accepted": bool(msg["accepted"]), "t": t,
                         "text": f"{t:7.2f} s  {what} from {msg['source']}: {verdict}, {msg['reason']}",
                         "reason": msg["reason"], "switch": msg.get("switch"), "event": msg["kind"]})
        elif kind == "task_start":
            self._current = msg["item"]
            self._event({"kind": "task", "t": t, "text": f"{t:7.2f} s  start {msg['item']} ({msg['cause']})",
                         "state": "moving", "task_path": self.paths.get(msg["item"])})
        elif kind == "task_end":
            word = "completed" if msg["completed"] else f"stopped: {msg['cause']}"
            self._event({"kind": "task", "t": msg.get("t_end", t),
                         "text": f"{msg.get('t_end', t):7.2f} s  {msg['item']} {word}", "state": "ready"})
        elif kind == "highlight":
            if msg.get("name"):
                self._event({"kind": "task", "t": t, "text": f"{t:7.2f} s  highlighted: {msg['name']}",
                             "state": "scanning", "task_path": self.paths.get(msg["name"])})
        elif kind == "safety":
            self._event({"kind": "task", "t": t, "text": f"{t:7.2f} s  safety stop: {msg['message']}",
                         "state": "stopped"})
        elif kind == "ended":
            self._event({"kind": "task", "t": msg.get("duration") or 0.0,
                         "text": f"session ended ({msg.get('end_cause')})", "state": "stopped"})

    # ---- actions ---------------------------------------------------------------------------
    def stop(self) -> None:
        """The helper's stop: the running task ramps to rest (the session goes on)."""
        if self.session.running:
            self.session.stop()

    def end(self) -> None:
        """End the session (a running task is stopped first); returns at once."""
        if self.session.running:
            self.session.end("ended by the helper")

    # ---- the live view ---------------------------------------------------------------------
    def state_name(self) -> str:
        snap = self.snapshot
        status = snap.get("status", "starting")
        if status in ("paused", "stopping"):
            return "stopped"
        if status == "ready" and snap.get("mode") in ("scan", "step-scan") and snap.get("highlighted"):
            return "scanning"
        if status == "ended":
            return "stopped"
        return status

    def frame(self) -> dict[str, Any] | None:
        """New points of the task under way (its run log), else the held position."""
        log = self.session.current_run_log()
        out = None
        if log is not None:
            if self.reader is None or self.reader.log is not log:
                self.reader = LogReader(log, self.station.nominal_mass, time_column="wall")
                self.log = log
            out = self.reader.frame()
        snap = self.snapshot
        if out is None:  # between tasks the robot holds: its position, no trace point (the
            x = snap.get("x_mm")  # published state's clock is not the task logs' wall clock)
            if x is None:
                return None
            out = {"t": [], "x": [], "phase": [], "point": x, "loop": None,
                   "now": self._now_from_snapshot(snap)}
        elif out.get("now") and out["now"].get("grams") is None:
            out["now"].update(self._now_from_snapshot(snap))
        out["play"] = {"state": self.state_name(), "item": snap.get("item"), "progress": snap.get("progress"),
                       "next_item": snap.get("next_item"), "highlighted": snap.get("highlighted"),
                       "counts": {k: snap.get(k) for k in ("started", "completed", "stopped", "accepted",
                                                           "filtered")}}
        return out

    def _now_from_snapshot(self, snap) -> dict[str, Any]:
        from ..units import GRAMS_PER_MASS_UNIT

        m = snap.get("m_hat")
        grams = None if m is None or m != m else (float(m) - self.station.nominal_mass) * GRAMS_PER_MASS_UNIT
        reader = self.reader
        sd = None
        if reader is not None:
            g, sd = grams_estimate(reader.log, int(reader.log.n), self.station.nominal_mass)
            if g is not None and grams is None:
                grams = g
        return {"grams": grams, "grams_sd": sd if sd is not None else 0.0, "gamma_hat": snap.get("gamma_hat"),
                "t": snap.get("t")}

    def to_json(self) -> dict[str, Any]:
        out = super().to_json()
        log = self.log_dir / "session.h5"
        out["play"] = {"state": self.state_name(), "input": self.input, "mode": self.mode,
                       "items": [it.name for it in self.session.items],
                       "task_path": self.paths.get(self.snapshot.get("item") or "") or
                       next(iter(self.paths.values()), None),
                       "log": str(log) if log.exists() else None,
                       "summary": None if self.summary is None else
                       {"tasks": self.per_task or [], "session": self.summary}}
        return out
