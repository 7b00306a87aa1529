"""``falconlfd play LIB [TASK ...]``: a play session, a thin front end of
:class:`falconlfd.play.PlaySession` (the helper's app drives the same object).

Exit codes: 0 the session ended (``--until`` reached, ``q`` from the keyboard, which
stops any motion first, or every input a script that has played out), 2 a usage or input
error (before anything moves), 3 a safety stop or a device failure (the session log keeps
what happened), 130 / 143 / 129 Ctrl-C, SIGTERM, SIGHUP (motion stopped first, the session
log kept).
"""

from __future__ import annotations

import json
import pathlib
import re
import sys
from typing import Annotated

import typer

from ..errors import InputError
from . import app
from ._common import bounded, caps, check_output_dir, handle_signals, signal_exit_code, signal_name

_STOPPED = 3
#: ``--until N``: at most this many tasks (a larger number is a typo; give a time instead).
MAX_UNTIL_TASKS = 100000
#: ``--switch-filter`` times, as ``--acceptance``, ``--lockout`` and ``--debounce`` (s).
FILTER_CAPS = {"acceptance": 5.0, "lockout": 10.0, "debounce": 0.5}


#: the controllers a play session can follow a task with (``gravity`` only holds the grip)
PLAY_CONTROLLERS = ("adaptive", "computed_torque", "pd")


def parse_until(text: str | None) -> tuple[int | None, float | None]:
    """``"5"`` -> 5 tasks; ``"30s"``, ``"2m"``, ``"1.5min"`` -> a session time in seconds."""
    if text is None:
        return None, None
    t = text.strip().lower()
    m = re.fullmatch(r"(\d+(?:\.\d*)?)\s*(s|sec|m|min|h)", t)
    if m:
        v = float(m.group(1)) * {"s": 1, "sec": 1, "m": 60, "min": 60, "h": 3600}[m.group(2)]
        if not 0 < v <= 24 * 3600:
            raise InputError(f"--until {text!r}: a time between 0 and 24 h is needed")
        return None, v
    if t.isdigit() and 1 <= int(t) <= MAX_UNTIL_TASKS:
        return int(t), None
    if t.isdigit():
        raise InputError(f"--until {text!r}: a number of tasks between 1 and {MAX_UNTIL_TASKS} is needed")
    raise InputError(f"--until {text!r}: expected a number of tasks (e.g. 5) or a time (e.g. 30s, 10min)")


def parse_switch_filters(entries: list[str] | None, default) -> dict:
    """``["2:acceptance=0.4,lockout=1"]`` -> {2: FilterSettings} (unnamed times from ``default``)."""
    from dataclasses import replace

    out = {}
    for e in entries or []:
        sw, sep, rest = e.partition(":")
        if not sep or not sw.strip().isdigit() or not 1 <= int(sw) <= 16:
            raise InputError(f"--switch-filter {e!r}: expected SWITCH:NAME=SECONDS,..., e.g. "
                             "2:acceptance=0.4,lockout=1")
        values = {}
        for part in rest.split(","):
            name, eq, val = part.partition("=")
            name = name.strip()
            if name not in ("acceptance", "lockout", "debounce"):
                raise InputError(f"--switch-filter {e!r}: {name!r} is not acceptance, lockout or debounce")
            try:
                v = float(val)
            except ValueError:
                raise InputError(f"--switch-filter {e!r}: {val!r} is not a time in seconds") from None
            if not 0 <= v <= FILTER_CAPS[name]:  # NaN fails too
                raise InputError(f"--switch-filter {e!r}: {name} {val.strip()} s is outside 0 to "
                                 f"{FILTER_CAPS[name]:g} s (as --{name})")
            values[name] = v
        out[int(sw)] = replace(default, **values)
    return out


def _status(msg: dict) -> str:
    parts = [f"t {msg.get('t', 0):7.1f} s", f"{msg.get('status', '?'):8s}"]
    if msg.get("item"):
        prog = msg.get("progress")
        parts.append(f"{msg['item']}" + ("" if prog is None else f" {100 * prog:3.0f}%"))
    elif msg.get("highlighted"):
        parts.append(f"[{msg['highlighted']}]")
    else:
        parts.append(f"next: {msg.get('next_item')}")
    grams = msg.get("payload_g")
    if grams is not None and grams == grams:
        parts.append(f"toy {grams:+.0f} g")
    parts.append(f"done {msg.get('completed', 0)}, stopped {msg.get('stopped', 0)}")
    return "  ".join(parts)


