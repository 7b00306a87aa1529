"""The helper's app in a real browser: Debian's chromium driven by Playwright (headless).

One server (the simulator or the emulated Falcon in real time) and one browser for the
module. Covered: record -> check -> save -> play with the emulated Falcon, the stop button
during motion, Escape from the keyboard, a dropped WebSocket and a closed page, two pages
at once (one controls, the other watches), a request without the token, a tablet-sized
viewport. With ``FALCONLFD_SCREENSHOTS=DIR`` each screen is saved there as a PNG (``make
screenshots`` writes docs/screenshots).
"""

from __future__ import annotations

import os
import pathlib
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")
playwright = pytest.importorskip("playwright.sync_api")

CHROMIUM = "/usr/bin/chromium"
if not pathlib.Path(CHROMIUM).exists():  # .ci/run and the Makefile install it; say so loudly in CI
    if os.environ.get("CI"):
        raise RuntimeError(f"{CHROMIUM} is missing: the browser tests need Debian's chromium "
                           "(apt-get install chromium; `make install-browser`)")
    pytest.skip(f"{CHROMIUM} not installed (make install-browser)", allow_module_level=True)

from falconlfd.app import DeviceOptions, Station  # noqa: E402
from falconlfd.app._serve import AppServer  # noqa: E402

# `make test` (pytest-xdist, --dist loadgroup) runs the whole module in one worker:
# one server and one chromium for the module
pytestmark = pytest.mark.xdist_group("browser")

ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run", "--disable-dev-shm-usage"]
REACH = ((0.005, -0.03, 0.11), (0.0, 0.03, 0.13))
SHOTS = os.environ.get("FALCONLFD_SCREENSHOTS")
T = 120_000  # ms: the longest wait for a state (a loaded machine is slow, never wrong)


def shot(page, name: str, full_page: bool = False) -> None:
    if SHOTS:
        d = pathlib.Path(SHOTS)
        d.mkdir(parents=True, exist_ok=True)
        page.evaluate("window.scrollTo(0, 0); const t = document.getElementById('toast'); "
                      "if (t) t.hidden = true")
        page.wait_for_timeout(150)
        page.screenshot(path=str(d / f"{name}.png"), full_page=full_page)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    opts = DeviceOptions("emulated", reach=REACH, reach_duration=1.0)
    st = Station(tmp_path_factory.mktemp("browser") / "lib", opts, approach=0.5)
    srv = AppServer(st, port=0).start()
    yield srv
    srv.close()


@pytest.fixture(scope="module")
def browser():
    with playwright.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield b
        b.close()


@pytest.fixture
def station(server):
    """The station idle, in teach mode, nobody in control, before each test."""
    st = server.station
    if st.activity is not None and st.activity.running:
        st.stop()
        if getattr(st.activity, "end", None):
            st.activity.end()
        st.activity.join(T / 1000)
    st.mode = "teach"
    st.controller = None
    st._changed()
    return st


def open_page(browser, server, **context):
    ctx = browser.new_context(viewport=context.pop("viewport", {"width": 1280, "height": 900}), **context)
    page = ctx.new_page()
    page.set_default_timeout(T)
    page.goto(server.url)
    page.wait_for_selector('body[data-live="1"]')
    return page


def wait_activity(page, value: str) -> None:
    try:
        page.wait_for_selector(f'body[data-activity="{value}"]')
    except playwright.TimeoutError:
        raise AssertionError(f"the page never showed {value!r}; it shows "
                             f"{page.evaluate('document.body.dataset.activity')!r}: "
                             f"{page.inner_text('#banner')!r}") from None


#: Recorded seconds after which the scripted hand rests again (lead 0.5 s, reach 1 s, rest).
AT_REST = 2.1


def recorded(station, seconds: float = AT_REST) -> None:
    """Wait until the recording holds ``seconds`` of samples (simulated time, not wall time)."""
    t0 = time.monotonic()
    while True:
        a = station.activity
        log = a.log if a is not None else None
        n = log.n if log is not None else 0
        if n and log.phase[n - 1] == 1 and n - log.start_index > seconds / log.dt:  # 1: recording
            return
        assert time.monotonic() - t0 < T / 1000, "the recording did not grow"
        time.sleep(0.02)


def record(page, station) -> None:
    page.click("#record")
    wait_activity(page, "record:running")
    recorded(station)
    page.click("#record-stop")
    wait_activity(page, "record:done")


