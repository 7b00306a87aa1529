"""The helper's app without a browser: the check's numbers, the live reader, the station on
the simulator, and the HTTP + WebSocket API behind its token (a real uvicorn server on
loopback, real HTTP and WebSocket clients)."""

from __future__ import annotations

import asyncio
import json
import math
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("uvicorn")

from falconlfd.app import DeviceOptions, Station, StationError
from falconlfd.app._check import (
    SMOOTHING_WORDS,
    check_demonstration,
    ldlj,
    smoothing_for,
    sparc,
    wall_clearance,
)
from falconlfd.app._live import TRACE_EVERY, LogReader
from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.errors import InputError
from falconlfd.loop import RunLog

# `make test` (pytest-xdist, --dist loadgroup) runs the whole module in one worker:
# one station and one server for the module, used in turn
pytestmark = pytest.mark.xdist_group("app")

REACH = ((0.005, -0.03, 0.11), (0.0, 0.03, 0.13))


# generous limits (each wait returns as soon as its state is reached): a real-time activity on a
# loaded machine, or with the plain-Python kernels (FALCONLFD_JIT=0), takes several times its
# nominal time; 10 s and 30 s joins were within reach of that
LONG = 300.0


def _wait(pred, timeout=LONG, what="condition"):
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


# --------------------------------------------------------------------------------------
# the check
def _mj_speed(n=1001):
    s = np.linspace(0.0, 1.0, n)
    return 30.0 * s ** 2 * (1.0 - s) ** 2


def test_sparc_minimum_jerk_and_a_wobbly_movement():
    v = _mj_speed()
    smooth = sparc(v, 1000.0)
    assert -1.6 < smooth < -1.3  # Balasubramanian et al. 2015: minimum jerk is about -1.4
    s = np.linspace(0, 1, v.size)
    wobbly = sparc(v * (1.0 + 0.3 * np.sin(2 * np.pi * 6 * s)), 1000.0)
    assert wobbly < smooth - 0.2
    assert ldlj(v * (1.0 + 0.3 * np.sin(2 * np.pi * 6 * s)), 1000.0) < ldlj(v, 1000.0)


def test_sparc_and_ldlj_refuse_bad_input():
    with pytest.raises(InputError, match="speed must be a finite 1-D array"):
        sparc([1.0, np.nan, 2.0, 3.0], 1000.0)
    with pytest.raises(InputError, match="rate must be a positive"):
        sparc(_mj_speed(), 0.0)
    with pytest.raises(InputError, match="at least 5 samples"):
        ldlj([0.0, 1.0], 1000.0)


def test_wall_clearance_of_the_workspace_box():
    assert wall_clearance([[0.0, 0.0, 0.12]]) == pytest.approx(0.06)  # x walls at +-0.06
    assert wall_clearance([[0.0, 0.0, 0.12], [0.055, 0.0, 0.12]]) == pytest.approx(0.005)
    assert wall_clearance([[0.07, 0.0, 0.12]]) < 0


def test_very_smooth_halves_the_cut_off_of_smooth():
    axes = [{"cutoff_hz": 4.0, "lambda": 2.5e-3}, {"cutoff_hz": 5.0, "lambda": 1e-3},
            {"cutoff_hz": 6.0, "lambda": 5e-4}]
    assert smoothing_for("faithful", 1e-3) == "faithful" and smoothing_for("smooth", 1e-3) == "smooth"
    lam = float(smoothing_for("very smooth", 1e-3, axes).split("=")[1])
    assert lam == pytest.approx(1.0 / (1e-3 * (2 * np.pi * 2.0) ** 4), rel=1e-5)  # 2 Hz: half of 4 Hz
    with pytest.raises(InputError, match="smoothing must be one of"):
        smoothing_for("silky", 1e-3, axes)
    with pytest.raises(InputError, match="fit that first"):
        smoothing_for("very smooth", 1e-3)


@pytest.fixture(scope="module")
def demo():
    reach = MinimumJerkReach(*REACH, 1.2, seed=1)
    d, _ = scripted_demonstration(reach, idle_before=0.4, idle_after=0.4, seed=1)
    return d


