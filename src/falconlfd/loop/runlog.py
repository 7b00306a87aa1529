"""The run log: every cycle of one run as numpy columns, saved to and loaded from HDF5."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .._io import atomic_h5
from ..errors import InputError

__all__ = [
    "RunLog",
    "is_run_log",
    "MAX_ROWS",
    "PHASE_APPROACH",
    "PHASE_TRAJECTORY",
    "PHASE_SETTLE",
    "PHASE_WAITING",
    "PHASE_RECORDING",
]

#: Row phases of a replay log.
PHASE_APPROACH, PHASE_TRAJECTORY, PHASE_SETTLE = 0, 1, 2
#: Row phases of a record log (waiting for the start trigger, recording).
PHASE_WAITING, PHASE_RECORDING = 0, 1

#: name -> (per-row shape, dtype, unit, description)
_COLUMNS: dict[str, tuple[tuple[int, ...], Any, str, str]] = {
    "t": ((), np.float64, "s", "reference time; in a replay the trajectory's own time"),
    "phase": ((), np.int8, "1", "replay: 0 approach, 1 trajectory, 2 settle; record: 0 waiting, 1 recording"),
    "plant_t": ((), np.float64, "s", "Reading.t of the plant"),
    "ticks": ((3,), np.int32, "count", "encoder counts"),
    "buttons": ((), np.uint8, "1", "grip buttons bitmask"),
    "x_d": ((3,), np.float64, "m", "desired position"),
    "xd_d": ((3,), np.float64, "m/s", "desired velocity"),
    "xdd_d": ((3,), np.float64, "m/s^2", "desired acceleration"),
    "x": ((3,), np.float64, "m", "position estimate (controller state)"),
    "v": ((3,), np.float64, "m/s", "velocity estimate (controller state)"),
    "e": ((3,), np.float64, "m", "tracking error x - x_d"),
    "s": ((3,), np.float64, "m/s", "sliding variable e_dot + Lambda e"),
    "tau": ((3,), np.float64, "count", "torque commanded (model counts, before the firmware clamp)"),
    "gamma_hat": ((), np.float64, "1", "payload estimate, m_hat = gamma_hat m_bar"),
    "m_hat": ((), np.float64, "count s^2/m^2", "mass used by the controller"),
    "payload_estimate_g": ((), np.float64, "g", "estimated toy: m_hat minus the model's unloaded mass"),
    "payload_flags": ((), np.uint8, "1", "estimate bits: 1 holding at rest, 2 uncertain, 4 at the lower "
                                          "bound, 8 at the upper bound"),
    "wall": ((), np.float64, "s", "wall-clock start of the cycle, from the first cycle"),
    "period": ((), np.float64, "s", "wall[k] - wall[k-1] (NaN in row 0)"),
    "overrun": ((), np.bool_, "1", "the cycle's work ended after the next deadline"),
    "compute": ((), np.float64, "s", "duration of the cycle's work (plant step, controller, log)"),
    "late": ((), np.float64, "s", "start of the cycle minus its deadline t0 + slot dt (NaN in virtual time)"),
    "slot": ((), np.int64, "1", "schedule slot of the cycle: its index plus the slots skipped before it"),
    "retries": ((), np.int16, "1", "commands re-sent in the cycle (a reply lost, corrupted or late)"),
    "stale": ((), np.int16, "1", "late replies discarded in the cycle to keep the newest"),
    "lost": ((), np.int16, "1", "replies owed by the device given up in the cycle (dropped on the wire)"),
}
_TRUTH_COLUMNS: dict[str, tuple[tuple[int, ...], Any, str, str]] = {
    "truth_x": ((3,), np.float64, "m", "true position (simulated plants only)"),
    "truth_v": ((3,), np.float64, "m/s", "true velocity (simulated plants only)"),
    "truth_payload": ((), np.float64, "as Reading.truth['payload']", "true payload (simulated plants only)"),
}


def _fill(dtype) -> Any:
    if np.issubdtype(dtype, np.floating):
        return np.nan
    return 0


class RunLog:
    """Every cycle of one run, as numpy columns (see the symbol table of :mod:`falconlfd.loop`).

    While the run lasts the columns are preallocated buffers of which the first ``n`` rows
    are valid (an ``on_cycle`` callback reads row ``k``); when it ends they are trimmed to
    ``n`` rows. ``truth_x``, ``truth_v``, ``truth_payload`` exist only when the plant
    reported ``Reading.truth``.

    Attributes
    ----------
    n : int
        Rows written.
    dt : float
        Control period (s).
    realtime : bool
        Whether the run held wall-clock time.
    start_index : int
        First row of the trajectory part of a replay (after the approach); 0 otherwise.
    meta : dict
        Plant and controller names, scheduler facts, ``stop_reason``, ``error``.
    """

    t: np.ndarray
    phase: np.ndarray
    plant_t: np.ndarray
    ticks: np.ndarray
    buttons: np.ndarray
    x_d: np.ndarray
    xd_d: np.ndarray
    xdd_d: np.ndarray
    x: np.ndarray
    v: np.ndarray
    e: np.ndarray
    s: np.ndarray
    tau: np.ndarray
    gamma_hat: np.ndarray
    m_hat: np.ndarray
    payload_estimate_g: np.ndarray
    payload_flags: np.ndarray
    wall: np.ndarray
    period: np.ndarray
    overrun: np.ndarray
    compute: np.ndarray
    late: np.ndarray
    slot: np.ndarray
    retries: np.ndarray
    stale: np.ndarray
    lost: np.ndarray

    def __init__(self, capacity: int, dt: float, realtime: bool, meta: dict | None = None) -> None:
        self.n = 0
        self.dt = float(dt)
        self.realtime = bool(realtime)
        self.start_index = 0
        self.meta: dict[str, Any] = dict(meta or {})
        self.has_truth = False
        self._capacity = max(int(capacity), 16)
        for name, (shape, dtype, _, _) in _COLUMNS.items():
            setattr(self, name, np.full((self._capacity, *shape), _fill(dtype), dtype=dtype))

    # ---- filling (the loop) ------------------------------------------------------------
    @property
    def columns(self) -> tuple[str, ...]:
        """Names of the columns present."""
        names = tuple(_COLUMNS)
        return names + tuple(_TRUTH_COLUMNS) if self.has_truth else names

    def _ensure(self, k: int) -> None:
        if k < self._capacity:
            return
        new = max(2 * self._capacity, k + 1)
        for name in self.columns:
            old = getattr(self, name)
            buf = np.full((new, *old.shape[1:]), _fill(old.dtype), dtype=old.dtype)
            buf[: self._capacity] = old[: self._capacity]
            setattr(self, name, buf)
        self._capacity = new

    def _add_truth(self) -> None:
        for name, (shape, dtype, _, _) in _TRUTH_COLUMNS.items():
            setattr(self, name, np.full((self._capacity, *shape), _fill(dtype), dtype=dtype))
        self.has_truth = True

    def _trim(self) -> None:
        for name in self.columns:
            setattr(self, name, getattr(self, name)[: self.n].copy())
        self._capacity = self.n

    # ---- reading -------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.n

    def rows(self, phase: int) -> np.ndarray:
        """Boolean mask of the rows of one phase (for example :data:`PHASE_TRAJECTORY`)."""
        return self.phase[: self.n] == phase

    def period_stats(self, late_fraction: float | None = None) -> dict[str, float]:
        """Timing statistics of the run, in seconds (``missed``, ``skipped``, ``cycles`` counts).

        ``error_*`` are statistics of ``|period - dt|`` over rows 1..n-1. Deadlines come
        from the schedule (cycle in slot ``j`` due at ``t0 + j dt``): ``missed`` counts the
        cycles that started more than ``late_fraction`` of a period after their deadline
        (default :data:`falconlfd.loop.LATE_FRACTION`) plus the slots skipped when the pacer
        re-anchored (``skipped``); ``late_max`` is the largest lateness. ``missed_per_10k``
        is per 10,000 scheduled slots. In virtual time there is no schedule: these are NaN.
        The link's counts over the run: ``retries`` (commands re-sent), ``stale`` (late
        replies discarded), ``lost`` (replies that never came), ``lagged`` (cycles that
        found late replies waiting).
        """
        from ._realtime import LATE_FRACTION

        frac = LATE_FRACTION if late_fraction is None else float(late_fraction)
        n = self.n
        per = self.period[1:n]
        nan = math.nan
        out: dict[str, float] = {"cycles": float(n), "dt": self.dt, "realtime": float(self.realtime)}
        if per.size == 0:
            return out | {k: nan for k in ("period_p50", "period_p99", "period_max", "error_p50",
                                           "error_p99", "error_max", "compute_p50", "compute_p99",
                                           "compute_max", "late_max", "missed", "skipped", "slots",
                                           "missed_per_10k", "retries", "stale", "lost", "lagged")}
        err = np.abs(per - self.dt)
        comp = self.compute[:n]
        out.update(
            period_p50=float(np.percentile(per, 50)), period_p99=float(np.percentile(per, 99)),
            period_max=float(per.max()),
            error_p50=float(np.percentile(err, 50)), error_p99=float(np.percentile(err, 99)),
            error_max=float(err.max()),
            compute_p50=float(np.percentile(comp, 50)), compute_p99=float(np.percentile(comp, 99)),
            compute_max=float(comp.max()),
        )
        out.update(retries=float(self.retries[:n].sum()), stale=float(self.stale[:n].sum()),
                   lost=float(self.lost[:n].sum()),
                   lagged=float(np.count_nonzero(self.stale[:n])))
        if self.realtime:
            late = self.late[:n]
            slots = int(self.slot[n - 1]) + 1
            skipped = slots - n
            missed = int(np.count_nonzero(late > frac * self.dt)) + skipped
            late_max = float(np.nanmax(late)) if np.isfinite(late).any() else nan  # NaN: a log without it
            out.update(late_max=late_max, skipped=float(skipped), slots=float(slots),
                       missed=float(missed), missed_per_10k=1e4 * missed / slots)
        else:
            out.update(late_max=nan, skipped=nan, slots=nan, missed=nan, missed_per_10k=nan)
        return out

    # ---- files ---------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the log to HDF5 (atomically): one dataset per column with ``unit`` and
        ``description`` attributes; ``dt``, ``realtime``, ``start_index`` and ``meta`` as
        attributes of the root."""

        with atomic_h5(path) as f:
            f.attrs["format"] = "falconlfd.runlog"
            f.attrs["version"] = 1
            f.attrs["dt"] = self.dt
            f.attrs["realtime"] = self.realtime
            f.attrs["start_index"] = self.start_index
            for key, val in self.meta.items():
                f.attrs[f"meta.{key}"] = val if isinstance(val, int | float | bool | str) else repr(val)
            specs = _COLUMNS | (_TRUTH_COLUMNS if self.has_truth else {})
            for name, (_, _, unit, desc) in specs.items():
                ds = f.create_dataset(name, data=getattr(self, name)[: self.n], compression="gzip",
                                      compression_opts=4, shuffle=True)
                ds.attrs["unit"] = unit
                ds.attrs["description"] = desc

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> RunLog:
        """Read and validate a log written by :meth:`save`.

        Raises
        ------
        InputError
            Naming the file and what is wrong: not HDF5, not a run log, a missing or
            misshapen column, attributes out of range, more rows than a run can have.
        """
        import h5py

        where = os.fspath(path)
        if not os.path.exists(where):
            raise InputError(f"{where}: no such file")
        if os.path.isdir(where):
            raise InputError(f"{where}: is a directory, not a file")
        try:
            f = h5py.File(path, "r")
        except OSError as exc:
            raise InputError(f"{where}: not a readable HDF5 file ({exc})") from None
        with f:
            if f.attrs.get("format") != "falconlfd.runlog":
                raise InputError(f"{where}: not a falconlfd run log (root attribute 'format' is not "
                                 "'falconlfd.runlog')")
            try:
                dt = float(f.attrs["dt"])
                realtime = bool(f.attrs["realtime"])
                start_index = int(f.attrs["start_index"])
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"{where}: run log attribute missing or not a number ({exc})") from None
            if not (math.isfinite(dt) and 1e-5 <= dt <= 0.1):
                raise InputError(f"{where}: run log attribute dt = {dt!r} s; a control period of 10 us to "
                                 "100 ms is expected")
            if "t" not in f or not hasattr(f["t"], "shape") or len(f["t"].shape) != 1:
                raise InputError(f"{where}: run log column 't' is missing or not one-dimensional")
            n = int(f["t"].shape[0])
            if n > MAX_ROWS:
                raise InputError(f"{where}: run log holds {n} rows, more than a run can have ({MAX_ROWS})")
            if not 0 <= start_index <= MAX_ROWS:  # beyond n when a run stopped during its approach
                raise InputError(f"{where}: run log attribute start_index = {start_index} is outside "
                                 f"0..{MAX_ROWS}")
            log = cls(n, dt, realtime)
            log.start_index = start_index
            log.meta = {k[5:]: (v.item() if hasattr(v, "item") else v)
                        for k, v in f.attrs.items() if k.startswith("meta.")}
            if "truth_x" in f:
                log._add_truth()
            specs = _COLUMNS | _TRUTH_COLUMNS
            for name in log.columns:
                if name not in f:
                    continue
                ds = f[name]
                shape = specs[name][0]
                if not hasattr(ds, "shape") or tuple(ds.shape) != (n, *shape) or ds.dtype.kind not in "biuf":
                    raise InputError(f"{where}: run log column {name!r} has shape "
                                     f"{getattr(ds, 'shape', '?')}, expected {(n, *shape)}")
                getattr(log, name)[:n] = ds[...]
            log.n = n
        log._trim()
        return log


