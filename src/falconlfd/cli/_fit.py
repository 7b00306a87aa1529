"""``falconlfd fit``, ``show``, ``export`` and ``recover``: demonstrations to trajectories.

Heavy imports (numpy, h5py, the fit, matplotlib) happen inside the commands, so the CLI
starts quickly. Errors are :class:`~falconlfd.errors.FalconError` subclasses; the entry
point prints them as one line and exits with code 2.
"""

from __future__ import annotations

import pathlib
import time
from typing import Annotated

import typer

from . import app

_SMOOTHING_HELP = ("auto (discrepancy principle at the encoder noise level), gcv, "
                   "p=<MATLAB csaps p>, lambda=<scipy lambda>, noise=<metres>")


def _fmt_point(p) -> str:
    return "(" + ", ".join(f"{v * 1e3:.2f}" for v in p) + ") mm"


@app.command()
def fit(
    demo: Annotated[pathlib.Path, typer.Argument(help="Demonstration file (HDF5).")],
    output: Annotated[pathlib.Path | None, typer.Option("-o", "--output",
                      help="Trajectory file to write (default: DEMO with suffix .traj.h5).")] = None,
    smoothing: Annotated[str, typer.Option(help=_SMOOTHING_HELP)] = "auto",
    rate: Annotated[float, typer.Option(help="Output rate in Hz (the control rate).")] = 1000.0,
    rest_to_rest: Annotated[bool, typer.Option(
        help="Start and end at rest (zero velocity and acceleration), as a replay does.")] = True,
    trim: Annotated[bool, typer.Option(help="Drop the idle stretches before and after the motion.")] = True,
    idle_threshold: Annotated[float, typer.Option(
        help="Distance from the rest position (m) that counts as motion.")] = 5e-4,
    max_gap: Annotated[float, typer.Option(help="Longest gap between samples (s) to bridge.")] = 0.05,
    margin: Annotated[float, typer.Option(help="Rest (s) kept before and after the motion.")] = 0.2,
    csv: Annotated[pathlib.Path | None, typer.Option(help="Also export the trajectory as CSV.")] = None,
) -> None:
    """Fit a smoothing-spline trajectory to a demonstration and store it (with its source)."""
    from ..fitting import fit_trajectory, parse_smoothing
    from ..storage import export_csv, load_demonstration, save_trajectory

    spec = parse_smoothing(smoothing)  # fail on a bad string before reading anything
    d = load_demonstration(demo)
    t0 = time.perf_counter()
    traj = fit_trajectory(d, smoothing=spec, rate=rate, rest_to_rest=rest_to_rest, trim=trim,
                          idle_threshold=idle_threshold, max_gap=max_gap, margin=margin)
    elapsed = time.perf_counter() - t0
    out = output if output is not None else demo.with_name(demo.stem + ".traj.h5")
    if out.resolve() == demo.resolve():
        raise typer.BadParameter("the output would overwrite the demonstration", param_hint="-o")
    save_trajectory(traj, out, source=d)
    typer.echo(f"fitted {d.n_samples} samples in {elapsed * 1e3:.1f} ms -> {out} "
               f"({traj.duration:.3f} s at {traj.rate:.6g} Hz, {traj.meta['smoothing']['criterion']})")
    if csv is not None:
        export_csv(traj, csv)
        typer.echo(f"CSV: {csv}")


def _smoothing_table(meta: dict):
    from rich.table import Table

    sm = meta.get("smoothing") or {}
    t = Table(title=f"Smoothing: {sm.get('requested', '?')} -> {sm.get('criterion', '?')}")
    for col in ("axis", "lambda [s^3]", "1 - p (csaps)", "cut-off [Hz]", "dof", "noise [um]"):
        t.add_column(col)
    for a in sm.get("axes", []):
        noise = a.get("noise_std")
        t.add_row(str(a.get("axis")), f"{a.get('lambda', float('nan')):.4g}",
                  f"{a.get('one_minus_p', float('nan')):.4g}", f"{a.get('cutoff_hz', float('nan')):.3g}",
                  f"{a.get('dof', float('nan')):.1f}", "-" if noise is None else f"{noise * 1e6:.1f}")
    return t


