"""``falconlfd devices``, ``record`` and ``replay``: the Falcon (USB or emulated) and the simulator.

The three devices run the same code: ``usb`` is the real Falcon through the pure-Python
driver, ``emulated`` the same driver over the byte-level emulated Falcon (the simulator's
physics behind it), ``sim`` the simulator directly. Every run goes through the safety layer
and the 1 kHz loop, and shows a live status line on a terminal (rate, overruns, position,
payload estimate).

Exit codes: 0 done, 1 no Falcon found (``devices``), 2 a usage or input error, 3 a run
stopped by the safety layer or a device failure (the partial run log is still written).

The commands make the :class:`~falconlfd.safety.SafePlant` themselves and close it on every
exit path (which stops its heartbeat thread and closes the device, zero torque), also when
writing to the terminal fails; output paths are checked before the device moves.
"""

from __future__ import annotations

import contextlib
import enum
import pathlib
import sys
import threading
from typing import Annotated

import typer

from ..errors import InputError
from . import app
from ._common import Force, bounded, caps, check_output_dir, check_outputs, signal_exit_code, signal_name


class DeviceKind(enum.StrEnum):
    usb = "usb"
    emulated = "emulated"
    sim = "sim"
    mujoco = "mujoco"


class RecordDevice(enum.StrEnum):
    usb = "usb"
    emulated = "emulated"


class ReplayController(enum.StrEnum):
    adaptive = "adaptive"
    impedance = "impedance"
    computed_torque = "computed_torque"
    pd = "pd"


_FIRMWARE_HELP = ("Falcon firmware image (default: $FALCONLFD_FIRMWARE, then "
                  "~/.config/falconlfd/firmware.bin); used with usb, optional with emulated.")
_STOPPED = 3


# --------------------------------------------------------------------------------------
# shared helpers
class StatusLine:
    """``on_cycle`` callback printing one live line to stderr about ten times a second."""

    def __init__(self, enabled: bool | None = None, every: int = 100, label: str = "",
                 adapts: bool = True) -> None:
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.adapts = adapts  # whether the controller has a payload estimate to show
        self.every = every
        self.label = label
        self._k = 0
        self._overruns = 0
        self._shown = False

    def __call__(self, log, k: int) -> None:
        if not self.enabled or k % self.every or k == 0:
            return
        k0 = self._k
        dt_wall = log.wall[k] - log.wall[k0]
        rate = (k - k0) / dt_wall if dt_wall > 0 else float("nan")
        self._overruns += int(log.overrun[k0 + 1:k + 1].sum())
        self._k = k
        x = log.x[k] * 1e3
        g = log.gamma_hat[k]
        m = log.m_hat[k]
        parts = [f"{self.label}t {log.t[k]:7.3f} s", f"{rate:7.0f} Hz", f"overruns {self._overruns}",
                 f"x ({x[0]:6.1f}, {x[1]:6.1f}, {x[2]:6.1f}) mm"]
        if g == g and self.adapts:
            grams = log.payload_estimate_g[k]
            flags = int(log.payload_flags[k])
            pinned = " AT BOUND" if flags & 12 else ""
            unsure = " uncertain (at rest)" if flags & 2 else ""
            parts.append(f"toy {grams:+6.1f} g{pinned}{unsure} (gamma_hat {g:.3f}, m_hat {m:.0f})")
        sys.stderr.write("\r" + "  ".join(parts) + "   ")
        sys.stderr.flush()
        self._shown = True

    def done(self) -> None:
        if self._shown:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self._shown = False


def _keyboard_events(enabled: bool) -> tuple[threading.Event, threading.Event]:
    """Start/stop events set by pressing Enter (first press starts, second stops)."""
    start, stop = threading.Event(), threading.Event()
    if not enabled:
        return start, stop

    def read() -> None:
        for _ in sys.stdin:
            if not start.is_set():
                start.set()
            else:
                stop.set()
                return

    threading.Thread(target=read, name="falconlfd-keyboard", daemon=True).start()
    return start, stop


def _say(message: str) -> None:
    typer.echo(message, err=True)


def _image(firmware: pathlib.Path | None):
    if firmware is None:
        return None
    from ..device import load_firmware

    return load_firmware(firmware)


