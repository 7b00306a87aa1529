"""``falconlfd app LIB --device ...``: the helper's app, a local web server.

Prints the address to open (with a one-time token in it), serves until Ctrl-C, then stops
whatever runs (zero torque) and closes the library. Binds to 127.0.0.1 unless ``--host``
asks for another address (a tablet on the local network: ``--host 0.0.0.0``).
"""

from __future__ import annotations

import enum
import pathlib
from typing import Annotated

import typer

from ..errors import InputError
from . import app
from ._common import bounded, caps, check_output_dir


class AppDevice(enum.StrEnum):
    sim = "sim"
    emulated = "emulated"
    usb = "usb"
    mujoco = "mujoco"


def _check_library(library: pathlib.Path) -> None:
    """Without ``--create``, LIB must be a task library: a typo would start an empty one."""
    from ..library import DB_NAME

    if (library / DB_NAME).is_file():
        return
    if not library.exists():
        what = "does not exist"
    elif library.is_dir() and not any(library.iterdir()):
        what = "is an empty folder, not a task library"
    else:
        raise InputError(f"LIB {library} is not a task library (no {DB_NAME} in it); give the library's "
                         "folder, or a new folder with --create")
    raise InputError(f"LIB {library} {what}; check the path, or pass --create to start a new, empty library "
                     "there")


@app.command("app")
def app_command(
    library: Annotated[pathlib.Path, typer.Argument(
        help="The task library's folder (an existing library; --create starts a new one).")],
    device: Annotated[AppDevice, typer.Option(help="sim, emulated, usb (the real Falcon) or mujoco.")],
    port: Annotated[int, typer.Option(help="TCP port (0: any free port) " + caps(0, 65535),
                                      callback=bounded(0, 65535))] = 8765,
    host: Annotated[str, typer.Option(help="Address to listen on. The default serves this computer "
                                      "only; 0.0.0.0 serves a tablet on the local network too.")]
    = "127.0.0.1",
    serial: Annotated[str | None, typer.Option(help="usb: serial of the Falcon (several attached).")] = None,
    firmware: Annotated[pathlib.Path | None, typer.Option(
        help="usb, emulated: the Falcon's firmware image.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the simulated devices [0 to 4294967295].", min=0,
                                      max=2**32 - 1)] = 0,
    reach_duration: Annotated[float, typer.Option(
        help="sim/emulated: seconds of the scripted hand's reach " + caps(0.5, 30, "s"),
        callback=bounded(0.5, 30.0, "s"))] = 3.0,
    toy_grams: Annotated[float, typer.Option(
        help="sim/emulated: grams of the simulated toy during replays " + caps(0, 500, "g"),
        callback=bounded(0.0, 500.0, "g"))] = 0.0,
    child_speed_limit: Annotated[float, typer.Option(
        help="Checks warn above this speed (m/s) " + caps(0.01, 1.0, "m/s"),
        callback=bounded(0.01, 1.0, "m/s"))] = 0.25,
    create: Annotated[bool, typer.Option(
        "--create", help="Start a new, empty library when LIB does not exist (or is an empty folder).")]
    = False,
) -> None:
    """Start the helper's app: teach, check, save and play tasks from a browser."""
    from ..app import DeviceOptions, Station
    from ..app._serve import AppServer

    if serial is not None and device.value != "usb":
        raise InputError(f"--serial applies to --device usb only (not {device.value})")
    if firmware is not None and device.value not in ("usb", "emulated"):
        raise InputError(f"--firmware applies to --device usb or emulated only (not {device.value})")
    check_output_dir("LIB", library)  # a folder that cannot be created or written: before the device opens
    if not create:
        _check_library(library)
    opts = DeviceOptions(kind=device.value, serial=serial, firmware=firmware, seed=seed,
                         reach_duration=reach_duration, payload_grams=toy_grams)
    station = Station(library, opts, child_speed_limit=child_speed_limit, create=create)
    try:
        server = AppServer(station, host=host, port=port)
    except BaseException:
        station.close()
        raise
    typer.echo(f"falconlfd app: library {library}, device {device.value}")
    if host not in ("127.0.0.1", "localhost", "::1"):
        typer.echo(f"Serving the local network on {host} (anyone with the address and token can use it).")
    typer.echo("Open this address in a browser (it holds the access token; keep it private):")
    typer.echo(f"    {server.url}")
    typer.echo("API documentation: the same address with /docs instead of /. Stop with Ctrl-C.")
    server.serve_forever()
