r"""The play engine: the program the loop runs for a whole play session.

Each cycle (:meth:`PlayEngine.reference`) the engine polls the inputs, passes their events
through the filters (:mod:`~falconlfd.play.filters`) and the access mode
(:mod:`~falconlfd.play.modes`), applies the commands, and writes the reference: while no
task runs, the hold point (the robot keeps the toy where the last task left it); during a
task, the task's motion through a :class:`~falconlfd.timescale.TimeScale` whose named
holds pause it (``"pause"``: a release in momentary), stop it (``"stop"``: the separate
stop, the session ending) or end a segment at rest (``"end"``). A pause or a stop ramps the
time scale to zero in :data:`STOP_RAMP_SHARE` of the *stop time* (a jerk-continuous quintic,
:mod:`~falconlfd.timescale`), leaving the rest of the stop time to the controller, which
needs it to bring the grip itself to rest against the sticking friction: the robot, not
only its reference, is at rest within the stop time, without overshoot. A start, a resume
and the planned end of a segment ramp more gently, over the stop time less
:data:`RAMP_MARGIN`: the robot resumes smoothly from where it held.

Motion starts only from rest: a start is refused unless the engine is ready (no task) and
the grip's speed is under ``rest_speed``; a task whose start is more than
``approach_gap`` away begins with a minimum-jerk approach from the hold point (itself
time-scaled, so a release stops it too). A press during motion never queues a task.

The controller is reset once, at the session's first cycle: its payload estimate
``gamma_hat`` carries over from one task to the next.

The engine runs in the loop's thread; it hands what it produces to the session's thread
through :attr:`PlayEngine.records` (a queue) and :attr:`PlayEngine.snapshot` (a dict
replaced about ten times a second), and takes the helper's actions from
:meth:`PlayEngine.post`. Nothing in it writes files or formats text on the hot path.

Symbols
-------
==========  ===================================================  =====
``tau``     phase of the running motion (the trajectory's time)  s
``sigma``   time scale d tau / dt                                1
``x_hold``  hold point between tasks                             m
==========  ===================================================  =====
"""

from __future__ import annotations

import math
import queue
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ..loop import LED_BLUE, LED_GREEN, LED_RED, minimum_jerk
from ..loop._run import _log_reading, _log_state
from ..loop.runlog import PHASE_APPROACH, PHASE_TRAJECTORY, RunLog
from ..timescale import TimeScale
from .events import Command, Decision, InputEvent
from .filters import FilterBank
from .modes import Mode

__all__ = ["Item", "PlayEngine", "SessionClock", "STATUSES", "RAMP_MARGIN", "STOP_RAMP_SHARE", "led_for_item"]

#: Ramps that start or resume motion, and the planned ramp to rest at a segment's end, last
#: the stop time less ``RAMP_MARGIN`` (s).
RAMP_MARGIN = 0.1
#: Share of the stop time the ramp of a pause or a stop lasts (at least 0.05 s); the rest of
#: the stop time is the controller's, to bring the grip to rest. Measured with the quintic
#: ramp (benchmarks/bench_play.py, stop time 0.3 s, releases at 105-195 mm/s on the
#: simulator and the MuJoCo plant): a 0.2 s ramp left the simulator's grip creeping (stuck
#: short of the hold point by up to 0.5 mm against its sticking friction, then pushed on)
#: until 0.34-0.37 s; 0.125-0.15 s ramps did no better (0.28-0.40 s). A third (0.1 s) met the
#: target until the adaptive law's rate was raised (main, 2026-12-15), then missed it on the
#: simulator (0.31 s at 114 mm/s); a quarter (0.075 s) brings every case to rest in
#: 0.055-0.17 s, 0.3 (0.09 s) in 0.07-0.19 s, 0.4 in 0.32 s. At rest is a cliff of
#: stick-slip, not a smooth function of the ramp: the bench is re-run after any change of
#: the controller.
STOP_RAMP_SHARE = 0.25
#: Engine statuses (what a mode and the app see); "starting" while the robot settles at the
#: session's start (no task starts then).
STATUSES = ("starting", "ready", "moving", "paused", "stopping")
#: The source of a quit asked for by a helper (:meth:`PlayEngine.request_quit`), not by an input.
_REQUEST = "helper"
_HIGHLIGHT_LEDS = (LED_GREEN, LED_BLUE, LED_RED, LED_GREEN | LED_BLUE, LED_BLUE | LED_RED,
                   LED_GREEN | LED_RED, LED_GREEN | LED_BLUE | LED_RED)