def _open_device(kind: str, *, serial, firmware, realtime: bool, seed: int, payload=None,
                 hand=None, buttons=None, p0=None, f_ext=None):
    """(plant, simulator or None, link or None) for a device kind."""
    from ..sim import FalconSimulator

    if kind == "usb":
        from ..device import open_falcon

        dev = open_falcon(serial, firmware=firmware, notify=_say)
        return dev, None, None
    if kind == "mujoco":
        from ..mujoco_plant import MujocoFalcon

        plant = MujocoFalcon(payload=payload, seed=seed, f_ext=f_ext)
        return plant, plant, None
    sim = FalconSimulator(payload=payload, seed=seed, f_ext=f_ext)
    if kind == "sim":
        return sim, sim, None
    from ..device import emulated_falcon

    dev = emulated_falcon(sim=sim, realtime=realtime, hand=hand, buttons=buttons, firmware=_image(firmware),
                          link_options={"p0": p0} if p0 is not None else None, notify=_say)
    return dev, sim, dev.link


def _close(plant, line: StatusLine) -> None:
    """End the status line and close the plant; the close runs even if the terminal fails."""
    try:
        line.done()
    finally:
        plant.close()


def _period_line(log) -> str:
    from ..loop.summary import link_line

    st = log.period_stats()
    link = f"\nlink: {link_line(log)}" if "link_exchanges" in log.meta else ""
    if not log.realtime:
        return (f"{int(st['cycles'])} cycles in virtual time (compute p50 {st['compute_p50'] * 1e6:.0f} us)"
                + link)
    return (f"{int(st['cycles'])} cycles, period p50 {st['period_p50'] * 1e3:.3f} ms, error p99 "
            f"{st['error_p99'] * 1e6:.0f} us, max {st['error_max'] * 1e6:.0f} us, "
            f"missed deadlines {int(st['missed'])} ({int(st['skipped'])} skipped)" + link)


# --------------------------------------------------------------------------------------
def _partial_log(exc: BaseException):
    """The run log a mid-run failure carries; re-raise ``exc`` (exit 2) when it failed before
    the first cycle (no firmware, no device, a refused start...). Call inside ``except``."""
    log = getattr(exc, "run_log", None)
    if log is None or log.n == 0 or isinstance(exc, InputError):
        raise exc
    return log


@app.command()
def devices() -> None:
    """List the Falcons on USB (serial, bus location), or say why none is visible."""
    from ..device import BackendError, find_falcons, why_none_found

    try:
        found = find_falcons()
    except BackendError as exc:
        typer.echo(f"No Falcon can be found: {exc}")
        raise typer.Exit(1) from None
    if not found:
        typer.echo("No Falcon found.")
        typer.echo(why_none_found())
        raise typer.Exit(1)
    for f in found:
        where = f"bus {f.bus:03d} address {f.address:03d}"
        if f.problem:
            typer.echo(f"Falcon ({where}): cannot be opened: {f.problem}")
        else:
            typer.echo(f"Falcon {f.serial} ({where}, {f.description or 'no description'})")


#: Caps of the run options (stated in --help; a value beyond them is refused before the
#: device moves). A recording stops by itself after RECORD_LIMIT seconds.
RECORD_LIMIT = 600.0
TIME_CAP = 60.0
SEED_CAP = 2**32 - 1
SPEED_CAP = 2.0
#: Largest toy (grams) a --payload entry may add: ten times the paper's 40 g toy.
PAYLOAD_CAP_G = 400.0
#: The scripted emulated session (record --device emulated): the reach starts this long
#: after the start press, and the stop press comes this long after the reach ends.
_LEAD, _TAIL = 0.5, 0.5


def _save_log(log, path: pathlib.Path) -> pathlib.Path:
    """Write the run log to ``path``; if that fails (disk full, directory gone), keep it in
    the temporary directory instead, and say so. Returns where it is."""
    import os
    import tempfile

    try:
        log.save(path)
        return path
    except (OSError, InputError) as exc:
        fd, spare = tempfile.mkstemp(prefix="falconlfd-run-", suffix=".h5")
        os.close(fd)
        log.save(spare)
        _say(f"error: the run log could not be written to {path} ({exc}); it is kept in {spare}")
        return pathlib.Path(spare)


def _split(values: list[str] | None) -> list[str]:
    """Repeated options that may each hold a comma-separated list, flattened."""
    out = []
    for v in values or []:
        out += [p.strip() for p in v.split(",") if p.strip()]
    return out


def _parse_faults(faults: list[str] | None, run_end: float | None, clock: str) -> list[tuple[float, str]]:
    """``NAME@SECONDS`` entries (repeated or comma-separated) on the run's clock, each
    within 0..``run_end`` s."""
    from ..device.emulated import FAULTS

    out = []
    for text in _split(faults):
        name, _, at = text.partition("@")
        try:
            t = float(at)
        except ValueError:
            raise InputError(f"--fault {text!r}: expected NAME@SECONDS, e.g. unplug@2.0") from None
        if name not in FAULTS:
            raise InputError(f"--fault {text!r}: unknown fault {name!r}; known: {', '.join(FAULTS)}")
        _check_time("--fault", text, t, run_end, clock)
        out.append((t, name))
    return sorted(out)


