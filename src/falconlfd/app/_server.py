"""The HTTP + WebSocket API (FastAPI) and the page's static files.

Every action of the page is one of these endpoints, documented on the server's own
OpenAPI page (``/docs``, with the token), so a school's switch software or a BCI program
can drive the station too. Errors answer ``{"detail": "..."}`` with 400 (bad input), 404
(no such draft or task), 409 (not now: busy, locked, another page controls) or 401 (no
token).

WebSocket ``/api/live``: the server sends

* ``{"type": "hello", "state": {...}, "history": {...} | null, "activity": id}`` once on
  connect (the current activity's trace so far, so a page that reconnects loses nothing it
  could show; frames with the same ``activity`` continue it);
* ``{"type": "state", "state": {...}}`` whenever the station's state changes;
* ``{"type": "frame", "seq": n, "activity": id, ...}`` :data:`~._live.FRAME_HZ` times a
  second while an activity runs: the new trace points (``t``, ``x`` and ``x_d`` in mm,
  ``speed`` in mm/s), ``now`` (phase, grip buttons, payload estimate in grams with its
  spread) and ``loop`` (cycles, overruns, period statistics);
* ``{"type": "events", "events": [...]}``: play-session events as they arrive (switch
  presses accepted or filtered with the reason, task starts and stops);

and accepts ``{"type": "stop"}`` (the same as ``POST /api/stop``) and ``{"type": "ping"}``.
A slow page never slows the server: each page has a small queue and misses frames, not
the loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import pathlib
from importlib import resources
from typing import Any

from fastapi import Body, FastAPI, Header, Request, WebSocket, WebSocketDisconnect
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field

from ..errors import FalconError
from ._live import FRAME_HZ
from ._station import Station, StationError

__all__ = ["create_app", "STATIC_DIR"]

_log = logging.getLogger("falconlfd.app")
#: The page's files, served by the package (no CDN: the page works offline).
STATIC_DIR = pathlib.Path(str(resources.files("falconlfd.app") / "static"))
#: Messages a page may have waiting before it misses frames.
CLIENT_QUEUE = 8


# ---- request bodies (documented on the OpenAPI page) ----------------------------------------
class RecordBody(BaseModel):
    trigger: str = Field("now", description="'now' starts at once; 'grip' waits for the grip button")
    gravity: bool = Field(False, description="gravity compensation while recording (else zero torque)")

class ChooseBody(BaseModel):
    word: str = Field(..., description="'faithful', 'smooth' or 'very smooth'")

class PreviewBody(BaseModel):
    rate: float = Field(0.5, description="fraction of the demonstrated speed (0.25, 0.5 or 0.75)")

class RetargetBody(BaseModel):
    start_mm: list[float] | None = Field(None, description="new start point (x, y, z) in mm")
    end_mm: list[float] | None = Field(None, description="new end point (x, y, z) in mm")

class SaveBody(BaseModel):
    name: str = Field(..., description="the task's name in the library")
    toy_name: str | None = None
    toy_grams: float | None = Field(None, ge=0, lt=10000)
    notes: str = ""

class ModeBody(BaseModel):
    mode: str = Field(..., description="'teach' or 'play' (locked)")

class ControlBody(BaseModel):
    client: str = Field(..., min_length=1, max_length=100)

class PlayBody(BaseModel):
    tasks: list[str] = Field(..., description="names of the library's tasks for this session, in order")
    input: str = Field("page", description="'page' (on-screen switch and API), 'evdev', 'joystick', 'lsl', "
                       "'script'")
    input_arg: str | None = Field(None, description="device path or name, joystick number, LSL stream name "
                                  "or script file")
    mode: str = Field("momentary", description="momentary, latched, timed, scan or step-scan")
    filters: dict[str, float] = Field(default_factory=dict, description="acceptance, release (lock-out), "
                                      "debounce, refractory (BCI) in seconds")
    stop_switches: list[int] = Field(default_factory=list, description="switches that act as the stop")

class SwitchBody(BaseModel):
    switch: int = Field(1, ge=1, le=16)
    event: str = Field(..., description="'press' or 'release'")

class TaskBody(BaseModel):
    name: str


#: The page's names of the request fields, for the messages of a refused value.
FIELD_LABELS = {"name": "Name", "toy_name": "Toy", "toy_grams": "Weight (g)", "notes": "Notes",
                "rate": "Speed", "start_mm": "Start (mm)", "end_mm": "End (mm)", "switch": "Switch"}


def validation_message(errors) -> str:
    """pydantic's errors as one line in the page's words: ``Weight (g) -5: Input should be
    greater than or equal to 0`` (was ``toy_grams: ...``, the request's field name)."""
    parts = []
    for e in errors:
        field = next((str(x) for x in reversed(tuple(e.get("loc", ()))) if isinstance(x, str)), "")
        label = FIELD_LABELS.get(field, field) if field != "body" else "request"
        given = e.get("input")
        value = f" {given!r}" if isinstance(given, int | float | str) and not isinstance(given, bool) else ""
        parts.append(f"{label}{value}: {e.get('msg', 'not accepted')}")
    return "; ".join(parts) or "the request was not understood"


#: SCHED_FIFO priority of the server's event-loop thread when the loop is paced as for a
#: device (the loop itself asks for 10): below the loop, above ordinary processes.
SERVER_PRIORITY = 5


def _below_the_loop(state) -> None:
    """Best effort: the event-loop thread under SCHED_FIFO below the loop's priority.

    The loop thread needs the interpreter lock at each deadline; if the server's thread
    holds it and the operating system gives the core to another process meanwhile, the
    loop waits for the whole time slice (a priority inversion through the lock). Above
    ordinary processes and below the loop, the server's short bursts finish at once. Where
    the process may not (an ordinary user), nothing changes; ``state.server_fifo`` says.
    Threads started from this one inherit the policy; the station's activities go back to
    the ordinary policy first (the loop then asks for its own).
    """
    import os

    state.server_fifo = False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(SERVER_PRIORITY))
        state.server_fifo = True
    except (AttributeError, OSError, ValueError) as exc:
        state.server_fifo_error = f"{type(exc).__name__}: {exc}"


