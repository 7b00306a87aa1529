"""The station: the server-side owner of the device, the drafts and what runs now.

Everything a page (or any other client of the HTTP API) asks for is a method here, so the
web layer stays thin and the behaviour is tested without a browser. One *activity* runs at
a time (a recording, a preview, a play session); it runs in a thread of the server and is
owned by the server, not by a page: a page that closes or a network that drops changes
nothing, and the page that comes back finds it (or its result) in :meth:`Station.state`.

Control: one client at a time *controls* the station (starts recordings, previews and
sessions); any number watch. :meth:`Station.stop` is open to every client, always.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import logging
import pathlib
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import FalconError, InputError
from ..library import DRAFTS_DIR
from ._check import SMOOTHING_WORDS, check_demonstration
from ._devices import DeviceOptions, open_device
from ._live import LogReader

__all__ = ["Station", "Draft", "StationError", "ControlError", "BusyError", "TEACH_SPEED_LIMIT",
           "PREVIEW_RATES"]

_log = logging.getLogger("falconlfd.app")

#: Safety speed limit (m/s) of a preview in teach mode.
TEACH_SPEED_LIMIT = 0.3
#: Preview speeds a helper can choose (fraction of the demonstrated speed).
PREVIEW_RATES = (0.25, 0.5, 0.75)
#: Hard cap on one recording (s).
RECORD_LIMIT = 120.0
#: Watchdog (s) of the real Falcon (the safety layer's default). The simulated devices run
#: without one: a late cycle cannot hurt a simulated plant, and a shared machine's scheduler
#: (tests beside other work) would stop their replays for nothing; the loop's timing is
#: measured and shown all the same (the play session API makes the same choice).
WATCHDOG_USB = 0.005
WATCHDOG_SIMULATED = None
#: Seconds of the approach to a trajectory's start before a preview.
APPROACH = 2.0


class StationError(InputError):
    """A request the station cannot carry out now (the message says why)."""


class ControlError(StationError):
    """Another client controls the station."""


class BusyError(StationError):
    """Something else is running."""


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


@dataclass
class Draft:
    """A recorded demonstration on its way to the library."""

    id: str
    demo_path: pathlib.Path
    created: str
    samples: int = 0
    duration: float = 0.0
    stop_reason: str = ""
    word: str = "smooth"
    check: Any = None
    edits: dict[str, Any] = field(default_factory=dict)
    edited: Any = None
    saved_as: str | None = None
    error: str | None = None

    def trajectory(self):
        """The trajectory a preview or a save uses: the chosen fit, with any edits."""
        if self.check is None:
            raise StationError(f"draft {self.id}: check it first (the fit is made by the check)")
        if self.edited is not None:
            return self.edited
        return self.check.fits[self.word].trajectory

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "created": self.created, "samples": self.samples,
                "duration_s": self.duration, "stop_reason": self.stop_reason, "word": self.word,
                "checked": self.check is not None, "edits": self.edits, "saved_as": self.saved_as,
                "error": self.error, "file": str(self.demo_path)}


def _ordinary_scheduling() -> None:
    """This thread under the ordinary policy (a thread inherits its creator's: the server's
    event loop may run under SCHED_FIFO, see :mod:`._server`); best effort."""
    import os

    with contextlib.suppress(AttributeError, OSError):
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


class Activity:
    """Something that runs on the device in a thread of the server."""

    kind = "activity"

    def __init__(self, station: Station) -> None:
        self.station = station
        self.status = "starting"
        self.message = ""
        self.started = _now()
        self.log = None
        self.reader: LogReader | None = None
        self.events: list[dict[str, Any]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._main, name=f"falconlfd-{self.kind}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def join(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _failed(self, what: str, exc: BaseException) -> None:
        """A run stopped by the plant or the safety layer: say so, keep its partial log."""
        self.status = "failed"
        self.message = f"the {what} stopped: {exc}"
        log = getattr(exc, "run_log", None)
        if log is not None:
            self._attach(log)

    def _attach(self, log) -> None:
        if self.log is not log:
            self.log = log
            self.reader = LogReader(log, self.station.nominal_mass)

    def _main(self) -> None:
        _ordinary_scheduling()
        try:
            self.run()
            if self.status not in ("failed", "stopped"):
                self.status = "done"
        except FalconError as exc:
            self.status = "failed"
            self.message = str(exc)
        except Exception as exc:  # reported on the page; the server keeps serving
            _log.exception("%s failed", self.kind)
            self.status = "failed"
            self.message = f"{type(exc).__name__}: {exc}"
        finally:
            self.station._changed()

    def run(self) -> None:  # pragma: no cover - subclasses
        raise NotImplementedError

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "status": self.status, "message": self.message, "started": self.started}


class RecordActivity(Activity):
    """Record a demonstration into a draft (the recorder's journal keeps every sample)."""

    kind = "record"

    def __init__(self, station: Station, draft: Draft, *, trigger: str, gravity: bool) -> None:
        super().__init__(station)
        self.draft = draft
        self.trigger = trigger
        self.gravity = bool(gravity)
        self._start = threading.Event()
        if trigger == "now":
            self._start.set()

    def start_now(self) -> None:
        self._start.set()

    def run(self) -> None:
        from ..loop import PHASE_RECORDING, run_record
        from ..plant import PlantError
        from ..safety import SafePlant, SafetyLimits
        from ..storage import DemonstrationRecorder

        st = self.station
        dev = open_device(st.device, purpose="record")
        limits = SafetyLimits(workspace_margin=None, speed=None, estop_buttons=0,
                              watchdog=0.02 if self.gravity and st.device.kind == "usb" else None,
                              heartbeat=self.gravity and st.device.kind == "usb")
        safe = SafePlant(dev.plant, limits)
        meta = {"device": dev.plant.name, "controller": "gravity" if self.gravity else "zero torque",
                "recorded_by": "falconlfd app"}
        if dev.hand is not None:
            meta["scripted_hand"] = True
        recorder = DemonstrationRecorder(self.draft.demo_path, meta)
        # "starting" while the device opens and homes (no sample yet), "running" from the first
        # recorded cycle: a page never shows a recording that has not begun
        self.status = "waiting" if not self._start.is_set() else "starting"
        st._changed()
        hand, sim = dev.hand, dev.sim

        def on_cycle(log, k: int) -> None:
            if self.log is not log:
                self._attach(log)
            if log.phase[k] == PHASE_RECORDING and self.status in ("waiting", "starting"):
                self.status = "running"
                st._changed()
            if hand is not None and log.phase[k] == PHASE_RECORDING and hand.t0 == float("inf"):
                hand.begin(sim.t)

        try:
            out = run_record(safe, recorder, controller="gravity" if self.gravity else None,
                             start_button=0x1, stop_button=0x1, start=self._start, stop=self._stop,
                             limit=RECORD_LIMIT, safety=safe, on_cycle=on_cycle, **st.pacing)
            self._attach(out.log)
            self.draft.stop_reason = out.stop_reason
            if out.stop_reason in ("stop",) and self.station._stopped_by_helper:
                self.draft.stop_reason = "stopped"
        except PlantError as exc:
            self._failed("recording", exc)
        except InputError as exc:
            if not (self.station._stopped_by_helper and str(exc).startswith("no samples were recorded")):
                raise
            # stopped while the robot was starting: nothing to keep, and nothing went wrong
            self.status = "stopped"
            self.message = "stopped before the recording began: nothing was recorded"
            self.draft.stop_reason = "stopped"
        finally:
            with contextlib.suppress(Exception):
                safe.close()
            demo = recorder.demonstration
            if demo is not None:
                self.draft.samples = int(demo.n_samples)
                self.draft.duration = float(demo.duration)
            else:
                self.draft.error = ("stopped before the recording began: nothing was recorded"
                                    if self.status == "stopped" else "no samples were recorded")
            st._changed()


class ReplayActivity(Activity):
    """Replay a trajectory on the device at a reduced speed (teach mode's preview)."""

    kind = "preview"

    def __init__(self, station: Station, trajectory, *, rate: float, label: str) -> None:
        super().__init__(station)
        self.trajectory = trajectory
        self.rate = float(rate)
        self.label = label
        self.time_scale = None
        self.opened = None
        self._ramp_asked = False

    def run(self) -> None:
        from ..control import make_controller
        from ..loop import run_replay
        from ..plant import PlantError
        from ..safety import SafePlant, SafetyLimits
        from ..timescale import TimeScale

        st = self.station
        traj = self.trajectory
        dev = open_device(st.device, purpose="replay")
        self.opened = dev
        limits = SafetyLimits(speed=TEACH_SPEED_LIMIT, heartbeat=st.device.kind == "usb",
                              watchdog=st.watchdog)
        safe = SafePlant(dev.plant, limits)
        ts = TimeScale(self.rate, tau0=float(traj.t[0]), ramp=0.3)
        self.time_scale = ts
        ctrl = make_controller("adaptive")
        self.status = "running"
        st._changed()
        stop = self._stop
        ramp_done = threading.Event()

        def on_cycle(log, k: int) -> None:
            if self.log is not log:
                self._attach(log)
            if stop.is_set() and not self._ramp_asked:
                self._ramp_asked = True
                if k >= log.start_index:  # on the trajectory: ramp to rest, then end
                    ts.hold("stop")
                else:  # during the approach: end now (zero torque)
                    ramp_done.set()
            if self._ramp_asked and ts.paused:
                ramp_done.set()

        try:
            log = run_replay(safe, ctrl, traj, approach=st.approach, settle=0.3, safety=safe,
                             on_cycle=on_cycle, time_scale=ts, stop=ramp_done, **st.pacing,
                             max_duration=2.0 * traj.duration / self.rate + 5.0)
            self._attach(log)
            if ramp_done.is_set():
                self.status = "stopped"
                self.message = "stopped by the helper"
        except PlantError as exc:
            self._failed("preview", exc)
        finally:
            with contextlib.suppress(Exception):
                safe.close()


class Station:
    """The app's state (see the module docstring).

    Parameters
    ----------
    library : path
        The task library's folder; drafts go to ``library/drafts``.
    device : DeviceOptions
        How the device is opened for each activity.
    child_speed_limit : float
        Speed (m/s) above which a check warns "too fast for child mode".
    approach : float
        Seconds of the smooth approach to a trajectory's start before a preview.
    device_pacing : bool, optional
        Pace the loop as for the real Falcon (busy wait before each deadline, SCHED_FIFO
        when permitted). Default: only for ``usb``; a simulated plant sleeps to each
        deadline, which leaves the machine's other work alone (a benchmark asks for the
        device's pacing on the emulated Falcon to measure what a page costs the loop).
    create : bool
        Create the library when the folder does not exist or is empty (else a missing
        library is a :class:`~falconlfd.library.LibraryError`).
    """

    def __init__(self, library, device: DeviceOptions, *, child_speed_limit: float = 0.25,
                 approach: float = APPROACH, device_pacing: bool | None = None, create: bool = True) -> None:
        from ..dynamics import PAPER_PARAMETERS

        self.library_path = pathlib.Path(library)
        self.device = device
        self.child_speed_limit = float(child_speed_limit)
        if not (approach > 0 and np.isfinite(approach)):
            raise StationError(f"approach must be a positive number of seconds, got {approach!r}")
        self.approach = float(approach)
        self.device_pacing = device.kind == "usb" if device_pacing is None else bool(device_pacing)
        self.nominal_mass = float(PAPER_PARAMETERS.m)
        self._lock = threading.RLock()
        self._library = None
        self.drafts: dict[str, Draft] = {}
        self.activity: Activity | None = None
        self.controller: str | None = None
        self.mode = "teach"
        self.version = 0
        self._stopped_by_helper = False
        self._n = 0
        self.drafts_dir = self.library_path / DRAFTS_DIR
        self._open_library(create)
        self._load_drafts()

    # ---- library and drafts -------------------------------------------------------------
    @property
    def pacing(self) -> dict[str, Any]:
        """``spin`` and ``realtime_priority`` for the loop (see ``device_pacing``)."""
        from ..loop import SPIN

        if self.device_pacing:
            return {"spin": SPIN, "realtime_priority": 10}
        return {"spin": 0.0, "realtime_priority": None}

    @property
    def watchdog(self) -> float | None:
        """The safety layer's watchdog for this station's device (s; None: none)."""
        return WATCHDOG_USB if self.device.kind == "usb" else WATCHDOG_SIMULATED

    def _open_library(self, create: bool) -> None:
        from ..library import TaskLibrary

        self._library = TaskLibrary(self.library_path, create=create, author="falconlfd app")
        self.drafts_dir.mkdir(exist_ok=True)

    @property
    def library(self):
        return self._library

    def _load_drafts(self) -> None:
        """Drafts left by an earlier run of the app (a recording survives a restart)."""
        from ..storage import load_demonstration, recover_recording

        for j in sorted(self.drafts_dir.glob("*.demo.h5.journal")):
            with contextlib.suppress(Exception):
                recover_recording(j)
        for p in sorted(self.drafts_dir.glob("*.demo.h5")):
            did = p.name[: -len(".demo.h5")]
            try:
                demo = load_demonstration(p)
            except FalconError as exc:
                self.drafts[did] = Draft(did, p, "", error=str(exc))
                continue
            self.drafts[did] = Draft(did, p, str(demo.meta.get("date", "")), samples=demo.n_samples,
                                     duration=demo.duration, stop_reason="(earlier session)")

    def _new_draft_id(self) -> str:
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        did = stamp
        i = 1
        while did in self.drafts or (self.drafts_dir / f"{did}.demo.h5").exists() or \
                (self.drafts_dir / f"{did}.demo.h5.journal").exists():
            i += 1
            did = f"{stamp}-{i}"
        return did

    def draft(self, did: str) -> Draft:
        try:
            return self.drafts[did]
        except KeyError:
            raise StationError(f"no draft {did!r} (drafts: {', '.join(self.drafts) or 'none'})") from None

    # ---- bookkeeping ---------------------------------------------------------------------
    def _changed(self) -> None:
        self.version += 1

    def _check_control(self, client: str | None) -> None:
        if self.controller is None:
            self.controller = client
            self._changed()
            return
        if client != self.controller:
            raise ControlError("another page controls this station; press 'Take control' to use this one")

    def _check_idle(self) -> None:
        a = self.activity
        if a is not None and a.running:
            raise BusyError(f"a {a.kind} is running; stop it first")

    def _check_teach(self) -> None:
        if self.mode != "teach":
            raise StationError("play mode is locked: leave it (Unlock) to teach")

    def take_control(self, client: str) -> None:
        if not client:
            raise StationError("a client id is needed to take control")
        with self._lock:
            self.controller = client
            self._changed()

    def set_mode(self, mode: str, client: str | None) -> None:
        if mode not in ("teach", "play"):
            raise StationError(f"mode must be 'teach' or 'play', got {mode!r}")
        with self._lock:
            self._check_control(client)
            if mode != self.mode:
                self._check_idle()
                self.mode = mode
                self._changed()

    def state(self) -> dict[str, Any]:
        with self._lock:
            a = self.activity
            act = a.to_json() if a is not None else None
            if isinstance(a, RecordActivity):
                act["draft"] = a.draft.id
            if isinstance(a, ReplayActivity):
                act["label"] = a.label
                act["rate"] = a.rate
            return {"version": self.version, "mode": self.mode, "controller": self.controller,
                    "device": {"kind": self.device.kind, "simulated": self.device.simulated},
                    "activity": act, "drafts": [d.to_json() for d in self.drafts.values()],
                    "library": str(self.library_path), "smoothing_words": list(SMOOTHING_WORDS),
                    "preview_rates": list(PREVIEW_RATES), "retarget": _retarget_available(),
                    "child_speed_limit_mm_s": self.child_speed_limit * 1e3}

    # ---- actions ---------------------------------------------------------------------------
    def stop(self) -> bool:
        """Stop what runs (any client may): a recording ends and is kept, a replay ramps to rest."""
        with self._lock:
            a = self.activity
            if a is None or not a.running:
                return False
            self._stopped_by_helper = True
            a.stop()
            if a.status in ("starting", "running", "waiting") and a.kind != "play":
                a.status = "stopping"
            self._changed()
            return True

    def record(self, client: str | None, *, trigger: str = "now", gravity: bool = False) -> Draft:
        """Start recording a demonstration into a new draft."""
        if trigger not in ("now", "grip"):
            raise StationError(f"trigger must be 'now' or 'grip', got {trigger!r}")
        with self._lock:
            self._check_control(client)
            self._check_teach()
            self._check_idle()
            did = self._new_draft_id()
            d = Draft(did, self.drafts_dir / f"{did}.demo.h5", _now())
            self.drafts[did] = d
            self._stopped_by_helper = False
            self.activity = RecordActivity(self, d, trigger=trigger, gravity=gravity)
            self.activity.start()
            self._changed()
            return d

    def start_now(self, client: str | None) -> None:
        """A recording armed for the grip button starts now."""
        with self._lock:
            self._check_control(client)
            a = self.activity
            if not isinstance(a, RecordActivity) or not a.running:
                raise StationError("no recording is waiting to start")
            a.start_now()

    def check(self, did: str, client: str | None = None) -> dict[str, Any]:
        """Fit the draft at the three smoothing levels; the numbers and curves for the page."""
        from ..storage import load_demonstration

        d = self.draft(did)
        a = self.activity
        if isinstance(a, RecordActivity) and a.draft is d and a.running:
            raise BusyError("the recording is still running; stop it first")
        if d.check is None:
            demo = load_demonstration(d.demo_path)
            d.check = check_demonstration(demo, child_speed_limit=self.child_speed_limit)
            self._changed()
        out = d.check.to_json()
        out["draft"] = d.to_json()
        return out

    def choose(self, did: str, word: str, client: str | None) -> Draft:
        if word not in SMOOTHING_WORDS:
            raise StationError(f"smoothing must be one of {', '.join(SMOOTHING_WORDS)}, got {word!r}")
        with self._lock:
            self._check_control(client)
            d = self.draft(did)
            d.word = word
            d.edited = None
            d.edits = {}
            self._changed()
            return d

    def retarget(self, did: str, client: str | None, *, start=None, end=None) -> dict[str, Any]:
        """Move the chosen fit's start and/or end point (mm), keeping its shape and timing."""
        from ._retarget import retarget_trajectory

        with self._lock:
            self._check_control(client)
            self._check_teach()
            d = self.draft(did)
            if d.check is None:
                raise StationError(f"draft {d.id}: check it first (the fit is made by the check)")
            base = d.check.fits[d.word].trajectory  # edits always start from the chosen fit
            new_start = None if start is None else np.asarray(start, dtype=float) * 1e-3
            new_end = None if end is None else np.asarray(end, dtype=float) * 1e-3
            d.edited = retarget_trajectory(base, start=new_start, end=new_end,
                                           max_speed=TEACH_SPEED_LIMIT)
            d.edits = {"start_mm": (d.edited.start * 1e3).tolist(), "end_mm": (d.edited.end * 1e3).tolist()}
            self._changed()
            return {"draft": d.to_json(), "path": _path_json(d.edited)}

    def preview(self, did: str, client: str | None, *, rate: float = 0.5) -> None:
        """Replay the draft's trajectory on the robot at ``rate`` of its speed."""
        if rate not in PREVIEW_RATES:
            raise StationError(f"preview speed must be one of {PREVIEW_RATES}, got {rate!r}")
        with self._lock:
            self._check_control(client)
            self._check_teach()
            self._check_idle()
            d = self.draft(did)
            traj = d.trajectory()
            self._stopped_by_helper = False
            self.activity = ReplayActivity(self, traj, rate=rate, label=f"preview of {d.id}")
            self.activity.start()
            self._changed()

    def save(self, did: str, client: str | None, *, name: str, toy_name: str | None = None,
             toy_grams: float | None = None, notes: str = "") -> dict[str, Any]:
        """Save the draft's trajectory (and its demonstration) to the library as task ``name``."""
        from ..storage import load_demonstration, save_trajectory

        with self._lock:
            self._check_control(client)
            self._check_teach()
            d = self.draft(did)
            traj = d.trajectory()
            traj_path = self.drafts_dir / f"{d.id}.traj.h5"
            save_trajectory(traj, traj_path, source=load_demonstration(d.demo_path))
            try:
                task = self._library.add(name, traj_path, toy_name=toy_name or None, toy_grams=toy_grams,
                                         notes=notes or "")
            finally:
                with contextlib.suppress(OSError):
                    traj_path.unlink()
            d.saved_as = task.name
            self._changed()
            return task.to_dict()

    def discard(self, did: str, client: str | None) -> None:
        with self._lock:
            self._check_control(client)
            d = self.draft(did)
            a = self.activity
            if isinstance(a, RecordActivity) and a.draft is d and a.running:
                raise BusyError("the recording is still running; stop it first")
            with contextlib.suppress(OSError):
                d.demo_path.unlink()
            del self.drafts[did]
            self._changed()

    def tasks(self) -> list[dict[str, Any]]:
        with self._lock:
            return [t.to_dict() for t in self._library.tasks()]

    def task_path(self, name: str) -> dict[str, Any]:
        with self._lock:
            t = self._library.get(name)
        return _path_json(t.load_trajectory())

    # ---- play ----------------------------------------------------------------------------
    def play(self, client: str | None, *, tasks: list[str], input_kind: str = "page",
             input_arg: str | None = None, mode: str = "momentary", filters: dict[str, float] | None = None,
             stop_switches=()) -> None:
        """Start a play session (play mode only) through the session API."""
        from ._play import PlayActivity

        with self._lock:
            self._check_control(client)
            if self.mode != "play":
                raise StationError("switch to play mode first (the Play tab)")
            self._check_idle()
            self._stopped_by_helper = False
            self.activity = PlayActivity(self, tasks=tasks, input_kind=input_kind, input_arg=input_arg,
                                         mode=mode, filters=filters, stop_switches=stop_switches)
            self.activity.start()
            self._changed()

    def _session(self):
        from ._play import PlayActivity

        a = self.activity
        if not isinstance(a, PlayActivity) or not a.running:
            raise StationError("no play session is running")
        return a

    def play_switch(self, switch: int, event: str) -> None:
        """The on-screen (or a program's) switch: pressed or released; the session's filters and
        mode decide what it does."""
        if event not in ("press", "release"):
            raise StationError(f"event must be 'press' or 'release', got {event!r}")
        if not (isinstance(switch, int) and 1 <= switch <= 16):
            raise StationError(f"switch must be a number from 1 to 16, got {switch!r}")
        a = self._session()
        (a.session.press if event == "press" else a.session.release)(switch)

    def play_task(self, client: str | None, name: str) -> None:
        """The helper starts a task of the session (only from rest)."""
        with self._lock:
            self._check_control(client)
        self._session().session.start_task(name)

    def play_end(self, client: str | None) -> None:
        with self._lock:
            self._check_control(client)
        self._session().end()

    def play_log(self) -> pathlib.Path:
        """The last play session's log file."""
        from ._play import PlayActivity

        a = self.activity
        if not isinstance(a, PlayActivity):
            raise StationError("no play session has run yet")
        p = a.log_dir / "session.h5"
        if not p.exists():
            raise StationError("the session has no log yet")
        return p

    def take_events(self) -> list[dict[str, Any]]:
        a = self.activity
        take = getattr(a, "take_events", None)
        return take() if take is not None else []

    # ---- live ----------------------------------------------------------------------------
    def live_frame(self) -> dict[str, Any] | None:
        a = self.activity
        if a is None:
            return None
        own = getattr(a, "frame", None)
        if own is not None:
            return own()
        if a.reader is None:
            return None
        return a.reader.frame()

    def live_history(self, *, advance: bool = False) -> dict[str, Any] | None:
        """The current activity's trace so far (see :meth:`~._live.LogReader.history`)."""
        a = self.activity
        if a is None or a.reader is None:
            return None
        return a.reader.history(advance=advance)

    def close(self, timeout: float = 5.0) -> None:
        """Stop what runs (zero torque) and close the library."""
        a = self.activity
        if a is not None and a.running:
            a.stop()
            t0 = time.monotonic()
            while a.running and time.monotonic() - t0 < timeout:
                a.join(0.1)
        if self._library is not None:
            self._library.close()


def _retarget_available() -> bool:
    from ._retarget import available

    return available()


def _path_json(traj, points: int = 400) -> dict[str, Any]:
    n = traj.t.shape[0]
    idx = np.unique(np.linspace(0, n - 1, min(n, points)).round().astype(int))
    return {"t": traj.t[idx].round(4).tolist(), "x": (traj.x[idx] * 1e3).round(3).tolist()}