def test_check_fits_three_levels_with_numbers(demo):
    c = check_demonstration(demo)
    assert list(c.fits) == list(SMOOTHING_WORDS)
    cut = [min(c.fits[w].numbers["cutoff_hz"]) for w in SMOOTHING_WORDS]
    assert cut[0] > cut[1] > cut[2]  # faithful keeps more detail than smooth, smooth than very smooth
    dev = [c.fits[w].numbers["rms_deviation_mm"] for w in SMOOTHING_WORDS]
    assert dev[0] <= dev[2]
    n = c.fits["smooth"].numbers
    peak = 1.875 * np.linalg.norm(np.subtract(*REACH)) / 1.2  # minimum jerk: 1.875 A / D
    assert n["peak_speed_mm_s"] == pytest.approx(peak * 1e3, rel=0.05)
    assert n["duration_s"] > 1.2
    assert c.fits["smooth"].warnings == []
    j = c.to_json()
    json.dumps(j, allow_nan=False)
    assert len(j["plot"]["raw"]["t"]) == len(j["plot"]["raw"]["x"])


def test_check_warns_too_fast_ended_in_motion_and_near_a_wall():
    reach = MinimumJerkReach((0.0, -0.03, 0.11), (0.0, 0.058, 0.12), 0.8, seed=2)
    d, _ = scripted_demonstration(reach, idle_before=0.4, idle_after=0.4, seed=2)
    codes = {w["code"] for w in check_demonstration(d, child_speed_limit=0.05).fits["smooth"].warnings}
    assert codes == {"too_fast", "near_wall"}
    # a recording stopped mid-reach: cut the samples at 70 % of the movement
    from falconlfd.demonstration import Demonstration

    keep = d.t <= reach.t_start + 0.55 * reach.duration
    cut = Demonstration(d.t[keep], d.ticks[keep], d.q[keep], d.x[keep], d.buttons[keep], d.meta)
    codes = {w["code"] for w in check_demonstration(cut).fits["faithful"].warnings}
    assert "ended_in_motion" in codes


# --------------------------------------------------------------------------------------
# the live reader
def test_log_reader_hands_each_row_once_decimated():
    log = RunLog(1000, 0.001, True)
    log.x[:] = np.arange(1000)[:, None] * 1e-3
    log.m_hat[:] = 486.0 + 400.0  # 40 g above the unloaded mass
    r = LogReader(log, 486.0)
    assert r.frame() is None
    log.n = 35
    f = r.frame()
    assert f["t"] and len(f["x"]) == len(range(0, 35, TRACE_EVERY)) + 1  # every 10th and the newest
    assert f["x"][-1][0] == pytest.approx(34.0)
    assert f["now"]["grams"] == pytest.approx(40.0) and f["now"]["grams_sd"] == pytest.approx(0.0)
    assert r.frame() is None  # nothing new
    log.n = 60
    f2 = r.frame()
    assert f2["x"][0][0] == pytest.approx(35.0) and f2["x"][-1][0] == pytest.approx(59.0)
    h = r.history()
    assert h["x"][0][0] == 0.0 and h["x"][-1][0] == pytest.approx(59.0)
    log.n = 80  # a page joining now gets rows 0..59 (the others had them); the next frame 60..79
    assert r.history()["x"][-1][0] == pytest.approx(59.0)
    assert r.frame()["x"][0][0] == pytest.approx(60.0)
    log.n = 90  # with no other page connected, the history takes every row and frames go on
    assert r.history(advance=True)["x"][-1][0] == pytest.approx(89.0) and r.frame() is None


# --------------------------------------------------------------------------------------
# the station on the simulator
@pytest.fixture(scope="module")
def station(tmp_path_factory):
    from falconlfd.app._devices import warm_up

    warm_up()
    opts = DeviceOptions("sim", reach=REACH, reach_duration=0.6)
    st = Station(tmp_path_factory.mktemp("app") / "lib", opts, approach=0.3)
    yield st
    st.close()


def test_a_recording_stopped_while_the_robot_starts_is_stopped_not_failed(station):
    # the page showed "record:running" while the device was still opening; a stop then ended
    # the activity as failed, "no samples were recorded" (seen with the suite on 3 workers)
    d = station.record("a")
    assert station.activity.status in ("starting", "running")
    assert station.stop()
    assert station.activity.join(LONG)
    a = station.activity
    assert a.status in ("stopped", "done"), (a.status, a.message)
    if a.status == "stopped":
        assert a.message == d.error == "stopped before the recording began: nothing was recorded"
    station.discard(d.id, "a")


def _record(st, client="a", seconds=1.4):
    d = st.record(client)
    _wait(lambda: st.activity.reader is not None and st.activity.log.n > seconds * 1000, what="recording")
    assert st.stop()
    assert st.activity.join(LONG)
    return d


