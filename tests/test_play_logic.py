"""Play filters and modes as pure state machines on a fake clock (no device, no sleeps)."""

from __future__ import annotations

import pytest

from falconlfd.errors import InputError
from falconlfd.play import FilterBank, FilterSettings, InputEvent, SwitchFilter, make_mode
from falconlfd.play.inputs import parse_keymap, parse_markers


def ev(t, kind="press", switch=1, **kw):
    return InputEvent(t, kind, switch, "test", **kw)


def run(f: SwitchFilter, events, until=None):
    out = []
    for e in events:
        out += f.feed(e)
    if until is not None:
        out += f.tick(until)
    return [(d.event.kind, round(d.event.t, 6), d.accepted, d.reason, round(d.t, 6)) for d in out]


# ---------------------------------------------------------------------------------- filters
def test_every_event_gets_one_decision_and_repeats_never_count():
    f = SwitchFilter()
    got = run(f, [ev(0.0), ev(0.1, repeat=True), ev(0.2, repeat=True), ev(0.5, "release")])
    assert got == [("press", 0.0, True, "accepted", 0.0), ("press", 0.1, False, "autorepeat", 0.1),
                   ("press", 0.2, False, "autorepeat", 0.2), ("release", 0.5, True, "accepted", 0.5)]


def test_acceptance_time_counts_a_held_press_late_and_drops_a_short_one():
    f = SwitchFilter(FilterSettings(acceptance=0.3))
    got = run(f, [ev(0.0), ev(0.1, "release")])
    assert [g[3] for g in got] == ["too short", "not counted (press too short)"]
    assert not f.down
    got = run(f, [ev(1.0)], until=1.29)
    assert got == [] and f.pending
    got = run(f, [], until=1.31)
    assert got == [("press", 1.0, True, "accepted", 1.3)]
    assert f.down


def test_lockout_against_spasm_double_presses():
    f = SwitchFilter(FilterSettings(lockout=1.0))
    # a spasm: press, release, and a second hit 0.15 s later; then a deliberate press 1.2 s after
    got = run(f, [ev(0.0), ev(0.4, "release"), ev(0.55), ev(0.6, "release"), ev(1.6), ev(2.0, "release")])
    assert [(g[0], g[2], g[3]) for g in got] == [
        ("press", True, "accepted"), ("release", True, "accepted"), ("press", False, "lockout"),
        ("release", False, "not pressed"), ("press", True, "accepted"), ("release", True, "accepted")]


def test_debounce_ignores_bounce_and_settles_on_the_final_state():
    f = SwitchFilter(FilterSettings(debounce=0.05))
    got = run(f, [ev(0.0), ev(0.01, "release"), ev(0.02)], until=0.2)
    assert [(g[0], g[2], g[3]) for g in got] == [("press", True, "accepted"), ("release", False, "debounce"),
                                                  ("press", False, "debounce")]
    assert f.down
    # a bounce on release that settles released: the release is taken when it settles
    got = run(f, [ev(1.0, "release"), ev(1.01), ev(1.02, "release")], until=1.2)
    assert [(g[0], g[2], g[3]) for g in got] == [("release", True, "accepted"), ("press", False, "debounce"),
                                                  ("release", False, "debounce")]
    assert not f.down
    # a release inside the debounce window of the press that stays released: taken when the
    # window of the counted press ends
    got = run(f, [ev(2.0), ev(2.03, "release")], until=2.2)
    assert got[0][2] and got[1][3] == "debounce"
    assert got[2] == ("release", 2.05, True, "accepted", 2.05)
    assert not f.down


def test_bci_refractory_and_bank_routing():
    bank = FilterBank(FilterSettings(), bci=FilterSettings(refractory=1.5))
    d = bank.feed(ev(0.0, "task", 0, detail="reach", bci=True))
    d += bank.feed(ev(0.5, "task", 0, detail="reach", bci=True))
    d += bank.feed(ev(2.1, "task", 0, detail="reach", bci=True))
    assert [x.reason for x in d] == ["accepted", "refractory", "accepted"]
    d = bank.feed(ev(3.0, "press", 1, bci=True)) + bank.feed(ev(3.2, "release", 1, bci=True))
    d += bank.feed(ev(3.4, "press", 1, bci=True))
    assert [x.reason for x in d] == ["accepted", "accepted", "refractory"]
    assert all(x.accepted for x in bank.feed(ev(3.5, "stop", 0)))  # stop is never filtered
    assert bank.feed(ev(3.6, "press", 1))[0].accepted  # the switch (not BCI) filter is separate


def test_filter_settings_are_checked():
    with pytest.raises(InputError, match="acceptance must be a time"):
        FilterSettings(acceptance=-1)
    with pytest.raises(InputError, match="lockout"):
        FilterSettings(lockout=float("nan"))


# ---------------------------------------------------------------------------------- modes
def kinds(cmds):
    return [(c.kind, c.item) for c in cmds]


