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

import enum
import pathlib
import sys
import threading
from typing import Annotated

import typer

from ..errors import InputError
from . import app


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
    computed_torque = "computed_torque"
    pd = "pd"


_FIRMWARE_HELP = ("Falcon firmware image (default: $FALCONLFD_FIRMWARE, then "
                  "~/.config/falconlfd/firmware.bin); used with usb, optional with emulated.")
_STOPPED = 3


# --------------------------------------------------------------------------------------
# shared helpers
class StatusLine:
    """``on_cycle`` callback printing one live line to stderr about ten times a second."""

    def __init__(self, enabled: bool | None = None, every: int = 100, label: str = "") -> None:
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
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
        if g == g:
            parts.append(f"gamma_hat {g:.3f} (m_hat {m:.0f})")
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
                 hand=None, buttons=None, p0=None):
    """(plant, simulator or None, link or None) for a device kind."""
    from ..sim import FalconSimulator

    if kind == "usb":
        from ..device import open_falcon

        dev = open_falcon(serial, firmware=firmware, notify=_say)
        return dev, None, None
    if kind == "mujoco":
        from ..mujoco_plant import MujocoFalcon

        plant = MujocoFalcon(payload=payload, seed=seed)
        return plant, plant, None
    sim = FalconSimulator(payload=payload, seed=seed)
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


def _check_output_dir(path: pathlib.Path | None) -> None:
    """Refuse an output path in a missing directory before anything moves."""

    if path is not None and not path.parent.is_dir():
        raise InputError(f"{path}: directory {path.parent} does not exist")


def _period_line(log) -> str:
    st = log.period_stats()
    if not log.realtime:
        return f"{int(st['cycles'])} cycles in virtual time (compute p50 {st['compute_p50'] * 1e6:.0f} us)"
    return (f"{int(st['cycles'])} cycles, period p50 {st['period_p50'] * 1e3:.3f} ms, error p99 "
            f"{st['error_p99'] * 1e6:.0f} us, max {st['error_max'] * 1e6:.0f} us, "
            f"missed deadlines {int(st['missed'])}")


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


# --------------------------------------------------------------------------------------
@app.command()
def record(
    device: Annotated[RecordDevice, typer.Option(help="usb: the Falcon; emulated: the emulated Falcon.")],
    output: Annotated[pathlib.Path, typer.Option("-o", "--output", help="Demonstration file (HDF5).")],
    duration: Annotated[float | None, typer.Option(help="Stop after this many seconds of recording.",
                                                   min=0.001)] = None,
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
    reach_duration: Annotated[float, typer.Option(help="emulated: duration of the scripted reach (s).",
                                                  min=0.1)] = 6.0,
    realtime: Annotated[bool, typer.Option(help="emulated: run in real time (else virtual time).")] = False,
    wait_timeout: Annotated[float | None, typer.Option(help="Give up waiting for the start after S s.",
                                                       min=0.001)] = None,
    log_path: Annotated[pathlib.Path | None, typer.Option("--log", help="Also write the run log (HDF5).")]
    = None,
    seed: Annotated[int, typer.Option(help="Seed of the emulated device.")] = 0,
    status: Annotated[bool | None, typer.Option(help="Live status line (default: on a terminal).")] = None,
) -> None:
    """Record a demonstration: the helper moves the grip; press the grip button (or Enter) to start
    and again to stop. The file grows as it goes: an interrupted session keeps its samples."""
    from ..device import hand_from_file, scripted_session
    from ..loop import run_record
    from ..plant import PlantError
    from ..safety import SafePlant, SafetyLimits
    from ..storage import DemonstrationRecorder

    kind = device.value
    _check_output_dir(output)
    _check_output_dir(log_path)
    hand_fn = buttons = p0 = None
    if kind == "emulated":
        path = None
        dur = reach_duration
        if hand is not None:
            path, dur = hand_from_file(hand)
        hand_fn, buttons, _ = scripted_session(duration=dur, press_at=1.0, path=path, button=button or 1,
                                               seed=seed)
        p0 = hand_fn(0.0)
    limits = SafetyLimits(workspace_margin=None, speed=None, estop_buttons=0,
                          watchdog=0.02 if gravity else None, heartbeat=gravity and kind == "usb")
    plant, _, _ = _open_device(kind, serial=serial, firmware=firmware, realtime=realtime, seed=seed,
                               hand=hand_fn, buttons=buttons, p0=p0)
    safe = SafePlant(plant, limits)
    line = StatusLine(status, label="recording  ")
    error = None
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
                             start=start if keyboard else None,
                             stop=stop, wait_timeout=wait_timeout, safety=safe, on_cycle=line)
        except KeyboardInterrupt:
            line.done()
            _say(f"interrupted: the samples so far are in {output}")
            raise
        except PlantError as exc:  # a safety stop or a device failure mid-run: exit 3, keep the log
            error = exc
            run_log = _partial_log(exc)
    finally:
        _close(safe, line)
    if error is not None:
        if recorder.demonstration is not None:
            typer.echo(f"recorded {recorder.n_samples} samples -> {output} (the samples until the stop)")
        if log_path is not None:
            run_log.save(log_path)
            typer.echo(f"run log: {log_path}")
        typer.echo(f"stopped: {error}", err=True)
        raise typer.Exit(_STOPPED)
    demo = out.demonstration
    typer.echo(f"recorded {out.samples} samples ({demo.duration:.3f} s) -> {output} "
               f"(stopped by {out.stop_reason})")
    typer.echo(_period_line(out.log))
    if log_path is not None:
        out.log.save(log_path)
        typer.echo(f"run log: {log_path}")


