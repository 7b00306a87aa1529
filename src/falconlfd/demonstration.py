r"""A recorded demonstration: encoder samples of the Falcon's grip moved by a helper.

In the paper's demonstration mode the helper moves the grip; every control period the
device reports three encoder counts and the grip buttons. The counts become actuated
angles (FALCON.md section 5) and the angles Cartesian points by forward kinematics
(FALCON.md section 4, Newton's method warm-started from the previous sample, so each
sample costs one to three iterations).

Symbols
-------
===========  ======================================  ========  ======
symbol       meaning                                 shape     unit
===========  ======================================  ========  ======
``t``        sample times                            (N,)      s
``ticks``    encoder counts of legs 1..3             (N, 3)    count
``q``        actuated angles theta1                  (N, 3)    rad
``x``        end-effector positions (x, y, z)        (N, 3)    m
``buttons``  grip-button bitmask (0x1 .. 0x8)        (N,)      1
===========  ======================================  ========  ======
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ConvergenceError, InputError
from .kinematics import FK_SETTINGS, FKSettings, ticks_to_angles
from .tracker import EncoderTracker

__all__ = ["Demonstration", "MIN_DEMO_SAMPLES", "track_forward_kinematics", "default_meta", "check_times"]

#: Fewest samples a demonstration may hold.
MIN_DEMO_SAMPLES = 2


#: Seconds at each end of a recording over which :meth:`Demonstration.end_speeds` measures.
END_WINDOW = 0.05
#: Speed (m/s) above which a recording counts as ending (or starting) in motion: 20 mm/s,
#: far above the drift of a resting hand and the encoders' noise.
MOVING_SPEED = 0.02


def default_meta(t: np.ndarray | None = None, meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """``meta`` completed with ``device``, ``date`` (ISO-8601, now), ``sample_rate``, ``notes``.

    ``sample_rate`` defaults to the median rate of ``t`` (Hz). Keys already present are kept.
    """
    out: dict[str, Any] = {"device": "unknown",
                           "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                           "sample_rate": None, "notes": ""}
    if t is not None and len(t) >= 2:
        dt = float(np.median(np.diff(t)))
        out["sample_rate"] = 1.0 / dt if dt > 0 else None
    out.update(meta or {})
    return out


def track_forward_kinematics(q: np.ndarray, guess=None, *, settings: FKSettings = FK_SETTINGS) -> np.ndarray:
    """Forward kinematics along a sampled path, each sample warm-started from the previous one.

    The package's encoder tracker (:class:`~falconlfd.tracker.EncoderTracker`) run over the
    samples: a failed warm start is retried once from :data:`~falconlfd.geometry.HOME`.

    Parameters
    ----------
    q : ndarray, shape (N, 3)
        Actuated angles (rad), consecutive samples of one motion.
    guess : array-like, shape (3,), optional
        Start of the first solve (m); default :data:`~falconlfd.geometry.HOME`.
    settings : FKSettings
        Solver constants; default :data:`~falconlfd.kinematics.FK_SETTINGS`.

    Returns
    -------
    x : ndarray, shape (N, 3)
        Positions (m).

    Raises
    ------
    ConvergenceError
        Naming the first sample whose angles no reachable point matches.
    """
    q = np.ascontiguousarray(q, dtype=float)
    x = np.empty_like(q)
    tr = EncoderTracker(settings, guess)
    for i in range(q.shape[0]):
        if not tr.solve(q[i]):
            raise ConvergenceError(
                f"forward kinematics failed at sample {i} (q = {np.array2string(q[i], precision=5)} rad):"
                " these encoder counts match no reachable point (is the device homed?)",
                tr.residual, tr.iterations)
        x[i] = tr.p
    return x


def _as_array(name: str, value, tail: tuple[int, ...], n: int | None, kind: str) -> np.ndarray:
    """``value`` as a read-only copy of shape (n, *tail): int64 for ``kind="int"``, else float."""
    arr = np.asarray(value)
    if kind == "int":
        if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.rint(arr)):
            arr = arr.astype(np.int64)
        elif arr.dtype.kind not in "iu":
            raise InputError(f"{name} must hold integers, got dtype {arr.dtype}")
        arr = arr.astype(np.int64, copy=False)
    elif arr.dtype.kind not in "iuf":
        raise InputError(f"{name} must be numeric, got dtype {arr.dtype}")
    else:
        arr = arr.astype(float, copy=False)
    if arr.ndim != 1 + len(tail) or arr.shape[1:] != tail or (n is not None and arr.shape[0] != n):
        shown = "(N" + "".join(f", {d}" for d in tail) + ")"
        size = "" if n is None else f" with N = {n}"
        raise InputError(f"{name} must have shape {shown}{size}, got shape {arr.shape}")
    if kind == "float" and not np.all(np.isfinite(arr)):
        bad = tuple(int(v) for v in np.argwhere(~np.isfinite(arr))[0])
        raise InputError(f"{name} must be finite; {name}{list(bad)} = {arr[bad]}")
    out = np.array(arr, copy=True)
    out.setflags(write=False)
    return out


def check_times(t: np.ndarray, name: str = "t") -> None:
    """Raise :class:`InputError` unless ``t`` is strictly increasing (naming the first breach)."""
    d = np.diff(t)
    if d.size and not np.all(d > 0.0):
        i = int(np.flatnonzero(~(d > 0.0))[0])
        raise InputError(f"{name} must be strictly increasing; {name}[{i + 1}] = {float(t[i + 1])!r} "
                         f"<= {name}[{i}] = {float(t[i])!r}")


@dataclass(frozen=True, eq=False)
class Demonstration:
    """Samples of one demonstration (see the module docstring for symbols and units).

    Construct from raw counts with :meth:`from_ticks`; the direct constructor takes all
    arrays and only checks them (it is what loading a file uses). Arrays are stored as
    read-only copies.

    Attributes
    ----------
    t : ndarray, shape (N,)
    ticks : ndarray of int64, shape (N, 3)
    q : ndarray, shape (N, 3)
    x : ndarray, shape (N, 3)
    buttons : ndarray of int64, shape (N,)
    meta : dict
        ``device``, ``date`` (ISO-8601), ``sample_rate`` (Hz, nominal), ``notes``, and
        anything else JSON-serialisable.

    Raises
    ------
    InputError
        On wrong shapes or dtypes, non-finite values, fewer than
        :data:`MIN_DEMO_SAMPLES` samples, or times not strictly increasing.
    """

    t: np.ndarray
    ticks: np.ndarray
    q: np.ndarray
    x: np.ndarray
    buttons: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = _as_array("t", self.t, (), None, "float")
        n = t.shape[0]
        if n < MIN_DEMO_SAMPLES:
            raise InputError(f"a demonstration needs at least {MIN_DEMO_SAMPLES} samples, got {n}")
        check_times(t)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "ticks", _as_array("ticks", self.ticks, (3,), n, "int"))
        object.__setattr__(self, "q", _as_array("q", self.q, (3,), n, "float"))
        object.__setattr__(self, "x", _as_array("x", self.x, (3,), n, "float"))
        object.__setattr__(self, "buttons", _as_array("buttons", self.buttons, (), n, "int"))
        if not isinstance(self.meta, dict):
            raise InputError(f"meta must be a dict, got {type(self.meta).__name__}")
        object.__setattr__(self, "meta", dict(self.meta))

    @classmethod
    def from_ticks(cls, t, ticks, buttons=None, meta: dict[str, Any] | None = None, *,
                   guess=None) -> Demonstration:
        """Build a demonstration from sample times and encoder counts.

        Parameters
        ----------
        t : array-like, shape (N,)
            Sample times (s), strictly increasing.
        ticks : array-like of int, shape (N, 3)
            Encoder counts.
        buttons : array-like of int, shape (N,), optional
            Grip-button bitmask per sample; default all zero.
        meta : dict, optional
            Completed by :func:`default_meta`.
        guess : array-like, shape (3,), optional
            Where forward kinematics starts for the first sample.
        """
        t_arr = _as_array("t", t, (), None, "float")
        n = t_arr.shape[0]
        if n < MIN_DEMO_SAMPLES:
            raise InputError(f"a demonstration needs at least {MIN_DEMO_SAMPLES} samples, got {n}")
        check_times(t_arr)
        k = _as_array("ticks", ticks, (3,), n, "int")
        b = np.zeros(n, dtype=np.int64) if buttons is None else buttons
        q = ticks_to_angles(k)
        x = track_forward_kinematics(q, guess)
        return cls(t_arr, k, q, x, b, default_meta(t_arr, meta))

    # ------------------------------------------------------------------ summaries
    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def period(self) -> float:
        """Median sample spacing (s): the nominal period, robust to jitter and gaps."""
        return float(np.median(np.diff(self.t)))

    def gaps(self, factor: float = 1.5) -> np.ndarray:
        """Indices ``i`` with ``t[i+1] - t[i] > factor * period`` (missing samples after ``i``)."""
        if not (factor > 1.0 and math.isfinite(factor)):
            raise InputError(f"factor must be a finite number > 1, got {factor!r}")
        return np.flatnonzero(np.diff(self.t) > factor * self.period)

    def end_speeds(self, window: float = END_WINDOW) -> tuple[float, float]:
        """Grip speed (m/s) at the first and the last ``window`` seconds: the slope of a
        straight line fitted to the positions there (least squares, which averages out the
        encoder quantisation). A recording that ends while the grip still moves has a last
        speed well above :data:`MOVING_SPEED`."""
        if not (math.isfinite(window) and window > 0):
            raise InputError(f"window must be a positive number of seconds, got {window!r}")
        out = []
        for sel in (self.t <= self.t[0] + window, self.t >= self.t[-1] - window):
            t, x = self.t[sel], self.x[sel]
            if t.shape[0] < 2:
                out.append(0.0)
                continue
            tc = t - t.mean()
            slope = (tc[:, None] * (x - x.mean(axis=0))).sum(axis=0) / float((tc * tc).sum())
            out.append(float(np.linalg.norm(slope)))
        return out[0], out[1]

    def __repr__(self) -> str:
        return (f"Demonstration(N={self.n_samples}, duration={self.duration:.3f} s, "
                f"device={self.meta.get('device')!r})")