def test_a_page_without_the_token_is_refused(browser, server):
    ctx = browser.new_context()
    page = ctx.new_page()
    r = page.goto(f"http://127.0.0.1:{server.port}/")
    assert r.status == 401
    assert "token" in page.content()
    r = page.goto(f"http://127.0.0.1:{server.port}/?token=not-it")
    assert r.status == 401
    ctx.close()


def test_teach_check_save_and_play_on_the_emulated_falcon(browser, server, station):
    page = open_page(browser, server)
    page.click("#record")
    wait_activity(page, "record:running")
    page.wait_for_function("Number(document.body.dataset.fps) > 0")  # live frames arrive
    recorded(station, 1.2)
    shot(page, "teach-recording")
    recorded(station)
    page.click("#record-stop")
    wait_activity(page, "record:done")
    assert "Recorded" in page.inner_text("#record-info")
    # check: three smoothing levels with their numbers, the fit over the raw recording
    page.click("#check")
    page.wait_for_selector("#check-out:not([hidden])")
    assert page.locator("#words .card").count() == 3
    page.click('#words .card[data-word="very smooth"]')
    page.wait_for_selector('#words .card[data-word="very smooth"][aria-checked="true"]')
    assert "SPARC" in page.inner_text("#numbers")
    codes = page.eval_on_selector_all("#warnings li[data-code]", "els => els.map(e => e.dataset.code)")
    assert set(codes) <= {"gap"}  # a busy machine may stall the recording for a moment; nothing else
    shot(page, "teach-check", full_page=True)
    draft = station.drafts[page.input_value("#draft")]
    assert draft.word == "very smooth"
    # preview at reduced speed: runs to its end on the robot
    page.select_option("#rate", "0.75")
    page.click("#preview")
    wait_activity(page, "preview:running")
    wait_activity(page, "preview:done")
    # save with a toy
    page.fill("#name", "Feed the bear")
    page.fill("#toy", "bear")
    page.fill("#grams-in", "30")
    page.fill("#notes", "shown by the therapist")
    page.click("#save")
    page.wait_for_selector("#save-info:has-text('Saved')")
    task = station.library.get("Feed the bear")
    assert task.toy_grams == 30 and task.notes == "shown by the therapist"
    # play: pick the task, timed mode, the on-screen switch
    page.click("#tab-play")
    page.wait_for_selector("#tasks label")
    page.check('#tasks input[value="Feed the bear"]')
    page.select_option("#mode", "timed")
    page.click("#play-start")
    wait_activity(page, "play:running")
    page.wait_for_selector("#switch:not([hidden])")
    page.wait_for_selector("#play-state:has-text('ready')")
    page.dispatch_event("#switch", "pointerdown")
    page.wait_for_timeout(80)
    page.dispatch_event("#switch", "pointerup")
    page.wait_for_selector("#events li.accepted")
    page.wait_for_selector("#play-state:has-text('moving')")
    page.wait_for_timeout(600)
    shot(page, "play-session")
    page.wait_for_selector("#events li:has-text('completed')")
    page.click("#play-end")
    wait_activity(page, "play:done")
    page.wait_for_selector("#play-summary:not([hidden])")
    row = page.inner_text("#summary tbody tr")
    assert row.split("\t")[:4] == ["Feed the bear", "1", "1", "0"]
    shot(page, "play-summary")
    with page.expect_download() as dl:
        page.click("#log-link")
    assert dl.value.suggested_filename.endswith(".h5")
    page.context.close()


def test_the_stop_button_during_motion_ramps_the_replay_to_rest(browser, server, station):
    page = open_page(browser, server)
    record(page, station)
    page.click("#check")
    page.wait_for_selector("#check-out:not([hidden])")
    page.select_option("#rate", "0.25")
    page.click("#preview")
    wait_activity(page, "preview:running")
    a = station.activity
    t0 = time.monotonic()

    def moving():  # on the trajectory, the reference faster than 10 mm/s
        log = a.log
        if log is None:
            return False
        n = log.n
        return n > log.start_index > 0 and np.linalg.norm(log.xd_d[n - 1]) > 0.01

    while not moving():
        assert time.monotonic() - t0 < T / 1000, "the preview did not reach its motion"
        time.sleep(0.01)
    page.click("#stop")
    wait_activity(page, "preview:stopped")
    log = a.log
    assert a.time_scale.sigma == 0.0 and "stop" in a.time_scale.holds
    n = log.n
    speed = np.linalg.norm(log.xd_d[log.start_index:n], axis=1)
    assert speed.max() > 0.01 and speed[-1] == 0.0  # it was moving, and the reference came to rest
    tail = speed[-250:]  # the ramp (0.3 s): the speed only falls
    assert np.all(np.diff(tail[np.argmax(tail):]) <= 1e-12)
    link = a.opened.plant.link  # the emulated Falcon received zero torque last
    assert link.commands[-1].zero
    page.context.close()