@app.command()
def play(
    lib: Annotated[pathlib.Path, typer.Argument(help="Task library folder.", metavar="LIB")],
    tasks: Annotated[list[str] | None, typer.Argument(
        help="Tasks to play, in order (default all); TASK/SEGMENT plays one segment.")] = None,
    device: Annotated[str, typer.Option(help="sim, emulated, usb or mujoco.")] = "sim",
    input_: Annotated[list[str] | None, typer.Option(
        "--input", help="keyboard, evdev:PATH_OR_NAME, joystick[:N], lsl:STREAM_NAME (or lsl:type=Markers), "
                        "script:EVENTS.csv; repeat for several.")] = None,
    mode: Annotated[str, typer.Option(help="momentary, latched, timed, scan or step-scan.")] = "momentary",
    log: Annotated[pathlib.Path | None, typer.Option("--log", help="Directory for session.h5 (and "
                                                     "summary.json with --json).")] = None,
    until: Annotated[str | None, typer.Option(
        help="End after N tasks completed, or after a time (30s, 5min).")]
    = None,
    as_json: Annotated[bool, typer.Option("--json", help="Write the summary as summary.json in --log.")]
    = False,
    acceptance: Annotated[float, typer.Option(help=f"A press counts once held this long (s) "
                                              f"{caps(0, 5, 's')}.",
                                              callback=bounded(0, 5, "s"))] = 0.0,
    lockout: Annotated[float, typer.Option(help=f"Presses this soon after a release are ignored (s) "
                                           f"{caps(0, 10, 's')}.", callback=bounded(0, 10, "s"))] = 0.0,
    debounce: Annotated[float, typer.Option(help=f"Edges this soon after an edge are bounce (s) "
                                            f"{caps(0, 0.5, 's')}.", callback=bounded(0, 0.5, "s"))] = 0.02,
    refractory: Annotated[float, typer.Option(help=f"BCI (LSL) events this soon after one are ignored (s) "
                                              f"{caps(0, 30, 's')}.", callback=bounded(0, 30, "s"))] = 1.5,
    switch_filter: Annotated[list[str] | None, typer.Option(
        help="Filter times of one switch, SWITCH:NAME=S,... (acceptance, lockout, debounce), e.g. "
             "2:acceptance=0.4,lockout=1; repeat per switch.")] = None,
    stop_switch: Annotated[list[int] | None, typer.Option(help="Switch number that acts as the separate stop "
                                                          "(repeat for several) [1 to 16].", min=1, max=16)]
    = None,
    stop_time: Annotated[float, typer.Option(help=f"Every stop and resume ramps within this time (s) "
                                             f"{caps(0.05, 2, 's')}.", callback=bounded(0.05, 2, "s"))] = 0.3,
    scan_interval: Annotated[float, typer.Option(help=f"scan: seconds per item {caps(0.2, 30, 's')}.",
                                                 callback=bounded(0.2, 30, "s"))] = 1.0,
    scan_rounds: Annotated[int, typer.Option(help="scan: rounds before the scan stops.", min=1, max=20)] = 3,
    step_switch: Annotated[int, typer.Option(help="step-scan: the switch that steps.", min=1, max=16)] = 1,
    select_switch: Annotated[int, typer.Option(help="step-scan: the switch that selects.", min=1, max=16)]
    = 2,
    key: Annotated[list[str] | None, typer.Option(
        "--map", help="evdev/joystick: KEY=SWITCH or KEY=stop, e.g. KEY_F1=3, BTN_TRIGGER=1, KEY_ESC=stop.")]
    = None,
    marker: Annotated[list[str] | None, typer.Option(
        help="lsl: MARKER=ACTION (press[:N], release[:N], stop, task:NAME), e.g. 769=press, 770=release.")]
    = None,
    no_key_up: Annotated[bool, typer.Option(
        "--no-key-up", help="The switch interface never sends key-up ('no auto release' mode): each press "
                            "counts as a press and a release (latched toggles on each press); momentary and "
                            "--acceptance are refused.")] = False,
    lsl_timeout: Annotated[float, typer.Option(help="lsl: seconds to look for the stream.",
                                               callback=bounded(0.1, 120, "s"))] = 10.0,
    realtime: Annotated[bool, typer.Option(help="sim/mujoco/emulated: run in real time (else virtual time, "
                                           "for scripted input).")] = True,
    segments: Annotated[bool, typer.Option(help="Play the tasks' segments one by one.")] = True,
    sound: Annotated[bool, typer.Option(help="scan: a sound cue per highlighted task (needs an audio "
                                        "player; silent without).")] = True,
    controller: Annotated[str, typer.Option(help="adaptive, computed_torque or pd.")] = "adaptive",
    seed: Annotated[int, typer.Option(help="Seed of the simulated devices [0 to 4294967295].", min=0,
                                      max=2**32 - 1)] = 0,
    yes: Annotated[bool, typer.Option("--yes", help="usb: do not ask before the Falcon moves.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing session log in --log.")] = False,
    status: Annotated[bool | None, typer.Option(help="Live status line (default: on a terminal).")] = None,
) -> None:
    """Run a play session: a child's switch, keyboard or BCI triggers the library's tasks."""
    from ..play import DEVICES, MODES, FilterSettings, PlaySession

    if device not in DEVICES:
        raise InputError(f"--device {device!r}: choose one of {', '.join(DEVICES)}")
    if mode not in MODES:
        raise InputError(f"--mode {mode!r}: choose one of {', '.join(MODES)}")
    if controller not in PLAY_CONTROLLERS:
        raise InputError(f"--controller {controller!r}: choose one of {', '.join(PLAY_CONTROLLERS)}")
    if as_json and log is None:
        raise InputError("--json writes summary.json into the --log directory: give --log DIR")
    until_tasks, until_time = parse_until(until)
    files = ["session.h5"] + (["summary.json"] if as_json else [])
    scripts = [(f"--input {s}", s.partition(":")[2]) for s in input_ or [] if s.startswith("script:")]
    check_output_dir("--log", log, force=force, files=files, inputs=[(n, p) for n, p in scripts if p])
    from ..play.inputs import parse_keymap, parse_markers

    keymap = parse_keymap(key)
    markers = parse_markers(marker)
    specs = list(input_ or [])
    if not specs:
        specs = ["keyboard"] if sys.stdin.isatty() else []
    if not specs:
        raise InputError("no input: give --input (keyboard, evdev:..., joystick, lsl:..., script:FILE)")
    cue = None
    if sound and mode in ("scan", "step-scan"):
        from ..play.sound import make_cue

        cue = make_cue()
    if device == "usb" and not yes:
        typer.confirm("The Falcon will move when the child's switch says so. Keep the area clear; the "
                      "stop switch, Esc or s stops it. Start?", abort=True)
    default = FilterSettings(acceptance=acceptance, lockout=lockout, debounce=debounce)
    per_switch = parse_switch_filters(switch_filter, default)
    session = PlaySession(
        lib, tasks or None, device=device, realtime=realtime, mode=mode, inputs=specs,
        filters=default, per_switch=per_switch,
        bci_filters=FilterSettings(refractory=refractory), stop_switches=set(stop_switch or []),
        stop_time=stop_time, until_tasks=until_tasks, until_time=until_time, log_dir=log, write_json=as_json,
        force=force, controller=controller, seed=seed, scan_interval=scan_interval, scan_rounds=scan_rounds,
        step_switch=step_switch, select_switch=select_switch, segments=segments, cue=cue, keymap=keymap,
        markers=markers, lsl_timeout=lsl_timeout, notify=lambda m: typer.echo(m, err=True),
        no_key_up=no_key_up)
    show = sys.stderr.isatty() if status is None else status
    items = ", ".join(it.name for it in session.items)
    typer.echo(f"play: {items} on {device} ({mode}); inputs: {', '.join(specs)}", err=True)
    sub = session.subscribe(64)
    interrupted: KeyboardInterrupt | None = None
    with handle_signals():
        try:
            session.start()  # inside the try: a signal while the device opens still ends the session
            for msg in sub:
                if msg["type"] == "state" and show:
                    sys.stderr.write("\r" + _status(msg) + "   ")
                    sys.stderr.flush()
                elif msg["type"] in ("task_start", "task_end", "safety") and show:
                    sys.stderr.write("\n")
                    what = (f"start {msg['item']} ({msg['cause']})" if msg["type"] == "task_start" else
                            f"end {msg['item']}: {msg['cause']}" if msg["type"] == "task_end" else
                            f"SAFETY {msg['kind']}: {msg['message']}")
                    sys.stderr.write(f"  {what}\n")
        except KeyboardInterrupt as exc:
            interrupted = exc
            if session.started:
                session.close(cause=signal_name(exc))  # "ended by Ctrl-C", "ended by SIGTERM"
    if show:
        sys.stderr.write("\n")
    if interrupted is not None and not session.started:  # stopped before the loop ran: nothing moved
        typer.echo(f"interrupted ({signal_name(interrupted)}) before the session started; nothing moved",
                   err=True)
        raise typer.Exit(signal_exit_code(interrupted))
    summary = session.wait(60)
    _print_summary(summary)
    if as_json:
        typer.echo(f"summary: {log / 'summary.json'}")
    if summary.get("error"):
        typer.echo(f"stopped: {summary['error']}", err=True)
        raise typer.Exit(_STOPPED)
    if interrupted is not None:  # Ctrl-C, SIGTERM, SIGHUP: the shell's exit code (q from the keyboard: 0)
        kept = f"; the session log so far in {summary['log']}" if summary.get("log") else ""
        typer.echo(f"interrupted ({signal_name(interrupted)}): motion stopped, session ended{kept}", err=True)
        raise typer.Exit(signal_exit_code(interrupted))