def _check_time(option: str, text: str, t: float, run_end: float | None, clock: str) -> None:
    import math

    if not math.isfinite(t) or t < 0 or (run_end is not None and t > run_end):
        end = f"{run_end:.3f} s" if run_end is not None else "the end"
        raise InputError(f"{option} {text!r}: {t:g} s is outside the run; times count in seconds from "
                         f"{clock} and must be within 0 to {end}")


def _parse_payload(text: str, run_end: float):
    from ..sim import PayloadSchedule
    from ..units import GRAMS_PER_MASS_UNIT

    try:
        sched = PayloadSchedule.parse(text)
    except InputError as exc:
        level, bad = 0.0, None
        for part in text.split(","):  # say it in grams, as typed
            g, _, at = part.strip().partition("g@")
            g = g.removesuffix("g")  # a toy there from the start: '40g'
            with contextlib.suppress(ValueError):
                level += float(g)
                if level < 0 and bad is None:
                    bad = (level, at)
        if bad is not None:
            raise InputError(f"--payload {text!r}: the payload would become negative ({bad[0]:+g} g at "
                             f"{bad[1]} s): remove only what was added (a toy there from the start: "
                             "'40g,-40g@4.5')") from None
        msg = str(exc)
        raise InputError(msg.replace("payload schedule", "--payload", 1) if msg.startswith("payload schedule")
                         else f"--payload {text!r}: {msg}") from None
    if abs(sched.initial * GRAMS_PER_MASS_UNIT) > PAYLOAD_CAP_G:
        g0 = sched.initial * GRAMS_PER_MASS_UNIT
        raise InputError(f"--payload {g0:g}g: {g0:g} g is above the cap of {PAYLOAD_CAP_G:g} g")
    for t, dm in sched.events:
        grams = dm * GRAMS_PER_MASS_UNIT
        _check_time("--payload", f"{grams:+g}g@{t:g}", t, run_end, "the trajectory's start")
        if abs(grams) > PAYLOAD_CAP_G:
            raise InputError(f"--payload {grams:+g}g@{t:g}: {abs(grams):g} g is above the cap of "
                             f"{PAYLOAD_CAP_G:g} g")
    return sched


def _check_device_options(kind: str, *, realtime: bool, firmware, serial, hand=None) -> None:
    """Refuse options that would do nothing on this device (rather than ignore them)."""
    if realtime and kind != "emulated":
        raise InputError(f"--realtime applies to --device emulated; --device {kind} "
                         + ("always runs in real time" if kind == "usb" else "runs in virtual time"))
    if firmware is not None and kind not in ("usb", "emulated"):
        raise InputError(f"--firmware applies to --device usb or emulated, not {kind}")
    if serial is not None and kind != "usb":
        raise InputError(f"--serial picks one of several USB Falcons; it needs --device usb, not {kind}")
    if hand is not None and kind != "emulated":
        raise InputError("--hand scripts the emulated Falcon's hand; it needs --device emulated")


def _interrupted(exc: KeyboardInterrupt, kept: list[str]) -> typer.Exit:
    """Say what an interruption kept; return the Exit with the shell's code."""
    what = "; ".join(kept) if kept else "nothing had been recorded yet"
    _say(f"interrupted ({signal_name(exc)}): {what}")
    return typer.Exit(signal_exit_code(exc))


_SEED_HELP = f"Seed of the simulated devices {caps(0, SEED_CAP)}."


