"""``falconlfd experiment paper``: the paper's experiment in one command."""

from __future__ import annotations

import pathlib
from typing import Annotated

import typer

from ..errors import InputError
from . import app
from ._common import Force, bounded, check_output_dir

experiment_app = typer.Typer(help="Reproduce the paper's experiments in the simulator.", no_args_is_help=True)
app.add_typer(experiment_app, name="experiment")


@experiment_app.command("paper")
def paper(
    out: Annotated[pathlib.Path, typer.Option("--out", "-o", help="Output directory.")]
    = pathlib.Path("out/paper"),
    toy_grams: Annotated[float, typer.Option(help="Toy mass (g) [0 to 400 g, and within the payload range].",
                                             callback=bounded(0.0, 400.0, "g"))] = 40.0,
    toy_added: Annotated[float, typer.Option(help="When the toy is added (s of replay, within the run).",
                                             callback=bounded(0.0, 60.0, "s"))] = 1.5,
    toy_removed: Annotated[float, typer.Option(help="When the toy is removed (s, after it is added, within "
                                               "the run); negative: never.",
                                               callback=bounded(None, 60.0, "s"))] = 5.0,
    controllers: Annotated[str, typer.Option(help="Comma-separated, each once: adaptive, computed_torque, "
                                             "pd.")]
    = "adaptive,computed_torque,pd",
    lambda_: Annotated[float | None, typer.Option("--lambda", help="Lambda of the sliding variable (1/s) "
                                                  "(above 0, at most 1000 1/s).",
                                                  callback=bounded(0.0, 1000.0, "1/s", lo_open=True))]
    = None,
    law: Annotated[str, typer.Option(help="Update law: consistent, or paper (eq. 15).")]
    = "consistent",
    quantize: Annotated[bool, typer.Option(
        help="The controllers read encoder ticks (quantised, as on the Falcon); --no-quantize: they read "
             "the exact joint angles (an ideal position sensor).")] = True,
    friction: Annotated[str, typer.Option(help="Plant friction: stick, smooth or none.")] = "stick",
    integer_torque: Annotated[bool, typer.Option(help="Round and clamp torques like the firmware.")] = True,
    noise_ticks: Annotated[float, typer.Option(help="Encoder noise (ticks, std) [0 to 100 ticks].",
                                               callback=bounded(0.0, 100.0, "ticks"))] = 0.0,
    latency: Annotated[int, typer.Option(help="Sensor latency (control periods) [0 to 100].", min=0,
                                         max=100)] = 0,
    mismatch: Annotated[float, typer.Option(help="Plant parameter mismatch (fraction, e.g. 0.1) [0 to 0.9].",
                                            callback=bounded(0.0, 0.9))] = 0.0,
    seed: Annotated[int, typer.Option(help="Seed: the same seed gives the same metrics.json "
                                      f"[0 to {2**32 - 1}].", min=0, max=2**32 - 1)] = 0,
    plots: Annotated[bool, typer.Option(help="Draw the four figures.")] = True,
    max_toy_grams: Annotated[float | None, typer.Option(
        help="Heaviest toy of the estimate's range (g); default: what the torque limit holds on the "
             "trajectory with a margin (docs/control.md) (above 0, at most 1000 g).",
        callback=bounded(0.0, 1000.0, "g", lo_open=True))] = None,
    profile: Annotated[pathlib.Path | None, typer.Option(
        help="Device profile whose identified model the controllers use (default: the installed "
             "profile of 'sim' when there is one, else Table 1).")] = None,
    force: Force = False,
) -> None:
    """Demonstrate, fit, and replay with each controller while a toy is added and removed."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from ..experiment import Scenario, controllers_from_text, output_names, run_experiment, summary_rows
    from ..sim import SimConfig

    names = controllers_from_text(controllers)
    files = output_names(names, plots)
    check_output_dir("--out", out, force=force, files=files)
    # Files an earlier run with other --controllers or with figures left: beside this run's
    # metrics.json they would look current. Refused without --force, removed with it.
    stale = [f for f in output_names(controllers_from_text("adaptive,computed_torque,pd"), True)
             if f not in files and out.is_dir() and (out / f).exists()]
    if stale and not force:
        raise InputError(f"--out {out} holds {', '.join(stale)} from an earlier run, which this run would "
                         "not replace; pass --force to remove them, or choose another --out")
    if law not in ("consistent", "paper"):
        raise typer.BadParameter(f"expected 'consistent' or 'paper', got {law!r}", param_hint="--law")
    if friction not in ("stick", "smooth", "none"):
        raise typer.BadParameter(f"expected stick, smooth or none, got {friction!r}", param_hint="--friction")
    sim = SimConfig(quantize=quantize, friction=friction, noise_ticks=noise_ticks,
                    latency=latency, mismatch=mismatch, integer_torque=integer_torque)
    from ..profile import find_profile, load_profile

    extra = {} if lambda_ is None else {"Lambda": lambda_}
    prof = load_profile(profile) if profile is not None else find_profile("sim")
    scenario = Scenario(toy_grams=toy_grams, toy_added=toy_added,
                        toy_removed=None if toy_removed < 0 else toy_removed, controllers=names, law=law,
                        sim=sim, seed=seed, max_toy_grams=max_toy_grams,
                        params=prof.params if prof is not None else None, **extra)
    con = Console()
    for f in stale:
        (out / f).unlink(missing_ok=True)
    if stale:
        con.print(f"removed {', '.join(stale)} of an earlier run from {out}/ (--force)")
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=con, transient=True) as bar:
        task = bar.add_task("demonstration, fit and replays", total=1.0)
        result = run_experiment(scenario, out, figures=plots,
                                progress=lambda stage, f: bar.update(task, completed=f))
    table = Table(title=f"Paper experiment: {scenario.payload().describe()} (seed {seed})")
    table.add_column("controller", no_wrap=True)
    for col in ("RMS pos. err (mm)", "max pos. err (mm)", "RMS vel. err (mm/s)", "mass settle (s)",
                "mass err end of phase (%)"):
        table.add_column(col)
    for row in summary_rows(result):
        table.add_row(*row)
    con.print(table)
    for name, run in result.runs.items():
        m = run.metrics
        if "payload_estimate_g_end_of_phase" in m:
            est = ", ".join(f"{g:+.1f}" for g in m["payload_estimate_g_end_of_phase"])
            con.print(f"{name}: estimated toy at the end of each phase {est} g (range up to "
                      f"{m.get('max_toy_grams', float('nan')):.0f} g; at a bound "
                      f"{m['payload_at_bound_s']:.3f} s)")
        bound = run.metrics.get("gamma_hat_at_bound")
        if bound and bound.get("message"):
            con.print(f"note: {name}: {bound['message']}")
    t = result.timings
    n_ctl = f"{len(names)} controller" + ("s" if len(names) != 1 else "")
    con.print(f"simulated {t['simulated_time_per_controller']:.2f} s x {n_ctl} in "
              f"{t['simulations']:.2f} s wall; whole run {t['total']:.2f} s")
    con.print(f"wrote {len(result.files)} files to {out}/ (metrics.json, {'figures, ' if plots else ''}HDF5 "
              "data)")