def _offline_docs(api) -> None:
    """The OpenAPI page at ``/docs`` with Swagger UI's files served from the
    ``fastapi-offline`` package (FastAPI's default page loads them from a CDN)."""
    from fastapi.openapi.docs import get_swagger_ui_html

    try:
        import fastapi_offline
    except ImportError:  # the schema stays at /openapi.json
        return
    assets = pathlib.Path(fastapi_offline.__file__).parent / "static"
    api.mount("/docs-assets", StaticFiles(directory=assets), name="docs-assets")

    @api.get("/docs", include_in_schema=False)
    def docs():
        return get_swagger_ui_html(openapi_url="/openapi.json", title="falconlfd app: API",
                                   swagger_js_url="/docs-assets/swagger-ui-bundle.js",
                                   swagger_css_url="/docs-assets/swagger-ui.css",
                                   swagger_favicon_url="/docs-assets/favicon.png")


class Hub:
    """Sends frames, state changes and events to every connected page."""

    def __init__(self, station: Station) -> None:
        self.station = station
        self.clients: set[asyncio.Queue] = set()
        self.seq = 0
        self._version = -1
        self._activity = None
        self.frames_sent = 0

    def add(self) -> asyncio.Queue:
        q: asyncio.Queue = asyncio.Queue(CLIENT_QUEUE)
        self.clients.add(q)
        return q

    def remove(self, q: asyncio.Queue) -> None:
        self.clients.discard(q)

    def _put(self, text: str, *, droppable: bool) -> None:
        for q in list(self.clients):
            if q.full():
                if droppable:
                    continue  # a slow page misses a frame
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()
            q.put_nowait(text)

    def tick(self) -> None:
        st = self.station
        a = st.activity
        if a is not self._activity:
            self._activity = a
        if st.version != self._version:
            self._version = st.version
            self._put(json.dumps({"type": "state", "state": st.state()}), droppable=False)
        if a is None:
            return
        events = st.take_events()
        if events and self.clients:
            self._put(json.dumps({"type": "events", "events": events}), droppable=False)
        if not self.clients:  # no page: no frame is made (the loop pays nothing for a view nobody sees)
            return
        frame = st.live_frame()
        if frame is None:
            return
        self.seq += 1
        frame["type"] = "frame"
        frame["seq"] = self.seq
        frame["activity"] = id(a)
        self.frames_sent += 1
        self._put(json.dumps(frame, allow_nan=False), droppable=True)

    async def run(self) -> None:
        period = 1.0 / FRAME_HZ
        loop = asyncio.get_running_loop()
        nxt = loop.time()
        while True:
            try:
                self.tick()
            except Exception:  # a frame that fails must not end the live view
                _log.exception("live frame failed")
            nxt += period
            delay = nxt - loop.time()
            if delay < -period:
                nxt = loop.time()
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))