# --------------------------------------------------------------------------------------
@app.command()
def record(
    device: Annotated[RecordDevice, typer.Option(help="usb: the Falcon; emulated: the emulated Falcon.")],
    output: Annotated[pathlib.Path, typer.Option("-o", "--output", help="Demonstration file (HDF5).")],
    duration: Annotated[float | None, typer.Option(
        help=f"Stop after this many seconds of recording {caps(0.001, RECORD_LIMIT, 's')}; without it "
             f"a recording stops by itself after {RECORD_LIMIT:g} s.",
        callback=bounded(0.001, RECORD_LIMIT, "s"))] = None,
    gravity: Annotated[bool, typer.Option(help="Gravity compensation while recording (else zero torque).")]
    = False,
    button: Annotated[int, typer.Option(help="Grip button (bit mask) that starts and stops; 0: keyboard "
                                        "or --duration only.", min=0, max=15)] = 1,
    serial: Annotated[str | None, typer.Option(help="USB serial of the Falcon (several attached).")] = None,
    firmware: Annotated[pathlib.Path | None, typer.Option(help=_FIRMWARE_HELP)] = None,
    hand: Annotated[pathlib.Path | None, typer.Option(
        help="emulated: the scripted hand follows this trajectory or demonstration file "
             "(default: the scripted reach).")]
    = None,
    reach_duration: Annotated[float, typer.Option(
        help=f"emulated: duration of the scripted reach (s) {caps(0.1, TIME_CAP, 's')}.",
        callback=bounded(0.1, TIME_CAP, "s"))] = 6.0,
    realtime: Annotated[bool, typer.Option(help="emulated: run in real time (else virtual time).")] = False,
    wait_timeout: Annotated[float | None, typer.Option(
        help=f"Give up waiting for the start after S s {caps(0.001, 3600, 's')}.",
        callback=bounded(0.001, 3600.0, "s"))] = None,
    log_path: Annotated[pathlib.Path | None, typer.Option("--log", help="Also write the run log (HDF5).")]
    = None,
    fault: Annotated[list[str] | None, typer.Option(
        help="emulated: inject NAME@SECONDS, seconds from the start of the recording (repeat or "
             "comma-separate: stall@1,unstall@1.2; faults: drop, corrupt, stall, unstall, unplug, ...).")]
    = None,
    seed: Annotated[int, typer.Option(help=f"Seed of the emulated device {caps(0, SEED_CAP)}.", min=0,
                                      max=SEED_CAP)] = 0,
    status: Annotated[bool | None, typer.Option(help="Live status line (default: on a terminal).")] = None,
    force: Force = False,
) -> None:
    """Record a demonstration: the helper moves the grip; press the grip button (or Enter) to start
    and again to stop. The file grows as it goes: an interrupted session keeps its samples."""
    from ..demonstration import MOVING_SPEED
    from ..device import hand_from_file, scripted_session
    from ..loop import PHASE_RECORDING, run_record
    from ..loop._realtime import _signals_deferred
    from ..plant import PlantError
    from ..safety import SafePlant, SafetyLimits
    from ..storage import DemonstrationRecorder, journal_path_for

    kind = device.value
    # every check before the device moves
    check_outputs([("-o", output), ("--log", log_path)], [("--hand", hand), ("--firmware", firmware)],
                  force=force)
    journal = journal_path_for(output)
    if journal.exists():
        raise InputError(f"{journal}: an unfinished recording is here; recover it first (falconlfd recover "
                         f"{journal}) or delete it")
    if fault and kind != "emulated":
        raise InputError("--fault needs --device emulated")
    _check_device_options(kind, realtime=realtime, firmware=firmware, serial=serial, hand=hand)
    hand_fn = buttons = p0 = None
    run_end = duration
    if kind == "emulated":
        path = None
        dur = reach_duration
        if hand is not None:
            path, dur = hand_from_file(hand)
        hand_fn, buttons, _ = scripted_session(duration=dur, press_at=1.0, path=path, button=button or 1,
                                               lead=_LEAD, tail=_TAIL, seed=seed)
        p0 = hand_fn(0.0)
        # the scripted press comes 1 s after power-up; with --button 0 recording starts at once
        reach_end = _LEAD + dur + (0.0 if button else 1.0)
        scripted = reach_end + _TAIL if button else RECORD_LIMIT  # the stop press ends it, if watched
        if duration is not None and duration < reach_end:
            since = "the start press" if button else "the start"
            _say(f"note: --duration {duration:g} s ends the recording before the scripted reach does "
                 f"(it ends {reach_end:g} s after {since}): the demonstration will be cut in motion")
        run_end = min(duration, scripted) if duration is not None else scripted
    faults = _parse_faults(fault, run_end, "the start of the recording")
    limits = SafetyLimits(workspace_margin=None, speed=None, estop_buttons=0,
                          watchdog=0.02 if gravity else None, heartbeat=gravity and kind == "usb")
    plant, _, link = _open_device(kind, serial=serial, firmware=firmware, realtime=realtime, seed=seed,
                                  hand=hand_fn, buttons=buttons, p0=p0)
    safe = SafePlant(plant, limits)
    line = StatusLine(status, label="recording  ", adapts=False)
    scheduled = [False]

    def on_cycle(log, k: int) -> None:
        if not scheduled[0] and link is not None and log.phase[k] == PHASE_RECORDING:
            scheduled[0] = True  # fault times count from the first recorded sample
            for t, name in faults:
                link.schedule(link.t + t, name)
        line(log, k)

    error = None
    recorder = None
    run_log = None
    try:
        keyboard = sys.stdin.isatty()
        start, stop = _keyboard_events(keyboard)
        meta = {"device": plant.name, "controller": "gravity" if gravity else "zero torque"}
        if kind == "emulated":
            meta["emulated"] = True
        recorder = DemonstrationRecorder(output, meta)
        triggers = ([f"grip button {button}"] if button else []) + (["Enter"] if keyboard else [])
        if triggers:
            _say(f"Recording to {output}: press {' or '.join(triggers)} to start, again to stop.")
        try:
            out = run_record(plant, recorder, controller="gravity" if gravity else None, duration=duration,
                             start_button=button or None, stop_button=button or None,
                             start=start if keyboard else None, limit=RECORD_LIMIT,
                             stop=stop, wait_timeout=wait_timeout, safety=safe, on_cycle=on_cycle)
        except KeyboardInterrupt as exc:
            with _signals_deferred():  # a second Ctrl-C (or timeout's copy to the group) must not lose it
                line.done()
                kept = _kept_recording(recorder, output)
                run_log = getattr(exc, "run_log", None)
                if log_path is not None and run_log is not None and run_log.n:
                    kept.append(f"the run log so far ({run_log.n} cycles) in {_save_log(run_log, log_path)}")
            raise _interrupted(exc, kept) from None
        except PlantError as exc:  # a safety stop or a device failure mid-run: exit 3, keep the log
            error = exc
            run_log = _partial_log(exc)
        except (InputError, OSError) as exc:  # the run went well, writing the file did not
            run_log = getattr(exc, "run_log", None)
            if run_log is None or not journal.exists():
                raise
            line.done()
            _say(f"error: the demonstration could not be written to {output} ({exc}); its "
                 f"{recorder.n_samples} samples are kept in {journal} (falconlfd recover {journal})")
            if log_path is not None:
                _say(f"run log: {_save_log(run_log, log_path)}")
            raise typer.Exit(_STOPPED) from None
    finally:
        _close(safe, line)
    if error is not None:
        if recorder.demonstration is not None:
            typer.echo(f"recorded {recorder.n_samples} samples -> {output} (the samples until the stop)")
        elif journal.exists():
            typer.echo(f"the samples so far are in {journal} (falconlfd recover {journal})")
        if log_path is not None:
            typer.echo(f"run log: {_save_log(run_log, log_path)}")
        typer.echo(f"stopped: {error}", err=True)
        raise typer.Exit(_STOPPED)
    demo = out.demonstration
    typer.echo(f"recorded {out.samples} samples ({demo.duration:.3f} s) -> {output} "
               f"(stopped by {out.stop_reason})")
    v_end = demo.end_speeds()[1]
    if v_end > MOVING_SPEED:
        _say(f"note: the recording ended while the grip still moved ({v_end * 1e3:.0f} mm/s); `falconlfd "
             "fit` will force a stop there: record a little rest at the end")
    typer.echo(_period_line(out.log))
    if log_path is not None:
        typer.echo(f"run log: {_save_log(out.log, log_path)}")


