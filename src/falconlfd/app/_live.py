"""Live view: frames for the page, read from a run log the loop fills, never from the loop.

The 1 kHz loop writes each cycle into its :class:`~falconlfd.loop.RunLog` (preallocated
columns, ``log.n`` rows valid) and does nothing for the page. :class:`LogReader` runs in
the server's thread: each frame (:data:`FRAME_HZ` a second) it takes the rows written
since the last frame, keeps one every :data:`TRACE_EVERY` (100 points a second for the
traces) and summarises the loop's timing over those rows. Nothing here allocates in, waits
on or locks the loop.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["FRAME_HZ", "TRACE_EVERY", "LogReader", "grams_estimate"]

#: Frames a second sent to each page (the issue asks for 30 or more).
FRAME_HZ = 40.0
#: One trace point every this many loop cycles (10 ms at 1 kHz).
TRACE_EVERY = 10
#: Most points of history sent to a page that (re)connects.
HISTORY_POINTS = 3000
#: Window (cycles) of the loop's rate shown.
RATE_WINDOW = 1000
#: Window (cycles) of the payload estimate's mean and spread.
ESTIMATE_WINDOW = 500


def grams_estimate(log, n: int, nominal_mass: float, window: int = ESTIMATE_WINDOW):
    """Toy weight (g) and its spread from the last ``window`` rows of ``log.m_hat``.

    The adaptive law's mass estimate is ``m_hat = gamma_hat m_bar`` (mass units of 0.1 g);
    the toy is what exceeds the unloaded effector's ``nominal_mass``. The uncertainty shown
    is the standard deviation of the estimate over the window (how much it still moves),
    not a confidence interval. Returns ``(None, None)`` without estimates.
    """
    from ..units import GRAMS_PER_MASS_UNIT

    if n <= 0:
        return None, None
    m = log.m_hat[max(0, n - window):n]
    m = m[np.isfinite(m)]
    if m.size == 0:
        return None, None
    g = (m - nominal_mass) * GRAMS_PER_MASS_UNIT
    return float(g.mean()), float(g.std())


def _mm(a: np.ndarray) -> list:
    return np.nan_to_num(a * 1e3, nan=0.0, posinf=0.0, neginf=0.0).round(2).tolist()


def _s(t: np.ndarray) -> list:
    return np.nan_to_num(t, nan=0.0, posinf=0.0, neginf=0.0).round(4).tolist()


def _f(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


class LogReader:
    """Reads a run log incrementally for the page (see the module docstring).

    Parameters
    ----------
    log : RunLog
        The log the loop is filling.
    nominal_mass : float
        Unloaded effector mass (mass units) for the toy's weight.
    time_column : str
        The column shown as time: ``"t"`` (the trajectory's own time; a recording's time)
        or ``"wall"`` (seconds since the loop started: a play session's time).
    """

    def __init__(self, log, nominal_mass: float, *, time_column: str = "t") -> None:
        if time_column not in ("t", "wall"):
            raise ValueError(f"time_column must be 't' or 'wall', got {time_column!r}")
        self.time_column = time_column
        self.log = log
        self.nominal_mass = float(nominal_mass)
        self.cursor = 0
        self.overruns = 0
        self.cycles = 0

    def _rows(self, a: int, b: int) -> dict[str, Any]:
        log = self.log
        idx = np.arange(a, b, TRACE_EVERY)
        if idx[-1] != b - 1:
            idx = np.append(idx, b - 1)  # the newest row always
        x = log.truth_x if log.has_truth else log.x
        out = {"t": _s(getattr(log, self.time_column)[idx]), "x": _mm(x[idx]),
               "phase": log.phase[idx].astype(int).tolist()}
        xd = log.x_d[idx]
        if np.isfinite(xd).any():
            out["x_d"] = _mm(xd)
        v = log.truth_v[idx] if log.has_truth else log.v[idx]
        if np.isfinite(v).any():
            out["speed"] = np.nan_to_num(np.linalg.norm(v, axis=1) * 1e3).round(1).tolist()
        return out

    def history(self, *, advance: bool = False) -> dict[str, Any]:
        """The rows already handed out in frames (decimated to at most
        :data:`HISTORY_POINTS`), for a page that connects while the run goes on: with the
        frames that follow it has every row once. ``advance`` (when no other page is
        connected, so nobody misses them): every row written so far, and frames go on from
        there."""
        if advance:
            self.cursor = int(self.log.n)
        n = self.cursor
        if n == 0:
            return {"t": [], "x": [], "phase": []}
        step = max(TRACE_EVERY, int(math.ceil(n / HISTORY_POINTS)))
        log = self.log
        idx = np.append(np.arange(0, n - 1, step), n - 1)
        x = log.truth_x if log.has_truth else log.x
        out = {"t": _s(getattr(log, self.time_column)[idx]), "x": _mm(x[idx]),
               "phase": log.phase[idx].astype(int).tolist()}
        if np.isfinite(log.x_d[idx]).any():
            out["x_d"] = _mm(log.x_d[idx])
        v = log.truth_v[idx] if log.has_truth else log.v[idx]
        if np.isfinite(v).any():
            out["speed"] = np.nan_to_num(np.linalg.norm(v, axis=1) * 1e3).round(1).tolist()
        return out

    def frame(self) -> dict[str, Any] | None:
        """The rows since the last frame (None if the loop wrote none)."""
        log = self.log
        n = int(log.n)
        a = self.cursor
        if n <= a:
            return None
        self.cursor = n
        out = self._rows(a, n)
        per = log.period[max(a, 1):n]
        per = per[np.isfinite(per)]
        if per.size == 0 and n - a >= 2:  # a play task's log holds the wall clock, not the period
            per = np.diff(log.wall[a:n])
            per = per[np.isfinite(per)]
        self.overruns += int(np.count_nonzero(log.overrun[a:n]))
        self.cycles = n
        k = n - 1
        grams, sd = grams_estimate(log, n, self.nominal_mass)
        k0 = max(0, n - RATE_WINDOW)
        span = float(log.wall[n - 1] - log.wall[k0]) if n - 1 > k0 else math.nan
        out["loop"] = {"cycles": n, "overruns": self.overruns,
                       "rate_hz": round((n - 1 - k0) / span, 1) if span > 0 else None,
                       "period_ms_mean": round(float(per.mean()) * 1e3, 4) if per.size else None,
                       "period_ms_max": round(float(per.max()) * 1e3, 4) if per.size else None,
                       "realtime": bool(log.realtime)}
        out["now"] = {"t": _f(getattr(log, self.time_column)[k]), "phase": int(log.phase[k]),
                      "buttons": int(log.buttons[k]), "gamma_hat": _f(log.gamma_hat[k]),
                      "grams": grams, "grams_sd": sd}
        if log.has_truth and math.isfinite(float(log.truth_payload[k])):
            from ..units import GRAMS_PER_MASS_UNIT

            out["now"]["true_grams"] = float(log.truth_payload[k]) * GRAMS_PER_MASS_UNIT
        return out
