"""``falconlfd tasks LIB ...``: build and share a task library (:mod:`falconlfd.library`).

``add`` creates the library folder when it does not exist yet; every other command needs
an existing library. ``remove`` keeps the task recoverable (``restore``); ``purge``
deletes removed tasks for good. ``export`` writes one task-set file a helper can send to
another; ``import`` adds its tasks.
"""

from __future__ import annotations

import json
import pathlib
from typing import Annotated

import typer

from . import app
from ._common import Force, bounded, check_output_dir, check_outputs, signal_name

tasks_app = typer.Typer(help="Build, edit and share a task library (a folder of tasks).",
                        no_args_is_help=True)
app.add_typer(tasks_app, name="tasks")


def _lib(ctx: typer.Context, create: bool = False, write: bool = False):
    """The library; ``create`` or ``write``: its folder is first checked to be writable (or
    creatable), so an unwritable place is one clear line before any work."""
    from ..library import TaskLibrary

    path = ctx.obj["lib"]
    if create or (write and path.exists()):  # a missing library: TaskLibrary says so
        check_output_dir("LIB", path)
    lib = TaskLibrary(path, create=create)
    ctx.call_on_close(lib.close)
    return lib


@tasks_app.callback()
def _tasks(ctx: typer.Context,
           lib: Annotated[pathlib.Path, typer.Argument(help="The library folder.", metavar="LIB")]) -> None:
    """Build, edit and share a task library (a folder of tasks): falconlfd tasks LIB COMMAND ..."""
    ctx.obj = {"lib": lib}


def _describe(t) -> str:
    toy = ""
    if t.toy_name or t.toy_grams is not None:
        grams = f" {t.toy_grams:g} g" if t.toy_grams is not None else ""
        toy = f"  toy: {t.toy_name or 'unnamed'}{grams}"
    segs = f"  segments: {', '.join(s.name for s in t.segments)}" if t.segments else ""
    return f"{t.name}  ({t.duration:.2f} s){toy}{segs}"


@tasks_app.command("add")
def add(ctx: typer.Context,
        name: Annotated[str, typer.Argument(help="The task's name (unique in the library).")],
        trajectory: Annotated[pathlib.Path, typer.Argument(help="Fitted trajectory (HDF5, from `fit`).")],
        toy: Annotated[str | None, typer.Option(help="The toy this task expects.")] = None,
        toy_grams: Annotated[float | None, typer.Option(help="The toy's weight (g) [0 to 1000 g].",
                                                        callback=bounded(0.0, 1000.0, "g"))] = None,
        notes: Annotated[str, typer.Option(help="Notes for helpers.")] = "",
        demonstration: Annotated[pathlib.Path | None, typer.Option(
            help="Source demonstration (default: the one embedded in the trajectory file).")] = None,
        segment: Annotated[list[str] | None, typer.Option(
            help="A part that can be triggered alone, NAME:START-END (s); repeat in order.")] = None,
        author: Annotated[str | None, typer.Option(help="Who made it (default: your login).")] = None,
        ) -> None:
    """Add a task (creates the library if the folder does not exist or is empty)."""
    from ..library import DB_NAME, check_task, parse_segment

    segs = [parse_segment(s) for s in segment or []]
    if not (ctx.obj["lib"] / DB_NAME).exists():  # a new library: no folder made for a typo or a bad file
        check_task(name, trajectory, demonstration=demonstration, toy_name=toy, toy_grams=toy_grams,
                   segments=segs)
    lib = _lib(ctx, create=True)
    try:
        t = lib.add(name, trajectory, demonstration=demonstration, toy_name=toy, toy_grams=toy_grams,
                    notes=notes, segments=segs, author=author)
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt):  # say whether the task is in (the commit is atomic)
            try:
                there = any(t.name == name for t in lib.tasks())
            except Exception:
                there = False
            typer.echo(f"interrupted ({signal_name(exc)}): {name!r} was "
                       + ("added before it" if there else "not added; the library is as it was"), err=True)
            if there:
                lib.close()
                raise
        lib.discard_if_new()  # a first add that failed (a full disk, Ctrl-C) leaves no empty library
        raise
    typer.echo(f"added {_describe(t)}")
    if t.toy_grams:
        _warn_above_payload_range(t)


def _warn_above_payload_range(t) -> None:
    """A toy heavier than the Falcon can carry along this task (Table 1's model, the default
    torque limit) would sag out of the grip's reach and end in a safety stop: say so now."""
    from ..control.payload import max_toy_grams
    from ..dynamics import PAPER_PARAMETERS

    top = max_toy_grams(PAPER_PARAMETERS, points=t.load_trajectory().x)
    if t.toy_grams > top:
        typer.echo(f"warning: a {t.toy_grams:g} g toy is above what the Falcon can carry along {t.name!r} "
                   f"(up to {top:.0f} g with Table 1's model and the default torque limit): a replay "
                   "would end in a safety stop; use a lighter toy", err=True)


