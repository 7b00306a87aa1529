"""``falconlfd study robustness``: the robustness study on a dask cluster (:mod:`falconlfd.study`)."""

from __future__ import annotations

import math
import pathlib
from typing import Annotated

import typer

from . import app
from ._common import Force, bounded, caps, check_output_dir, signal_name

#: At most this many cases in one study (each is a replay of a few seconds); more is a typo.
MAX_CASES = 20000
#: At most this many workers of the local cluster (each is a Python process of ~200 MB).
MAX_WORKERS = 32
#: The study's figures: a run with --no-plots removes them, so no figure of an earlier grid
#: sits beside the new table.
PLOTS = ("robustness_noise.png", "robustness_toys.png")

study_app = typer.Typer(help="Studies over many simulated cases, run on dask.distributed.",
                        no_args_is_help=True)
app.add_typer(study_app, name="study")


def _floats(text: str, option: str, lo: float, hi: float, unit: str = "") -> tuple[float, ...]:
    """Comma-separated numbers, each finite and in [lo, hi] (in the option's unit), none twice."""
    u = f" {unit}" if unit else ""
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise typer.BadParameter(f"expected comma-separated numbers, got {text!r}",
                                 param_hint=option) from None
    if not vals:
        raise typer.BadParameter("expected at least one number", param_hint=option)
    for v in vals:
        if not (math.isfinite(v) and lo <= v <= hi):
            raise typer.BadParameter(f"{v:g}{u} is outside {lo:g} to {hi:g}{u}", param_hint=option)
    if len(set(vals)) != len(vals):
        twice = sorted({v for v in vals if vals.count(v) > 1})
        raise typer.BadParameter(f"names {', '.join(f'{v:g}' for v in twice)} more than once",
                                 param_hint=option)
    return vals


def _plants(text: str) -> tuple[str, ...]:
    from ..study import PLANTS

    vals = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [p for p in vals if p not in PLANTS]
    if not vals or bad:
        raise typer.BadParameter(f"expected {' or '.join(PLANTS)} (comma-separated), got {text!r}",
                                 param_hint="--plants")
    if len(set(vals)) != len(vals):
        raise typer.BadParameter(f"names {', '.join(sorted({p for p in vals if vals.count(p) > 1}))} more "
                                 "than once", param_hint="--plants")
    return vals


