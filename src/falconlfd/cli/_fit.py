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
from ._common import Force, bounded, caps, check_outputs

#: Caps of the fit's options (a value beyond them is refused before any work).
RATE_CAP = (10.0, 10000.0)
MAX_GAP_CAP = 1.0
MARGIN_CAP = 10.0
IDLE_CAP = 0.05

_SMOOTHING_HELP = ("smooth (default: cut-off below the 8-12 Hz tremor, adapted to the movement's speed), "
                   "faithful or auto (discrepancy principle at the encoder noise level: keeps the tremor), "
                   "gcv, p=<MATLAB csaps p>, lambda=<scipy lambda>, noise=<metres>")


def _fmt_point(p) -> str:
    return "(" + ", ".join(f"{v * 1e3:.2f}" for v in p) + ") mm"


@app.command()
def fit(
    demo: Annotated[pathlib.Path, typer.Argument(help="Demonstration file (HDF5).")],
    output: Annotated[pathlib.Path | None, typer.Option("-o", "--output",
                      help="Trajectory file to write (default: DEMO with suffix .traj.h5).")] = None,
    smoothing: Annotated[str, typer.Option(help=_SMOOTHING_HELP)] = "smooth",
    rate: Annotated[float, typer.Option(help=f"Output rate in Hz (the control rate) {caps(*RATE_CAP, 'Hz')}.",
                                        callback=bounded(*RATE_CAP, "Hz"))] = 1000.0,
    rest_to_rest: Annotated[bool, typer.Option(
        help="Start and end at rest (zero velocity and acceleration), as a replay does.")] = True,
    trim: Annotated[bool, typer.Option(help="Drop the idle stretches before and after the motion.")] = True,
    idle_threshold: Annotated[float, typer.Option(
        help=f"Distance from the rest position (m) that counts as motion "
             f"{caps(0, IDLE_CAP, 'm', lo_open=True)}.", callback=bounded(0.0, IDLE_CAP, "m", lo_open=True))]
    = 5e-4,
    max_gap: Annotated[float, typer.Option(
        help=f"Longest gap between samples (s) to bridge {caps(0, MAX_GAP_CAP, 's', lo_open=True)}.",
        callback=bounded(0.0, MAX_GAP_CAP, "s", lo_open=True))] = 0.05,
    margin: Annotated[float, typer.Option(help=f"Rest (s) kept before and after the motion "
                                          f"{caps(0, MARGIN_CAP, 's')}.",
                                          callback=bounded(0.0, MARGIN_CAP, "s"))] = 0.2,
    csv: Annotated[pathlib.Path | None, typer.Option(help="Also export the trajectory as CSV.")] = None,
    force: Force = False,
) -> None:
    """Fit a smoothing-spline trajectory to a demonstration and store it (with its source)."""
    from ..demonstration import MOVING_SPEED
    from ..errors import InputError
    from ..fitting import fit_trajectory, parse_smoothing
    from ..storage import export_csv, load_demonstration, save_trajectory

    try:
        spec = parse_smoothing(smoothing)  # fail on a bad string before reading anything
    except InputError as exc:
        raise InputError(f"--smoothing {smoothing!r}: {exc}") from None
    out = output if output is not None else demo.with_name(demo.stem + ".traj.h5")
    check_outputs([("-o", out), ("--csv", csv)],
                  [("DEMO", demo)], force=force)
    d = load_demonstration(demo)
    t0 = time.perf_counter()
    try:
        traj = fit_trajectory(d, smoothing=spec, rate=rate, rest_to_rest=rest_to_rest, trim=trim,
                              idle_threshold=idle_threshold, max_gap=max_gap, margin=margin)
    except InputError as exc:  # the fit speaks of its Python arguments; say the options as typed
        msg = str(exc)
        for arg, opt in (("max_gap", "--max-gap"), ("idle_threshold", "--idle-threshold"),
                         ("margin", "--margin")):
            msg = msg.replace(arg, opt)
        raise type(exc)(msg) if type(exc).__init__ is InputError.__init__ else InputError(msg) from None
    elapsed = time.perf_counter() - t0
    save_trajectory(traj, out, source=d)
    typer.echo(f"fitted {d.n_samples} samples in {elapsed * 1e3:.1f} ms -> {out} "
               f"({traj.duration:.3f} s at {traj.rate:.6g} Hz, {traj.meta['smoothing']['criterion']})")
    v0, v1 = d.end_speeds()
    for label, v, edge in (("starts", v0, 0), ("ends", v1, 1)):
        if v > MOVING_SPEED:
            typer.echo(f"warning: the recording {label} while the grip still moves ({v * 1e3:.0f} mm/s)"
                       + _forced_stop(traj, edge), err=True)
    if csv is not None:
        export_csv(traj, csv)
        typer.echo(f"CSV: {csv}")


