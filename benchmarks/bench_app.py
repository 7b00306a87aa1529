"""The helper's app: does a page watching the live view disturb the 1 kHz loop?

The app serves on loopback with the emulated Falcon in real time, paced as the real
Falcon is (busy wait before each deadline, SCHED_FIFO when permitted; no watchdog, as
for every simulated device, so a late cycle is measured rather than stopped). A preview
replay (the adaptive controller over a fitted 1.5 s reach, 0.75 of its speed, after a
0.5 s approach: about 3 s of loop) runs alternately with no page attached and with a
page open in headless chromium that draws the live view (the 3-D view, the traces, at the
frame rate the server sends). The same process
serves HTTP and the WebSocket and runs the loop in one of its threads, on the one core
``make bench`` pins it to; the browser runs in its own processes on the other core, as a
tablet would on its own.

Rows: the loop's period figures (p50, error p99, max, missed deadlines) without and with
the page, and the frame rate the page received (target >= 30 frames a second).
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import statistics
import tempfile
import time

from _harness import Row, verdict

REACH = ((0.005, -0.03, 0.11), (0.0, 0.03, 0.13))
CHROMIUM = "/usr/bin/chromium"
ROUNDS = 3


def _wait(pred, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise RuntimeError("benchmark: timed out")
        time.sleep(0.02)


@contextlib.contextmanager
def _other_cores():
    """Children spawned inside run on the cores other than the loop's (the browser is not on
    the loop's core, as a tablet would not be); on a one-core machine, on that core."""
    try:
        old = os.sched_getaffinity(0)
        every = set(range(os.cpu_count() or 1))
        others = every - old or every
        os.sched_setaffinity(0, others)
    except (AttributeError, OSError):
        yield
        return
    try:
        yield
    finally:
        os.sched_setaffinity(0, old)


def _preview(st, did: str) -> dict:
    st.preview(did, "bench", rate=0.75)
    a = st.activity
    a.join(60)
    if a.status != "done":
        raise RuntimeError(f"benchmark preview ended {a.status}: {a.message}")
    return a.log.period_stats()


def run() -> list[Row]:
    from falconlfd.app import DeviceOptions, Station
    from falconlfd.app._live import FRAME_HZ
    from falconlfd.app._serve import AppServer

    rows: list[Row] = []
    tmp = tempfile.TemporaryDirectory()
    opts = DeviceOptions("emulated", reach=REACH, reach_duration=1.5)
    st = Station(pathlib.Path(tmp.name) / "lib", opts, approach=0.5, device_pacing=True)
    srv = AppServer(st, port=0).start()
    try:
        d = st.record("bench")
        _wait(lambda: st.activity.log is not None and st.activity.log.n > 2600)
        st.stop()
        st.activity.join(10)
        st.check(d.id)
        alone, watched, fps = [], [], []
        browser = None
        if pathlib.Path(CHROMIUM).exists():
            with contextlib.suppress(ImportError):
                from playwright.sync_api import sync_playwright

                with _other_cores():
                    pw = sync_playwright().start()
                    browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=[
                        "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                        "--disable-component-update", "--disable-sync", "--no-first-run"])
        for _ in range(ROUNDS):
            alone.append(_preview(st, d.id))
            if browser is None:
                continue
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(srv.url)
            page.wait_for_selector('body[data-live="1"]')
            page.evaluate("window.__frames = []; S.ws.addEventListener('message', (m) => { "
                          "if (m.data.includes('\"frame\"')) window.__frames.push(performance.now()); })")
            watched.append(_preview(st, d.id))
            times = page.evaluate("window.__frames")
            if len(times) > 10:
                span = (times[-1] - times[0]) / 1000.0
                fps.append((len(times) - 1) / span)
            page.close()
        if browser is not None:
            browser.close()
            pw.stop()
    finally:
        srv.close()
        tmp.cleanup()

    def med(runs, key):
        return statistics.median(r[key] for r in runs)

    sched = "emulated Falcon, device pacing"
    base = (f"no page: error p99 {med(alone, 'error_p99') * 1e6:.0f} us, "
            f"max {med(alone, 'error_max') * 1e6:.0f} us, missed {med(alone, 'missed'):.0f}")
    rows.append(Row("app", f"1 kHz preview loop ({sched}), no page: period p50",
                    med(alone, "period_p50") * 1e6, "us"))
    rows.append(Row("app", "  no page: period error p99", med(alone, "error_p99") * 1e6, "us"))
    rows.append(Row("app", "  no page: period error max", med(alone, "error_max") * 1e6, "us"))
    rows.append(Row("app", "  no page: missed deadlines", med(alone, "missed"), "cycles"))
    if watched:
        rows.append(Row("app", "  page attached: period p50", med(watched, "period_p50") * 1e6, "us"))
        p99 = med(watched, "error_p99") * 1e6
        rows.append(Row("app", "  page attached: period error p99", p99, "us", base, "<= 100 us",
                        verdict(p99, 100.0)))
        rows.append(Row("app", "  page attached: period error max", med(watched, "error_max") * 1e6, "us"))
        rows.append(Row("app", "  page attached: missed deadlines", med(watched, "missed"), "cycles", "",
                        "0", verdict(med(watched, "missed"), 0.0)))
        if fps:
            f = statistics.median(fps)
            rows.append(Row("app", "  live view frames received by the page", f, "1/s",
                            f"server sends {FRAME_HZ:.0f}/s", ">= 30",
                            verdict(f, 30.0, higher_is_better=True)))
    else:
        rows.append(Row("app", "  page attached", float("nan"), "",
                        "not measured: no chromium or playwright"))
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