@study_app.command("robustness")
def robustness(
    out: Annotated[pathlib.Path, typer.Option("--out", "-o", help="Study directory (resumed if it exists).")],
    toys: Annotated[str, typer.Option(help=f"Toys (g), comma-separated, each {caps(0, 400, 'g')}.")]
    = "0,40,80,150",
    mismatch: Annotated[str, typer.Option(
        help=f"Plant parameter factors, comma-separated, each {caps(0.5, 1.5)}.")] = "0.8,1.0,1.2",
    noise: Annotated[str, typer.Option(
        help=f"Encoder noise (ticks RMS), comma-separated, each {caps(0, 5, 'ticks')}.")] = "0,0.5,1",
    seeds: Annotated[int, typer.Option(help="Seeds 0..N-1 [1 to 100].", min=1, max=100)] = 2,
    plants: Annotated[str, typer.Option(help="Plants: sim, mujoco (comma-separated).")] = "sim,mujoco",
    identification: Annotated[str, typer.Option(
        help="both, with or without: the controllers' model identified on each plant, or Table 1.")] = "both",
    identify_duration: Annotated[float, typer.Option(
        help=f"Seconds of identification excitation {caps(5, 60, 's')}.",
        callback=bounded(5.0, 60.0, "s"))] = 20.0,
    scheduler: Annotated[str | None, typer.Option(
        help="Address of a running dask scheduler (tcp://host:port); default: a local cluster on this "
             "machine's cores.")] = None,
    workers: Annotated[int | None, typer.Option(
        help=f"Workers of the local cluster (default: the cores) [1 to {MAX_WORKERS}].",
        min=1, max=MAX_WORKERS)] = None,
    plots: Annotated[bool, typer.Option(help="Draw the plots.")] = True,
    force: Force = False,
) -> None:
    """Sweep toys, mismatch, noise, seeds and plants, with and without identification; write
    cases.csv, table.md and plots. Finished cases are kept: run again to resume. At most
    20000 cases."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from ..errors import InputError
    from ..study import StudyGrid, run_study

    ident = {"both": (False, True), "with": (True,), "without": (False,)}.get(identification)
    if ident is None:
        raise typer.BadParameter(f"expected both, with or without, got {identification!r}",
                                 param_hint="--identification")
    toy_v = _floats(toys, "--toys", 0, 400, "g")
    mis_v = _floats(mismatch, "--mismatch", 0.5, 1.5)
    noise_v = _floats(noise, "--noise", 0, 5, "ticks")
    plant_v = _plants(plants)
    n_cases = len(toy_v) * len(mis_v) * len(noise_v) * seeds * len(plant_v) * len(ident)
    if n_cases > MAX_CASES:
        raise InputError(f"the grid has {n_cases} cases (--toys x --mismatch x --noise x --seeds x --plants "
                         f"x --identification), above the cap of {MAX_CASES}: give fewer values")
    check_output_dir("--out", out)
    if out.is_dir() and (out / "grid.json").exists():
        import json

        try:
            old = json.loads((out / "grid.json").read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"--out {out}: {out / 'grid.json'} is not a study's grid ({exc}); choose "
                             "another --out") from None
        if not isinstance(old, dict):
            raise InputError(f"--out {out}: {out / 'grid.json'} is not a study's grid; choose another --out")
    grid = StudyGrid(toys=toy_v, mismatch=mis_v, noise=noise_v, seeds=tuple(range(seeds)), plants=plant_v,
                     identified=ident, identify_duration=identify_duration)
    if out.is_dir() and (out / "grid.json").exists():
        import json
        from dataclasses import asdict

        new = json.loads(json.dumps(asdict(grid)))
        differ = [k for k in new if old.get(k) != new[k]]
        if differ and not force:  # its table.md and cases.csv are another grid's results
            was = "; ".join(f"{k} {old.get(k)}" for k in differ)
            raise InputError(f"--out {out} holds a study of another grid ({was}); its table.md and cases.csv "
                             "would be replaced: pass --force to replace them (finished cases are reused), "
                             "or choose another --out")
        typer.echo(f"resuming the study in {out} (earlier grid: {len(old.get('toys', []))} toys, "
                   f"{len(old.get('noise', []))} noise levels)", err=True)
    con = Console()
    state = {"done": 0, "total": n_cases}

    def progress(done: int, total: int) -> None:
        state.update(done=done, total=total)
        bar.update(task, completed=done, total=total)

    try:
        with Progress(TextColumn("[bold]cases"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      console=con, transient=False) as bar:
            task = bar.add_task("cases", total=None)
            summary = run_study(grid, out, scheduler=scheduler, workers=workers, plots=plots,
                                progress=progress)
    except KeyboardInterrupt as exc:
        typer.echo(f"interrupted ({signal_name(exc)}): the {state['done']} of {state['total']} cases done so "
                   f"far are kept in {out / 'cases'}; run the same command again to resume", err=True)
        raise
    if not plots:
        for name in PLOTS:  # a figure of an earlier run must not look like this run's
            (out / name).unlink(missing_ok=True)
    table = Table(title="Robustness study: the issue's targets, worst case measured")
    for col in ("plant", "model", "target", "worst case measured", "cases meeting it"):
        table.add_column(col)
    for t in summary["table"]:
        table.add_row(t["plant"], t["model"], t["target"], t["measured"], t["met"])
    con.print(table)
    if summary["errors"]:
        con.print(f"{summary['errors']} case rows ended in an error (see {out / 'cases.csv'})")
    con.print(f"wrote {out / 'table.md'}, {out / 'cases.csv'}" + (" and plots" if plots else ""))