def _forced_stop(traj, edge: int) -> str:
    """What rest to rest did at a moving end: over how long it forced the stop, with what peak
    acceleration."""
    import numpy as np

    rr = traj.meta.get("rest_to_rest") or {}
    if not rr.get("enabled"):
        return ("; the trajectory does not start or end at rest (--no-rest-to-rest): a replay will stop "
                "it abruptly")
    w = float(rr.get("window_start_s" if edge == 0 else "window_end_s", 0.0))
    sel = traj.t <= traj.t[0] + w if edge == 0 else traj.t >= traj.t[-1] - w
    acc = float(np.linalg.norm(traj.xdd[sel], axis=1).max()) if sel.any() else float("nan")
    what = "start from rest" if edge == 0 else "stop"
    return (f"; rest to rest forced the {what} within {w * 1e3:.0f} ms, with a peak acceleration of "
            f"{acc:.2f} m/s^2 (record a little rest at each end)")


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


def _check_plot(plot: pathlib.Path | None, file: pathlib.Path, force: bool) -> None:
    from ..errors import InputError
    from ..figures import PLOT_FORMATS

    if plot is None:
        return
    suffix = plot.suffix.lstrip(".").lower()
    if suffix not in PLOT_FORMATS:
        raise InputError(f"--plot {plot}: unknown image format {plot.suffix or '(no suffix)'!r}; use "
                         + ", ".join(f".{f}" for f in PLOT_FORMATS))
    check_outputs([("--plot", plot)], [("FILE", file)], force=force)
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise InputError("--plot needs matplotlib: pip install 'falconlfd[plot]'") from None


def _is_session_log(path: pathlib.Path) -> bool:
    """Whether ``path`` is a play session's log (or a directory holding session.h5)."""
    if path.is_dir():
        return (path / "session.h5").is_file()
    try:
        with open(path, "rb") as fh:
            if fh.read(8) != b"\x89HDF\r\n\x1a\n":
                return False
        import h5py

        with h5py.File(path, "r", swmr=True, libver="latest") as f:
            return f.attrs.get("format") == "falconlfd.session"
    except OSError:
        return False


@app.command()
def show(
    file: Annotated[pathlib.Path, typer.Argument(
        help="Trajectory, demonstration, run log or play session log (HDF5).")],
    plot: Annotated[pathlib.Path | None, typer.Option(
        help="Draw the file into this image (.png, .pdf or .svg): position, velocity, acceleration and "
             "the 3-D path; for a run log tracking, payload estimate, torques and safety events.")] = None,
    force: Force = False,
) -> None:
    """Summarise a trajectory, demonstration or run log file; optionally plot it."""
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    from ..loop.runlog import is_run_log
    from ..storage import file_kind, load_demonstration, load_trajectory

    _check_plot(plot, file, force)
    con = Console()
    if file.is_file() and is_run_log(file):
        _show_run_log(con, file, plot)
        return
    if _is_session_log(file):
        if plot is not None:
            from ..errors import InputError

            raise InputError(f"--plot: {file} is a play session log, which `show` summarises but does not "
                             "plot (--plot draws a trajectory, a demonstration or a run log)")
        from ._play import show_session

        show_session(file)
        return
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
        from ..demonstration import MOVING_SPEED

        gaps = demo.gaps()
        t.add_row("duration", f"{demo.duration:.3f} s ({demo.n_samples} samples, "
                              f"median rate {1.0 / demo.period:.6g} Hz)")
        t.add_row("start", _fmt_point(demo.x[0]))
        t.add_row("end", _fmt_point(demo.x[-1]))
        t.add_row("gaps", f"{gaps.size} (longest {np.diff(demo.t).max() * 1e3:.2f} ms)")
        v0, v1 = demo.end_speeds()
        moving = [w for w, v in (("starts", v0), ("ends", v1)) if v > MOVING_SPEED]
        t.add_row("end speeds", f"{v0 * 1e3:.3g} / {v1 * 1e3:.3g} mm/s"
                  + (f" (the recording {' and '.join(moving)} in motion)" if moving else ""))
        for key in ("device", "date", "notes"):
            t.add_row(key, str(demo.meta.get(key, "")))
    con.print(t)
    if traj is not None:
        con.print(_smoothing_table(traj.meta))
    if plot is not None:
        _plot(plot, traj, demo, str(file))
        typer.echo(f"plot: {plot}")