def test_station_records_checks_previews_and_saves(station):
    d = _record(station)
    assert station.activity.status == "done" and d.samples > 1000 and d.error is None
    c = station.check(d.id)
    assert c["fits"]["smooth"]["numbers"]["peak_speed_mm_s"] > 50
    with pytest.raises(StationError, match="another page controls"):
        station.preview(d.id, "b")
    station.choose(d.id, "very smooth", "a")
    station.preview(d.id, "a", rate=0.75)
    assert station.activity.join(LONG)
    a = station.activity
    assert a.status == "done", a.message
    log = a.log
    traj = d.trajectory()
    on = log.phase[: log.n] == 1
    err = np.linalg.norm(log.truth_x[: log.n][on] - traj.sample(log.t[: log.n][on])[0], axis=1)
    assert err.max() < 2e-3  # the preview followed the chosen fit
    task = station.save(d.id, "a", name="Reach", toy_name="ball", toy_grams=25, notes="first")
    assert task["toy_grams"] == 25 and station.tasks()[0]["name"] == "Reach"
    with pytest.raises(InputError, match="exists already"):
        station.save(d.id, "a", name="Reach")


def test_station_stop_during_a_preview_ramps_to_rest(station):
    d = _record(station)
    station.check(d.id)
    station.preview(d.id, "a", rate=0.5)
    a = station.activity
    _wait(lambda: a.log is not None and a.log.n > a.log.start_index + 300 and a.log.start_index > 0,
          what="the preview's motion")
    station.stop()
    assert a.join(LONG)
    assert a.status == "stopped"
    log = a.log
    assert a.time_scale.sigma == 0.0 and "stop" in a.time_scale.holds
    assert np.abs(log.tau[log.n - 1]).max() < 3000  # commands stayed within the clamp
    assert log.meta["stop_reason"] == "stop"


def test_station_refuses_teaching_in_play_mode_and_work_while_busy(station):
    station.set_mode("play", "a")
    try:
        with pytest.raises(StationError, match="play mode is locked"):
            station.record("a")
    finally:
        station.set_mode("teach", "a")
    d = station.record("a")
    try:
        with pytest.raises(StationError, match="a record is running"):
            station.record("a")
        with pytest.raises(StationError, match="still running"):
            station.check(d.id)
    finally:
        station.stop()
        station.activity.join(LONG)
    with pytest.raises(StationError, match="no draft 'nope'"):
        station.check("nope")
    station.discard(d.id, "a")
    assert d.id not in station.drafts and not d.demo_path.exists()


def test_a_recording_survives_a_restart_of_the_station(station, tmp_path):
    lib = tmp_path / "lib"
    st = Station(lib, station.device, approach=0.3)
    try:
        d = _record(st, seconds=0.8)
    finally:
        st.close()
    again = Station(lib, station.device)
    try:
        assert d.id in again.drafts and again.drafts[d.id].samples == d.samples
    finally:
        again.close()


# --------------------------------------------------------------------------------------
# the API behind its token
@pytest.fixture(scope="module")
def server(station):
    from falconlfd.app._serve import AppServer

    srv = AppServer(station, port=0).start()
    yield srv
    srv.server.should_exit = True
    srv._thread.join(10)
    srv.socket.close()


def test_requests_without_the_token_are_refused(server):
    import httpx

    base = f"http://127.0.0.1:{server.port}"
    for path in ("/", "/api/state", "/static/app.js", "/docs", "/openapi.json"):
        r = httpx.get(base + path)
        assert r.status_code == 401, path
        assert "token" in r.json()["detail"]
    assert httpx.get(base + "/api/state?token=wrong").status_code == 401
    assert httpx.post(base + "/api/stop").status_code == 401
    auth = {"Authorization": "token " + server.token}
    assert httpx.get(base + "/api/state", headers=auth).status_code == 200
    # the printed address sets a cookie; the cookie alone is enough afterwards
    with httpx.Client() as c:
        r = c.get(server.url)
        assert r.status_code == 200 and "<title>" in r.text
        assert "HttpOnly" in r.headers["set-cookie"] and "SameSite=Strict" in r.headers["set-cookie"]
        assert c.get(base + "/api/state").status_code == 200
    # another Host (DNS rebinding) is refused even with the token
    r = httpx.get(base + "/api/state", headers={**auth, "Host": "evil.example"})
    assert r.status_code == 403


