"""``falconlfd identify``: identify this Falcon's dynamic parameters and write its profile.

A safe excitation (bounded in workspace, speed, torque and time; rest to rest; the safety
layer on), then least squares with varphi identified (:mod:`falconlfd.identification`).
Prints each parameter with its 95 % interval beside Table 1, and the held-out residual
beside Table 1's on the same data. Exit codes: 0 done, 2 usage or input error, 3 the run
was stopped (safety, device failure), 4 the data were refused (not exciting enough).
"""

from __future__ import annotations

import enum
import math
import pathlib
from typing import Annotated

import typer

from ..errors import InputError
from . import app
from ._common import Force, bounded, caps, check_outputs, same_file

_REFUSED = 4
_STOPPED = 3


class IdentifyDevice(enum.StrEnum):
    sim = "sim"
    emulated = "emulated"
    usb = "usb"
    mujoco = "mujoco"


def _check_install(output: pathlib.Path, installed: pathlib.Path, force: bool) -> None:
    """-o and the installed profile; an existing installed one is said so (not 'choose another
    --install': it is a flag, the place follows from the device)."""
    if (installed.exists() or installed.is_symlink()) and not force and not same_file(output, installed):
        raise InputError(f"--install: {installed} already exists (the installed profile of this device); "
                         "pass --force to replace it")
    check_outputs([("-o", output), ("--install", installed)], force=force)


@app.command()
def identify(
    device: Annotated[IdentifyDevice, typer.Option(help="sim, emulated, usb or mujoco.")],
    output: Annotated[pathlib.Path, typer.Option("-o", "--output",
                                                 help="Profile to write (JSON: a name ending in .json).")],
    duration: Annotated[float, typer.Option(help=f"Seconds of excitation {caps(5, 60, 's')}.",
                                            callback=bounded(5.0, 60.0, "s"))] = 20.0,
    seed: Annotated[int, typer.Option(help="Seed of the excitation (and of simulated devices) "
                                      "[0 to 4294967295].", min=0, max=2**32 - 1)] = 0,
    install: Annotated[bool, typer.Option(
        help="Also install the profile where replay, experiment and sessions find it (keyed by "
             "the USB serial, else by the device kind).")] = False,
    mismatch: Annotated[float, typer.Option(help=f"sim: plant parameter mismatch (fraction) {caps(0, 0.5)}.",
                                            callback=bounded(0.0, 0.5))] = 0.0,
    serial: Annotated[str | None, typer.Option(help="usb: serial of the Falcon (several attached).")] = None,
    firmware: Annotated[pathlib.Path | None, typer.Option(help="usb/emulated: firmware image.")] = None,
    realtime: Annotated[bool, typer.Option(help="emulated: run in real time.")] = False,
    yes: Annotated[bool, typer.Option("--yes", help="usb: do not ask before the Falcon moves.")] = False,
    force: Force = False,
) -> None:
    """Excite the Falcon safely for about 20 s and fit its model; write the device profile."""
    from rich.console import Console
    from rich.table import Table

    from ..identification import IdentificationError
    from ..identification import identify as run_identify
    from ..plant import PlantError
    from ..profile import device_serial, profile_from_result, profile_path_for, save_profile
    from ..safety import SafePlant, SafetyLimits
    from ..sim import FalconSimulator, SimConfig
    from ._device import _open_device

    kind = device.value
    installed = None
    outputs = [("-o", output)]
    check_outputs(outputs, [("--firmware", firmware)], force=force)
    if output.suffix.lower() != ".json":  # replay, experiment and sessions read a profile as JSON
        raise InputError(f"-o {output}: a device profile is a JSON file; give a name ending in .json "
                         "(e.g. falcon.profile.json)")
    if install and (kind != "usb" or serial):  # the key is known before the device opens: refuse early
        early = profile_path_for(serial if kind == "usb" else kind)
        early.parent.mkdir(parents=True, exist_ok=True)
        _check_install(output, early, force)
    if kind == "sim":
        plant = FalconSimulator(SimConfig(mismatch=mismatch), seed=seed)
    else:
        if mismatch:
            raise typer.BadParameter("--mismatch applies to --device sim only", param_hint="--mismatch")
        if kind == "usb" and not yes:
            typer.confirm(f"The Falcon will move for about {duration:.0f} s within a few centimetres of the "
                          "middle of its workspace. Keep the area clear; any grip button stops it. Start?",
                          abort=True)
        plant, _, _ = _open_device(kind, serial=serial, firmware=firmware, realtime=realtime, seed=seed)
    serial_found = device_serial(plant)
    key = serial_found or kind
    if install:
        installed = profile_path_for(key)
        try:  # a USB Falcon's serial is known only now: close it before refusing
            installed.parent.mkdir(parents=True, exist_ok=True)
            _check_install(output, installed, force)
        except BaseException:
            plant.close()
            raise
    from ..identification import ExcitationSpec

    spec = ExcitationSpec(duration=duration)
    safe = SafePlant(plant, SafetyLimits(torque=spec.torque_limit, speed=max(2.0 * spec.max_speed, 0.1),
                                         heartbeat=kind == "usb"))
    con = Console(stderr=True)
    try:
        con.print(f"identifying {plant.name}: {duration:g} s of excitation (seed {seed})")
        result = run_identify(safe, duration=duration, seed=seed, spec=spec,
                              approach=2.0 if plant.realtime else None, safety=safe)
    except IdentificationError as exc:
        typer.echo(f"refused: {exc}", err=True)
        raise typer.Exit(_REFUSED) from None
    except PlantError as exc:
        typer.echo(f"stopped: {exc}", err=True)
        raise typer.Exit(_STOPPED) from None
    finally:
        safe.close()
    profile = profile_from_result(result, serial=serial_found, device=plant.name)
    save_profile(profile, output)
    if installed is not None:
        save_profile(profile, installed)
    out = Console()
    table = Table(title=f"Identified model of {plant.name}")
    for col in ("parameter", "value", "95 % +-", "Table 1"):
        table.add_column(col)
    for row in result.summary_rows():
        table.add_row(*row)
    out.print(table)
    out.print(f"held-out torque residual: {result.heldout_rms:.2f} counts RMS with this fit, "
              f"{result.table1_heldout_rms:.2f} with Table 1 (torques {result.heldout_torque_rms:.1f} RMS; "
              f"{result.rows['heldout']} held-out rows, condition number {result.condition_number:.0f})")
    ex = result.excitation
    out.print(f"excitation: {ex['duration_s']:g} s, largest torque {ex['max_torque_counts']:.0f} counts, "
              f"reference speed up to {ex['max_reference_speed_m_s'] * 1e3:.0f} mm/s, excursion "
              f"{ex['max_excursion_m'] * 1e3:.1f} mm")
    out.print(f"profile: {output}" + (f" (installed as {installed})" if installed else ""))
    if not math.isfinite(result.heldout_rms):  # pragma: no cover - defensive
        raise typer.Exit(_REFUSED)
