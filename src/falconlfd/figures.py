"""The paper's four figures (Fig. 3-6) for one or more replays, drawn with matplotlib.

Imported only when figures are asked for; uses the non-interactive Agg backend and writes
each PNG atomically.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping

import numpy as np

from ._io import atomic_path
from .units import GRAMS_PER_MASS_UNIT

__all__ = ["paper_figures", "run_log_figure", "PLOT_FORMATS", "PAPER_FIGURES"]

#: The files :func:`paper_figures` may write (those of a controller without a sliding
#: variable or payload estimate are left out).
PAPER_FIGURES = ("positions_velocities.png", "paths_3d.png", "s_norm.png", "payload_estimate.png")

#: File suffixes matplotlib writes here (``--plot`` refuses any other before any work).
PLOT_FORMATS = ("png", "pdf", "svg")

_STYLE = {"adaptive": ("tab:blue", ":"), "computed_torque": ("tab:orange", "--"), "pd": ("tab:green", "-.")}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: pathlib.Path) -> pathlib.Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    return path


def _rows(log):
    k0 = int(getattr(log, "start_index", 0))
    return slice(k0, None)


def _mark(ax, events):
    for t, label in events:
        ax.axvline(t, color="0.6", lw=0.8, ls="--")
        ax.text(t, 1.0, f" {label}", transform=ax.get_xaxis_transform(), va="top", fontsize=7, color="0.4")


def _finish_time_plot(plt, fig, ax, events, ylabel: str, title: str, path: pathlib.Path) -> pathlib.Path:
    """Event marks, labels, grid and legend of a plot over time; save it and close the figure."""
    _mark(ax, events)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    saved = _save(fig, path)
    plt.close(fig)
    return saved


def paper_figures(trajectory, logs: Mapping[str, object], out: pathlib.Path, *, m_bar: float | None = None,
                  m_true: float | None = None, events=()) -> list[pathlib.Path]:
    """Write ``positions_velocities.png``, ``paths_3d.png``, ``s_norm.png`` and
    ``payload_estimate.png`` into ``out``; return their paths.

    ``logs`` maps a controller name to its :class:`~falconlfd.loop.RunLog`; reproduced
    curves use the simulator's true state when the log has it, else the estimates. The
    payload figure is in grams of toy (``payload_estimate_g``), with the true toy when the
    logs carry it; ``m_bar`` and ``m_true`` are accepted for compatibility and unused.
    """
    plt = _plt()
    out = pathlib.Path(out)
    files = []
    t_d = np.asarray(trajectory.t)

    def actual(log, what):
        sl = _rows(log)
        truth = getattr(log, f"truth_{what}", None)
        arr = np.asarray(truth if truth is not None else getattr(log, what))
        if not np.all(np.isfinite(arr[sl])):
            arr = np.asarray(getattr(log, what))
        return np.asarray(log.t)[sl], arr[sl]

    # Fig. 3: position and velocity per axis, demonstrated (solid) vs reproduced (dotted)
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for j, axis in enumerate("xyz"):
        axes[0, j].plot(t_d, trajectory.x[:, j] * 1e3, "k-", lw=1.6, label="demonstrated")
        axes[1, j].plot(t_d, trajectory.xd[:, j] * 1e3, "k-", lw=1.6, label="demonstrated")
        for name, log in logs.items():
            c, ls = _STYLE.get(name, (None, ":"))
            t, x = actual(log, "x")
            _, v = actual(log, "v")
            axes[0, j].plot(t, x[:, j] * 1e3, color=c, ls=ls, lw=1.3, label=name)
            axes[1, j].plot(t, v[:, j] * 1e3, color=c, ls=ls, lw=1.0, label=name)
        axes[0, j].set_title(f"{axis}")
        axes[0, j].set_ylabel(f"{axis} (mm)")
        axes[1, j].set_ylabel(f"d{axis}/dt (mm/s)")
        axes[1, j].set_xlabel("time (s)")
        for ax in axes[:, j]:
            _mark(ax, events)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Demonstrated (solid) and reproduced position and velocity")
    files.append(_save(fig, out / "positions_velocities.png"))
    plt.close(fig)

    # Fig. 4: 3-D paths
    fig = plt.figure(figsize=(6.5, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*(trajectory.x.T * 1e3), "k-", lw=2, label="demonstrated")
    for name, log in logs.items():
        c, ls = _STYLE.get(name, (None, ":"))
        _, x = actual(log, "x")
        ax.plot(*(x.T * 1e3), color=c, ls=ls, lw=1.3, label=name)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.legend(fontsize=8)
    ax.set_title("End-effector paths")
    files.append(_save(fig, out / "paths_3d.png"))
    plt.close(fig)

    # Fig. 5: |s| over time (only for controllers that have a sliding variable: not PD)
    with_s = {n: lg for n, lg in logs.items() if np.any(np.isfinite(np.asarray(lg.s)[_rows(lg)]))}
    if with_s:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for name, log in with_s.items():
            sl = _rows(log)
            s = np.asarray(log.s)[sl]
            c, ls = _STYLE.get(name, (None, "-"))
            ax.plot(np.asarray(log.t)[sl], np.linalg.norm(s, axis=1) * 1e3, color=c, lw=1.0, label=name)
        files.append(_finish_time_plot(plt, fig, ax, events, "|s| (mm/s)",
                                       "Error module |s| = |e_dot + Lambda e|", out / "s_norm.png"))

    # Fig. 6: the payload estimate in grams of toy beside the true toy (controllers that have one)
    def grams(log):
        g = getattr(log, "payload_estimate_g", None)
        return None if g is None else np.asarray(g)[_rows(log)]

    with_g = {n: lg for n, lg in logs.items()
              if grams(lg) is not None and np.any(np.isfinite(grams(lg)))
              and np.any(np.isfinite(np.asarray(lg.gamma_hat)[_rows(lg)]))}
    if not with_g:
        return files
    fig, ax = plt.subplots(figsize=(8, 3.5))
    drawn_truth = False
    for name, log in with_g.items():
        sl = _rows(log)
        g = grams(log)
        t = np.asarray(log.t)[sl]
        c, ls = _STYLE.get(name, (None, "-"))
        ax.plot(t, g, color=c, lw=1.3, ls="-" if name == "adaptive" else ls, label=f"{name}: estimated toy")
        flags = getattr(log, "payload_flags", None)
        if flags is not None:
            fl = np.asarray(flags)[sl]
            bound = (fl & 12) != 0
            if bound.any():
                ax.plot(t[bound], g[bound], "rx", ms=3, label=f"{name}: at a bound")
            unc = (fl & 2) != 0
            if unc.any():
                ax.plot(t[unc], g[unc], ".", color="orange", ms=2, label=f"{name}: uncertain (rest)")
        payload = getattr(log, "truth_payload", None)
        if payload is not None and not drawn_truth and np.all(np.isfinite(np.asarray(payload)[sl])):
            ax.plot(t, np.asarray(payload)[sl] * GRAMS_PER_MASS_UNIT, "k-", lw=1.0, alpha=0.7,
                    label="true toy")
            drawn_truth = True
    title = "Payload estimate (grams of toy: estimated mass minus the unloaded mass)"
    files.append(_finish_time_plot(plt, fig, ax, events, "toy (g)", title, out / "payload_estimate.png"))
    return files



def run_log_figure(log, path: pathlib.Path, *, title: str = "", torque_limit: float | None = None
                   ) -> pathlib.Path:
    """One figure of a run log: desired and actual position per axis, the tracking error,
    the payload estimate (when the controller has one), the torques (with the limit) and the
    safety events (the stop, marked on every panel). The format follows the suffix of
    ``path`` (:data:`PLOT_FORMATS`)."""
    plt = _plt()
    path = pathlib.Path(path)
    n = log.n
    t = np.asarray(log.t)[:n]
    has_g = bool(np.any(np.isfinite(np.asarray(log.gamma_hat)[:n])))
    rows = 4 if has_g else 3
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.4 * rows), sharex=True)
    x = np.asarray(log.truth_x if log.has_truth else log.x)[:n]
    for j, axis in enumerate("xyz"):
        axes[0].plot(t, np.asarray(log.x_d)[:n, j] * 1e3, "k-", lw=1.0, label="desired" if j == 0 else None)
        axes[0].plot(t, x[:, j] * 1e3, ls=":", lw=1.2, label=axis)
    axes[0].set_ylabel("position (mm)")
    axes[0].legend(fontsize=7, ncol=4)
    err = np.linalg.norm(x - np.asarray(log.x_d)[:n], axis=1) * 1e3
    axes[1].plot(t, err, lw=1.0)
    axes[1].set_ylabel("|x - x_d| (mm)")
    k = 2
    if has_g:
        grams = getattr(log, "payload_estimate_g", None)
        if grams is not None and np.any(np.isfinite(np.asarray(grams)[:n])):
            axes[k].plot(t, np.asarray(grams)[:n], lw=1.2, label="estimated toy")
            if log.has_truth:
                axes[k].plot(t, np.asarray(log.truth_payload)[:n] * GRAMS_PER_MASS_UNIT, "k-", lw=0.8,
                             label="true toy")
            axes[k].set_ylabel("toy (g)")
            axes[k].legend(fontsize=7)
        else:  # a log written before the grams column
            axes[k].plot(t, np.asarray(log.gamma_hat)[:n], lw=1.2)
            axes[k].set_ylim(-0.05, 1.05)
            axes[k].set_ylabel("gamma_hat")
        k += 1
    tau = np.asarray(log.tau)[:n]
    for j in range(3):
        axes[k].plot(t, tau[:, j], lw=0.8, label=f"motor {j + 1}")
    if torque_limit is not None:
        for sgn in (1, -1):
            axes[k].axhline(sgn * torque_limit, color="r", lw=0.8, ls="--")
    axes[k].set_ylabel("torque (counts)")
    axes[k].set_xlabel("time (s)")
    axes[k].legend(fontsize=7, ncol=3)
    reason = str(log.meta.get("stop_reason", ""))
    events = []
    if n and log.start_index and log.start_index < n:
        events.append((float(t[log.start_index]), "trajectory"))
    if n and reason and reason not in ("completed", "button", "duration") and np.isfinite(t).any():
        events.append((float(t[np.isfinite(t)][-1]), reason))
    for ax in axes:
        _mark(ax, events)
        ax.grid(alpha=0.3)
    fig.suptitle(title or f"run log ({log.meta.get('mode', '?')}, {log.meta.get('controller', '?')})")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".").lower() or "png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