def test_websocket_without_the_token_is_refused(server):
    import websockets
    from websockets.exceptions import InvalidStatus

    async def go():
        url = f"ws://127.0.0.1:{server.port}/api/live"
        with pytest.raises(InvalidStatus) as info:
            async with websockets.connect(url):
                pass
        assert info.value.response.status_code == 401
        async with websockets.connect(url + "?token=" + server.token) as ws:
            hello = json.loads(await ws.recv())
            assert hello["type"] == "hello" and hello["state"]["device"]["kind"] == "sim"

    asyncio.run(go())


def test_api_errors_are_clear(server):
    import httpx

    h = {"Authorization": "token " + server.token, "X-Client": "a"}
    base = f"http://127.0.0.1:{server.port}"
    r = httpx.post(base + "/api/drafts/none/check", headers=h)
    assert r.status_code == 404 and "no draft 'none'" in r.json()["detail"]
    r = httpx.post(base + "/api/teach/record", json={"trigger": "soon"}, headers=h)
    assert r.status_code == 409 and "trigger must be" in r.json()["detail"]
    # a refused value speaks the page's words (it said 'toy_grams: ...')
    r = httpx.post(base + "/api/drafts/none/save", json={"name": "x", "toy_grams": -5}, headers=h)
    assert r.status_code == 422
    assert r.json()["detail"] == "Weight (g) -5: Input should be greater than or equal to 0", r.json()
    r = httpx.get(base + "/docs", headers=h)  # the OpenAPI page, its assets served here (no CDN)
    assert r.status_code == 200 and "/docs-assets/swagger-ui-bundle.js" in r.text and "cdn" not in r.text
    assert httpx.get(base + "/docs-assets/swagger-ui-bundle.js", headers=h).status_code == 200
    r = httpx.get(base + "/openapi.json", headers=h)
    paths = r.json()["paths"]
    assert "/api/teach/record" in paths and "/api/stop" in paths and "/api/drafts/{did}/save" in paths


def test_live_frames_reach_a_websocket_and_a_drop_loses_nothing(server, station):
    """A recording goes on while no page is connected; a page that comes back gets the trace."""
    import websockets

    async def go():
        url = f"ws://127.0.0.1:{server.port}/api/live?token={server.token}"
        async with websockets.connect(url) as ws:
            await ws.recv()
            await asyncio.to_thread(station.record, "a")
            frames = 0
            while frames < 5:
                m = json.loads(await ws.recv())
                if m["type"] == "frame":
                    frames += 1
                    assert m["x"] and m["loop"]["cycles"] > 0
        n_before = station.activity.log.n  # the page is gone; the recording goes on
        await asyncio.to_thread(_wait, lambda: station.activity.log.n > n_before + 200, LONG, "more rows")
        assert station.activity.running
        async with websockets.connect(url) as ws:
            hello = json.loads(await ws.recv())
            assert hello["history"]["t"] and hello["state"]["activity"]["status"] == "running"
            await ws.send(json.dumps({"type": "stop"}))
            await asyncio.to_thread(station.activity.join, LONG)
        return station.activity, n_before + 200

    a, rows = asyncio.run(go())
    # every row recorded while no page was connected is in the demonstration
    assert a.status == "done" and a.draft.samples >= rows and not math.isnan(a.draft.duration)


def test_cli_app_refuses_bad_options(tmp_path):
    from falconlfd.cli import main

    assert main(["app", str(tmp_path / "lib"), "--device", "nope"]) == 2
    assert main(["app", str(tmp_path / "lib"), "--device", "sim", "--port", "70000"]) == 2
    (tmp_path / "file").write_text("x")
    assert main(["app", str(tmp_path / "file"), "--device", "sim"]) == 2


def test_station_moves_the_start_and_end_through_the_retargeting_api(station):
    pytest.importorskip("movement_primitives")
    d = _record(station)
    station.check(d.id)
    r = station.retarget(d.id, "a", start=[10.0, -25.0, 112.0], end=[-8.0, 35.0, 128.0])
    traj = d.trajectory()
    assert np.allclose(traj.start * 1e3, [10.0, -25.0, 112.0], atol=1e-6)
    assert np.allclose(traj.end * 1e3, [-8.0, 35.0, 128.0], atol=1e-6)
    assert r["draft"]["edits"]["start_mm"] == pytest.approx([10.0, -25.0, 112.0])
    assert len(r["path"]["x"]) > 10
    with pytest.raises(InputError, match=r"workspace|reach|outside"):  # far outside: refused, with why
        station.retarget(d.id, "a", end=[0.0, 200.0, 130.0])
    station.choose(d.id, "smooth", "a")  # a new smoothing level drops the edits
    assert d.edited is None and not d.edits