def led_for_item(i: int) -> int:
    """The LED colour that marks item ``i`` while it is highlighted in a scan."""
    return _HIGHLIGHT_LEDS[i % len(_HIGHLIGHT_LEDS)]


@dataclass(frozen=True)
class Item:
    """Something a session can start: a whole task or one of its segments.

    Attributes
    ----------
    name : str
        ``"reach"`` or ``"reach/pick up"``.
    task : str
        The task's name in the library.
    trajectory : Trajectory
    t0, t1 : float
        The part of the trajectory played (s, the trajectory's time).
    segment : str or None
    toy_grams : float or None
        The toy's weight from the library (the simulator carries it).
    """

    name: str
    task: str
    trajectory: Any
    t0: float
    t1: float
    segment: str | None = None
    toy_grams: float | None = None

    @property
    def start(self) -> np.ndarray:
        return self.trajectory.reference(self.t0)[0]

    @classmethod
    def whole(cls, name: str, trajectory, toy_grams: float | None = None) -> Item:
        return cls(name, name, trajectory, float(trajectory.t[0]), float(trajectory.t[-1]), None, toy_grams)


class SessionClock:
    """Maps an input's clock to session time.

    In a real-time session, session time is ``time.monotonic() - start``, so an event's own
    timestamp (evdev, LSL after ``time_correction``) keeps its precision. In virtual time
    (the simulator in a test) wall-clock time means nothing to the loop: an event is stamped
    with the loop's time when it arrives.
    """

    def __init__(self, realtime: bool) -> None:
        self.realtime = bool(realtime)
        self.mono0 = math.nan
        self.now = 0.0  # the loop's time at the last cycle

    def start(self, mono0: float) -> None:
        self.mono0 = float(mono0)

    def from_monotonic(self, t_mono: float) -> float:
        """Session time of a ``time.monotonic()`` timestamp (arrival time in virtual time)."""
        if not self.realtime or self.mono0 != self.mono0:
            return self.now
        return float(t_mono) - self.mono0


class _Approach:
    """Minimum-jerk motion from ``p0`` to ``p1`` in ``T`` s, on phase ``tau`` in [0, T]."""

    def __init__(self, p0: np.ndarray, p1: np.ndarray, T: float) -> None:
        self.p0, self.p1, self.T = p0.copy(), p1.copy(), float(T)
        self._out = (np.empty(3), np.empty(3), np.empty(3))

    def reference(self, tau: float):
        minimum_jerk(self.p0, self.p1, self.T, tau, self._out)
        return self._out


@dataclass
class _Run:
    """The task under way."""

    number: int
    item_index: int
    item: Item
    cause: str
    t_start: float
    log: RunLog
    gamma_start: float
    toy_g_start: float
    approach: _Approach | None
    ts: TimeScale
    in_approach: bool
    end_ramp: bool  # the segment ends in motion: ramp down to arrive at rest
    stop_cause: str = ""
    rows: int = 0
    first: bool = True
    extra: dict = field(default_factory=dict)