def test_escape_and_space_stop_a_recording_from_the_keyboard(browser, server, station):
    page = open_page(browser, server)
    page.focus("#record")
    page.keyboard.press("Enter")
    wait_activity(page, "record:running")
    recorded(station, 0.2)
    page.keyboard.press("Escape")
    wait_activity(page, "record:done")
    assert station.activity.draft.samples > 100
    page.check("#gravity")  # Space ticks a box (its own meaning there) ...
    page.focus("#gravity")
    page.keyboard.press(" ")
    assert not page.is_checked("#gravity") and station.activity.status == "done"
    page.focus("#record")
    page.keyboard.press("Enter")
    wait_activity(page, "record:running")
    recorded(station, 0.2)
    page.keyboard.press(" ")  # ... and stops everywhere else
    wait_activity(page, "record:done")
    page.context.close()


def test_a_dropped_websocket_and_a_closed_page_lose_nothing(browser, server, station):
    page = open_page(browser, server)
    page.click("#record")
    wait_activity(page, "record:running")
    page.wait_for_timeout(400)
    page.evaluate("S.ws.close()")  # the network drops
    page.wait_for_selector('body[data-live="0"]')
    page.wait_for_selector('body[data-live="1"]')  # and comes back
    assert station.activity.running
    page.context.close()  # the page goes away entirely
    n = station.activity.log.n
    t0 = time.monotonic()
    while station.activity.log.n <= n + 100:  # the recording goes on without any page
        assert time.monotonic() - t0 < T / 1000, "the recording stopped with the page"
        time.sleep(0.02)
    assert station.activity.running
    page = open_page(browser, server)  # a new page finds the recording and its trace
    wait_activity(page, "record:running")
    n_hist = page.evaluate("view.robot.length")
    assert n_hist > 10
    page.wait_for_function(f"view.robot.length > {n_hist}")  # the frames continue the history
    # 1.2 s recorded (simulated time) before the stop: the draft's duration then says nothing was
    # lost; it used to depend on how long the steps above took (a fast machine: about a second)
    recorded(station, 1.2)
    page.click("#record-stop")
    wait_activity(page, "record:done")
    assert station.activity.draft.duration > 1.0
    page.context.close()


def test_two_pages_one_controls_the_other_watches(browser, server, station):
    a = open_page(browser, server)
    b = open_page(browser, server)
    a.click("#record")  # the first action takes control
    wait_activity(a, "record:running")
    wait_activity(b, "record:running")
    b.wait_for_selector("#watching:not([hidden])")
    assert b.is_disabled("#check") and b.is_visible("#take-control")
    b.wait_for_function("view.robot.length > 20")  # the watcher sees the live trace
    shot(b, "watching")
    b.click("#stop")  # anyone may stop
    wait_activity(a, "record:done")
    b.click("#take-control")
    a.wait_for_selector("#watching:not([hidden])")
    assert station.controller != "" and a.is_disabled("#record")
    a.context.close()
    b.context.close()


def test_a_tablet_sized_viewport(browser, server, station):
    page = open_page(browser, server, viewport={"width": 820, "height": 1180}, device_scale_factor=2,
                     is_mobile=True, has_touch=True)
    stop = page.locator("#stop").bounding_box()
    assert stop["y"] >= 0 and stop["y"] + stop["height"] <= 1180 and stop["height"] >= 48
    for sel in ("#record", "#tab-play", "#tab-teach", "#check", "#preview", "#save"):
        box = page.locator(sel).bounding_box()
        assert box["height"] >= 48 and box["width"] >= 48, sel
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= 820  # nothing sticks out sideways
    shot(page, "tablet")
    page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
    page.wait_for_timeout(100)
    stop = page.locator("#stop").bounding_box()
    assert 0 <= stop["y"] <= 1180  # the stop button stays on screen
    page.context.close()


def test_the_api_page_is_served_by_the_package(browser, server, station):
    """/docs (Swagger UI from the swagger-ui-bundle package, no CDN) lists the endpoints."""
    page = open_page(browser, server)
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(f"http://127.0.0.1:{server.port}/docs")
    page.wait_for_selector(".swagger-ui .opblock")
    assert page.locator(".opblock").count() >= 15
    assert all(u.startswith(f"http://127.0.0.1:{server.port}/") or u.startswith("data:") for u in requests)
    shot(page, "api-docs")
    page.context.close()