def create_app(station: Station, *, token: str, port: int, hosts: tuple[str, ...] = ()):
    """The ASGI application: the API, the page and the token guard around both."""
    from ..library import LibraryError
    from ._auth import TokenGuard

    hub = Hub(station)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        if station.device_pacing:
            _below_the_loop(api.state)
        task = asyncio.create_task(hub.run())
        try:
            yield
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    api = FastAPI(title="falconlfd helper's app", version="1",
                  description="Teach, check, save and play tasks on the Novint Falcon. Every request "
                              "needs the token (query `token`, the cookie set by the first visit, or "
                              "`Authorization: token ...`). WebSocket `/api/live` streams the live view; "
                              "see the module docstring of `falconlfd.app._server`.",
                  lifespan=lifespan, docs_url=None, redoc_url=None)
    api.state.hub = hub
    _offline_docs(api)
    api.state.station = station

    # ---- errors ---------------------------------------------------------------------------
    @api.exception_handler(FalconError)
    async def _falcon_error(request: Request, exc: FalconError):
        status = 400
        if isinstance(exc, StationError):
            status = 409
        if isinstance(exc, StationError) and str(exc).startswith("no draft"):
            status = 404
        if isinstance(exc, LibraryError) and "no task" in str(exc):
            status = 404
        return JSONResponse({"detail": str(exc)}, status_code=status)

    @api.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        return JSONResponse({"detail": validation_message(exc.errors())}, status_code=422)

    @api.exception_handler(OSError)
    async def _os_error(request: Request, exc: OSError):
        return JSONResponse({"detail": f"file error: {exc}"}, status_code=500)

    Client = Header(default=None, alias="X-Client", description="The page's client id (control).")

    # ---- page -------------------------------------------------------------------------------
    @api.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-store"})

    api.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    # ---- station ------------------------------------------------------------------------------
    @api.get("/api/state", summary="The station: device, mode, what runs, drafts, who controls")
    def get_state() -> dict[str, Any]:
        return station.state()

    @api.post("/api/control", summary="This client takes control (the others watch)")
    def take_control(body: ControlBody) -> dict[str, Any]:
        station.take_control(body.client)
        return station.state()

    @api.post("/api/mode", summary="Teach mode, or play mode (locked)")
    def set_mode(body: ModeBody, client: str | None = Client) -> dict[str, Any]:
        station.set_mode(body.mode, client)
        return station.state()

    @api.post("/api/stop", summary="Stop whatever runs (any client, always)")
    def stop() -> dict[str, Any]:
        return {"stopped": station.stop()}

    # ---- teach --------------------------------------------------------------------------------
    @api.post("/api/teach/record", summary="Start recording a demonstration into a new draft")
    def record(body: RecordBody = Body(default_factory=RecordBody), client: str | None = Client):
        d = station.record(client, trigger=body.trigger, gravity=body.gravity)
        return d.to_json()

    @api.post("/api/teach/record/start", summary="A recording armed for the grip button starts now")
    def record_start(client: str | None = Client):
        station.start_now(client)
        return station.state()

    @api.get("/api/drafts", summary="The recorded demonstrations not yet saved")
    def drafts():
        return [d.to_json() for d in station.drafts.values()]

    @api.post("/api/drafts/{did}/check", summary="Fit at three smoothing levels: numbers, warnings, curves")
    def check(did: str):
        return station.check(did)

    @api.post("/api/drafts/{did}/choose", summary="Choose the smoothing level")
    def choose(did: str, body: ChooseBody, client: str | None = Client):
        return station.choose(did, body.word, client).to_json()

    @api.post("/api/drafts/{did}/retarget", summary="Move the start and/or end point")
    def retarget(did: str, body: RetargetBody, client: str | None = Client):
        return station.retarget(did, client, start=body.start_mm, end=body.end_mm)

    @api.post("/api/drafts/{did}/preview", summary="Replay on the robot at reduced speed")
    def preview(did: str, body: PreviewBody = Body(default_factory=PreviewBody), client: str | None = Client):
        station.preview(did, client, rate=body.rate)
        return station.state()

    @api.post("/api/drafts/{did}/save", summary="Save to the library as a task")
    def save(did: str, body: SaveBody, client: str | None = Client):
        return station.save(did, client, name=body.name, toy_name=body.toy_name, toy_grams=body.toy_grams,
                            notes=body.notes)

    @api.delete("/api/drafts/{did}", summary="Discard a draft (its file is deleted)")
    def discard(did: str, client: str | None = Client):
        station.discard(did, client)
        return {"discarded": did}

    # ---- library ------------------------------------------------------------------------------
    @api.get("/api/tasks", summary="The library's tasks")
    def tasks():
        return station.tasks()

    @api.get("/api/tasks/{name}/path", summary="A task's path (mm, decimated) for the views")
    def task_path(name: str):
        return station.task_path(name)

    # ---- play ---------------------------------------------------------------------------------
    @api.get("/api/play/options", summary="Inputs and access modes a session can use")
    def play_options():
        from ._play import play_options as options

        return options()

    @api.post("/api/play/start", summary="Start a play session (play mode)")
    def play_start(body: PlayBody, client: str | None = Client):
        station.play(client, tasks=body.tasks, input_kind=body.input, input_arg=body.input_arg,
                     mode=body.mode, filters=body.filters, stop_switches=tuple(body.stop_switches))
        return station.state()

    @api.post("/api/play/switch", summary="A switch pressed or released (the on-screen switch, or a program)")
    def play_switch(body: SwitchBody):
        station.play_switch(body.switch, body.event)
        return {"ok": True}

    @api.post("/api/play/task", summary="The helper starts a task of the session (only from rest)")
    def play_task(body: TaskBody, client: str | None = Client):
        station.play_task(client, body.name)
        return {"ok": True}

    @api.post("/api/play/end", summary="End the session (a running task stops first)")
    def play_end(client: str | None = Client):
        station.play_end(client)
        return {"ok": True}

    @api.get("/api/play/log", summary="Download the last session's log (HDF5)")
    def play_log():
        p = station.play_log()
        return FileResponse(p, filename=f"session-{p.parent.name}.h5", media_type="application/x-hdf5")

    # ---- live ---------------------------------------------------------------------------------
    @api.websocket("/api/live")
    async def live(ws: WebSocket):
        await ws.accept()
        # the trace so far: the rows other pages already had in frames (or, with no other page,
        # every row: frames then go on from there), so this page gets each row once
        history = station.live_history(advance=not hub.clients)
        q = hub.add()
        try:
            a = station.activity
            hello = {"type": "hello", "state": station.state(), "history": history, "frame_hz": FRAME_HZ,
                     "activity": None if a is None else id(a)}
            await ws.send_text(json.dumps(hello, allow_nan=False))

            async def pump():
                while True:
                    await ws.send_text(await q.get())

            sender = asyncio.create_task(pump())
            try:
                while True:
                    text = await ws.receive_text()
                    try:
                        msg = json.loads(text)
                    except ValueError:
                        continue
                    if isinstance(msg, dict) and msg.get("type") == "stop":
                        await asyncio.to_thread(station.stop)
                    elif isinstance(msg, dict) and msg.get("type") == "ping" and not q.full():
                        q.put_nowait(json.dumps({"type": "pong"}))
            finally:
                sender.cancel()
        except WebSocketDisconnect:
            pass
        finally:
            hub.remove(q)

    return TokenGuard(api, token, port=port, hosts=hosts)
