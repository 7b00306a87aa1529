"""``falconlfd study robustness``: the robustness study on a dask cluster (:mod:`falconlfd.study`)."""

from __future__ import annotations

import pathlib
from typing import Annotated

import typer

from . import app
from ._common import bounded

study_app = typer.Typer(help="Studies over many simulated cases, run on dask.distributed.",
                        no_args_is_help=True)
app.add_typer(study_app, name="study")


def _floats(text: str, option: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise typer.BadParameter(f"expected comma-separated numbers, got {text!r}",
                                 param_hint=option) from None
    if not vals:
        raise typer.BadParameter("expected at least one number", param_hint=option)
    return vals


@study_app.command("robustness")
def robustness(
    out: Annotated[pathlib.Path, typer.Option("--out", "-o", help="Study directory (resumed if it exists).")],
    toys: Annotated[str, typer.Option(help="Toys (g), comma-separated.")] = "0,40,80,150",
    mismatch: Annotated[str, typer.Option(help="Plant parameter factors, comma-separated.")] = "0.8,1.0,1.2",
    noise: Annotated[str, typer.Option(help="Encoder noise (ticks RMS), comma-separated.")] = "0,0.5,1",
    seeds: Annotated[int, typer.Option(help="Seeds 0..N-1.", min=1, max=100)] = 2,
    plants: Annotated[str, typer.Option(help="Plants: sim, mujoco (comma-separated).")] = "sim,mujoco",
    identification: Annotated[str, typer.Option(
        help="both, with or without: the controllers' model identified on each plant, or Table 1.")] = "both",
    identify_duration: Annotated[float, typer.Option(help="Seconds of identification excitation (5-60).",
                                                     callback=bounded(5.0, 60.0, "s"))] = 20.0,
    scheduler: Annotated[str | None, typer.Option(
        help="Address of a running dask scheduler (tcp://host:port); default: a local cluster on this "
             "machine's cores.")] = None,
    workers: Annotated[int | None, typer.Option(help="Workers of the local cluster (default: the cores).",
                                                min=1, max=256)] = None,
    plots: Annotated[bool, typer.Option(help="Draw the plots.")] = True,
) -> None:
    """Sweep toys, mismatch, noise, seeds and plants, with and without identification; write
    cases.csv, table.md and plots. Finished cases are kept: run again to resume."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from ..errors import InputError
    from ..study import StudyGrid, run_study

    ident = {"both": (False, True), "with": (True,), "without": (False,)}.get(identification)
    if ident is None:
        raise typer.BadParameter(f"expected both, with or without, got {identification!r}",
                                 param_hint="--identification")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a directory")
    if out.exists() and (out / "grid.json").exists():
        import json

        old = json.loads((out / "grid.json").read_text())
        typer.echo(f"resuming the study in {out} (earlier grid: {len(old.get('toys', []))} toys, "
                   f"{len(old.get('noise', []))} noise levels)", err=True)
    grid = StudyGrid(toys=_floats(toys, "--toys"), mismatch=_floats(mismatch, "--mismatch"),
                     noise=_floats(noise, "--noise"), seeds=tuple(range(seeds)),
                     plants=tuple(p.strip() for p in plants.split(",") if p.strip()), identified=ident,
                     identify_duration=identify_duration)
    con = Console()
    with Progress(TextColumn("[bold]cases"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=con, transient=False) as bar:
        task = bar.add_task("cases", total=None)
        summary = run_study(grid, out, scheduler=scheduler, workers=workers, plots=plots,
                            progress=lambda done, total: bar.update(task, completed=done, total=total))
    table = Table(title="Robustness study: the issue's targets, worst case measured")
    for col in ("plant", "model", "target", "worst case measured", "cases meeting it"):
        table.add_column(col)
    for t in summary["table"]:
        table.add_row(t["plant"], t["model"], t["target"], t["measured"], t["met"])
    con.print(table)
    if summary["errors"]:
        con.print(f"{summary['errors']} case rows ended in an error (see {out / 'cases.csv'})")
    con.print(f"wrote {out / 'table.md'}, {out / 'cases.csv'}" + (" and plots" if plots else ""))