def _print_summary(s: dict) -> None:
    typer.echo(f"session: {s['duration']:.1f} s, ended by {s['end_cause']}")
    typer.echo(f"tasks: {s['tasks_started']} started, {s['tasks_completed']} completed, "
               f"{s['tasks_stopped']} stopped"
               + (f" ({_counts(s['stop_causes'])})" if s['stop_causes'] else ""))
    typer.echo(f"input events: {s['events_accepted']} accepted, {s['events_filtered']} filtered"
               + (f" ({_counts(s['filter_reasons'])})" if s['filter_reasons'] else ""))
    for e in s.get("safety_events") or []:
        typer.echo(f"safety: {e['kind']}: {e['message']}")
    if s.get("payload_g_end") is not None:
        typer.echo(f"payload estimate at the end: toy {s['payload_g_end']:+.1f} g"
                   + ("" if s.get("gamma_hat_end") is None else f" (gamma_hat {s['gamma_hat_end']:.3f})"))
    if s.get("log"):
        typer.echo(f"session log: {s['log']}")


def _toy(t: dict) -> str:
    """The payload estimate over a task: grams of toy (a version-1 log has only gamma_hat)."""
    a, b = t.get("toy_g_start"), t.get("toy_g_end")
    if a is not None and b is not None and a == a and b == b:
        return f"toy {a:+.1f} g -> {b:+.1f} g, "
    return f"gamma_hat {t['gamma_start']:.3f} -> {t['gamma_end']:.3f}, "