# --------------------------------------------------------------------------------------
class _TrajectoryClock:
    """A payload schedule whose times count from the start of the trajectory part."""

    def __init__(self, schedule) -> None:
        self.schedule = schedule
        self.offset = float("inf")

    def __call__(self, t: float) -> float:
        return self.schedule(t - self.offset)


def _parse_faults(faults: list[str]) -> list[tuple[float, str]]:
    from ..device.emulated import FAULTS

    out = []
    for text in faults:
        name, _, at = text.partition("@")
        try:
            t = float(at)
        except ValueError:
            raise InputError(f"fault {text!r}: expected NAME@SECONDS, e.g. unplug@2.0") from None
        if name not in FAULTS:
            raise InputError(f"fault {text!r}: unknown fault {name!r}; known: {', '.join(FAULTS)}")
        out.append((t, name))
    return out


@app.command()
def replay(
    trajectory: Annotated[pathlib.Path, typer.Argument(help="Trajectory file (HDF5, from `falconlfd fit`).")],
    device: Annotated[DeviceKind, typer.Option(help="usb, emulated, sim or mujoco (the closed-chain "
                                               "MuJoCo plant).")] = DeviceKind.sim,
    controller: Annotated[ReplayController, typer.Option(help="Tracking controller.")]
    = ReplayController.adaptive,
    payload: Annotated[str, typer.Option(
        help="emulated/sim/mujoco: payload schedule, grams at seconds from the trajectory start, "
             "e.g. '+40g@1.5,-40g@5'.")] = "none",
    output: Annotated[pathlib.Path | None, typer.Option("-o", "--output",
                      help="Run log to write (default: TRAJECTORY with suffix .run.h5).")] = None,
    plot: Annotated[bool, typer.Option(help="Draw the paper's figures for this run.")] = False,
    figures: Annotated[pathlib.Path | None, typer.Option(
        help="Directory of the figures (default: beside the run log).")] = None,
    approach: Annotated[float, typer.Option(help="Seconds to move from the grip to the start.", min=0.0)]
    = 2.0,
    settle: Annotated[float, typer.Option(help="Seconds holding the end.", min=0.0)] = 0.5,
    speed_limit: Annotated[float, typer.Option(help="Safety: largest grip speed (m/s).", min=0.01)] = 0.6,
    torque_limit: Annotated[float, typer.Option(help="Safety: largest torque per motor (counts).",
                                                min=1.0, max=4096.0)] = 3000.0,
    estop: Annotated[int, typer.Option(help="Safety: grip buttons (bit mask) that stop the motors.",
                                       min=0, max=15)] = 15,
    serial: Annotated[str | None, typer.Option(help="USB serial of the Falcon (several attached).")] = None,
    firmware: Annotated[pathlib.Path | None, typer.Option(help=_FIRMWARE_HELP)] = None,
    realtime: Annotated[bool, typer.Option(help="emulated: run in real time (else virtual time).")] = False,
    fault: Annotated[list[str] | None, typer.Option(
        help="emulated: inject NAME@SECONDS after the start (stall, unplug, drop, corrupt, ...).")] = None,
    yes: Annotated[bool, typer.Option("--yes", help="usb: do not ask before the Falcon moves.")] = False,
    seed: Annotated[int, typer.Option(help="Seed of the simulated devices.")] = 0,
    status: Annotated[bool | None, typer.Option(help="Live status line (default: on a terminal).")] = None,
    profile: Annotated[pathlib.Path | None, typer.Option(
        help="Device profile (from `falconlfd identify`) with this Falcon's model; default: the "
             "installed profile of the device when there is one, else Table 1.")] = None,
) -> None:
    """Replay a trajectory: move smoothly to its start, then follow it with the chosen controller."""
    import numpy as np

    from ..control import make_controller
    from ..dynamics import PAPER_PARAMETERS
    from ..loop import run_replay
    from ..plant import PlantError
    from ..profile import device_serial, find_profile, load_profile
    from ..safety import SafePlant, SafetyLimits
    from ..sim import PayloadSchedule
    from ..storage import load_trajectory
    from ..units import GRAMS_PER_MASS_UNIT

    kind = device.value
    traj = load_trajectory(trajectory)
    if kind == "usb" and payload.strip().lower() not in ("", "none", "0"):
        raise InputError("--payload describes a simulated toy; with --device usb put a real one in "
                         "the holder")
    if fault and kind != "emulated":
        raise InputError("--fault needs --device emulated")
    faults = _parse_faults(fault or [])
    schedule = _TrajectoryClock(PayloadSchedule.parse(payload))
    out = output if output is not None else trajectory.with_name(trajectory.stem + ".run.h5")
    if out.resolve() == trajectory.resolve():
        raise InputError("the run log would overwrite the trajectory; choose another --output")
    _check_output_dir(out)
    chosen = load_profile(profile) if profile is not None else None
    # on the real Falcon a heartbeat thread also stops the motors if the loop itself hangs
    limits = SafetyLimits(torque=torque_limit, speed=speed_limit, estop_buttons=estop,
                          heartbeat=kind == "usb")
    if kind == "usb" and not yes:
        typer.confirm("The Falcon will move to the start of the trajectory and follow it. Keep the area "
                      "clear; any grip button stops it. Start?", abort=True)
    plant, sim, link = _open_device(kind, serial=serial, firmware=firmware, realtime=realtime, seed=seed,
                                    payload=schedule)
    if chosen is None:
        chosen = find_profile(device_serial(plant) or kind)
    params = chosen.params if chosen is not None else PAPER_PARAMETERS
    ctrl = make_controller(controller.value, params=params)
    _say("model: " + (f"profile of {chosen.device or kind}" if chosen is not None
                      else "Table 1 (no profile)"))
    safe = SafePlant(plant, limits)
    line = StatusLine(status)

    def on_cycle(log, k: int) -> None:
        if k == 0 and link is not None:
            for t, name in faults:
                link.schedule(link.t + t, name)
        if k == log.start_index and sim is not None:
            schedule.offset = sim.t  # payload times count from the trajectory's start
        line(log, k)

    error = None
    try:
        log = run_replay(plant, ctrl, traj, approach=approach or None, settle=settle, safety=safe,
                         on_cycle=on_cycle)
    except PlantError as exc:  # a safety stop or a device failure: keep what was logged
        error = exc
        log = _partial_log(exc)
    finally:
        _close(safe, line)
    if log is not None:
        log.meta["payload"] = schedule.schedule.describe()
        log.save(out)
        typer.echo(f"run log: {out}")
        typer.echo(_period_line(log))
        sl = log.phase[: log.n] == 1
        if sl.any() and error is None:
            ref = traj.sample(log.t[sl])[0]
            x = log.truth_x[sl] if log.has_truth else log.x[sl]
            err = np.linalg.norm(x - ref, axis=1)
            typer.echo(f"tracking error: rms {np.sqrt(np.mean(err ** 2)) * 1e3:.3f} mm, "
                       f"max {err.max() * 1e3:.3f} mm; final gamma_hat {log.gamma_hat[log.n - 1]:.3f}")
    if plot and log is not None:
        from ..figures import paper_figures

        fig_dir = figures if figures is not None else out.with_name(out.stem + "_figures")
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
