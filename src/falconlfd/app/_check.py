r"""Check a demonstration: fit it at three plain-word smoothing levels and say what to watch.

A helper chooses among *faithful*, *smooth* and *very smooth*; the numbers behind each
word are shown next to it. The first two are the fitting's own criteria, the same as
``falconlfd fit --smoothing faithful|smooth``:

===============  ===========================================================================
word             smoothing
===============  ===========================================================================
faithful         the discrepancy principle at the encoder noise level: the fit keeps
                 everything the hand did beyond the sensor's noise, tremor included
smooth           a cut-off below the helper's 8-12 Hz tremor adapted to the movement's
                 speed, never less smooth than faithful (the fitting's default)
very smooth      half the cut-off of *smooth* (:data:`VERY_SMOOTH_FACTOR`), never less smooth
===============  ===========================================================================

A smoothing spline on samples spaced :math:`h` has the equivalent filter gain
:math:`1 / (1 + \lambda h^{-1} \omega^4)` (:mod:`falconlfd.fitting._smoothing`), so a
half-gain cut-off :math:`f_c` is :math:`\lambda = 1 / (h (2 \pi f_c)^4)`: halving the
cut-off multiplies :math:`\lambda` by 16.

Smoothness numbers
------------------
* SPARC, the spectral arc length of the speed profile (Balasubramanian et al. 2015,
  doi:10.1186/s12984-015-0090-9): the length of the normalised Fourier magnitude
  spectrum up to :data:`SPARC_CUTOFF_HZ`, cut where it falls below
  :data:`SPARC_AMPLITUDE`; zero-padded to ``2**(ceil(log2 N) + 4)`` points. Closer to
  zero is smoother; a minimum-jerk reach is about -1.4, healthy reaching -1.4 to -1.6.
* LDLJ, the log dimensionless jerk (Hogan and Sternad 2009,
  doi:10.1080/00222890903003009), of the speed: :math:`-\ln\big((T^3 / v_{peak}^2)
  \int \ddot v^2 dt\big)` over the movement's duration :math:`T`. Higher is smoother.

Warnings: the demonstration ended while the grip was moving, the path comes near a wall of
the workspace, and the peak speed is above the child-mode speed limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["SMOOTHING_WORDS", "VERY_SMOOTH_FACTOR", "CHILD_SPEED_LIMIT",
           "WALL_CLEARANCE", "END_SPEED", "sparc", "ldlj", "wall_clearance", "smoothing_for",
           "check_demonstration", "Check", "FitSummary"]

#: The plain words, in order of increasing smoothing.
SMOOTHING_WORDS = ("faithful", "smooth", "very smooth")
#: The cut-off of "very smooth" as a fraction of that of "smooth".
VERY_SMOOTH_FACTOR = 0.5
#: Default child-mode speed limit (m/s): a replay for a child moves no faster (warned here).
CHILD_SPEED_LIMIT = 0.25
#: A path closer than this to a wall of the workspace box (m) is warned about.
WALL_CLEARANCE = 0.008
#: A demonstration whose fitted speed over its last :data:`END_WINDOW` s exceeds this (m/s)
#: "ended in motion".
END_SPEED = 0.01
END_WINDOW = 0.05
#: SPARC settings (Balasubramanian et al. 2015): cut-off (Hz), amplitude threshold, padding.
SPARC_CUTOFF_HZ = 10.0
SPARC_AMPLITUDE = 0.05
SPARC_PAD = 4
#: Longest gap between samples (s) the check bridges (the fitting's default is 0.05 s): a
#: busy computer can stall a recording for a moment, and a helper is better served by a fit
#: with a warning than by a refusal. Longer gaps are refused with the fitting's message.
BRIDGE_GAP = 0.25
#: Points per curve sent to the page (the plots need no more).
PLOT_POINTS = 600


def sparc(speed, rate: float, *, cutoff: float = SPARC_CUTOFF_HZ, amplitude: float = SPARC_AMPLITUDE,
          pad: int = SPARC_PAD) -> float:
    """Spectral arc length of a speed profile sampled at ``rate`` Hz (see the module docstring).

    Parameters
    ----------
    speed : array-like, shape (N,)
        Speed (any unit; the spectrum is normalised).
    rate : float
        Sampling rate (Hz).

    Returns
    -------
    float
        SPARC (negative; closer to zero is smoother).
    """
    v = np.asarray(speed, dtype=float)
    if v.ndim != 1 or v.shape[0] < 4 or not np.all(np.isfinite(v)):
        raise InputError(f"speed must be a finite 1-D array of at least 4 samples, got shape {v.shape}")
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"rate must be a positive frequency in Hz, got {rate!r}")
    nfft = 2 ** (int(math.ceil(math.log2(v.shape[0]))) + pad)
    f = np.arange(nfft) * (rate / nfft)
    M = np.abs(np.fft.fft(v, nfft))
    peak = M.max()
    if peak <= 0:
        return 0.0
    M = M / peak
    sel = f <= cutoff
    f, M = f[sel], M[sel]
    above = np.flatnonzero(M >= amplitude)
    f, M = f[above[0]:above[-1] + 1], M[above[0]:above[-1] + 1]
    if f.shape[0] < 2:
        return 0.0
    df = np.diff(f) / (f[-1] - f[0])
    return float(-np.sum(np.sqrt(df ** 2 + np.diff(M) ** 2)))


def ldlj(speed, rate: float) -> float:
    """Log dimensionless jerk of a speed profile (see the module docstring); higher is smoother."""
    v = np.asarray(speed, dtype=float)
    if v.ndim != 1 or v.shape[0] < 5 or not np.all(np.isfinite(v)):
        raise InputError(f"speed must be a finite 1-D array of at least 5 samples, got shape {v.shape}")
    dt = 1.0 / float(rate)
    T = (v.shape[0] - 1) * dt
    vp = float(np.max(np.abs(v)))
    if vp <= 0:
        return math.inf
    jerk = np.gradient(np.gradient(v, dt), dt)
    integral = float(np.sum(jerk[:-1] ** 2 + jerk[1:] ** 2) * 0.5 * dt)
    if integral <= 0:
        return math.inf
    return float(-math.log(T ** 3 / vp ** 2 * integral))


def wall_clearance(x) -> float:
    """Smallest distance (m) from the points ``x`` (N, 3) to a wall of the workspace box
    (:data:`falconlfd.kinematics.WORKSPACE_BOX`); negative outside it."""
    from ..kinematics import WORKSPACE_BOX

    p = np.asarray(x, dtype=float).reshape(-1, 3)
    lo = np.array([b[0] for b in WORKSPACE_BOX])
    hi = np.array([b[1] for b in WORKSPACE_BOX])
    return float(np.min(np.minimum(p - lo, hi - p)))


def _lam_for_cutoff(h: float, fc: float) -> float:
    return 1.0 / (h * (2.0 * math.pi * fc) ** 4)


def smoothing_for(word: str, h: float, smooth_axes=None) -> str:
    """The smoothing string of :func:`~falconlfd.fitting.fit_trajectory` for a plain ``word``.

    ``h`` is the demonstration's mean sample spacing (s); ``smooth_axes`` the per-axis
    smoothing records (``meta["smoothing"]["axes"]``) of the "smooth" fit, which "very
    smooth" needs.
    """
    if word in ("faithful", "smooth"):
        return word
    if word != "very smooth":
        raise InputError(f"smoothing must be one of {', '.join(SMOOTHING_WORDS)}, got {word!r}")
    if not smooth_axes:
        raise InputError("'very smooth' is defined from the 'smooth' fit: fit that first")
    fc = VERY_SMOOTH_FACTOR * min(float(a["cutoff_hz"]) for a in smooth_axes)
    lam = max(_lam_for_cutoff(h, fc), max(float(a["lambda"]) for a in smooth_axes))
    return f"lambda={lam:.6g}"


@dataclass
class FitSummary:
    """One smoothing level's fit and its numbers."""

    word: str
    smoothing: str
    trajectory: Any
    numbers: dict[str, Any]
    warnings: list[dict[str, str]] = field(default_factory=list)


