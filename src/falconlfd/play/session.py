"""The play session API: one object the CLI and the helper's app both drive.

::

    from falconlfd.play import PlaySession

    s = PlaySession("kids/ana", ["reach", "drop"], device="sim", mode="momentary",
                    inputs=["evdev:Switch Interface"], log_dir="sessions/today")
    s.start()                      # opens the device and inputs, starts the loop's thread
    sub = s.subscribe()            # a bounded queue of published messages
    s.press(1); s.release(1)       # the app's on-screen switch (same filters and mode)
    s.start_task("drop")           # the helper starts a task (only from rest)
    s.pause(); s.resume(); s.stop()   # stop always stops, whatever the mode
    s.select("drop")               # the next item (scan modes: highlight it)
    s.snapshot()                   # the latest state, a JSON-ready dict
    summary = s.close()            # stop, hold, end; the summary (also summary.json)

Threads. :meth:`PlaySession.start` starts the *loop thread* (the 1 kHz
:func:`~falconlfd.loop.run_program` with the :class:`~falconlfd.play.engine.PlayEngine`)
and the *pump thread*, which takes what the engine produced, writes the session log
(:mod:`~falconlfd.play.sessionlog`), keeps the summary, and publishes messages to every
subscriber. Every method here is safe from any thread and returns at once; actions are
events handed to the engine, which applies the session's rules (filters, mode, motion
only from rest, no queued tasks). Nothing here reaches into the loop.

Published messages (each a dict with ``"type"``; a :class:`Subscription` is a bounded
queue that drops its oldest message when its reader falls behind, counting the drops):

``state``
    :meth:`PlaySession.snapshot` about ten times a second: ``t``, ``status`` ("starting",
    "ready", "moving", "paused", "stopping", "ended"), ``mode``, ``item``, ``next_item``,
    ``highlighted``, ``sigma`` (time scale), ``progress`` (0-1), ``approaching``,
    ``x_mm``, ``gamma_hat``, ``m_hat``, ``payload_g`` (the estimated toy in grams), ``leds``,
    and the counts ``started``, ``completed``, ``stopped``, ``accepted``, ``filtered``.
``event``
    An input event and its decision: ``t``, ``source``, ``kind``, ``switch``,
    ``detail``, ``accepted``, ``reason``.
``task_start`` / ``task_end``
    ``number``, ``item``, ``task``, ``segment``, times, ``cause``, ``completed``,
    ``gamma_start`` / ``gamma_end`` and ``toy_g_start`` / ``toy_g_end`` (the estimated toy in grams).
``highlight``
    ``item`` (index, -1 none), ``name``, ``cause`` (scan modes; a sound cue plays then).
``safety``
    ``kind``, ``message``: the session stopped on a safety stop or a device fault.
``ended``
    The summary (as :meth:`PlaySession.summary`).
"""

from __future__ import annotations

import collections
import contextlib
import json
import math
import os
import pathlib
import threading
import time
from typing import Any

from ..errors import InputError
from ..plant import RealTimePlant
from .engine import Item, PlayEngine, SessionClock
from .events import InputEvent
from .filters import FilterBank, FilterSettings
from .modes import MODES, make_mode

__all__ = ["PlaySession", "Subscription", "DEVICES", "load_items", "RealTime"]

DEVICES = ("sim", "emulated", "usb", "mujoco")


class Subscription:
    """A bounded queue of published messages (drops the oldest when full).

    ``get(timeout)`` returns the next message or None on timeout; iterate to read until
    the session has ended and the queue is empty. ``dropped`` counts lost messages.
    """

    def __init__(self, maxsize: int = 256) -> None:
        self._q: collections.deque[dict] = collections.deque(maxlen=max(int(maxsize), 1))
        self._cv = threading.Condition()
        self.dropped = 0
        self.closed = False

    def _put(self, msg: dict) -> None:
        with self._cv:
            if len(self._q) == self._q.maxlen:
                self.dropped += 1
            self._q.append(msg)
            self._cv.notify_all()

    def _close(self) -> None:
        with self._cv:
            self.closed = True
            self._cv.notify_all()

    def get(self, timeout: float | None = None) -> dict | None:
        with self._cv:
            if not self._q and not self.closed:
                self._cv.wait(timeout)
            return self._q.popleft() if self._q else None

    def __iter__(self):
        while True:
            msg = self.get(0.5)
            if msg is not None:
                yield msg
            elif self.closed:
                return