def test_momentary_hold_to_run_and_no_queued_task():
    m = make_mode("momentary", 2)
    c, r = m.event(ev(0, "press"), "ready", 0)
    assert kinds(c) == [("start", 0)] and r == "start"
    c, r = m.event(ev(1, "release"), "moving", 1)
    assert kinds(c) == [("pause", -1)]
    c, r = m.event(ev(2, "press"), "paused", 2)
    assert kinds(c) == [("resume", -1)]
    c, r = m.event(ev(2.5, "press", 2), "moving", 2.5)  # another switch during motion
    assert c == [] and "never queues" in r
    m.ended(3, 0, True)
    assert m.item == 1
    c, _ = m.event(ev(4, "release"), "ready", 4)  # held through the end: its release does nothing
    assert c == []
    m.ended(5, 1, False)  # a stopped task is played again next time
    assert m.item == 1


def test_latched_and_timed():
    m = make_mode("latched", 1)
    seq = [(m.event(ev(t, k), s, t)[0]) for t, k, s in
           [(0, "press", "ready"), (0.2, "release", "moving"), (1, "press", "moving"),
            (2, "press", "paused")]]
    assert [kinds(c) for c in seq] == [[("start", 0)], [], [("pause", -1)], [("resume", -1)]]
    m = make_mode("timed", 1)
    assert kinds(m.event(ev(0), "ready", 0)[0]) == [("start", 0)]
    c, r = m.event(ev(1), "moving", 1)
    assert c == [] and r.startswith("ignored: moving")
    assert m.event(ev(1.1, "release"), "moving", 1.1)[0] == []


def test_single_switch_scan_highlights_in_turn_and_stops_after_three_rounds():
    m = make_mode("scan", 3, scan_interval=1.0, scan_rounds=3)
    assert kinds(m.tick(0.0, "ready")) == [("highlight", 0)]
    assert kinds(m.tick(1.0, "ready")) == [("highlight", 1)]
    assert kinds(m.tick(2.5, "ready")) == [("highlight", 2)]
    c, r = m.event(ev(2.6), "ready", 2.6)
    assert kinds(c) == [("start", 2)] and r == "select item 2"
    assert m.tick(3.0, "moving") == []
    m.ended(5.0, 2, True)
    assert kinds(m.tick(5.0, "ready")) == [("highlight", 0)]  # the next item after the one played
    hl = [c for t in range(6, 20) for c in m.tick(float(t), "ready")]
    assert [c.item for c in hl] == [1, 2, 0, 1, 2, 0, 1, 2, -1]  # 9 steps = 3 rounds, then stopped
    assert m.highlighted is None
    c, r = m.event(ev(30), "ready", 30)
    assert r == "scan restarted" and kinds(c) == [("highlight", 0)]


def test_step_scan_two_switches():
    m = make_mode("step-scan", 3, step_switch=1, select_switch=2)
    assert kinds(m.tick(0, "ready")) == [("highlight", 0)]
    assert kinds(m.event(ev(1, "press", 1), "ready", 1)[0]) == [("highlight", 1)]
    assert kinds(m.event(ev(2, "press", 1), "ready", 2)[0]) == [("highlight", 2)]
    assert kinds(m.event(ev(3, "press", 2), "ready", 3)[0]) == [("start", 2)]
    c, r = m.event(ev(4, "press", 1), "moving", 4)
    assert c == [] and "never queues" in r
    c, r = m.event(ev(5, "press", 3), "ready", 5)
    assert c == [] and "neither the step" in r
    with pytest.raises(InputError, match="two different switches"):
        make_mode("step-scan", 2, step_switch=2, select_switch=2)


def test_mode_errors():
    with pytest.raises(InputError, match="unknown mode 'hop'"):
        make_mode("hop", 1)
    with pytest.raises(InputError, match="at least one item"):
        make_mode("timed", 0)
    with pytest.raises(InputError, match="scan interval"):
        make_mode("scan", 2, scan_interval=0.01)


def test_key_and_marker_mappings():
    km = parse_keymap(["KEY_F6=4", "KEY_ESC=none", "BTN_TRIGGER=stop", "57=2"])
    assert km[64] == 4 and 1 not in km and km[288] == "stop" and km[57] == 2
    with pytest.raises(InputError, match="unknown key or button 'KEY_NOPE'"):
        parse_keymap(["KEY_NOPE=1"])
    with pytest.raises(InputError, match="neither a switch number"):
        parse_keymap(["KEY_F1=jump"])
    mk = parse_markers(["769=press", "770=release:2", "32770=stop", "go=task:reach"])
    assert mk["769"] == ("press", 1) and mk["770"] == ("release", 2) and mk["32770"] == ("stop", 0)
    assert mk["go"] == ("task:reach", 0) and mk["press"] == ("press", 1)
    with pytest.raises(InputError, match="is not press"):
        parse_markers(["x=fly"])