#: Most rows a run log may hold: an hour at 1 kHz (a recording stops at 10 minutes).
MAX_ROWS = 3_600_000


def is_run_log(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an HDF5 file whose root says it is a falconlfd run log."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("format") == "falconlfd.runlog"
    except (OSError, ValueError):
        return False


#: Range of the payload estimate gamma_hat (the paper defines gamma in [0, 1]; the update
#: law projects onto it).
GAMMA_RANGE = (0.0, 1.0)


def time_at_bounds(values, dt: float, lo: float = GAMMA_RANGE[0], hi: float = GAMMA_RANGE[1],
                   tol: float = 1e-9, t=None) -> dict[str, float | bool | None]:
    """How long an estimate sat at each bound of its range: ``lower_s``, ``upper_s`` (s),
    ``at_end`` (``"lower"``, ``"upper"`` or None: the bound it holds on the last row), and
    ``first_s`` (the time ``t`` of the first row at a bound, or seconds from the first row
    without ``t``; None if never). NaN rows (a controller without that estimate) count as
    neither."""
    v = np.asarray(values, dtype=float)
    low = v <= lo + tol
    up = v >= hi - tol
    anyb = low | up
    end = None
    if v.size and np.isfinite(v[-1]):
        end = "lower" if low[-1] else "upper" if up[-1] else None
    first = None
    if anyb.any():
        i = int(np.argmax(anyb))
        first = float(np.asarray(t)[i]) if t is not None else float(i * dt)
    return {"lower_s": float(low.sum() * dt), "upper_s": float(up.sum() * dt), "at_end": end,
            "first_s": first}


def bound_message(info: dict, name: str = "gamma_hat", lo: float = GAMMA_RANGE[0],
                  hi: float = GAMMA_RANGE[1]) -> str | None:
    """One sentence about an estimate pinned at a bound (None when it never was)."""
    if not info["lower_s"] and not info["upper_s"]:
        return None
    parts = []
    if info["upper_s"]:
        parts.append(f"at its upper bound {hi:g} for {info['upper_s']:.3f} s")
    if info["lower_s"]:
        parts.append(f"at its lower bound {lo:g} for {info['lower_s']:.3f} s")
    first = f" (first at t = {info['first_s']:.3f} s)" if info.get("first_s") is not None else ""
    if info["at_end"] == "upper":
        end = "; it ends there: the payload may be heavier than m_bar allows"
    elif info["at_end"] == "lower":
        end = "; it ends there: the effector may be lighter than the model's mass"
    else:
        end = "; it left the bound again (the estimate was cut off while it adapted)"
    return f"{name} was pinned " + " and ".join(parts) + first + end
