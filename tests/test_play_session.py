"""Play sessions end to end on the simulator and the emulated Falcon, from scripted input in
virtual time (deterministic: event times are loop times); the session log; the CLI."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from falconlfd.cli import main
from falconlfd.geometry import HOME
from falconlfd.library import Segment, TaskLibrary
from falconlfd.loop import LED_BLUE, LED_GREEN, LED_RED
from falconlfd.play import Item, PlaySession, load_session_log, summarize
from falconlfd.play.inputs import ScriptInput
from falconlfd.sim import FalconSimulator
from falconlfd.storage import save_trajectory
from falconlfd.trajectory import minimum_jerk_trajectory

P0 = np.array(HOME)
P1 = P0 + np.array([0.03, 0.0, 0.01])


@pytest.fixture(scope="module")
def traj():
    return minimum_jerk_trajectory(P0, P1, 1.0, rate=1000.0)


@pytest.fixture(scope="module")
def back():
    return minimum_jerk_trajectory(P1, P0, 1.0, rate=1000.0)


def script(tmp_path, rows, name="ev.csv"):
    p = tmp_path / name
    p.write_text("time_s,switch,event\n" + "\n".join(f"{t},{s},{e}" for t, s, e in rows) + "\n")
    return ScriptInput(p)


def play(items, rows, tmp_path, *, mode="momentary", device="sim", until_time=6.0, log=True, **kw):
    s = PlaySession(items=items, device=device, realtime=False, mode=mode, inputs=[script(tmp_path, rows)],
                    until_time=until_time, log_dir=tmp_path / "log" if log else None, force=True, **kw)
    sub = s.subscribe(100_000)
    s.start()
    summary = s.wait(600)
    msgs = list(sub)
    return summary, msgs


def decisions(msgs):
    return [(m["t_event"], m["kind"], m["switch"], m["accepted"], m["reason"])
            for m in msgs if m["type"] == "event"]


# one script per mode that completes exactly one task and shows the mode's own rule
MODE_SCRIPTS = {
    "momentary": [(0.2, 1, "press"), (0.6, 1, "release"), (1.2, 1, "press"), (4.0, 1, "release")],
    "latched": [(0.2, 1, "press"), (0.3, 1, "release"), (0.6, 1, "press"), (0.7, 1, "release"),
                (1.2, 1, "press"), (1.3, 1, "release")],
    "timed": [(0.2, 1, "press"), (0.3, 1, "release"), (0.6, 1, "press"), (0.7, 1, "release")],
    "scan": [(0.5, 1, "press"), (0.6, 1, "release"), (0.9, 1, "press"), (1.0, 1, "release")],
    "step-scan": [(0.2, 1, "press"), (0.3, 1, "release"), (0.5, 2, "press"), (0.6, 2, "release"),
                  (0.9, 2, "press"), (1.0, 2, "release")],
}


@pytest.mark.parametrize("device", ["sim", "emulated"])
@pytest.mark.parametrize("mode", list(MODE_SCRIPTS))
def test_each_mode_from_a_script_on_each_device(mode, device, traj, back, tmp_path):
    items = [Item.whole("reach", traj), Item.whole("back", back)]
    summary, msgs = play(items, MODE_SCRIPTS[mode], tmp_path, mode=mode, device=device, until_tasks=1,
                         until_time=None, scan_interval=0.3)
    assert summary["tasks_completed"] == 1 and summary["tasks_stopped"] == 0, summary
    assert summary["end_cause"] == "tasks done"
    d = decisions(msgs)
    if mode == "momentary":  # release pauses, the next press resumes from there
        assert [r for *_, r in d] == ["start", "pause", "resume"]  # the session ends at the completion
    elif mode == "latched":
        kept = [r for *_, r in d if r != "ignored: latched (releases do nothing)"]
        assert kept == ["start", "pause", "resume"]
    elif mode == "timed":
        assert [r for *_, r in d][:3] == ["start", "ignored: timed (runs to its end)",
                                          "ignored: moving (a press during motion never queues a task)"]
    elif mode == "scan":  # 0.5 s with a 0.3 s scan: item 1 highlighted, selected
        assert d[0][-1] == "select item 1" and summary["tasks"][0]["item"] == "back"
        hl = [m for m in msgs if m["type"] == "highlight"]
        assert [h["item"] for h in hl[:2]] == [0, 1]
    else:  # step once to item 1, select it; the second select comes during motion
        assert [r for *_, r in d if not r.startswith("ignored: step scan")][:3] == [
            "step to item 1", "select item 1", "ignored: moving (a press during motion never queues a task)"]
        assert summary["tasks"][0]["item"] == "back"
    log = summarize(tmp_path / "log" / "session.h5")
    assert log["tasks_completed"] == 1 and log["complete"] and log["events"] == len(d)


@pytest.mark.parametrize(("rows", "completed"), [
    ([(0.2, 1, "press"), (0.3, 1, "release")], 1),  # timed: the task runs to its end, then nothing more
    ([(0.2, 1, "press"), (0.5, 1, "release")], 0),  # momentary: released mid-task, paused for good
])
def test_a_spent_script_ends_a_session_with_no_until_time(traj, tmp_path, rows, completed):
    # no mode starts or resumes a task without an input: once the script has played, the
    # session ends (it used to hold the grip for ever in virtual time); a paused task is stopped
    mode = "timed" if completed else "momentary"
    summary, _ = play([Item.whole("reach", traj)], rows, tmp_path, mode=mode, until_time=None)
    assert summary["end_cause"] == "script ended", summary
    assert summary["tasks_started"] == 1 and summary["tasks_completed"] == completed
    assert summary["duration"] < 10.0  # ended by the rule, not by a cap (no cap was given)
    if not completed:
        assert summary["tasks"][0]["cause"] == "script ended"
    assert summarize(tmp_path / "log" / "session.h5")["end_cause"] == "script ended"


def test_momentary_release_stops_within_the_stop_time_and_resumes_from_there(traj, tmp_path):
    rows = [(0.2, 1, "press"), (0.7, 1, "release"), (2.0, 1, "press"), (5.0, 1, "release")]
    summary, _ = play([Item.whole("reach", traj)], rows, tmp_path, until_tasks=1, until_time=None)
    runs = load_session_log(tmp_path / "log" / "session.h5", runs=True)["runs"]
    t = runs["plant_t"]
    tau = runs["t"]
    speed_d = np.linalg.norm(runs["xd_d"], axis=1)
    # the reference's own time stops advancing within 0.3 s of the release and holds until the press
    held = (t >= 0.7 + 0.3 + 0.002) & (t < 2.0)
    assert held.sum() > 900
    assert np.ptp(tau[held]) < 1e-9 and np.all(speed_d[held] == 0.0)
    slowing = (t > 0.7) & (t < 0.7 + 0.3)
    assert np.all(np.diff(tau[slowing]) >= 0)  # never backwards
    assert tau[held][0] < 1.0 and summary["tasks"][0]["tau_end"] == pytest.approx(1.0)
    # smooth: the reference's acceleration and jerk have no step at the pause: the jerk (per ms)
    # changes by a small part of its peak from one cycle to the next (a step would be all of it)
    acc = runs["xdd_d"][(t > 0.6) & (t < 1.1)]
    jerk = np.diff(acc, axis=0) / 1e-3
    assert np.max(np.linalg.norm(np.diff(acc, axis=0), axis=1)) < 0.1  # m/s^2 per ms
    # (here 7.5 of 61 m/s^3; the cubic ramp stepped the jerk by all of it at the ramp's ends)
    assert np.max(np.linalg.norm(np.diff(jerk, axis=0), axis=1)) < 0.3 * np.max(np.linalg.norm(jerk, axis=1))
    # the grip holds: the true position barely moves while held
    x = runs["truth_x"][held]
    assert np.max(np.linalg.norm(x - x[-1], axis=1)) < 1e-3


def test_a_release_at_speed_comes_to_rest_within_the_stop_time_without_overshoot(tmp_path):
    # the fast case of benchmarks/bench_play.py: a 60 mm reach in 0.6 s, released at its peak
    # speed (about 180 mm/s); virtual time, so the figures are the same on any machine
    fast = minimum_jerk_trajectory(P0, P0 + np.array([0.06, 0.0, 0.0]), 0.6, rate=1000.0)
    t_rel = 0.5 + 0.2 + 0.3 - 0.1  # press + start ramp (0.2 s) + half the reach - the ramp's lag
    summary, _ = play([Item.whole("reach", fast)], [(0.5, 1, "press"), (t_rel, 1, "release")], tmp_path,
                      until_time=t_rel + 1.5)
    runs = load_session_log(tmp_path / "log" / "session.h5", runs=True)["runs"]
    t, x, v = runs["plant_t"], runs["truth_x"], runs["truth_v"]
    k = int(np.flatnonzero(t >= t_rel)[0])
    assert np.linalg.norm(v[k]) > 0.17  # released at speed
    u = runs["xd_d"][k] / np.linalg.norm(runs["xd_d"][k])
    k_ref = k + int(np.flatnonzero(np.linalg.norm(runs["xd_d"][k:], axis=1) == 0.0)[0])
    assert t[k_ref] - t_rel <= 0.075 + 0.002  # the reference stands still after the stop's ramp
    x_hold = runs["x_d"][k_ref]
    # at rest within the stop time (0.3 s): from then on within 0.2 mm of where it ends, under 2 mm/s
    after = t >= t_rel + 0.3
    assert np.max(np.linalg.norm(x[after] - x[-1], axis=1)) < 2e-4
    assert np.max(np.linalg.norm(v[after], axis=1)) < 2e-3
    # no overshoot beyond 1 mm past the point where the reference stopped, along the motion
    assert np.max((x[k:] - x_hold) @ u) < 1e-3
    assert not summary["tasks"][0]["completed"]


def test_spasm_double_presses_are_locked_out(traj, tmp_path):
    rows = [(0.2, 1, "press"), (0.5, 1, "release"), (0.6, 1, "press"), (0.65, 1, "release"),
            (3.0, 1, "press"), (3.1, 1, "release"), (3.2, 1, "press"), (3.25, 1, "release")]
    from falconlfd.play import FilterSettings

    summary, msgs = play([Item.whole("reach", traj)], rows, tmp_path, mode="timed", until_time=6.0,
                         filters=FilterSettings(lockout=1.0))
    d = decisions(msgs)
    assert [r for *_, a, r in d if not a] == ["lockout", "not pressed", "lockout", "not pressed"]
    assert summary["tasks_started"] == 2 and summary["tasks_completed"] == 2
    assert summary["filter_reasons"] == {"lockout": 2, "not pressed": 2}


def test_acceptance_time_drops_short_hits(traj, tmp_path):
    from falconlfd.play import FilterSettings

    rows = [(0.2, 1, "press"), (0.3, 1, "release"), (1.0, 1, "press"), (1.6, 1, "release")]
    summary, msgs = play([Item.whole("reach", traj)], rows, tmp_path, mode="timed", until_time=4.0,
                         filters=FilterSettings(acceptance=0.4))
    assert summary["tasks_started"] == 1
    assert summary["tasks"][0]["t_start"] == pytest.approx(1.4, abs=1e-9)  # counted once held 0.4 s
    assert "too short" in summary["filter_reasons"]


def test_presses_during_motion_never_queue_and_a_switch_held_through_the_end(traj, back, tmp_path):
    items = [Item.whole("reach", traj), Item.whole("back", back)]
    # momentary, switch 1 held from 0.2 s through the task's end (about 1.35 s) until 3 s, a
    # press of switch 2 during the motion; then a fresh press plays the next item
    rows = [(0.2, 1, "press"), (0.5, 2, "press"), (0.6, 2, "release"), (1.0, 1, "press"),
            (3.0, 1, "release"), (3.5, 1, "press"), (6.0, 1, "release")]
    summary, msgs = play(items, rows, tmp_path, until_time=7.0)
    assert [(t["item"], t["t_start"], t["completed"]) for t in summary["tasks"]] == [
        ("reach", 0.2, True), ("back", 3.5, True)]
    assert summary["tasks"][0]["t_end"] < 3.0  # ended while the switch was still held
    d = decisions(msgs)
    assert d[1][-1] == "ignored: moving (a press during motion never queues a task)"
    assert d[2][-1] == "ignored: switch 1 still held"  # hold to run: any held switch keeps it going
    assert d[3][2:] == (1, False, "already pressed")  # no key-up: the repeat of a held switch
    assert d[4][1:] == ("release", 1, True, "ignored: ready")  # the release after the end: nothing


def test_separate_stop_always_stops(traj, tmp_path):
    for mode in ("timed", "latched", "momentary"):
        rows = [(0.2, 1, "press"), (0.5, 9, "press"), (0.6, 9, "release")]
        if mode != "momentary":
            rows.insert(1, (0.3, 1, "release"))
        d = tmp_path / mode
        d.mkdir()
        summary, msgs = play([Item.whole("reach", traj)], rows, d, mode=mode, until_time=2.0,
                             stop_switches={9})
        assert summary["tasks_stopped"] == 1 and summary["tasks_completed"] == 0, mode
        end = summary["tasks"][0]
        assert end["cause"] == "stop from script:ev.csv"
        assert 0.5 < end["t_end"] <= 0.5 + 0.3 + 0.002  # within the stop time


def test_approach_payload_carry_over_and_leds(traj, back, tmp_path):
    class Recorder:
        """A plant that records the LED bits of every command (the child's feedback)."""

        def __init__(self, plant):
            self.p, self.dt, self.realtime, self.name = plant, plant.dt, plant.realtime, plant.name
            self.leds = []

        def reset(self):
            return self.p.reset()

        def step(self, tau, leds=0):
            self.leds.append(leds)
            return self.p.step(tau, leds)

        def close(self):
            self.p.close()

    from falconlfd.units import GRAMS_PER_MASS_UNIT

    toy = [0.0]
    sim = FalconSimulator(payload=lambda t: toy[0], seed=1)
    rec = Recorder(sim)
    far = minimum_jerk_trajectory(P0 + [0.0, 0.03, -0.01], P0, 1.0, rate=1000.0)
    items = [Item.whole("reach", traj, 25.0), Item.whole("far", far, 25.0)]
    rows = [(0.2, 1, "press"), (0.3, 1, "release"), (3.0, 1, "press"), (3.1, 1, "release"), (5.0, 9, "press")]
    s = PlaySession(items=items, plant=rec, realtime=False, mode="timed", inputs=[script(tmp_path, rows)],
                    until_time=7.0, stop_switches={9}, log_dir=tmp_path / "log")
    s._on_start = lambda item: toy.__setitem__(0, (item.toy_grams or 0) / GRAMS_PER_MASS_UNIT)
    s.start()
    summary = s.wait(600)
    t1, t2 = summary["tasks"]
    from falconlfd.control import make_controller

    gamma0 = make_controller("adaptive").gamma0  # no toy (the payload range's default start)
    assert t1["gamma_start"] == pytest.approx(gamma0)  # the controller's gamma0, once per session
    assert t2["gamma_start"] != pytest.approx(gamma0) and t2["gamma_start"] > gamma0  # carried over
    assert abs(t2["gamma_start"] - t1["gamma_end"]) < 0.1
    # the estimate in grams of toy: none at the start, the 25 g toy's learnt by the end of the
    # first task and carried into the second; the log's task table and the summary agree
    print("toy grams", t1["toy_g_start"], t1["toy_g_end"], t2["toy_g_start"], summary["payload_g_end"])
    assert abs(t1["toy_g_start"]) < 1.0
    assert 10.0 < t1["toy_g_end"] < 40.0
    assert t2["toy_g_start"] == pytest.approx(t1["toy_g_end"], abs=5.0)
    assert summary["payload_g_end"] == pytest.approx(t2["toy_g_end"])
    logged = load_session_log(tmp_path / "log" / "session.h5")["tasks"]
    assert [r["toy_g_end"] for r in logged] == pytest.approx([t1["toy_g_end"], t2["toy_g_end"]])
    runs = load_session_log(tmp_path / "log" / "session.h5", runs=True)["runs"]
    second = runs["number"] == 2
    assert np.any(runs["phase"][second] == 0) and not np.any(runs["phase"][runs["number"] == 1] == 0)
    leds = np.array(rec.leds)
    k = np.arange(len(leds)) + 1  # step k carries the command of cycle k - 1
    assert leds[(k > 10) & (k < 150)].tolist() == [LED_GREEN] * 139  # ready
    assert np.all(leds[(k > 400) & (k < 900)] == LED_BLUE)  # moving
    # stopping (the stop's ramp: a quarter of the 0.3 s stop time), then stopped for 1 s
    assert np.all(leds[(k > 5010) & (k < 6060)] == LED_RED)
    assert np.all(leds[(k > 6400) & (k < 6900)] == LED_GREEN)  # ready again
    assert t2["cause"] == "stop from script:ev.csv" and not t2["completed"]


def test_segments_played_one_by_one_end_at_rest(traj, tmp_path):
    items = [Item("reach/a", "reach", traj, 0.0, 0.5, "a"), Item("reach/b", "reach", traj, 0.5, 1.0, "b")]
    rows = [(0.2, 1, "press"), (0.3, 1, "release"), (2.0, 1, "press"), (2.1, 1, "release")]
    summary, _ = play(items, rows, tmp_path, mode="timed", until_tasks=2, until_time=None)
    a, b = summary["tasks"]
    assert a["item"] == "reach/a" and b["item"] == "reach/b" and a["completed"] and b["completed"]
    runs = load_session_log(tmp_path / "log" / "session.h5", runs=True)["runs"]
    first = runs["number"] == 1
    # segment a ends mid-trajectory: ramped to rest near its end, never past it
    assert runs["t"][first].max() <= 0.5 + 1e-12 and runs["t"][first].max() > 0.45
    assert np.linalg.norm(runs["xd_d"][first][-1]) < 1e-4  # m/s: at rest (the ramp lands on the end)


def test_session_log_survives_a_crash(tmp_path):
    # the child crashes (os._exit) right after the first flush that holds more than 300 rows of
    # the running replay: no sleep guessing when the pump thread flushes (it used to sleep 0.6 s
    # and hope a flush came, and that the 1 s task had not ended meanwhile on a loaded machine)
    path = tmp_path / "traj.h5"
    save_trajectory(minimum_jerk_trajectory(P0, P1, 4.0, rate=1000.0), path)
    code = textwrap.dedent(f"""
        import os
        from falconlfd.play import Item, PlaySession, sessionlog
        from falconlfd.storage import load_trajectory
        from falconlfd.play.inputs import ScriptInput
        import pathlib
        flush, task_ended = sessionlog.SessionLog.flush, sessionlog.SessionLog.task_ended
        def crash_after_flush(self):
            flush(self)
            if self.rows > 300:
                os._exit(8 if getattr(self, "ended", False) else 9)
        def note_end(self, *args):
            self.ended = True
            task_ended(self, *args)
        sessionlog.SessionLog.flush, sessionlog.SessionLog.task_ended = crash_after_flush, note_end
        p = pathlib.Path({str(tmp_path)!r}) / "ev.csv"
        p.write_text("0.2,1,press\\n0.3,1,release\\n")
        s = PlaySession(items=[Item.whole("reach", load_trajectory({str(path)!r}))], device="sim",
                        realtime=True, mode="timed", inputs=[ScriptInput(p)],
                        log_dir={str(tmp_path / "log")!r})
        s.start()
        s.wait(300)
        os._exit(7)  # the session ended with no flush of 300 rows
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 9, r.stderr  # 8: the 4 s task ended before a flush of 300 rows
    s = summarize(tmp_path / "log" / "session.h5")
    assert not s["complete"]
    assert s["events"] == 2 and s["events_accepted"] == 2
    assert s["tasks_started"] == 1 and s["tasks"][0]["cause"] == "running"
    runs = load_session_log(tmp_path / "log" / "session.h5", runs=True)["runs"]
    assert runs["t"].size > 300  # the replay's rows up to the last flush
    assert main(["show", str(tmp_path / "log")]) == 0


@pytest.fixture()
def library(tmp_path, traj, back):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    save_trajectory(traj, a)
    save_trajectory(back, b)
    with TaskLibrary(tmp_path / "lib", create=True) as lib:
        lib.add("reach", a, toy_name="duck", toy_grams=40, segments=[Segment("out", 0.0, 0.6),
                                                                      Segment("in", 0.6, 1.0)])
        lib.add("back", b)
    return tmp_path / "lib"


def test_cli_play_and_show(library, tmp_path, capsys):
    ev = tmp_path / "ev.csv"
    ev.write_text("time_s,switch,event\n0.2,1,press\n0.3,1,release\n2,1,press\n2.1,1,release\n")
    log = tmp_path / "out"
    assert main(["play", str(library), "reach", "--device", "sim", "--no-realtime", "--input", f"script:{ev}",
                 "--mode", "timed", "--until", "2", "--log", str(log), "--json"]) == 0
    out = capsys.readouterr().out
    assert "tasks: 2 started, 2 completed" in out
    s = json.loads((log / "summary.json").read_text())
    assert [t["item"] for t in s["tasks"]] == ["reach/out", "reach/in"] and s["end_cause"] == "tasks done"
    assert main(["show", str(log / "session.h5")]) == 0
    assert "#2 reach/in" in capsys.readouterr().out
    # the log exists now: refused without --force
    assert main(["play", str(library), "--no-realtime", "--input", f"script:{ev}", "--until", "1",
                 "--log", str(log)]) == 2
    assert "--force" in capsys.readouterr().err


@pytest.mark.parametrize(("args", "message"), [
    (["--json"], "--json writes summary.json"),
    (["--input", "telepathy"], "unknown input 'telepathy'"),
    (["--input", "script:nope.csv"], "no such script file"),
    (["--mode", "hop"], "--mode 'hop'"),
    (["--until", "soon"], "--until 'soon'"),
    (["--input", "evdev:No Such Switch Box"], "no input device named"),
    (["--switch-filter", "2:wait=1"], "'wait' is not acceptance"),
    (["--switch-filter", "x"], "expected SWITCH:NAME=SECONDS"),
    (["--controller", "gravity"], "--controller 'gravity': choose one of adaptive, computed_torque, pd"),
    (["--stop-switch", "0"], "--stop-switch"),
    (["--stop-switch", "17"], "--stop-switch"),
    (["--input", "keyboard", "--no-key-up"],
     "--no-key-up: momentary (hold to run) needs the switch's release"),
    (["--input", "keyboard", "--no-key-up", "--mode", "latched", "--acceptance", "0.3"],
     "--no-key-up: an acceptance time needs the switch's release"),
])
def test_cli_play_errors(library, args, message, capsys):
    base = ["play", str(library), "--no-realtime"]
    if "--input" not in args:
        base += ["--input", "script:nope.csv"] if message != "no such script file" else []
    assert main(base + args) == 2
    assert message in capsys.readouterr().err


def test_no_key_up_input_in_latched_mode_toggles_on_each_press(traj, tmp_path):
    # a switch interface in "no auto release" mode: presses only, never a key-up
    rows = [(0.2, 1, "press"), (0.6, 1, "press"), (1.5, 1, "press")]
    summary, msgs = play([Item.whole("reach", traj)], rows, tmp_path, mode="latched", until_tasks=1,
                         until_time=None, no_key_up=True)
    assert summary["tasks_completed"] == 1 and summary["notices"] == []
    d = decisions(msgs)
    presses = [x for x in d if x[1] == "press"]
    assert [x[3] for x in presses] == [True, True, True]  # none "already pressed"
    assert [x[4] for x in presses] == ["start", "pause", "resume"]
    assert sum(1 for x in d if x[1] == "release" and x[3]) == 3  # each press released with it
    assert load_session_log(tmp_path / "log" / "session.h5")["meta"]["no_key_up"] is True


def test_a_press_with_no_release_in_between_is_reported(traj, tmp_path):
    notes = []
    rows = [(0.2, 1, "press"), (0.6, 1, "press")]
    summary, msgs = play([Item.whole("reach", traj)], rows, tmp_path, until_time=2.0, notify=notes.append)
    assert summary["filter_reasons"] == {"already pressed": 1}
    (note,) = summary["notices"]
    assert "seems to send no key-up" in note and "Momentary (hold to run) cannot work" in note
    assert notes == [note] and [m["message"] for m in msgs if m["type"] == "notice"] == [note]


def test_cli_per_switch_filters_are_used_and_logged(library, tmp_path, capsys):
    ev = tmp_path / "ev.csv"
    # switch 2 has a lock-out, switch 1 none: the same double hit counts on 1, not on 2
    ev.write_text("0.2,2,press\n0.3,2,release\n0.4,2,press\n0.45,2,release\n"
                  "3,1,press\n3.1,1,release\n")
    log = tmp_path / "out"
    assert main(["play", str(library), "back", "--no-realtime", "--input", f"script:{ev}", "--mode", "timed",
                 "--switch-filter", "2:lockout=1.0", "--until", "6s", "--log", str(log),
                 "--debounce", "0"]) == 0
    s = summarize(log / "session.h5")
    assert s["filter_reasons"]["lockout"] == 1
    assert s["meta"]["filters"]["per_switch"]["2"]["lockout"] == 1.0


def test_script_errors_name_the_line(tmp_path):
    from falconlfd.errors import InputError

    p = tmp_path / "bad.csv"
    for text, msg in [("0.5,1,push\n", "line 1: event 'push'"), ("x,1,press\n", "line 1: time_s 'x'"),
                      ("1,1,press\n0.5,1,release\n", "line 2: times must not decrease"),
                      ("1,0,press\n", "switch numbers run from 1"), ("1,1\n", "expected 3 fields")]:
        p.write_text(text)
        with pytest.raises(InputError, match=msg):
            ScriptInput(p)


def test_api_actions_from_another_thread(traj, tmp_path):
    # in real time the actions race the motion: 'back' lasts 20 s (it is stopped long before),
    # so a reader thread starved on a loaded machine still acts while it moves (with the 1 s
    # 'back', a reply later than the motion found the task ended: a 'start: reach' instead)
    back = minimum_jerk_trajectory(P1, P0, 20.0, rate=1000.0)
    items = [Item.whole("reach", traj), Item.whole("back", back)]
    s = PlaySession(items=items, device="sim", realtime=True, mode="timed", inputs=[])
    sub = s.subscribe(10_000)
    s.start()
    s.start_task("back")  # refused: the robot is still settling
    seen = []
    started = False
    for m in sub:
        seen.append(m)
        if m["type"] == "state" and m["status"] == "ready" and not started:
            started = True
            s.start_task("back")  # from rest: starts (with an approach: 'back' starts at P1)
        if m["type"] == "task_start":
            s.start_task("reach")  # during motion: never queued
            s.pause()
        if m["type"] == "state" and m["status"] == "paused" and m.get("sigma") == 0.0:
            s.resume()
            s.stop()
        if m["type"] == "task_end":
            s.close()
    ev = [m for m in seen if m["type"] == "event"]
    assert [e["reason"] for e in ev][:4] == [
        "refused: starting (the robot settles before the first task)", "start: back",
        "ignored: moving (a start during motion never queues)", "pause"]
    ends = [m for m in seen if m["type"] == "task_end"]
    assert len(ends) == 1 and ends[0]["cause"] == "stop from app"
    assert seen[-1]["type"] == "ended" and seen[-1]["end_cause"] == "the helper"


def test_a_device_fault_ends_the_session_with_a_safety_event(traj, tmp_path):
    from falconlfd.device import emulated_falcon

    dev = emulated_falcon(realtime=False, homed=True, seed=0)
    dev.link.schedule(0.6, "unplug")  # mid-task (simulated time)
    rows = [(0.2, 1, "press"), (0.3, 1, "release")]
    s = PlaySession(items=[Item.whole("reach", traj)], plant=dev, device="emulated", realtime=False,
                    mode="timed", inputs=[script(tmp_path, rows)], log_dir=tmp_path / "log")
    s.start()
    summary = s.wait(600)
    dev.close()
    assert summary["error"] is not None and summary["safety_events"], summary
    t = summary["tasks"][0]
    assert not t["completed"] and t["cause"] != "completed"
    log = summarize(tmp_path / "log" / "session.h5")
    assert log["safety_events"] and log["tasks_stopped"] == 1 and log["complete"]


def test_mujoco_plant_session(traj, tmp_path):
    pytest.importorskip("mujoco")
    rows = [(0.2, 1, "press"), (0.3, 1, "release")]
    summary, _ = play([Item.whole("reach", traj)], rows, tmp_path, mode="timed", device="mujoco",
                      until_tasks=1, until_time=None)
    assert summary["tasks_completed"] == 1 and summary["error"] is None


def test_scan_cue_tone_is_a_wav():
    import io
    import wave

    from falconlfd.play.sound import tone_wav

    with wave.open(io.BytesIO(tone_wav(3)), "rb") as w:
        assert w.getnchannels() == 1 and w.getframerate() == 22050 and w.getnframes() == int(0.25 * 22050)
    assert tone_wav(0) != tone_wav(1)  # a pitch per item


# The child starts as at a terminal, with Python's own Ctrl-C handler: a child inherits an
# ignored SIGINT (a suite started in the background by a shell without job control, as CI
# runners and `cmd &` in a script do, ignores SIGINT and SIGQUIT), and a Ctrl-C test then
# saw its child run to the end (exit 0).
_PLAY_CLI = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
             "from falconlfd.cli import main; sys.exit(main(sys.argv[1:]))")


@pytest.mark.parametrize(("sig", "code", "name"),
                         [(signal.SIGINT, 130, "Ctrl-C"), (signal.SIGTERM, 143, "SIGTERM")])
@pytest.mark.parametrize("when", [b"\r", b"play: "])
def test_cli_play_interrupted_exits_with_the_signal_code(library, tmp_path, capsys, sig, code, name, when):
    """A signal during a real-time play session (sent once the status line shows it running, or as
    soon as the session is announced, while the device may still be opening) ends the session:
    exit 130 or 143 (it was 0, and a Ctrl-C while the device opened left the process hanging),
    and the session log so far is readable by `show`."""
    ev = tmp_path / "ev.csv"
    ev.write_text("time_s,switch,event\n0.2,1,press\n0.3,1,release\n")
    log = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", _PLAY_CLI, "play", str(library), "reach", "--device", "sim",
                          "--input", f"script:{ev}", "--log", str(log), "--status"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    err = bytearray()
    try:
        while when not in err:
            b = p.stderr.read1(4096)
            assert b, f"ended before the signal (exit {p.wait()}): {bytes(err).decode(errors='replace')}"
            err.extend(b)
        p.send_signal(sig)
        out, rest = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    text = (bytes(err) + rest).decode(errors="replace")
    assert p.returncode == code, text
    assert f"interrupted ({name})" in text
    assert "Traceback" not in text
    if when == b"\r" or (log / "session.h5").exists():
        assert main(["show", str(log / "session.h5")]) == 0
        assert "session log" in capsys.readouterr().out
    else:  # the signal came before the loop started: said so, by play or by the entry point
        assert "before the session started" in text or "files are written whole or not at all" in text


def test_public_end_and_the_running_tasks_log(traj, tmp_path):
    # the app's live view and its "end session" go through these two, never the engine
    from falconlfd.loop import RunLog

    back = minimum_jerk_trajectory(P1, P0, 20.0, rate=1000.0)  # long: stopped long before its end
    s = PlaySession(items=[Item.whole("reach", traj), Item.whole("back", back)], device="sim",
                    realtime=True, mode="timed", inputs=[])
    assert s.current_run_log() is None  # not started
    sub = s.subscribe(10_000)
    s.start()
    logs, seen, started = [], [], False
    for m in sub:
        seen.append(m)
        if m["type"] == "state" and m["status"] == "ready" and not started:
            started = True
            s.start_task("back")
        if m["type"] == "task_start":
            logs.append(s.current_run_log())
            s.end("ended by the test")
    assert len(logs) == 1 and isinstance(logs[0], RunLog) and logs[0].n > 0
    assert s.current_run_log() is None  # the session is over
    ends = [m for m in seen if m["type"] == "task_end"]
    assert len(ends) == 1 and not ends[0]["completed"]
    assert seen[-1]["type"] == "ended" and "ended by the test" in seen[-1]["end_cause"]
    s.end()  # after the end: a no-op


def test_cli_show_plot_and_export_of_a_session_log_are_refused(library, tmp_path, capsys):
    """`show SESSION --plot x.png` exited 0 without writing x.png; `export SESSION` called
    falconlfd's own session log "not a falconlfd file"."""
    ev = tmp_path / "ev.csv"
    ev.write_text("time_s,switch,event\n0.2,1,press\n0.3,1,release\n")
    log = tmp_path / "out"
    assert main(["play", str(library), "reach", "--no-realtime", "--input", f"script:{ev}", "--until", "2s",
                 "--log", str(log)]) == 0
    capsys.readouterr()
    assert main(["show", str(log / "session.h5"), "--plot", str(tmp_path / "s.png")]) == 2
    assert "is a play session log" in capsys.readouterr().err and not (tmp_path / "s.png").exists()
    assert main(["export", str(log / "session.h5"), "-o", str(tmp_path / "s.csv")]) == 2
    err = capsys.readouterr().err
    assert "is a play session log" in err and "not a falconlfd file" not in err
    assert not (tmp_path / "s.csv").exists()