@dataclass
class Check:
    """The three fits of a demonstration and the curves the page draws.

    ``fits`` maps each of :data:`SMOOTHING_WORDS` to a :class:`FitSummary`; ``plot`` holds
    decimated curves (times in s, positions in mm, speeds in mm/s) of the raw demonstration
    and of each fit.
    """

    fits: dict[str, FitSummary]
    plot: dict[str, Any]
    demo_numbers: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return {"fits": {w: {"word": f.word, "smoothing": f.smoothing, "numbers": f.numbers,
                             "warnings": f.warnings} for w, f in self.fits.items()},
                "plot": self.plot, "demonstration": self.demo_numbers}


def _decimate(n: int, points: int = PLOT_POINTS) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, points)).round().astype(int))


def _raw_speed(t: np.ndarray, x: np.ndarray, window: float = 0.02) -> np.ndarray:
    """Speed of the raw samples by a centred difference over ``window`` seconds (m/s):
    honest about the encoder steps without the 36 deg/s of a one-tick difference."""
    n = t.shape[0]
    h = max(1, int(round(window / max(float(np.median(np.diff(t))), 1e-6) / 2)))
    i0 = np.clip(np.arange(n) - h, 0, n - 1)
    i1 = np.clip(np.arange(n) + h, 0, n - 1)
    dt = t[i1] - t[i0]
    dt[dt <= 0] = np.nan
    return np.linalg.norm(x[i1] - x[i0], axis=1) / dt