def _show_run_log(con, file: pathlib.Path, plot: pathlib.Path | None) -> None:
    from rich.table import Table

    from ..loop import RunLog
    from ..loop.summary import run_log_summary

    log = RunLog.load(file)
    t = Table(title=f"{file} (run log)", show_header=False)
    t.add_column("item")
    t.add_column("value")
    for item, value in run_log_summary(log):
        t.add_row(item, value)
    con.print(t)
    if plot is not None:
        from ..figures import run_log_figure
        from ..loop.summary import meta_number

        run_log_figure(log, plot, title=str(file), torque_limit=meta_number(log.meta.get("torque_limit")))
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
    # millimetres throughout, labelled as the project's other figures label them
    rows = [("position (mm)", 1e3, "x"), ("velocity (mm/s)", 1e3, "xd"),
            ("acceleration (mm/s^2)", 1e3, "xdd")]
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
                ax.set_xlabel("time (s)")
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
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.set_title("3-D path")
    fig.suptitle(title)
    del np
    from .._io import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=110)


@app.command()
def export(
    file: Annotated[pathlib.Path, typer.Argument(help="Trajectory, demonstration or run log file (HDF5).")],
    output: Annotated[pathlib.Path, typer.Option("-o", "--output", help="CSV file to write.")],
    force: Force = False,
) -> None:
    """Export a trajectory, demonstration or run log as CSV (for spreadsheets)."""
    from ..loop.runlog import RunLog, is_run_log
    from ..storage import export_csv, file_kind, load_demonstration, load_trajectory

    check_outputs([("-o", output)], [("FILE", file)], force=force)
    if file.is_file() and is_run_log(file):
        obj = RunLog.load(file)
    elif _is_session_log(file):
        from ..errors import InputError

        raise InputError(f"{file} is a play session log: `export` writes trajectories, demonstrations and "
                         "run logs as CSV; `falconlfd show` summarises a session")
    else:
        obj = load_trajectory(file) if file_kind(file) == "trajectory" else load_demonstration(file)
    export_csv(obj, output)
    typer.echo(f"wrote {output}")


@app.command()
def recover(
    journal: Annotated[pathlib.Path, typer.Argument(help="Journal of an interrupted recording.")],
    output: Annotated[pathlib.Path | None, typer.Option(
        "-o", "--output", help="Demonstration file (default: the recording's own target).")] = None,
    keep_journal: Annotated[bool, typer.Option(help="Keep the journal after writing.")] = False,
    force: Force = False,
) -> None:
    """Turn the journal of an interrupted recording into a demonstration file.

    The journal is deleted only once the demonstration is written and reads back complete;
    a journal that a running recording still holds is refused."""
    from ..errors import InputError
    from ..storage import load_demonstration, recover_recording, save_demonstration

    name = journal.name[:-len(".journal")] if journal.name.endswith(".journal") else journal.name + ".h5"
    out = output if output is not None else journal.with_name(name)
    check_outputs([("-o", out)], [("JOURNAL", journal)], force=force)
    d = recover_recording(journal)
    save_demonstration(d, out)
    back = load_demonstration(out)
    if back.n_samples != d.n_samples:  # never delete the journal unless the file is complete
        raise InputError(f"{out} reads back {back.n_samples} samples, not {d.n_samples}; the journal "
                         f"{journal} is kept")
    if not keep_journal:
        journal.unlink()
    kept = f"; the journal {journal} is kept" if keep_journal else ""
    typer.echo(f"recovered {d.n_samples} samples ({d.duration:.3f} s) -> {out}{kept}")