def load_items(library, names: list[str] | None = None, *, segments: bool = True) -> list[Item]:
    """The items of a session from a :class:`~falconlfd.library.TaskLibrary`: the named tasks
    (default all), each split into its segments when it has them and ``segments``. A name
    may also be ``TASK/SEGMENT`` (the item's name as a session lists it): that segment alone."""
    chosen = [_named(library, n) for n in names] if names else [(t, None) for t in library.tasks()]
    if not chosen:
        raise InputError(f"{library.path}: no tasks to play (add some with `falconlfd tasks LIB add`)")
    items = []
    for task, only in chosen:
        traj = task.load_trajectory()
        if only is not None or (segments and task.segments):
            for seg in task.segments:
                if only is None or seg.name == only:
                    items.append(Item(f"{task.name}/{seg.name}", task.name, traj, seg.t0, seg.t1, seg.name,
                                      task.toy_grams))
        else:
            items.append(Item.whole(task.name, traj, task.toy_grams))
    return items


def _named(library, name: str):
    """``(task, None)`` for a task's name, ``(task, segment)`` for ``TASK/SEGMENT``."""
    if name in library or "/" not in name:
        return library.get(name), None  # a task's own name comes first (names may hold "/")
    task_name, seg = name.rsplit("/", 1)
    if task_name not in library:
        return library.get(name), None  # the library's error, naming the tasks
    task = library.get(task_name)
    known = [s.name for s in task.segments]
    if seg not in known:
        raise InputError(f"{library.path}: task {task_name!r} has no segment {seg!r} "
                         f"(segments: {', '.join(known) or 'none'})")
    return task, seg


class _GuardedLog:
    """The session log for the pump: a write that fails (disk full, file gone) is kept in
    ``failed`` instead of killing the pump; the pump then ends the session (motion stops)."""

    def __init__(self, log) -> None:
        self.log = log
        self.failed: BaseException | None = None
        self.path = log.path

    @property
    def rows(self) -> int:
        return self.log.rows

    def __getattr__(self, name):
        fn = getattr(self.log, name)

        def guarded(*args, **kw):
            if self.failed is not None:
                return 0
            try:
                return fn(*args, **kw)
            except Exception as exc:  # kept and reported: the session ends because of it
                self.failed = exc
                return 0

        return guarded


class _Toy:
    """The simulated payload: the toy of the task that last started (model mass units)."""

    def __init__(self) -> None:
        self.mass = 0.0

    def __call__(self, t: float) -> float:
        return self.mass

    def describe(self) -> str:
        return f"toy of the running task ({self.mass:.0f} mass units)"


#: A simulated plant that the loop paces in wall-clock time (a person can drive it).
RealTime = RealTimePlant


def _open_plant(kind: str, *, realtime: bool, seed: int, toy: _Toy, serial=None, firmware=None, notify=None):
    """``(plant, simulated)`` for a device kind."""
    if kind == "usb":
        from ..device import open_falcon

        return open_falcon(serial, firmware=firmware, notify=notify), False
    if kind == "mujoco":
        from ..mujoco_plant import MujocoFalcon

        p = MujocoFalcon(payload=toy, seed=seed)
        return (RealTime(p) if realtime else p), True
    from ..sim import FalconSimulator

    sim = FalconSimulator(payload=toy, seed=seed)
    if kind == "sim":
        return (RealTime(sim) if realtime else sim), True
    if kind == "emulated":
        from ..device import emulated_falcon

        return emulated_falcon(sim=sim, realtime=realtime, homed=True, seed=seed, firmware=firmware,
                               notify=notify), True
    raise InputError(f"unknown device {kind!r}; choose one of {', '.join(DEVICES)}")