@tasks_app.command("list")
def list_(ctx: typer.Context,
          removed: Annotated[bool, typer.Option(help="List the removed (recoverable) tasks instead.")]
          = False,
          as_json: Annotated[bool, typer.Option("--json", help="JSON on stdout.")] = False) -> None:
    """List the tasks."""
    lib = _lib(ctx)
    tasks = lib.tasks(removed=removed)
    if as_json:
        typer.echo(json.dumps([t.to_dict() for t in tasks], indent=1))
        return
    if not tasks:
        typer.echo("no removed tasks" if removed else "no tasks")
    for t in tasks:
        typer.echo(_describe(t) + (f"  removed {t.removed}" if removed else ""))


@tasks_app.command("show")
def show(ctx: typer.Context, name: Annotated[str, typer.Argument(help="Task name.")],
         as_json: Annotated[bool, typer.Option("--json", help="JSON on stdout.")] = False) -> None:
    """Everything about one task."""
    lib = _lib(ctx)
    t = lib.get(name)
    if as_json:
        typer.echo(json.dumps(t.to_dict(), indent=1))
        return
    traj = t.load_trajectory()
    typer.echo(f"task {t.name}  (uid {t.uid})")
    typer.echo(f"  trajectory: {t.trajectory_path}  {traj.duration:.3f} s, {traj.n_samples} samples, "
               f"peak speed {traj.peak_speed * 1e3:.0f} mm/s")
    typer.echo(f"  demonstration: {t.demonstration_path or 'none'}")
    typer.echo(f"  toy: {t.toy_name or '-'}  {'' if t.toy_grams is None else f'{t.toy_grams:g} g'}")
    typer.echo(f"  made by {t.author} on {t.created}; changed {t.modified}")
    for s in t.segments:
        typer.echo(f"  segment {s.name}: {s.t0:.3f}-{s.t1:.3f} s")
    if t.notes:
        typer.echo(f"  notes: {t.notes}")


@tasks_app.command("rename")
def rename(ctx: typer.Context, old: Annotated[str, typer.Argument(help="Current name.")],
           new: Annotated[str, typer.Argument(help="New name.")]) -> None:
    """Rename a task."""
    t = _lib(ctx, write=True).rename(old, new)
    typer.echo(f"renamed {old} -> {t.name}")


@tasks_app.command("remove")
def remove(ctx: typer.Context, name: Annotated[str, typer.Argument(help="Task name.")]) -> None:
    """Remove a task (recoverable with `restore`)."""
    _lib(ctx, write=True).remove(name)
    typer.echo(f"removed {name} (bring it back with: falconlfd tasks {ctx.obj['lib']} restore {name!r})")


@tasks_app.command("restore")
def restore(ctx: typer.Context, name: Annotated[str, typer.Argument(help="Removed task's name.")],
            as_name: Annotated[str | None, typer.Option("--as", help="Restore under another name.")] = None
            ) -> None:
    """Bring back a removed task."""
    t = _lib(ctx, write=True).restore(name, as_name=as_name)
    typer.echo(f"restored {t.name}")


@tasks_app.command("purge")
def purge(ctx: typer.Context,
          yes: Annotated[bool, typer.Option("--yes", help="Do not ask.")] = False) -> None:
    """Delete the removed tasks and their files for good."""
    lib = _lib(ctx, write=True)
    n = len(lib.tasks(removed=True))
    if n and not yes:
        typer.confirm(f"Delete {n} removed task(s) for good?", abort=True)
    typer.echo(f"purged {lib.purge()} task(s)")


@tasks_app.command("check")
def check(ctx: typer.Context) -> None:
    """Look for missing, altered or stray files (exit 1 when there are problems)."""
    problems = _lib(ctx).check()
    for p in problems:
        typer.echo(p)
    if problems:
        raise typer.Exit(1)
    typer.echo("library is healthy")


@tasks_app.command("export")
def export(ctx: typer.Context,
           output: Annotated[pathlib.Path, typer.Argument(help="Task-set file to write (.tasks.zip).")],
           names: Annotated[list[str] | None, typer.Argument(help="Tasks to export (default all).")] = None,
           force: Force = False,
           ) -> None:
    """Write tasks as one task-set file to send to another helper."""
    lib = _lib(ctx)
    check_outputs([("OUTPUT", output)], force=force)  # a directory, an unwritable place: before any work
    out = lib.export(output, names or None, force=force)
    typer.echo(f"exported {len(names) if names else len(lib.tasks())} task(s) -> {out}")


@tasks_app.command("import")
def import_(ctx: typer.Context,
            taskset: Annotated[pathlib.Path, typer.Argument(help="Task-set file (from `export`).")],
            replace: Annotated[bool, typer.Option(
                help="Replace tasks with the same name (the old ones stay recoverable).")] = False) -> None:
    """Add the tasks of a task-set file (creates the library if needed)."""
    from ..library import DB_NAME, check_taskset

    if not (ctx.obj["lib"] / DB_NAME).exists():  # a new library: none made for a typo or a foreign file
        check_taskset(taskset)
    lib = _lib(ctx, create=True)
    try:
        added = lib.import_set(taskset, replace=replace)
    except BaseException:
        lib.discard_if_new()  # a first import that failed leaves no empty library
        raise
    typer.echo(f"imported {len(added)} task(s): {', '.join(t.name for t in added)}")
