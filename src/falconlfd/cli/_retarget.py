"""``falconlfd retarget``, ``rescale`` and ``promp``: stored tasks to new places and speeds.

Thin wrappers of :mod:`falconlfd.primitives` (the same functions the helper's app calls).
Points are ``X,Y,Z`` in metres in the Falcon's frame (x right, y up, z towards the user;
mid-workspace is ``0,0,0.11``).
"""

from __future__ import annotations

import pathlib
from typing import Annotated

import typer

from . import app
from ._common import Force, bounded, caps, check_outputs, same_file

#: A coordinate beyond this (m) is a typo, refused as typed before any file is read (the
#: Falcon reaches about 0.06 m from its middle; the fit itself says how far a nearer point is out).
MAX_COORD = 1.0


def _point(text: str, option: str):
    """``X,Y,Z`` in metres, each coordinate at most :data:`MAX_COORD` from zero (refused before any
    file is read: huge values overflowed the fit)."""
    parts = [p.strip() for p in text.split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(v == v and abs(v) != float("inf") for v in vals):
        raise typer.BadParameter(f"{text!r} is not three numbers X,Y,Z in metres "
                                 "(for example 0.01,0.02,0.12)", param_hint=option)
    for axis, v in zip("xyz", vals, strict=True):
        if abs(v) > MAX_COORD:
            raise typer.BadParameter(f"{text!r}: {axis} = {v:g} m is beyond {MAX_COORD:g} m; the Falcon's "
                                     "workspace is x -0.06 to 0.06, y -0.065 to 0.065, z 0.055 to 0.185 m",
                                     param_hint=option)
    return vals


def _mm(p) -> str:
    return "(" + ", ".join(f"{v * 1e3:.1f}" for v in p) + ") mm"


def _limits(mode_speed):
    from ..primitives import ReplayLimits

    return ReplayLimits(mode_speed=mode_speed)


@app.command()
def retarget(
    traj: Annotated[pathlib.Path, typer.Argument(help="Trajectory file (HDF5) of the demonstrated task.")],
    start: Annotated[str, typer.Option(help="New start X,Y,Z (m), each at most 1 m from 0 (the workspace: "
                                 "x -0.06 to 0.06, y -0.065 to 0.065, z 0.055 to 0.185).")],
    goal: Annotated[str, typer.Option(
        help="New goal X,Y,Z (m); equal to --start for a pick-and-return loop.")],
    output: Annotated[pathlib.Path, typer.Option("-o", "--output", help="Trajectory file to write.")],
    duration: Annotated[float | None, typer.Option(
        help=f"Duration of the result (s) {caps(0.1, 600, 's')}; default the demonstration's.",
        callback=bounded(0.1, 600, "s"))] = None,
    mode_speed: Annotated[float | None, typer.Option(
        help=f"Speed limit of the child's mode (m/s) {caps(0.001, 0.3, 'm/s')}, on top of the device's.",
        callback=bounded(0.001, 0.3, "m/s"))] = None,
    force: Force = False,
) -> None:
    """Carry a demonstrated movement to a new start and goal (dynamic movement primitive)."""
    from ..primitives import retarget as _retarget
    from ..storage import load_trajectory, save_trajectory

    p0, p1 = _point(start, "--start"), _point(goal, "--goal")
    check_outputs([("-o", output)], [("TRAJ", traj)], force=force)
    tr = load_trajectory(traj)
    new = _retarget(tr, p0, p1, duration=duration, limits=_limits(mode_speed))
    save_trajectory(new, output)
    info = new.meta["retarget"]
    typer.echo(f"retargeted {traj} -> {output}: {_mm(new.start)} to {_mm(new.end)}, {new.duration:.2f} s, "
               f"peak speed {new.peak_speed * 1e3:.0f} mm/s ({info['mode']}, scale {info['scale']:.3f}, "
               f"rotation {info['rotation_deg']:.1f} deg, "
               f"end correction {info['end_correction_m'] * 1e6:.1f} um)")


@app.command()
def rescale(
    traj: Annotated[pathlib.Path, typer.Argument(help="Trajectory file (HDF5).")],
    speed: Annotated[float, typer.Option(
        help=f"Speed factor {caps(0.05, 4, '')}: 0.5 is half speed (twice as long); above 1 only "
             "within the speed limits.", callback=bounded(0.05, 4.0, ""))],
    output: Annotated[pathlib.Path, typer.Option("-o", "--output", help="Trajectory file to write.")],
    mode_speed: Annotated[float | None, typer.Option(
        help=f"Speed limit of the child's mode (m/s) {caps(0.001, 0.3, 'm/s')}, on top of the device's.",
        callback=bounded(0.001, 0.3, "m/s"))] = None,
    force: Force = False,
) -> None:
    """Replay the same path slower (or faster, within the device's and the mode's speed limits)."""
    from ..primitives import scale_speed
    from ..storage import load_trajectory, save_trajectory

    check_outputs([("-o", output)], [("TRAJ", traj)], force=force)
    tr = load_trajectory(traj)
    new = scale_speed(tr, speed, limits=_limits(mode_speed))
    save_trajectory(new, output)
    typer.echo(f"rescaled {traj} -> {output}: {tr.duration:.2f} s -> {new.duration:.2f} s, peak speed "
               f"{tr.peak_speed * 1e3:.0f} -> {new.peak_speed * 1e3:.0f} mm/s")


@app.command()
def promp(
    trajs: Annotated[list[pathlib.Path], typer.Argument(help="Two or more trajectory files of one task.")],
    output: Annotated[pathlib.Path, typer.Option("-o", "--output", help="Mean trajectory file to write.")],
    via: Annotated[list[str] | None, typer.Option(
        help="Pass through a point: PHASE:X,Y,Z with PHASE in [0, 1] (0 start, 1 goal); repeatable.")] = None,
    force: Force = False,
) -> None:
    """Mean and spread of several demonstrations (a ProMP), optionally through new points."""
    import numpy as np

    from ..primitives import TaskDistribution
    from ..storage import load_trajectory, save_trajectory

    points = []
    for v in via or []:
        z, sep, rest = v.partition(":")
        try:
            zf = float(z)
        except ValueError:
            zf = float("nan")
        if not sep or not (0.0 <= zf <= 1.0):
            raise typer.BadParameter(f"{v!r} is not PHASE:X,Y,Z with PHASE in [0, 1]", param_hint="--via")
        points.append((zf, _point(rest, "--via")))
    for i, a in enumerate(trajs):
        for j in range(i):
            if same_file(a, trajs[j]):
                raise typer.BadParameter(f"{a} is given twice (TRAJ {j + 1} and {i + 1}): a ProMP needs "
                                         "different demonstrations", param_hint="TRAJS")
    check_outputs([("-o", output)], [(f"TRAJ {i + 1}", p) for i, p in enumerate(trajs)], force=force)
    dist = TaskDistribution.from_trajectories([load_trajectory(p) for p in trajs])
    for z, p in points:
        dist = dist.condition(z, p)
    mean = dist.to_trajectory()
    save_trajectory(mean, output)
    sd = dist.std(np.linspace(0.0, 1.0, 51))
    typer.echo(f"ProMP of {len(trajs)} demonstrations -> {output}: {_mm(mean.start)} to {_mm(mean.end)}, "
               f"{mean.duration:.2f} s; spread (1 sd) up to {sd.max() * 1e3:.1f} mm, at the goal "
               f"{sd[-1].max() * 1e3:.1f} mm")