def _check_no_key_up(mode: str, settings: list[FilterSettings]) -> None:
    """Refuse what an input that never sends key-up cannot do (clear errors, before anything moves)."""
    if mode == "momentary":
        raise InputError("--no-key-up: momentary (hold to run) needs the switch's release, which this input "
                         "never sends; use --mode latched (each press starts or pauses the task), timed or a "
                         "scan mode, or switch the interface's 'no auto release' mode off")
    if any(fs.acceptance > 0 for fs in settings):
        raise InputError("--no-key-up: an acceptance time needs the switch's release to tell how long it was "
                         "held; with an input that sends no key-up leave --acceptance at 0 (use --lockout "
                         "against double hits)")


class PlaySession:
    """A play session (see the module docstring).

    Parameters
    ----------
    library : TaskLibrary or path-like, or None
        Where the tasks come from (None: give ``items``).
    tasks : list of str, optional
        Task names to play, in order (default every task of the library).
    items : list of Item, optional
        Instead of a library: the items themselves.
    device : {"sim", "emulated", "usb", "mujoco"}
    plant : Plant, optional
        A plant made by the caller (then ``device`` only names it); not closed here.
    realtime : bool, optional
        Pace a simulated plant in wall-clock time (default True: a person or an LSL
        stream drives it); False runs in virtual time (tests with scripted input).
    mode : str
        One of :data:`~falconlfd.play.modes.MODES`.
    inputs : list
        ``--input`` specs (``"script:FILE"``, ``"keyboard"``, ``"evdev:..."``,
        ``"joystick:N"``, ``"lsl:NAME"``) or adapter objects.
    filters : FilterSettings, optional
        Default filter times of every switch; ``per_switch`` for some; ``bci_filters``
        for LSL events (default a 1.5 s refractory time).
    stop_switches : iterable of int
        Switches that act as the separate stop.
    stop_time : float
        Ramp time of every stop and resume (s), default 0.3.
    until_tasks, until_time : optional
        End after this many completed tasks, or at this session time (s).
    log_dir : path-like, optional
        Directory for ``session.h5`` (and ``summary.json`` with ``write_json``); created.
    controller : str
        ``"adaptive"`` (default), ``"computed_torque"`` or ``"pd"``.
    cue : callable, optional
        ``cue(item_index, name)`` when a scan highlights an item (a sound).
    """

    def __init__(self, library=None, tasks: list[str] | None = None, *, items: list[Item] | None = None,
                 device: str = "sim", plant=None, realtime: bool | None = None, mode: str = "momentary",
                 inputs: list | tuple = (), filters: FilterSettings | None = None,
                 per_switch: dict[int, FilterSettings] | None = None,
                 bci_filters: FilterSettings | None = None,
                 stop_switches=(), stop_time: float = 0.3, approach_speed: float = 0.05,
                 until_tasks: int | None = None, until_time: float | None = None, log_dir=None,
                 write_json: bool = False, force: bool = False, controller: str = "adaptive", seed: int = 0,
                 scan_interval: float = 1.0, scan_rounds: int = 3, step_switch: int = 1,
                 select_switch: int = 2,
                 safety=None, segments: bool = True, cue=None, keymap: dict | None = None,
                 markers: dict | None = None, lsl_timeout: float = 10.0, serial: str | None = None,
                 firmware=None, notify=None, no_key_up: bool = False) -> None:
        if device not in DEVICES:
            raise InputError(f"unknown device {device!r}; choose one of {', '.join(DEVICES)}")
        if mode not in MODES:
            raise InputError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
        if until_tasks is not None and not (isinstance(until_tasks, int) and until_tasks >= 1):
            raise InputError(f"until_tasks must be a whole number from 1, got {until_tasks!r}")
        if until_time is not None and not (math.isfinite(until_time) and until_time > 0):
            raise InputError(f"until_time must be a positive time in seconds, got {until_time!r}")
        self.no_key_up = bool(no_key_up)
        if self.no_key_up:
            _check_no_key_up(mode, [filters or FilterSettings(), *(per_switch or {}).values()])
        self._lib_path = None
        if items is None:
            if library is None:
                raise InputError("a play session needs a task library or items")
            from ..library import TaskLibrary

            lib = library if isinstance(library, TaskLibrary) else TaskLibrary(library)
            try:
                items = load_items(lib, tasks, segments=segments)
                self._lib_path = str(lib.path)
            finally:
                if lib is not library:
                    lib.close()
        self.items = list(items)
        self.device = device
        self.mode_name = mode
        self.realtime = True if realtime is None else bool(realtime)
        if device == "usb":
            self.realtime = True
        self.stop_time = stop_time
        self.log_dir = None if log_dir is None else pathlib.Path(log_dir)
        self.write_json = write_json
        self.force = force
        self.cue = cue
        self._plant_given = plant
        self._opts = dict(seed=seed, serial=serial, firmware=firmware, notify=notify)
        self._controller_name = controller
        self._safety = safety
        self._input_specs = list(inputs)
        self._keymap, self._markers, self._lsl_timeout = keymap, markers, lsl_timeout
        self.filters = FilterBank(filters, per_switch, bci_filters)
        self.mode = make_mode(mode, len(self.items), scan_interval=scan_interval, scan_rounds=scan_rounds,
                              step_switch=step_switch, select_switch=select_switch)
        self._engine_opts = dict(stop_time=stop_time, approach_speed=approach_speed,
                                 stop_switches=frozenset(stop_switches), until_tasks=until_tasks,
                                 until_time=until_time, no_key_up=self.no_key_up)
        self._notify = notify
        self.notices: list[str] = []
        if self.log_dir is not None:
            if self.log_dir.exists() and not self.log_dir.is_dir():
                raise InputError(f"{self.log_dir}: is a file, not a log directory")
            target = self.log_dir / "session.h5"
            if target.exists() and not force:
                raise InputError(f"{target}: exists already (choose another --log directory or use --force)")
        self.engine: PlayEngine | None = None
        self._subs: list[Subscription] = []
        self._subs_lock = threading.Lock()
        self._loop_thread: threading.Thread | None = None
        self._pump_thread: threading.Thread | None = None
        self._done = threading.Event()
        self._started = False
        self.error: BaseException | None = None
        self.loop_meta: dict = {}
        self._summary: dict[str, Any] | None = None
        self._tasks: list[dict] = []
        self._events: dict[str, int] = {"accepted": 0, "filtered": 0}
        self._reasons: dict[str, int] = {}
        self._safety_events: list[dict] = []
        self._log = None
        self._inputs: list = []
        self._plant = None
        self.profile = None  # the device profile the controller uses, once started
        self._t_wall0 = math.nan

    # ---- life cycle -------------------------------------------------------------------
    def start(self) -> PlaySession:
        """Open the device, the inputs and the log; start the loop. Errors before any motion
        (a missing device, an unknown input, a log that exists) raise here."""
        if self._started:
            raise InputError("this play session has been started already")
        from .inputs import parse_input

        self._started = True
        inputs = []
        try:
            for spec in self._input_specs:
                if isinstance(spec, str):
                    inputs.append(parse_input(spec, keymap=self._keymap, markers=self._markers,
                                              lsl_timeout=self._lsl_timeout))
                else:
                    inputs.append(spec)
            self._inputs = inputs
            self._toy = _Toy()
            if self._plant_given is not None:
                plant, simulated = self._plant_given, self.device != "usb"
            else:
                plant, simulated = _open_plant(self.device, realtime=self.realtime, toy=self._toy,
                                               **self._opts)
            self._plant = plant
            self._simulated = simulated
            from ..control import make_controller
            from ..profile import device_serial, find_profile

            # this Falcon's identified model when a profile is installed (docs/device-profile.md)
            self.profile = find_profile(device_serial(plant) or str(self.device))
            if self.profile is not None:
                self._controller = make_controller(self._controller_name, params=self.profile.params)
            else:
                self._controller = make_controller(self._controller_name)
            self.clock = SessionClock(bool(plant.realtime))
            self.engine = PlayEngine(self.items, self.mode, self.filters, inputs, dt=float(plant.dt),
                                     clock=self.clock, on_start=self._on_start, **self._engine_opts)
            if self.log_dir is not None:
                from .sessionlog import SessionLog

                self.log_dir.mkdir(parents=True, exist_ok=True)
                self._log = SessionLog(self.log_dir / "session.h5", self.settings(), force=self.force)
            for inp in inputs:
                inp.open(self.clock)
        except BaseException:
            self._close_io()
            raise
        self._loop_thread = threading.Thread(target=self._loop, name="falconlfd-play-loop", daemon=True)
        self._pump_thread = threading.Thread(target=self._pump, name="falconlfd-play-pump", daemon=True)
        self._t_wall0 = time.monotonic()
        self._loop_thread.start()
        self._pump_thread.start()
        return self

    def _on_start(self, item: Item) -> None:  # loop thread: the simulated toy goes on
        if self._simulated:
            from ..units import GRAMS_PER_MASS_UNIT

            self._toy.mass = (item.toy_grams or 0.0) / GRAMS_PER_MASS_UNIT

    def _loop(self) -> None:
        from ..loop import SPIN, run_program
        from ..safety import SafePlant, SafetyLimits

        eng = self.engine
        plant = self._plant
        safe = self._safety
        if safe is None:
            # the watchdog guards the real Falcon against a stuck loop; a simulated plant paced by
            # a shared machine's scheduler would trip it for nothing
            real = self.device == "usb"
            safe = SafePlant(plant, SafetyLimits(heartbeat=real, watchdog=0.005 if real else None))
        elif isinstance(safe, SafetyLimits):
            safe = SafePlant(plant, safe)
        self.clock.start(time.monotonic())
        try:
            # a simulated plant paced in real time sleeps to each deadline (no busy wait: the
            # simulation does not need sub-millisecond phase, the machine's other work does)
            simulated = self.device != "usb"
            self.loop_meta = run_program(safe, self._controller, eng, safety=safe,
                                         spin=0.0 if simulated else SPIN,
                                         realtime_priority=None if simulated else 10)
        except BaseException as exc:
            self.error = exc
            self.loop_meta = getattr(exc, "run_meta", {})
            kind = "safety" if getattr(exc, "trigger", None) else type(exc).__name__
            msg = str(exc)
            run = eng.run
            t = eng._t
            eng.records.put(("safety", {"t": t, "kind": f"{kind}: {getattr(exc, 'trigger', '')}".rstrip(": "),
                                        "message": msg}))
            if run is not None:  # the task under way ends here, with what it logged
                eng.run = None
                run.log._trim()
                eng.records.put(("end", {"number": run.number, "item": run.item.name, "task": run.item.task,
                                         "segment": run.item.segment, "t_start": run.t_start, "t_end": t,
                                         "completed": False, "cause": f"{kind}: {msg}"[:96],
                                         "start_cause": run.cause, "gamma_start": run.gamma_start,
                                         "gamma_end": float(eng._gamma), "toy_g_start": run.toy_g_start,
                                         "toy_g_end": float(eng._toy_g)}, run.log))
            eng.records.put(("end_session", {"t": t, "cause": f"{kind}: {msg}", **eng.counts}))
        finally:
            with contextlib.suppress(Exception):
                if safe is not plant:
                    safe.stop_heartbeat()
            if self._plant_given is None:
                with contextlib.suppress(Exception):
                    plant.close()
            for inp in self._inputs:
                with contextlib.suppress(Exception):
                    inp.close()
            eng.records.put(("loop_done",))

    # ---- the pump (publishing and the log) ---------------------------------------------
    def _publish(self, msg: dict) -> None:
        with self._subs_lock:
            subs = list(self._subs)
        for s in subs:
            s._put(msg)

    def _pump(self) -> None:
        eng = self.engine
        log = None if self._log is None else _GuardedLog(self._log)
        last_state = 0.0
        last_flush = time.monotonic()
        active: dict[int, list] = {}  # task number -> [row index in /tasks, run log, rows written, row_start]
        end_info = None
        pending = []
        try:
            while True:
                try:
                    rec = eng.records.get(timeout=0.05)
                except Exception:
                    rec = None
                now = time.monotonic()
                if log is not None and log.failed is not None:  # the disk failed: stop playing
                    self.error = self.error or log.failed
                    eng.request_quit(f"the session log failed: {log.failed}")
                    log = None
                if rec is not None:
                    kind = rec[0]
                    if kind == "loop_done":
                        break
                    if kind == "decision":
                        d = rec[1]
                        pending.append(d)
                        key = "accepted" if d.accepted else "filtered"
                        self._events[key] += 1
                        if not d.accepted:
                            self._reasons[d.reason] = self._reasons.get(d.reason, 0) + 1
                            if d.reason == "already pressed" and not d.event.repeat:
                                self._no_release_seen(d)
                        e = d.event
                        self._publish({"type": "event", "t": d.t, "t_event": e.t, "source": e.source,
                                       "kind": e.kind, "switch": e.switch, "detail": e.detail,
                                       "accepted": d.accepted, "reason": d.reason})
                    elif kind == "start":
                        info = rec[1]
                        if log is not None:
                            active[info["number"]] = [log.task_started(info), None, 0, log.rows]
                        self._publish({"type": "task_start", **info})
                    elif kind == "end":
                        info, runlog = rec[1], rec[2]
                        self._tasks.append(info)
                        if log is not None:
                            if pending:
                                log.events(pending)
                                pending = []
                            row, _, written, row_start = active.pop(info["number"], [None, None, 0, log.rows])
                            log.run_rows(info["number"], runlog, written, runlog.n)
                            if row is None:
                                row = log.task_started(info)
                            log.task_ended(row, info, row_start)
                        self._publish({"type": "task_end", **info})
                    elif kind == "highlight":
                        info = rec[1]
                        if log is not None:
                            log.highlight(info)
                        if self.cue is not None and info["item"] >= 0:
                            with contextlib.suppress(Exception):
                                self.cue(info["item"], info["name"])
                        self._publish({"type": "highlight", **info})
                    elif kind == "safety":
                        info = rec[1]
                        self._safety_events.append(info)
                        if log is not None:
                            log.safety(info["t"], info["kind"], info["message"])
                        self._publish({"type": "safety", **info})
                    elif kind == "end_session":
                        end_info = rec[1]
                if now - last_state >= 0.1:
                    last_state = now
                    self._publish({"type": "state", **eng.snapshot})
                if log is not None and (now - last_flush >= 0.25):
                    last_flush = now
                    if pending:
                        log.events(pending)
                        pending = []
                    run = eng.run
                    if run is not None and run.number in active:
                        a = active[run.number]
                        n = run.log.n
                        log.run_rows(run.number, run.log, a[2], n)
                        a[2] = n
                    log.flush()
        finally:
            if log is not None and pending:
                with contextlib.suppress(Exception):
                    log.events(pending)
            self._summary = self._make_summary(end_info)
            if self._log is not None:
                with contextlib.suppress(Exception):
                    self._log.close(self._summary)
            if self.write_json and self.log_dir is not None:
                from .._io import atomic_path

                with contextlib.suppress(Exception), atomic_path(self.log_dir / "summary.json") as tmp:
                    tmp.write_text(json.dumps(self._summary, indent=1, default=str))
            self._publish({"type": "state", **eng.snapshot})
            self._publish({"type": "ended", **self._summary})
            with self._subs_lock:
                for s in self._subs:
                    s._close()
            self._done.set()

    def _close_io(self) -> None:
        for inp in self._inputs:
            with contextlib.suppress(Exception):
                inp.close()
        if self._log is not None:
            with contextlib.suppress(Exception):
                self._log.close()

    # ---- actions (any thread) ------------------------------------------------------------
    def _post(self, kind: str, switch: int = 0, detail: str = "") -> None:
        if self.engine is None:
            raise InputError("the play session has not been started")
        self.engine.post(InputEvent(0.0, kind, switch, "app", detail))

    def press(self, switch: int = 1) -> None:
        """The app's switch ``switch`` pressed (goes through the filters and the mode)."""
        self._post("press", int(switch))

    def release(self, switch: int = 1) -> None:
        """The app's switch ``switch`` released."""
        self._post("release", int(switch))

    def start_task(self, name: str) -> None:
        """Start the item (or the first item of the task) called ``name``, if at rest."""
        self._post("task", 0, str(name))

    def pause(self) -> None:
        """Pause the running task (ramp to a hold); :meth:`resume` continues it."""
        self._post("pause")

    def resume(self) -> None:
        self._post("resume")

    def stop(self) -> None:
        """The separate stop: the running task stops (within the stop time) and ends."""
        self._post("stop")

    def select(self, item: int | str) -> None:
        """Choose the next item (index or name); in the scan modes it is highlighted."""
        if isinstance(item, str):
            names = [it.name for it in self.items]
            if item not in names:
                tasks = [it.task for it in self.items]
                if item not in tasks:
                    raise InputError(f"no item {item!r} in this session ({', '.join(names)})")
                item = tasks.index(item)
            else:
                item = names.index(item)
        self._post("select", int(item))

    def close(self, timeout: float | None = 30.0, cause: str = "the helper") -> dict:
        """End the session (a running task is stopped first) and return the summary; ``cause``
        is the summary's ``end_cause`` (``"Ctrl-C"``, ``"SIGTERM"`` from the CLI)."""
        if self.engine is not None and not self._done.is_set():
            self.engine.request_quit(cause)
        return self.wait(timeout)

    def end(self, cause: str = "ended by the helper") -> None:
        """Ask the session to end (a running task is stopped first); returns at once.

        Safe from any thread; :meth:`wait` then gives the summary. A no-op once the session
        has ended or before it was started.
        """
        if self.engine is not None and not self._done.is_set():
            self.engine.request_quit(cause)

    def wait(self, timeout: float | None = None) -> dict:
        """Wait for the session to end (``until`` reached or :meth:`close`); the summary."""
        if not self._started:
            raise InputError("the play session has not been started")
        if not self._done.wait(timeout):
            raise TimeoutError(f"the play session did not end within {timeout} s")
        return dict(self._summary)

    def __enter__(self) -> PlaySession:
        if not self._started:
            self.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._started:
            self.close()

    # ---- state ----------------------------------------------------------------------
    @property
    def started(self) -> bool:
        """Whether the loop was started (so :meth:`close` and :meth:`wait` end it)."""
        return self._loop_thread is not None

    @property
    def running(self) -> bool:
        return self._started and not self._done.is_set()

    def snapshot(self) -> dict[str, Any]:
        """The latest published state (see the module docstring)."""
        if self.engine is None:
            return {"status": "not started"}
        return dict(self.engine.snapshot)

    def current_run_log(self):
        """The run log of the task under way, or None between tasks.

        For live views (the helper's app): the loop fills it row by row; readers only read
        rows below its ``n`` (a :class:`~falconlfd.loop.RunLog`), never write to it.
        """
        eng = self.engine
        run = getattr(eng, "run", None) if eng is not None else None
        return None if run is None else run.log

    def subscribe(self, maxsize: int = 256) -> Subscription:
        """A new :class:`Subscription` to the published messages."""
        s = Subscription(maxsize)
        with self._subs_lock:
            if self._done.is_set():
                s._close()
            self._subs.append(s)
        return s

    def unsubscribe(self, sub: Subscription) -> None:
        with self._subs_lock:
            if sub in self._subs:
                self._subs.remove(sub)
        sub._close()

    def item_list(self) -> list[dict[str, Any]]:
        """The session's items (index order): name, task, segment, duration, toy grams."""
        return [{"index": i, "name": it.name, "task": it.task, "segment": it.segment,
                 "duration": it.t1 - it.t0, "toy_grams": it.toy_grams} for i, it in enumerate(self.items)]

    def _no_release_seen(self, d) -> None:
        """A second press with no release in between (not an auto-repeat): say once that the
        input seems to send no key-up, and what that means for the mode."""
        if self.notices:
            return
        e = d.event
        msg = (f"switch {e.switch} ({e.source}) was pressed again with no release in between: this input "
               "seems to send no key-up (a switch interface in 'no auto release' mode?). ")
        if self.mode_name == "momentary":
            msg += ("Momentary (hold to run) cannot work with it: the robot stops at the next press only by "
                    "luck. Switch that mode of the interface off, or play with --no-key-up --mode latched "
                    "(each press starts or pauses).")
        else:
            msg += "Give --no-key-up so that each press counts as a press and a release."
        self.notices.append(msg)
        self._publish({"type": "notice", "t": d.t, "message": msg})
        if self._notify is not None:
            with contextlib.suppress(Exception):
                self._notify(msg)

    def settings(self) -> dict[str, Any]:
        """The session's settings (logged in the session log's ``meta``)."""
        return {"library": self._lib_path, "items": self.item_list(), "device": self.device,
                "realtime": self.realtime, "mode": self.mode_name,
                "inputs": [str(s) for s in self._input_specs],
                "filters": self.filters.describe(), "stop_time": self.stop_time,
                "no_key_up": self.no_key_up,
                "stop_switches": sorted(self._engine_opts["stop_switches"]),
                "until_tasks": self._engine_opts["until_tasks"],
                "until_time": self._engine_opts["until_time"],
                "controller": self._controller_name,
                "model": (f"profile of {self.profile.device}" if self.profile is not None else "Table 1"),
                "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "pid": os.getpid()}

    def summary(self) -> dict[str, Any]:
        """The summary so far (final once the session has ended)."""
        if self._summary is not None:
            return dict(self._summary)
        return self._make_summary(None)

    def _make_summary(self, end_info) -> dict[str, Any]:
        tasks = list(self._tasks)
        causes: dict[str, int] = {}
        for t in tasks:
            if not t["completed"]:
                causes[t["cause"]] = causes.get(t["cause"], 0) + 1
        eng = self.engine
        t_end = end_info["t"] if end_info else (eng._t if eng is not None else 0.0)
        return {
            "device": self.device, "mode": self.mode_name, "items": [it.name for it in self.items],
            "duration": t_end, "end_cause": end_info["cause"] if end_info else None,
            "tasks_started": eng.counts["started"] if eng else 0,
            "tasks_completed": sum(1 for t in tasks if t["completed"]),
            "tasks_stopped": sum(1 for t in tasks if not t["completed"]), "stop_causes": causes,
            "events_accepted": self._events["accepted"], "events_filtered": self._events["filtered"],
            "filter_reasons": dict(self._reasons), "safety_events": list(self._safety_events),
            "notices": list(self.notices),
            "gamma_hat_end": None if eng is None or eng._gamma != eng._gamma else float(eng._gamma),
            "payload_g_end": None if eng is None or eng._toy_g != eng._toy_g else float(eng._toy_g),
            "error": None if self.error is None else f"{type(self.error).__name__}: {self.error}",
            "log": None if self._log is None else str(self._log.path),
            "tasks": [{k: v for k, v in t.items()} for t in tasks],
        }