@app.command()
def show(
    file: Annotated[pathlib.Path, typer.Argument(help="Trajectory or demonstration file (HDF5).")],
    plot: Annotated[pathlib.Path | None, typer.Option(
        help="Draw position, velocity, acceleration per axis and the 3-D path into this PNG.")] = None,
) -> None:
    """Summarise a trajectory (or demonstration) file; optionally plot it."""
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    from ..storage import file_kind, load_demonstration, load_trajectory

    con = Console()
    kind = file_kind(file)
    traj = load_trajectory(file) if kind == "trajectory" else None
    demo = None
    if kind == "demonstration":
        demo = load_demonstration(file)
    else:
        from ..storage import TrajectoryFileError

        try:
            demo = load_demonstration(file)
        except TrajectoryFileError:
            demo = None  # a trajectory saved without its source
    t = Table(title=f"{file} ({kind})", show_header=False)
    t.add_column("item")
    t.add_column("value")
    if traj is not None:
        speed = np.linalg.norm(traj.xd, axis=1)
        acc = np.linalg.norm(traj.xdd, axis=1)
        m = traj.meta
        t.add_row("duration", f"{traj.duration:.3f} s ({traj.n_samples} samples at {traj.rate:.6g} Hz)")
        t.add_row("start", _fmt_point(traj.start))
        t.add_row("end", _fmt_point(traj.end))
        t.add_row("path length", f"{np.sum(np.linalg.norm(np.diff(traj.x, axis=0), axis=1)) * 1e3:.1f} mm")
        t.add_row("peak speed", f"{speed.max() * 1e3:.1f} mm/s at t = {traj.t[int(np.argmax(speed))]:.3f} s")
        t.add_row("peak acceleration", f"{acc.max():.3f} m/s^2")
        t.add_row("end speeds", f"{speed[0] * 1e3:.3g} / {speed[-1] * 1e3:.3g} mm/s")
        rr = m.get("rest_to_rest", {})
        t.add_row("rest to rest", "yes" if rr.get("enabled") else "no")
        src = (m.get("source") or {}).get("meta") or {}
        t.add_row("source", f"{src.get('device', '?')}, {src.get('date', '?')}, "
                            f"{(m.get('source') or {}).get('n_samples', '?')} samples")
    if demo is not None and traj is None:
        gaps = demo.gaps()
        t.add_row("duration", f"{demo.duration:.3f} s ({demo.n_samples} samples, "
                              f"median rate {1.0 / demo.period:.6g} Hz)")
        t.add_row("start", _fmt_point(demo.x[0]))
        t.add_row("end", _fmt_point(demo.x[-1]))
        t.add_row("gaps", f"{gaps.size} (longest {np.diff(demo.t).max() * 1e3:.2f} ms)")
        for key in ("device", "date", "notes"):
            t.add_row(key, str(demo.meta.get(key, "")))
    con.print(t)
    if traj is not None:
        con.print(_smoothing_table(traj.meta))
    if plot is not None:
        _plot(plot, traj, demo, str(file))
        typer.echo(f"plot: {plot}")


def _plot(path: pathlib.Path, traj, demo, title: str) -> None:
    """Position, velocity, acceleration per axis (3 x 3 panels) and the 3-D path."""
    import numpy as np

    from ..errors import InputError

    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise InputError("--plot needs matplotlib: pip install 'falconlfd[plot]'") from None
    fig = Figure(figsize=(14, 9), layout="constrained")
    gs = fig.add_gridspec(3, 4)
    axes_names = "xyz"
    offset = float(traj.meta.get("t_offset", 0.0)) if traj is not None else 0.0
    rows = [("position [mm]", 1e3, "x"), ("velocity [mm/s]", 1e3, "xd"), ("acceleration [m/s^2]", 1.0, "xdd")]
    for r, (label, scale, attr) in enumerate(rows):
        for c in range(3):
            ax = fig.add_subplot(gs[r, c])
            if demo is not None and attr == "x":
                ax.plot(demo.t - offset, demo.x[:, c] * scale, ".", ms=1.5, color="0.6", label="samples")
            if traj is not None:
                ax.plot(traj.t, getattr(traj, attr)[:, c] * scale, lw=1.2, label="fit")
            if r == 0:
                ax.set_title(axes_names[c])
            if c == 0:
                ax.set_ylabel(label)
            if r == 2:
                ax.set_xlabel("t [s]")
            ax.grid(alpha=0.3)
            if r == 0 and c == 0 and demo is not None and traj is not None:
                ax.legend(loc="best", fontsize="small")
    ax3 = fig.add_subplot(gs[:, 3], projection="3d")
    if demo is not None:
        ax3.plot(*(demo.x.T * 1e3), ".", ms=1, color="0.6")
    if traj is not None:
        ax3.plot(*(traj.x.T * 1e3), lw=1.5)
        ax3.scatter(*(traj.start * 1e3), color="g", label="start")
        ax3.scatter(*(traj.end * 1e3), color="r", label="end")
        ax3.legend(loc="upper left", fontsize="small")
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]")
    ax3.set_title("3-D path")
    fig.suptitle(title)
    del np
    from .._io import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=110)


@app.command()
def export(
    file: Annotated[pathlib.Path, typer.Argument(help="Trajectory or demonstration file (HDF5).")],
    output: Annotated[pathlib.Path, typer.Option("-o", "--output", help="CSV file to write.")],
) -> None:
    """Export a trajectory or demonstration as CSV (for spreadsheets)."""
    from ..storage import export_csv, file_kind, load_demonstration, load_trajectory

    obj = load_trajectory(file) if file_kind(file) == "trajectory" else load_demonstration(file)
    export_csv(obj, output)
    typer.echo(f"wrote {output}")


@app.command()
def recover(
    journal: Annotated[pathlib.Path, typer.Argument(help="Journal of an interrupted recording.")],
    output: Annotated[pathlib.Path | None, typer.Option(
        "-o", "--output", help="Demonstration file (default: the recording's own target).")] = None,
    keep_journal: Annotated[bool, typer.Option(help="Keep the journal after writing.")] = False,
) -> None:
    """Turn the journal of an interrupted recording into a demonstration file."""
    from ..storage import recover_recording, save_demonstration

    d = recover_recording(journal)
    name = journal.name[:-len(".journal")] if journal.name.endswith(".journal") else journal.name + ".h5"
    out = output if output is not None else journal.with_name(name)
    save_demonstration(d, out)
    if not keep_journal:
        journal.unlink()
    typer.echo(f"recovered {d.n_samples} samples ({d.duration:.3f} s) -> {out}")