class PlayEngine:
    """The session's program for :func:`falconlfd.loop.run_program` (see the module docstring).

    Parameters
    ----------
    items : list of Item
    mode : Mode
    filters : FilterBank
    inputs : list
        Input adapters (:mod:`falconlfd.play.inputs`): ``poll(t) -> list of InputEvent``.
    dt : float
        The plant's control period (s).
    clock : SessionClock
    stop_time : float
        A stop is complete within it (s): a pause's or a stop's ramp of the time scale lasts
        ``STOP_RAMP_SHARE * stop_time``, a start's or a resume's ``stop_time - RAMP_MARGIN``
        (each at least 0.05 s).
    approach_speed : float
        Peak speed of an approach (m/s).
    approach_gap : float
        A task starting farther than this from the hold point begins with an approach (m).
    rest_speed : float
        A start is refused while the grip moves faster than this (m/s).
    stop_switches : set of int
        Switches that act as the separate stop.
    until_tasks : int, optional
        End the session after this many tasks completed.
    until_time : float, optional
        End the session at this session time (s; a running task is stopped first).
    on_start : callable, optional
        ``on_start(item)`` when a task starts (the simulator puts the toy on).
    no_key_up : bool
        The switch inputs never send key-up (a switch interface's "no auto release" mode):
        each press is followed by its release at the same time (so latched toggles on each
        press); the session refuses momentary mode and acceptance times with it.
    """

    def __init__(self, items: list[Item], mode: Mode, filters: FilterBank, inputs: list, *, dt: float,
                 clock: SessionClock, stop_time: float = 0.3, approach_speed: float = 0.05,
                 approach_gap: float = 0.001, rest_speed: float = 0.02,
                 stop_switches: set[int] | frozenset[int] = frozenset(), until_tasks: int | None = None,
                 until_time: float | None = None, on_start=None, snapshot_every: int = 50,
                 settle: float = 0.15, no_key_up: bool = False) -> None:
        if not items:
            raise InputError("a play session needs at least one task")
        if mode.n_items != len(items):
            raise InputError(f"the mode has {mode.n_items} items but the session {len(items)}")
        if not (math.isfinite(stop_time) and 0.05 <= stop_time <= 2.0):
            raise InputError(f"stop time must be between 0.05 and 2 s, got {stop_time!r}")
        if not (math.isfinite(approach_speed) and 0.005 <= approach_speed <= 0.3):
            raise InputError(f"approach speed must be between 0.005 and 0.3 m/s, got {approach_speed!r}")
        self.items = list(items)
        self.mode = mode
        self.filters = filters
        self.inputs = list(inputs)
        self.dt = float(dt)
        self.clock = clock
        self.stop_time = float(stop_time)
        self.ramp = max(0.05, self.stop_time - RAMP_MARGIN)  # start, resume, a segment's end
        self.stop_ramp = max(0.05, STOP_RAMP_SHARE * self.stop_time)  # pause, stop
        self.approach_speed = float(approach_speed)
        self.approach_gap = float(approach_gap)
        self.rest_speed = float(rest_speed)
        self.stop_switches = frozenset(stop_switches)
        self.until_tasks = until_tasks
        self.until_time = until_time
        self.on_start = on_start
        self.no_key_up = bool(no_key_up)
        self.snapshot_every = int(snapshot_every)
        #: what the session thread consumes: ("decision", Decision), ("start", dict),
        #: ("end", dict, RunLog), ("highlight", dict), ("end_session", dict)
        self.records: queue.SimpleQueue = queue.SimpleQueue()
        self._posted: queue.SimpleQueue = queue.SimpleQueue()
        self.snapshot: dict[str, Any] = {"status": "starting"}
        self.status = "starting"
        self.settle = float(settle)
        self.x_hold = np.full(3, np.nan)
        self.run: _Run | None = None
        self.counts = {"started": 0, "completed": 0, "stopped": 0, "accepted": 0, "filtered": 0}
        self.highlighted: int | None = None
        self._t = 0.0
        self._t_events = 0.0
        self._stopped_until = -math.inf
        self._quit = ""
        self._v = np.zeros(3)
        self._gamma = math.nan
        self._toy_g = math.nan  # the payload estimate in grams of toy (state.payload_g)
        self._ref = None
        self._ended = False
        self._leds = LED_GREEN

    # ---- the helper's side (any thread) -------------------------------------------------
    def post(self, ev: InputEvent) -> None:
        """Hand an event to the engine from another thread (stamped on arrival)."""
        self._posted.put(ev)

    # ---- Program ----------------------------------------------------------------------
    def begin(self, reading, x0, t: float) -> None:
        self.x_hold = np.array(x0, dtype=float)
        self._t = t

    def reference(self, k: int, t: float, out) -> int:
        self._t = t
        self.clock.now = t
        if self.status == "starting" and t >= self.settle:
            self.status = "ready"  # the controller holds the grip and its speed estimate has settled
        self._process_inputs(t)
        run = self.run
        x_d, xd_d, xdd_d = out
        if run is not None:
            self._advance(run, t)
        run = self.run
        if run is None:
            x_d[:] = self.x_hold
            xd_d[:] = 0.0
            xdd_d[:] = 0.0
        else:
            motion = run.approach if run.in_approach else run.item.trajectory
            x, xd, xdd = run.ts.reference(motion)
            x_d[:] = x
            xd_d[:] = xd
            xdd_d[:] = xdd
        self._ref = out
        self._leds = self._led(t)
        return self._leds

    def after(self, k: int, t: float, reading, state, wall: float) -> bool:
        self._v = state.v
        self._gamma = state.gamma_hat
        self._toy_g = state.payload_g
        run = self.run
        if run is not None:
            log = run.log
            j = run.rows
            log._ensure(j)
            x_d, xd_d, xdd_d = self._ref
            log.t[j] = run.ts.tau
            log.phase[j] = PHASE_APPROACH if run.in_approach else PHASE_TRAJECTORY
            log.x_d[j] = x_d
            log.xd_d[j] = xd_d
            log.xdd_d[j] = xdd_d
            _log_reading(log, j, reading)
            _log_state(log, j, state)
            log.wall[j] = wall
            log.n = j + 1
            run.rows = j + 1
        if k % self.snapshot_every == 0:
            self.snapshot = self._snap(t, state)
        if self.run is None and self._should_end(t):
            self._finish_session(t, state)
            return True
        if self.run is not None and self.status != "stopping" and self._session_over(t):
            self._apply(Command("stop", cause=self._quit or "session time up"), t)
        return False

    # ---- inputs -----------------------------------------------------------------------
    def _process_inputs(self, t: float) -> None:
        evs = None
        for inp in self.inputs:
            got = inp.poll(t)
            if got:
                evs = (evs or []) + list(got)
        while not self._posted.empty():
            try:
                ev = self._posted.get_nowait()
            except queue.Empty:  # pragma: no cover - raced with nobody; empty() said otherwise
                break
            evs = (evs or []) + [InputEvent(t, ev.kind, ev.switch, ev.source, ev.detail, ev.repeat, ev.bci)]
        if evs:
            evs.sort(key=lambda e: e.t)
            for ev in evs:
                te = min(max(ev.t, self._t_events), t)  # times never run backwards, never ahead
                if te != ev.t:
                    ev = InputEvent(te, ev.kind, ev.switch, ev.source, ev.detail, ev.repeat, ev.bci)
                self._t_events = te
                for d in self.filters.feed(ev):
                    self._decide(d)
                if self.no_key_up and ev.kind == "press" and not ev.repeat and not ev.bci:
                    # an input that never sends key-up: each press is a press and a release
                    rel = InputEvent(te, "release", ev.switch, ev.source, "no key-up: with the press")
                    for d in self.filters.feed(rel):
                        self._decide(d)
        for d in self.filters.tick(t):
            self._decide(d)
        for c in self.mode.tick(t, self.status):
            self._apply(c, t)

    def _decide(self, d: Decision) -> None:
        if not d.accepted:
            self.counts["filtered"] += 1
            self.records.put(("decision", d))
            return
        self.counts["accepted"] += 1
        ev, t = d.event, d.t
        kind = ev.kind
        if kind == "stop" or (kind == "press" and ev.switch in self.stop_switches):
            reason = self._apply(Command("stop", cause=f"stop from {ev.source}"), t)
        elif kind == "release" and ev.switch in self.stop_switches:
            reason = "ignored: stop switch released"
        elif kind == "quit":
            # a helper's request says its own cause ("Ctrl-C"); an input's: where the quit came from
            self._quit = (ev.detail or "quit") if ev.source == _REQUEST else f"quit from {ev.source}"
            reason = self._apply(Command("stop", cause=self._quit), t) if self.run is not None else "quit"
        elif kind == "task":
            idx = self._item_named(ev.detail)
            if idx is None:
                reason = f"ignored: no task {ev.detail!r} in this session"
            elif self.status == "starting":
                reason = "refused: starting (the robot settles before the first task)"
            elif self.status != "ready":
                reason = f"ignored: {self.status} (a start during motion never queues)"
            else:
                reason = self._apply(Command("start", idx, f"{ev.detail} from {ev.source}"), t)
        elif kind == "pause":
            reason = self._apply(Command("pause", cause=f"pause from {ev.source}"), t)
        elif kind == "resume":
            reason = self._apply(Command("resume", cause=f"resume from {ev.source}"), t)
        elif kind == "select":
            try:
                cmds = self.mode.select(ev.switch, t)
            except InputError as exc:
                cmds, reason = [], f"ignored: {exc}"
            else:
                reason = f"selected item {ev.switch}"
            for c in cmds:
                self._apply(c, t)
        else:
            cmds, reason = self.mode.event(ev, self.status, t)
            for c in cmds:
                r = self._apply(c, t)
                if r.startswith("refused"):
                    reason = r
        self.records.put(("decision", Decision(ev, True, reason, t)))

    def _item_named(self, name: str) -> int | None:
        for i, it in enumerate(self.items):
            if it.name == name:
                return i
        for i, it in enumerate(self.items):
            if it.task == name:
                return i
        return None

    # ---- commands ---------------------------------------------------------------------
    def _apply(self, c: Command, t: float) -> str:
        run = self.run
        if c.kind == "start":
            if run is not None:
                return f"refused: {self.status} (a start during motion never queues)"
            if self.status == "starting":
                return "refused: starting (the robot settles before the first task)"
            # not _session_over: the spent scripts' test would end the session on the very press
            # that starts this task (a script whose last event is that press)
            if self._quit or self._limit_reached(t):
                return "refused: the session is ending"
            speed = float(np.linalg.norm(self._v)) if np.all(np.isfinite(self._v)) else math.inf
            if speed > self.rest_speed:
                return f"refused: not at rest ({speed * 1e3:.0f} mm/s)"
            self._start(c.item, c.cause, t)
            return f"start: {self.items[c.item].name}"
        if c.kind == "pause":
            if run is None or self.status == "stopping":
                return f"ignored: {self.status}"
            run.ts.hold("pause", self.stop_ramp)
            self.status = "paused"  # slowing to a hold within the stop time, then held
            return "pause"
        if c.kind == "resume":
            if run is None or self.status == "stopping":
                return f"ignored: {self.status}"
            run.ts.release("pause")
            self.status = "moving"
            return "resume"
        if c.kind == "stop":
            if run is None:
                self._stopped_until = t + 1.0
                return "stop (nothing moving)"
            if self.status != "stopping":
                run.ts.hold("stop", self.stop_ramp)
                run.stop_cause = c.cause
                self.status = "stopping"
            return "stop"
        if c.kind == "highlight":
            self.highlighted = None if c.item < 0 else c.item
            name = None if c.item < 0 else self.items[c.item].name
            self.records.put(("highlight", {"t": t, "item": c.item, "name": name, "cause": c.cause}))
            return "highlight"
        raise InputError(f"unknown command {c.kind!r}")  # pragma: no cover - modes give known ones

    def _start(self, index: int, cause: str, t: float) -> None:
        item = self.items[index]
        p1 = np.asarray(item.start, dtype=float)
        gap = float(np.linalg.norm(p1 - self.x_hold))
        approach = None
        T_app = 0.0
        if gap > self.approach_gap:
            T_app = max(0.5, 1.875 * gap / self.approach_speed)  # peak speed of minimum jerk 1.875 A/D
            approach = _Approach(self.x_hold, p1, T_app)
        ts = self._clock(0.0 if approach is not None else item.t0)
        xd_end = item.trajectory.reference(item.t1)[1]
        end_ramp = bool(np.linalg.norm(xd_end) > 1e-3)
        n_cap = int((T_app + (item.t1 - item.t0)) / self.dt) + 1000
        self.counts["started"] += 1
        log = RunLog(n_cap, self.dt, self.clock.realtime, meta={
            "mode": "play", "task": item.task, "item": item.name, "segment": item.segment or "",
            "cause": cause, "approach": T_app, "t0": item.t0, "t1": item.t1})
        self.run = _Run(self.counts["started"], index, item, cause, t, log, float(self._gamma),
                        float(self._toy_g), approach, ts, approach is not None, end_ramp)
        self.status = "moving"
        if self.on_start is not None:
            self.on_start(item)
        self.records.put(("start", {"number": self.counts["started"], "t": t, "item": item.name,
                                    "task": item.task, "segment": item.segment, "cause": cause,
                                    "approach": T_app, "gamma_hat": float(self._gamma),
                                    "payload_g": float(self._toy_g)}))

    def _clock(self, tau0: float) -> TimeScale:
        ts = TimeScale(1.0, ramp=self.ramp, tau0=tau0)
        ts.start_from_rest()
        return ts

    def _advance(self, run: _Run, t: float) -> None:
        ts = run.ts
        if run.first:
            run.first = False
        else:
            ts.advance(self.dt)
        if run.in_approach:
            if ts.tau >= run.approach.T:
                new = self._clock(run.item.t0)
                for h in ts.holds:
                    new.hold(h)
                run.ts = ts = new
                run.in_approach = False
                run.log.start_index = run.rows
        elif ts.tau >= run.item.t1 or ("end" in ts.holds and ts.sigma == 0.0):
            ts.tau = min(ts.tau, run.item.t1)
            self._end_run(run, t, completed=self.status != "stopping" or ts.tau >= run.item.t1)
            return
        elif run.end_ramp and "end" not in ts.holds and ts.sigma > 0:
            if run.item.t1 - ts.tau <= ts.stop_distance() + ts.sigma * self.dt:
                ts.hold("end")
        if self.status == "stopping" and ts.sigma == 0.0:
            self._end_run(run, t, completed=False)

    def _end_run(self, run: _Run, t: float, completed: bool) -> None:
        motion = run.approach if run.in_approach else run.item.trajectory
        self.x_hold = np.array(run.ts.reference(motion)[0], dtype=float)
        self.run = None
        self.status = "ready"
        key = "completed" if completed else "stopped"
        self.counts[key] += 1
        cause = "completed" if completed else (run.stop_cause or "stopped")
        if not completed:
            self._stopped_until = t + 1.0
        log = run.log
        log._trim()
        log.meta["stop_reason"] = cause
        info = {"number": run.number, "item": run.item.name, "task": run.item.task,
                "segment": run.item.segment, "t_start": run.t_start, "t_end": t, "completed": completed,
                "cause": cause, "start_cause": run.cause, "gamma_start": run.gamma_start,
                "gamma_end": float(self._gamma), "toy_g_start": run.toy_g_start,
                "toy_g_end": float(self._toy_g), "tau_end": float(run.ts.tau), "rows": run.rows}
        self.records.put(("end", info, log))
        for c in self.mode.ended(t, run.item_index, completed):
            self._apply(c, t)

    # ---- ending -----------------------------------------------------------------------
    def request_quit(self, cause: str = "quit") -> None:
        """End the session (a running task is stopped first); safe from any thread."""
        self.post(InputEvent(0.0, "quit", 0, _REQUEST, cause))

    def _limit_reached(self, t: float) -> bool:
        """Whether ``--until`` (tasks or time) has been reached."""
        if self.until_tasks is not None and self.counts["completed"] >= self.until_tasks:
            return True
        return self.until_time is not None and t >= self.until_time

    def _session_over(self, t: float) -> bool:
        if self._quit:
            return True
        if self.until_tasks is not None and self.counts["completed"] >= self.until_tasks:
            return True  # before the spent scripts: "tasks done" when both hold
        if self.until_time is None and self._inputs_spent(t):
            self._quit = "script ended"
            return True
        return self._limit_reached(t)

    def _inputs_spent(self, t: float) -> bool:
        """Whether nothing can start another task: every input is a script that has played
        all its events, none waits in a filter or from the helper, and the grip is ready at
        rest or its task is paused (a paused task is then stopped). No mode starts or resumes
        a task without an input, so a session with no ``until`` time would otherwise hold the
        grip for ever; with an ``until`` time it runs to that time."""
        if not self.inputs:
            return False
        idle = self.run is None and self.status == "ready" and t >= self._stopped_until
        if not (idle or (self.run is not None and self.status == "paused")):
            return False
        if not all(getattr(inp, "exhausted", False) for inp in self.inputs):
            return False
        return self._posted.empty() and not self.filters.pending

    def _should_end(self, t: float) -> bool:
        return self._session_over(t)

    def _finish_session(self, t: float, state) -> None:
        if self._ended:
            return
        self._ended = True
        why = self._quit or ("tasks done" if self.until_tasks is not None
                             and self.counts["completed"] >= self.until_tasks else "time up")
        self.snapshot = self._snap(t, state) | {"status": "ended"}
        self.records.put(("end_session", {"t": t, "cause": why, **self.counts}))

    # ---- feedback ---------------------------------------------------------------------
    def _led(self, t: float) -> int:
        if self.run is not None:
            return LED_BLUE if self.status == "moving" else LED_RED
        if t < self._stopped_until:
            return LED_RED
        if self.highlighted is not None and self.mode.name in ("scan", "step-scan"):
            on = self.mode.name == "step-scan" or (t % 0.5) < 0.35  # a scan blinks its colour
            return led_for_item(self.highlighted) if on else 0
        return LED_GREEN

    def _snap(self, t: float, state) -> dict[str, Any]:
        run = self.run
        x = state.x
        return {
            "t": t, "status": self.status, "mode": self.mode.name,
            "item": None if run is None else run.item.name,
            "next_item": self.items[self.mode.item].name,
            "highlighted": None if self.highlighted is None else self.items[self.highlighted].name,
            "sigma": None if run is None else float(run.ts.sigma),
            "progress": None if run is None or run.in_approach else
            float((run.ts.tau - run.item.t0) / max(run.item.t1 - run.item.t0, 1e-9)),
            "approaching": bool(run is not None and run.in_approach),
            "x_mm": [float(v) * 1e3 for v in x] if np.all(np.isfinite(x)) else None,
            "gamma_hat": float(state.gamma_hat), "m_hat": float(state.m_hat),
            "payload_g": float(state.payload_g),
            "leds": self._leds, **self.counts,
        }