def _kept_recording(recorder, output) -> list[str]:
    if recorder is None:
        return []
    if recorder.demonstration is not None:
        return [f"the {recorder.n_samples} samples so far in {output}"]
    if recorder.journal_path.exists():
        j = recorder.journal_path
        return [f"the samples so far in {j} (falconlfd recover {j})"]
    return []


# --------------------------------------------------------------------------------------
class _TrajectoryClock:
    """A payload schedule whose times count from the start of the trajectory part."""

    def __init__(self, schedule) -> None:
        self.schedule = schedule
        self.offset = float("inf")

    def __call__(self, t: float) -> float:
        return self.schedule(t - self.offset)


@app.command()
def replay(
    trajectory: Annotated[pathlib.Path, typer.Argument(help="Trajectory file (HDF5, from `falconlfd fit`).")],
    device: Annotated[DeviceKind, typer.Option(help="usb, emulated, sim or mujoco (the closed-chain "
                                               "MuJoCo plant).")] = DeviceKind.sim,
    controller: Annotated[ReplayController, typer.Option(help="Tracking controller.")]
    = ReplayController.adaptive,
    payload: Annotated[str, typer.Option(
        help="emulated/sim/mujoco: payload schedule, grams at seconds from the trajectory start, "
             f"comma-separated, e.g. '+40g@1.5,-40g@5' (each within the run, at most {PAYLOAD_CAP_G:g} g); "
             "a first entry without a time is a toy in the holder from the start (the approach too): "
             "'40g,-40g@4.5'.")]
    = "none",
    output: Annotated[pathlib.Path | None, typer.Option("-o", "--output",
                      help="Run log to write (default: TRAJECTORY with suffix .run.h5).")] = None,
    plot: Annotated[bool, typer.Option(help="Draw the paper's figures for this run.")] = False,
    figures: Annotated[pathlib.Path | None, typer.Option(
        help="Directory of the figures (default: beside the run log).")] = None,
    approach: Annotated[float, typer.Option(
        help=f"Seconds to move from the grip to the start {caps(0, TIME_CAP, 's')}; lengthened when the "
             "distance needs it (peak speed at most 0.15 m/s or half --speed-limit; with --controller "
             "impedance at most the trajectory's own peak speed, and a contact pauses it); 0: no "
             "approach, and a start more than 5 mm from the grip is refused.",
        callback=bounded(0.0, TIME_CAP, "s"))] = 2.0,
    settle: Annotated[float, typer.Option(help=f"Seconds holding the end {caps(0, TIME_CAP, 's')}.",
                                          callback=bounded(0.0, TIME_CAP, "s"))] = 0.5,
    speed_limit: Annotated[float, typer.Option(
        help=f"Safety: largest grip speed (m/s) {caps(0.01, SPEED_CAP, 'm/s')}.",
        callback=bounded(0.01, SPEED_CAP, "m/s"))] = 0.6,
    torque_limit: Annotated[float, typer.Option(help="Safety: largest torque per motor (counts) "
                                                "[1 to 4096 counts].",
                                                callback=bounded(1.0, 4096.0, "counts"))] = 3000.0,
    estop: Annotated[int, typer.Option(help="Safety: grip buttons (bit mask) that stop the motors.",
                                       min=0, max=15)] = 15,
    serial: Annotated[str | None, typer.Option(help="USB serial of the Falcon (several attached).")] = None,
    firmware: Annotated[pathlib.Path | None, typer.Option(help=_FIRMWARE_HELP)] = None,
    realtime: Annotated[bool, typer.Option(help="emulated: run in real time (else virtual time).")] = False,
    fault: Annotated[list[str] | None, typer.Option(
        help="emulated: inject NAME@SECONDS, seconds from the trajectory's start like --payload (repeat "
             "or comma-separate: stall@1,unstall@1.2; faults: drop, corrupt, stall, unstall, unplug, ...).")]
    = None,
    yes: Annotated[bool, typer.Option("--yes", help="usb: do not ask before the Falcon moves.")] = False,
    seed: Annotated[int, typer.Option(help=_SEED_HELP, min=0, max=SEED_CAP)] = 0,
    status: Annotated[bool | None, typer.Option(help="Live status line (default: on a terminal).")] = None,
    profile: Annotated[pathlib.Path | None, typer.Option(
        help="Device profile (from `falconlfd identify`) with this Falcon's model; default: the "
             "installed profile of the device when there is one, else Table 1.")] = None,
    wall: Annotated[str | None, typer.Option(
        help="sim/mujoco: an obstacle, a wall through X,Y,Z (m) with normal NX,NY,NZ towards the free "
             "side, as 'X,Y,Z:NX,NY,NZ' (2000 N/m); try it with --controller impedance.")] = None,
    wall_hold: Annotated[float | None, typer.Option(
        help="sim/mujoco, with --wall: the wall is taken away this long after the first touch "
             f"(default 1.5 s) {caps(0.01, TIME_CAP, 's')}.",
        callback=bounded(0.01, TIME_CAP, "s"))] = None,
    max_toy_grams: Annotated[float | None, typer.Option(
        help="Heaviest toy of the payload estimate's range (g); default: what --torque-limit holds "
             "on this trajectory with a 30 % margin (docs/control.md) (above 0, at most 1000 g).",
        callback=bounded(0.0, 1000.0, "g", lo_open=True))] = None,
    force: Force = False,
) -> None:
    """Replay a trajectory: move smoothly to its start, then follow it with the chosen controller.

    With --controller impedance the adaptive law runs in its impedance mode: compliant and
    paused when something blocks the grip, resuming when it lets go."""
    from ..control import make_controller
    from ..dynamics import PAPER_PARAMETERS
    from ..loop import run_replay
    from ..loop._realtime import _signals_deferred
    from ..loop.summary import payload_bounds, tracking_error
    from ..plant import PlantError
    from ..profile import device_serial, find_profile, load_profile
    from ..safety import SafePlant, SafetyLimits
    from ..storage import load_trajectory
    from ..units import GRAMS_PER_MASS_UNIT

    kind = device.value
    out = output if output is not None else trajectory.with_name(trajectory.stem + ".run.h5")
    fig_dir = None
    if plot:
        fig_dir = figures if figures is not None else out.with_name(out.stem + "_figures")
    inputs = [("TRAJECTORY", trajectory), ("--firmware", firmware), ("--profile", profile)]
    check_outputs([("-o", out)], inputs, force=force)
    if plot:
        from ..figures import PAPER_FIGURES

        check_output_dir("--figures", fig_dir, force=force, files=PAPER_FIGURES, inputs=inputs)
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise InputError("--plot needs matplotlib: pip install 'falconlfd[plot]'") from None
    elif figures is not None:
        raise InputError("--figures names where the figures of --plot go; add --plot")
    traj = load_trajectory(trajectory)
    run_end = float(traj.duration) + settle
    if kind == "usb" and payload.strip().lower() not in ("", "none", "0"):
        raise InputError("--payload describes a simulated toy; with --device usb put a real one in "
                         "the holder")
    if fault and kind != "emulated":
        raise InputError("--fault needs --device emulated")
    _check_device_options(kind, realtime=realtime, firmware=firmware, serial=serial)
    faults = _parse_faults(fault, run_end, "the trajectory's start")
    schedule = _TrajectoryClock(_parse_payload(payload, run_end))
    chosen = load_profile(profile) if profile is not None else None
    # on the real Falcon a heartbeat thread also stops the motors if the loop itself hangs
    limits = SafetyLimits(torque=torque_limit, speed=speed_limit, estop_buttons=estop,
                          heartbeat=kind == "usb")
    obstacle = None
    if wall is None and wall_hold is not None:
        raise InputError("--wall-hold says when a --wall is taken away; add --wall")
    if wall is not None:
        if kind not in ("sim", "mujoco"):
            raise InputError("--wall is a simulated obstacle: use it with --device sim or mujoco")
        import numpy as np

        from ..obstacles import HandWall, Wall

        p_txt, sep, n_txt = wall.partition(":")
        try:
            p_w, n_w = [float(v) for v in p_txt.split(",")], [float(v) for v in n_txt.split(",")]
        except ValueError:
            p_w = n_w = []
        if not sep or len(p_w) != 3 or len(n_w) != 3:
            raise typer.BadParameter(f"{wall!r} is not X,Y,Z:NX,NY,NZ", param_hint="--wall")
        try:
            w = Wall(point=p_w, normal=n_w)
        except InputError as exc:  # a zero normal, a non-finite point: say which option
            raise InputError(f"--wall {wall!r}: {exc}") from None
        from ..geometry import HOME

        # the simulated grip rests at HOME: inside the wall its spring would fling it at the first
        # cycle (a wall that the approach or the path meets later is what it is for)
        depth = float(np.dot(np.asarray(w.point) - np.asarray(HOME, dtype=float), w.normal))
        if depth > -1e-4:  # behind the wall, or on it
            where = f"{depth * 1e3:.1f} mm behind the wall" if depth > 1e-4 else "on the wall"
            raise InputError(f"--wall {wall!r}: the grip rests (at home) and starts {where} (the normal "
                             "points to the free side): the replay could not start freely; move the wall "
                             "along the path or turn its normal")
        obstacle = HandWall(w, 1.5 if wall_hold is None else wall_hold)
    if kind == "usb" and not yes:
        typer.confirm("The Falcon will move to the start of the trajectory and follow it. Keep the area "
                      "clear; any grip button stops it. Start?", abort=True)
    plant, sim, link = _open_device(kind, serial=serial, firmware=firmware, realtime=realtime, seed=seed,
                                    payload=schedule, f_ext=obstacle)
    if chosen is None:
        chosen = find_profile(device_serial(plant) or kind)
    params = chosen.params if chosen is not None else PAPER_PARAMETERS
    time_scale = None
    if controller.value == "impedance":
        from ..control import ImpedanceController
        from ..timescale import TimeScale

        time_scale = TimeScale(tau0=float(traj.t[0]))
        ctrl = ImpedanceController.for_task(traj, params, time_scale=time_scale, max_toy_grams=max_toy_grams,
                                            points=traj.x, torque_limit=float(torque_limit))
        _say(f"payload range: no toy to {ctrl.max_toy_grams:.0f} g")
    else:
        if controller.value == "pd" and max_toy_grams is not None:
            raise InputError("--max-toy-grams sets the payload estimate's range; --controller pd has no "
                             "estimate")
        range_opts = {} if controller.value == "pd" else {
            "max_toy_grams": max_toy_grams, "points": traj.x, "torque_limit": float(torque_limit)}
        ctrl = make_controller(controller.value, params=params, **range_opts)
        if controller.value == "adaptive":
            _say(f"payload range: no toy to {ctrl.max_toy_grams:.0f} g")
    adapts = bool(getattr(ctrl, "adapt", False))
    _say("model: " + (f"profile of {chosen.device or kind}" if chosen is not None
                      else "Table 1 (no profile)"))
    safe = SafePlant(plant, limits)
    line = StatusLine(status, adapts=adapts)

    def on_cycle(log, k: int) -> None:
        if k == log.start_index:  # payload and fault times count from the trajectory's start
            if sim is not None:
                schedule.offset = sim.t
            if link is not None:
                for t, name in faults:
                    link.schedule(link.t + t, name)
        line(log, k)

    def annotate(log) -> None:
        log.meta.update(payload=schedule.schedule.describe(), torque_limit=float(torque_limit),
                        speed_limit=float(speed_limit), faults=",".join(f"{n}@{t:g}" for t, n in faults))
        if time_scale is not None:  # the impedance mode's contacts and retries, for `show`
            log.meta.update(contact_events=", ".join(f"{name} at {t:.3f} s" for t, name in ctrl.events),
                            retries=int(ctrl.retries), retries_blocked=int(ctrl.retries_blocked))

    error = None
    try:
        log = run_replay(plant, ctrl, traj, approach=approach, settle=settle, safety=safe,
                         on_cycle=on_cycle, time_scale=time_scale)
    except KeyboardInterrupt as exc:
        with _signals_deferred():  # a second Ctrl-C (or timeout's copy to the group) must not lose it
            line.done()
            part = getattr(exc, "run_log", None)
            kept = []
            if part is not None and part.n:
                annotate(part)
                kept.append(f"the run log so far ({part.n} cycles, {part.n * part.dt:.3f} s) in "
                            f"{_save_log(part, out)}")
            _close(safe, line)
        raise _interrupted(exc, kept) from None
    except PlantError as exc:  # a safety stop or a device failure: keep what was logged
        error = exc
        log = _partial_log(exc)
    finally:
        _close(safe, line)
    annotate(log)
    saved = _save_log(log, out)
    typer.echo(f"run log: {saved}")
    if log.meta.get("approach_lengthened_from") is not None:
        typer.echo(f"approach lengthened from {log.meta['approach_lengthened_from']:g} s to "
                   f"{log.meta['approach']:.3f} s: {log.meta['start_gap'] * 1e3:.0f} mm at a gentle speed")
    typer.echo(_period_line(log))
    te = tracking_error(log)
    if te is not None and error is None:
        msg = f"tracking error: rms {te[0] * 1e3:.3f} mm, max {te[1] * 1e3:.3f} mm"
        if adapts:
            msg += (f"; estimated toy at the end {log.payload_estimate_g[log.n - 1]:+.1f} g (gamma_hat "
                    f"{log.gamma_hat[log.n - 1]:.3f}, m_hat {log.m_hat[log.n - 1]:.0f})")
        typer.echo(msg)
    if time_scale is not None:
        ev = ", ".join(f"{name} at {t:.3f} s" for t, name in ctrl.events) or "none"
        typer.echo(f"impedance mode: contact events {ev}")
        if ctrl.retries:
            typer.echo(f"impedance mode: {ctrl.retries} {'retry' if ctrl.retries == 1 else 'retries'} to "
                       f"resume, {ctrl.retries_blocked} found the grip still blocked")
    if obstacle is not None:
        typer.echo(f"wall touched at {obstacle.touched_at:.3f} s (plant time), taken away {obstacle.hold:g} "
                   "s later" if obstacle.touched_at is not None else "the wall was never touched")
    if adapts:
        from ..loop.runlog import bound_message

        b = payload_bounds(log)
        note = bound_message(b) if b is not None else None
        if note:
            typer.echo(f"note: {note}")
    if plot:
        from ..figures import paper_figures

        fig_dir.mkdir(parents=True, exist_ok=True)
        t0 = float(traj.t[0])
        events = [(t0 + t, f"{dm * GRAMS_PER_MASS_UNIT:+.0f} g") for t, dm in schedule.schedule.events]
        files = paper_figures(traj, {controller.value: log}, fig_dir, m_bar=getattr(ctrl, "m_bar", 972.0),
                              m_true=sim.true_params.m if hasattr(sim, "true_params") else None,
                              events=events)
        typer.echo(f"figures: {', '.join(str(f) for f in files)}")
    if error is not None:
        typer.echo(f"stopped: {error}", err=True)
        raise typer.Exit(_STOPPED)
    if log.meta.get("stop_reason") == "time limit":  # the replay's clock never reached the end
        from ..control.impedance import CONTACT

        why = ("paused in contact until the time limit" if getattr(ctrl, "contact", None) == CONTACT
               else "stopped at the time limit")
        done = float(time_scale.tau) - float(traj.t[0])  # the limit exists only with a time scale
        # (the approach runs on the time scale too: paused there, tau is still before the start)
        where = (f"{done:.3f} s of {traj.duration:.3f} s replayed" if done >= 0.0
                 else "during the approach, before the trajectory's start")
        typer.echo(f"did not complete: {why} ({where}); the run log is kept", err=True)
        raise typer.Exit(_STOPPED)