def _warnings(traj, speed: np.ndarray, child_limit: float) -> list[dict[str, str]]:
    from ..fitting import DEFAULT_MAX_GAP

    out = []
    gaps = traj.meta.get("gaps") or {}
    if gaps.get("largest", 0.0) > DEFAULT_MAX_GAP:
        out.append({"code": "gap",
                    "text": f"About {gaps.get('missing', 0)} samples were lost (the longest gap "
                            f"{gaps['largest'] * 1e3:.0f} ms); the fit bridges them. Look at the curves "
                            "there, and record again if the movement was fast at that moment."})
    rate = traj.rate
    n_end = max(2, int(round(END_WINDOW * rate)))
    end_speed = float(np.mean(speed[-n_end:]))
    if end_speed > END_SPEED:
        out.append({"code": "ended_in_motion",
                    "text": f"The demonstration ended while the grip was still moving "
                            f"({end_speed * 1e3:.0f} mm/s at the end). Record again and hold the grip "
                            "still for a moment before stopping."})
    clear = wall_clearance(traj.x)
    if clear < WALL_CLEARANCE:
        out.append({"code": "near_wall",
                    "text": f"The path comes within {max(clear, 0.0) * 1e3:.1f} mm of the edge of the "
                            f"robot's reach (keep {WALL_CLEARANCE * 1e3:.0f} mm). Move the start or end "
                            "inwards, or record again nearer the middle."})
    peak = float(speed.max())
    if peak > child_limit:
        out.append({"code": "too_fast",
                    "text": f"Peak speed {peak * 1e3:.0f} mm/s is above the child-mode limit of "
                            f"{child_limit * 1e3:.0f} mm/s. Choose a smoother fit, or record a slower "
                            "movement; play slows it down otherwise."})
    return out


def check_demonstration(demo, *, child_speed_limit: float = CHILD_SPEED_LIMIT) -> Check:
    """Fit ``demo`` at the three smoothing levels and measure each fit.

    Raises
    ------
    InputError
        What :func:`~falconlfd.fitting.fit_trajectory` raises for a recording it cannot fit
        (nothing moved, a long gap...), with its message.
    """
    from ..fitting import fit_trajectory

    if not (math.isfinite(child_speed_limit) and child_speed_limit > 0):
        raise InputError(f"child_speed_limit must be a positive speed in m/s, got {child_speed_limit!r}")
    h = float(np.mean(np.diff(demo.t)))
    fits: dict[str, FitSummary] = {}
    plot: dict[str, Any] = {}
    smooth_axes = None
    t_off = None
    for word in SMOOTHING_WORDS:
        spec = smoothing_for(word, h, smooth_axes)
        traj = fit_trajectory(demo, smoothing=spec, max_gap=BRIDGE_GAP)
        if word == "smooth":
            smooth_axes = traj.meta["smoothing"]["axes"]
        if t_off is None:
            t_off = float(traj.meta["t_offset"])
        speed = np.linalg.norm(traj.xd, axis=1)
        t_abs = traj.t + float(traj.meta["t_offset"])
        x_at = np.column_stack([np.interp(demo.t, t_abs, traj.x[:, j]) for j in range(3)])
        inside = (demo.t >= t_abs[0]) & (demo.t <= t_abs[-1])
        dev = np.linalg.norm(x_at[inside] - demo.x[inside], axis=1)
        axes = traj.meta["smoothing"]["axes"]
        tr = traj.meta["trim"]
        moving = (tr.get("motion_end_t") or t_abs[-1]) - (tr.get("motion_start_t") or t_abs[0])
        numbers = {
            "duration_s": float(traj.duration),
            "movement_s": float(moving),
            "peak_speed_mm_s": float(speed.max() * 1e3),
            "sparc": sparc(speed, traj.rate),
            "ldlj": ldlj(speed, traj.rate),
            "rms_deviation_mm": float(np.sqrt(np.mean(dev ** 2)) * 1e3) if dev.size else 0.0,
            "max_deviation_mm": float(dev.max() * 1e3) if dev.size else 0.0,
            "cutoff_hz": [float(a["cutoff_hz"]) for a in axes],
            "lambda": [float(a["lambda"]) for a in axes],
            "wall_clearance_mm": wall_clearance(traj.x) * 1e3,
            "start_mm": (traj.start * 1e3).tolist(),
            "end_mm": (traj.end * 1e3).tolist(),
        }
        fits[word] = FitSummary(word, spec, traj, numbers, _warnings(traj, speed, child_speed_limit))
        idx = _decimate(traj.t.shape[0])
        plot[word] = {"t": (t_abs[idx] - t_off).round(4).tolist(),
                      "x": (traj.x[idx] * 1e3).round(3).tolist(),
                      "speed": (speed[idx] * 1e3).round(2).tolist()}
    raw_speed = _raw_speed(demo.t, demo.x)
    idx = _decimate(demo.t.shape[0], 2 * PLOT_POINTS)
    plot["raw"] = {"t": (demo.t[idx] - t_off).round(4).tolist(),
                   "x": (demo.x[idx] * 1e3).round(3).tolist(),
                   "speed": np.nan_to_num(raw_speed[idx] * 1e3).round(2).tolist()}
    demo_numbers = {"samples": int(demo.n_samples), "duration_s": float(demo.duration),
                    "rate_hz": float(1.0 / demo.period) if demo.period > 0 else None,
                    "child_speed_limit_mm_s": child_speed_limit * 1e3}
    return Check(fits, plot, demo_numbers)
