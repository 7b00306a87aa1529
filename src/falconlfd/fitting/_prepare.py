r"""Preparing a recording for the fit: finding the motion between idle ends, checking gaps.

Idle ends. A recording starts and ends with the grip held still (the helper gets ready,
then lets go). The motion is where the grip is more than ``idle_threshold`` away from
where it rested: the rest positions are the medians of the samples in the first and last
``probe`` seconds, and the onset (offset) is the first (last) sample farther than the
threshold from the start (end) rest position. The default threshold, 0.5 mm, is about a
dozen encoder counts at mid-workspace: far above quantisation (+-0.02 mm) and the
tremor of a still hand (some 0.02-0.1 mm), far below any deliberate movement. The fit
then keeps some rest on each side (see :func:`falconlfd.fitting.fit_trajectory`).

Gaps. Samples go missing (a USB frame lost, a stalled host). The spline takes the true
sample times, so a gap of a few periods is simply bridged by the cubic between its
neighbours. A long gap cannot be bridged honestly; :func:`check_gaps` fails with the
time and length of the first gap longer than ``max_gap``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["Motion", "find_motion", "check_gaps", "triangular_smooth", "GapError", "NoMotionError",
           "DEFAULT_IDLE_THRESHOLD", "DEFAULT_MAX_GAP", "DEFAULT_PROBE"]

#: Displacement from the rest position that counts as motion (m).
DEFAULT_IDLE_THRESHOLD = 5e-4
#: Longest gap between consecutive samples that is bridged (s).
DEFAULT_MAX_GAP = 0.05
#: Length of the stretch at each end whose median is the rest position (s).
DEFAULT_PROBE = 0.05
#: A spacing above this multiple of the median period counts as a gap (missing samples).
GAP_FACTOR = 1.5


class GapError(InputError):
    """A demonstration has a gap between samples longer than can be bridged."""


class NoMotionError(InputError):
    """A demonstration holds no movement (the grip never left its rest position)."""


@dataclass(frozen=True)
class Motion:
    """Where the motion is in a recording (sample indices, inclusive).

    Attributes
    ----------
    onset, offset : int
        First and last sample farther than the threshold from the start / end rest.
    rest_start, rest_end : ndarray, shape (3,)
        Rest positions at the two ends (m).
    """

    onset: int
    offset: int
    rest_start: np.ndarray
    rest_end: np.ndarray


def find_motion(t: np.ndarray, x: np.ndarray, idle_threshold: float = DEFAULT_IDLE_THRESHOLD,
                probe: float = DEFAULT_PROBE, source: str = "demonstration") -> Motion:
    """Locate the motion between the idle ends of a recording.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times (s).
    x : ndarray, shape (N, 3)
        Positions (m).
    idle_threshold : float
        Distance from the rest position (m) that counts as motion.
    probe : float
        Seconds at each end whose median position is the rest position.
    source : str
        Name used in error messages.

    Raises
    ------
    NoMotionError
        If no sample is farther than ``idle_threshold`` from both rest positions' side.
    """
    if not (math.isfinite(idle_threshold) and idle_threshold > 0.0):
        raise InputError(f"idle_threshold must be a positive distance in metres, got {idle_threshold!r}")
    if not (math.isfinite(probe) and probe >= 0.0):
        raise InputError(f"probe must be >= 0 s, got {probe!r}")
    n0 = max(1, int(np.searchsorted(t, t[0] + probe, side="right")))
    n1 = min(t.shape[0] - 1, int(np.searchsorted(t, t[-1] - probe, side="left")))
    rest0 = np.median(x[:n0], axis=0)
    rest1 = np.median(x[n1:], axis=0)
    d0 = np.linalg.norm(x - rest0, axis=1)
    d1 = np.linalg.norm(x - rest1, axis=1)
    moved0 = np.flatnonzero(d0 > idle_threshold)
    moved1 = np.flatnonzero(d1 > idle_threshold)
    if moved0.size == 0 or moved1.size == 0:
        far = float(max(d0.max(), d1.max()))
        raise NoMotionError(
            f"{source} holds no motion: the grip never moved more than idle_threshold = "
            f"{idle_threshold * 1e3:.3g} mm from where it rested (largest excursion "
            f"{far * 1e3:.3g} mm); lower idle_threshold or pass trim=False")
    onset, offset = int(moved0[0]), int(moved1[-1])
    if offset < onset:  # the grip left and came back within the threshold: keep it all
        onset, offset = min(onset, offset), max(onset, offset)
    return Motion(onset, offset, rest0, rest1)


def check_gaps(t: np.ndarray, max_gap: float = DEFAULT_MAX_GAP, source: str = "demonstration") -> dict:
    """Check the sample spacing; return a summary of the gaps that will be bridged.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times (s) of the part to fit.
    max_gap : float
        Longest spacing (s) that may be bridged.
    source : str
        Name used in error messages.

    Returns
    -------
    dict
        ``period`` (median spacing, s), ``count`` (spacings over 1.5 periods),
        ``missing`` (estimated samples lost), ``largest`` (s).

    Raises
    ------
    GapError
        On the first spacing longer than ``max_gap``.
    """
    if not (math.isfinite(max_gap) and max_gap > 0.0):
        raise InputError(f"max_gap must be a positive number of seconds, got {max_gap!r}")
    dt = np.diff(t)
    period = float(np.median(dt))
    big = np.flatnonzero(dt > max_gap)
    if big.size:
        i = int(big[0])
        lost = max(round(dt[i] / period) - 1, 1)
        raise GapError(
            f"{source}: {dt[i]:.4g} s without samples after t = {t[i]:.6g} s (about "
            f"{lost} sample{'s' if lost != 1 else ''} lost) exceeds max_gap = {max_gap:.4g} s; "
            f"record the movement again, or raise max_gap to bridge it with a cubic")
    gaps = dt > GAP_FACTOR * period
    missing = int(np.sum(np.rint(dt[gaps] / period) - 1)) if gaps.any() else 0
    return {"period": period, "count": int(np.count_nonzero(gaps)), "missing": missing,
            "largest": float(dt.max()) if dt.size else 0.0, "max_gap": float(max_gap)}


def triangular_smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Two centred moving averages of ``width`` samples (a triangular kernel), per column.

    The kernel is positive, so a monotone stretch stays monotone: no overshoot or
    ringing, unlike a smoothing spline's equivalent kernel. Ends are padded with the end
    values.

    Parameters
    ----------
    x : ndarray, shape (N, k)
    width : int
        Samples per moving average (>= 1).

    Returns
    -------
    ndarray, shape (N, k)
    """
    if int(width) < 1:
        raise InputError(f"width must be >= 1 sample, got {width!r}")
    w = int(width)
    out = np.asarray(x, dtype=float)
    for _ in range(2):
        lo, hi = w // 2, w - 1 - w // 2
        pad = np.pad(out, ((lo + 1, hi), (0, 0)), mode="edge")
        c = np.cumsum(pad, axis=0)
        out = (c[w:] - c[:-w]) / w
    return out