def _counts(d: dict) -> str:
    return ", ".join(f"{k}: {v}" for k, v in sorted(d.items(), key=lambda kv: -kv[1]))


def show_session(path: pathlib.Path, as_json: bool = False) -> None:
    """What ``falconlfd show`` prints for a session log (or a directory holding one)."""
    from ..play.sessionlog import summarize

    p = path / "session.h5" if path.is_dir() else path
    s = summarize(p)
    if as_json:
        typer.echo(json.dumps(s, indent=1, default=str))
        return
    meta = s["meta"]
    typer.echo(f"session log {p}{'' if s['complete'] else ' (incomplete: the session did not end cleanly)'}")
    inputs = ", ".join(meta.get("inputs", []))
    typer.echo(f"  {meta.get('device')} in {meta.get('mode')} mode, inputs {inputs}, "
               f"started {meta.get('started')}")
    if s.get("duration") is not None:
        typer.echo(f"  duration {s['duration']:.1f} s, ended by {s.get('end_cause')}")
    typer.echo(f"  tasks: {s['tasks_started']} started, {s['tasks_completed']} completed, "
               f"{s['tasks_stopped']} not completed" + (f" ({_counts(s['stop_causes'])})" if s['stop_causes']
                                                         else ""))
    typer.echo(f"  input events: {s['events']} ({s['events_accepted']} accepted, {s['events_filtered']} "
               "filtered" + (f": {_counts(s['filter_reasons'])}" if s['filter_reasons'] else "") + ")")
    for t in s["tasks"]:
        typer.echo(f"  #{t['number']} {t['item']}: {t['t_start']:.2f}-{t['t_end']:.2f} s, {t['cause']} "
                   f"(started by {t['start_cause']}; {_toy(t)}{t['rows']} rows)")
    for e in s["safety_events"]:
        typer.echo(f"  safety at {e['t']:.2f} s: {e['kind']}: {e['message']}")
